"""Figures: a run (top view with paths, obstacles, goal and the load; tilt versus time with the
times that matter marked) and the histogram of a Monte-Carlo study's time to first get below
2 degrees (the paper's Fig. 9).

Words: "first below" is the first tick at which the tilt is under TILT_BOUND_DEG; "settle" (and
"stays below") is the time after which it stays under it to the end of the run
(metrics.Metrics.settle_s). docs/RESULTS.md, "Two times"."""

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle, Patch, Polygon  # noqa: E402
from matplotlib.ticker import FuncFormatter, MaxNLocator  # noqa: E402

from shared_algo.params import N_AGENTS, side_of  # noqa: E402
from shared_algo.sensing import inside_polygon, nearest_on_polygon  # noqa: E402
from sim_harness.metrics import FALL_TILT_DEG, TILT_BOUND_DEG  # noqa: E402

AGENT_COLOURS = ["tab:blue", "tab:cyan", "tab:green", "tab:olive", "tab:purple", "tab:pink"]
OBSTACLE_COLOUR = "tab:red"
FAULTS = ("controller_not_finite",)  # kinds that stop the run where they happen


def _load_triangle(ax, nodes, **kw):
    xs = [nodes[0], nodes[3], nodes[6], nodes[0]]
    ys = [nodes[1], nodes[4], nodes[7], nodes[1]]
    ax.plot(xs, ys, **kw)


def _collides(sc, radius, a):
    for i in range(N_AGENTS):
        xi, yi = a[2 * i], a[2 * i + 1]
        for k in range(i + 1, N_AGENTS):
            if math.hypot(a[2 * k] - xi, a[2 * k + 1] - yi) < 2.0 * radius:
                return True
        for ox, oy, orad in sc.discs:
            if math.hypot(xi - ox, yi - oy) < orad + radius:
                return True
        for poly in sc.polygons:
            qx, qy = nearest_on_polygon(xi, yi, poly)
            if inside_polygon(xi, yi, poly) or math.hypot(xi - qx, yi - qy) < radius:
                return True
    return False


def _falls(tilt, a, n):
    if tilt > FALL_TILT_DEG:
        return True
    cx, cy = (n[0] + n[3] + n[6]) / 3.0, (n[1] + n[4] + n[7]) / 3.0
    for i in range(N_AGENTS):
        j = i >> 1
        ux, uy = n[3 * j] - cx, n[3 * j + 1] - cy
        if side_of(i) * (ux * (a[2 * i + 1] - cy) - uy * (a[2 * i] - cx)) < 0.0:
            return True
    return False


def failure_times(run):
    """[(kind, t [s], how)] for each failure of a recorded run: when it happened, read from the
    trace with the tests metrics.Metrics uses (collision, load_would_fall), the stall detector's
    start (stalled), or the end of the run for the kinds judged there (never below, goal not
    reached, a fault that stopped the run) and those the trace cannot time."""
    m, tr, sc = run.metrics, run.trace, run.scenario
    radius = sc.geometry["agent_radius_m"]
    end = tr.t[-1] if tr.t else m.t_end
    out = []
    for kind in m.failures():
        t, how = end, "at the end of the run"
        if kind == "collision":
            t = next((tt for tt, a in zip(tr.t, tr.agents) if _collides(sc, radius, a)), end)
            how = "first overlap"
        elif kind == "load_would_fall":
            t = next((tt for tt, tl, a, n in zip(tr.t, tr.tilt, tr.agents, tr.nodes) if _falls(tl, a, n)), end)
            how = "first crossing of the Fig. 10 line or tilt over %g deg" % FALL_TILT_DEG
        elif kind == "stalled" and m.stalled_since_s is not None:
            t, how = m.stalled_since_s, "no progress since"
        elif kind in FAULTS or (m.fault is not None and kind == m.fault[0]):
            how = "the run stopped here"
        out.append((kind, t, how))
    return out


