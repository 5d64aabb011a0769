# Geometry presets and controller parameters, with units.
# Plain dicts so the same file loads on MicroPython and CPython.

import math

N_AGENTS = 6
N_NODES = 3
MAX_OBS = 8  # obstacle returns kept per measurement


def node_of(agent):
    """Node index (0..2) held by agent 0..5: agents 2j and 2j+1 hold node j."""
    return agent >> 1


def side_of(agent):
    """Which side of its node's radial line the agent sits on: -1 (clockwise) or +1."""
    return 1 if agent & 1 else -1


# Geometry presets (Section VI.B for `lab`, Section IV.B for `paper-sim`).
#   edge_m          triangle edge length [m]
#   rod_m           rod length, joint to joint [m]
#   joint_z_m       height of the rods' lower joints above the floor [m]
#   node_z_m        desired node height above the floor [m]
#   agent_radius_m  robot footprint radius [m]
#   spread_deg      nominal angle of each agent off its node's radial line [deg]
#   z_tol_m         height stop band of the controller, +- [m]
PRESETS = {
    "lab": {
        "edge_m": 0.35,
        "rod_m": 0.35,
        "joint_z_m": 0.11,
        "node_z_m": 0.44,
        "agent_radius_m": 0.06,
        "spread_deg": 60.0,
        "z_tol_m": 0.02,  # the rig's +-2 cm "stable" band
    },
    "paper-sim": {
        # node circumradius 0.30 m, horizontal reach 0.21 m, rods 0.30 m
        "edge_m": 0.30 * math.sqrt(3.0),
        "rod_m": 0.30,
        "joint_z_m": 0.0,
        "node_z_m": math.sqrt(0.30 * 0.30 - 0.21 * 0.21),
        "agent_radius_m": 0.06,
        "spread_deg": 60.0,
        "z_tol_m": 0.005,  # +-5 mm keeps the tilt under 2 degrees at this size
    },
}


def geometry(preset):
    """A copy of a preset with derived values added:
    circumradius_m (load centre to node), reach_m (horizontal rod reach when level)."""
    if preset not in PRESETS:
        raise ValueError("unknown preset %r (known: %s)" % (preset, ", ".join(sorted(PRESETS))))
    g = dict(PRESETS[preset])
    g["name"] = preset
    g["circumradius_m"] = g["edge_m"] / math.sqrt(3.0)
    rise = g["node_z_m"] - g["joint_z_m"]
    if not 0.0 < rise < g["rod_m"]:
        raise ValueError("preset %r: node_z_m - joint_z_m must be in (0, rod_m)" % preset)
    g["reach_m"] = math.sqrt(g["rod_m"] * g["rod_m"] - rise * rise)
    return g


# Controller parameters (Eq. 6 and the rules around it).
CONTROLLER_DEFAULTS = {
    "k1": 0.08,            # balancing speed [m/s]
    "k2": 0.0004,          # obstacle repulsion gain [m^3/s]: speed = k2 / clearance^2
    "k3": 0.05,            # goal speed [m/s]
    "v_max": 0.10,         # speed limit [m/s]
    "node_z": 0.44,        # desired node height [m]
    "z_tol": 0.02,         # height stop band, +-[m] (lab rig: 2 cm)
    "goal_tol": 0.05,      # goal reached within [m]
    "goal_slow": 0.15,     # goal speed ramps down inside this distance [m]
    "toggle_deadband": 0.0,  # |dz| below this is not evidence of a wrong-way step [m]
    "agent_radius": 0.06,  # own footprint radius [m]
    "min_clearance": 0.01,  # repulsion is capped at this clearance [m]
    "compression_margin": 0.05,  # keep this far from the Fig. 10 line [m]
}


# Every controller parameter is a finite number >= 0; these must be above 0 (a zero divides by
# zero or never lets a robot move). Eq. 6's are here; a controller declares its own in its class
# (POSITIVE, and AT_MOST for upper bounds, next to its DEFAULTS), and controller.controller_class
# adds them here when it first hands out the class (declare_limits), so every check below, the
# scenario's, a pack file's and the robot's, applies them once that controller is known.
POSITIVE = {"v_max", "node_z", "min_clearance"}
AT_MOST = {}  # name -> the largest value it may take


def declare_limits(positive=(), at_most=None):
    """Add a controller's parameters that must be > 0 (positive: names) and at most a value
    (at_most: {name: bound}) to the checks of check_param."""
    for k in positive:
        POSITIVE.add(k)
    if at_most:
        for k in at_most:
            AT_MOST[k] = at_most[k]


def check_param(k, x):
    """x as a float if parameter k may take it, else ValueError naming k and what is wrong."""
    x = float(x)
    if not math.isfinite(x):
        raise ValueError("%s: must be a finite number, got %r" % (k, x))
    if k in POSITIVE:
        if x <= 0.0:
            raise ValueError("%s: must be > 0, got %g" % (k, x))
    elif x < 0.0:
        raise ValueError("%s: must be >= 0, got %g" % (k, x))
    if k in AT_MOST and x > AT_MOST[k]:
        raise ValueError("%s: must be at most %g, got %g" % (k, AT_MOST[k], x))
    return x


def params_text(overrides):
    """A robot's config params as its banner shows them: " k1=0.3 trim_tau=0.08"."""
    return "".join(" %s=%g" % (k, overrides[k]) for k in sorted(overrides))


def controller_params(preset=None, extra=None, **overrides):
    """Controller parameters for a preset (node height, footprint) with overrides applied.
    extra: a controller's own parameters and their defaults (controller.parameter_defaults()),
    added to CONTROLLER_DEFAULTS. Unknown names and values check_param refuses raise ValueError
    naming the field (a controller's own limits apply once controller.controller_class has
    handed out its class, as params_for and parameter_defaults() do before calling this)."""
    p = dict(CONTROLLER_DEFAULTS)
    if extra:
        for k in extra:
            if k not in p:
                p[k] = extra[k]
    if preset is not None:
        g = geometry(preset)
        p["node_z"] = g["node_z_m"]
        p["agent_radius"] = g["agent_radius_m"]
        p["z_tol"] = g["z_tol_m"]
    for k in overrides:
        if k not in p:
            raise ValueError("unknown controller parameter %r (known: %s)" % (k, " ".join(sorted(p))))
        p[k] = check_param(k, overrides[k])
    return p
