"""What a run is judged by: tilt of the load normal over time, time to first get below the
tilt bound and time after which it stays below, node height errors, closest agent-agent and
agent-obstacle clearances, compression-rule (Fig. 10) violations, constraint residual, node
jumps (an independent check that the load never changed assembly branch), goal error.

With a goal, also: the first time the load centre is within the goal tolerance, the largest tilt
once the load has been levelled (after it first got below the tilt bound, or after
CARRY_GRACE_S at the latest), and a stall detector for the potential field's local minima: the
pack is stalled while its best goal distance so far has improved by less than STALL_PROGRESS_M
over the last STALL_WINDOW_S and the goal is not reached. A run that ends short of the goal
while stalled fails with "stalled"; one still making progress with "goal_not_reached"."""

import collections
import math
import statistics

from shared_algo.params import N_AGENTS, side_of
from shared_algo.sensing import inside_polygon, nearest_on_polygon
from sim_harness.worlds.statics import RodWatch

TILT_BOUND_DEG = 2.0       # Section VI.A: "an angle under 2 degrees"
RESIDUAL_BOUND_M = 1e-9    # worst constraint residual allowed after any step
FALL_TILT_DEG = 30.0       # beyond this the load is taken to have slid off
STALL_WINDOW_S = 10.0      # stall detector: sliding window [s] ...
STALL_PROGRESS_M = 0.05    # ... in which the best goal distance must improve by this much [m]
CARRY_GRACE_S = 15.0       # carry tilt counts from the first time below the bound, at most this late [s]
STATICS_HZ = 10.0          # rod forces and robot margins are solved at this rate (every k-th tick)


def crossing(before, after, bound=TILT_BOUND_DEG):
    """Time the tilt crossed `bound` between two ticks (t, tilt), linear between them [s]."""
    (t0, a), (t1, b) = before, after
    return t0 + (t1 - t0) * (a - bound) / (a - b)


