# The hand-built scene shared by test_controller.py and test_compression_rule.py (not a test).
#
# World frame: load centre C at the origin, the agent's node N at (0.3, 0), so the ray C -> N
# is the +x axis. Agent 0 (side -1) belongs on its clockwise side (y < 0), agent 1 (side +1)
# on its counter-clockwise side (y > 0).

import math

from shared_algo import params
from shared_algo.controller import make_controller
from shared_algo.sensing import Measurement

C = (0.0, 0.0)
N = (0.3, 0.0)
REACH = 0.21  # paper-sim horizontal rod reach [m]
A0 = (N[0] + REACH * math.cos(-math.pi / 3), N[1] + REACH * math.sin(-math.pi / 3))
FAR_GOAL = (2.0, 0.0)  # goal minus load centre, along the ray [m]
P = params.controller_params("paper-sim")  # expected values come from here, not the controller


def close(a, b, tol=1e-12):
    return abs(a - b) <= tol


def meas(a, z, goal=(0.0, 0.0), obs=(), n=N, c=C):
    """Measurement for an agent at world point a, node at n (height z), load centre at c,
    goal minus centre `goal`, obstacle returns `obs` relative to the agent."""
    m = Measurement()
    m.node_dx = n[0] - a[0]
    m.node_dy = n[1] - a[1]
    m.node_z = z
    m.centre_dx = c[0] - a[0]
    m.centre_dy = c[1] - a[1]
    m.goal_dx, m.goal_dy = goal
    for dx, dy in obs:
        m.obs_dx[m.n_obs] = dx
        m.obs_dy[m.n_obs] = dy
        m.n_obs += 1
    return m


def ctrl(agent=0, **overrides):
    """A fresh toggle controller with paper-sim parameters and these overrides."""
    return make_controller("toggle", agent, params.controller_params("paper-sim", **overrides))


def unit(dx, dy):
    d = math.sqrt(dx * dx + dy * dy)
    return dx / d, dy / d


def rot(p, th):
    c, s = math.cos(th), math.sin(th)
    return (c * p[0] - s * p[1], s * p[0] + c * p[1])
