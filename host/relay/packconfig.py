"""The pack config (TOML) the relay runs from: which mocap rigid bodies are the six agents, the
load (one body, or its three corners) and the obstacles; each robot's address; the goal, rates,
limits and the key file. `load(path)` validates every field ([mocap] too: each source's options,
MOCAP_OPTIONS) and raises PackConfigError("file: field: problem"). key_file defaults to the key
`pack provision` makes (key.hex in the pack home, host/fleet/home.py), and key() refuses a key
file others can read."""

import dataclasses
import math
import os
import pathlib
import tomllib

from shared_algo import params as algo_params
from shared_algo.controller import CONTROLLERS, parameter_defaults
from host.args import DOTTED, host_problem, is_multicast  # noqa: F401  (checks of addresses, shared)


class PackConfigError(ValueError):
    """A bad pack config; the message names the file and the field."""


@dataclasses.dataclass
class Robot:
    id: int                 # 0..5; holds node id // 2
    body: str               # its mocap rigid body name
    host: str               # address or hostname (pack-<id>.local)
    port: int = 5800


@dataclasses.dataclass
class PackConfig:
    path: str = "<pack config>"
    preset: str = "lab"
    mode: str = "onboard"            # onboard: robots run the controller; offboard: the relay does
    controller: str = "toggle"
    key_file: str = ""
    rate_hz: float = 50.0            # packets to each robot per second (at most one per frame)
    sensor_range_m: float = 0.35
    goal: tuple | None = None        # goal of the load centre [m]; None: hold where it is
    route: str = "straight"          # "planned": head along a route round the obstacles too wide
                                     # to pass under the load (sim_harness.route), replanned as they move
    tilt_stop_deg: float = 15.0      # the pack stops beyond this tilt
    frame_timeout_ms: float = 100.0  # no mocap frame for this long: every robot stops
    min_mocap_hz: float = 60.0       # status warns below these rates
    min_packet_hz: float = 20.0
    room_m: float = 25.0             # a body beyond this from the mocap origin (any axis) is lost
    max_speed_m_s: float = 5.0       # a body moving faster than this (a jump) is lost
    source: str = "natnet"
    source_options: dict = dataclasses.field(default_factory=dict)
    robots: list = dataclasses.field(default_factory=list)
    load_body: str | None = None     # the load as one rigid body ...
    node_offsets: list | None = None  # ... with its nodes at these body-frame offsets [m]
    corner_bodies: list | None = None  # or: three bodies at the load's corners, nodes 0, 1, 2
    obstacle_bodies: list = dataclasses.field(default_factory=list)  # [(name, radius_m)]
    gains: dict = dataclasses.field(default_factory=dict)
    # robot id -> (config digest, firmware version) its telemetry must report: from the pack
    # file (host.fleet.packfile.digest); empty for an old relay config (nothing to compare with)
    digests: dict = dataclasses.field(default_factory=dict)
    # the desired pose trajectory ([[trajectory]], [[relay.trajectory]] in a pack file; issue 16):
    # waypoints [(t, x, y, z, tilt, tilt_dir, yaw)] in s, m, rad, t from when every robot runs
    trajectory: list = dataclasses.field(default_factory=list)

    def controller_params(self):
        return algo_params.controller_params(self.preset, extra=parameter_defaults(), **self.gains)

    def _key_field(self):
        return "relay.key_file" if getattr(self, "kind", None) == "pack file" else "pack.key_file"

    def key(self):
        """The pack key (32 bytes) from key_file: 64 hex digits, or 32 raw bytes. Refused when
        others can read or write it (as `pack provision` refuses its own key.hex)."""
        p = pathlib.Path(os.path.expanduser(self.key_file or str(default_key_file())))
        try:
            raw = p.read_bytes()
        except OSError as e:
            hint = ("run `pack provision --pack pack.toml` (it writes %s)" % default_key_file()
                    if p == default_key_file() else "give the key provisioned by `pack provision`, %s"
                    % default_key_file())
            raise PackConfigError("%s: %s: cannot read %s (%s); %s"
                                  % (self.path, self._key_field(), p, e.strerror, hint)) from None
        from host.fleet.home import exposed_mode  # noqa: PLC0415
        mode = exposed_mode(p)
        if mode is not None:
            raise PackConfigError("%s: %s: %s is readable by others (mode %04o): chmod 600 %s"
                                  % (self.path, self._key_field(), p, mode, p))
        text = raw.strip()
        key = None
        if len(text) == 64:
            try:
                key = bytes.fromhex(text.decode("ascii"))
            except (ValueError, UnicodeDecodeError):
                pass
        if key is None and len(raw) == 32:
            key = raw
        if key is None:
            raise PackConfigError("%s: %s: %s is not 32 bytes or 64 hex digits" % (self.path, self._key_field(), p))
        if not any(key):  # the wire refuses it: a placeholder, never a key
            raise PackConfigError("%s: %s: %s is all zeros, not a key: run `pack provision`"
                                  % (self.path, self._key_field(), p))
        return key


