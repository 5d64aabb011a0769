# Every controller in the registry (shared_algo/controller.py CONTROLLERS), whatever its name,
# coming to rest as a user would check it before putting it on a robot: for every agent and
# both presets, standing still level at the goal with nothing around, from the start and after a
# run, and the same outputs again after reset() (test_every_controller_step.py: the step itself).
# Runs under CPython (pytest) and MicroPython (tests/algo/run.py, via tests/test_on_micropython.py).

import gc

from shared_algo.controller import controller_class

from controllers_under_test import names

ONCE_PER_CONTROLLER = True  # tools/micropython_tests.py: each controller in an interpreter of its own

for _name in names():  # first, while the heap is in one piece (every_controller.py)
    gc.collect()
    controller_class(_name)
gc.collect()

from shared_algo.controller import make_controller  # noqa: E402

from every_controller import DT, NEAR_ZERO, cases, each, run, scene, speed  # noqa: E402

# -- at rest, and again after reset ------------------------------------------------------------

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
        k = seq = v = meas = None  # garbage at each()'s collection: the next controller in one piece


def test_every_controller_repeats_itself_after_reset():
    for name, preset, agent, p in each():
        k = make_controller(name, agent, p)
        fresh = make_controller(name, agent, p)  # made before the run scatters its results
        seq = cases(preset, agent, p)
        first = run(k, seq)
        k.reset()
        assert run(k, seq) == first, (name, preset, agent)
        assert run(fresh, seq) == first, (name, preset, agent)
        k.set_params(p)  # set_params with the same values changes nothing either
        k.reset()
        assert run(k, seq) == first, (name, preset, agent)
        k = fresh = seq = first = None  # freed before the next one is made (MicroPython's small heap)
