"""The simulator's half of `pack bench`: closed-loop steps per second and the Monte-Carlo wall
time (the controller on MicroPython is host/fleet/bench_micropython.py's half)."""

import time

from sim_harness import runner
from sim_harness.studies import montecarlo


def steps_per_second(trials=20, seed=1):
    """Single-process closed-loop ticks per second (6 sensing calls, 6 controllers, kinematics)."""
    sc = montecarlo.study_scenario()
    steps = int(round(sc.duration_s * sc.rate_hz))
    t0 = time.perf_counter()
    for k in range(trials):
        runner.run(sc, record=False, seed=montecarlo.trial_seed(seed, k))
    wall = time.perf_counter() - t0
    return trials * steps / wall


def main(trials=1000, workers=None):
    sps = steps_per_second()
    print("closed loop, one process: %.0f steps/s (%.1f us/step)" % (sps, 1e6 / sps))
    sc = montecarlo.study_scenario()
    rep, _ = montecarlo.run_study(sc, trials, seed=1, workers=workers, progress=False)
    print("montecarlo: %d trials of %.0f s at %.0f Hz on %d workers: %.1f s wall (%.0f steps/s), "
          "success %.1f%%" % (trials, sc.duration_s, sc.rate_hz, rep["workers"], rep["wall_s"],
                              rep["steps_per_s"], 100 * rep["success_rate"]))
    return rep