class _Nodes:
    """The load of one trace row (x0, y0, z0, ..., z2), as metrics.TrajectoryMetrics.errors
    reads a pack: nx, ny, nz and normal()."""

    def __init__(self, n):
        self.nx = (n[0], n[3], n[6])
        self.ny = (n[1], n[4], n[7])
        self.nz = (n[2], n[5], n[8])

    def normal(self):
        ux, uy, uz = self.nx[1] - self.nx[0], self.ny[1] - self.ny[0], self.nz[1] - self.nz[0]
        vx, vy, vz = self.nx[2] - self.nx[0], self.ny[2] - self.ny[0], self.nz[2] - self.nz[0]
        n = (uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx)
        d = math.sqrt(sum(c * c for c in n)) * (1.0 if n[2] >= 0.0 else -1.0)
        return n[0] / d, n[1] / d, n[2] / d


def tracking_series(run):
    """(t, orientation error [deg], yaw error [deg], height error [mm]) per tick of a recorded run
    with a [[trajectory]] (metrics.TrajectoryMetrics.errors against the pose at each tick)."""
    from sim_harness.metrics import TrajectoryMetrics
    traj = run.scenario.trajectory_plan()
    out = ([], [], [], [])
    for t, n in zip(run.trace.t, run.trace.nodes):
        a, y, h = TrajectoryMetrics.errors(traj.pose_at(t), _Nodes(n))
        for k, v in enumerate((t, a, y, 1000.0 * h)):
            out[k].append(v)
    return out


def _tracking_panel(ax, run):
    """Tracking errors against time, each waypoint's time marked, its time to it in the legend."""
    t, a, y, h = tracking_series(run)
    ax.plot(t, a, color="black", lw=1, label="orientation error (normals) [deg]")
    ax.plot(t, y, color="tab:purple", lw=1, label="yaw error [deg]")
    hz = ax.twinx()
    hz.plot(t, h, color="tab:orange", lw=1)
    hz.set_ylabel("centre height error [mm]", color="tab:orange")
    ax.plot([], [], color="tab:orange", lw=1, label="centre height error [mm] (right axis)")
    times = run.metrics.tracking.time
    for k, tw in enumerate(run.metrics.tracking.wp_t):
        took = times[k]
        ax.axvline(tw, color="grey", ls=":", lw=1,
                   label="waypoints (dotted); time to each: %s s" % ", ".join(
                       "-" if v is None else "%.2f" % v for v in times) if k == 0 else None)
        if took is not None:
            ax.plot([run.metrics.tracking.wp_from[k] + took], [0.0], marker="v", color="tab:green", ls="none",
                    label="a waypoint's pose reached (within 2 deg, 1 cm high, goal.tol_m on the floor)"
                    if k == 0 else None)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("angle error [deg]")
    ax.set_title("tracking the desired pose")
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(alpha=0.3)


