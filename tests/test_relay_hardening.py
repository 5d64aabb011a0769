"""`pack relay` under attack, as issue 13 found it: real NatNet frames from a fake Motive over
loopback UDP, the real relay as a subprocess, six robot stand-ins decoding what it sends.

One test per defect the attack found on the relay's side (3, 5, 6, 7, 8, the recordings' mode,
the stall warning); each failed on the code the issue was filed against. The NatNet client's
and the parser's own tests are in test_natnet_hardening.py."""
import math
import os
import signal
import socket
import stat
import struct
import subprocess
import sys
import threading
import time

import pytest

from host import natnet as nn
from relay_rig import RelayRig
from shared_algo import wire

pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGSTOP"), reason="POSIX signals")


def with_position(bodies, name, pos):
    return [(b[0], b[1], pos, b[3]) + tuple(b[4:]) if b[1] == name else b for b in bodies]


def flip_exponent_bit(x):
    """x as the float32 Motive sends, with the top bit of its exponent flipped."""
    (u,) = struct.unpack("<I", struct.pack("<f", x))
    return struct.unpack("<f", struct.pack("<I", u ^ (1 << 30)))[0]


def rate_and_gap(times, t0, t1):
    """(packets per second in [t0, t1], the longest gap between two of them [s])."""
    ts = [t for t in times if t0 <= t <= t1]
    gaps = [b - a for a, b in zip([t0] + ts, ts + [t1])]
    return len(ts) / (t1 - t0), max(gaps)


def test_defect3_huge_or_nan_poses_neither_end_the_relay_nor_are_signed(tmp_path):
    """A load quaternion of 1e38 (a finite float32) ended the relay with OverflowError; a flipped
    exponent bit reached robot 0 as node_dx -6.79e37; a NaN position was signed and sent."""
    with RelayRig(tmp_path, load_body=True) as rig:
        x1 = next(b for b in rig.bodies if b[1] == "robot1")[2]
        for name, pos in (("robot0", (1e38, 0.05, 0.2)), ("robot1", (flip_exponent_bit(x1[0]),) + x1[1:]),
                          ("robot2", (0.1, math.inf, 0.1)), ("robot3", (math.nan, 0.05, 0.1))):
            t0 = time.monotonic()
            rig.glitch(lambda b: with_position(b, name, pos), frames=6)  # one falls due at 50 Hz
            robot = int(name[-1])
            assert rig.wait(lambda: min(rig.counts(since=t0 + 0.2)) >= 5, 10), (name, rig.counts(), rig.stderr())
            stops = [x for _t, kind, x in rig.packets(robot, since=t0) if kind == wire.COMMAND and x[1] == wire.STOP]
            assert stops, "robot %d was not stopped for its bad pose" % robot
        rig.glitch(lambda b: [(c[0], c[1], c[2], (0.0, 1e38, 0.0, 1e38)) if c[1] == "load" else c for c in b], frames=6)
        assert rig.wait(lambda: any("STOPPED" in ln for ln in rig.status_lines()), 5), \
            (rig.status_lines(), rig.stderr())
        assert rig.alive(), rig.stderr()
        rc = rig.end()
    assert rc == 130, rig.stderr()  # ended by SIGTERM, as Ctrl-C: not by a crash
    assert "Traceback" not in rig.stderr(), rig.stderr()
    for i in range(6):  # nothing out of range was ever signed
        for _t, values, m in rig.measurements(i):
            assert all(math.isfinite(v) and abs(v) < 100 for v in values[:8]), (i, values)
            assert math.isfinite(m.t)
    lines = " ".join(rig.status_lines())
    assert "robots[0].body 'robot0': position (1e+38, -0.2, 0.05) m is not finite or is outside the room " \
           "(room_m = 25): taken as lost tracking" in lines, lines
    assert "robots[1].body 'robot1': position (" in lines and "robots[3].body 'robot3': position (nan" in lines
    assert "load.body 'load': quaternion (0, 0, 1e+38, 1e+38) is not a unit quaternion" in lines, lines


