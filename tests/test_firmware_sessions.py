"""Replay and lockout attacks on the real firmware (issue 13, defects 1, 2 and 4): the MicroPython
unix port robot (host/fleet/soak.py's FirmwareProcess), `pack` commands as the user runs them and
`pack relay --record`, on loopback. A capture is what an attacker on the network has: every
datagram the tools sent, kept by a socket in the middle, and a relay recording's packets."""
import hashlib
import hmac
import os
import struct
import pathlib
import selectors
import socket
import threading
import time

import pytest

from host.cli import main as pack_main
from host.fleet import commands, home
from host.relay.replay import read_packets
from shared_algo import wire

import waiting

ROOT = pathlib.Path(__file__).resolve().parents[1]
from host.fleet import soak  # noqa: E402
GEOM = {"wheel_radius_m": 0.03, "base_radius_m": 0.1, "max_wheel_speed_rad_s": 10.0,
        "wheel_offset_rad": 0.3}
MONTH_NS = 30 * 86400 * 10**9  # v1's millisecond numbers wrapped mod 2^32 every 49.7 days


class Middle:
    """A socket in the middle: the tools send to it, it forwards to the robot (one upstream
    socket per tool, so the robot's answers find their way back) and keeps every datagram."""

    def __init__(self, target):
        self.target = target
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.kept = []
        self._up = {}
        self._stop = threading.Event()
        self._sel = selectors.DefaultSelector()
        self._sel.register(self.sock, selectors.EVENT_READ, None)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            for key, _ in self._sel.select(0.05):
                try:
                    if key.data is None:  # a tool -> the robot
                        data, addr = self.sock.recvfrom(2048)
                        self.kept.append(data)
                        if addr not in self._up:
                            up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                            up.bind(("127.0.0.1", 0))
                            self._up[addr] = up
                            self._sel.register(up, selectors.EVENT_READ, addr)
                        self._up[addr].sendto(data, self.target)
                    else:  # the robot -> the tool
                        self.sock.sendto(key.fileobj.recv(2048), key.data)
                except OSError:
                    pass

    def close(self):
        self._stop.set()
        self._thread.join(5)
        for s in [self.sock] + list(self._up.values()):
            s.close()
        self._sel.close()


@pytest.fixture
def pack_home(tmp_path, monkeypatch):
    monkeypatch.setenv("PACK_HOME", str(tmp_path / "home"))
    monkeypatch.setenv("PACK_DEBUG", "1")  # the stand-in robot prints every change of its wheels
    return home.create_key(home.ensure_home() / "key.hex")


def pack_file(port, cfg):
    """The pack file of the one robot (config cfg, as it runs: its config digest is the file's),
    reached at 127.0.0.1:port (its own, or a man in the middle's)."""
    own = "".join("%s = %s\n" % (k, '"%s"' % v if isinstance(v, str) else v)
                  for k, v in sorted(cfg.items()) if k not in ("id", "port", "preset"))
    (home.home() / "pack.toml").write_text(  # the pack's preset: the relay's config is checked against it
        '[pack]\npreset = "%s"\nport = %d\n[[robot]]\nid = 0\naddress = "127.0.0.1"\n%s'
        % (cfg.get("preset", "lab"), port, own))


def quiet(*names):
    for n in names:
        commands.send(n, out=[].append)


def state(fw):
    """The robot's state and wheels, from the answer to a genuine tool's ping."""
    assert fw.command(wire.PING) == "ok", fw.console()
    tel = fw.expect(wire.TELEMETRY, 2.0)
    assert tel is not None, fw.console()
    return wire.STATE_NAMES[tel["state"]], tel["wheels"], tel


