"""Controller names for the tests, taken from the registries instead of typed out, so that
registering a controller (docs/CONTROLLERS.md) changes no test: shared_algo/controller.py
CONTROLLERS (what a robot can run) and sim_harness/oracle.py HOST_CONTROLLERS (the simulator's
full-information yardsticks). Not a test module."""
import pathlib
import re

from shared_algo.controller import CONTROLLERS
from sim_harness.oracle import HOST_CONTROLLERS

# A registered name is one word: a lower-case letter, then lower-case letters, digits, '_' or
# '-'. It goes in comma lists on the command line (--controllers toggle,trim), in TOML and JSON,
# on console lines. tests/test_plugin_controller.py holds both registries to it.
WORD = re.compile(r"[a-z][a-z0-9_-]*\Z")

# The tests' unknown controller: upper case, so no registry can have it.
UNKNOWN = "PD"


def robot_names():
    """What a robot can run, as the tools list it ("toggle, trim")."""
    return ", ".join(sorted(CONTROLLERS))


def sim_names():
    """What the simulator can run, the robots' and the host-only ones, as the tools list it."""
    return ", ".join(sorted(set(CONTROLLERS) | set(HOST_CONTROLLERS)))


def register(tree, name, target):
    """Register controller `name` ("module:Class") in the copy of the repository at `tree`: in
    its shared_algo/controller.py, with the next wire id, as a robot and every tool read it."""
    with open(pathlib.Path(tree) / "shared_algo" / "controller.py", "a") as f:
        f.write("\n\n# registered by the tests in this copy of the repository\n"
                "CONTROLLERS[%r] = %r\nCONTROLLER_IDS = CONTROLLER_IDS + (%r,)\n"
                % (name, target, name))
