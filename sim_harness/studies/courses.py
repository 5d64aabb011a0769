"""`pack courses`: a benchmark of generated obstacle courses (issue 6, section 2).

Course k of a benchmark seeded with `seed` is drawn from random.Random(montecarlo.trial_seed(
seed, k)) alone, so course k is the same whatever the number of courses or workers. The four
families take turns (course k is FAMILIES[k % 4]):

  clutter  small discs (r 0.04-0.10 m) scattered in a 1.6 m wide corridor between start and
           goal at a density (0.75, 1.5, 2.5 discs per m^2 of corridor, in turn), at least
           CLUTTER_GAP_M apart edge to edge (an agent fits between any two)
  narrow   two walls (0.10-0.20 m thick) across the way, a gap 1.3-1.6 m wide (and at least the
           pack's width + 2 * GAP_MARGIN_M), its centre up to 0.15 m off the straight line
  behind   the goal behind one obstacle on the straight line (up to 0.15 m off it): a disc
           (r 0.06-0.25 m) or a short wall (0.2-0.8 m long) across the way; the smaller ones
           fit between two agents (0.24 m apart within a node's pair, about 0.40 m between
           nodes, footprint to footprint) and pass under the load, the larger must be gone round
  past     2-4 obstacles (discs r 0.05-0.15 m or small boxes) beside the straight line, their
           inner edge -0.05..+0.12 m from the edge of the pack's footprint disc (negative: it
           reaches in between the agents, under the load), a two-sided gate at least the pack's
           width + 0.1 m wide

Every course: the paper-sim pack, the load centre starting at (0, 0) tilted 0-10 degrees
(random direction, yaw, spreads 60 +- 15 degrees, headings), the goal 2.5-4 m away in a random
direction, time limit 1.5 * distance / k3 + 10 s. No obstacle within CLEAR_M of the start
footprint or the goal footprint (the disc around the centre holding every agent's footprint:
the start's, and at least the level pack's).

Every run is told its goal along a planned route by default (route "planned", sim_harness.route: a
route for the load centre round the obstacles too wide to pass under the load, the goal each
robot hears moved along it; nothing else changes). `--route straight` tells the robots the goal
itself, the paper's potential fields alone, whose local minimum a wide obstacle with the goal
behind it is.

Success (judge()): the goal reached (load centre within 5 cm) within the time limit, the tilt
never above 5 degrees once levelled (after it first got below 2 degrees, at the latest after
15 s: metrics.CARRY_GRACE_S), no collision (footprint to footprint, agents and obstacles), no
compression-rule (Fig. 10) violation, and the kinematics sound (no constraint violation, branch
jump or blocked move). A run short of the goal is "stalled" when the stall detector of
sim_harness.metrics holds at the end (best goal distance improved by less than 5 cm over the
last 10 s: a local minimum of the potential fields) and "timeout" when the pack was still
making progress.

A run whose pack has collapsed (tilt above the limit once levelled, or the load unable to follow,
and the stall detector holding) is ended there (doomed()): it cannot succeed any more.

A run that did not reach the goal is also diagnosed from its final state (diagnose()): which
agents face an obstacle towards the goal, which are held by it (within BLOCK_CLEAR_M), which of
those sit against the compression-rule barrier ("pinned"), and which nodes have been dragged
down (below half the desired height) by the agents that kept going.
"""

import dataclasses
import math
import os
import random
import statistics
import time

from sim_harness.route import level_footprint_radius, straddle_gap
from shared_algo.params import N_AGENTS, geometry, side_of
from shared_algo.sensing import inside_polygon, nearest_on_polygon
from sim_harness.studies import montecarlo, parallel
from sim_harness import runner
from sim_harness.placement import PlacementError, start_configuration
from sim_harness.scenario import Scenario

