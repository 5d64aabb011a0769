"""`pack discover`: the robots on the network by their mDNS names (pack-<id>.local), each pinged
over the wire format: id, address, state, firmware, free heap, how soon after the ping its
telemetry came (at once since firmware 0.2), its config digest against the pack file's (ok, or
DIFFERS with a line saying what to do); and the relays
advertised as _pack-relay._udp. What it finds is kept in known.json for the pack commands.

    pack discover [--pack pack.toml] [--timeout-s 2] [--mdns-interface 127.0.0.1]
"""
import time

from host.fleet import home, known, packfile
from host.fleet.errors import FleetError
from host.fleet.link import Link


def discover(pack_path=None, timeout_s=2.0, interfaces=None, bind=("", 0), out=print):
    from host.fleet import mdns  # asyncio and zeroconf: only when discovering
    from shared_algo import wire
    pack = packfile.load(known.pack_path(pack_path))
    key = home.load_key()
    found, relays = mdns.discover(pack.ids(), timeout_s, interfaces)
    robots = {rid: (found[rid], pack.port(rid)) for rid in found}
    for r in pack.robots:  # a fixed address in the pack file is pinged too
        if r["id"] not in robots and r["address"]:
            robots[r["id"]] = r["address"]
    rows = {}
    if robots:
        with Link(key, bind) as ln:
            t0 = time.monotonic()
            acks = ln.command(robots, wire.PING, deadline_s=1.0, resend_s=0.1)
            ln.telemetry([r for r in acks if acks[r].result], 0.5)
            for rid, a in acks.items():  # (ms from the ping to its telemetry, the telemetry)
                t = ln.tel.get(rid)
                rows[rid] = (a, None if t is None else ((t[0] - t0) * 1000.0, t[1]))
    from host.fleet import firmware  # noqa: PLC0415
    fw = firmware.version()
    want = {rid: (packfile.digest(pack, rid), fw) for rid in pack.ids()}
    differs = []  # (id, the line refusing it): deployed config not the pack file's
    out("%-3s %-14s %-21s %-8s %-9s %-7s %-10s %-8s %-8s %s" % (
        "id", "name", "address", "ping", "state", "fw", "free heap", "tel", "seen by", "config"))
    answered = {}
    quiet = []  # answered the ping, sent us no telemetry
    for rid in pack.ids():
        name = "pack-%d.local" % rid
        if rid not in robots:
            out("%-3d %-14s %-21s no answer to mDNS within %.1f s" % (rid, name, "-", timeout_s))
            continue
        host, port = robots[rid]
        a, t = rows[rid]
        how = "mDNS" if rid in found else "pack file"
        addr = "%s:%d" % (host, port)
        if a.result is None:
            out("%-3d %-14s %-21s %-8s (no reply to the signed ping: off, another key, or "
                "another port)  %s" % (rid, name, addr, "none", how))
            continue
        answered[rid] = robots[rid]
        if t is None:
            quiet.append(rid)
            out("%-3d %-14s %-21s %-8s %-9s %-7s %-10s %-8s %s" % (
                rid, name, addr, "%.1f ms" % a.ms, "?", "?", "?", "none", how))
            continue
        after_ms, x = t
        why = packfile.config_mismatch(rid, (x["digest"], x["fw"]), want[rid], pack.path)
        if why:
            differs.append(why)
        out("%-3d %-14s %-21s %-8s %-9s %-7s %-10s %-8s %-8s %08x %s" % (
            rid, name, addr, "%.1f ms" % a.ms, wire.STATE_NAMES[x["state"]],
            "%d.%d.%d" % tuple(x["fw"]), x["free_heap"], "%.1f ms" % after_ms, how, x["digest"],
            "DIFFERS" if why else "ok"))
    if quiet:  # firmware 0.2 answers a ping with telemetry; before, it went to a driving relay
        out("robot(s) %s answered but sent no telemetry here: firmware before 0.2 sends it to "
            "the relay while one drives them (`pack deploy` brings 0.2), or it was lost"
            % " ".join(map(str, quiet)))
    for name, host, port, props in relays:
        out("relay %s at %s:%d (%s)" % (name, host, port, " ".join(
            "%s=%s" % kv for kv in sorted(props.items()))))
    if not relays:
        out("no relay advertised (%s)" % mdns.RELAY_TYPE)
    for why in differs:  # the relay refuses these robots: said here before a lab day starts
        out("config: " + why)
    if answered:
        known.save_found(answered)
    out("%d of %d robots answered%s" % (len(answered), len(pack.ids()),
                                        "; kept in %s" % (home.home() / "known.json")
                                        if answered else ""))
    if not answered:
        raise FleetError("no robot answered", hint="are they on, on this network, and "
                         "deployed with this pack's key? `pack monitor --port PORT` shows a "
                         "robot's console")
    return answered, relays


def add_discover(p):
    p.add_argument("--pack", help="pack file (default: the provisioned one in the pack home)")
    p.add_argument("--timeout-s", type=float, default=2.0,
                   help="longest mDNS wait; it ends sooner once every robot and a relay have "
                   "answered (default 2 s; more on a slow or busy network)")
    p.add_argument("--mdns-interface", action="append",
                   help="only this interface address for mDNS (repeat; default: all)")


def do_discover(args):
    discover(args.pack, args.timeout_s, args.mdns_interface)
    return 0
