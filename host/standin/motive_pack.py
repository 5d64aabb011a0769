"""`pack fake-motive PACKFILE` (or --pack FILE): the fake Motive the pack file's relay reads.

From the pack file: the world, as `pack rehearse` takes it (its [rehearsal] table: scenario,
default the preset's own, and mocap_hz, the frame rate), the bodies named as its relay names them
([[robot]] body, relay.load corners, relay.obstacles), and where to serve from its [mocap] table
(server_ip the address to serve on, command_port, data_port, multicast, multicast_group), so that
`pack relay --config PACKFILE` connects to it as it would to Motive. Flags win over the file.

Refused before anything is served, in one line naming both sides: a world on another preset than
the pack file's, or whose obstacles the relay does not name, a load the relay reads as one body,
and a [mocap] source other than natnet (that relay would not read a NatNet server)."""

from host.args import PackError

# [mocap] option -> the fake Motive's argument it sets (unless its flag was given)
SERVE_FROM = {"server_ip": "interface", "command_port": "command_port", "data_port": "data_port",
              "multicast": "multicast", "multicast_group": "multicast_group"}
DEFAULTS = {"interface": "127.0.0.1", "command_port": 1510, "data_port": 1511, "multicast": True,
            "multicast_group": "239.255.42.99", "rate_hz": 120.0}


def pack_argument(args):
    """The pack file given as PACKFILE or --pack (once), or None."""
    given = [p for p in (getattr(args, "packfile", None), getattr(args, "pack", None)) if p]
    if len(given) == 2 and given[0] != given[1]:
        raise PackError("two pack files, %s and --pack %s: give one" % tuple(given))
    return given[0] if given else None


def from_pack_file(path, args):
    """-> (scenario, names, serve): the world, the bodies' names {robots, corners, obstacles},
    and the fake Motive's settings {interface, command_port, data_port, multicast,
    multicast_group, rate_hz}, the flags over the pack file's tables."""
    from host.relay import packconfig
    from host.standin import rehearsal
    from sim_harness.scenario import ScenarioError, load
    try:
        cfg = packconfig.load(path)
    except packconfig.PackConfigError as e:
        raise PackError(str(e)) from None
    if getattr(cfg, "kind", None) != "pack file":
        raise PackError("%s: this is a relay config, not a pack file: give the pack file (its [[robot]] "
                        "tables), whose [rehearsal] and [mocap] tables say what to serve" % path)
    if cfg.source != "natnet":
        raise PackError("%s: mocap.source is %r: the pack file's relay reads no NatNet server, so a fake "
                        "Motive would serve nobody: give source = \"natnet\" (the default) in [mocap]"
                        % (cfg.path, cfg.source))
    try:
        s = rehearsal.settings(cfg, type("Flags", (), {"scenario": args.scenario})())
    except rehearsal.RehearsalError as e:
        raise PackError(str(e)) from None
    try:
        sc = load(s["scenario"])
    except ScenarioError as e:
        raise PackError("%s: %s" % ("--scenario" if args.scenario else "rehearsal.scenario", e)) from None
    where = "%s: %s %r" % (cfg.path, "--scenario" if args.scenario else "rehearsal.scenario", s["scenario"])
    try:
        rehearsal.check_world(sc, cfg, where)
    except rehearsal.RehearsalError as e:
        raise PackError(str(e)) from None
    names = {"robots": [r.body for r in cfg.robots], "corners": list(cfg.corner_bodies),
             "obstacles": [n for n, _r in cfg.obstacle_bodies]}
    serve = {k: getattr(args, k) for k in DEFAULTS}
    for option, arg in SERVE_FROM.items():
        if serve[arg] is None and option in cfg.source_options:
            serve[arg] = cfg.source_options[option]
    if serve["rate_hz"] is None and "mocap_hz" in cfg.pack.tables.get("rehearsal", {}):
        serve["rate_hz"] = s["mocap_hz"]
    return sc, names, fill(serve, pack_file=True)


def fill(serve, pack_file=False):
    """The settings not given, from DEFAULTS (Motive's own: ports 1510 and 1511, multicast);
    for a pack file's relay that reads unicast, the data port is any free one (frames go to each
    client's command socket, the server says its data port, and a relay on the same computer may
    hold 1511)."""
    out = {k: DEFAULTS[k] if serve.get(k) is None else serve[k] for k in DEFAULTS}
    if pack_file and serve.get("data_port") is None and not out["multicast"]:
        out["data_port"] = 0
    return out