FAMILIES = ("clutter", "narrow", "behind", "past")
DENSITIES = (0.75, 1.5, 2.5)   # clutter discs per m^2 of corridor, in turn
CORRIDOR_HALF_M = 0.8          # clutter corridor half-width [m]
CLUTTER_GAP_M = 0.25           # clutter discs at least this far apart, edge to edge [m]
CLEAR_M = 0.15                 # no obstacle this close to the start or goal footprint [m]
GAP_MARGIN_M = 0.12            # a narrow gap is at least the pack width + 2 * this [m]
GOAL_DIST_M = (2.5, 4.0)
TILT_MAX_DEG = 10.0
TIME_FACTOR = 1.5              # time limit = TIME_FACTOR * distance / k3 + TIME_MARGIN_S
TIME_MARGIN_S = 10.0
TILT_LIMIT_DEG = 5.0           # success: tilt never above this once levelled
BLOCK_CLEAR_M = 0.12           # diagnosis: an obstacle this close (footprint edge) holds an agent
BEST_TARGET = 0.95             # the bar for the best controller


class Course:
    """One generated course: index k, family, a Scenario, the drawn parameters (params) and
    the time limit [s] (also the scenario's duration)."""

    def __init__(self, k, family, scenario, params):
        self.k, self.family, self.scenario, self.params = k, family, scenario, params

    @property
    def name(self):
        return self.scenario.name

    @property
    def time_limit_s(self):
        return self.scenario.duration_s


# ---- geometry ----------------------------------------------------------------------------
def obstacle_clearance(x, y, discs, polys):
    """Distance [m] from point (x, y) to the nearest obstacle's edge (negative inside one)."""
    best = math.inf
    for ox, oy, r in discs:
        best = min(best, math.hypot(x - ox, y - oy) - r)
    for poly in polys:
        qx, qy = nearest_on_polygon(x, y, poly)
        d = math.hypot(x - qx, y - qy)
        best = min(best, -d if inside_polygon(x, y, poly) else d)
    return best


def _rect(u0, u1, v0, v1):
    return [(u0, v0), (u1, v0), (u1, v1), (u0, v1)]


def _box(u, v, half_u, half_v, angle=0.0):
    c, s = math.cos(angle), math.sin(angle)
    return [(u + c * a - s * b, v + s * a + c * b)
            for a, b in ((-half_u, -half_v), (half_u, -half_v), (half_u, half_v), (-half_u, half_v))]


def footprint_radius(geometry, ax, ay, cx, cy):
    """Radius [m] of the disc around (cx, cy) holding every agent's footprint."""
    r = geometry["agent_radius_m"]
    return max(math.hypot(ax[i] - cx, ay[i] - cy) for i in range(N_AGENTS)) + r


# ---- generator ---------------------------------------------------------------------------
def course_seed(seed, k):
    """The seed of course k of a benchmark seeded with `seed` (montecarlo.trial_seed)."""
    return montecarlo.trial_seed(seed, k)


def _draw_start(rng, preset, goal_dist):
    """Scenario with a random start (explicit: tilt, its direction, yaw, spreads, headings) and
    its Start; redraws placements that do not assemble."""
    for _ in range(100):
        psi = rng.uniform(-math.pi, math.pi)
        sc = Scenario(preset=preset, centre=(0.0, 0.0),
                      tilt_deg=rng.uniform(0.0, TILT_MAX_DEG),
                      tilt_dir_deg=rng.uniform(0.0, 360.0), yaw_deg=rng.uniform(0.0, 360.0),
                      spread_deg=tuple(60.0 + rng.uniform(-15.0, 15.0) for _ in range(N_AGENTS)),
                      heading_deg=tuple(rng.uniform(-180.0, 180.0) for _ in range(N_AGENTS)),
                      goal=(goal_dist * math.cos(psi), goal_dist * math.sin(psi)), goal_tol_m=0.05)
        try:
            return sc, start_configuration(sc, random.Random(0)), psi
        except PlacementError:
            continue
    raise PlacementError("no valid start in 100 draws")