def default_key_file():
    """The key `pack provision` makes: key.hex in the pack home ($PACK_HOME, else
    $XDG_CONFIG_HOME/robotic-pack, else ~/.config/robotic-pack; host/fleet/home.py)."""
    from host.fleet import home  # noqa: PLC0415
    return home.home() / "key.hex"


def default_node_offsets(preset):
    """Nodes of an equilateral load in its body frame: node j at 90 + 120 j degrees."""
    R = algo_params.geometry(preset)["circumradius_m"]
    return [(R * math.cos(math.radians(90 + 120 * j)), R * math.sin(math.radians(90 + 120 * j)), 0.0)
            for j in range(3)]


def _num(where, v, lo=-math.inf, hi=math.inf):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise PackConfigError("%s: expected a number, got %r" % (where, v))
    if not lo <= v <= hi:
        raise PackConfigError("%s: %g is outside [%g, %g]" % (where, v, lo, hi))
    return float(v)


def _str(where, v):
    if not isinstance(v, str) or not v:
        raise PackConfigError("%s: expected a non-empty string, got %r" % (where, v))
    return v


def _known(where, table, known):
    for k in table:
        if k not in known:
            raise PackConfigError("%s: %s: unknown field (known: %s)" % (where, k, ", ".join(sorted(known))))