class Metrics:
    def __init__(self, sc, geometry, goal):
        self.goal = goal
        self.has_goal = sc.goal is not None
        self.goal_tol = sc.goal_tol_m
        self.discs = sc.discs
        self.polys = sc.polygons
        self.radius = geometry["agent_radius_m"]
        self.node_z = sc.controller_params()["node_z"]
        self.dt = 1.0 / sc.rate_hz
        self.first_below_s = None   # first time tilt < bound [s]
        self.crossed_below_s = None  # when the tilt crossed the bound, between those ticks [s]
        self._last = None            # (t, tilt) of the tick before
        self.last_above_s = None    # last time tilt >= bound [s]
        self.max_tilt_deg = 0.0
        self.min_agent_clearance_m = math.inf
        self.min_obstacle_clearance_m = math.inf
        self.compression_violations = 0  # agent-ticks on the wrong side of the Fig. 10 line
        self.max_residual_m = 0.0
        self.blocked_ticks = 0
        self.node_jumps = 0
        self.travel_m = [0.0] * N_AGENTS
        self._prev = None
        self.t_end = 0.0
        # goal progress and the stall detector (a scenario may set stall_window_s, stall_progress_m)
        self.stall_window_s = getattr(sc, "stall_window_s", STALL_WINDOW_S)
        self.stall_progress_m = getattr(sc, "stall_progress_m", STALL_PROGRESS_M)
        self.goal_reached_s = None    # first time the centre is within goal_tol [s]
        self.best_goal_m = math.inf   # closest the centre has come to the goal [m]
        self.stalls = 0               # stall episodes
        self.first_stall_s = None     # when the first stall was detected [s]
        self.stalled_since_s = None   # while stalled: start of the window without progress [s]
        self._window = collections.deque(maxlen=max(1, int(round(self.stall_window_s * sc.rate_hz))) + 1)
        self.carry_max_tilt_deg = 0.0  # largest tilt once levelled [deg]
        self.fault = None  # (failure, note): what ended the run early (runner: a controller fault)
        self.ground = None  # finish(): a world's own figures of its robots' ground (MuJoCo) ...
        self.world_physical = None  # ... and its tipped / slid verdicts
        self.residual_bound_m = RESIDUAL_BOUND_M
        # rod forces, tipping and sliding (sim_harness.worlds.statics), at about STATICS_HZ
        body = sc.body_params() if hasattr(sc, "body_params") else None
        # the desired pose over time ([[trajectory]]): tracking errors (TrajectoryMetrics)
        traj = sc.trajectory_plan() if getattr(sc, "trajectory", None) else None
        self.tracking = None if traj is None else TrajectoryMetrics(traj, sc.goal_tol_m)
        # obstacles overhead (sim_harness.overhead): the load's clearance to them
        self.overhead = None
        if getattr(sc, "overhead", None):
            from sim_harness.overhead import OverheadWatch
            self.overhead = OverheadWatch(sc.overhead)
        self.rods = None if body is None else RodWatch(
            geometry, body, stride=max(1, int(round(sc.rate_hz / STATICS_HZ))), dt=self.dt)

    def observe(self, t, tilt, pack, frac):
        if self._last is None:  # a world with soft constraints (MuJoCo) says how soft
            self.residual_bound_m = getattr(pack, "residual_bound_m", RESIDUAL_BOUND_M)
        if tilt < TILT_BOUND_DEG:
            if self.first_below_s is None:
                self.first_below_s = t
                self.crossed_below_s = t if self._last is None else crossing(self._last, (t, tilt))
        else:
            self.last_above_s = t
        self._last = (t, tilt)
        if tilt > self.max_tilt_deg:
            self.max_tilt_deg = tilt
        if (self.first_below_s is not None or t >= CARRY_GRACE_S) and tilt > self.carry_max_tilt_deg:
            self.carry_max_tilt_deg = tilt
        if frac < 1.0:
            self.blocked_ticks += 1
        self.t_end = t
        ax, ay = pack.ax, pack.ay
        r = pack.worst_residual()
        if r > self.max_residual_m:
            self.max_residual_m = r
        # closest pair of agents, footprint to footprint
        best = math.inf
        for i in range(N_AGENTS):
            xi, yi = ax[i], ay[i]
            for k in range(i + 1, N_AGENTS):
                dx = ax[k] - xi
                dy = ay[k] - yi
                d = dx * dx + dy * dy
                if d < best:
                    best = d
        c = math.sqrt(best) - 2.0 * self.radius
        if c < self.min_agent_clearance_m:
            self.min_agent_clearance_m = c
        if self.discs or self.polys:
            for i in range(N_AGENTS):
                for ox, oy, orad in self.discs:
                    c = math.hypot(ax[i] - ox, ay[i] - oy) - orad - self.radius
                    if c < self.min_obstacle_clearance_m:
                        self.min_obstacle_clearance_m = c
                for poly in self.polys:
                    qx, qy = nearest_on_polygon(ax[i], ay[i], poly)
                    c = math.hypot(ax[i] - qx, ay[i] - qy) - self.radius
                    if inside_polygon(ax[i], ay[i], poly):
                        c = -c - 2 * self.radius
                    if c < self.min_obstacle_clearance_m:
                        self.min_obstacle_clearance_m = c
        # Fig. 10: each agent on its own side of the line node projection - centre projection
        cx = (pack.nx[0] + pack.nx[1] + pack.nx[2]) / 3.0
        cy = (pack.ny[0] + pack.ny[1] + pack.ny[2]) / 3.0
        if self.has_goal:
            self._progress(t, math.hypot(cx - self.goal[0], cy - self.goal[1]))
        for i in range(N_AGENTS):
            j = i >> 1
            ux = pack.nx[j] - cx
            uy = pack.ny[j] - cy
            if side_of(i) * (ux * (ay[i] - cy) - uy * (ax[i] - cx)) < 0.0:
                self.compression_violations += 1
        # jumps: a node may not move much farther than the agents did this tick
        nodes = (pack.nx[0], pack.ny[0], pack.nz[0], pack.nx[1], pack.ny[1], pack.nz[1],
                 pack.nx[2], pack.ny[2], pack.nz[2])
        if self._prev is not None:
            pax, pay, pn = self._prev
            agent_move = 0.0
            for i in range(N_AGENTS):
                d = math.hypot(ax[i] - pax[i], ay[i] - pay[i])
                self.travel_m[i] += d
                if d > agent_move:
                    agent_move = d
            for j in range(3):
                d = math.sqrt((nodes[3 * j] - pn[3 * j]) ** 2 + (nodes[3 * j + 1] - pn[3 * j + 1]) ** 2
                              + (nodes[3 * j + 2] - pn[3 * j + 2]) ** 2)
                if d > 20.0 * agent_move + 1e-3:
                    self.node_jumps += 1
        self._prev = (ax[:], ay[:], nodes)
        if self.rods is not None:
            self.rods.observe(t, pack)
        if self.tracking is not None:
            self.tracking.observe(t, pack)
        if self.overhead is not None:
            self.overhead.observe(pack)

    def end_early(self, failure, note):
        """The run stops here with `failure` (a failures() name) and why, in words (`note`)."""
        self.fault = (failure, note)

    def _progress(self, t, d):
        """Goal distance d [m] at time t [s]: time to goal and the stall detector."""
        if d <= self.goal_tol and self.goal_reached_s is None:
            self.goal_reached_s = t
        if d < self.best_goal_m:
            self.best_goal_m = d
        w = self._window
        w.append((t, self.best_goal_m))
        if len(w) < w.maxlen:
            return  # less than one window of history
        t0, best0 = w[0]
        if d > self.goal_tol and best0 - self.best_goal_m < self.stall_progress_m:
            if self.stalled_since_s is None:
                self.stalled_since_s = t0
                self.stalls += 1
                if self.first_stall_s is None:
                    self.first_stall_s = t
        else:
            self.stalled_since_s = None

    def finish(self, pack, controllers):
        c = pack.centre()
        self.final_tilt_deg = pack.tilt_deg()
        self.goal_error_m = math.hypot(c[0] - self.goal[0], c[1] - self.goal[1])
        self.node_height_error_m = max(abs(z - self.node_z) for z in pack.nz)
        self.flips = sum(getattr(k, "flips", 0) for k in controllers)
        self.blocked_moves = pack.blocked_steps
        # a world that watches its robots' ground itself (MuJoCo): its verdicts and figures
        self.ground = pack.ground_summary() if hasattr(pack, "ground_summary") else None
        self.world_physical = pack.physical_failures() if self.ground is not None else None

    @property
    def settle_s(self):
        """Time after which the tilt stays below the bound [s], or None if it ends above."""
        if self.last_above_s is None:
            return 0.0
        if self.last_above_s >= self.t_end:
            return None
        return self.last_above_s + self.dt

    def failures(self):
        """Reasons this run failed, [] when it succeeded."""
        out = []
        if self.fault is not None:  # the run was cut short: what it did not reach is no finding
            out.append(self.fault[0])
        elif self.first_below_s is None:
            out.append("never_below_%gdeg" % TILT_BOUND_DEG)
        if (self.min_agent_clearance_m < 0.0 or self.min_obstacle_clearance_m < 0.0
                or (self.overhead is not None and self.overhead.min_clearance_m < 0.0)):
            out.append("collision")
        if self.compression_violations or self.max_tilt_deg > FALL_TILT_DEG:
            out.append("load_would_fall")
        if self.max_residual_m > self.residual_bound_m:
            out.append("constraint_violation")
        if self.node_jumps:
            out.append("branch_jump")
        if self.blocked_ticks:
            out.append("load_could_not_follow")
        if self.has_goal and self.goal_error_m > self.goal_tol and self.fault is None:
            out.append("stalled" if self.stalled_since_s is not None else "goal_not_reached")
        return out

    def physical_failures(self):
        """"tipped" and/or "slid": in the kinematic world when a robot's margin went negative
        (sim_harness.worlds.statics); in a world that shows its robots lose their ground
        (MuJoCo: a wheel off the floor, a robot pushed off its commanded place), what that world
        showed (the statics' verdict on its postures is statics_physical_failures()).
        Reported beside failures(), not in it: success keeps its kinematic meaning."""
        if self.world_physical is not None:
            return list(self.world_physical)
        return self.statics_physical_failures()

    def statics_physical_failures(self):
        """"tipped" and/or "slid" when the statics put a robot's margin below 0."""
        return self.rods.failures() if self.rods is not None else []

    def summary(self):
        """A JSON-ready dict of the run's figures."""
        return {
            "success": not self.failures(),
            "failures": self.failures(),
            "first_below_2deg_s": self.first_below_s,
            "crossed_2deg_s": self.crossed_below_s,
            "settle_s": self.settle_s,
            "final_tilt_deg": self.final_tilt_deg,
            "max_tilt_deg": self.max_tilt_deg,
            "node_height_error_m": self.node_height_error_m,
            "min_agent_clearance_m": self.min_agent_clearance_m,
            "min_obstacle_clearance_m": (None if math.isinf(self.min_obstacle_clearance_m)
                                         else self.min_obstacle_clearance_m),
            "compression_violations": self.compression_violations,
            "max_residual_m": self.max_residual_m,
            "node_jumps": self.node_jumps,
            "blocked_ticks": self.blocked_ticks,
            "goal_error_m": self.goal_error_m,
            "travel_m": max(self.travel_m),
            "toggle_flips": self.flips,
            "carry_max_tilt_deg": self.carry_max_tilt_deg,
            "time_to_goal_s": self.goal_reached_s,
            "stalled": self.stalled_since_s is not None,
            "stalled_since_s": self.stalled_since_s,
            "first_stall_s": self.first_stall_s,
            "stalls": self.stalls,
            "failure_notes": [self.fault[1]] if self.fault is not None else [],
            **(self.rods.summary() if self.rods is not None else {}),
            **(self.tracking.summary() if self.tracking is not None else {}),
            **({} if self.overhead is None else {"min_load_overhead_clearance_m": (
                None if math.isinf(self.overhead.min_clearance_m) else self.overhead.min_clearance_m)}),
            "physical_failures": self.physical_failures(),
            **({} if self.ground is None else
               dict(self.ground, statics_physical_failures=self.statics_physical_failures())),
        }


