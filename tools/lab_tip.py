"""`tip`'s trajectory (8 degrees about an edge, held, back level) on the `lab` geometry, whose
rod joints sit 0.11 m above the floor so that a rod's push can tip a robot, against holding the
load level, with trim in the MuJoCo world (docs/RESULTS.md, issue 16, "The MuJoCo world").
With z_tol at the lab rig's +-2 cm band and at 5 mm.

    python tools/lab_tip.py [kinematic|mujoco]
"""

import dataclasses
import math
import sys

from sim_harness import runner, scenario


def main(world="mujoco"):
    base = scenario.load("tip")
    R = 0.35 / math.sqrt(3.0)  # the lab load's circumradius [m]; node height 0.44 m
    tipped = [{"t_s": 1.0},
              {"t_s": 4.0, "height_m": 0.44 - 0.5 * R * math.sin(math.radians(8.0)), "tilt_deg": 8.0,
               "tilt_dir_deg": 90.0},
              {"t_s": 9.0}, {"t_s": 12.0, "height_m": 0.44, "tilt_deg": 0.0}]
    for label, traj in (("level", [{"t_s": 1.0}, {"t_s": 12.0}]), ("tip 8 deg", tipped)):
        for z_tol in (0.02, 0.005):
            sc = dataclasses.replace(base, preset="lab", trajectory=traj, name="lab-tip", gains={"z_tol": z_tol})
            s = runner.run(sc, controller="trim", record=False, world=world).metrics.summary()
            print("%-9s z_tol %.3f m: %s; orientation error RMS %.2f, max %.2f deg; rods: compression up to %.2f N; "
                  "smallest tipping margin %.3f N m, sliding %.2f N"
                  % (label, z_tol, "success" if s["success"] else ", ".join(s["failures"]),
                     s["trajectory_rms_orientation_error_deg"], s["trajectory_max_orientation_error_deg"],
                     s["rod_max_compression_n"], s["min_tip_margin_nm"], s["min_slide_margin_n"]), flush=True)


if __name__ == "__main__":
    main(*sys.argv[1:])
