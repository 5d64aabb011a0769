"""Pack commands host-in-the-loop: six robots (the real firmware on the MicroPython unix port,
host/fleet/soak.py's FirmwareProcess) on 127.0.0.10..15, one UDP port, known from the pack file's
addresses; `pack arm | start | stop | estop | clear-estop` as the user runs them."""
import os
import pathlib
import re
import subprocess
import sys

import pytest

from host.fleet import commands, estop_hil, home
from host.fleet.errors import FleetError
from host.fleet.link import Link
from shared_algo import wire

ROOT = pathlib.Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.usefixtures("micropython")  # missing: fails (tests/needs.py)
from host.fleet import soak  # noqa: E402
ADDR = ["127.0.0.%d" % (10 + i) for i in range(6)]


def pack_toml(port, addrs):
    return "[pack]\nport = %d\n" % port + "".join(
        "[[robot]]\nid = %d\n%s" % (i, "address = \"%s\"\n" % a if a else "")
        for i, a in enumerate(addrs))


@pytest.fixture(scope="module")
def six(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("six")
    old = os.environ.get("PACK_HOME")
    os.environ["PACK_HOME"] = str(tmp / "home")
    key = home.create_key(home.ensure_home() / "key.hex")
    port = soak.free_port()
    (home.home() / "pack.toml").write_text(pack_toml(port, ADDR))
    fws = []
    try:
        fws = [soak.FirmwareProcess({"id": i, "port": port, "bind": ADDR[i]}, key=key)
               for i in range(6)]
        yield key, port, fws
    finally:
        for f in fws:
            f.close()
        if old is None:
            del os.environ["PACK_HOME"]
        else:
            os.environ["PACK_HOME"] = old


def telemetry(key, port):
    with Link(key) as ln:
        robots = {i: (ADDR[i], port) for i in range(6)}
        acks = ln.command(robots, wire.PING)
        assert all(a.result == "ok" for a in acks.values()), acks
        tel = ln.telemetry(list(robots), 1.0)
    assert sorted(tel) == list(range(6)), "no telemetry from robot %s" % sorted(set(range(6)) - set(tel))
    return [tel[i][1] for i in range(6)]


def states(key, port):
    return [wire.STATE_NAMES[t["state"]] for t in telemetry(key, port)]


def pack(args):
    return subprocess.run([sys.executable, "-m", "host.cli"] + args, cwd=ROOT,
                          env=dict(os.environ), capture_output=True, text=True, timeout=60)


def test_the_command_sequence(six):
    key, port, fws = six
    # from idle, whatever the tests before left (stopped, armed): an e-stop, then clear it
    assert pack(["estop"]).returncode == 0 and pack(["clear-estop"]).returncode == 0
    assert states(key, port) == ["idle"] * 6
    r = pack(["start"])  # from idle: refused, arm first
    assert r.returncode == 1
    assert r.stdout.count("refused") == 6 and r.stdout.count("(not armed: arm it first)") == 6
    assert r.stderr.strip() == "pack: start: refused by robot 0 1 2 3 4 5 (not armed: arm it first)"
    for cmd, state in (("arm", "armed"), ("start", "running"), ("stop", "stopped"),
                       ("start", "running"), ("estop", "estop")):
        r = pack([cmd])
        assert r.returncode == 0, r.stdout + r.stderr
        assert r.stdout.splitlines()[0] == "%s: 6 robots, to each address" % cmd
        for i in range(6):
            assert "robot %d  %s:%d" % (i, ADDR[i], port) in r.stdout
        assert states(key, port) == [state] * 6
    r = pack(["arm"])  # latched
    assert r.returncode == 1 and r.stdout.count("(in estop: clear-estop first)") == 6
    assert r.stderr.strip() == "pack: arm: refused by robot 0 1 2 3 4 5 (in estop: clear-estop first)"
    r = pack(["clear-estop", "--robot", "2", "--robot", "4"])
    assert r.returncode == 0 and r.stdout.startswith("clear-estop: 2 robots")
    assert states(key, port) == ["estop", "estop", "idle", "estop", "idle", "estop"]
    r = pack(["start"])  # each robot's own reason
    assert r.stderr.strip() == "pack: start: refused by robot 0 1 3 5 (in estop: clear-estop " \
        "first); robot 2 4 (not armed: arm it first)"
    assert pack(["clear-estop"]).returncode == 0
    assert states(key, port) == ["idle"] * 6
    # a dozen pack commands, each a process numbering its packets from the clock: nothing lost
    assert [t["missed"] for t in telemetry(key, port)] == [0] * 6
    for f in fws:
        assert f.proc.poll() is None


def test_estop_reaches_all_six_within_100_ms(six):
    key, port, fws = six
    commands.send("arm", out=[].append)
    commands.send("start", out=[].append)
    lines = []
    acks = commands.send("estop", out=lines.append)
    assert all(a.result == "ok" and a.ms < commands.ESTOP_WITHIN_MS for a in acks.values())
    assert lines[-1].startswith("acknowledged within 100 ms: 0 1 2 3 4 5 (slowest ")
    assert states(key, port) == ["estop"] * 6
    commands.send("clear-estop", out=[].append)


def test_estop_is_resent_every_10_ms_for_a_second_to_the_silent_robots(tmp_path, monkeypatch):
    """docs/LAB.md: `pack estop` "sends to each robot's address and to the pack's broadcast
    address at once, resends every 10 ms to the silent ones for a second". Two robots that never
    answer and a broadcast address, on loopback: what reaches each, stamped by the kernel as it
    arrives (the test's own scheduling does not move the times)."""
    import socket
    import statistics

    import waiting
    monkeypatch.setenv("PACK_HOME", str(tmp_path / "home"))
    key = home.create_key(home.ensure_home() / "key.hex")
    addrs = ["127.0.0.20", "127.0.0.21", "127.0.0.22"]  # robot 0, robot 1, the broadcast address
    socks = []
    try:
        for a in addrs:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind((a, socks[0].getsockname()[1] if len(socks) > 1 else 0))
            waiting.stamp_arrivals(s)
        port = socks[0].getsockname()[1]
        pf = tmp_path / "pack.toml"
        pf.write_text(pack_toml(port, addrs[:2]).replace(
            "[pack]\n", "[pack]\nbroadcast = \"%s\"\n" % addrs[2]))
        r = pack(["estop", "--pack", str(pf)])
        assert r.returncode == 1, r.stdout + r.stderr
        got = []
        for s in socks:
            arrived = []
            while True:
                d = waiting.recv_stamped(s, 0.0)
                if d is None:
                    break
                arrived.append(d)
            got.append(arrived)
    finally:
        for s in socks:
            s.close()
    logger = wire.Receiver(key, None)
    for where, dest, arrived in zip(addrs, (0, 1, wire.BROADCAST), got):
        cmds = set()
        for data, _t in arrived:
            kind, x = logger.decode(data)
            assert kind == wire.COMMAND and x[1] == wire.ESTOP and logger.dest == dest, (where, kind, x)
            cmds.add(x[0])
        assert len(cmds) == 1, (where, cmds)  # one command, sent again and again
        times = [t for _d, t in arrived]
        gaps = [b - a for a, b in zip(times, times[1:])]
        span = times[-1] - times[0] if times else 0.0
        print("%s: %d e-stops over %.3f s, gaps median %.2f ms, min %.2f, max %.2f" % (
            where, len(times), span, 1000 * statistics.median(gaps or [0]), 1000 * min(gaps or [0]),
            1000 * max(gaps or [0])))
        # every 10 ms for a second: one round to every silent robot and the broadcast address,
        # each round 10 ms after the last began. On a loaded 2-core machine (docs/TIMING.md) a
        # round starts up to 25 ms late now and then (86 to 99 sends, over 0.985 s and more,
        # gaps 10.1-10.2 ms median, at most 34 ms), and a packet delayed inside its round makes
        # the next gap short (1 ms seen): so the count and the median, not the shortest gap,
        # tell a schedule faster than 10 ms
        assert 0.95 <= span <= 1.0, (where, span)
        assert 80 <= len(times) <= 101, (where, len(times))
        assert 0.0099 <= statistics.median(gaps) <= 0.0115, (where, gaps)
        assert max(gaps) < 0.1, (where, gaps)
    for rid in (0, 1):  # and the user is told how often it was tried
        assert re.search(r"robot %d  %s:%d +NO ACK after %d sends\n" % (
            rid, re.escape(addrs[rid]), port, len(got[rid])), r.stdout), (len(got[rid]), r.stdout)
    assert r.stderr.strip() == "pack: estop: robots 0 1 did not acknowledge: stop them by hand " \
        "(power switch)"


def test_estop_under_relay_load_host_in_the_loop():
    """The measurement of host/fleet/estop_hil.py, shortened: 10 rounds while a stand-in relay
    sends every robot measurements at 50 Hz (the robots run their controller meanwhile)."""
    acks = estop_hil.measure(rounds=10, load_hz=50.0)
    assert sorted(acks) == list(range(6))
    for i, rounds in acks.items():
        assert len(rounds) == 10
        assert all(a.result == "ok" and a.ms < commands.ESTOP_WITHIN_MS for a in rounds), rounds
    assert estop_hil.report(acks).count(" 10/10 ") == 6


def test_a_robot_that_does_not_answer_is_an_error_naming_it(six, tmp_path):
    key, port, fws = six
    p = tmp_path / "pack.toml"
    p.write_text(pack_toml(port, ADDR[:5] + ["127.0.0.99"]))  # nothing at robot 5's address
    r = pack(["estop", "--pack", str(p)])
    assert r.returncode == 1
    assert re.search(r"robot 5  127\.0\.0\.99:%d +NO ACK after \d+ sends" % port, r.stdout)
    assert "acknowledged within 100 ms: 0 1 2 3 4 " in r.stdout
    assert r.stderr.strip() == "pack: estop: robot 5 did not acknowledge: stop it by hand " \
        "(power switch)"
    p.write_text(pack_toml(port, ADDR[:4] + [None, None]))  # no address, not discovered
    r = pack(["stop", "--pack", str(p)])
    assert "robot 4  no address known: NOT SENT" in r.stdout and r.returncode == 1
    assert r.stderr.startswith("pack: stop: not sent to robot 4 5: no address known")
    pack(["clear-estop"])
    p.write_text(pack_toml(port, ADDR[:5] + ["127.0.0.99"]))
    r = pack(["start", "--pack", str(p)])  # five refuse, one is not there
    assert r.returncode == 1 and r.stderr.splitlines() == [
        "pack: start: refused by robot 0 1 2 3 4 (not armed: arm it first)",
        "pack: start: no acknowledgement from robot 5 (is it on, on the network, and deployed with "
        "this pack's key? `pack discover`)"], r.stderr


def test_start_is_sent_to_no_robot_while_one_runs_a_config_other_than_the_pack_files(six, tmp_path):
    # issue 18: robot 3 was deployed with the default k1, the pack file now says 0.2
    from host.fleet import firmware, packfile
    key, port, fws = six
    pack(["estop"])
    pack(["clear-estop"])
    assert pack(["arm"]).returncode == 0
    p = tmp_path / "pack.toml"
    p.write_text(pack_toml(port, ADDR).replace('id = 3\n', 'id = 3\nparams = { k1 = 0.2 }\n'))
    r = pack(["start", "--pack", str(p)])
    assert r.returncode == 1, r.stdout + r.stderr
    got = telemetry(key, port)[3]["digest"]
    fw = "%d.%d.%d" % firmware.version()
    assert r.stderr.splitlines()[0] == (
        "pack: start: robot 3 reports config digest %08x, firmware %s (its deployed config); the pack file %s "
        "says %08x, firmware %s: run `pack provision --pack %s`, then `pack deploy --robot-id 3` to that robot"
        % (got, fw, p, packfile.digest(packfile.load(p), 3), fw, p)), r.stderr
    assert "start: not sent to any robot" in r.stderr
    assert states(key, port) == ["armed"] * 6  # nothing moves
    p.write_text(pack_toml(port, ADDR))  # the file the robots were deployed from: started
    assert pack(["start", "--pack", str(p)]).returncode == 0 and states(key, port) == ["running"] * 6
    pack(["estop"])
    pack(["clear-estop"])


def test_estop_broadcast_reaches_a_robot_without_an_address(six, tmp_path):
    """On the lab network `broadcast = "192.168.4.255"`; on loopback a datagram to robot 2's own
    address stands in for it: destination 255 (every robot), and robot 2 answers it."""
    key, port, fws = six
    p = tmp_path / "pack.toml"
    p.write_text(pack_toml(port, ADDR[:2] + [None] + ADDR[3:]).replace(
        "[pack]\n", "[pack]\nbroadcast = \"%s\"\n" % ADDR[2]))
    lines = []
    acks = commands.send("estop", str(p), out=lines.append)
    assert lines[0] == "estop: 5 robots, to each address and broadcast %s:%d" % (ADDR[2], port)
    assert re.search(r"robot 2  \(broadcast only\) +ok ", "\n".join(lines))
    assert all(a.result == "ok" and a.ms < commands.ESTOP_WITHIN_MS for a in acks.values())
    assert sorted(acks) == list(range(6))
    assert states(key, port) == ["estop"] * 6
    commands.send("clear-estop", out=[].append)


def test_a_command_reaches_a_robot_known_only_by_broadcast(six, tmp_path):
    """arm needs the robot's boot nonce: a robot without an address is pinged at the broadcast
    address, and sent the command at the address its answer came from."""
    key, port, fws = six
    p = tmp_path / "pack.toml"
    p.write_text(pack_toml(port, ADDR[:2] + [None] + ADDR[3:]).replace(
        "[pack]\n", "[pack]\nbroadcast = \"%s\"\n" % ADDR[2]))
    lines = []
    acks = commands.send("arm", str(p), out=lines.append)
    assert re.search(r"robot 2  \(broadcast only\) +ok ", "\n".join(lines)), lines
    assert all(a.result == "ok" for a in acks.values()) and sorted(acks) == list(range(6))
    assert states(key, port) == ["armed"] * 6
    commands.send("stop", out=[].append)


def test_the_tools_do_not_disturb_the_relays_stream(six):
    """Relay (sender wire.HOST) measurements before and after a tool command (sender TOOL) are
    all taken: the tools' sequence numbers live in a stream of their own."""
    key, port, fws = six
    fw = fws[3]
    fw.addr = (ADDR[3], port)  # FirmwareProcess talks to 127.0.0.1 unless told
    assert fw.command(wire.ARM) == "ok" and fw.command(wire.START) == "ok"  # as HOST
    fw.drain()
    assert fw.command(wire.PING) == "ok"
    before = fw.expect(wire.TELEMETRY, 1.0)  # what the robots of this module refused so far
    assert before is not None
    m = soak.example_measurement()
    fw.drain()
    fw.send(fw.tx.measurement(3, m))
    commands.send("stop", only=[3], out=[].append)
    fw.send(fw.tx.measurement(3, m))
    assert fw.command(wire.PING) == "ok"
    fw.drain()
    tel = fw.expect(wire.TELEMETRY, 1.0)
    assert tel is not None and tel["state"] == 3  # stopped
    assert tel["rejected"] == before["rejected"], (before, tel)  # none of these refused


def test_a_ping_is_answered_with_the_state_while_a_relay_drives_the_robots(six):
    """A robot sends its telemetry to whoever sent it the newest packet: with a relay's 50 Hz
    stream that is the relay, except right after a ping, which is answered with it at once."""
    import threading
    key, port, fws = six
    before = states(key, port)
    stop = threading.Event()
    relay = threading.Thread(target=estop_hil._relay, args=(
        key, {i: (ADDR[i], port) for i in range(6)}, 50.0, stop, soak.example_measurement),
        daemon=True)
    relay.start()
    try:
        for _ in range(3):
            assert states(key, port) == before
    finally:
        stop.set()
        relay.join(2.0)


def test_unknown_robot_and_no_key(six, tmp_path, monkeypatch):
    with pytest.raises(FleetError, match="no robot with id 7"):
        commands.send("stop", only=[7])
    monkeypatch.setenv("PACK_HOME", str(tmp_path / "empty"))
    r = pack(["estop", "--pack", str(tmp_path / "nope.toml")])
    assert r.returncode == 1 and "nope.toml: cannot read" in r.stderr


def test_every_command_is_in_the_operators_log_with_who_acknowledged(six):
    """host/fleet/oplog.py: each pack command appends when, from which tool and process, to whom
    and who acknowledged; a relay's Tail reads only what came after it started."""
    from host.fleet import oplog
    key, port, fws = six
    tail = oplog.Tail()
    assert pack(["estop"]).returncode == 0
    r = pack(["arm"])  # latched in estop: refused by all six, still logged
    assert r.returncode == 1
    assert pack(["clear-estop", "--robot", "3"]).returncode == 0
    recs = tail.poll()
    assert [x["command"] for x in recs] == ["estop", "arm", "clear-estop"], recs
    estop, arm, clear = recs
    assert estop["targets"] == list(range(6)) and estop["acknowledged"] == list(range(6)) and estop["ok"]
    assert all(estop["acks"][str(i)]["result"] == "ok" and estop["acks"][str(i)]["ms"] < 1000 for i in range(6))
    assert arm["acknowledged"] == [] and not arm["ok"]
    assert all(arm["acks"][str(i)]["result"] not in (None, "ok") for i in range(6))  # refusals, answered
    assert clear["targets"] == [3] and clear["acknowledged"] == [3]
    assert estop["tool"] == "pack estop (sender %d)" % wire.HOST_CLI and estop["pid"] != os.getpid()
    assert tail.poll() == []  # read once
    text = oplog.path().read_text()
    assert key.hex() not in text  # nothing secret
    assert (oplog.path().stat().st_mode & 0o777) == 0o600
    assert oplog.say(arm).startswith("operator: arm from pack arm (sender 241) (pid %d on " % arm["pid"])
    assert oplog.say(arm).endswith("to robots 0 1 2 3 4 5: acknowledged by none; not by 0 1 2 3 4 5")
    assert pack(["clear-estop"]).returncode == 0  # leave them idle for the next test
