"""A run to files: the trajectory as CSV, and a short text summary."""

import csv

from sim_harness.failures import explain_all

HEADER = (["t_s", "tilt_deg"] + ["agent%d_%s_m" % (i, c) for i in range(6) for c in "xy"]
          + ["node%d_%s_m" % (j, c) for j in range(3) for c in "xyz"])


def write_csv(run, path):
    """One row per tick: time, tilt, agent positions, node positions."""
    tr = run.trace
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(HEADER)
        for t, tilt, a, n in zip(tr.t, tr.tilt, tr.agents, tr.nodes):
            w.writerow(["%.4f" % t, "%.5f" % tilt] + ["%.6f" % v for v in a] + ["%.6f" % v for v in n])
    return path


def read_csv(path):
    """Rows of a trajectory CSV as dicts of floats."""
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def summary_text(run):
    s = run.metrics.summary()
    sc = run.scenario

    def sec(v):
        return "never" if v is None else "%.2f s" % v
    lines = [
        "%s (%s, %s controller, seed %d, %.0f s): %s" % (
            sc.name, sc.preset, run.controllers[0].name, sc.seed, sc.duration_s,
            "SUCCESS" if s["success"] else "FAILED: " + ", ".join(s["failures"])),
        "  tilt %.1f -> %.2f deg; below 2 deg after %s, stays below after %s" % (
            sc.tilt_deg, s["final_tilt_deg"], sec(s["first_below_2deg_s"]), sec(s["settle_s"])),
        "  goal error %.3f m; node height error %.1f mm; closest agents %.3f m; closest obstacle %s" % (
            s["goal_error_m"], 1000 * s["node_height_error_m"], s["min_agent_clearance_m"],
            "-" if s["min_obstacle_clearance_m"] is None else "%.3f m" % s["min_obstacle_clearance_m"]),
        "  compression violations %d; worst constraint residual %.1e m; node jumps %d; blocked ticks %d" % (
            s["compression_violations"], s["max_residual_m"], s["node_jumps"], s["blocked_ticks"]),
    ]
    if s.get("rod_max_compression_n") is not None:  # statics (sim_harness.worlds.statics)
        lines.append("  rods: compression up to %.2f N, tension up to %.2f N (%.1f s with a rod in "
                     "tension); smallest margins: tipping %.3f N m, sliding %.2f N%s" % (
                         s["rod_max_compression_n"], s["rod_max_tension_n"], s["rod_tension_s"],
                         s["min_tip_margin_nm"], s["min_slide_margin_n"],
                         "; a robot " + " and ".join(s.get("statics_physical_failures", s["physical_failures"]))
                         if s.get("statics_physical_failures", s["physical_failures"]) else ""))
    if s.get("mujoco_rod_max_compression_n") is not None:  # MuJoCo's own (its constraint forces)
        lines.append("  MuJoCo's rods: compression up to %.2f N, tension up to %.2f N; against the statics "
                     "at the same postures: %.2f N at worst, %.3f N RMS" % (
                         s["mujoco_rod_max_compression_n"], s["mujoco_rod_max_tension_n"],
                         s["rod_force_gap_max_n"], s["rod_force_gap_rms_n"]))
    if s.get("robot_max_tilt_deg") is not None:  # MuJoCo's robots on their wheels
        lines.append("  MuJoCo's robots: tilt up to %.1f deg (a wheel %.1f mm up), pushed up to %.1f mm "
                     "off their commands within 1 s, wheels slipped %.1f mm%s" % (
                         s["robot_max_tilt_deg"], 1000 * max(0.0, s["wheel_lift_max_m"]),
                         1000 * s["ground_lost_window_max_m"], 1000 * s["wheel_slip_max_m"],
                         "; a robot " + " and ".join(s["physical_failures"]) if s["physical_failures"] else ""))
    if s.get("trajectory_rms_orientation_error_deg") is not None:  # [[trajectory]] (issue 16)
        lines.append("  trajectory: orientation error RMS %.2f, max %.2f deg; yaw error RMS %.2f, max %.2f "
                     "deg; centre height error RMS %.1f, max %.1f mm; waypoints reached after %s; time to "
                     "each (from the one before's time) %s" % (
                         s["trajectory_rms_orientation_error_deg"], s["trajectory_max_orientation_error_deg"],
                         s["trajectory_rms_yaw_error_deg"], s["trajectory_max_yaw_error_deg"],
                         1000 * s["trajectory_rms_height_error_m"], 1000 * s["trajectory_max_height_error_m"],
                         ", ".join(sec(v) for v in s["trajectory_waypoint_reached_s"]),
                         ", ".join(sec(v) for v in s["trajectory_waypoint_time_s"])))
    if s.get("min_load_overhead_clearance_m") is not None:
        lines.append("  load's closest approach to an obstacle overhead: %.3f m" % s["min_load_overhead_clearance_m"])
    route = run.route
    if route is not None:
        lines.append("  route: planned, %.2f m round %d obstacle(s) too wide to pass under the load%s"
                     % (route.length_m, route.routed,
                        ": " + "; ".join(route.routed_names) if route.routed_names else ""))
    lines += ["  why: " + e for e in explain_all(s["failures"] + s.get("physical_failures", []))]
    lines += ["  note: " + n for n in s["failure_notes"]]  # what ended the run early, if anything
    for n in run.start.notes:
        lines.append("  note: " + n)
    return "\n".join(lines)


