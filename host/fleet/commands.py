"""`pack arm | start | stop | estop | clear-estop [--robot N]`: pack commands, signed with the
pack key, to every known robot at once (or the --robot ones), acknowledged and retried.

estop goes to each robot's address, and to the pack's broadcast address if the pack file has one
(`broadcast = "192.168.4.255"`), resent every 10 ms to the robots that have not answered, and
reports which acknowledged within 100 ms. A robot that never answers is an error: make sure it
is stopped by hand. start first pings every robot and is sent to none if one reports a config
digest (or firmware) other than the pack file's (the line says both and what to do).
"""
from host.fleet import home, known, oplog
from host.fleet.errors import FleetError
from host.fleet.link import Link
from shared_algo import wire

ESTOP_WITHIN_MS = 100.0  # the acknowledgement budget of an e-stop
# name -> (wire op, resend interval [s], deadline [s])
OPS = {"arm": ("ARM", 0.1, 1.0), "start": ("START", 0.1, 1.0), "stop": ("STOP", 0.05, 1.0),
       "estop": ("ESTOP", 0.01, 1.0), "clear-estop": ("CLEAR_ESTOP", 0.1, 1.0)}
# why a robot refuses, from the state its telemetry reports right after the refusal
WHY_REFUSED = {"estop": "in estop: clear-estop first", "idle": "not armed: arm it first",
               "fault": "config fault: `pack monitor` shows it, fix the config and deploy",
               "running": "running: stop it first"}


def why_refused(tel):
    """The reason for a refusal, from the robot's telemetry after it (None: none came)."""
    if tel is None:
        return "(no telemetry came to say why: `pack monitor`)"
    state = wire.STATE_NAMES[tel[1]["state"]]
    return "(%s)" % WHY_REFUSED.get(state, "in state %s" % state)


