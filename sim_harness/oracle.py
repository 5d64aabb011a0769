"""`oracle`: the full-information yardstick (host only; it cannot run on a robot).

It sees the whole pack state. It finds the level configuration at the desired node height z_d
that needs the smallest largest agent move, and drives every agent straight there.

The level load at height z_d: every node at z_d, so every rod has the same horizontal reach
r = sqrt(L^2 - (z_d - joint_z)^2) from its node's floor projection P_j. The level triangle's
pose (x, y, yaw) is free; agent i keeps its angle around its node's projection, so its target
is the nearest point of the circle of radius r around P_j:

    T_i = P_j + r * unit(a_i - P_j),   |a_i - T_i| = | |a_i - P_j| - r |

and the plan minimises max_i | |a_i - P_j(x, y, yaw)| - r | over the pose (Nelder-Mead with
restarts, pure Python), subject to the agents' footprints staying CLEARANCE_M apart all along
their straight paths as the mode moves them (a penalty; the closest approach of two agents is
closed form, piece by piece between arrivals). Under packet loss an agent whose landing command
is lost keeps its last velocity until a packet comes (v_max dt a tick past its target), so the
footprints can come closer than CLEARANCE_M on the way (6.4 mm, once in 200 `wide` trials at
10 % loss; never a collision in 1,000). The targets are one level assembly (edges
rigid, every rod at length L), so when the agents arrive the kinematics carry the load there.

Motion (`mode`): "each" (`oracle`, the issue's "drives every agent straight there at full
speed"): every agent at v_max until it arrives, so the agents with short moves are there
first; "together" (`oracle-together`): agent i moves at v_max * d_i / d_max, so all arrive
together at d_max / v_max and the pack moves along the straight line between the two
configurations. Both are level after d_max / v_max; "each" gets below 2 degrees sooner
(`pack compare`, 1,000 trials, 2 mm noise, 10 % loss: median 0.32 s against 0.34 s on
`nominal`), so it is the yardstick. Commands are recomputed every tick
from the true state towards the fixed targets (the last step lands exactly), and the plan is
redone when an agent is found more than REPLAN_M from where its last command would have taken it
(a push). Given a desired pose trajectory ([[trajectory]], issue 16; set_trajectory), it drives
every agent each tick straight at full speed to where the pose at that tick needs it
(pose_targets): the yardstick of the time to each waypoint. It has no obstacle terms there
either: it follows the trajectory, which must keep the robots clear. The oracle's commands go through the same packet loss as everyone's (a lost packet:
the robot holds its last velocity); it does not see measurement noise (it has the true state).
"""

import math

CLEARANCE_M = 0.01    # footprints at least this far apart all along the planned paths [m]
PENALTY = 10.0        # objective cost per metre of missing clearance
REPLAN_M = 0.005      # an agent this far from where its last command took it: plan again [m]
ARRIVED_M = 1e-6      # closer than this to its target an agent stops [m]
MODES = ("together", "each")


def level_nodes(geometry, x, y, yaw):
    """Floor projections [(x, y)] of the level triangle's nodes for pose (x, y, yaw); node j at
    angle yaw + pi/2 + 2 pi j / 3 around the centre, as placement.load_nodes orders them."""
    R = geometry["circumradius_m"]
    out = []
    for j in range(3):
        a = yaw + math.pi / 2 + 2 * math.pi * j / 3
        out.append((x + R * math.cos(a), y + R * math.sin(a)))
    return out


def level_reach(geometry, z_d):
    """Horizontal rod reach r [m] of a node at height z_d."""
    L = geometry["rod_m"]
    rise = z_d - geometry["joint_z_m"]
    if not 0.0 < rise < L:
        raise ValueError("node height %.3f m cannot be reached by %.3f m rods" % (z_d, L))
    return math.sqrt(L * L - rise * rise)