def _clutter(rng, L, ok, j):
    density = DENSITIES[j % len(DENSITIES)]
    want = int(round(density * L * 2 * CORRIDOR_HALF_M))
    discs = []
    for _ in range(200 * max(1, want)):
        if len(discs) >= want:
            break
        r = rng.uniform(0.04, 0.10)
        d = (rng.uniform(0.0, L), rng.uniform(-CORRIDOR_HALF_M, CORRIDOR_HALF_M), r)
        if not ok(discs=[d]):
            continue
        if all(math.hypot(d[0] - e[0], d[1] - e[1]) - d[2] - e[2] >= CLUTTER_GAP_M for e in discs):
            discs.append(d)
    return discs, [], {"density_per_m2": density, "discs": len(discs)}


def _narrow(rng, L, ok, width):
    lo = max(1.3, width + 2 * GAP_MARGIN_M)
    for _ in range(200):
        gap = rng.uniform(lo, max(lo, 1.6))
        off = rng.uniform(-0.15, 0.15)
        th = rng.uniform(0.10, 0.20)
        u = rng.uniform(0.4 * L, 0.6 * L)
        lens = (rng.uniform(1.5, 2.5), rng.uniform(1.5, 2.5))
        polys = [_rect(u - th / 2, u + th / 2, off + gap / 2, off + gap / 2 + lens[0]),
                 _rect(u - th / 2, u + th / 2, off - gap / 2 - lens[1], off - gap / 2)]
        if ok(polys=polys):
            return [], polys, {"gap_m": gap, "gap_offset_m": off, "wall_at_m": u}
    raise PlacementError("narrow: no wall placement clears the start and goal")


def _behind(rng, L, ok, goal_fp):
    for _ in range(200):
        off = rng.uniform(-0.15, 0.15)
        back = rng.uniform(0.0, 0.5)
        if rng.random() < 0.5:
            r = rng.uniform(0.06, 0.25)
            u = L - goal_fp - CLEAR_M - r - back
            discs, polys, what = [(u, off, r)], [], {"disc_r_m": r, "width_m": 2 * r}
        else:
            length, th = rng.uniform(0.2, 0.8), rng.uniform(0.05, 0.12)
            u = L - goal_fp - CLEAR_M - th / 2 - back
            discs, polys = [], [_rect(u - th / 2, u + th / 2, off - length / 2, off + length / 2)]
            what = {"wall_m": length, "width_m": length}
        if u > 0.5 * L and ok(discs=discs, polys=polys):
            what.update(offset_m=off, at_m=u)
            return discs, polys, what
    raise PlacementError("behind: no obstacle placement clears the start and goal")


def _past(rng, L, ok, fp):
    n = rng.randint(2, 4)
    discs, polys, gates = [], [], []
    for _ in range(200 * n):
        if len(gates) >= n:
            break
        u = rng.uniform(0.0, L)
        sides = rng.choice(((1,), (-1,), (1, -1)))
        gs = [rng.uniform(-0.05, 0.12) for _ in sides]
        if len(sides) == 2 and gs[0] + gs[1] < 0.10:
            continue
        new_d, new_p = [], []
        for s, g in zip(sides, gs):
            if rng.random() < 0.5:
                r = rng.uniform(0.05, 0.15)
                new_d.append((u, s * (fp + g + r), r))
            else:
                hu, hv = rng.uniform(0.05, 0.15), rng.uniform(0.05, 0.15)
                new_p.append(_box(u, s * (fp + g + hv), hu, hv))
        if not ok(discs=new_d, polys=new_p):
            continue
        # keep gates apart along the way: at least an agent's passage between them
        if any(abs(u - w) < 0.35 for w, _ in gates):
            continue
        discs += new_d
        polys += new_p
        gates.append((u, [round(g, 3) for g in gs]))
    gates.sort()
    return discs, polys, {"gates": len(gates), "inner_gap_m": [g for _, g in gates]}