def send(name, pack_path=None, only=None, deadline_s=None, bind=("", 0), out=print):
    op_name, resend_s, deadline = OPS[name]
    pack, robots, missing = known.known(pack_path, only)
    key = home.load_key()
    if not robots and not pack.broadcast:
        raise FleetError("no robot address known (ids %s)" % (" ".join(
            map(str, missing))), hint="add address = \"host\" to each [[robot]] of the pack "
            "file, or run `pack discover`")
    broadcast = pack.broadcast if only is None else None  # it reaches every robot
    targets = dict(robots)
    if broadcast:
        targets.update((rid, None) for rid in missing)  # they may answer the broadcast
    with Link(key, bind) as ln:
        if name == "start":  # nothing moves while a robot runs a config other than the pack file's
            differs = config_differs(ln, pack, robots)
            if differs:
                raise FleetError(differs + ["start: not sent to any robot"],
                                 hint="`pack discover` shows each robot's config digest")
        acks = ln.command(targets, getattr(wire, op_name), deadline_s=deadline_s or deadline,
                          resend_s=resend_s, broadcast=broadcast)
        refusing = [rid for rid in acks if acks[rid].result not in (None, "ok")]
        tel = ln.telemetry(refusing, 0.3) if refusing else {}  # a refusing robot sends its state
    heard = [rid for rid in missing if broadcast and acks[rid].result is not None]
    missing = [rid for rid in missing if rid not in heard]
    for rid in missing:
        acks.pop(rid, None)
    oplog.append(oplog.entry(name, acks, list(targets), bool(broadcast), "pack %s (sender %d)"
                             % (name, wire.HOST_CLI), ok=all(a.result == "ok" for a in acks.values())
                             and not missing))
    out("%s: %d robot%s, to each address%s" % (
        name, len(robots), "" if len(robots) == 1 else "s",
        " and broadcast %s:%d" % broadcast if broadcast else ""))
    bad = []
    unsent = {}  # id -> why nothing could be sent to it
    for rid in sorted(acks):
        a = acks[rid]
        where = "%s:%d" % robots[rid] if rid in robots else "(broadcast only)"
        if a.result is None and a.error and not a.sends:
            state = "NOT SENT: %s" % a.error
            bad.append(rid)
            unsent[rid] = a.error
        elif a.result is None:
            state = "NO ACK after %d sends" % a.sends
            bad.append(rid)
        else:
            n = a.sends - a.pings  # the pings that learnt its boot nonce are not resends
            state = "%-8s %7.2f ms%s" % (a.result, a.ms, "" if n <= 1 else " (%d sends)" % n)
            if a.result != "ok":
                state += "  " + why_refused(tel.get(rid))
        out("  robot %d  %-21s %s" % (rid, where, state))
    for rid in missing:
        out("  robot %d  no address known: NOT SENT%s" % (
            rid, " (and no answer to the broadcast)" if broadcast else ""))
    if ln.broadcast_error:
        out("  broadcast %s:%d  NOT SENT: %s" % (broadcast + (ln.broadcast_error,)))
    why = {}  # reason -> the refusing robots
    for rid in sorted(refusing):
        why.setdefault(why_refused(tel.get(rid)), []).append(str(rid))
    # every robot that did not do it is on the last lines: the refusing ones, then the unheard
    reasons = (["refused by " + "; ".join("robot %s %s" % (" ".join(rids), reason)
                                          for reason, rids in why.items())] if why else [])
    reasons += ["robot %d: %s" % (rid, unsent[rid]) for rid in sorted(unsent)]
    if name == "estop":
        late = [r for r in acks if acks[r].result is not None and acks[r].ms > ESTOP_WITHIN_MS]
        ok = [r for r in acks if acks[r].result is not None and acks[r].ms <= ESTOP_WITHIN_MS]
        if ok:
            out("acknowledged within %.0f ms: %s (slowest %.2f ms)" % (
                ESTOP_WITHIN_MS, " ".join(map(str, sorted(ok))), max(acks[r].ms for r in ok)))
        if late:
            out("acknowledged late: %s" % " ".join(
                "%d (%.0f ms)" % (r, acks[r].ms) for r in sorted(late)))
        if bad or missing:
            raise FleetError(reasons + ["robot%s %s did not acknowledge: stop %s by hand (power switch)"
                                        % ("" if len(bad + missing) == 1 else "s",
                                           " ".join(map(str, sorted(bad + missing))),
                                           "it" if len(bad + missing) == 1 else "them")])
    elif bad:
        silent = [rid for rid in bad if rid not in unsent]
        if not silent:
            raise FleetError(reasons, hint="fix the address in the pack file, or run `pack discover`")
        raise FleetError(reasons + ["no acknowledgement from robot %s" % " ".join(map(str, silent))],
                         hint="%s on, on the network, and deployed with this pack's key? `pack discover`"
                         % ("is it" if len(silent) == 1 else "are they"))
    elif missing:
        raise FleetError(reasons + ["not sent to robot %s: no address known" % " ".join(map(str, missing))],
                         hint="add address = \"host\" to its [[robot]], or run `pack discover`")
    if reasons:
        raise FleetError(reasons)
    return acks


def config_differs(ln, pack, robots):
    """Ping the robots {id: address} and compare each one's config digest and firmware version
    (its telemetry's) with the pack file's (host.fleet.packfile.digest) -> the lines refusing
    those that differ. A robot that does not answer is not judged here (the command says so)."""
    from host.fleet import firmware, packfile  # noqa: PLC0415
    acks = ln.command(robots, wire.PING, deadline_s=0.5, resend_s=0.1)
    tel = ln.telemetry([r for r in acks if acks[r].result], 0.3)
    fw = firmware.version()
    out = []
    for rid in sorted(tel):
        x = tel[rid][1]
        why = packfile.config_mismatch(rid, (x["digest"], x["fw"]), (packfile.digest(pack, rid), fw), pack.path)
        if why:
            out.append(why)
    return out


def add_command(p):
    p.add_argument("--robot", type=int, action="append",
                   help="only this robot id (repeat for more; default: every robot of the pack)")
    p.add_argument("--pack", help="pack file (default: the provisioned one in the pack home)")


def handler(name):
    def do(args):
        send(name, args.pack, args.robot)
        return 0
    do.__name__ = "do_" + name.replace("-", "_")
    return do


do_arm, do_start, do_stop = handler("arm"), handler("start"), handler("stop")
do_estop, do_clear_estop = handler("estop"), handler("clear-estop")
add_arm = add_start = add_stop = add_estop = add_clear_estop = add_command