def physics_report(results):
    """A study's rod-force and robot-margin figures from its per-trial summaries (those that have
    them): the largest compression and tension of any rod [N], the trials with a rod in tension,
    the smallest tipping [N m] and sliding [N] margins, and how many trials tipped or slid (a
    robot's margin went negative; sim_harness.worlds.statics). None where no trial has figures."""
    rows = [s for s in results if s.get("rod_max_compression_n") is not None]

    def ext(key, f):
        return f(s[key] for s in rows) if rows else None
    world = [s for s in rows if s.get("mujoco_rod_max_compression_n") is not None]
    own = {} if not world else {  # a world with forces and verdicts of its own (MuJoCo)
        "mujoco_rod_max_compression_n": max(s["mujoco_rod_max_compression_n"] for s in world),
        "mujoco_rod_max_tension_n": max(s["mujoco_rod_max_tension_n"] for s in world),
        "rod_force_gap_max_n": max(s["rod_force_gap_max_n"] for s in world),
        "rod_force_gap_rms_n_median": statistics.median(s["rod_force_gap_rms_n"] for s in world),
        "statics_physical_failure_trials": sum(1 for s in world if s.get("statics_physical_failures")),
    }
    return {
        "rod_max_compression_n": ext("rod_max_compression_n", max),
        "rod_max_tension_n": ext("rod_max_tension_n", max),
        "rod_tension_trials": sum(1 for s in rows if s["rod_tension_s"] > 0.0),
        "min_tip_margin_nm": ext("min_tip_margin_nm", min),
        "min_slide_margin_n": ext("min_slide_margin_n", min),
        "tipped_trials": sum(1 for s in rows if "tipped" in s["physical_failures"]),
        "slid_trials": sum(1 for s in rows if "slid" in s["physical_failures"]),
        "physical_failure_trials": sum(1 for s in rows if s["physical_failures"]),
        **own,
    }