def make_course(k, seed=1, preset="paper-sim", gains=None):
    """Course k of the benchmark seeded with `seed`; gains: controller parameters over the
    defaults (the time limit follows their goal speed k3)."""
    family = FAMILIES[k % len(FAMILIES)]
    j = k // len(FAMILIES)  # this family's occurrence number
    cs = course_seed(seed, k)
    rng = random.Random(cs)
    L = rng.uniform(*GOAL_DIST_M)
    sc, start, psi = _draw_start(rng, preset, L)
    g = sc.geometry
    fp_start = footprint_radius(g, start.ax, start.ay, 0.0, 0.0)
    fp_goal = max(fp_start, level_footprint_radius(g))
    c, s = math.cos(psi), math.sin(psi)

    def world(pt):  # course frame (u along start -> goal, v to its left) -> world
        return (c * pt[0] - s * pt[1], s * pt[0] + c * pt[1])

    gx, gy = sc.goal
    r_agent = g["agent_radius_m"]

    def ok(discs=(), polys=()):
        wd = [world(d[:2]) + (d[2],) for d in discs]
        wp = [[world(p) for p in poly] for poly in polys]
        if obstacle_clearance(0.0, 0.0, wd, wp) < fp_start + CLEAR_M:
            return False
        if obstacle_clearance(gx, gy, wd, wp) < fp_goal + CLEAR_M:
            return False
        return all(obstacle_clearance(start.ax[i], start.ay[i], wd, wp) >= r_agent + CLEAR_M
                   for i in range(N_AGENTS))

    if family == "clutter":
        discs, polys, params = _clutter(rng, L, ok, j)
    elif family == "narrow":
        discs, polys, params = _narrow(rng, L, ok, 2 * fp_start)
    elif family == "behind":
        discs, polys, params = _behind(rng, L, ok, fp_goal)
    else:
        discs, polys, params = _past(rng, L, ok, fp_start)
    sc.discs = [world(d[:2]) + (d[2],) for d in discs]
    sc.polygons = [[world(p) for p in poly] for poly in polys]
    sc.name = "course-%02d-%s" % (k, family)
    sc.seed = cs % (2 ** 31)
    sc.gains.update(gains or {})
    k3 = sc.controller_params()["k3"]
    sc.duration_s = round(TIME_FACTOR * L / k3 + TIME_MARGIN_S, 1)
    params = dict(params, goal_dist_m=L, tilt_deg=sc.tilt_deg, footprint_m=fp_start)
    if family == "behind":
        params["fits_under"] = params["width_m"] <= straddle_gap(g)
    return Course(k, family, sc, params)


def generate(n=20, seed=1, preset="paper-sim", gains=None):
    """Courses 0..n-1 of the benchmark seeded with `seed`."""
    return [make_course(k, seed, preset, gains) for k in range(n)]


# ---- judging -----------------------------------------------------------------------------
def judge(s, time_limit_s=None):
    """Reasons a course run failed ([] on success), from its metrics summary `s`."""
    out = []
    if s["min_agent_clearance_m"] < 0.0 or (s["min_obstacle_clearance_m"] is not None
                                            and s["min_obstacle_clearance_m"] < 0.0):
        out.append("collision")
    if s["carry_max_tilt_deg"] > TILT_LIMIT_DEG:
        out.append("tilt")
    if s["compression_violations"]:
        out.append("compression")
    for f in ("constraint_violation", "branch_jump", "load_could_not_follow"):
        if f in s["failures"]:
            out.append(f)
    t = s["time_to_goal_s"]
    if t is None or (time_limit_s is not None and t > time_limit_s + 1e-9):
        out.append("stalled" if s["stalled"] else "timeout")
    return out


