"""How fast the robots must move to follow a desired pose trajectory (shared_algo.trajectory),
and whether they can (issue 16's speed check, applied when a scenario is loaded).

Along the trajectory the agents move in two ways at once:

- rigidly with the load: the centre's floor velocity v_c plus the turn w_z about the centre, so
  an agent at distance rho from the centre moves at up to |v_c| + |w_z| rho, with
  rho = R + h_j (circumradius plus the rod's horizontal reach h_j, the farthest an agent sits);
- radially, to change its node's height: a rod of length L from a joint at z0 to a node at z_j
  has h_j^2 + (z_j - z0)^2 = L^2, so dz_j = -(h_j / (z_j - z0)) dh_j, and a node rising at
  dz_j/dt needs the agent to move at |dz_j/dt| (z_j - z0) / h_j (the pair together; each of
  them at that speed). Near full reach (h_j -> L) this is small; with the rod near upright
  (h_j -> 0) it grows without bound: the rods' limit.

A waypoint is too fast when, on the way to it, the sum of the two exceeds SPEED_SHARE of the
controllers' speed limit v_max (what is left is the balancing and obstacle terms' share), or
the yaw rate exceeds the controllers' turn limit (trajectory.YAW_RATE_MAX, Trajectory.yaw_rate_max).
Past the limit the speed limit scales the balancing term away: a node lags, its agents drift to
full reach and the load can jump branch (docs/RESULTS.md, "Why toggle failed on lift + turn +
carry")."""

import math

from shared_algo.trajectory import Pose

SPEED_SHARE = 0.8   # the trajectory may use this share of v_max; the rest is for balancing
SAMPLES = 40        # per segment (the speed peaks mid-segment under smoothstep: 1.5 x mean)


def agent_speed(traj, t, R, joint_z, rod, h=1e-3):
    """(speed, rigid, radial, yaw rate): the fastest any agent must move at time t [m/s] to
    follow `traj`, its rigid and radial parts [m/s] and |w_z| [rad/s] (module docstring)."""
    from shared_algo.trajectory import node_height
    p = traj.pose_at(t, Pose())
    a = traj.pose_at(t - h, Pose())
    b = traj.pose_at(t + h, Pose())
    v_c = math.hypot(p.vx, p.vy)
    worst = (0.0, 0.0, 0.0)
    for j in range(3):
        z = node_height(p, j, R)
        rise = z - joint_z
        reach = math.sqrt(max(0.0, rod * rod - rise * rise))
        dz = (node_height(b, j, R) - node_height(a, j, R)) / (2.0 * h)
        rigid = v_c + abs(p.wz) * (R + reach)
        radial = abs(dz) * rise / reach if reach > 1e-9 else (math.inf if dz else 0.0)
        if rigid + radial > worst[0] + worst[1]:
            worst = (rigid, radial, 0.0)
    return worst[0] + worst[1], worst[0], worst[1], abs(p.wz)


def pace_problem(traj, R, joint_z, rod, v_max, yaw_rate_max):
    """Why the robots cannot follow `traj` in time, naming the first waypoint reached too fast
    ("trajectory[n]: ..."), or None."""
    rows = traj.rows
    limit = SPEED_SHARE * v_max
    for n in range(1, len(rows)):
        t0, t1 = rows[n - 1][0], rows[n][0]
        peak = (0.0, 0.0, 0.0, 0.0, t0)
        top_w = (0.0, t0)
        for k in range(1, SAMPLES):
            t = t0 + (t1 - t0) * k / SAMPLES
            s, rigid, radial, w = agent_speed(traj, t, R, joint_z, rod)
            if s > peak[0]:
                peak = (s, rigid, radial, w, t)
            if w > top_w[0]:
                top_w = (w, t)
        if top_w[0] > yaw_rate_max:
            return ("trajectory[%d]: too fast: the turn from trajectory[%d] needs %.3f rad/s at %.2f s, "
                    "more than the controllers' %.3f rad/s (give it more time)"
                    % (n, n - 1, top_w[0], top_w[1], yaw_rate_max))
        if peak[0] > limit:
            return ("trajectory[%d]: too fast: from trajectory[%d] an agent must move at %.3f m/s at %.2f s "
                    "(%.3f with the load, %.3f to change its node's height), more than %.0f %% of v_max "
                    "%.3f m/s = %.3f m/s (give it more time)"
                    % (n, n - 1, peak[0], peak[4], peak[1], peak[2], 100 * SPEED_SHARE, v_max, limit))
    return None
