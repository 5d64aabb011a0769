"""Kinematics against MuJoCo, open loop (issue 15, part 3): a kinematic run's recorded agent paths
drive MuJoCo's robots (no controllers) and the load's nodes are compared tick by tick
(sim_harness/worlds/open_loop.py). One row per drive, to tell apart what MuJoCo's constraint
softness (with the load's inertia) contributes and what the drive servos' lag and force limit do.
Prints the table docs/PHYSICS.md quotes (about 40 s).

    .venv/bin/python tools/open_loop_replay.py [--scenario balance --scenario obstacle-course]
"""
import argparse
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sim_harness import runner, scenario  # noqa: E402
from sim_harness.worlds import open_loop  # noqa: E402

# (label, drive, servo kp [N/m], kv [N s/m] or None for the model's, drive force [N] or None)
ROWS = (
    ("robots exact (softness and the load's inertia alone)", "exact", None, None, None),
    ("servo as modelled: 10 ms, the preset's drive force", "servo", None, None, None),
    ("servo 10 ms, 100 N (its lag alone)", "servo", None, None, 100.0),
    ("servo 1 ms ([bodies] drive_tau_s = 0.001), 100 N", "servo", 0.001, None, 100.0),
)


def first_over(rep, bound_m):
    k = np.nonzero(rep.node_gap_m > bound_m)[0]
    return "never" if not len(k) else "%.2f s" % rep.t[k[0]]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", action="append", help="built-in scenario (repeatable; default balance, obstacle-course)")
    args = ap.parse_args()
    for name in args.scenario or ("balance", "obstacle-course"):
        try:
            sc = scenario.load(name)
        except scenario.ScenarioError as e:
            sys.exit("open_loop_replay: --scenario: %s" % e)
        run = runner.run(sc)
        s = run.metrics.summary()
        slide = s.get("first_slide_s")
        print("%s (%s, %g s, %s controller, kinematic: %s): statics' smallest sliding margin %.2f N%s"
              % (name, sc.preset, sc.duration_s, run.controllers[0].name,
                 "success" if s["success"] else "FAILED", s["min_slide_margin_n"],
                 ", a robot slides from %.2f s" % slide if slide is not None else ""))
        print("  | drive | largest node gap (at) | median | after the first 1 s | first over 1 mm / 1 cm "
              "| largest robot gap | largest anchor gap | wall |")
        for label, drive, tau, _, force in ROWS:
            body = sc.body_params()
            if force is not None:
                body = dict(body, drive_force_n=force)
            if tau is not None:  # the servo's bandwidth (mujoco_model.servo_gains)
                body = dict(body, drive_tau_s=tau)
            t0 = time.perf_counter()
            rep = open_loop.replay(run, drive, body)
            wall = time.perf_counter() - t0
            r = rep.summary()
            later = rep.node_gap_m[rep.t > 1.0].max()
            print("  | %s | %.4f mm (%.2f s) | %.4f mm | %.4f mm | %s / %s | %.4f mm | %.4f mm | %.1f s |"
                  % (label, 1e3 * r["max_node_gap_m"], r["at_s"], 1e3 * r["median_node_gap_m"], 1e3 * later,
                     first_over(rep, 1e-3), first_over(rep, 1e-2), 1e3 * r["max_agent_gap_m"],
                     1e3 * r["max_anchor_m"], wall))


if __name__ == "__main__":
    main()
