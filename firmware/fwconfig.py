# Per-robot configuration: config.json plus the pack key file -> one checked dict.
#
#   cfg, errors = load(path, hal)
#
# Every field has a default except `id` (and what the HAL lists in hal.REQUIRED: the ESP32 needs
# wifi_ssid and motor_pins). A bad field gives one line, "<path>: <field>: <reason>", and its
# value in cfg is None; the good ones are kept, so a robot with a bad config can still answer
# pings if its id, port and key are good. Keys starting with "_" are comments.

import hashlib
import json
import struct

from shared_algo.controller import CONTROLLERS
from shared_algo.omni import BASE_RADIUS, MAX_WHEEL_SPEED, WHEEL_RADIUS
from shared_algo.params import N_AGENTS, PRESETS

try:
    from micropython import const
except ImportError:
    def const(x):
        return x

PORT = const(5800)  # default UDP port
_KEY_LEN = const(32)


def _got(x):
    # the offending value as it was written in the JSON file
    return "%r" % (x,) if type(x) is str else json.dumps(x)


def _num(x):
    return type(x) in (int, float)  # not bool: MicroPython's bool is no int subclass, CPython's is


def number_gt0(x):
    if _num(x) and x > 0:
        return float(x)
    raise ValueError("must be a number > 0, got " + _got(x))


def number(x):
    if _num(x):
        return float(x)
    raise ValueError("must be a number, got " + _got(x))


def int_in(lo, hi):
    def check(x):
        if type(x) is int and lo <= x <= hi:
            return x
        raise ValueError("must be an integer in %d..%d, got %s" % (lo, hi, _got(x)))
    return check


def number_in(lo, hi):
    def check(x):
        if _num(x) and lo < x <= hi:
            return float(x)
        raise ValueError("must be a number in (%g, %g], got %s" % (lo, hi, _got(x)))
    return check


def one_of(names):
    def check(x):
        if type(x) is str and x in names:
            return x
        raise ValueError("must be one of %s, got %s" % (", ".join(names), _got(x)))
    return check


def text(x):
    if type(x) is str:
        return x
    raise ValueError("must be a string, got " + _got(x))


def pins(x):
    # [[in1, in2], [in1, in2], [in1, in2]]: the two inputs of each wheel's H-bridge, wheel 0..2
    if type(x) is list and len(x) == 3:
        flat = []
        for p in x:
            if type(p) is not list or len(p) != 2:
                break
            for g in p:
                if type(g) is not int or not 0 <= g <= 48 or g in flat:
                    break
                flat.append(g)
        if len(flat) == 6:
            return x
    raise ValueError("must be 3 pairs of distinct GPIO numbers [[in1, in2], ...], got " + _got(x))


def three_bools(x):
    if type(x) is list and len(x) == 3 and all(type(b) is bool for b in x):
        return x
    raise ValueError("must be 3 booleans (one per wheel), got " + _got(x))


def numbers_by_name(x):
    # {"trim_tau": 0.05, ...}: controller parameters; which names the controller takes is
    # checked where it is made (app.py: params.controller_params names a wrong one)
    if type(x) is dict:
        for k in x:
            if type(k) is not str or not _num(x[k]):
                raise ValueError("%s: must be a number, got %s" % (k, _got(x[k])))
        return dict((k, float(x[k])) for k in x)
    raise ValueError("must be an object of numbers {\"name\": value, ...}, got " + _got(x))


# field -> (check, default). None as a default means required.
FIELDS = {
    "id": (int_in(0, N_AGENTS - 1), None),
    "mode": (one_of(("onboard", "offboard")), "onboard"),
    "controller": (one_of(sorted(CONTROLLERS)), "toggle"),
    "preset": (one_of(sorted(PRESETS)), "lab"),
    "port": (int_in(1, 65535), PORT),
    "key_file": (text, "key.hex"),  # 64 hex digits, or 32 raw bytes if the name ends in .bin
    "timeout_ms": (int_in(10, 60000), 250),  # motors stop after this long without a setpoint
    "telemetry_hz": (number_in(0, 100), 10.0),
    "wheel_radius_m": (number_gt0, WHEEL_RADIUS),
    "base_radius_m": (number_gt0, BASE_RADIUS),  # robot centre to wheel contact
    "max_wheel_speed_rad_s": (number_gt0, MAX_WHEEL_SPEED),  # full PWM duty
    "wheel_offset_rad": (number, 0.0),  # body angle of wheel 0; wheels numbered CCW
    "wifi_ssid": (text, ""),
    "wifi_password": (text, ""),
    "motor_pins": (pins, None),  # [[in1, in2] x 3]: DRV8833-style, both inputs PWM
    "motor_invert": (three_bools, [False, False, False]),  # swap a wheel's direction
    "motor_pwm_hz": (int_in(100, 100000), 20000),
    "clock": (one_of(("realtime", "lockstep")), "realtime"),  # lockstep: unix port only
    "bind": (text, ""),  # address the UDP socket binds; "": the HAL's (unix 127.0.0.1, ESP32 any)
    "params": (numbers_by_name, {}),  # controller parameters over the preset's (Eq. 6, trim_*)
}