def run_figure(run, path):
    """Top view (with the planned route, if any), tilt-versus-time and each rod's axial force
    versus time (rod_panel) of a recorded run, written to `path` (PNG; its "Description" text
    chunk lists the panels' titles). Every mark is in a legend; the tilt panel marks the first
    time below the bound, the time it stays below from, the time the goal is reached, and each
    failure's time. With a [[trajectory]] a fourth panel has the tracking errors against time
    (tracking_series), and the top view the desired centre path and any obstacles overhead
    (hatched)."""
    sc, tr, m = run.scenario, run.trace, run.metrics
    tracking = m.tracking is not None and tr.t
    fig = plt.figure(figsize=(17 if tracking else 12, 8.4))
    grid = fig.add_gridspec(2, 3 if tracking else 2, width_ratios=[1.3, 1, 1] if tracking else [1.3, 1])
    top = fig.add_subplot(grid[:, 0])
    tilt = fig.add_subplot(grid[0, 1])
    rods = fig.add_subplot(grid[1, 1], sharex=tilt)
    if tracking:
        _tracking_panel(fig.add_subplot(grid[:, 2]), run)
    for x, y, r in sc.discs:
        top.add_patch(Circle((x, y), r, color=OBSTACLE_COLOUR, alpha=0.6))
    for poly in sc.polygons:
        top.add_patch(Polygon(poly, closed=True, color=OBSTACLE_COLOUR, alpha=0.6))
    for kind, shape, _ in getattr(sc, "overhead", ()):
        patch = Circle(shape[:2], shape[2]) if kind == "disc" else Polygon(shape, closed=True)
        patch.set(fill=False, hatch="//", edgecolor=OBSTACLE_COLOUR)
        top.add_patch(patch)
    radius = sc.geometry["agent_radius_m"]
    handles = []
    for i in range(6):
        xs = [a[2 * i] for a in tr.agents]
        ys = [a[2 * i + 1] for a in tr.agents]
        h, = top.plot(xs, ys, color=AGENT_COLOURS[i], lw=1, label="agent %d's path" % i)
        handles.append(h)
        top.add_patch(Circle((xs[-1], ys[-1]), radius, fill=False, color=AGENT_COLOURS[i]))
        top.add_patch(Circle((xs[0], ys[0]), radius, fill=False, ls=":", color=AGENT_COLOURS[i]))
    handles.append(Line2D([], [], ls="none", marker="o", ms=9, mfc="none", mec="dimgrey", mew=1,
                          label="agent at start (dotted circle: footprint)"))
    handles.append(Line2D([], [], ls="none", marker="o", ms=9, mfc="none", mec="dimgrey", mew=2,
                          label="agent at end (solid circle)"))
    if sc.discs or sc.polygons:
        handles.append(Patch(color=OBSTACLE_COLOUR, alpha=0.6, label="floor obstacle"))
    if getattr(sc, "overhead", None):
        handles.append(Patch(fill=False, hatch="//", edgecolor=OBSTACLE_COLOUR,
                             label="obstacle overhead (the load must clear it)"))
    if tracking:
        traj = sc.trajectory_plan()
        ts = [traj.rows[0][0] + (traj.end_s() - traj.rows[0][0]) * k / 200.0 for k in range(201)]
        poses = [traj.pose_at(t) for t in ts]
        h, = top.plot([p.x for p in poses], [p.y for p in poses], color="tab:green", lw=3, alpha=0.35,
                      label="desired centre path ([[trajectory]])")
        handles.append(h)
    _load_triangle(top, tr.nodes[0], color="grey", ls=":", lw=1.5)
    handles.append(Line2D([], [], color="grey", ls=":", lw=1.5, label="load at start (triangle of its nodes)"))
    _load_triangle(top, tr.nodes[-1], color="black", lw=2)
    handles.append(Line2D([], [], color="black", lw=2, label="load at end"))
    cx = [(n[0] + n[3] + n[6]) / 3 for n in tr.nodes]
    cy = [(n[1] + n[4] + n[7]) / 3 for n in tr.nodes]
    h, = top.plot(cx, cy, color="black", lw=0.8, ls="--", label="load centre's path")
    handles.append(h)
    route = run.route
    if route is not None and route.routed:
        h, = top.plot([p[0] for p in route.path], [p[1] for p in route.path], color="tab:green", lw=1.5,
                      ls=(0, (1, 2)), label="planned route for the load centre (round %d)" % route.routed)
        handles.append(h)
    gx, gy = m.goal
    h, = top.plot([gx], [gy], marker="*", ms=18, color="tab:green", ls="none", label="goal")
    handles.append(h)
    top.set_aspect("equal")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.set_title("%s: top view" % sc.name)
    # below the axes, never over the start triangle or a path
    top.legend(handles=handles, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3,
               frameon=False)
    top.grid(alpha=0.3)
    tilt.plot(tr.t, tr.tilt, color="black", label="tilt")
    tilt.axhline(TILT_BOUND_DEG, color="tab:red", ls="--", lw=1, label="%g deg bound" % TILT_BOUND_DEG)
    if m.first_below_s is not None:
        tilt.axvline(m.first_below_s, color="tab:green", ls=":", lw=1.2,
                     label="first below %g deg: %.2f s" % (TILT_BOUND_DEG, m.first_below_s))
    if m.settle_s is not None:
        tilt.axvline(m.settle_s, color="tab:blue", ls="-.", lw=1.2,
                     label="stays below %g deg from %.2f s (settled)" % (TILT_BOUND_DEG, m.settle_s))
    else:
        tilt.plot([], [], ls="none", label="never stays below %g deg" % TILT_BOUND_DEG)
    if m.has_goal:
        if m.goal_reached_s is not None:
            tilt.axvline(m.goal_reached_s, color="tab:olive", ls="-", lw=1.5,
                         label="goal reached (within %g cm): %.1f s" % (100 * m.goal_tol, m.goal_reached_s))
        else:
            tilt.plot([], [], ls="none", label="goal not reached (%.2f m short)" % m.goal_error_m)
    for kind, t, how in failure_times(run):
        tilt.axvline(t, color="tab:red", ls="-", lw=2, alpha=0.7,
                     label="FAILED %s: %.2f s (%s)" % (kind, t, how))
    tilt.set_xlabel("time [s]")
    tilt.set_ylabel("tilt of the load normal [deg]")
    tilt.set_title("tilt (%s controller): %s" % (run.controllers[0].name,
                                                 "success" if not m.failures() else "FAILED"))
    tilt.legend(fontsize=7, loc="upper right")
    tilt.grid(alpha=0.3)
    rod_panel(rods, run)
    fails = m.failures()
    if fails:
        from sim_harness.failures import EXPLAIN
        fig.text(0.01, 0.005, "\n".join("%s: %s" % (k, EXPLAIN[k][0]) if k in EXPLAIN else k for k in fails),
                 fontsize=7, color="tab:red", va="bottom", wrap=True)
    fig.tight_layout(rect=(0, 0.03 * len(fails), 1, 1))
    panels = " | ".join(a.get_title() for a in fig.axes)
    fig.savefig(path, dpi=110, metadata={"Description": "panels: " + panels})
    plt.close(fig)
    return path


