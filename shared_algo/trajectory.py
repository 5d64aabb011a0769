# The desired pose of the load over time (issue 16), and what one agent derives from it alone.
# Every robot is given the same trajectory, so it tells none of them anything about the others:
# each agent combines it with its own Measurement (shared_algo.sensing) and which node it holds.
# Dependency-free (math only), no dataclasses: it runs on the robots as on the host.
#
# A pose: the load centre's x, y [m] (floor) and height z [m], the tilt [rad] (angle of the load
# normal to the vertical) towards azimuth tilt_dir [rad], and the yaw [rad]. The rotation is the
# one sim_harness.placement.load_nodes builds: node j of the level load sits at angle
# yaw + pi/2 + 2 pi j / 3 around the centre at the circumradius R; the tilt turns it about the
# horizontal axis (-sin d, cos d, 0) by the tilt, so the normal leans towards d and the nodes on
# that side go down: node j's height is z - R sin(tilt) cos(yaw + pi/2 + 2 pi j / 3 - d).
#
# Between two waypoints every coordinate follows the same smoothstep s(u) = 3u^2 - 2u^3 of the
# time fraction u, so the pose is C1 and at rest at each waypoint; before the first waypoint the
# pose is the first's, after the last the last's. The tilt is interpolated as the vector
# (tilt cos d, tilt sin d), so a tilt to or from level keeps its direction; the yaw as written
# (0 then 90 degrees turns a quarter CCW; an error is always taken the short way round).

import math

TAU = 2.0 * math.pi

# The tracking terms' defaults (Trajectory attributes; a scenario may set them):
YAW_GAIN = 1.0        # turn rate per radian of yaw error [1/s]
YAW_RATE_MAX = 0.2    # at most this fast [rad/s] (0.2 rad/s: 6 cm/s at 0.3 m from the centre)
YAW_TOL = 0.02        # within this yaw error [rad] (1.1 deg) a still load is not turned


class Pose:
    """A desired load pose and its rates: x, y, z [m], tilt, tilt_dir, yaw [rad]; vx, vy, vz
    [m/s] and wz [rad/s] the rates of x, y, z and yaw along the trajectory; moving: whether the
    trajectory is between two different waypoints at this time."""

    def __init__(self, x=0.0, y=0.0, z=0.0, tilt=0.0, tilt_dir=0.0, yaw=0.0):
        self.x = x
        self.y = y
        self.z = z
        self.tilt = tilt
        self.tilt_dir = tilt_dir
        self.yaw = yaw
        self.vx = self.vy = self.vz = self.wz = 0.0
        self.moving = False


def node_angle(yaw, j):
    """Azimuth [rad] of node j of a level load at `yaw` seen from its centre."""
    return yaw + math.pi / 2 + TAU * j / 3


def node_offset(pose, j, R):
    """Node j's position minus the load centre (dx, dy, dz) [m] under the pose's rotation, R the
    circumradius [m] (params.geometry(...)["circumradius_m"])."""
    a = node_angle(pose.yaw, j)
    vx = R * math.cos(a)
    vy = R * math.sin(a)
    kx = -math.sin(pose.tilt_dir)
    ky = math.cos(pose.tilt_dir)
    c = math.cos(pose.tilt)
    s = math.sin(pose.tilt)
    kv = (kx * vx + ky * vy) * (1.0 - c)
    return vx * c + kx * kv, vy * c + ky * kv, (kx * vy - ky * vx) * s


def node_height(pose, j, R):
    """Desired height [m] of node j: the centre height plus its offset under the rotation."""
    a = node_angle(pose.yaw, j)
    return pose.z - R * math.sin(pose.tilt) * math.cos(a - pose.tilt_dir)


def normal(pose):
    """The desired load normal (nx, ny, nz), a unit vector."""
    s = math.sin(pose.tilt)
    return s * math.cos(pose.tilt_dir), s * math.sin(pose.tilt_dir), math.cos(pose.tilt)


def plane_height(pose, rx, ry):
    """Height [m] of the desired load plane at (rx, ry) [m] from the load centre's floor
    projection: the desired centre height, less the normal's slope along (rx, ry). At the floor
    offset of node j under the desired rotation this is node_height(pose, j); an agent uses it
    at its own node's measured offset, so a yaw still off does not tilt the load the wrong way."""
    s = math.sin(pose.tilt)
    return pose.z - s * (math.cos(pose.tilt_dir) * rx + math.sin(pose.tilt_dir) * ry) / math.cos(pose.tilt)