def targets_for(geometry, r, ax, ay, q):
    """Each agent's target for pose q: the nearest point of its node's level rod circle."""
    P = level_nodes(geometry, q[0], q[1], q[2])
    tx = [0.0] * 6
    ty = [0.0] * 6
    for i in range(6):
        px, py = P[i >> 1]
        dx = ax[i] - px
        dy = ay[i] - py
        d = math.hypot(dx, dy)
        if d < 1e-12:
            tx[i], ty[i] = px + r, py
        else:
            tx[i], ty[i] = px + r * dx / d, py + r * dy / d
    return tx, ty


def worst_move(geometry, r, ax, ay, q):
    """max_i | |a_i - P_j(q)| - r | for pose q = (x, y, yaw) [m]: the largest agent move."""
    P = level_nodes(geometry, q[0], q[1], q[2])
    w = 0.0
    for i in range(6):
        px, py = P[i >> 1]
        d = abs(math.hypot(ax[i] - px, ay[i] - py) - r)
        if d > w:
            w = d
    return w


def _closest(px, py, ux, uy, s_end):
    """min |p + s u| over s in [0, s_end]."""
    uu = ux * ux + uy * uy
    s = -(px * ux + py * uy) / uu if uu > 0.0 else 0.0
    s = 0.0 if s < 0.0 else (s_end if s > s_end else s)
    return math.hypot(px + s * ux, py + s * uy)


def path_clearance(ax, ay, tx, ty, radius, mode="each"):
    """Smallest footprint-to-footprint distance [m] of any two agents while all move straight
    from (ax, ay) to (tx, ty): "together", all arriving together (positions a + s (t - a), s in
    [0, 1]); "each", all at one speed, each stopping at its target (positions a + min(s, d) u,
    s the distance gone; between two agents' arrivals the relative motion is straight)."""
    best = math.inf
    for i in range(6):
        for k in range(i + 1, 6):
            px = ax[i] - ax[k]
            py = ay[i] - ay[k]
            if mode == "together":
                d = _closest(px, py, (tx[i] - ax[i]) - (tx[k] - ax[k]),
                             (ty[i] - ay[i]) - (ty[k] - ay[k]), 1.0)
            else:
                di = math.hypot(tx[i] - ax[i], ty[i] - ay[i])
                dk = math.hypot(tx[k] - ax[k], ty[k] - ay[k])
                ui = ((tx[i] - ax[i]) / di, (ty[i] - ay[i]) / di) if di > 0.0 else (0.0, 0.0)
                uk = ((tx[k] - ax[k]) / dk, (ty[k] - ay[k]) / dk) if dk > 0.0 else (0.0, 0.0)
                m = min(di, dk)  # both move until the nearer one arrives, then only the other
                d = _closest(px, py, ui[0] - uk[0], ui[1] - uk[1], m)
                qx = px + m * (ui[0] - uk[0])
                qy = py + m * (ui[1] - uk[1])
                if di > dk:
                    d = min(d, _closest(qx, qy, ui[0], ui[1], di - dk))
                elif dk > di:
                    d = min(d, _closest(qx, qy, -uk[0], -uk[1], dk - di))
            if d < best:
                best = d
    return best - 2.0 * radius


def _nelder_mead(f, x0, steps, iters=400, tol=1e-10):
    n = len(x0)
    pts = [list(x0)]
    for k in range(n):
        p = list(x0)
        p[k] += steps[k]
        pts.append(p)
    vals = [f(p) for p in pts]
    for _ in range(iters):
        order = sorted(range(n + 1), key=vals.__getitem__)
        pts = [pts[k] for k in order]
        vals = [vals[k] for k in order]
        if vals[-1] - vals[0] < tol and max(abs(pts[-1][k] - pts[0][k]) for k in range(n)) < 1e-9:
            break
        c = [sum(p[k] for p in pts[:-1]) / n for k in range(n)]
        worst = pts[-1]
        xr = [c[k] + (c[k] - worst[k]) for k in range(n)]
        fr = f(xr)
        if fr < vals[0]:
            xe = [c[k] + 2.0 * (c[k] - worst[k]) for k in range(n)]
            fe = f(xe)
            pts[-1], vals[-1] = (xe, fe) if fe < fr else (xr, fr)
        elif fr < vals[-2]:
            pts[-1], vals[-1] = xr, fr
        else:
            xc = [c[k] + 0.5 * (worst[k] - c[k]) for k in range(n)]
            fc = f(xc)
            if fc < vals[-1]:
                pts[-1], vals[-1] = xc, fc
            else:  # shrink towards the best
                b = pts[0]
                pts = [b] + [[b[k] + 0.5 * (p[k] - b[k]) for k in range(n)] for p in pts[1:]]
                vals = [vals[0]] + [f(p) for p in pts[1:]]
    k = min(range(n + 1), key=vals.__getitem__)
    return pts[k], vals[k]