def rod_panel(ax, run):
    """Each rod's axial force against time on `ax`, compression positive (statics.py), coloured
    as its robot; the source in the title and legend (record.rod_force_series): MuJoCo's own
    constraint forces, with the statics at MuJoCo's posture dashed beside them, or the statics
    at the kinematic world's posture."""
    from sim_harness.record import rod_force_series
    series = rod_force_series(run)
    t = series["t"]
    for i in range(N_AGENTS):
        ax.plot(t, [f[i] for f in series["forces"]], color=AGENT_COLOURS[i], lw=1,
                label="rod %d (robot %d)" % (i, i))
    if series["statics"]:
        for i in range(N_AGENTS):
            ax.plot(series["statics_t"], [f[i] for f in series["statics"]], color=AGENT_COLOURS[i],
                    lw=0.8, ls="--", alpha=0.8)
        ax.plot([], [], color="dimgrey", lw=0.8, ls="--", label="statics at MuJoCo's posture")
    ax.axhline(0.0, color="black", lw=0.8)
    ax.plot([], [], ls="none", label="solid: %s" % ("MuJoCo, efc_force on the rod's axis" if series["source"] == "mujoco"
                                                   else "statics.py at the recorded posture"))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("axial rod force [N], + compression")
    ax.set_title("rod forces: %s" % ("MuJoCo's constraint forces" if series["source"] == "mujoco"
                                     else "statics at the kinematic posture"))
    ax.legend(fontsize=6, loc="best", ncol=3)
    ax.grid(alpha=0.3)
    return series