def wrap(a):
    """a [rad] in [-pi, pi)."""
    return (a + math.pi) % TAU - math.pi


def yaw_error(pose, j, rx, ry):
    """Desired minus actual yaw [rad, the short way round], from the floor direction (rx, ry) of
    node j from the load centre (an agent: its Measurement's node minus centre): the angle from
    it to the floor direction of node j under the desired rotation."""
    ox, oy, oz = node_offset(pose, j, 1.0)
    return wrap(math.atan2(oy, ox) - math.atan2(ry, rx))


def load_yaw(j, rx, ry):
    """The load's yaw [rad] as node j's floor direction (rx, ry) from the centre shows it (exact
    for a level load)."""
    return wrap(math.atan2(ry, rx) - math.pi / 2 - TAU * j / 3)


def _smooth(u):
    """Smoothstep s(u) = 3u^2 - 2u^3 and its derivative ds/du, u in [0, 1]."""
    return u * u * (3.0 - 2.0 * u), 6.0 * u * (1.0 - u)


class Trajectory:
    """Timed waypoints of the load pose. waypoints: [(t, x, y, z, tilt, tilt_dir, yaw)], t [s]
    strictly increasing, lengths [m], angles [rad]. pose_at(t, out) fills a Pose.

    yaw_gain [1/s], yaw_rate_max [rad/s], yaw_tol [rad]: the tangential (turning) term of the
    controllers, the same for every agent."""

    def __init__(self, waypoints, yaw_gain=YAW_GAIN, yaw_rate_max=YAW_RATE_MAX, yaw_tol=YAW_TOL):
        if not waypoints:
            raise ValueError("trajectory: needs at least one waypoint")
        rows = []
        t_prev = None
        for k in range(len(waypoints)):
            w = waypoints[k]
            if len(w) != 7:
                raise ValueError("trajectory[%d]: expected (t, x, y, z, tilt, tilt_dir, yaw)" % k)
            for v in w:
                v = float(v)
                if v - v != 0.0:
                    raise ValueError("trajectory[%d]: every value must be finite" % k)
            t = float(w[0])
            if t_prev is not None and not t > t_prev:
                raise ValueError("trajectory[%d]: t %g s must be after the waypoint before's (%g s)"
                                 % (k, t, t_prev))
            t_prev = t
            tilt = float(w[4])
            d = float(w[5])
            # (t, x, y, z, tilt x, tilt y, yaw): the tilt as a vector
            rows.append((t, float(w[1]), float(w[2]), float(w[3]),
                         tilt * math.cos(d), tilt * math.sin(d), float(w[6])))
        self.rows = rows
        self.yaw_gain = yaw_gain
        self.yaw_rate_max = yaw_rate_max
        self.yaw_tol = yaw_tol

    def end_s(self):
        """Time of the last waypoint [s]."""
        return self.rows[-1][0]

    def pose_at(self, t, out=None):
        """The desired pose at time t [s], in `out` (a Pose, reused) or a new one."""
        p = out if out is not None else Pose()
        rows = self.rows
        n = len(rows)
        k = 0
        while k < n - 1 and t >= rows[k + 1][0]:
            k += 1
        a = rows[k]
        if t <= a[0] or k == n - 1:
            b = a
            s = ds = 0.0
        else:
            b = rows[k + 1]
            T = b[0] - a[0]
            s, ds = _smooth((t - a[0]) / T)
            ds /= T
        p.x = a[1] + s * (b[1] - a[1])
        p.y = a[2] + s * (b[2] - a[2])
        p.z = a[3] + s * (b[3] - a[3])
        tx = a[4] + s * (b[4] - a[4])
        ty = a[5] + s * (b[5] - a[5])
        p.tilt = math.sqrt(tx * tx + ty * ty)
        if p.tilt > 1e-12:
            p.tilt_dir = math.atan2(ty, tx)
        else:  # level: the direction of the next waypoint's tilt, else the one before's
            ux = uy = 0.0
            if k + 1 < n:
                ux = rows[k + 1][4]
                uy = rows[k + 1][5]
            if ux * ux + uy * uy == 0.0 and k > 0:
                ux = rows[k - 1][4]
                uy = rows[k - 1][5]
            p.tilt_dir = math.atan2(uy, ux) if ux * ux + uy * uy > 0.0 else 0.0
        p.yaw = a[6] + s * (b[6] - a[6])
        p.vx = ds * (b[1] - a[1])
        p.vy = ds * (b[2] - a[2])
        p.vz = ds * (b[3] - a[3])
        p.wz = ds * (b[6] - a[6])
        moving = False
        if ds > 0.0:
            for c in range(1, 7):
                if a[c] != b[c]:
                    moving = True
        p.moving = moving
        return p