def current_pose(pack):
    """Pose (x, y, yaw) of the load's floor projection: centroid and mean node angle."""
    cx = sum(pack.nx) / 3.0
    cy = sum(pack.ny) / 3.0
    sx = sy = 0.0
    for j in range(3):
        a = math.atan2(pack.ny[j] - cy, pack.nx[j] - cx) - math.pi / 2 - 2 * math.pi * j / 3
        sx += math.cos(a)
        sy += math.sin(a)
    return cx, cy, math.atan2(sy, sx)


def plan(geometry, z_d, ax, ay, start_pose, restarts=4, mode="each"):
    """The level pose q = (x, y, yaw) at node height z_d needing the smallest largest agent
    move, from agents (ax, ay), its paths kept apart as `mode` moves the agents; returns
    (q, targets [(x, y)] x6, largest move [m])."""
    r = level_reach(geometry, z_d)
    R = geometry["circumradius_m"]
    radius = geometry["agent_radius_m"]
    start_gap = path_clearance(ax, ay, ax, ay, radius)
    need = min(CLEARANCE_M, start_gap)  # never ask for more room than the agents have now

    def f(p):  # yaw is scaled by R inside the search so all three coordinates are metres
        q = (p[0], p[1], p[2] / R)
        w = worst_move(geometry, r, ax, ay, q)
        tx, ty = targets_for(geometry, r, ax, ay, q)
        gap = path_clearance(ax, ay, tx, ty, radius, mode)
        if gap < need:
            w += PENALTY * (need - gap)
        return w
    best = [start_pose[0], start_pose[1], start_pose[2] * R]
    fb = f(best)
    step = 0.02
    for _ in range(restarts):
        p, v = _nelder_mead(f, best, (step, step, step))
        if v < fb - 1e-12:
            best, fb = p, v
        step *= 0.25
    q = (best[0], best[1], best[2] / R)
    tx, ty = targets_for(geometry, r, ax, ay, q)
    return q, list(zip(tx, ty)), worst_move(geometry, r, ax, ay, q)


def pose_targets(geometry, pose, pack):
    """Each agent's target [(x, y)] x6 for a desired load pose (shared_algo.trajectory.Pose): its
    node at the pose's rotation (trajectory.node_offset), at height z_j, has the horizontal rod
    reach r_j = sqrt(L^2 - (z_j - joint_z)^2), and the agent goes to the point of the circle of
    radius r_j round the node's floor projection at the angle off the node's radial line (from
    the load centre) that it has now: a turn of the load carries the agents round with it. The
    six targets are one assembly of the rig in that pose."""
    from shared_algo.trajectory import node_offset
    R = geometry["circumradius_m"]
    L = geometry["rod_m"]
    z0 = geometry["joint_z_m"]
    cx = (pack.nx[0] + pack.nx[1] + pack.nx[2]) / 3.0
    cy = (pack.ny[0] + pack.ny[1] + pack.ny[2]) / 3.0
    out = []
    for i in range(6):
        j = i >> 1
        dx, dy, dz = node_offset(pose, j, R)
        rise = pose.z + dz - z0
        r = math.sqrt(max(0.0, L * L - rise * rise))
        off = (math.atan2(pack.ay[i] - pack.ny[j], pack.ax[i] - pack.nx[j])
               - math.atan2(pack.ny[j] - cy, pack.nx[j] - cx))  # own angle off the radial line now
        a = math.atan2(dy, dx) + off
        out.append((pose.x + dx + r * math.cos(a), pose.y + dy + r * math.sin(a)))
    return out