def _read_key(path, errors, where):
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as e:
        errors.append("%s: key_file: cannot read %r (%s)" % (where, path, e))
        return None
    if path.endswith(".bin"):
        key = raw
        if len(key) != _KEY_LEN:
            errors.append("%s: key_file: %s: must hold %d bytes, got %d" % (
                where, path, _KEY_LEN, len(key)))
            return None
    else:
        h = raw.strip()
        try:
            key = bytes(int(h[i:i + 2], 16) for i in range(0, len(h), 2))
            ok = len(h) == 2 * _KEY_LEN
        except ValueError:
            ok = False
        if not ok:
            errors.append("%s: key_file: %s: must hold %d hex digits, got %d characters" % (
                where, path, 2 * _KEY_LEN, len(h)))
            return None
    if not any(key):
        errors.append("%s: key_file: %s: the key is all zeros (not configured)" % (where, path))
        return None
    return key


def check(raw, where, hal):
    """Check a parsed config dict -> (cfg, errors); cfg["key_file"] is resolved against the
    config file's folder and cfg["key"] holds the key bytes (None if bad)."""
    errors = []
    if type(raw) is not dict:
        return {}, ["%s: must be a JSON object {...}" % where]
    for k in raw:
        if k not in FIELDS and not k.startswith("_"):
            errors.append("%s: %s: unknown field (known: %s)" % (
                where, k, " ".join(sorted(FIELDS))))
    required = getattr(hal, "REQUIRED", ())
    cfg = {}
    for k in sorted(FIELDS):
        fn, default = FIELDS[k]
        if k not in raw:
            if (default is None and k == "id") or k in required:
                errors.append("%s: %s: missing (required)" % (where, k))
            cfg[k] = default
            continue
        try:
            cfg[k] = fn(raw[k])
        except ValueError as e:
            errors.append("%s: %s: %s" % (where, k, e))
            cfg[k] = None
    for k in required:
        if k in raw and cfg.get(k) == "":
            errors.append("%s: %s: must not be empty" % (where, k))
    clocks = getattr(hal, "CLOCKS", ("realtime", "lockstep"))
    if cfg.get("clock") is not None and cfg["clock"] not in clocks:
        errors.append("%s: clock: %r is not available on %s (use %s)" % (
            where, cfg["clock"], hal.platform, " or ".join(clocks)))
        cfg["clock"] = None
    pin_ok = getattr(hal, "check_pin", None)
    if cfg.get("motor_pins") and pin_ok:
        for p in cfg["motor_pins"]:
            for g in p:
                why = pin_ok(g)
                if why:
                    errors.append("%s: motor_pins: GPIO %d %s" % (where, g, why))
                    cfg["motor_pins"] = None
    key = None
    if cfg.get("key_file"):
        kf = cfg["key_file"]
        i = where.rfind("/")
        if not kf.startswith("/") and i >= 0:
            kf = where[:i + 1] + kf  # beside the config file
        cfg["key_file"] = kf
        key = _read_key(kf, errors, where)
    cfg["key"] = key
    return cfg, errors


# What the config digest leaves out: the secrets and the key file (not the config's to tell),
# the WiFi name (PACK_WIFI_SSID may override the pack file's), and where the robot listens (port,
# bind: a robot on another one is not reached at the pack file's address at all, and a proxy or a
# rehearsal may stand between). Everything else `pack deploy` wrote is in it: id (so the node),
# mode, controller, preset, params, wheels, pins, timeout, telemetry rate, clock ...
NOT_DIGESTED = ("bind", "key", "key_file", "port", "wifi_password", "wifi_ssid")


def _enc(x, out):
    # one value, canonically: the same bytes on MicroPython and CPython (floats as f32, the
    # robot's own precision on the ESP32; no float text, whose digits the two print differently)
    t = type(x)
    if x is None:
        out.append(b"n")
    elif t is bool:
        out.append(b"T" if x else b"F")
    elif t is int:
        out.append(b"i" + struct.pack("<q", x))
    elif t is float:
        out.append(b"f" + struct.pack("<f", x))
    elif t is str:
        out.append(b"s" + struct.pack("<H", len(x)) + x.encode())
    elif t is list or t is tuple:
        out.append(b"[" + struct.pack("<H", len(x)))
        for v in x:
            _enc(v, out)
    elif t is dict:
        out.append(b"{" + struct.pack("<H", len(x)))
        for k in sorted(x):
            _enc(k, out)
            _enc(x[k], out)
    else:
        raise ValueError("config digest: cannot encode %r" % (x,))


def digest(cfg):
    """The checked config's digest (a u32, telemetry's `digest`): the first 4 bytes, little-
    endian, of SHA-256 over every field but NOT_DIGESTED, in name order. The host computes it
    from the pack file the same way (host/fleet/packfile.py digest), so a robot deployed from
    another file, or not deployed since the file changed, shows."""
    out = []
    for k in sorted(FIELDS):
        if k not in NOT_DIGESTED:
            _enc(k, out)
            _enc(cfg.get(k), out)
    return struct.unpack("<I", hashlib.sha256(b"".join(out)).digest()[:4])[0]


def load(path, hal):
    """Read and check the config file at path -> (cfg, errors). Never raises on a bad file."""
    try:
        with open(path) as f:
            text_ = f.read()
    except OSError as e:
        return {}, ["%s: cannot read (%s)" % (path, e)]
    try:
        raw = json.loads(text_)
    except ValueError as e:
        return {}, ["%s: not valid JSON (%s)" % (path, e)]
    return check(raw, path, hal)