def diagnose(sc, pack, params, sensor_range=None):
    """What holds a pack that did not reach the goal, from its final state: a dict with the
    mode and the agents and nodes behind it. An agent "faces" an obstacle when the nearest
    point of one it can see (within the sensor range) lies towards the goal (cosine > 0.3),
    it is "held" when that obstacle is also within BLOCK_CLEAR_M of its footprint, and "pinned"
    when it is held and closer than compression_margin to its Fig. 10 line (the barrier stops
    it sliding round the obstacle on the inner side). A node is "dragged" when it has sunk below
    half the desired height (its rods stretched towards horizontal by the agents that kept
    going). Modes, the first that applies: pinned_dragged, held_dragged, dragged, pinned,
    minimum_wall / minimum_disc (a local minimum facing that kind of obstacle, the load still
    up), agents (jammed footprint to footprint within 5 cm), open (nothing in sight)."""
    rng = sc.sensor_range_m if sensor_range is None else sensor_range
    cx = sum(pack.nx) / 3.0
    cy = sum(pack.ny) / 3.0
    gx, gy = sc.goal[0] - cx, sc.goal[1] - cy
    gd = math.hypot(gx, gy) or 1.0
    gx, gy = gx / gd, gy / gd
    r = params["agent_radius"]
    margin = params["compression_margin"]
    facing, held, pinned = [], [], []
    kinds = {"wall": 0, "disc": 0}
    near_agents = 0
    for i in range(N_AGENTS):
        x, y = pack.ax[i], pack.ay[i]
        # the nearest obstacle towards the goal within sensor range
        best, kind = math.inf, None
        points = [(math.hypot(x - ox, y - oy) - orad, ox, oy, "disc") for ox, oy, orad in sc.discs]
        for poly in sc.polygons:
            qx, qy = nearest_on_polygon(x, y, poly)
            points.append((math.hypot(x - qx, y - qy), qx, qy, "wall"))
        for d, qx, qy, what in points:
            dd = math.hypot(qx - x, qy - y) or 1.0
            if d <= rng and ((qx - x) * gx + (qy - y) * gy) / dd > 0.3 and d < best:
                best, kind = d, what
        for k in range(N_AGENTS):
            if k != i and math.hypot(x - pack.ax[k], y - pack.ay[k]) - 2 * r < 0.05:
                near_agents += 1
                break
        if kind is None:
            continue
        facing.append(i)
        kinds[kind] += 1
        if best - r < BLOCK_CLEAR_M:
            held.append(i)
            j = i >> 1
            ux, uy = pack.nx[j] - cx, pack.ny[j] - cy
            ud = math.hypot(ux, uy) or 1.0
            nx, ny = -side_of(i) * uy / ud, side_of(i) * ux / ud
            if (x - cx) * nx + (y - cy) * ny < margin:
                pinned.append(i)
    z_d = params["node_z"]
    dragged = [j for j in range(3) if pack.nz[j] < 0.5 * z_d]
    kind = "wall" if kinds["wall"] >= kinds["disc"] else "disc"
    if dragged:
        mode = "pinned_dragged" if pinned else "held_dragged" if held else "dragged"
    elif pinned:
        mode = "pinned"
    elif facing:
        mode = "minimum_" + kind
    elif near_agents:
        mode = "agents"
    else:
        mode = "open"
    return {"mode": mode, "facing": facing, "held": held, "pinned": pinned, "dragged_nodes": dragged,
            "lowest_node_z_m": min(pack.nz), "obstacle": kind if facing else None,
            "agents_close": near_agents, "goal_dist_m": gd, "tilt_deg": pack.tilt_deg()}


# ---- running -----------------------------------------------------------------------------
def doomed(mt):
    """Whether a run's pack has collapsed (runner.run's stop): its tilt has been above the
    limit once levelled or the load could not follow the agents (a corner dragged down), and
    the stall detector holds. Such a run cannot succeed any more and would only sit until the
    time limit, so it is ended there; its figures are those of that moment."""
    if mt.stalled_since_s is None:
        return False
    return mt.carry_max_tilt_deg > TILT_LIMIT_DEG or mt.blocked_ticks > 0


def run_course(args):
    """One run: (k, course, controller[, world]) -> (k, controller, result dict). world:
    runner.run's ("kinematic" when absent)."""
    k, course, name = args[:3]
    world = args[3] if len(args) > 3 else "kinematic"
    t0 = time.perf_counter()
    r = runner.run(course.scenario, controller=name, record=False, stop=doomed, world=world)
    out = result(course, r, name)
    out["wall_s"] = time.perf_counter() - t0
    return k, name, out