def pose_problem(pose, R, joint_z, rod):
    """Why the rig cannot take `pose`, in words, or None. R: circumradius, joint_z: height of the
    rods' lower joints, rod: rod length [m] (params.geometry). A node's height must be strictly
    between the lower joints and a rod above them (the rods' reach at any placement), so the
    nodes' heights may differ by less than a rod: a tilt needing more is refused as such."""
    if not 0.0 <= pose.tilt < math.pi / 2:
        return "tilt %.1f deg: must be in [0, 90) deg" % math.degrees(pose.tilt)
    zs = [node_height(pose, j, R) for j in range(3)]
    span = max(zs) - min(zs)
    if span >= rod:
        return ("tilt %.1f deg puts the nodes %.3f m apart in height; the rods give less than %.3f m"
                % (math.degrees(pose.tilt), span, rod))
    for j in range(3):
        if not joint_z < zs[j] < joint_z + rod:
            return ("node %d at %.3f m is out of the rods' reach (%.3f, %.3f) m"
                    % (j, zs[j], joint_z, joint_z + rod))
    return None


def track(c, m):
    """Controller c's targets at m.t from its trajectory c.traj (issue 16), set on c: own
    node's desired height node_z (the desired load plane at own node's offset from the load
    centre), the desired motion of the centre (feed-forward) and a turn round the load centre
    towards the desired yaw (tvx, tvy), the yaw read off the direction from the centre to own
    node; still when nothing moves. The same trajectory and rates for every agent, so the six
    move the pack rigidly by tvx, tvy: no node height changes by it."""
    tr = c.traj
    p = tr.pose_at(m.t, c.pose)
    rx = m.node_dx - m.centre_dx  # load centre -> own node
    ry = m.node_dy - m.centre_dy
    c.node_z = plane_height(p, rx, ry)
    e = yaw_error(p, c.node, rx, ry)
    c.still = not p.moving and abs(e) <= tr.yaw_tol
    w = 0.0 if c.still else tr.yaw_gain * e + p.wz
    if w > tr.yaw_rate_max:
        w = tr.yaw_rate_max
    elif w < -tr.yaw_rate_max:
        w = -tr.yaw_rate_max
    # a turn by w about the centre: w z x (own position - centre), centre_d = centre - own
    c.tvx = p.vx + w * m.centre_dy
    c.tvy = p.vy - w * m.centre_dx


def rows_problem(rows, R, joint_z, rod, samples=20):
    """Why the rig cannot follow the waypoints rows [(t, x, y, z, tilt, tilt_dir, yaw)], naming
    the waypoint ("waypoint 2: ..."), or None: times not strictly increasing, a tilt outside
    [0, 45] degrees, or a pose pose_problem refuses, at a waypoint or between two (sampled
    `samples` times per segment). What a robot checks a set_trajectory against (its preset's
    geometry), as a scenario's [[trajectory]] is checked when the file is loaded."""
    for n in range(len(rows)):
        w = rows[n]
        if n and not w[0] > rows[n - 1][0]:
            return "waypoint %d: t %g s is not after waypoint %d's %g s" % (n, w[0], n - 1, rows[n - 1][0])
        if not 0.0 <= w[4] <= math.pi / 4:
            return "waypoint %d: tilt %.1f deg is outside [0, 45] deg" % (n, math.degrees(w[4]))
        why = pose_problem(Pose(w[1], w[2], w[3], w[4], w[5], w[6]), R, joint_z, rod)
        if why is not None:
            return "waypoint %d: cannot be reached: %s" % (n, why)
    tr = Trajectory(rows)
    p = Pose()
    for n in range(1, len(rows)):
        for k in range(1, samples):
            t = rows[n - 1][0] + (rows[n][0] - rows[n - 1][0]) * k / samples
            why = pose_problem(tr.pose_at(t, p), R, joint_z, rod)
            if why is not None:
                return "waypoints %d -> %d, at %.2f s: cannot be reached: %s" % (n - 1, n, t, why)
    return None
