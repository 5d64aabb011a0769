# The one sensing function: full pack state -> what one agent may know (Sections II.A, IV.B).
# The simulator and the mocap relay both call sense(); nothing else builds measurements,
# so the paper's information limit is enforced here, once.

import math

from shared_algo.params import MAX_OBS, N_AGENTS, node_of


class PackState:
    """Full pack state, world frame (x, y on the floor, z up), as the simulator or relay knows it.

    ax, ay    agent centres [m], 6 each
    heading   agent headings [rad, CCW from +x], 6
    nx, ny, nz  node (load corner) positions [m], 3 each
    goal_x, goal_y  goal of the load centre [m]
    discs     static obstacles [(x, y, r)] [m]
    polys     static obstacles [((x, y), ...)] polygon vertices [m]
    t         time [s]
    """

    def __init__(self):
        self.ax = [0.0] * N_AGENTS
        self.ay = [0.0] * N_AGENTS
        self.heading = [0.0] * N_AGENTS
        self.nx = [0.0] * 3
        self.ny = [0.0] * 3
        self.nz = [0.0] * 3
        self.goal_x = 0.0
        self.goal_y = 0.0
        self.discs = []
        self.polys = []
        self.t = 0.0


class Measurement:
    """One agent's measurement. Vectors are world-frame (the compass makes them so),
    relative to the agent's own centre.

    t                    time stamp [s]
    heading              own heading from the compass [rad]
    node_dx, node_dy     floor projection of own node minus own position [m] (v_b, Sec. IV.B)
    node_z               own node's height above the floor [m] (from the rod angle)
    centre_dx, centre_dy load centre's floor projection minus own position [m]
    goal_dx, goal_dy     goal minus load centre [m] (the pack's direction of travel)
    n_obs                obstacle returns in range (<= MAX_OBS)
    obs_dx, obs_dy       nearest point of each return minus own position [m]
    """

    def __init__(self):
        self.t = 0.0
        self.heading = 0.0
        self.node_dx = 0.0
        self.node_dy = 0.0
        self.node_z = 0.0
        self.centre_dx = 0.0
        self.centre_dy = 0.0
        self.goal_dx = 0.0
        self.goal_dy = 0.0
        self.n_obs = 0
        self.obs_dx = [0.0] * MAX_OBS
        self.obs_dy = [0.0] * MAX_OBS

    def copy_from(self, other):
        self.t = other.t
        self.heading = other.heading
        self.node_dx = other.node_dx
        self.node_dy = other.node_dy
        self.node_z = other.node_z
        self.centre_dx = other.centre_dx
        self.centre_dy = other.centre_dy
        self.goal_dx = other.goal_dx
        self.goal_dy = other.goal_dy
        n = other.n_obs
        self.n_obs = n
        for k in range(n):
            self.obs_dx[k] = other.obs_dx[k]
            self.obs_dy[k] = other.obs_dy[k]


_CONTACT = 1e-4  # length of the return reported for an obstacle in contact [m]


def _add_return(m, dx, dy, d):
    # Keep the MAX_OBS nearest returns; d is the distance to the return [m].
    n = m.n_obs
    if n < MAX_OBS:
        m.obs_dx[n] = dx
        m.obs_dy[n] = dy
        m.n_obs = n + 1
        return
    far, fd = 0, -1.0
    for k in range(MAX_OBS):
        kd = m.obs_dx[k] * m.obs_dx[k] + m.obs_dy[k] * m.obs_dy[k]
        if kd > fd:
            far, fd = k, kd
    if d * d < fd:
        m.obs_dx[far] = dx
        m.obs_dy[far] = dy


def nearest_on_polygon(px, py, poly):
    """Nearest point (x, y) on the boundary of a polygon [(x, y), ...] to (px, py)."""
    bx, by, bd = 0.0, 0.0, 1e300
    n = len(poly)
    for k in range(n):
        x0, y0 = poly[k]
        x1, y1 = poly[(k + 1) % n]
        ex, ey = x1 - x0, y1 - y0
        ee = ex * ex + ey * ey
        s = ((px - x0) * ex + (py - y0) * ey) / ee if ee > 0.0 else 0.0
        if s < 0.0:
            s = 0.0
        elif s > 1.0:
            s = 1.0
        qx, qy = x0 + s * ex, y0 + s * ey
        d = (qx - px) * (qx - px) + (qy - py) * (qy - py)
        if d < bd:
            bx, by, bd = qx, qy, d
    return bx, by


def inside_polygon(px, py, poly):
    """Whether (px, py) lies inside the polygon [(x, y), ...] (even-odd rule)."""
    inside = False
    n = len(poly)
    for k in range(n):
        x0, y0 = poly[k]
        x1, y1 = poly[(k + 1) % n]
        if (y0 > py) != (y1 > py) and px < x0 + (py - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


def sense(state, i, sensor_range, agent_radius, m):
    """Fill Measurement m with what agent i may know of `state`; returns m.

    sensor_range  [m] obstacle returns farther than this from the agent's centre are not seen
    agent_radius  [m] footprint of the other agents (they are obstacles too)
    """
    x = state.ax[i]
    y = state.ay[i]
    j = node_of(i)
    m.t = state.t
    m.heading = state.heading[i]
    m.node_dx = state.nx[j] - x
    m.node_dy = state.ny[j] - y
    m.node_z = state.nz[j]
    cx = (state.nx[0] + state.nx[1] + state.nx[2]) / 3.0
    cy = (state.ny[0] + state.ny[1] + state.ny[2]) / 3.0
    m.centre_dx = cx - x
    m.centre_dy = cy - y
    m.goal_dx = state.goal_x - cx
    m.goal_dy = state.goal_y - cy
    m.n_obs = 0
    # other agents: nearest point of their footprint
    for k in range(N_AGENTS):
        if k == i:
            continue
        dx = state.ax[k] - x
        dy = state.ay[k] - y
        dc = math.sqrt(dx * dx + dy * dy)
        d = dc - agent_radius
        if d <= sensor_range and dc > 0.0:
            if d < _CONTACT:
                d = _CONTACT  # overlapping footprints: a return at the contact
            f = d / dc
            _add_return(m, dx * f, dy * f, d)
    for ox, oy, r in state.discs:
        dx = ox - x
        dy = oy - y
        dc = math.sqrt(dx * dx + dy * dy)
        d = dc - r
        if d <= sensor_range and dc > 0.0:
            if d < _CONTACT:
                d = _CONTACT
            f = d / dc
            _add_return(m, dx * f, dy * f, d)
    for poly in state.polys:
        qx, qy = nearest_on_polygon(x, y, poly)
        dx = qx - x
        dy = qy - y
        d = math.sqrt(dx * dx + dy * dy)
        if inside_polygon(x, y, poly):
            # inside: a contact return on the far side, so repulsion points out the nearest way
            f = -_CONTACT / d if d > 0.0 else 0.0
            _add_return(m, dx * f, dy * f, _CONTACT)
        elif d <= sensor_range:
            _add_return(m, dx, dy, d)
    return m
