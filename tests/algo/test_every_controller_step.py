# Every controller in the registry (shared_algo/controller.py CONTROLLERS), whatever its name,
# stepped as a user would check it before putting it on a robot: for every agent and both
# presets, on realistic Measurements (below / above the desired height, obstacles, goal far,
# near, reached): finite velocities within v_max, moving when it should
# (test_every_controller_rest.py: at rest at the goal, and the same again after reset()). Runs
# under CPython (pytest) and MicroPython (tests/algo/run.py, via tests/test_on_micropython.py).

import gc

from shared_algo.controller import controller_class

from controllers_under_test import names

ONCE_PER_CONTROLLER = True  # tools/micropython_tests.py: each controller in an interpreter of its own

for _name in names():  # first, while the heap is in one piece (every_controller.py)
    gc.collect()
    controller_class(_name)
gc.collect()

import math  # noqa: E402

from shared_algo.controller import make_controller, params_for  # noqa: E402

from every_controller import (FAR_GOAL, NEAR_ZERO, V_TOL, cases, each, run, scene,  # noqa: E402
                              speed)

# -- the step on realistic Measurements ---------------------------------------------------------

def test_every_controller_gives_finite_velocities_within_v_max():
    for name, preset, agent, p in each():
        for over in ({}, {"v_max": 0.03}):
            q = params_for(name, preset, over)
            k = make_controller(name, agent, q)
            seq = cases(preset, agent, q)
            for (what, m), v in zip(seq, run(k, seq)):
                where = (name, preset, agent, over, what, v)
                assert math.isfinite(v[0]) and math.isfinite(v[1]), where
                assert speed(v) <= q["v_max"] * (1.0 + V_TOL), where
            k = seq = None


def test_every_controller_balances_and_carries():
    # below the desired height it moves towards its node's floor projection (which lifts the
    # node, Sec. IV.B), above it away; level with the goal far it heads for the goal
    for name, preset, agent, p in each():
        meas = scene(preset, agent)
        for dz in (-0.03, 0.03):
            k = make_controller(name, agent, p)
            m = meas(p["node_z"] + dz)
            v = k.step(m)
            assert speed(v) > NEAR_ZERO, (name, preset, agent, dz, v)
            assert (v[0] * m.node_dx + v[1] * m.node_dy) * dz < 0.0, (name, preset, agent, dz, v)
        k = make_controller(name, agent, p)
        v = k.step(meas(p["node_z"], FAR_GOAL))
        assert v[0] * FAR_GOAL[0] + v[1] * FAR_GOAL[1] > 0.0, (name, preset, agent, v)
