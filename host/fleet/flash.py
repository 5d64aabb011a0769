"""`pack flash --port PORT --firmware FILE`: stock MicroPython onto an ESP32 with esptool (v5),
as micropython.org's download page does it: detect the chip, erase the flash, write the image at
the chip's offset.

    python -m esptool --port PORT chip-id                                   which chip?
    python -m esptool --chip esp32 --port PORT erase-flash
    python -m esptool --chip esp32 --port PORT --baud 460800 write-flash 0x1000 FILE

The image is checked before anything is erased: an ESP image (first byte 0xE9) built for the
detected chip (the chip id in its extended header).
"""
import re
import struct
import subprocess
import sys

from host.fleet.board import port_missing
from host.fleet.errors import FleetError

# chip name (esptool's CHIP_NAME) -> (esptool --chip, MicroPython image offset, image chip id)
CHIPS = {
    "ESP32": ("esp32", 0x1000, 0),
    "ESP32-S2": ("esp32s2", 0x1000, 2),
    "ESP32-S3": ("esp32s3", 0x0, 9),
    "ESP32-C3": ("esp32c3", 0x0, 5),
    "ESP32-C6": ("esp32c6", 0x0, 13),
}
BAUD = 460800  # write speed; esptool falls back on its own if the adapter cannot


def esptool(*args):
    return [sys.executable, "-m", "esptool"] + [str(a) for a in args]


def _attempts(n):
    return () if n is None else ("--connect-attempts", n)


def chip_id_cmd(port, connect_attempts=None):
    return esptool("--port", port, *_attempts(connect_attempts), "chip-id")


def flash_cmds(port, chip, firmware, baud=BAUD, connect_attempts=None):
    name, offset, _ = CHIPS[chip]
    more = _attempts(connect_attempts)
    return [esptool("--chip", name, "--port", port, *more, "erase-flash"),
            esptool("--chip", name, "--port", port, "--baud", baud, *more, "write-flash",
                    "0x%x" % offset, firmware)]


def parse_chip(output):
    """esptool's chip name from its output ("Connected to ESP32-S3 on /dev/ttyACM0:")."""
    m = re.search(r"Connected to (ESP[0-9A-Z-]+) on", output) or \
        re.search(r"Detecting chip type\.\.\. (ESP[0-9A-Z-]+)", output)
    return m.group(1) if m else None


def image_chip(path):
    """The chip id an ESP image was built for (None: not an ESP image); raises FleetError."""
    try:
        with open(path, "rb") as f:
            head = f.read(24)
    except OSError as e:
        raise FleetError("cannot read firmware %s (%s)" % (path, e.strerror),
                         hint="download the .bin for your board from "
                         "https://micropython.org/download/ (ESP32_GENERIC for a DevKit)") from None
    if len(head) < 24 or head[0] != 0xE9:
        raise FleetError("%s is not an ESP32 firmware image (it starts with %s, not 0xE9)" % (
            path, head[:1].hex() or "nothing"), hint="use the .bin file of micropython.org, "
            "not the .uf2, .elf or .app-bin")
    return struct.unpack_from("<H", head, 12)[0]


def _run(cmd, capture):
    try:
        r = subprocess.run(cmd, capture_output=capture, text=True, timeout=600)
    except subprocess.TimeoutExpired:
        raise FleetError("esptool did not finish in 10 minutes: %s" % " ".join(cmd[2:])) from None
    return r.returncode, (r.stdout or "") + (r.stderr or "")


def _esptool_error(port, output, rc):
    lines = [ln.strip() for ln in output.splitlines() if ln.strip()]
    err = next((ln for ln in lines if "rror" in ln), lines[-1] if lines else
               "failed with exit status %d (its output is above)" % rc)
    err = err.replace("ERROR: A fatal error occurred: ", "")
    return FleetError("esptool on %s: %s" % (port, err), hint="hold BOOT, press and let go of "
                      "EN, let go of BOOT, then try again; a charge-only USB cable shows no "
                      "data; close any monitor on the port")


def flash(port, firmware, chip=None, dry_run=False, connect_attempts=None, run=_run, out=print):
    why = port_missing(port)
    if why and not dry_run:
        raise FleetError(why)
    img = image_chip(firmware)
    if chip is None:
        if dry_run:
            raise FleetError("--dry-run needs --chip (detecting it talks to the board)")
        rc, text = run(chip_id_cmd(port, connect_attempts), True)
        chip = parse_chip(text)
        if rc != 0 or chip is None:
            raise _esptool_error(port, text, rc)
    chip = chip.upper().replace("ESP32S", "ESP32-S").replace("ESP32C", "ESP32-C")
    if chip not in CHIPS:
        raise FleetError("%s is an %s; the pack runs on %s" % (port, chip, ", ".join(CHIPS)))
    name, offset, want = CHIPS[chip]
    if img != want:
        other = [c for c, v in CHIPS.items() if v[2] == img]
        raise FleetError("%s is built for %s (image chip id %d), the board is an %s" % (
            firmware, other[0] if other else "another chip", img, chip),
            hint="download the %s firmware from https://micropython.org/download/" % chip)
    out("%s: %s, MicroPython image %s at 0x%x" % (port, chip, firmware, offset))
    cmds = flash_cmds(port, chip, firmware, connect_attempts=connect_attempts)
    for cmd in cmds:
        out("$ " + " ".join(["esptool"] + cmd[3:]))
        if dry_run:
            continue
        rc, text = run(cmd, False)
        if rc != 0:
            raise _esptool_error(port, text, rc)
    if not dry_run:
        out("flashed; next: `pack deploy --port %s --robot-id N`" % port)
    return cmds


def add_flash(p):
    p.add_argument("--port", required=True, help="serial port of the board, e.g. /dev/ttyUSB0")
    p.add_argument("--firmware", required=True,
                   help="MicroPython .bin for the chip (micropython.org/download/ESP32_GENERIC)")
    p.add_argument("--chip", help="skip the detection: esp32, esp32s3, esp32c3... (with "
                   "--dry-run)")
    p.add_argument("--dry-run", action="store_true", help="print the esptool commands only")
    p.add_argument("--connect-attempts", type=int, help="esptool's tries to reach the "
                   "bootloader (default 7)")


def do_flash(args):
    flash(args.port, args.firmware, args.chip, args.dry_run, args.connect_attempts)
    return 0