def replay(fw, packets, hz=50.0):
    """Send the captured packets to the robot from an attacker's socket of its own, at hz;
    returns what came back to it, decoded without the key's replay checks. Then a ping of the
    test's own (sender wire.HOST_LAST, used by nothing else here): the robot answers in order, so
    once its ack is back every answer to the capture is too; the ping's answers are left out."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    back = []
    logger = wire.Receiver(fw.key, None)
    marker = wire.Sender(fw.key, wire.HOST_LAST)

    def take():
        k, x = logger.decode(s.recv(512))
        if logger.dest == wire.HOST_LAST:
            return k == wire.ACK
        back.append((k, x))
        return False
    try:
        for p in packets:
            s.sendto(p, fw.addr)
            t_end = time.monotonic() + 1.0 / hz  # the pace of the capture
            while time.monotonic() < t_end:
                try:
                    take()
                except BlockingIOError:
                    time.sleep(0.001)
        s.sendto(bytes(marker.command(fw.rid, 1, wire.PING)), fw.addr)
        t_end = time.monotonic() + 10.0
        while time.monotonic() < t_end:
            try:
                if take():
                    return back
            except BlockingIOError:
                time.sleep(0.001)
        raise AssertionError("the robot did not answer a ping after the capture: %s" % fw.console())
    finally:
        s.close()


def refused(packets, key):
    """How many of the packets a robot refuses after a restart: all but its pings, stops and
    e-stops, which it takes whatever their nonce and number."""
    lg = wire.Receiver(key, None)
    n = 0
    for p in packets:
        k, x = lg.decode(p)
        n += not (k == wire.COMMAND and x[1] in (wire.PING, wire.STOP, wire.ESTOP))
    return n


def ops(packets, key):
    """The command ops among captured packets (decoded as a logger does)."""
    lg = wire.Receiver(key, None)
    out = []
    for p in packets:
        k, x = lg.decode(p)
        if k == wire.COMMAND:
            out.append((x[0], wire.OP_NAMES[x[1]]))
    return out


def test_a_capture_replayed_after_a_restart_leaves_the_robot_idle_and_its_motors_still(pack_home, tmp_path):
    key = pack_home
    cfg = dict(GEOM, id=0, mode="offboard", preset="paper-sim", port=soak.free_port(), telemetry_hz=20)
    sinks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(5)]
    for s in sinks:
        s.bind(("127.0.0.1", 0))
    try:
        with soak.FirmwareProcess(cfg, key=key) as fw:
            mid = Middle(fw.addr)
            try:
                pack_file(mid.port, cfg)
                quiet("arm", "start")  # through the socket in the middle: captured
            finally:
                mid.close()
            # the relay drives it (offboard: velocities) and records every packet it sends; the
            # pack file says where the robot is now (the relay checks its config against it)
            pack_file(fw.port, cfg)
            (tmp_path / "pack.key").write_text(key.hex())
            os.chmod(tmp_path / "pack.key", 0o600)
            ports = [fw.port] + [s.getsockname()[1] for s in sinks]
            robots = "".join('[[robots]]\nid = %d\nbody = "robot%d"\naddress = "127.0.0.1"\nport = %d\n'
                             % (i, i, p) for i, p in enumerate(ports))
            relay_cfg = tmp_path / "relay.toml"
            relay_cfg.write_text('[pack]\npreset = "paper-sim"\nkey_file = "%s"\nrate_hz = 50\n'
                                 '[mocap]\nsource = "sim"\nscenario = "balance"\n'
                                 '[load]\ncorners = ["corner0", "corner1", "corner2"]\n%s'
                                 % (tmp_path / "pack.key", robots))
            rec = tmp_path / "session.mcap"
            assert pack_main(["relay", "--config", str(relay_cfg), "--offboard", "--duration-s", "1.5",
                              "--bind", "127.0.0.1", "--no-advertise", "--record", str(rec)]) == 0
            moved = fw.console().count("wheels ")
            assert moved >= 5, fw.console()  # it ran on the relay's velocities: a real capture
        recorded = [bytes.fromhex(p["raw"]) for g in read_packets(rec).values() for p in g
                    if p["robot_id"] == 0]
        sent = ops(mid.kept, key)
        assert ("arm" in [o for _, o in sent] and "start" in [o for _, o in sent]
                and sum(p["type"] == "velocity" for g in read_packets(rec).values() for p in g
                        if p["robot_id"] == 0) >= 50), (sent, len(recorded))
        # the robot restarts (a reset, a watchdog, a power cycle); the capture is replayed to it
        with soak.FirmwareProcess(cfg, key=key) as fw:
            back = replay(fw, mid.kept + recorded)
            st, wheels, tel = state(fw)
            assert st == "idle" and not any(wheels), (st, wheels)
            assert "wheels " not in fw.console(), fw.console()  # never commanded to move
            assert tel["rejected"] == refused(mid.kept + recorded, key), tel  # all but pings and stops
            # no acknowledgement of the replayed arm or start reached the replaying socket: a
            # replayed ping, stop or e-stop (the relay's stop as it ended) is answered there,
            # one ack each, and nothing else is. Ids alone cannot tell them apart: each `pack`
            # command numbers its ids from its clock, so a ping of one may share the id of the
            # next one's start (the ack's nonce tells them apart for the tool that sent them).
            acked = sorted(x[0] for k, x in back if k == wire.ACK)
            unbound = sorted(c for c, o in ops(mid.kept + recorded, key) if o in ("ping", "stop", "estop"))
            assert acked == unbound, (acked, ops(mid.kept + recorded, key))
            # and a genuine tool still commands it, at once
            pack_file(fw.port, cfg)
            quiet("arm")
            assert state(fw)[0] == "armed"
    finally:
        for s in sinks:
            s.close()


def test_a_month_old_session_neither_locks_out_estop_nor_is_taken_again(pack_home, monkeypatch):
    key = pack_home
    cfg = dict(GEOM, id=0, mode="offboard", preset="paper-sim", port=soak.free_port(), telemetry_hz=20)
    real = time.time_ns
    with soak.FirmwareProcess(cfg, key=key) as fw:
        # a month ago (the robot has run since): the tools' clocks, and so their numbers, were
        # a month behind today's; everything they sent went through a socket in the middle
        mid = Middle(fw.addr)
        try:
            pack_file(mid.port, cfg)
            monkeypatch.setattr(time, "time_ns", lambda: real() - MONTH_NS)
            quiet("arm", "start", "stop")
            monkeypatch.setattr(time, "time_ns", real)
        finally:
            mid.close()
        assert state(fw)[0] == "stopped"
        pack_file(fw.port, cfg)
        lines = []
        acks = commands.send("estop", out=lines.append)  # today's: raises if unacknowledged
        assert acks[0].result == "ok" and acks[0].ms < commands.ESTOP_WITHIN_MS, lines
        assert state(fw)[0] == "estop"
        quiet("clear-estop")
        assert state(fw)[0] == "idle"
        # the month-old capture, replayed: its arm and start are refused (stale), not taken
        replay(fw, mid.kept)
        st, wheels, _ = state(fw)
        assert st == "idle" and not any(wheels), st
        quiet("arm", "stop", "estop")  # and today's tools still command it
        assert state(fw)[0] == "estop"


def test_many_sender_ids_do_not_crash_the_robot_at_a_100_kb_heap(pack_home):
    key = pack_home
    cfg = dict(GEOM, id=0, mode="offboard", preset="paper-sim", port=soak.free_port(), telemetry_hz=20)
    with soak.FirmwareProcess(cfg, key=key, heap="100K") as fw:
        state(fw)
        nonce = fw.tx.bound(fw.rid)  # its boot nonce, from the telemetry answering the ping
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for sid in range(256):  # a key holder: every sender id, to the robot and to all
                tx = wire.Sender(key, sid)
                for dest in (fw.rid, wire.BROADCAST):
                    s.sendto(bytes(tx.velocity(dest, 0.0, 0.0, 0.0, 0.0, to=nonce)), fw.addr)
                if sid % 8 == 7:  # not a flood: the robot reads these 16 before the next ones
                    waiting.wait_read(fw.port)
        finally:
            s.close()
        st, wheels, tel = state(fw)
        assert fw.proc.poll() is None and st == "idle", fw.console()
        assert tel["rejected"] == 2 * 241, tel  # every id outside 240..254: 'sender'
        pack_file(fw.port, cfg)
        acks = commands.send("estop", out=[].append)
        assert acks[0].result == "ok" and acks[0].ms < commands.ESTOP_WITHIN_MS
        assert "crashed" not in fw.console() and "MemoryError" not in fw.console()


def test_an_old_version_packet_is_refused_with_its_reason(pack_home):
    key = pack_home
    cfg = dict(GEOM, id=0, mode="offboard", preset="paper-sim", port=soak.free_port(), telemetry_hz=20)
    with soak.FirmwareProcess(cfg, key=key) as fw:
        # wire v1, as the tools before version 2 sent it (a 12-byte header, a 32-bit number)
        msg = struct.pack("<BBBBBBIH", 0x52, 0x50, 1, wire.COMMAND, wire.HOST_CLI, fw.rid, 7, 3)
        msg += struct.pack("<HB", 1, wire.ARM)
        old = msg + hmac.new(key, msg, hashlib.sha256).digest()[:16]
        for _ in range(3):
            fw.send(old)
        st, _w, tel = state(fw)
        assert st == "idle" and tel["rejected"] == 3, tel
        out = fw.wait_console("refusing wire v1", 2.0)
        assert out.count("refusing wire v1 packets: this firmware speaks v%d" % wire.VERSION) == 1, out  # once