def _spread(values):
    """Median, p95 and max of numbers; None (every time never got there, for a time: later
    than every time) sorts last and makes a median or p95 that falls on it None."""
    v = sorted(math.inf if x is None else x for x in values)
    if not v:
        return {"median": None, "p95": None, "max": None}
    n = len(v)
    mid = v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])
    figs = (mid, v[min(n - 1, int(math.ceil(0.95 * n)) - 1)], v[-1])
    return dict(zip(("median", "p95", "max"), (None if math.isinf(x) else x for x in figs)))


def trajectory_report(results):
    """A study's tracking figures from its per-trial summaries (those with a [[trajectory]]):
    median, p95 and max over the trials of each RMS error (orientation and yaw [deg], height
    [mm]), the largest error of any trial, and per waypoint the spread of its time_s [s]
    (TrajectoryMetrics; a trial that never reached it counts as later than every trial). None
    when no trial followed a trajectory."""
    rows = [s for s in results if s.get("trajectory_rms_orientation_error_deg") is not None]
    if not rows:
        return None
    n_wp = len(rows[0]["trajectory_waypoint_time_s"])
    return {
        "rms_orientation_error_deg": _spread(s["trajectory_rms_orientation_error_deg"] for s in rows),
        "rms_yaw_error_deg": _spread(s["trajectory_rms_yaw_error_deg"] for s in rows),
        "rms_height_error_mm": _spread(1000.0 * s["trajectory_rms_height_error_m"] for s in rows),
        "max_orientation_error_deg": max(s["trajectory_max_orientation_error_deg"] for s in rows),
        "max_yaw_error_deg": max(s["trajectory_max_yaw_error_deg"] for s in rows),
        "max_height_error_mm": 1000.0 * max(s["trajectory_max_height_error_m"] for s in rows),
        "waypoint_time_s": [_spread(s["trajectory_waypoint_time_s"][k] for s in rows) for k in range(n_wp)],
        "waypoints_never_reached": sum(1 for s in rows for v in s["trajectory_waypoint_time_s"] if v is None),
    }


WAYPOINT_TILT_DEG = 2.0   # a waypoint's pose is reached within this orientation and yaw error ...
WAYPOINT_HEIGHT_M = 0.01  # ... and this centre height error