def jacobian_conditions(run, every=25):
    """Condition numbers of the classical Jacobians J1, J2 (Eq. 1-2) along a recorded run,
    sampled every `every` ticks: {"J1": {"start", "end", "max"}, "J2": {...}}."""
    from sim_harness.worlds import cspace
    g = run.scenario.geometry
    tr = run.trace
    picks = list(range(0, len(tr.t), every))
    if picks[-1] != len(tr.t) - 1:
        picks.append(len(tr.t) - 1)
    conds = []
    for k in picks:
        a = tr.agents[k]
        n = tr.nodes[k]
        c = cspace.pack([(a[2 * i], a[2 * i + 1]) for i in range(6)],
                        [(n[3 * j], n[3 * j + 1], n[3 * j + 2]) for j in range(3)])
        conds.append(cspace.condition_numbers(c, g))
    return {key: {"start": conds[0][key], "end": conds[-1][key], "max": max(x[key] for x in conds)}
            for key in ("J1", "J2")}


ROD_SOURCES = {
    "mujoco": "MuJoCo's own constraint forces (efc_force of each rod's connect, on its axis)",
    "statics": "the statics at the kinematic world's posture (statics.py)",
}


def _statics_at(g, body, a, n):
    """The 6 axial rod forces [N] (+ compression) of a recorded posture; nan where unbounded."""
    from sim_harness.worlds import statics
    ax, ay = list(a[0::2]), list(a[1::2])
    nx, ny, nz = list(n[0::3]), list(n[1::3]), list(n[2::3])
    f = statics.fast_forces(ax, ay, nx, ny, nz, g, body)
    if f is not None:
        return tuple(f)
    import numpy as np
    st = statics.solve(np.column_stack([ax, ay]), np.column_stack([nx, ny, nz]), g, body)
    return (float("nan"),) * 6 if st.unbounded else tuple(float(v) for v in st.forces_n)


def rod_force_series(run):
    """Each rod's axial force [N] against time, compression positive (as statics.py), of a
    recorded run: {"t": [s], "forces": [(f0..f5)], "source": "mujoco" | "statics", "label",
    "statics_t", "statics": [(f0..f5)]}. A world that computes its own rod forces (MuJoCo:
    runner.Trace.rods, at metrics.STATICS_HZ) gives "forces" and, beside them at the same ticks,
    the statics at its posture ("statics"); the kinematic world gives the statics at its posture
    every tick (and no second series). nan where a posture is singular (unbounded forces)."""
    tr, sc = run.trace, run.scenario
    g, body = sc.geometry, sc.body_params()
    out = {"t": [], "forces": [], "statics_t": [], "statics": []}
    if tr.rods:
        out["source"] = "mujoco"
        index = {t: k for k, t in enumerate(tr.t)}
        for t, f in tr.rods:
            out["t"].append(t)
            out["forces"].append(f)
            k = index.get(t)
            if k is not None:
                out["statics_t"].append(t)
                out["statics"].append(_statics_at(g, body, tr.agents[k], tr.nodes[k]))
    else:
        out["source"] = "statics"
        for t, a, n in zip(tr.t, tr.agents, tr.nodes):
            out["t"].append(t)
            out["forces"].append(_statics_at(g, body, a, n))
    out["label"] = ROD_SOURCES[out["source"]]
    return out
