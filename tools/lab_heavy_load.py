"""The lab failure in both worlds (docs/PHYSICS.md, issue 15 part 4): lab-heavy-load's start with
load masses 0.5-2.5 kg, run in the kinematic world (its statics' verdict) and in MuJoCo (what its
contacts show: tipped / slid), one markdown row per mass.

    .venv/bin/python tools/lab_heavy_load.py [--masses 0.5,1,1.5,2,2.5]

Deterministic (the scenario's seed); about 10 s of CPU a mass."""

import argparse
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from sim_harness import runner, scenario  # noqa: E402


def verdict(s):
    return "success" if s["success"] else ", ".join(s["failures"])


def row(mass):
    sc = scenario.load("lab-heavy-load")
    sc.bodies = dict(sc.bodies, load_mass_kg=mass)
    k = runner.run(sc, record=False).metrics.summary()
    m = runner.run(sc, record=False, world="mujoco").metrics.summary()
    return ("| %.1f kg | %.2f N / %.3f N m: %s | %s | %s | %s | %.1f deg, %.1f mm, %.1f mm, %.1f mm | %s "
            "| %.2f N / %.2f N |" % (
                mass, k["min_slide_margin_n"], k["min_tip_margin_nm"], ", ".join(k["physical_failures"]) or "safe",
                verdict(k), verdict(m), ", ".join(m["physical_failures"]) or "none",
                m["robot_max_tilt_deg"], 1e3 * max(0.0, m["wheel_lift_max_m"]),
                1e3 * m["ground_lost_window_max_m"], 1e3 * m["wheel_slip_max_m"],
                ", ".join(m["statics_physical_failures"]) or "safe",
                m["rod_force_gap_rms_n"], m["rod_force_gap_max_n"]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--masses", default="0.5,1,1.5,2,2.5", help="load masses [kg], comma-separated")
    a = ap.parse_args(argv)
    print("| load | statics: slide / tip margin | kinematic | MuJoCo | MuJoCo: physical_failures "
          "| MuJoCo: tilt, wheel lift, pushed within 1 s, wheel slip | statics at MuJoCo's postures "
          "| rod forces, MuJoCo vs statics (RMS / max) |")
    print("|---|---|---|---|---|---|---|---|")
    for mass in (float(v) for v in a.masses.split(",")):
        print(row(mass), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
