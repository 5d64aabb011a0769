# Helpers of test_every_controller.py and test_every_controller_step.py (not a test module):
# the registered names, realistic Measurements of a level pack, stepping a controller on them.
# Those two import the controllers under test first (controllers_under_test.py: every one, or
# the one tools/micropython_tests.py runs an interpreter for), while MicroPython's heap is still
# in one piece, then this; the checks are split in two so that each module compiles with room to
# spare in the 64 KB test heap.

import gc
import math

from shared_algo import params
from shared_algo.controller import params_for
from shared_algo.sensing import Measurement

PRESETS = ("paper-sim", "lab")
DT = 0.02  # a robot at 50 Hz [s]
# The speed limit is applied by scaling (ToggleController._field): over it only by rounding.
V_TOL = 1e-9
NEAR_ZERO = 1e-3  # "standing still" [m/s]: 1 mm/s
FAR_GOAL = (2.0, 0.5)  # goal minus load centre [m]


from controllers_under_test import names  # noqa: E402,F401  every one, or run.py --controller's


def expect_error(fn, text):
    """fn() raises ValueError whose message contains text."""
    try:
        fn()
    except ValueError as e:
        assert text in str(e), (str(e), text)
        return
    raise AssertionError("no ValueError (%s)" % text)


def scene(preset, agent):
    """Where an agent of the level pack sits: load centre at the origin, own node's floor
    projection at (circumradius, 0), the agent at its nominal spread off the node's radial line
    on its own side (side -1 clockwise). Returns a function making its Measurements."""
    g = params.geometry(preset)
    side = params.side_of(agent)
    nx = g["circumradius_m"]
    b = side * math.radians(g["spread_deg"])
    ax = nx + g["reach_m"] * math.cos(b)
    ay = g["reach_m"] * math.sin(b)

    def meas(z, goal=(0.0, 0.0), obs=(), t=0.0):
        m = Measurement()
        m.t = t
        m.node_dx = nx - ax
        m.node_dy = -ay
        m.node_z = z
        m.centre_dx = -ax
        m.centre_dy = -ay
        m.goal_dx, m.goal_dy = goal
        for dx, dy in obs:
            m.obs_dx[m.n_obs] = dx
            m.obs_dy[m.n_obs] = dy
            m.n_obs += 1
        return m

    return meas


def cases(preset, agent, p):
    """(what, Measurement) in the order a run might see them, the clock advancing DT a step."""
    meas = scene(preset, agent)
    z = p["node_z"]
    near = 0.5 * p["goal_slow"]
    obs = ((0.09, 0.0), (0.0, -0.07), (-0.065, 0.02))  # clearances 3, 1 and 0.8 cm (capped)
    out = []
    for what, dz, goal, o in (
            ("below, goal far", -0.03, FAR_GOAL, ()),
            ("below, goal far", -0.03, FAR_GOAL, ()),
            ("above, goal far", 0.03, FAR_GOAL, ()),
            ("below, obstacles", -0.03, FAR_GOAL, obs),
            ("above, obstacles, at the goal", 0.03, (0.0, 0.0), obs),
            ("level, obstacles", 0.0, FAR_GOAL, obs),
            ("level, goal far", 0.0, FAR_GOAL, ()),
            ("level, goal near", 0.0, (near, 0.0), ()),
            ("below, at the goal", -0.03, (0.0, 0.0), ()),
            ("above, at the goal", 0.03, (0.0, 0.0), ()),
            ("level, at the goal", 0.0, (0.0, 0.0), ())):
        out.append((what, meas(z + dz, goal, o, DT * len(out))))
    return out


def speed(v):
    return math.sqrt(v[0] * v[0] + v[1] * v[1])


def run(k, seq):
    out = []
    for what, m in seq:
        v = k.step(m)
        assert isinstance(v, tuple) and len(v) == 2, (k.name, what, v)
        out.append((float(v[0]), float(v[1])))
    return out


def each():
    """(name, preset, agent, params) for every registered controller, preset and agent."""
    for name in names():
        for preset in PRESETS:
            p = params_for(name, preset, {})
            for agent in range(params.N_AGENTS):
                gc.collect()  # a fresh heap for each (MicroPython: a controller's state in one piece)
                yield name, preset, agent, p