def parse(doc, path="<pack config>"):
    cfg = PackConfig(path=str(path))
    cfg.robot_index = {}
    _known(path, doc, {"pack", "mocap", "load", "robots", "obstacles", "controller", "trajectory"})
    pk = doc.get("pack", {})
    _known("%s: pack" % path, pk, {"preset", "mode", "controller", "key_file", "rate_hz", "sensor_range_m",
                                   "goal", "route", "tilt_stop_deg", "frame_timeout_ms", "min_mocap_hz", "min_packet_hz",
                                   "room_m", "max_speed_m_s"})
    cfg.preset = _str("%s: pack.preset" % path, pk.get("preset", cfg.preset))
    if cfg.preset not in algo_params.PRESETS:
        raise PackConfigError("%s: pack.preset: unknown preset %r (known: %s)"
                              % (path, cfg.preset, ", ".join(sorted(algo_params.PRESETS))))
    cfg.mode = pk.get("mode", cfg.mode)
    if cfg.mode not in ("onboard", "offboard"):
        raise PackConfigError("%s: pack.mode: expected 'onboard' or 'offboard', got %r" % (path, cfg.mode))
    cfg.controller = _str("%s: pack.controller" % path, pk.get("controller", cfg.controller))
    if cfg.controller not in CONTROLLERS:
        raise PackConfigError("%s: pack.controller: unknown controller %r (known: %s)"
                              % (path, cfg.controller, ", ".join(sorted(CONTROLLERS))))
    # default: the key `pack provision` makes (read by key(), so $PACK_HOME counts when it runs)
    cfg.key_file = _str("%s: pack.key_file" % path, pk["key_file"]) if "key_file" in pk else ""
    for name, lo, hi in (("rate_hz", 1, 1000), ("sensor_range_m", 0, 10), ("tilt_stop_deg", 0.5, 45),
                         ("frame_timeout_ms", 5, 5000), ("min_mocap_hz", 0, 1000), ("min_packet_hz", 0, 1000),
                         ("room_m", 1, 10000), ("max_speed_m_s", 0.1, 1000)):
        if name in pk:
            setattr(cfg, name, _num("%s: pack.%s" % (path, name), pk[name], lo, hi))
    if "goal" in pk:
        g = pk["goal"]
        if not (isinstance(g, list) and len(g) == 2):
            raise PackConfigError("%s: pack.goal: expected [x, y] in metres, got %r" % (path, g))
        cfg.goal = (_num("%s: pack.goal[0]" % path, g[0]), _num("%s: pack.goal[1]" % path, g[1]))
    from sim_harness.route import ROUTES
    cfg.route = pk.get("route", cfg.route)
    if cfg.route not in ROUTES:
        raise PackConfigError("%s: pack.route: expected one of %s, got %r" % (path, ", ".join(ROUTES), cfg.route))
    cfg.source, cfg.source_options = _mocap_section(doc.get("mocap", {}), path)
    ctl = doc.get("controller", {})
    for k, v in ctl.items():
        if k not in algo_params.CONTROLLER_DEFAULTS and k not in parameter_defaults():
            known = sorted(set(algo_params.CONTROLLER_DEFAULTS) | set(parameter_defaults()))
            raise PackConfigError("%s: controller.%s: unknown controller parameter (known: %s)"
                                  % (path, k, ", ".join(known)))
        cfg.gains[k] = _num("%s: controller.%s" % (path, k), v)
    if "trajectory" in doc:
        cfg.trajectory = _trajectory_section(cfg, doc["trajectory"], path)
    _load_section(cfg, doc.get("load"), path)
    _robots_section(cfg, doc.get("robots"), path)
    obs = doc.get("obstacles", [])
    if not isinstance(obs, list):
        raise PackConfigError("%s: obstacles: expected [[obstacles]] tables" % path)
    for k, o in enumerate(obs):
        w = "%s: obstacles[%d]" % (path, k)
        _known(w, o, {"body", "radius_m"})
        cfg.obstacle_bodies.append((_str(w + ".body", o.get("body")), _num(w + ".radius_m", o.get("radius_m"), 0.001, 10)))
    return cfg