def test_defect5_one_frame_numbered_ahead_does_not_stop_the_pack(tmp_path):
    """A frame numbered 500 ahead (spoofed, time stamp and all), or 512 ahead (one flipped bit),
    made every genuine frame after it 'out of order': the pack stopped until the relay restarted."""
    with RelayRig(tmp_path) as rig:
        for change in ("spoofed", "flipped bit"):
            f = rig.frame()
            if change == "spoofed":
                f.frame_number += 500
                f.timestamp += 1000.0
            else:
                f.frame_number ^= 1 << 9
            t0 = time.monotonic()
            rig.spoof_data(nn.encode_frame(f, rig.version))
            assert rig.wait(lambda: min(rig.counts(since=t0 + 0.5)) >= 40, 8), (change, rig.counts(t0))
            rate = min(rig.counts(since=t0)) / (time.monotonic() - t0)
            assert rate >= 40, (change, rate)  # rate_hz = 50: it never stopped
        assert not any("STOPPED" in ln for ln in rig.status_lines()), rig.status_lines()
        assert rig.wait(lambda: any("frame numbers" in ln for ln in rig.status_lines()), 3), rig.status_lines()


def test_defect6_natnet_from_others_or_unasked_is_refused(tmp_path):
    """A spoofed MODELDEF swapped robot0 and robot1 (each robot was sent the other's
    measurement); a spoofed SERVERINFO claiming NatNet 2.5 made every frame unparseable."""
    with RelayRig(tmp_path) as rig:
        assert rig.wait(lambda: min(rig.counts()) >= 10, 10)
        base = [rig.measurements(i)[-1][1] for i in range(6)]
        assert len(set(base)) == 6  # every robot has a measurement of its own
        defs = rig.fake.model_defs()
        names = {d.id: d.name for d in defs.descriptions}
        swap = {"robot0": "robot1", "robot1": "robot0"}
        swapped = nn.ModelDefs([nn.RigidBodyDescription(name=swap.get(d.name, d.name), id=d.id, parent_id=-1,
                                                        offset=(0.0, 0.0, 0.0), markers=[])
                                for d in defs.descriptions])
        assert set(names.values()) >= {"robot0", "robot1"}
        old = nn.ServerInfo("Motive", (1, 9, 0, 0), (2, 5, 0, 0))
        frame = rig.frame()
        for rb in frame.rigid_bodies:
            if names[rb.id] == "robot2":
                rb.position = (rb.position[0] + 0.3, rb.position[1], rb.position[2])
        frame.frame_number += 2
        attacks = [("foreign MODELDEF", rig.foreign, nn.encode_modeldef(swapped, rig.version)),
                   ("unasked MODELDEF from the server", rig.spoof_command, nn.encode_modeldef(swapped, rig.version)),
                   ("foreign SERVERINFO 2.5", rig.foreign, nn.encode_serverinfo(old)),
                   ("unasked SERVERINFO 2.5 from the server", rig.spoof_command, nn.encode_serverinfo(old)),
                   ("foreign frame", rig.foreign, nn.encode_frame(frame, rig.version))]
        for what, send, data in attacks:
            t0 = time.monotonic()
            for _ in range(3):
                send(data)
            assert rig.wait(lambda: min(rig.counts(since=t0 + 0.3)) >= 5, 5), (what, rig.counts(since=t0))
            for i in range(6):
                got = {values for _t, values, _m in rig.measurements(i, since=t0)}
                assert got == {base[i]}, (what, i, "robot %d was sent another measurement" % i)
        assert rig.wait(lambda: any("refused" in ln and "not server" in ln for ln in rig.status_lines()), 3)
        lines = " ".join(rig.status_lines())
        assert "unsolicited modeldef" in lines and "unsolicited serverinfo" in lines, lines
        assert rig.alive()


