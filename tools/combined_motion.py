"""The toggle (or any controller) on one segment that lifts the load 6 cm, turns it 90 degrees
and carries it 1 m at once, in T seconds, from random starts with 2 mm height noise and 10 %
loss: what docs/RESULTS.md's "Why the toggle failed on lift + turn + carry at once" table
measures. The trajectory is built in code, so sim_harness.pace does not stop it at load time;
its verdict is printed beside each row.

    python tools/combined_motion.py toggle 40 15,20,30
"""

import dataclasses
import sys

from sim_harness import runner, scenario
from sim_harness.pace import pace_problem

SEED0 = 1000  # trials use the runner seeds SEED0 .. SEED0 + n - 1


def main(argv):
    ctrl, n, periods = argv[0], int(argv[1]), [float(x) for x in argv[2].split(",")]
    base = scenario.load("tip")
    for T in periods:
        traj = [{"t_s": 2.0}, {"t_s": 2.0 + T, "height_m": 0.27424, "yaw_deg": 90.0, "xy": [1.0, 0.0]},
                {"t_s": 4.0 + T}]
        sc = dataclasses.replace(base, duration_s=T + 8, trajectory=traj, random_start=True, tilt_deg=0.0,
                                 noise_height_m=0.002, loss=0.1)
        plan, g = sc.trajectory_plan(), sc.geometry
        why = pace_problem(plan, g["circumradius_m"], g["joint_z_m"], g["rod_m"],
                           sc.controller_params()["v_max"], plan.yaw_rate_max)
        fails, ok, worst = {}, 0, [0.0, 0.0, 0.0]
        for seed in range(SEED0, SEED0 + n):
            s = runner.run(sc, controller=ctrl, record=False, seed=seed).metrics.summary()
            ok += s["success"]
            for f in s["failures"]:
                fails[f] = fails.get(f, 0) + 1
            for k, key in enumerate(("orientation_error_deg", "yaw_error_deg", "height_error_m")):
                worst[k] = max(worst[k], s["trajectory_rms_" + key])
        print("%s T=%g s: %d/%d succeed, failures %s; worst RMS tilt %.2f deg, yaw %.2f deg, height %.1f mm; "
              "pace: %s" % (ctrl, T, ok, n, fails, worst[0], worst[1], 1000 * worst[2], why or "accepted"),
              flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