def _trajectory_section(cfg, value, path):
    """[[trajectory]] tables, as a scenario's (sim_harness.scenario: t_s, xy, height_m, tilt_deg,
    tilt_dir_deg, yaw_deg; a field left out keeps the waypoint before's) -> waypoint rows. The
    relay does not know where the load starts, so the first waypoint gives xy and yaw_deg; its
    height defaults to the controller's node_z. Each waypoint is checked as a robot checks it
    (shared_algo.trajectory.rows_problem: times, tilt, the rods' reach on the way too) and as a
    scenario's pace (sim_harness.pace: the robots' speed limit), the bad one named; at most wire.MAX_WAYPOINTS (what set_trajectory carries)."""
    import re  # noqa: PLC0415
    from shared_algo import trajectory, wire  # noqa: PLC0415
    from sim_harness.scenario import ScenarioError, _trajectory  # noqa: PLC0415
    try:
        tables = _trajectory(path, value)
    except ScenarioError as e:
        raise PackConfigError(str(e)) from None
    for k in ("xy", "yaw_deg"):
        if k not in tables[0]:
            raise PackConfigError("%s: trajectory[0].%s: missing: the relay does not know the load's start, so "
                                  "the first waypoint says it" % (path, k))
    if len(tables) > wire.MAX_WAYPOINTS:
        raise PackConfigError("%s: trajectory: %d waypoints, the robots take at most %d (set_trajectory)"
                              % (path, len(tables), wire.MAX_WAYPOINTS))
    if cfg.goal is not None or cfg.route != "straight":
        raise PackConfigError("%s: trajectory: give a trajectory or pack.goal / pack.route, not both: the "
                              "trajectory's centre is the goal" % path)
    prev = {"height_m": cfg.controller_params()["node_z"], "tilt_deg": 0.0, "tilt_dir_deg": 0.0}
    rows = []
    for w in tables:
        prev = dict(prev, **{k: v for k, v in w.items() if k != "t_s"})
        rows.append((float(w["t_s"]), float(prev["xy"][0]), float(prev["xy"][1]), float(prev["height_m"]),
                     math.radians(prev["tilt_deg"]), math.radians(prev["tilt_dir_deg"]),
                     math.radians(prev["yaw_deg"])))
    if rows[0][0] < 0:
        raise PackConfigError("%s: trajectory[0].t_s: %g s is before the start" % (path, rows[0][0]))
    g = algo_params.geometry(cfg.preset)
    why = trajectory.rows_problem(rows, g["circumradius_m"], g["joint_z_m"], g["rod_m"])
    if why is not None:  # "waypoint 2: ..." as the file names it: trajectory[2]
        why = re.sub(r"^waypoints? (\d+)(?: -> (\d+))?", lambda m: "trajectory[%s]" % m.group(1) + (
            " -> trajectory[%s]" % m.group(2) if m.group(2) else ""), why)
        raise PackConfigError("%s: %s" % (path, why))
    from sim_harness.pace import pace_problem  # noqa: PLC0415
    traj = trajectory.Trajectory(rows)  # and one the robots can follow in time, as a scenario's
    why = pace_problem(traj, g["circumradius_m"], g["joint_z_m"], g["rod_m"], cfg.controller_params()["v_max"],
                       traj.yaw_rate_max)
    if why is not None:
        raise PackConfigError("%s: %s" % (path, why))
    return rows


def _load_section(cfg, ld, path):
    if not isinstance(ld, dict):
        raise PackConfigError("%s: load: missing [load] with body = NAME or corners = [N0, N1, N2]" % path)
    _known("%s: load" % path, ld, {"body", "node_offsets_m", "corners"})
    if ("body" in ld) == ("corners" in ld):
        raise PackConfigError("%s: load: give exactly one of body or corners" % path)
    if "body" in ld:
        cfg.load_body = _str("%s: load.body" % path, ld["body"])
        off = ld.get("node_offsets_m")
        if off is None:
            cfg.node_offsets = default_node_offsets(cfg.preset)
        else:
            if not (isinstance(off, list) and len(off) == 3):
                raise PackConfigError("%s: load.node_offsets_m: expected 3 [x, y, z] offsets" % path)
            cfg.node_offsets = [tuple(_num("%s: load.node_offsets_m[%d]" % (path, j), c) for c in o)
                                if isinstance(o, list) and len(o) == 3 else
                                _fail("%s: load.node_offsets_m[%d]: expected [x, y, z]" % (path, j))
                                for j, o in enumerate(off)]
    else:
        c = ld["corners"]
        if not (isinstance(c, list) and len(c) == 3):
            raise PackConfigError("%s: load.corners: expected 3 body names (nodes 0, 1, 2)" % path)
        cfg.corner_bodies = [_str("%s: load.corners[%d]" % (path, j), n) for j, n in enumerate(c)]


def _fail(msg):
    raise PackConfigError(msg)


def _robots_section(cfg, robots, path):
    if not isinstance(robots, list) or len(robots) != algo_params.N_AGENTS:
        raise PackConfigError("%s: robots: expected %d [[robots]] tables, got %s"
                              % (path, algo_params.N_AGENTS, len(robots) if isinstance(robots, list) else 0))
    seen = set()
    for k, r in enumerate(robots):
        w = "%s: robots[%d]" % (path, k)
        _known(w, r, {"id", "body", "address", "port"})
        rid = r.get("id")
        if isinstance(rid, bool) or not isinstance(rid, int) or not 0 <= rid < algo_params.N_AGENTS:
            raise PackConfigError("%s.id: expected an integer 0..5, got %r" % (w, rid))
        if rid in seen:
            raise PackConfigError("%s.id: robot %d appears twice" % (w, rid))
        seen.add(rid)
        port = r.get("port", 5800)
        if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
            raise PackConfigError("%s.port: expected a UDP port 1..65535, got %r" % (w, port))
        address = r.get("address", "pack-%d.local" % rid)
        problem = host_problem(address)
        if problem:
            raise PackConfigError("%s.address: %s" % (w, problem))
        cfg.robots.append(Robot(rid, _str(w + ".body", r.get("body")), address, port))
        cfg.robot_index[rid] = k  # where each robot is in the file, for messages (not a field)
    cfg.robots.sort(key=lambda r: r.id)