def result(course, run, name=None):
    """The result row of a finished runner.Run of `course`: success, reasons (judge()), the
    figures, and for a run that did not reach the goal the diagnosis of its final state."""
    sc = course.scenario
    s = run.metrics.summary()
    reasons = judge(s, course.time_limit_s)
    out = {
        "course": course.name, "k": course.k, "family": course.family,
        "controller": name or run.controllers[0].name,
        "success": not reasons, "reasons": reasons, "time_limit_s": course.time_limit_s,
        "time_to_goal_s": s["time_to_goal_s"], "goal_error_m": s["goal_error_m"],
        "max_tilt_deg": s["max_tilt_deg"], "carry_max_tilt_deg": s["carry_max_tilt_deg"],
        "first_below_2deg_s": s["first_below_2deg_s"],
        "min_agent_clearance_m": s["min_agent_clearance_m"],
        "min_obstacle_clearance_m": s["min_obstacle_clearance_m"],
        "compression_violations": s["compression_violations"],
        "stalled": s["stalled"], "stalled_since_s": s["stalled_since_s"], "stalls": s["stalls"],
        "first_stall_s": s["first_stall_s"], "blocked_ticks": s["blocked_ticks"],
        "physical_failures": s["physical_failures"],  # tipped / slid, beside reasons
        "params": course.params,
    }
    if "statics_physical_failures" in s:  # MuJoCo: its contacts' verdict above, the statics' here
        for k in ("statics_physical_failures", "robot_max_tilt_deg", "ground_lost_window_max_m",
                  "wheel_slip_max_m", "mujoco_first_slide_s", "mujoco_rod_max_compression_n"):
            out[k] = s[k]
    if s["time_to_goal_s"] is None:
        out["diagnosis"] = diagnose(sc, run.start.pack, sc.controller_params())
    return out


def _median(v):
    return statistics.median(v) if v else None


def _min(v):
    v = [x for x in v if x is not None]
    return min(v) if v else None


def group_figures(rows):
    """Success rate, failures by reason, median time to goal, max tilt, min clearances."""
    n = len(rows)
    reasons, modes = {}, {}
    for r in rows:
        for f in r["reasons"]:
            reasons[f] = reasons.get(f, 0) + 1
        if "diagnosis" in r:
            m = r["diagnosis"]["mode"]
            modes[m] = modes.get(m, 0) + 1
    times = [r["time_to_goal_s"] for r in rows if r["success"]]
    return {
        "courses": n,
        "successes": sum(1 for r in rows if r["success"]),
        "success_rate": sum(1 for r in rows if r["success"]) / n if n else None,
        # issue 15 part 4: the same with a robot that tips or slides counted as a failure
        "physical_failure_runs": sum(1 for r in rows if r.get("physical_failures")),
        "successes_counting_physical": sum(1 for r in rows if r["success"] and not r.get("physical_failures")),
        "failures": reasons,
        "stuck_modes": modes,
        "median_time_to_goal_s": _median(times),
        "median_time_ratio": _median([r["time_to_goal_s"] / r["time_limit_s"] for r in rows if r["success"]]),
        "max_tilt_deg": max((r["max_tilt_deg"] for r in rows), default=None),
        "max_carry_tilt_deg": max((r["carry_max_tilt_deg"] for r in rows), default=None),
        "min_agent_clearance_m": _min([r["min_agent_clearance_m"] for r in rows]),
        "min_obstacle_clearance_m": _min([r["min_obstacle_clearance_m"] for r in rows]),
    }