def first_below_histogram(studies, path, tick_s=0.02, bins=30):
    """Histogram of the time to FIRST get below 2 degrees (the paper's Fig. 9), with each study's
    median as a line. `studies` maps a label to a list of per-trial summaries; bin edges fall
    between whole control ticks of `tick_s`. The y axis counts trials (whole numbers)."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    every = [s["first_below_2deg_s"] for r in studies.values() for s in r if s["first_below_2deg_s"] is not None]
    if every:
        lo, hi = min(every), max(every)
        width = tick_s * max(1, math.ceil((hi - lo) / tick_s / bins))
        first = math.floor(lo / tick_s) * tick_s - tick_s / 2
        bins = [first + k * width for k in range(int((hi - first) / width) + 2)]
    for label, results in studies.items():
        times = [s["first_below_2deg_s"] for s in results if s["first_below_2deg_s"] is not None]
        missed = len(results) - len(times)
        _, _, patches = ax.hist(times, bins=bins, alpha=0.6,
                                label="%s (%d trials%s)" % (label, len(results), ", %d never" % missed if missed else ""))
        if times:
            med = sorted(times)[len(times) // 2] if len(times) % 2 else \
                0.5 * (sorted(times)[len(times) // 2 - 1] + sorted(times)[len(times) // 2])
            ax.axvline(med, color=patches[0].get_facecolor()[:3], ls="--", lw=1.2,
                       label="%s median: %.2f s" % (label, med))
    ax.set_xlabel("time to FIRST get below %g deg [s] (each trial's first tick below)" % TILT_BOUND_DEG)
    ax.set_ylabel("trials")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title("Time to first get below %g deg from a tilted start (Fig. 9)" % TILT_BOUND_DEG)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


settle_histogram = first_below_histogram  # the old name (it always showed the first time below)


def compare_figure(rep, path):
    """`pack compare --plot`: the grid at a glance. One panel per placement; x: height noise,
    y: each cell's median time to first get below 2 deg (log scale); one colour per controller,
    one line style per packet loss; the oracle (the ratios' yardstick) in black and thicker.
    A cell whose median trial never got below is drawn as a hollow triangle at the horizon."""
    placements = list(dict.fromkeys(c["placement"] for c in rep["cells"]))
    losses = sorted(set(c["loss"] for c in rep["cells"]))
    styles = ["-", "--", ":", "-."]
    marks = ["o", "s", "^", "D"]
    palette = ["tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:cyan"]
    others = [c for c in rep["controllers"] if c != "oracle"]
    colours = {c: palette[k % len(palette)] for k, c in enumerate(others)}
    colours["oracle"] = "black"
    horizon = rep["horizon_s"]
    fig, axs = plt.subplots(1, len(placements), figsize=(5.4 * len(placements), 5.2), squeeze=False,
                            sharey=True)
    never = False
    for ax, place in zip(axs[0], placements):
        for c in rep["controllers"]:
            for k, loss in enumerate(losses):
                cells = sorted((x for x in rep["cells"] if x["placement"] == place and x["controller"] == c
                                and x["loss"] == loss), key=lambda x: x["noise_mm"])
                got = [x for x in cells if x["below_2deg_s"]["median"] is not None]
                if got:
                    ax.plot([x["noise_mm"] for x in got], [x["below_2deg_s"]["median"] for x in got],
                            color=colours[c], ls=styles[k % len(styles)], marker=marks[k % len(marks)], ms=5,
                            lw=2.4 if c == "oracle" else 1.4,
                            label="%s, loss %g%s" % (c, loss, " (the ratios' yardstick)" if c == "oracle" else ""))
                missing = [x for x in cells if x["below_2deg_s"]["median"] is None]
                if missing:
                    never = True
                    ax.plot([x["noise_mm"] for x in missing], [horizon] * len(missing), ls="none", marker="^",
                            ms=9, mfc="none", mec=colours[c], mew=1.5)
        ax.set_yscale("log")
        ax.set_xticks(sorted(set(c["noise_mm"] for c in rep["cells"])))
        ax.set_xlabel("height noise, std [mm]")
        ax.set_title("placement %s" % place, fontsize=10)
        ax.grid(alpha=0.3, which="both")
    lo, hi = axs[0, 0].get_ylim()
    ticks = [t for t in (0.1, 0.2, 0.3, 0.5, 1, 2, 3, 5, 10, 20, 50, 100, 200, 500) if lo <= t <= hi]
    for ax in axs[0]:
        ax.set_yticks(ticks, ["%g" % t for t in ticks])
        ax.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
    axs[0, 0].set_ylabel("median time to first get below %g deg [s] (log scale)" % rep["tilt_bound_deg"])
    handles, labels = [], []
    for ax in axs[0]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    if never:
        handles.append(Line2D([], [], ls="none", marker="^", ms=9, mfc="none", mec="dimgrey", mew=1.5))
        labels.append("median trial never below %g deg: drawn at the %g s horizon" % (rep["tilt_bound_deg"], horizon))
    fig.legend(handles, labels, loc="lower center", ncol=min(3, len(handles)), fontsize=7,
               title="controller, packet loss", title_fontsize=7, frameon=False)
    fig.suptitle("pack compare: median time to first get below %g deg per cell (%d trials each, seed %d, %s, "
                 "%g deg start tilt)" % (rep["tilt_bound_deg"], rep["trials"], rep["seed"], rep["preset"],
                                         rep["tilt_deg"]), fontsize=9)
    rows = (len(handles) + 2) // 3
    fig.tight_layout(rect=(0, 0.05 + 0.035 * rows, 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