def expensive_datagram(version):
    """65 KB: a frame of 13,000 empty marker sets (each a NUL name and a zero count)."""
    n = 13000
    payload = struct.pack("<ii", 1, n) + (b"\0" + struct.pack("<i", 0)) * n
    return struct.pack("<HH", nn.NAT_FRAMEOFDATA, len(payload)) + payload


def test_defect7_expensive_datagrams_do_not_stall_the_relay(tmp_path):
    """20 such datagrams a second, from the server's own address, cut measurements from 50/s
    to 18/s with gaps of 1.6 s."""
    with RelayRig(tmp_path) as rig:
        assert rig.wait(lambda: min(rig.counts()) >= 10, 10)
        junk = expensive_datagram(rig.version)
        to = rig.client_address()
        t0 = time.monotonic()
        for k in range(60):  # 3 s at 20 a second
            rig.spoof_data(junk, to)
            due = t0 + (k + 1) / 20.0
            time.sleep(max(0.0, due - time.monotonic()))
        t1 = time.monotonic()
        rates = [rate_and_gap([t for t, _v, _m in rig.measurements(i)], t0 + 0.1, t1) for i in range(6)]
        print("measurements/s under 20 expensive datagrams/s, per robot: %s; longest gap %.0f ms"
              % (" ".join("%.1f" % r for r, _g in rates), 1000 * max(g for _r, g in rates)))
        assert min(r for r, _g in rates) >= 40, rates  # rate_hz = 50
        assert max(g for _r, g in rates) < 0.25, rates
        assert rig.alive()


def bad_tag_telemetry():
    """A robot's telemetry packet signed with another key."""
    tx = wire.Sender(bytes(range(100, 132)), 0)
    values = {f: 0 for f in wire.TELEMETRY_FIELDS}
    values.update(wheels=(0.0, 0.0, 0.0), fw=(0, 2, 0))
    return bytes(tx.telemetry(wire.HOST, *[values[f] for f in wire.TELEMETRY_FIELDS]))


FLOOD = """
import socket, sys, time
data, port, seconds = bytes.fromhex(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
n, end = 0, time.monotonic() + seconds
while time.monotonic() < end:
    for _ in range(200):
        try:
            s.sendto(data, ("127.0.0.1", port))
            n += 1
        except OSError:
            pass
print(n)
"""


def test_defect8_a_telemetry_flood_does_not_starve_the_measurements(tmp_path):
    """Bad-tag telemetry at the full rate cut measurements to 3.7/s: the telemetry drain was an
    unbounded `while True`, and a flood faster than the relay decodes never let it end. Two
    flooding processes here: whether they outrun the relay's decoding depends on the machine
    (measured on the old code: 24.5/s once, 49.9/s another time); the next test is the
    deterministic one."""
    with RelayRig(tmp_path) as rig:
        assert rig.wait(lambda: min(rig.counts()) >= 10, 10)
        data = bad_tag_telemetry().hex()
        t0 = time.monotonic()
        floods = [subprocess.Popen([sys.executable, "-c", FLOOD, data, str(rig.telemetry_port), "3"],
                                   stdout=subprocess.PIPE, text=True) for _ in range(2)]
        try:
            sent = sum(int(p.communicate(timeout=20)[0]) for p in floods)
        finally:
            for p in floods:
                if p.poll() is None:
                    p.kill()
                    p.wait(5)
        t1 = time.monotonic()
        rates = [rate_and_gap([t for t, _v, _m in rig.measurements(i)], t0 + 0.3, t1) for i in range(6)]
        print("measurements/s under %.0f bad-tag telemetry datagrams/s, per robot: %s; longest gap %.0f ms"
              % (sent / (t1 - t0), " ".join("%.1f" % r for r, _g in rates), 1000 * max(g for _r, g in rates)))
        assert min(r for r, _g in rates) >= 40, rates
        assert rig.alive()


