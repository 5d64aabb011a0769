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


def mujoco_speed(trials=3, seed=1, physics_steps=2000):
    """The MuJoCo world's speed on one core: its physics alone (the study's start posture stepped
    `physics_steps` times at 1 ms: steps/s, us/step, real-time factor) and the closed loop
    (`trials` trials of the Monte-Carlo study in runner.run(world="mujoco"): control ticks/s,
    physics steps/s, real-time factor = simulated s / wall s). None when mujoco is not installed."""
    try:
        from sim_harness.worlds.mujoco_model import MujocoWorld
    except ImportError:
        return None
    import random
    from sim_harness.placement import start_configuration
    sc = montecarlo.study_scenario()
    st = start_configuration(sc, random.Random(montecarlo.trial_seed(seed, 0)))
    world = MujocoWorld(sc.geometry, sc.body_params(), st.pack, 1.0 / sc.rate_hz, headings=st.headings)
    t0 = time.perf_counter()
    world.sim.step(physics_steps)
    wall = time.perf_counter() - t0
    dt = world.sim.model.opt.timestep
    out = {"timestep_s": dt, "physics_steps_per_s": physics_steps / wall,
           "physics_us_per_step": 1e6 * wall / physics_steps,
           "physics_real_time_factor": physics_steps * dt / wall}
    ticks = int(round(sc.duration_s * sc.rate_hz))
    t0 = time.perf_counter()
    for k in range(trials):
        runner.run(sc, record=False, seed=montecarlo.trial_seed(seed, k), world="mujoco")
    wall = time.perf_counter() - t0
    out.update({"trials": trials, "simulated_s": trials * sc.duration_s, "wall_s": wall,
                "control_ticks_per_s": trials * ticks / wall,
                "closed_loop_physics_steps_per_s": trials * sc.duration_s / dt / wall,
                "real_time_factor": trials * sc.duration_s / wall})
    return out


def main(trials=1000, workers=None, mujoco=True):
    sps = steps_per_second()
    print("closed loop, one process: %.0f steps/s (%.1f us/step)" % (sps, 1e6 / sps))
    if mujoco:
        mj = mujoco_speed()
        if mj is None:
            print("MuJoCo world: not installed (pip install -e '.[physics]')")
        else:
            print("MuJoCo world, one process: physics %.0f steps/s (%.1f us/step at %g ms, %.0fx real time); "
                  "closed loop %.0f control ticks/s, %.0f physics steps/s, %.1fx real time (%d trials of %.0f s)"
                  % (mj["physics_steps_per_s"], mj["physics_us_per_step"], 1e3 * mj["timestep_s"],
                     mj["physics_real_time_factor"], mj["control_ticks_per_s"],
                     mj["closed_loop_physics_steps_per_s"], mj["real_time_factor"], mj["trials"],
                     mj["simulated_s"] / mj["trials"]))
    sc = montecarlo.study_scenario()
    rep, _ = montecarlo.run_study(sc, trials, seed=1, workers=workers, progress=False)
    print("montecarlo: %d trials of %.0f s at %.0f Hz on %d workers: %.1f s wall (%.0f steps/s), "
          "success %.1f%%" % (trials, sc.duration_s, sc.rate_hz, rep["workers"], rep["wall_s"],
                              rep["steps_per_s"], 100 * rep["success_rate"]))
    return rep