# ---- [mocap]: the source and its options, checked here so a mistake is one line ----------------
def _opt_int(lo, hi):
    def check(where, v):
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise PackConfigError("%s: must be an integer in %d..%d, got %r" % (where, lo, hi, v))
        return v
    return check


def _opt_num(lo, hi):
    def check(where, v):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
            raise PackConfigError("%s: must be a number in %g..%g, got %r" % (where, lo, hi, v))
        return v
    return check


def _opt_bool(where, v):
    if not isinstance(v, bool):
        raise PackConfigError("%s: must be true or false, got %r" % (where, v))
    return v


def _opt_choice(*choices):
    def check(where, v):
        if v not in choices:
            raise PackConfigError("%s: must be %s, got %r" % (where, " or ".join(repr(c) for c in choices), v))
        return v
    return check


def _opt_str(where, v):
    if not isinstance(v, str) or not v:
        raise PackConfigError("%s: must be a non-empty string, got %r" % (where, v))
    return v


def _opt_host(where, v):
    problem = host_problem(v)
    if problem:
        raise PackConfigError("%s: %s" % (where, problem))
    return v


def _opt_ipv4(where, v):
    if host_problem(v) or not isinstance(v, str) or not DOTTED.match(v):
        raise PackConfigError("%s: must be an IPv4 address (four numbers 0..255), got %r" % (where, v))
    return v


def _opt_multicast(where, v):
    if not (isinstance(v, str) and is_multicast(v)):
        raise PackConfigError("%s: must be a multicast IPv4 address (224.0.0.0 to 239.255.255.255), got %r"
                              % (where, v))
    return v


def _opt_scalar(where, v):
    if isinstance(v, (dict, list)):
        raise PackConfigError("%s: must be a string or a number, got %r" % (where, v))
    return v


_PORT = _opt_int(1, 65535)
_UP_AXIS = _opt_choice("y", "z")
_TIMEOUT = _opt_num(0.001, 600)
MOCAP_OPTIONS = {  # source -> {option: check}; a source not here takes any option
    "natnet": {"server_ip": _opt_host, "up_axis": _UP_AXIS, "connect_timeout_s": _TIMEOUT,
               "modeldef_timeout_s": _TIMEOUT, "command_port": _PORT, "data_port": _PORT,
               "local_ip": _opt_ipv4, "multicast": _opt_bool, "multicast_group": _opt_multicast,
               "keepalive_interval_s": _TIMEOUT, "max_packets_per_poll": _opt_int(1, 10 ** 6),
               "reset_frames": _opt_int(0, 10 ** 9), "app_name": _opt_str,
               "max_drain_s": _opt_num(0.0001, 1), "renumber_after": _opt_int(1, 1000),
               "reply_window_s": _TIMEOUT, "modeldef_interval_s": _opt_num(0, 600)},
    "motioncapture": {"system": _opt_str, "up_axis": _UP_AXIS, "connect_timeout_s": _TIMEOUT,
                      "max_duration_s": _opt_num(0.001, 10 ** 7), "hostname": _opt_host,
                      "interface_ip": _opt_ipv4, "port_command": _PORT, "*": _opt_scalar},
    "replay": {"path": _opt_str, "speed": _opt_num(0, 1000), "timebase": _opt_choice("live", "recording")},
    "pcapng": {"path": _opt_str, "speed": _opt_num(0, 1000), "up_axis": _UP_AXIS, "server_ip": _opt_ipv4,
               "data_port": _PORT, "natnet": _opt_choice("2.5", "2.6", "2.7", "2.8", "2.9", "2.10", "2.11",
                                                          "3.0", "3.1", "4.0", "4.1", "4.2")},
    "sim": {"scenario": _opt_str, "speed": _opt_num(0, 1000), "controller": _opt_str,
            "seed": _opt_int(0, 2 ** 32 - 1)},
}
MOCAP_REQUIRED = {"replay": ("path",), "pcapng": ("path",)}