def test_defect8_one_telemetry_drain_reads_at_most_64_datagrams(tmp_path):
    """The same, deterministic: 300 bad-tag telemetry datagrams waiting on the relay's real UDP
    socket; one drain() (one turn of the relay's loop) read them all, whatever came in meanwhile."""
    from host.relay import packconfig
    from host.relay import relay as rl
    robots = "".join('[[robots]]\nid = %d\nbody = "robot%d"\naddress = "127.0.0.1"\n' % (i, i) for i in range(6))
    (tmp_path / "pack.toml").write_text('[load]\nbody = "load"\n' + robots)
    cfg = packconfig.load(tmp_path / "pack.toml")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        r = rl.Relay(cfg, bytes(range(7, 39)), sock=sock)
        data = bad_tag_telemetry()
        for _ in range(300):
            tx.sendto(data, sock.getsockname())
        t = time.perf_counter()
        r.drain()
        took = time.perf_counter() - t
        left = 0
        for _ in range(1000):
            try:
                sock.recv(512)
                left += 1
            except BlockingIOError:
                break
        print("one drain with 300 bad-tag datagrams waiting: read %d in %.2f ms, %d left waiting"
              % (300 - left, 1000 * took, left))
        assert 300 - 64 <= left < 300, left  # it read them all
    finally:
        sock.close()
        tx.close()


def test_stall_is_a_warning(tmp_path):
    """No measurement for more than 2 control periods while frames arrive: a warning on the
    status line (the relay's process is stopped for 0.3 s here, as an overloaded computer would)."""
    with RelayRig(tmp_path, pack_extra="frame_timeout_ms = 2000") as rig:
        assert rig.wait(lambda: min(rig.counts()) >= 10, 10)
        assert rig.wait(lambda: len(rig.status_lines()) >= 1, 5)
        t0 = time.monotonic()
        os.kill(rig.proc.pid, signal.SIGSTOP)
        try:  # at least 0.3 s, and until Motive has sent 30 more frames meanwhile (on a loaded
            # machine its thread, in this process, may be slow to: they must come all the same)
            end, sent = time.monotonic() + 0.3, rig.fake.counters["frames_sent"] + 30
            assert rig.wait(lambda: time.monotonic() >= end and rig.fake.counters["frames_sent"] >= sent, 10)
        finally:
            os.kill(rig.proc.pid, signal.SIGCONT)
        assert rig.wait(lambda: any("relay stalled" in ln for ln in rig.status_lines(since=t0)), 5), \
            rig.status_lines(since=t0)
        line = next(ln for ln in rig.status_lines(since=t0) if "relay stalled" in ln)
        assert "while mocap frames arrived (more than 2 control periods, 40 ms" in line, line


def test_recording_is_owner_only_from_its_creation(tmp_path):
    """`pack relay --record` wrote the MCAP (every signed datagram, whole) at mode 0644."""
    old_umask = os.umask(0o022)  # a usual user's
    try:
        rec = tmp_path / "s.mcap"
        first = []

        def watch():  # the file's mode the moment it exists
            end = time.monotonic() + 20
            while not first and time.monotonic() < end:
                try:
                    first.append(stat.S_IMODE(os.stat(rec).st_mode))
                except FileNotFoundError:
                    time.sleep(0.0005)

        th = threading.Thread(target=watch, daemon=True)
        th.start()
        with RelayRig(tmp_path, record=rec, duration_s=20) as rig:
            th.join(20)
            assert rig.end() == 130
        assert first == [0o600], first
        assert stat.S_IMODE(os.stat(rec).st_mode) == 0o600
        # a file already there, readable by others: made owner-only before a byte goes in
        old = tmp_path / "old.mcap"
        old.write_bytes(b"x" * 100)
        os.chmod(old, 0o644)
        from host.relay.recording import Recorder
        r = Recorder(old)
        assert stat.S_IMODE(os.stat(old).st_mode) == 0o600 and os.path.getsize(old) <= 100
        r.close()
        assert stat.S_IMODE(os.stat(old).st_mode) == 0o600
    finally:
        os.umask(old_umask)


