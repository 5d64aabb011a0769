# Every controller in the registry (shared_algo/controller.py CONTROLLERS), whatever its name,
# stepped as a user would check it before putting it on a robot: for every agent and both
# presets, on realistic Measurements (below / above the desired height, obstacles, goal far,
# near, reached): finite velocities within v_max, moving when it should, standing still level at
# the goal with nothing around, and the same outputs again after reset(). Runs under CPython
# (pytest) and MicroPython (tests/algo/run.py, via tests/test_on_micropython.py).

import gc

from shared_algo.controller import CONTROLLERS, controller_class

for _name in CONTROLLERS:  # first, while the heap is in one piece (every_controller.py)
    gc.collect()
    controller_class(_name)
gc.collect()

import math  # noqa: E402

from shared_algo.controller import make_controller, params_for  # noqa: E402

from every_controller import (DT, FAR_GOAL, NEAR_ZERO, V_TOL, cases, each, run,  # noqa: E402
                              scene, speed)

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
    # below or above the desired height it moves; level with the goal far it heads for the goal
    for name, preset, agent, p in each():
        meas = scene(preset, agent)
        for dz in (-0.03, 0.03):
            k = make_controller(name, agent, p)
            v = k.step(meas(p["node_z"] + dz))
            assert speed(v) > NEAR_ZERO, (name, preset, agent, dz, v)
        k = make_controller(name, agent, p)
        v = k.step(meas(p["node_z"], FAR_GOAL))
        assert v[0] * FAR_GOAL[0] + v[1] * FAR_GOAL[1] > 0.0, (name, preset, agent, v)


def test_every_controller_stands_still_level_at_the_goal_with_nothing_around():
    for name, preset, agent, p in each():
        meas = scene(preset, agent)
        k = make_controller(name, agent, p)
        for i in range(5):  # from the start: a robot set down level at the goal does not move
            v = k.step(meas(p["node_z"], t=i * DT))
            assert speed(v) <= NEAR_ZERO, (name, preset, agent, "fresh", i, v)
        seq = cases(preset, agent, p)
        run(k, seq)  # after a run that ends there, it comes to rest within a second
        t0 = seq[-1][1].t
        for i in range(50):
            v = k.step(meas(p["node_z"], t=t0 + (i + 1) * DT))
        assert speed(v) <= NEAR_ZERO, (name, preset, agent, "after a run", v)


def test_every_controller_repeats_itself_after_reset():
    for name, preset, agent, p in each():
        k = make_controller(name, agent, p)
        seq = cases(preset, agent, p)
        first = run(k, seq)
        k.reset()
        assert run(k, seq) == first, (name, preset, agent)
        assert run(make_controller(name, agent, p), seq) == first, (name, preset, agent)
        k.set_params(p)  # set_params with the same values changes nothing either
        k.reset()
        assert run(k, seq) == first, (name, preset, agent)
        k = seq = first = None  # freed before the next one is made (MicroPython's small heap)
