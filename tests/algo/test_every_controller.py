# Every controller in the registry (shared_algo/controller.py CONTROLLERS), whatever its name:
# a wire id of its own, the class shape the firmware and the tools rely on, its parameter
# limits. test_every_controller_step.py steps each on realistic Measurements. A controller added
# to the registry is covered by both without a test of its own. Runs under CPython (pytest) and
# MicroPython (tests/algo/run.py, via tests/test_on_micropython.py).

import gc

from shared_algo.controller import controller_class

from controllers_under_test import names

ONCE_PER_CONTROLLER = True  # tools/micropython_tests.py: each controller in an interpreter of its own

for _name in names():  # first, while the heap is in one piece (every_controller.py)
    gc.collect()
    controller_class(_name)
gc.collect()

from shared_algo import params  # noqa: E402
from shared_algo.controller import (CONTROLLER_IDS, CONTROLLERS, ToggleController,  # noqa: E402
                                    make_controller, parameter_defaults, params_for)

from every_controller import FAR_GOAL, PRESETS, expect_error, names, scene  # noqa: E402

# -- the registry and the wire ids --------------------------------------------------------------

def test_every_registered_controller_has_one_wire_id():
    for name in CONTROLLERS:
        assert name in CONTROLLER_IDS, "%s has no wire id: append it to CONTROLLER_IDS" % name
    assert len(set(CONTROLLER_IDS)) == len(CONTROLLER_IDS), CONTROLLER_IDS  # unique
    for name in CONTROLLER_IDS:  # an id a robot would be told must name a controller it has
        assert name in CONTROLLERS, name
    assert len(CONTROLLER_IDS) <= 256  # set_controller's id is a u8 (docs/WIRE.md)


def test_the_wire_ids_in_the_field_never_move():
    # robots in the field use these numbers (docs/WIRE.md: toggle 0; firmware/README.md)
    assert CONTROLLER_IDS[0] == "toggle"
    assert CONTROLLER_IDS[1] == "trim"


def test_every_controller_has_the_class_shape_the_tools_use():
    for name in names():
        cls = controller_class(name)
        assert cls.name == name, (name, cls.name)
        for attr in ("step", "reset", "set_params"):
            assert callable(getattr(cls, attr, None)), (name, attr)
        own = getattr(cls, "DEFAULTS", {})
        assert isinstance(own, dict), name
        for k in own:  # its own defaults pass its own checks
            params.check_param(k, own[k])
        known = set(params.CONTROLLER_DEFAULTS)
        for k in own:
            known.add(k)
        for k in getattr(cls, "POSITIVE", ()):
            assert k in known, (name, "POSITIVE names an unknown parameter", k)
        at_most = getattr(cls, "AT_MOST", {})
        for k in at_most:
            assert k in known, (name, "AT_MOST names an unknown parameter", k)
        for preset in PRESETS:
            k = make_controller(name, 3, params_for(name, preset, {}))
            assert isinstance(k.delta, int) and isinstance(k.flips, int), name
            k.step(scene(preset, 3)(k.node_z - 0.03, FAR_GOAL))
            assert isinstance(k.delta, int) and isinstance(k.flips, int), name


def test_every_controller_refuses_what_its_parameters_may_not_take():
    for name in names():
        cls = controller_class(name)
        for k in tuple(getattr(cls, "POSITIVE", ())) + ("v_max", "node_z", "min_clearance"):
            expect_error(lambda: params_for(name, "lab", {k: 0}), "%s: must be > 0, got 0" % k)
        at_most = getattr(cls, "AT_MOST", {})
        for k in at_most:
            expect_error(lambda: params_for(name, "lab", {k: 2.0 * at_most[k] + 1.0}),
                         "%s: must be at most %g, got " % (k, at_most[k]))
        for k in getattr(cls, "DEFAULTS", {}):
            expect_error(lambda: params_for(name, "lab", {k: -1}), "%s: must be " % k)
        # the scenario's and pack files' path: every controller's parameters, then the overrides
        for k in getattr(cls, "POSITIVE", ()):
            expect_error(lambda: params.controller_params("lab", extra=parameter_defaults(),
                                                          **{k: 0}),
                         "%s: must be > 0, got 0" % k)


def test_a_new_controllers_own_limits_apply_once_registered():
    class Probe(ToggleController):
        name = "probe_only"
        DEFAULTS = {"probe_scale": 1.0, "probe_share": 0.5}
        POSITIVE = ("probe_scale",)
        AT_MOST = {"probe_share": 1.0}

    CONTROLLERS["probe_only"] = Probe
    try:
        expect_error(lambda: params_for("probe_only", "lab", {"probe_scale": 0}),
                     "probe_scale: must be > 0, got 0")
        expect_error(lambda: params_for("probe_only", "lab", {"probe_share": 1.5}),
                     "probe_share: must be at most 1, got 1.5")
        expect_error(lambda: params.controller_params("paper-sim", extra=parameter_defaults(),
                                                      probe_scale=0),
                     "probe_scale: must be > 0, got 0")
        assert params_for("probe_only", "lab", {"probe_scale": 2})["probe_scale"] == 2.0
        expect_error(lambda: params_for("toggle", "lab", {"probe_scale": 2}),
                     "unknown controller parameter 'probe_scale'")
    finally:
        del CONTROLLERS["probe_only"]
        params.POSITIVE.discard("probe_scale")
        params.AT_MOST.pop("probe_share", None)
