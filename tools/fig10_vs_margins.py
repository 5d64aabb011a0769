"""How good a stand-in for the rod forces is the Fig. 10 rule? (issue 15 part 4, docs/RESULTS.md)

Runs the Monte-Carlo re-balancing study (`montecarlo.study_scenario`, random tilt direction, yaw
and placement; seeded, trial k: montecarlo.trial_seed) on the lab rig with stated load masses,
and counts, per trial, whether the Fig. 10 rule was broken (compression_violations > 0) against
whether a robot tipped or slid (the statics' margins, physical_failures):

    rule holds, robot tips/slides   the rule missed a physical failure
    rule broken, every margin safe  the rule fired with no physical cause

    .venv/bin/python tools/fig10_vs_margins.py [--trials 100] [--masses 0.5,1.5,2.0]
        [--noise-mm 0,2] [--loss 0.1] [--world kinematic|mujoco]

One process (about 6 s per 100 kinematic trials on a free core, 45 s in MuJoCo)."""

import argparse
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from sim_harness.studies import montecarlo  # noqa: E402


def study(mass, trials, noise_mm, loss, world, seed=1, preset="lab"):
    sc = montecarlo.study_scenario(preset=preset, noise_height_m=noise_mm / 1000.0, loss=loss, seed=seed)
    sc.gains.update(z_tol=0.005)  # held to 2 degrees, as lab-balance (the rig's band is +-2 cm)
    sc.bodies = dict(sc.bodies, load_mass_kg=mass)
    rep, res = montecarlo.run_study(sc, trials, seed, workers=1, progress=False, world=world)
    broke = [bool(s["compression_violations"]) for s in res]
    phys = [bool(s["physical_failures"]) for s in res]
    return {
        "mass_kg": mass, "noise_mm": noise_mm, "loss": loss, "world": world, "trials": trials,
        "rule_broken": sum(broke), "physical": sum(phys),
        "both": sum(b and p for b, p in zip(broke, phys)),
        "holds_but_physical": sum(p and not b for b, p in zip(broke, phys)),
        "broken_but_safe": sum(b and not p for b, p in zip(broke, phys)),
        "neither": sum(not b and not p for b, p in zip(broke, phys)),
        "tipped": sum("tipped" in s["physical_failures"] for s in res),
        "slid": sum("slid" in s["physical_failures"] for s in res),
        "success": sum(1 for s in res if s["success"]),
        "min_slide_margin_n": rep["physics"]["min_slide_margin_n"],
        "min_tip_margin_nm": rep["physics"]["min_tip_margin_nm"],
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--masses", default="0.5,1.5,2.0", help="load masses [kg]")
    ap.add_argument("--noise-mm", default="0,2")
    ap.add_argument("--loss", type=float, default=0.1)
    ap.add_argument("--world", default="kinematic")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    print("| load | noise | loss | world | trials | Fig. 10 broken | tipped or slid (tipped / slid) | "
          "both | rule holds, robot tips/slides | rule broken, margins safe | min slide / tip margin | success |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for mass in (float(x) for x in a.masses.split(",")):
        for nz in (float(x) for x in a.noise_mm.split(",")):
            r = study(mass, a.trials, nz, a.loss if nz > 0 else 0.0, a.world, a.seed)
            print("| %g kg | %g mm | %g | %s | %d | %d | %d (%d / %d) | %d | %d | %d | %.2f N / %.3f N m | %d |" % (
                r["mass_kg"], r["noise_mm"], r["loss"], r["world"], r["trials"], r["rule_broken"],
                r["physical"], r["tipped"], r["slid"], r["both"], r["holds_but_physical"],
                r["broken_but_safe"], r["min_slide_margin_n"], r["min_tip_margin_nm"], r["success"]), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
