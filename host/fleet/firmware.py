"""The robot firmware as the host tools see it: its files, its config check, its version.

The firmware's own config check (firmware/fwconfig.py) runs here under CPython with the ESP32
HAL's rules (firmware/hal_esp32.py: required fields, usable GPIOs), so a config that passes here
passes on the robot. hal_esp32 imports `machine` and `network`; its rules touch neither, so it is
loaded with empty stand-ins for them.
"""
import ast
import importlib.util
import pathlib
import sys
import types

from host.fleet.errors import FleetError
from shared_algo.controller import CONTROLLERS

ROOT = pathlib.Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware"
SHARED = ROOT / "shared_algo"

# What goes on a board (firmware/README.md, "Deploy"), in upload order; main.py goes last so a
# half-finished upload never starts a new entry point with old modules.
SHARED_FILES = ("__init__.py", "params.py", "sensing.py", "controller.py", "omni.py", "wire.py",
                "wire_fmt.py", "wire_rx.py",
                "trajectory.py",  # imported by a controller only when it is given a trajectory (issue 16)
                "wire_traj.py")  # imported by the wire only when a set_trajectory comes
# plus the module of every controller the registry imports on first use (a robot can be told to
# run any registered controller; shared_algo/controller.py CONTROLLERS, "module:Class")
CONTROLLER_FILES = tuple(sorted({c.split(":")[0].rsplit(".", 1)[-1] + ".py"
                                 for c in CONTROLLERS.values() if isinstance(c, str)}))
FIRMWARE_FILES = ("app.py", "fwconfig.py", "fwtraj.py")  # fwtraj: imported on a set_trajectory
HAL_FILES = {"esp32": ("boot.py", "hal_esp32.py")}  # by sys.platform of the board
HAL_OTHER = ("hal_unix.py",)  # the unix port (host-in-the-loop, and the deploy tests)
ENTRY = "main.py"
NOT_COMPILED = ("boot.py", "main.py")  # run by name: always .py
# -X heapsize of a stand-in robot on the unix port: an ESP32 without PSRAM leaves MicroPython
# about 110-125 KB of heap after boot (docs/HEAP.md: what the firmware needs of it)
ROBOT_HEAP = "110K"


def need_sources():
    for p in (FIRMWARE / ENTRY, SHARED / "wire.py"):
        if not p.exists():
            raise FleetError("firmware sources not found at %s" % p.parent,
                             hint="run the pack tools from a clone of the repository")


def board_files(platform):
    """[(board path, host path)] for a board whose sys.platform is `platform`."""
    need_sources()
    hal = HAL_FILES.get(platform, HAL_OTHER)
    out = [("shared_algo/" + n, SHARED / n) for n in SHARED_FILES + CONTROLLER_FILES]
    out += [(n, FIRMWARE / n) for n in FIRMWARE_FILES + hal]
    out.append((ENTRY, FIRMWARE / ENTRY))
    return out


def version():
    """The firmware version app.FW, read from firmware/app.py without importing it."""
    need_sources()
    for node in ast.parse((FIRMWARE / "app.py").read_text()).body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", None) == "FW":
            return tuple(ast.literal_eval(node.value))
    raise FleetError("firmware/app.py has no FW = (major, minor, patch)")


def _load(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


_cache = {}


def fwconfig():
    """firmware/fwconfig.py as a module (CPython)."""
    need_sources()
    if "fwconfig" not in _cache:
        _cache["fwconfig"] = _load("pack_fwconfig", FIRMWARE / "fwconfig.py")
    return _cache["fwconfig"]


def esp32_hal():
    """A firmware/hal_esp32.Hal() for its config rules only (REQUIRED, CLOCKS, check_pin)."""
    need_sources()
    if "hal" not in _cache:
        saved = {n: sys.modules.get(n) for n in ("machine", "network")}
        try:
            for n in saved:
                sys.modules[n] = types.ModuleType(n)
            _cache["hal"] = _load("pack_hal_esp32", FIRMWARE / "hal_esp32.py").Hal()
        finally:
            for n, m in saved.items():
                if m is None:
                    sys.modules.pop(n, None)
                else:
                    sys.modules[n] = m
    return _cache["hal"]
