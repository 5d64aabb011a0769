"""Physical parameters of the pack (masses, friction, drive limit), keyed by geometry preset.

The paper gives none of these; every value below is a stated assumption, with its unit and why.
They live here, host side, and not in shared_algo.params: the robots never need them, and
shared_algo is deployed to the robots and heap-tested on MicroPython.

A scenario's TOML overrides any of them in a [bodies] table, e.g.

    [bodies]
    load_mass_kg = 3.0
    mu = 0.4

Fields (SI units):
  load_mass_kg        mass of the triangular load [kg]
  load_com_m          the load's centre of mass in the load frame [m], (x, y, z): origin at the
                      nodes' centroid, x towards node 0, z along the triangle's normal
                      (sim_harness.worlds.cspace.load_pose); (0, 0, 0) = at the centroid
  rod_mass_kg         mass of one rod, uniform along it [kg]; half its weight hangs on each joint
  robot_mass_kg       mass of one robot, rod joint excluded [kg]
  wheel_base_m        radius of the circle through the wheels' floor contacts [m]
  tip_arm_m           distance from the robot's centre to its tipping edge, in the direction of
                      the rod's horizontal push [m]. Three omni wheels at wheel_base_m give a
                      triangular support whose edges are wheel_base_m / 2 from the centre: the
                      worst direction, taken for every push (conservative)
  mu                  wheel-floor friction coefficient [-]
  drive_force_n       the largest horizontal force the drive holds against (motor stall torque
                      through the wheels, all wheels together) [N]
  drive_tau_s         the drive's bandwidth: the time constant [s] of its velocity loop, the
                      robot's mass over the servo's velocity gain (m / kv); 0.01 s = a
                      bandwidth of 1 / (2 pi tau) = 15.9 Hz. Used by the MuJoCo world only
                      (sim_harness.worlds.mujoco_model.servo_gains); the statics and the
                      kinematic world have no drive dynamics
  gravity_mps2        [m/s^2]
"""

import math

FIELDS = ("load_mass_kg", "load_com_m", "rod_mass_kg", "robot_mass_kg", "wheel_base_m",
          "tip_arm_m", "mu", "drive_force_n", "drive_tau_s", "gravity_mps2")

# The lab rig (Section VI.B): small ESP32 omni robots, 0.06 m footprint radius, a 0.35 m
# triangle of light rods. Assumed: a 0.5 kg load (plywood or acrylic triangle with markers),
# 0.05 kg rods (aluminium tube with two ball joints), 1.0 kg robots (three N20-class gear motors,
# battery, board), wheels at 0.045 m, rubber rollers on a lab floor (mu 0.5), a drive that holds
# 3 N horizontally and answers a velocity command with a 10 ms time constant (a small geared
# motor with its speed loop: tens of hertz of bandwidth).
_LAB = {
    "load_mass_kg": 0.5,
    "load_com_m": (0.0, 0.0, 0.0),
    "rod_mass_kg": 0.05,
    "robot_mass_kg": 1.0,
    "wheel_base_m": 0.045,
    "tip_arm_m": 0.0225,
    "mu": 0.5,
    "drive_force_n": 3.0,
    "drive_tau_s": 0.01,
    "gravity_mps2": 9.81,
}

PRESET_BODIES = {
    "lab": _LAB,
    # paper-sim has its joints on the floor (joint_z_m = 0): a horizontal push cannot tip a robot
    # there, only slide it. The same robots and load are assumed.
    "paper-sim": dict(_LAB),
}


def bodies(preset, overrides=None):
    """The physical parameters of `preset` (a copy), with `overrides` ({field: value}) applied.
    Unknown fields and values out of range raise ValueError naming the field."""
    if preset not in PRESET_BODIES:
        raise ValueError("no physical parameters for preset %r (known: %s)"
                         % (preset, ", ".join(sorted(PRESET_BODIES))))
    b = dict(PRESET_BODIES[preset])
    for k, v in (overrides or {}).items():
        b[k] = check_field(k, v)
    return b


def check_field(k, v):
    """v as the field's type (float, or a 3-tuple for load_com_m), or ValueError naming k."""
    if k not in FIELDS:
        raise ValueError("%s: unknown physical parameter (known: %s)" % (k, ", ".join(FIELDS)))
    if k == "load_com_m":
        if not (isinstance(v, (list, tuple)) and len(v) == 3 and all(_finite(c) for c in v)):
            raise ValueError("%s: expected [x, y, z] in metres, got %r" % (k, v))
        return tuple(float(c) for c in v)
    if not _finite(v):
        raise ValueError("%s: expected a finite number, got %r" % (k, v))
    v = float(v)
    if k in ("load_mass_kg", "gravity_mps2", "drive_tau_s") and v <= 0.0:
        raise ValueError("%s: must be > 0, got %g" % (k, v))
    if v < 0.0:
        raise ValueError("%s: must be >= 0, got %g" % (k, v))
    return v


def _finite(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