class Oracle:
    """The host-only full-information reference. step_full(pack, t) -> [vx0, vy0, ..., vy5]
    world-frame velocities [m/s] for all six agents, from the true state."""

    full_state = True
    flips = 0

    def __init__(self, geometry, params, mode="each", dt=0.02):
        if mode not in MODES:
            raise ValueError("oracle mode must be one of %s" % ", ".join(MODES))
        self.name = "oracle" if mode == "each" else "oracle-" + mode
        self.geometry = geometry
        self.z_d = params["node_z"]
        self.v_max = params["v_max"]
        self.mode = mode
        self.dt = dt
        self.out = [0.0] * 12
        self.traj = None  # a desired pose trajectory (set_trajectory), or None: level in place
        self.reset()

    def set_trajectory(self, traj):
        """Follow a desired pose trajectory (shared_algo.trajectory.Trajectory) instead of
        levelling where the load stands: every tick each agent is driven straight, at v_max
        (landing when nearer), to where the desired pose at that tick needs it (pose_targets)."""
        self.traj = traj
        if traj is not None:
            from shared_algo.trajectory import Pose
            self._pose = Pose()

    def reset(self):
        self.targets = None
        self.pose = None
        self.plans = 0
        self.planned_move_m = None  # largest move of the first plan [m]
        self._expect = None

    def _plan(self, pack):
        start = self.pose if self.pose is not None else current_pose(pack)
        self.pose, self.targets, worst = plan(self.geometry, self.z_d, pack.ax, pack.ay, start,
                                              mode=self.mode)
        if self.planned_move_m is None:
            self.planned_move_m = worst
        self.plans += 1

    def step_full(self, pack, t=0.0):
        ax, ay = pack.ax, pack.ay
        if self.traj is not None:
            self.targets = pose_targets(self.geometry, self.traj.pose_at(t, self._pose), pack)
        elif self.targets is None:
            self._plan(pack)
        elif self._expect is not None and self.traj is None:
            ex = self._expect
            for i in range(6):
                if abs(ax[i] - ex[2 * i]) > REPLAN_M or abs(ay[i] - ex[2 * i + 1]) > REPLAN_M:
                    self._plan(pack)
                    break
        T = self.targets
        dist = [math.hypot(T[i][0] - ax[i], T[i][1] - ay[i]) for i in range(6)]
        dmax = max(dist)
        out = self.out
        vmax = self.v_max
        dt = self.dt
        for i in range(6):
            d = dist[i]
            if d < ARRIVED_M:
                out[2 * i] = out[2 * i + 1] = 0.0
                continue
            v = vmax * d / dmax if self.mode == "together" else vmax
            if v * dt > d:
                v = d / dt  # land on the target this tick
            out[2 * i] = v * (T[i][0] - ax[i]) / d
            out[2 * i + 1] = v * (T[i][1] - ay[i]) / d
        self._expect = [ax[i // 2] + out[i] * dt if i % 2 == 0 else ay[i // 2] + out[i] * dt
                        for i in range(12)]
        return out


HOST_CONTROLLERS = {"oracle": "each", "oracle-together": "together"}  # name: motion mode
LEVELS_ONLY = "only levels the load where it stands (no goal or obstacle terms)"  # why not with a goal


def make_host_controller(name, sc):
    """A host-only controller (full state) for scenario sc by name."""
    return Oracle(sc.geometry, sc.controller_params(), mode=HOST_CONTROLLERS[name],
                  dt=1.0 / sc.rate_hz)