@pytest.mark.parametrize("field, value, message", [
    ("room_m", "0", "pack.room_m: 0 is outside [1, 10000]"),
    ("max_speed_m_s", '"fast"', "pack.max_speed_m_s: expected a number, got 'fast'"),
])
def test_the_bounds_are_pack_config_fields_checked_as_every_field(tmp_path, field, value, message):
    from host.relay import packconfig
    robots = "".join('[[robots]]\nid = %d\nbody = "robot%d"\naddress = "127.0.0.1"\n' % (i, i) for i in range(6))
    good = tmp_path / "good.toml"
    good.write_text('[pack]\nroom_m = 12.5\nmax_speed_m_s = 2\n[load]\nbody = "load"\n' + robots)
    cfg = packconfig.load(good)
    assert (cfg.room_m, cfg.max_speed_m_s) == (12.5, 2.0)
    assert (packconfig.PackConfig().room_m, packconfig.PackConfig().max_speed_m_s) == (25.0, 5.0)
    bad = tmp_path / "bad.toml"
    bad.write_text('[pack]\n%s = %s\n[load]\nbody = "load"\n%s' % (field, value, robots))
    with pytest.raises(packconfig.PackConfigError) as e:
        packconfig.load(bad)
    assert str(e.value) == "%s: %s" % (bad, message)
    opt = tmp_path / "opt.toml"
    opt.write_text('[mocap]\nmax_drain_s = 0\n[load]\nbody = "load"\n' + robots)
    with pytest.raises(packconfig.PackConfigError,
                       match=r"opt.toml: mocap.max_drain_s: must be a number in 0.0001..1, got 0$"):
        packconfig.load(opt)


def test_defect3_a_body_that_jumps_is_lost_for_that_frame_and_taken_where_it_stays(tmp_path):
    """A jump no body makes (2 m in one 8 ms frame, inside the room) is lost tracking for that
    body: its robot gets a stop and nothing built on the jumped pose. Back where it was, it goes
    on; staying at the new place for 3 frames, it is taken there (a body really moved)."""
    from host.relay import relay as rl
    from test_relay import Capture, make_cfg, snapshot, start
    cfg = make_cfg(tmp_path)  # rate_hz = 1000: every frame is sent
    ax, ay, hd, nodes = start()
    clock = [100.0]
    r = rl.Relay(cfg, bytes(range(1, 33)), sock=Capture(), now=lambda: clock[0])
    robot0 = next(link for link in r.links if link.id == 0)

    def frame(x0):
        clock[0] += 0.008
        xs = list(ax)
        xs[0] = x0
        r.on_snapshot(snapshot(xs, ay, hd, nodes, t=clock[0]))
        return robot0.stopped_for

    for k in range(50):  # 1 m/s for 0.4 s: a motion, never a jump
        assert frame(ax[0] + 0.008 * k) is None
    x = ax[0] + 0.008 * 49
    sent = robot0.sent
    why = frame(x + 2.0)
    assert why is not None and "lost tracking" in why, "robot 0 was not stopped for a 2 m jump"
    assert robot0.sent == sent  # nothing sent on the jumped pose
    assert any("robots[0].body 'robot0': moved 2 m in 0.008 s (more than max_speed_m_s = 5 allows): "
               "taken as lost tracking" in w for w in r.warnings), r.warnings
    assert frame(x) is None and robot0.sent == sent + 1  # back where it was: on it goes
    assert frame(x + 2.0) is not None and frame(x + 2.0) is not None
    assert frame(x + 2.0) is None  # the third frame there: taken there
    assert r.pack_stop is None