class TrajectoryMetrics:
    """How well the load followed its desired pose (shared_algo.trajectory), tick by tick:
    the orientation error (angle between the desired and the actual load normal), the yaw error
    (mean over the nodes of the angle from each node's floor direction from the load centre to
    where the desired rotation puts it) and the centre height error, RMS and max over the
    trajectory (from its first waypoint's time on: before it the pack levels its start); and per
    waypoint
    - reached_s: the time from its t_s until the load is first within WAYPOINT_TILT_DEG (both
      angles) and WAYPOINT_HEIGHT_M of the waypoint's pose (None: not before the next waypoint's
      time, or the end): the lag behind the schedule;
    - time_s: the time from the waypoint before's t_s (0 for the first: from the start) until the
      load is first that close to this waypoint's pose and its centre within floor_tol [m] (the
      scenario's goal.tol_m, where the controllers' goal term stops) of the waypoint's floor
      position (None: never): the time to the waypoint,
      which the oracle's is the yardstick of (a waypoint whose pose is the one before's, a hold,
      takes 0 s)."""

    def __init__(self, traj, floor_tol=0.05):
        from shared_algo.trajectory import Pose
        self.traj = traj
        self.floor_tol = floor_tol
        self.pose = Pose()
        self.wp_t = [r[0] for r in traj.rows]
        self.wp_pose = [traj.pose_at(t, Pose()) for t in self.wp_t]
        self.reached = [None] * len(self.wp_t)
        self.time = [None] * len(self.wp_t)
        self.wp_from = [0.0] + self.wp_t[:-1]  # time_s counts from here [s]
        self.n = 0
        self.sq = [0.0, 0.0, 0.0]   # sums of squares: orientation [deg^2], yaw [deg^2], height [m^2]
        self.max = [0.0, 0.0, 0.0]

    @staticmethod
    def errors(pose, pack):
        """(orientation error [deg], yaw error [deg, signed: desired minus actual], centre height
        error [m, actual minus desired]) of the pack against a desired pose."""
        from shared_algo.trajectory import normal, yaw_error
        n = pack.normal()
        d = normal(pose)
        c = n[0] * d[0] + n[1] * d[1] + n[2] * d[2]
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, c))))
        cx = sum(pack.nx) / 3.0
        cy = sum(pack.ny) / 3.0
        sx = sy = 0.0
        for j in range(3):
            e = yaw_error(pose, j, pack.nx[j] - cx, pack.ny[j] - cy)
            sx += math.cos(e)
            sy += math.sin(e)
        return tilt, math.degrees(math.atan2(sy, sx)), sum(pack.nz) / 3.0 - pose.z

    def observe(self, t, pack):
        for k in range(len(self.wp_t)):
            if self.time[k] is None and t >= self.wp_from[k]:
                w = self.wp_pose[k]
                if math.hypot(sum(pack.nx) / 3.0 - w.x, sum(pack.ny) / 3.0 - w.y) >= self.floor_tol:
                    continue
                a, y, h = self.errors(w, pack)
                if a < WAYPOINT_TILT_DEG and abs(y) < WAYPOINT_TILT_DEG and abs(h) < WAYPOINT_HEIGHT_M:
                    self.time[k] = t - self.wp_from[k]
        if t < self.wp_t[0]:
            return  # the trajectory has not begun
        p = self.traj.pose_at(t, self.pose)
        errs = self.errors(p, pack)
        self.n += 1
        for k in range(3):
            e = abs(errs[k])
            self.sq[k] += e * e
            if e > self.max[k]:
                self.max[k] = e
        k = len(self.wp_t) - 1
        while k > 0 and t < self.wp_t[k]:
            k -= 1
        if t >= self.wp_t[k] and self.reached[k] is None:
            a, y, h = self.errors(self.wp_pose[k], pack)
            if a < WAYPOINT_TILT_DEG and abs(y) < WAYPOINT_TILT_DEG and abs(h) < WAYPOINT_HEIGHT_M:
                self.reached[k] = t - self.wp_t[k]

    def summary(self):
        n = max(1, self.n)
        rms = [math.sqrt(v / n) for v in self.sq]
        return {
            "trajectory_rms_orientation_error_deg": rms[0],
            "trajectory_max_orientation_error_deg": self.max[0],
            "trajectory_rms_yaw_error_deg": rms[1],
            "trajectory_max_yaw_error_deg": self.max[1],
            "trajectory_rms_height_error_m": rms[2],
            "trajectory_max_height_error_m": self.max[2],
            "trajectory_waypoint_reached_s": list(self.reached),
            "trajectory_waypoint_time_s": list(self.time),
        }
