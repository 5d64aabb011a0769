# The hand-built pack state shared by test_sensing.py and test_information_limit.py (not a test).

import math

from shared_algo.params import N_AGENTS
from shared_algo.sensing import Measurement, PackState, sense

RANGE = 0.5   # sensor range [m]
RADIUS = 0.06  # agent footprint [m]
FAR = 50.0     # out of everybody's range [m]


def close(a, b, tol=1e-12):
    return abs(a - b) <= tol


def state():
    """Nodes on a 0.3 m circle about the origin; agent 0 at (0.4, -0.18) with agent 1 in range;
    agents 2..5 far away, spread out so none sees another."""
    s = PackState()
    for j in range(3):
        a = j * 2.0 * math.pi / 3.0
        s.nx[j] = 0.3 * math.cos(a)
        s.ny[j] = 0.3 * math.sin(a)
        s.nz[j] = 0.20 + 0.01 * j
    s.ax[0], s.ay[0] = 0.4, -0.18
    s.ax[1], s.ay[1] = 0.4, 0.18
    for k in range(2, N_AGENTS):
        s.ax[k], s.ay[k] = FAR * k, -FAR
    for k in range(N_AGENTS):
        s.heading[k] = 0.3 * k
    s.goal_x, s.goal_y = 1.0, 2.0
    s.t = 12.5
    return s


def returns(m):
    # obstacle returns as a sorted list of (dx, dy), rounded so the order ignores float noise
    return sorted([(round(m.obs_dx[k], 9), round(m.obs_dy[k], 9)) for k in range(m.n_obs)])


def fields(m):
    n = m.n_obs
    return (m.t, m.heading, m.node_dx, m.node_dy, m.node_z, m.centre_dx, m.centre_dy,
            m.goal_dx, m.goal_dy, n, m.obs_dx[:n], m.obs_dy[:n])


def look(s, i=0):
    return sense(s, i, RANGE, RADIUS, Measurement())


def clone(s):
    c = PackState()
    for name in ("ax", "ay", "heading", "nx", "ny", "nz"):
        getattr(c, name)[:] = getattr(s, name)
    c.goal_x, c.goal_y, c.t = s.goal_x, s.goal_y, s.t
    c.discs = list(s.discs)
    c.polys = list(s.polys)
    return c


def sees(s, i, k):
    dx, dy = s.ax[k] - s.ax[i], s.ay[k] - s.ay[i]
    return math.sqrt(dx * dx + dy * dy) - RADIUS <= RANGE
