# Which registered controllers the per-controller modules (ONCE_PER_CONTROLLER = True) check:
# every one (wire-id order, then any without an id), or ONLY, which tests/algo/run.py
# --controller NAME sets so that each controller is checked in a MicroPython interpreter of its
# own (tools/micropython_tests.py). Under pytest, every one.

ONLY = None


def names():
    from shared_algo.controller import CONTROLLER_IDS, CONTROLLERS
    if ONLY is not None:
        if ONLY not in CONTROLLERS:
            raise ValueError("no controller %r registered" % ONLY)
        return [ONLY]
    out = [n for n in CONTROLLER_IDS if n in CONTROLLERS]
    return out + sorted(n for n in CONTROLLERS if n not in out)