def run_benchmark(controllers, n=20, seed=1, workers=None, preset="paper-sim", progress=False, limit_s=None,
                  route="planned", params=None, engine=None, journal=None, world="kinematic"):
    """Every controller on courses 0..n-1; returns the report dict (per-run rows included).
    Deterministic on any worker count (each run depends only on its course and controller).
    limit_s caps every course's time limit (quick looks: what needs longer fails on time).
    route: "planned" (the robots head along sim_harness.route's route round obstacles too wide to
    pass under the load) or "straight" (the goal itself: the paper's fields alone). params:
    controller parameters over the defaults, as a scenario's [controller] table. engine: a cluster
    engine instead of the built-in pool; journal: a parallel.Journal (every run appended to it as
    it finishes, those already there not run again). world: runner.run's ("kinematic" or
    "mujoco"): the same courses in either."""
    if world not in runner.WORLDS:
        raise ValueError("world: %r (known: %s)" % (world, ", ".join(runner.WORLDS)))
    workers = engine.workers if engine is not None else (workers or os.cpu_count() or 1)
    courses = generate(n, seed, preset, params)  # params: the controllers' (not a family's)
    for c in courses:
        c.scenario = dataclasses.replace(c.scenario, route=route)
        if limit_s is not None:
            c.scenario = dataclasses.replace(c.scenario, duration_s=min(c.scenario.duration_s, limit_s))
    extra = () if world == "kinematic" else (world,)  # kinematic: the jobs and tag as before
    jobs = [(k, c, name) + extra for name in controllers for k, c in enumerate(courses)]
    rows = {}
    t0 = time.perf_counter()
    study = None if journal is None else journal.study(montecarlo.study_tag(
        "courses", seed, preset, route, limit_s, sorted((params or {}).items()), *extra))
    for k, name, out in parallel.imap(run_course, jobs, workers, progress, desc="courses", unit="run", chunksize=1,
                                      engine=engine, journal=study, key=lambda job: [job[0], job[2]]):
        rows[(name, k)] = out
    wall = time.perf_counter() - t0
    runs = [rows[(name, k)] for name in controllers for k in range(n)]
    per = {}
    for name in controllers:
        mine = [r for r in runs if r["controller"] == name]
        behind = [r for r in mine if r["family"] == "behind"]
        per[name] = dict(group_figures(mine), families={
            f: group_figures([r for r in mine if r["family"] == f]) for f in FAMILIES},
            behind_split={"fits_under": group_figures([r for r in behind if r["params"]["fits_under"]]),
                          "go_round": group_figures([r for r in behind if not r["params"]["fits_under"]])})
    best = max(controllers, key=lambda c: per[c]["success_rate"])
    return {
        "courses": n, "seed": seed, "preset": preset, "controllers": list(controllers), "route": route,
        "world": world,
        "params": dict(params or {}),
        "families": {f: sum(1 for c in courses if c.family == f) for f in FAMILIES},
        "criteria": {"goal_tol_m": 0.05, "time_limit": "%.1f * distance / k3 + %.0f s" % (TIME_FACTOR, TIME_MARGIN_S),
                     "tilt_limit_deg": TILT_LIMIT_DEG, "stall": "best goal distance improves < 5 cm in 10 s"},
        "per_controller": per, "best": best, "best_success_rate": per[best]["success_rate"],
        "meets_95": per[best]["success_rate"] >= BEST_TARGET,
        "paper_lab_reference": {"runs": 15, "reached": 12, "rate": 0.8},
        "limit_s": limit_s, "workers": workers, "wall_s": wall,
        "runs": runs, **parallel.describe(engine, workers),
    }


# ---- report text -------------------------------------------------------------------------
def _fmt(v, f="%.1f"):
    return "-" if v is None else f % v


def _reasons(d):
    return ", ".join("%s %d" % (k, v) for k, v in sorted(d.items(), key=lambda kv: (-kv[1], kv[0]))) or "none"


