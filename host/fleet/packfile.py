"""The pack file (TOML): the robots of one pack, their pins, wheels, mode and addresses.

    [pack]                              # pack-wide; any robot field here is every robot's default
    name = "lab"
    wifi_ssid = "pack-lab"              # PACK_WIFI_SSID overrides; the password is never here
    port = 5800                         # UDP port of every robot
    broadcast = "192.168.4.255"         # optional: estop is also broadcast here
    mode = "onboard"                    # onboard | offboard
    controller = "toggle"
    preset = "lab"
    motor_pins = [[25, 26], [27, 14], [32, 33]]

    [[robot]]                           # one per robot
    id = 0                              # 0..5: hostname pack-0
    address = "192.168.4.10"            # optional host[:port] (IPv4 or hostname); else `pack discover`
    wheel_offset_rad = 0.0              # any config.json field (firmware/README.md) but the
                                        # secrets and key_file

    [[robot]] body = "robot0"           # the relay's name of its mocap rigid body (default robot<id>)

    [relay] [mocap] [rehearsal]         the relay's and the rehearsal's tables, read by
                                        host/relay/packconfig.py and host/standin/rehearsal.py
                                        (here only checked to be tables): one file for the lab

    pack = load(path)                   raises FleetError, one line per bad field
    pack.robots -> [{"id": 0, "address": (host, port) | None, "fields": {...}}]
    pack.config(robot, ssid, password)  the robot's config.json dict
    digest(pack, robot)                 the config digest that robot reports once deployed
    config_mismatch(...)                the one line refusing a robot whose digest differs
"""
import tomllib

from host.fleet import firmware
from host.fleet.errors import FleetError
from shared_algo.controller import params_for

PACK_ONLY = ("name", "broadcast")
ROBOT_ONLY = ("id", "address", "body")  # body: its mocap rigid body (the relay's, not config.json)
OTHER_TABLES = ("relay", "mocap", "rehearsal")  # the relay's and the rehearsal's (not checked here)
RELAY_TOML_TABLES = ("robots", "load", "obstacles", "controller")  # an old relay config's own
SECRETS = ("wifi_password",)
NOT_HERE = ("key_file",)  # provision puts the key beside config.json


def _robot_fields():
    return sorted(set(firmware.fwconfig().FIELDS) - {"id"} - set(SECRETS) - set(NOT_HERE))


def parse_address(text, default_port, ipv4_only=False):
    """'host' or 'host:port' -> (host, port); host an IPv4 address (four numbers 0..255) or a
    hostname (ipv4_only: an address); raises ValueError."""
    from host.args import host_problem  # noqa: PLC0415
    if type(text) is not str or not text.strip():
        raise ValueError("must be 'host' or 'host:port', got %r" % (text,))
    host, sep, port = text.strip().rpartition(":")
    if not sep:
        host, port = text.strip(), default_port
    elif not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError("must be 'host' or 'host:port' with a port 1..65535, got %r" % text)
    problem = host_problem(host)
    if problem:
        raise ValueError(problem)
    if ipv4_only and not all(c.isdigit() or c == "." for c in host):
        raise ValueError("must be an IPv4 address (four numbers 0..255), got %r" % host)
    return host, int(port)


class Pack:
    def __init__(self, path, name, broadcast, defaults, robots, tables=None):
        self.path = path
        self.tables = tables or {}  # [relay], [mocap], [rehearsal] as written (dicts)
        self.name = name
        self.broadcast = broadcast  # (host, port) or None
        self.defaults = defaults
        self.robots = robots

    def ids(self):
        return [r["id"] for r in self.robots]

    def robot(self, rid):
        for r in self.robots:
            if r["id"] == rid:
                return r
        raise FleetError("%s: no robot with id %d (ids: %s)" % (
            self.path, rid, " ".join(str(i) for i in self.ids()) or "none"))

    def port(self, rid):
        return self.robot(rid)["fields"].get("port", firmware.fwconfig().PORT)

    def config(self, rid, ssid, password):
        """config.json of robot rid (key.hex beside it)."""
        r = self.robot(rid)
        cfg = {"_hostname": "pack-%d" % rid,
               "_comment": "made by `pack provision` from %s; secrets: keep this file private"
               % self.path.rsplit("/", 1)[-1],
               "id": rid}
        cfg.update(r["fields"])
        cfg["wifi_ssid"] = ssid
        cfg["wifi_password"] = password
        return cfg


def _check_fields(table, where, allowed, errors, out, also=()):
    fw = firmware.fwconfig()
    for k in table:
        v = table[k]
        if k in SECRETS:
            errors.append("%s.%s: not allowed here: a secret does not belong in a file that may be "
                          "shared or committed (set PACK_WIFI_PASSWORD, or answer the prompt of "
                          "`pack provision`)" % (where, k))
        elif k in NOT_HERE:
            errors.append("%s.%s: not allowed here: `pack provision` writes the key beside each "
                          "config" % (where, k))
        elif k in fw.FIELDS and k in allowed:
            try:
                fw.FIELDS[k][0](v)
                out[k] = v
            except ValueError as e:
                errors.append("%s.%s: %s" % (where, k, e))
        elif k not in allowed:
            errors.append("%s.%s: unknown field (known: %s)" % (
                where, k, " ".join(sorted(set(allowed) | set(also)))))


