"""Rod forces at rest, statics against MuJoCo, over random assembled postures; and MuJoCo's step
cost. Prints the figures docs/PHYSICS.md quotes.

    .venv/bin/python tools/statics_vs_mujoco.py [--postures 10] [--steps 1000]
"""
import argparse
import pathlib
import random
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from shared_algo.params import geometry  # noqa: E402
from sim_harness import placement, scenario  # noqa: E402
from sim_harness.worlds import bodies, mujoco_model, statics  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--postures", type=int, default=10, help="per preset")
    ap.add_argument("--steps", type=int, default=1000, help="1 ms steps to rest")
    args = ap.parse_args()
    for preset in ("lab", "paper-sim"):
        body = bodies.bodies(preset, dict(load_mass_kg=1.3, rod_mass_kg=0.2, drive_force_n=50.0,
                                          mu=3.0, robot_mass_kg=3.0,
                                          load_com_m=(0.02, -0.01, 0.01)))
        g = geometry(preset)
        sc = scenario.load("balance")
        sc.preset = preset
        sc.random_start = True
        worst_abs = worst_rel = worst_kin = worst_anchor = 0.0
        step_s = 0.0
        for seed in range(args.postures):
            pack = placement.start_configuration(sc, random.Random(seed)).pack
            a0 = np.column_stack([pack.ax, pack.ay])
            n0 = np.column_stack([pack.nx, pack.ny, pack.nz])
            p = mujoco_model.MujocoPack(g, body, a0, n0)
            t = time.perf_counter()
            p.step(args.steps)
            step_s += time.perf_counter() - t
            got = p.rod_forces()
            want = statics.solve(*p.posture(), g, body).forces_n
            kin = statics.solve(a0, n0, g, body).forces_n
            scale = np.abs(want).max()
            worst_abs = max(worst_abs, np.abs(got - want).max())
            worst_rel = max(worst_rel, np.abs(got - want).max() / scale)
            worst_kin = max(worst_kin, np.abs(got - kin).max() / scale)
            worst_anchor = max(worst_anchor, p.anchor_error_m())
        n = args.postures * args.steps
        print("%-9s %d postures: |MuJoCo - statics| max %.2e N (%.2e of the largest rod force); "
              "against the kinematic (unsagged) posture %.2e; anchors within %.1e m; "
              "%.1f us/step, %.0fx real time" % (preset, args.postures, worst_abs, worst_rel,
                                                 worst_kin, worst_anchor, 1e6 * step_s / n,
                                                 0.001 * n / step_s))


if __name__ == "__main__":
    main()