def _mocap_section(mc, path):
    """[mocap] -> (source name, its options), every option checked: a typo or a bad value is one
    line naming mocap.<option>."""
    from host.relay.mocap import SOURCES  # noqa: PLC0415
    if not isinstance(mc, dict):
        raise PackConfigError("%s: mocap: expected a [mocap] table" % path)
    mc = dict(mc)
    source = mc.pop("source", "natnet")
    known = set(SOURCES) | set(MOCAP_OPTIONS)  # MOCAP_OPTIONS: `sim` too, registered only once
    if source not in known:  # something makes one (pack relay imports host.standin.sim_source then)
        raise PackConfigError("%s: mocap.source: unknown mocap source %r (known: %s)"
                              % (path, source, ", ".join(sorted(known))))
    checks = MOCAP_OPTIONS.get(source)
    if checks is None:  # a source registered by other code: its own checks
        return source, mc
    for k in MOCAP_REQUIRED.get(source, ()):
        if k not in mc:
            raise PackConfigError("%s: mocap.%s: missing (source %r needs it)" % (path, k, source))
    for k, v in mc.items():
        check = checks.get(k) or checks.get("*")
        if check is None:
            raise PackConfigError("%s: mocap.%s: unknown option for source %r (known: source, %s)"
                                  % (path, k, source, ", ".join(sorted(c for c in checks if c != "*"))))
        check("%s: mocap.%s" % (path, k), v)
    return source, mc


def load(path):
    """A relay config from the pack file (its [[robot]] tables, [pack], [relay], [mocap]: the one
    file of the lab, from_pack_file) or from an old relay config ([[robots]], [load] ...)."""
    p = pathlib.Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise PackConfigError("%s: cannot read (%s)" % (p, e.strerror)) from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise PackConfigError("%s: not valid TOML: %s" % (p, e)) from None
    if "robot" in doc:
        return from_pack_file(p)
    cfg = parse(doc, p)
    cfg.kind = "relay config"
    return cfg


# ---- the pack file (host/fleet/packfile.py) as the relay's config --------------------------
RELAY_FIELDS = ("key_file", "rate_hz", "sensor_range_m", "goal", "route", "tilt_stop_deg",
                "frame_timeout_ms", "min_mocap_hz", "min_packet_hz", "room_m", "max_speed_m_s")
DEFAULT_CORNERS = ["corner0", "corner1", "corner2"]  # the load's corner bodies, by default
_RENAMED = (("pack.key_file", "relay.key_file"), ("load", "relay.load"), ("obstacles", "relay.obstacles"),
            ("trajectory", "relay.trajectory"),
            ("controller.", "pack.params."), ("robots[", "robot["))