def load(path):
    path = str(path)
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except OSError as e:
        raise FleetError("%s: cannot read (%s)" % (path, e.strerror)) from None
    except tomllib.TOMLDecodeError as e:
        raise FleetError("%s: not valid TOML (%s)" % (path, e)) from None
    if "robot" not in doc and any(k in doc for k in RELAY_TOML_TABLES):
        raise FleetError("%s: this is a relay config ([[robots]], [load]), not a pack file: give the "
                         "pack file (its [[robot]] tables); it drives `pack relay` too, with [relay] "
                         "and [mocap] tables (docs/LAB.md)" % path)
    errors = []
    for k in doc:
        if k not in ("pack", "robot") + OTHER_TABLES:
            errors.append("%s: %s: unknown table (known: [pack], [[robot]], %s)" % (
                path, k, ", ".join("[%s]" % t for t in OTHER_TABLES)))
        elif k in OTHER_TABLES and type(doc[k]) is not dict:
            errors.append("%s: %s: must be a table [%s]" % (path, k, k))
    pack = doc.get("pack", {})
    robots = doc.get("robot", [])
    if type(pack) is not dict:
        raise FleetError("%s: pack: must be a table [pack]" % path)
    if type(robots) is not list or not robots or not all(type(r) is dict for r in robots):
        raise FleetError("%s: robot: give one [[robot]] table per robot, with its id" % path)
    fields = _robot_fields()
    defaults = {}
    where = "%s: pack" % path
    _check_fields({k: v for k, v in pack.items() if k not in PACK_ONLY}, where, fields, errors,
                  defaults, PACK_ONLY)
    name = pack.get("name", "pack")
    if type(name) is not str:
        errors.append("%s.name: must be a string, got %r" % (where, name))
    broadcast = None
    if "broadcast" in pack:
        try:
            broadcast = parse_address(pack["broadcast"],
                                      defaults.get("port", firmware.fwconfig().PORT), ipv4_only=True)
        except ValueError as e:
            errors.append("%s.broadcast: %s" % (where, e))
    out = []
    seen = set()
    n_agents = firmware.fwconfig().N_AGENTS
    for i, r in enumerate(robots):
        where = "%s: robot[%d]" % (path, i)
        rid = r.get("id")
        if type(rid) is not int or not 0 <= rid < n_agents:
            errors.append("%s.id: must be an integer in 0..%d, got %r" % (where, n_agents - 1, rid))
            continue
        if rid in seen:
            errors.append("%s.id: robot %d is given twice" % (where, rid))
            continue
        seen.add(rid)
        own = {}
        _check_fields({k: v for k, v in r.items() if k not in ROBOT_ONLY}, where,
                      fields, errors, own, ROBOT_ONLY)
        merged = dict(defaults, **own)
        port = merged.get("port", firmware.fwconfig().PORT)
        address = None
        if "address" in r:
            try:
                address = parse_address(r["address"], port)
                if address[1] != port:
                    errors.append("%s.address: port %d is not the robot's port %d" % (
                        where, address[1], port))
            except ValueError as e:
                errors.append("%s.address: %s" % (where, e))
        body = r.get("body", "robot%d" % rid)
        if type(body) is not str or not body:
            errors.append("%s.body: must be the name of its mocap rigid body, got %r" % (where, body))
        out.append({"id": rid, "address": address, "fields": merged, "body": body})
    if errors:
        raise FleetError(errors)
    out.sort(key=lambda r: r["id"])
    return Pack(path, name, broadcast, defaults, out,
                {k: doc[k] for k in OTHER_TABLES if k in doc})


def check_config(cfg, where, key_path, params_where=None):
    """The firmware's own check of a robot config (ESP32 rules), and of its params as the robot
    makes its controller (firmware/app.py) -> [error lines]. params_where: where the params
    came from, if not the robot's own entry ("pack.toml: pack.params")."""
    fw = firmware.fwconfig()
    raw = dict(cfg, key_file=str(key_path))
    got, errors = fw.check(raw, where, firmware.esp32_hal())
    if not errors:
        try:
            params_for(got["controller"], got["preset"], got["params"])
        except ValueError as e:
            errors.append("%s: %s: %s" % (params_where or where + ": params", got["controller"], e))
    return errors


class _AnyBoard:
    """A board that adds no rules of its own: the digest is of the values the config gives."""
    platform = "any"


def digest(pack, rid):
    """The config digest robot rid reports in its telemetry once `pack provision` and `pack
    deploy` have put this pack file's config on it (firmware/fwconfig.py digest(): the config
    as the robot checks it; secrets, the key and the WiFi name left out)."""
    fw = firmware.fwconfig()
    cfg, _errors = fw.check(dict(fw_fields(pack, rid), key_file=""), pack.path, _AnyBoard())
    return fw.digest(cfg)


def fw_fields(pack, rid):
    """Robot rid's config.json fields from the pack file, but the WiFi secrets."""
    return {k: v for k, v in pack.config(rid, "", "").items() if not k.startswith("_")}


def config_mismatch(rid, got, want, path):
    """The line refusing robot rid: got, want = (digest, firmware version) reported by the robot
    and computed from the pack file at path. None when they agree."""
    if tuple(got[1]) == tuple(want[1]) and got[0] == want[0]:
        return None
    return ("robot %d reports config digest %08x, firmware %s (its deployed config); the pack file %s "
            "says %08x, firmware %s: run `pack provision --pack %s`, then `pack deploy --robot-id %d` "
            "to that robot" % (rid, got[0], "%d.%d.%d" % tuple(got[1]), path, want[0],
                               "%d.%d.%d" % tuple(want[1]), path, rid))