def table(rep):
    """The report as text: one block per controller, a row per family and the total."""
    lines = []
    head = "%-9s %7s %8s %8s %9s %9s %9s  %s" % ("family", "success", "t_goal", "max_tilt", "carry_tilt",
                                                 "clr_agent", "clr_obst", "failures (stuck modes)")
    for name in rep["controllers"]:
        p = rep["per_controller"][name]
        lines.append("%s, route %s: %d of %d courses (%.0f%%)" % (name, rep["route"], p["successes"], p["courses"],
                                                               100 * p["success_rate"]))
        if "successes_counting_physical" in p:  # a robot that tipped or slid counted a failure too
            lines.append("  with a robot that tipped or slid counted a failure (%s): %d of %d (%.0f%%)" % (
                "MuJoCo's contacts" if rep.get("world") == "mujoco" else "the statics",
                p["successes_counting_physical"], p["courses"],
                100.0 * p["successes_counting_physical"] / max(1, p["courses"])))
        lines.append("  " + head)
        rows = []
        for f, g in p["families"].items():
            rows.append((f, g))
            if f == "behind" and "behind_split" in p:
                rows += [(" under", p["behind_split"]["fits_under"]),
                         (" round", p["behind_split"]["go_round"])]
        for f, g in rows + [("all", p)]:
            if not g["courses"]:
                continue
            lines.append("  %-9s %3d/%-3d %7s s %7s %9s %9s %9s  %s%s" % (
                f, g["successes"], g["courses"], _fmt(g["median_time_to_goal_s"]),
                _fmt(g["max_tilt_deg"]), _fmt(g["max_carry_tilt_deg"], "%.2f"),
                _fmt(g["min_agent_clearance_m"], "%.3f"), _fmt(g["min_obstacle_clearance_m"], "%.3f"),
                _reasons(g["failures"]), " (%s)" % _reasons(g["stuck_modes"]) if g["stuck_modes"] else ""))
    lines.append("behind: under = the obstacle fits between a node's two agents (at most %.2f m across), "
                 "round = the pack must go round it" % straddle_gap(geometry(rep["preset"])))
    lines.append("best: %s %.0f%% (target 95%%: %s); the paper's lab: 12 of 15 (80%%); wall %.1f s on %d workers"
                 % (rep["best"], 100 * rep["best_success_rate"], "met" if rep["meets_95"] else "NOT met",
                    rep["wall_s"], rep["workers"]))
    return "\n".join(lines)


# ---- the command (pack courses) ----------------------------------------------------------
def controller_names():
    """The controllers a course can run: the robots' (the host-only oracles have no goal or
    obstacle terms)."""
    from shared_algo.controller import CONTROLLERS
    return sorted(CONTROLLERS)


def to_toml(course):
    """A course as a scenario file that scenario.load() reads back to the same Scenario."""
    sc = course.scenario

    def num(v):
        return repr(float(v))

    def vec(v):
        return "[" + ", ".join(num(x) for x in v) + "]"

    out = ["# generated by pack courses: course %d (%s) of seed-derived %d" % (course.k, course.family, sc.seed),
           'name = "%s"' % sc.name, 'description = "%s course, time limit %.1f s"' % (course.family, sc.duration_s),
           'preset = "%s"' % sc.preset, "seed = %d" % sc.seed, "", "[start]",
           "centre = %s" % vec(sc.centre), "tilt_deg = %s" % num(sc.tilt_deg),
           "tilt_dir_deg = %s" % num(sc.tilt_dir_deg), "yaw_deg = %s" % num(sc.yaw_deg),
           "spread_deg = %s" % vec(sc.spread_deg), "heading_deg = %s" % vec(sc.heading_deg), "",
           "[goal]", "xy = %s" % vec(sc.goal), "tol_m = %s" % num(sc.goal_tol_m), 'route = "%s"' % sc.route, ""]
    for d in sc.discs:
        out += ["[[obstacles]]", "disc = %s" % vec(d), ""]
    for p in sc.polygons:
        out += ["[[obstacles]]", "polygon = [" + ", ".join(vec(v) for v in p) + "]", ""]
    out += ["[sim]", "duration_s = %s" % num(sc.duration_s), "rate_hz = %s" % num(sc.rate_hz),
            "sensor_range_m = %s" % num(sc.sensor_range_m), ""]
    if sc.gains:
        out += ["[controller]"] + ["%s = %s" % (k, num(v)) for k, v in sorted(sc.gains.items())] + [""]
    return "\n".join(out)