def from_pack_file(path):
    """The relay's config from the pack file: robots (id, address, port, body = its mocap rigid
    body, default robot<id>), mode, controller, preset and params from [pack]; [relay] the
    relay's own fields (rate_hz, goal, route, tilt_stop_deg ..., `load` = {corners = [...]} or
    {body = ...}, default the corners corner0..2; [[relay.obstacles]]); [mocap] as in a relay
    config. A robot provisioned for another mode or preset than the pack's is refused, naming
    both: the relay senses and sends for the pack's."""
    from host.fleet import firmware, packfile  # noqa: PLC0415
    from host.fleet.errors import FleetError  # noqa: PLC0415
    path = str(path)
    try:
        pack = packfile.load(path)
    except FleetError as e:
        raise PackConfigError("; ".join(e.lines)) from None
    relay = pack.tables.get("relay", {})
    known = set(RELAY_FIELDS) | {"load", "obstacles", "trajectory"}
    for k in relay:
        if k not in known:
            raise PackConfigError("%s: relay.%s: unknown field (known: %s)" % (path, k, ", ".join(sorted(known))))
    fields = firmware.fwconfig().FIELDS
    top = {k: pack.defaults.get(k, fields[k][1]) for k in ("preset", "mode", "controller")}
    for r in pack.robots:
        for k in ("mode", "preset"):
            v = r["fields"].get(k, top[k])
            if v != top[k]:
                raise PackConfigError(
                    "%s: robot %d runs %s %r, the pack (and so the relay) %s %r: the relay senses and "
                    "sends for one; give every robot the pack's %s" % (path, r["id"], k, v, k, top[k], k))
    doc = {"pack": dict(top, **{k: relay[k] for k in RELAY_FIELDS if k in relay}),
           "mocap": pack.tables.get("mocap", {}),
           "load": relay.get("load", {"corners": list(DEFAULT_CORNERS)}),
           "obstacles": relay.get("obstacles", []),
           **({"trajectory": relay["trajectory"]} if "trajectory" in relay else {}),
           "controller": dict(pack.defaults.get("params", {})),
           "robots": [{"id": r["id"], "body": r["body"],
                       "address": r["address"][0] if r["address"] else "pack-%d.local" % r["id"],
                       "port": r["fields"].get("port", firmware.fwconfig().PORT)} for r in pack.robots]}
    try:
        cfg = parse(doc, path)
    except PackConfigError as e:  # named as the pack file names it
        msg = str(e)
        head = path + ": "
        if msg.startswith(head):
            rest = msg[len(head):]
            for old, new in _RENAMED:
                if rest.startswith(old):
                    rest = new + rest[len(old):]
                    break
            else:
                if rest.startswith("pack.") and rest.split(".", 1)[1].split(":")[0] in RELAY_FIELDS:
                    rest = "relay." + rest[len("pack."):]
            msg = head + rest
        raise PackConfigError(msg) from None
    cfg.kind = "pack file"
    cfg.pack = pack
    fw = firmware.version()
    cfg.digests = {r["id"]: (packfile.digest(pack, r["id"]), fw) for r in pack.robots}
    cfg.robots_table = "robot"
    cfg.robot_index = {r["id"]: k for k, r in enumerate(pack.robots)}
    return cfg


def check_provisioned(cfg):
    """An old relay config (not the pack file itself) against the pack file `pack provision`
    kept in the pack home, if there is one: check_against_pack."""
    if getattr(cfg, "kind", None) != "relay config":
        return
    from host.fleet import home, packfile  # noqa: PLC0415
    from host.fleet.errors import FleetError  # noqa: PLC0415
    p = home.home() / "pack.toml"
    if not p.is_file():
        return
    try:
        pack = packfile.load(p)
    except FleetError:
        return  # provision checked it; a hand-edited copy is provision's to say
    check_against_pack(cfg, pack)


def check_against_pack(cfg, pack):
    """An old relay config against the provisioned pack file (host.fleet.packfile.Pack): the
    preset, the mode, each robot's port; a mismatch is refused naming both."""
    from host.fleet import firmware  # noqa: PLC0415
    fields = firmware.fwconfig().FIELDS
    for k in ("preset", "mode"):
        want = pack.defaults.get(k, fields[k][1])
        if getattr(cfg, k) != want:
            raise PackConfigError("%s: pack.%s is %r, but the provisioned pack file %s says %r: the robots "
                                  "run %r; give `pack relay --config %s` (the pack file) instead"
                                  % (cfg.path, k, getattr(cfg, k), pack.path, want, want, pack.path))
    ports = {r["id"]: r["fields"].get("port", firmware.fwconfig().PORT) for r in pack.robots}
    for r in cfg.robots:
        if r.id in ports and r.port != ports[r.id]:
            raise PackConfigError("%s: robot %d: port %d, but the provisioned pack file %s gives it port %d"
                                  % (cfg.path, r.id, r.port, pack.path, ports[r.id]))
