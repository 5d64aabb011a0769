"""`pack provision`: the pack key and one config per robot, in the user's config folder.

    pack provision --pack pack.toml [--new-key]

Creates the pack key (32 random bytes, once; --new-key replaces it) and, for every robot of the
pack file, robots/pack-<id>/config.json + key.hex in the pack home (see host/fleet/home.py;
the folders of robots no longer in the pack file are removed),
0600 in 0700 folders, refused inside a git work tree. The WiFi SSID comes from the pack file or
PACK_WIFI_SSID, the password from PACK_WIFI_PASSWORD or a prompt; neither the key nor the
password is ever printed. Each config is then checked by the firmware's own check
(firmware/fwconfig.py with the ESP32 HAL's rules), as the robot will check it.
"""
import getpass
import json
import os
import re
import sys

from host.fleet import firmware, home, packfile
from host.fleet.errors import FleetError
from shared_algo.params import params_text

ENV_SSID = "PACK_WIFI_SSID"
ENV_PASSWORD = "PACK_WIFI_PASSWORD"


def wifi(pack):
    """(ssid, password, where the password came from)."""
    ssid = os.environ.get(ENV_SSID) or pack.defaults.get("wifi_ssid")
    if not ssid:
        raise FleetError("%s: pack.wifi_ssid: missing" % pack.path,
                         hint="give the lab network's name there or in %s" % ENV_SSID)
    pw = os.environ.get(ENV_PASSWORD)
    if pw is not None:
        return ssid, pw, ENV_PASSWORD
    if not sys.stdin.isatty():
        raise FleetError("no WiFi password for %r" % ssid, hint="set %s, or run in a terminal "
                         "to be asked (an open network: set it to an empty string)" % ENV_PASSWORD)
    pw = getpass.getpass("WiFi password for %r (not shown, not stored in the repo): " % ssid)
    return ssid, pw, "the prompt"


def config_text(cfg):
    """config.json with one field per line."""
    return "{\n%s\n}\n" % ",\n".join("  %s: %s" % (json.dumps(k), json.dumps(v))
                                       for k, v in cfg.items())


def robot_dir(rid):
    return home.home() / "robots" / ("pack-%d" % rid)


def stale_robot_dirs(ids):
    """[(id, folder)] of robots/pack-<id> folders in the pack home for ids not in `ids`: left
    from an earlier provision (their config holds the WiFi password of then)."""
    root = home.home() / "robots"
    out = []
    if root.is_dir():
        for d in sorted(root.iterdir()):
            m = re.fullmatch(r"pack-(\d+)", d.name)
            if m and d.is_dir() and not d.is_symlink() and int(m.group(1)) not in ids:
                out.append((int(m.group(1)), d))
    return out


def remove_robot_dir(d):
    """Remove what provision wrote in robot folder d (config.json, key.hex), then the folder if
    nothing else is in it; -> the names of anything left."""
    for name in ("config.json", "key.hex"):
        try:
            (d / name).unlink()
        except FileNotFoundError:
            pass
    left = sorted(p.name for p in d.iterdir())
    if not left:
        d.rmdir()
    return left


def check_all(pack, ssid, password):
    """Every robot's config through the firmware's check, before anything is written (with a
    throwaway key: the check reads a key file)."""
    import tempfile
    with tempfile.TemporaryDirectory(prefix="pack-check-") as d:
        key_path = os.path.join(d, "key.hex")
        with open(os.open(key_path, os.O_WRONLY | os.O_CREAT, 0o600), "w") as f:
            f.write(os.urandom(home.KEY_LEN).hex())
        errors = []
        for r in pack.robots:
            cfg = pack.config(r["id"], ssid, password)
            inherited = "params" in pack.defaults and r["fields"].get("params") is pack.defaults["params"]
            for e in packfile.check_config(cfg, "%s: robot %d" % (pack.path, r["id"]), key_path,
                                           "%s: pack.params" % pack.path if inherited else None):
                if e not in errors:  # a [pack] field wrong for every robot: said once
                    errors.append(e)
    if errors:
        raise FleetError(errors)


def provision(pack_path, new_key=False, out=print):
    pack = packfile.load(pack_path)
    ssid, password, source = wifi(pack)
    check_all(pack, ssid, password)
    h = home.ensure_home()
    out("pack home %s (0700)" % h)
    key_path = h / "key.hex"
    if key_path.exists() and not new_key:
        key = home.load_key(key_path)
        out("key: kept %s, key id %s" % (key_path, home.key_id(key)))
    else:
        old = key_path.exists()
        key = home.create_key(key_path)
        out("key: %s %s (32 random bytes, 0600), key id %s%s" % (
            "replaced" if old else "created", key_path, home.key_id(key),
            "; deploy every robot again" if old else ""))
    out("wifi: %r, password from %s (%s)" % (ssid, source, "empty: open network" if password == ""
                                             else "not shown"))
    home.write_secret(h / "pack.toml", open(pack.path).read())
    fw = firmware.fwconfig()
    hal = firmware.esp32_hal()
    for r in pack.robots:
        rid = r["id"]
        d = robot_dir(rid)
        cfg = pack.config(rid, ssid, password)
        home.write_secret(d / "key.hex", key.hex() + "\n")
        home.write_secret(d / "config.json", config_text(cfg))
        got, errs = fw.load(str(d / "config.json"), hal)  # as the robot reads it
        if errs:
            raise FleetError(errs)
        pins = " ".join("%d,%d" % tuple(p) for p in got["motor_pins"])
        params = params_text(got["params"])  # as the robot's banner will show them
        out("robot %d: %s (hostname pack-%d, udp port %d, %s %s/%s%s, pins %s): checked by "
            "firmware/fwconfig.py, ok" % (rid, d / "config.json", rid, got["port"], got["mode"],
                                          got["controller"], got["preset"], params, pins))
    for rid, d in stale_robot_dirs(pack.ids()):
        left = remove_robot_dir(d)
        out("robot %d: not in %s: removed %s%s" % (rid, pack.path, d, " (but kept %s: not made by provision)"
                                                   % " ".join(left) if left else ""))
    out("pack file kept as %s; next: `pack flash --port PORT --firmware ESP32_GENERIC-*.bin`, "
        "then `pack deploy --port PORT --robot-id N`" % (h / "pack.toml"))
    return pack


def add_provision(p):
    p.add_argument("--pack", required=True, help="the pack file (TOML): robots, pins, wheels, "
                   "mode (see docs/LAB.md)")
    p.add_argument("--new-key", action="store_true",
                   help="replace the pack key (every robot must be deployed again)")


def do_provision(args):
    provision(args.pack, new_key=args.new_key)
    return 0
