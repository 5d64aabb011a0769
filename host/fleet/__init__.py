"""Fleet tools of the `pack` command: from six fresh ESP32s to a running pack, and stopping it.

    provision   the pack key and each robot's config, in the user's config folder   provision.py
    flash       stock MicroPython onto a board with esptool                           flash.py
    deploy      firmware + shared_algo + config + key onto boards with mpremote       deploy.py
    discover    robots by mDNS name, pinged over the wire format; the relay service   discover.py
    arm start stop estop clear-estop   signed pack commands with acks and retries     commands.py
    monitor     a board's serial console, read-only, timestamped, logged              monitor.py

Each command is a `do_x(args)` and an `add_x(parser)` in its module; COMMANDS below are the
entries of host/cli.py's table. The modules are imported when a command runs, so `pack sim` does
not load zeroconf or pyserial. Errors are FleetError (errors.py); the handlers here turn them into
host.args.PackError, one `pack: <command>: <line>` per line. Also here: the unix-port stand-in
board (unixboard), the firmware soak (soak) and the MicroPython benchmark (bench_micropython).
Imports host.args, shared_algo and the robot's files (firmware); never host.relay, host.standin
or host.cli.
"""
import importlib
import sys

from host.fleet.errors import FleetError  # noqa: F401  (the error family of the fleet tools)


def _module(name):
    return importlib.import_module("host.fleet." + name)


def _handler(module, fn):
    def do(args):
        from host.args import PackError
        try:
            return getattr(_module(module), fn)(args)
        except FleetError as e:
            for line in e.lines[:-1]:
                print("pack: %s: %s" % (args.command, line), file=sys.stderr)
            raise PackError(e.lines[-1] if e.lines else str(e)) from None
    do.__name__ = fn
    return do


def _adder(module, fn):
    def add(p):
        return getattr(_module(module), fn)(p)
    add.__name__ = fn
    return add


_TABLE = (
    ("provision", "provision", "provision", "make the pack key and each robot's config "
     "(in the user's config folder, never the repo)"),
    ("flash", "flash", "flash", "write stock MicroPython onto an ESP32 with esptool"),
    ("deploy", "deploy", "deploy", "copy the firmware, shared_algo, config and key onto "
     "boards with mpremote; self-test"),
    ("discover", "discover", "discover", "find the robots (mDNS pack-<id>.local) and the "
     "relay; ping each"),
    ("arm", "commands", "arm", "arm the robots (signed, acknowledged)"),
    ("start", "commands", "start", "start the armed robots"),
    ("stop", "commands", "stop", "stop the robots (start runs again)"),
    ("estop", "commands", "estop", "EMERGENCY STOP every known robot at once; latches"),
    ("clear-estop", "commands", "clear_estop", "clear a latched e-stop (robots go idle)"),
    ("monitor", "monitor", "monitor", "a board's serial console, read-only, timestamped, "
     "logged"),
)

COMMANDS = {name: (_handler(mod, "do_" + fn), _adder(mod, "add_" + fn), help_text)
            for name, mod, fn, help_text in _TABLE}
