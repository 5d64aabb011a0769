"""NatNet client and fake Motive on loopback; plus clients nobody on this team wrote.

- host.natnet.client against host.standin.fake_motive for NatNet 3.0, 3.1, 4.0,
  4.1 and 4.2, multicast (239.255.42.99 on lo) and unicast: connect, model
  definitions, poses, latency fields, newest-frame bookkeeping, keep-alives,
  junk sent to the client's and the server's sockets.
- host.relay.mocap sources (natnet, motioncapture) and the axis conversion.
- the PyPI ``natnet`` client (TimSchneider42/python-natnet-client) and the PyPI
  ``motioncapture`` module (libmotioncapture) against the fake Motive: they
  must read the poses the fake serves.

Loopback only; every server thread and subprocess is bounded in time.
"""

import json
import math
import random
import socket
import struct
import subprocess
import sys
import textwrap
import time

import needs
import pytest
import waiting

from host.relay import mocap
from host import natnet as nn
from host.natnet.client import NatNetClient, NatNetClientError
from host.standin.fake_motive import FakeMotive, demo_bodies, main as fake_main

GROUP = "239.255.42.99"
LO = "127.0.0.1"
VERSIONS = [(3, 0), (3, 1), (4, 0), (4, 1), (4, 2)]
RATE = 200.0
FIRST = 1  # the fake's first frame number


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def bodies(t):
    """Two bodies whose poses tell their frame: k = round((robot1.x - 0.5) / 0.001)."""
    k = round(t * RATE)
    a = 0.01 * k
    return [
        (1, "robot1", (0.5 + 0.001 * k, 0.11, -0.25), (0.0, math.sin(a / 2), 0.0, math.cos(a / 2))),
        (7, "load", (-0.3, 0.44, 0.2 + 0.002 * k), (0.0871557, 0.0, 0.0, 0.9961947), True, 0.0005),
    ]


def expected(k):
    """{id: (name, position, quaternion)} of frame index k, as float32 values."""
    return {b[0]: (b[1], tuple(map(f32, b[2])), tuple(map(f32, b[3]))) for b in bodies(k / RATE)}


def frame_index_from_x(x):
    return round((x - 0.5) / 0.001)


def close(a, b, tol=1e-6):
    return len(a) == len(b) and all(abs(x - y) <= tol for x, y in zip(a, b))


def queued(client):
    """Datagrams waiting at a NatNet client's sockets, none taken (tests/waiting.py)."""
    return sum(waiting.queued(s) for s in client.sockets)


def drain(client, most=200):
    """Poll until nothing waits at the client's sockets (each poll reads within its budget)."""
    for _ in range(most):
        if not queued(client):
            return
        client.poll(0.0)
    raise AssertionError("the client did not read what waits at its sockets")


def _loopback_multicast_ok() -> bool:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        rx.bind((GROUP, 0))
        rx.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                      socket.inet_aton(GROUP) + socket.inet_aton(LO))
        tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(LO))
        tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        tx.sendto(b"probe", (GROUP, rx.getsockname()[1]))
        rx.settimeout(0.5)
        return rx.recv(16) == b"probe"
    except OSError:
        return False
    finally:
        rx.close()
        tx.close()


MULTICAST_OK = _loopback_multicast_ok()
MODES = [pytest.param(True, id="multicast", marks=pytest.mark.skipif(
             not MULTICAST_OK, reason="multicast on the loopback interface does not work here")),
         pytest.param(False, id="unicast")]


def vid(v):
    return "natnet%d.%d" % v


@pytest.fixture
def serve():
    """serve(version, multicast, **kw) -> a started FakeMotive on loopback ephemeral ports."""
    started = []

    def make(version=(4, 1), multicast=True, duration_s=10.0, **kw):
        kw.setdefault("rate_hz", RATE)
        fake = FakeMotive(kw.pop("bodies_fn", bodies), version=version, command_port=0,
                          data_port=0, multicast=multicast, interface=LO, **kw)
        started.append(fake)
        return fake.start(duration_s)

    yield make
    for fake in started:
        fake.stop()


@pytest.fixture
def client_for():
    made = []

    def make(fake, **kw):
        kw.setdefault("keepalive_interval_s", 0.2)
        c = NatNetClient(LO, command_port=fake.command_port, local_ip=LO, **kw)
        made.append(c)
        return c

    yield make
    for c in made:
        c.close()


def collect(client, n, timeout_s=2.0):
    """Up to n frames from client.poll, within timeout_s."""
    frames = []
    end = time.monotonic() + timeout_s
    while len(frames) < n and time.monotonic() < end:
        f = client.poll(0.1)
        if f is not None:
            frames.append(f)
    return frames


def check_frame(frame, fake):
    k = frame.frame_number - FIRST
    want = expected(k)
    assert {rb.id for rb in frame.rigid_bodies} == set(want)
    for rb in frame.rigid_bodies:
        _name, pos, quat = want[rb.id]
        assert rb.position == pos and rb.orientation == quat, (k, rb)
        assert rb.tracking_valid is True
    assert frame.rigid_body(7).mean_error == f32(0.0005)
    assert frame.timestamp == pytest.approx(frame.frame_number / fake.rate_hz)
    mid, rec, tx = (frame.camera_mid_exposure_timestamp, frame.camera_data_received_timestamp,
                    frame.transmit_timestamp)
    freq = fake.clock_frequency
    assert mid < rec <= tx
    assert (rec - mid) / freq == pytest.approx(fake.camera_latency_s, abs=2e-6)
    if fake.stream:  # send_frame(k) frames are sent whenever the test likes
        assert 0 <= (tx - rec) / freq < 0.5


# --- our client against our fake ------------------------------------------------------------
@pytest.mark.parametrize("multicast", MODES)
@pytest.mark.parametrize("version", VERSIONS, ids=vid)
def test_connect_modeldefs_and_poses(serve, client_for, version, multicast):
    fake = serve(version, multicast)
    c = client_for(fake)
    info = c.connect(timeout_s=2.0)
    assert c.version == version and info.version == version
    assert info.app_name == "Motive"
    assert info.high_res_clock_frequency == fake.clock_frequency
    assert info.is_multicast is multicast and c.multicast is multicast
    if multicast:
        assert (info.multicast_address, info.data_port) == (GROUP, fake.data_port)
        assert c.sockets[1].getsockname() == (GROUP, fake.data_port)
    defs = c.request_model_defs(timeout_s=1.0)
    assert c.names == {1: "robot1", 7: "load"} == defs.rigid_body_names()
    frames = collect(c, 5)
    assert len(frames) == 5
    numbers = [f.frame_number for f in frames]
    assert numbers == sorted(set(numbers))
    for f in frames:
        check_frame(f, fake)
    st = c.stats()
    assert st["malformed_total"] == 0 and st["out_of_order"] == 0, repr(st)
    assert st["returned"] == 5
    assert st["frames"] >= 5
    if not multicast:
        assert (LO, c.sockets[0].getsockname()[1]) in fake.clients
        assert fake.stats()["keepalives"] >= 1


@pytest.mark.parametrize("multicast", MODES)
def test_newest_frame_wins_and_frame_bookkeeping(serve, client_for, multicast):
    fake = serve((4, 1), multicast, stream=False)
    c = client_for(fake, reset_frames=1000)
    c.connect()
    c.request_model_defs()
    assert c.poll(0.05) is None  # nothing streamed yet

    def burst(ks):
        for k in ks:
            fake.send_frame(k)
        waiting.wait_until(lambda: queued(c) >= len(ks), 5.0, "the burst to reach the client")

    burst(range(10))
    f = c.poll(0.5)
    assert f.frame_number == FIRST + 9
    check_frame(f, fake)
    st = c.stats()
    assert (st["frames"], st["returned"], st["superseded"], st["gaps"]) == (10, 1, 9, 0)
    assert c.poll(0.05) is None

    burst([3])  # older than the newest: dropped
    assert c.poll(0.1) is None
    assert c.stats()["out_of_order"] == 1

    burst([15, 16])  # frames 10..14 never came
    assert c.poll(0.5).frame_number == FIRST + 16
    st = c.stats()
    assert (st["gaps"], st["missing_frames"], st["superseded"]) == (1, 5, 10)

    burst([2000, 0])  # a jump back by more than reset_frames: a restarted server
    assert c.poll(0.5).frame_number == FIRST
    st = c.stats()
    assert st["resets"] == 1 and st["gaps"] == 2
    assert st["frames"] == st["returned"] + st["superseded"] + st["out_of_order"]
    assert st["malformed_total"] == 0


def _junk(version):
    """(bytes, reason the client must count) pairs, plus seeded random mutations of a frame.

    The junk frames carry frame number 0 and the mutations spare it, so a mutant that
    still parses is an old frame (out of order), not one that would hide the stream.
    """
    good = nn.encode_frame(nn.Frame(frame_number=0, rigid_bodies=[
        nn.RigidBody(1, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))]), version)
    other = (4, 1) if version < (4, 1) else (3, 0)
    cases = [
        (b"", "short"),
        (b"\x07", "short"),
        (b"\x07\x00\xff", "short"),
        (struct.pack("<HH", 99, 0), "unknown_message"),
        (struct.pack("<HH", 7, 500) + b"\0" * 20, "truncated"),
        (good[:-6], "truncated"),
        (struct.pack("<HH", 7, len(good) - 10) + good[4:-6], "malformed"),
        (struct.pack("<HH", 7, len(good)) + good[4:] + b"\0" * 4, "malformed"),  # trailing bytes
        (nn.encode_frame(nn.Frame(frame_number=0, rigid_bodies=[
            nn.RigidBody(1, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))]), other), "malformed"),
        (struct.pack("<HHii", 7, 8, 1, 0x7FFFFFFF), "malformed"),  # absurd marker-set count
    ]
    rng = random.Random(1234)
    fuzz = []
    for _ in range(200):
        b = bytearray(good)
        for _ in range(rng.randint(1, 6)):
            b[rng.randrange(8, len(b))] = rng.randrange(256)
        if rng.random() < 0.5:
            b = b[:rng.randrange(0, len(b))]
        fuzz.append(bytes(b))
    return cases, fuzz


@pytest.mark.parametrize("multicast", MODES)
@pytest.mark.parametrize("version", [(3, 0), (4, 1)], ids=vid)
def test_junk_is_counted_not_raised(serve, client_for, version, multicast):
    fake = serve(version, multicast)
    c = client_for(fake)
    c.connect()
    c.request_model_defs()
    assert collect(c, 2)
    cases, fuzz = _junk(version)
    # from the server's own address and data port (a buggy server, or a spoofer): parsed and
    # counted by reason; from any other port: refused unparsed (test_natnet_hardening.py)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the fake's data socket
    tx.bind((LO, fake.data_port))
    tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(LO))
    tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
    targets = [(LO, c.sockets[0].getsockname()[1])]
    if multicast:
        targets.append((GROUP, fake.data_port))
    try:
        before = c.stats()["malformed"]
        for target in targets:
            for data, _reason in cases:
                tx.sendto(data, target)
            waiting.wait_until(lambda: queued(c) >= len(cases), 5.0, "the junk to reach the client")
            drain(c)
        after = c.stats()["malformed"]
        for reason in {r for _, r in cases}:
            n = sum(1 for _, r in cases if r == reason) * len(targets)
            assert after.get(reason, 0) - before.get(reason, 0) == n, (reason, after)
        # a server message on the data socket is counted too
        if multicast:
            tx.sendto(nn.encode_serverinfo(fake.server_info()), (GROUP, fake.data_port))
            waiting.wait_until(lambda: queued(c) >= 1, 5.0, "the server info to reach the client")
            drain(c)
            assert c.stats()["malformed"].get("unexpected") == 1
        for i, data in enumerate(fuzz):
            tx.sendto(data, targets[i % len(targets)])
            if i % 50 == 49:
                c.poll(0.0)
    finally:
        tx.close()
    # still working, still the right poses
    frames = collect(c, 3)
    assert len(frames) == 3
    check_frame(frames[-1], fake)
    st = c.stats()
    assert st["malformed_total"] > len(cases)
    assert st["socket_errors"] == 0


@pytest.mark.parametrize("version", [(3, 0), (4, 2)], ids=vid)
def test_fake_survives_junk_and_answers_the_command_channel(serve, version):
    fake = serve(version, False, stream=False)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((LO, 0))
    s.settimeout(1.0)
    try:
        for data in (b"", b"\x04", struct.pack("<HH", 77, 0), struct.pack("<HH", 12, 3) + b"abc",
                     struct.pack("<HH", 7, 4) + b"\0\0\0\0"):
            s.sendto(data, fake.command_address)

        def ask(msg):
            s.sendto(nn.encode_packet(msg), fake.command_address)
            return nn.parse_packet(s.recv(65536), version)

        info = ask(nn.ConnectRequest("NatNetLib", (4, 2, 0, 0), (4, 2, 0, 0)))
        assert isinstance(info, nn.ServerInfo) and info.version == version
        t_req = 123456789
        echo = ask(nn.EchoRequest(t_req))
        assert isinstance(echo, nn.EchoResponse) and echo.request_timestamp == t_req
        assert abs(echo.server_timestamp - fake.ticks()) < fake.clock_frequency  # within 1 s
        assert ask(nn.Request("FrameRate")).as_float == RATE
        assert ask(nn.Request("AnalogSamplesPerMocapFrame")).as_int == 0
        assert isinstance(ask(nn.Request("TestRequest")), nn.UnrecognizedRequest)
        defs = ask(nn.RequestModelDef())
        assert defs.rigid_body_names() == {1: "robot1", 7: "load"}
        fake.send_frame(3)  # unicast to us: the connect subscribed us
        assert nn.parse_packet(s.recv(65536), version).frame_number == FIRST + 3
        again = ask(nn.RequestFrameOfData())  # the latest frame, once more
        assert isinstance(again, nn.Frame) and again.frame_number == FIRST + 3
        # a bare header (libmotioncapture) and "Ping" (PyPI natnet) connect too
        for raw in (struct.pack("<HH", 0, 0), struct.pack("<HH", 0, 5) + b"Ping\0"):
            s.sendto(raw, fake.command_address)
            assert isinstance(nn.parse_packet(s.recv(65536), version), nn.ServerInfo)
        assert fake.stats()["bad_commands"] == 5  # all five junk datagrams
    finally:
        s.close()


def test_unicast_subscriber_times_out_without_keepalives(serve):
    fake = serve((4, 1), False, client_timeout_s=0.15)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((LO, 0))
    s.settimeout(0.5)
    try:
        t0 = time.monotonic()
        s.sendto(nn.encode_keepalive(), fake.command_address)
        assert nn.peek_message_id(s.recv(65536)) == nn.NAT_FRAMEOFDATA
        waiting.wait_until(lambda: fake.clients == [], 5.0, "the fake to drop the silent subscriber")
        assert time.monotonic() - t0 >= 0.15  # not before its 0.15 s without a keepalive were up
        while True:  # drain what was sent before the timeout
            s.settimeout(0.05)
            try:
                s.recv(65536)
            except socket.timeout:
                break
    finally:
        s.close()


def test_client_keepalives_and_timeouts(serve, client_for):
    fake = serve((4, 0), False)
    c = client_for(fake, keepalive_interval_s=0.05)
    c.connect()
    end = time.monotonic() + 0.4
    while time.monotonic() < end:
        c.poll(0.02)
    assert c.stats()["keepalives_sent"] >= 5
    assert fake.stats()["keepalives"] >= 5
    # nobody home: a clear error within the timeout
    dead = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dead.bind((LO, 0))
    try:
        silent = NatNetClient(LO, command_port=dead.getsockname()[1], local_ip=LO)
        t0 = time.monotonic()
        with pytest.raises(NatNetClientError, match="no NAT_SERVERINFO"):
            silent.connect(timeout_s=0.3)
        assert time.monotonic() - t0 < 1.0
        silent.close()
    finally:
        dead.close()


def _scripted_server(replies):
    """A one-shot server: on the first datagram, send ``replies`` back to back. Bounded (2 s)."""
    import threading
    srv = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    srv.bind((LO, 0))
    srv.settimeout(2.0)

    def run():
        try:
            _, addr = srv.recvfrom(65536)
            for data in replies:
                srv.sendto(data, addr)
        except OSError:
            pass

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return srv, t


def test_unicast_frame_right_behind_the_server_info_is_kept():
    info = nn.ServerInfo("Motive", (3, 1, 0, 0), (4, 1, 0, 0), 10_000_000, 1511, False, "0.0.0.0")
    frame = nn.Frame(frame_number=42, rigid_bodies=[nn.RigidBody(1, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))])
    srv, t = _scripted_server([nn.encode_serverinfo(info), nn.encode_frame(frame, (4, 1))])
    c = NatNetClient(LO, command_port=srv.getsockname()[1], local_ip=LO)
    try:  # the server's socket is bound: the request waits there until its thread reads it
        assert c.connect(timeout_s=2.0).version == (4, 1) and c.unicast
        got = c.poll(0.5)
        assert got is not None and got.frame_number == 42
        assert c.stats()["malformed_total"] == 0
    finally:
        c.close()
        t.join(3)
        srv.close()


def test_server_speaking_an_unknown_version_is_a_clear_error():
    info = nn.ServerInfo("Motive", (9, 0, 0, 0), (9, 0, 0, 0), 10_000_000, 1511, True, GROUP)
    srv, t = _scripted_server([nn.encode_serverinfo(info)])
    c = NatNetClient(LO, command_port=srv.getsockname()[1], local_ip=LO)
    try:
        with pytest.raises(NatNetClientError, match="speaks NatNet 9.0.0.0, which this client cannot parse"):
            c.connect(timeout_s=2.0)
    finally:
        c.close()
        t.join(3)
        srv.close()


# --- host.relay.mocap ------------------------------------------------------------------------------
def test_axis_conversion_is_a_proper_rotation():
    pos, quat = mocap.to_pack_frame((1.0, 2.0, 3.0), (0.1, 0.2, 0.3, 0.9), "y")
    assert pos == (1.0, -3.0, 2.0) and quat == (0.1, -0.3, 0.2, 0.9)
    assert mocap.to_pack_frame((1.0, 2.0, 3.0), (0.1, 0.2, 0.3, 0.9), "z") == \
        ((1.0, 2.0, 3.0), (0.1, 0.2, 0.3, 0.9))

    def rotate(q, v):  # q * v * q^-1
        x, y, z, w = q
        vx, vy, vz = v
        tx, ty, tz = 2 * (y * vz - z * vy), 2 * (z * vx - x * vz), 2 * (x * vy - y * vx)
        return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz,
                vz + w * tz + x * ty - y * tx)

    # Motive's up (y) is the pack's up (z); yaw about Motive's y is yaw about the pack's z
    assert mocap.to_pack_frame((0.0, 1.0, 0.0), (0, 0, 0, 1), "y")[0] == (0.0, 0.0, 1.0)
    a = 0.7
    yaw_y = (0.0, math.sin(a / 2), 0.0, math.cos(a / 2))
    _, q = mocap.to_pack_frame((0, 0, 0), yaw_y, "y")
    assert close(q, (0.0, 0.0, math.sin(a / 2), math.cos(a / 2)))
    # rotating then converting == converting then rotating, for any quaternion
    rng = random.Random(7)
    for _ in range(50):
        q = [rng.uniform(-1, 1) for _ in range(4)]
        n = math.sqrt(sum(x * x for x in q))
        q = tuple(x / n for x in q)
        v = tuple(rng.uniform(-2, 2) for _ in range(3))
        p1, _ = mocap.to_pack_frame(rotate(q, v), (0, 0, 0, 1), "y")
        pv, pq = mocap.to_pack_frame(v, q, "y")
        assert close(p1, rotate(pq, pv), 1e-9)
    with pytest.raises(mocap.MocapError):
        mocap.make_source("natnet", up_axis="x")


@pytest.mark.parametrize("multicast", MODES)
def test_natnet_source_snapshots(serve, multicast):
    fake = serve((4, 2), multicast)
    src = mocap.make_source("natnet", server_ip=LO, command_port=fake.command_port, local_ip=LO,
                            up_axis="y")
    with src:
        snap = None
        for _ in range(20):
            snap = src.poll(0.1)
            if snap is not None:
                break
        assert isinstance(snap, mocap.Snapshot)
        assert set(snap.bodies) == {"robot1", "load"}
        k = snap.frame_number - FIRST
        for body_id, (name, pos, quat) in expected(k).items():
            rb = snap.bodies[name]
            assert rb.id == body_id and rb.tracking_valid is True
            assert rb.position == (pos[0], -pos[2], pos[1])
            assert rb.quaternion == (quat[0], -quat[2], quat[1], quat[3])
        assert snap.bodies["load"].mean_error == f32(0.0005)
        assert snap.time_s == pytest.approx(snap.frame_number / RATE)
        assert snap.latency["camera_s"] == pytest.approx(fake.camera_latency_s, abs=2e-6)
        assert 0 <= snap.latency["software_s"] < 0.5
        assert snap.latency["system_s"] == pytest.approx(
            snap.latency["camera_s"] + snap.latency["software_s"])
        assert abs(snap.received_s - time.monotonic()) < 1.0
        assert src.stats()["snapshots"] == 1


def test_natnet_source_follows_new_bodies(serve):
    def growing(t):
        out = bodies(t)
        if round(t * RATE) >= 5:
            out.append((9, "robot9", (0.0, 0.11, 0.0), (0.0, 0.0, 0.0, 1.0)))
        return out

    fake = serve((4, 1), True if MULTICAST_OK else False, stream=False, bodies_fn=growing)
    src = mocap.NatNetSource(LO, command_port=fake.command_port, local_ip=LO,
                             multicast=None)
    with src:
        fake.send_frame(0)
        snap = src.poll(0.5)
        assert set(snap.bodies) == {"robot1", "load"}
        fake.send_frame(5)  # a new body: "tracked models changed"; the names are re-fetched
        snap = src.poll(0.5)
        assert set(snap.bodies) == {"robot1", "load", "id9"}
        # the names asked for again: the fake's answer waits at the client before frame 6 is sent
        waiting.wait_until(lambda: queued(src.client) >= 1, 5.0, "the model definitions to arrive")
        fake.send_frame(6)
        snap = src.poll(0.5)
        assert set(snap.bodies) == {"robot1", "load", "robot9"}
        assert src.stats()["unnamed_bodies"] == 1


def test_source_registry_and_missing_package(monkeypatch):
    with pytest.raises(mocap.MocapError, match="unknown mocap source 'vicon-direct'"):
        mocap.make_source("vicon-direct")
    monkeypatch.setitem(sys.modules, "motioncapture", None)  # import fails
    src = mocap.make_source("motioncapture", hostname=LO)
    with pytest.raises(mocap.MocapError, match="'motioncapture' package is not installed"):
        src.open()
    with pytest.raises(mocap.MocapError, match="up_axis"):
        mocap.make_source("motioncapture", system="vicon")


def test_fake_motive_main_runs_and_stops(capsys):
    assert fake_main(["--natnet", "3.1", "--unicast", "--command-port", "0", "--data-port", "0",
                      "--duration-s", "0.2", "--rate-hz", "50"]) == 0
    out = capsys.readouterr().out
    assert "NatNet 3.1" in out and "frames sent" in out
    bodies3 = demo_bodies(1.0)
    assert [b[1] for b in bodies3] == ["robot1", "robot2", "robot3"]
    assert all(abs(b[2][1] - 0.11) < 1e-12 for b in bodies3)  # on Motive's floor (Y up)


# --- clients nobody on this team wrote ----------------------------------------------------------
@pytest.mark.parametrize("multicast", MODES)
@pytest.mark.parametrize("version", VERSIONS, ids=vid)
def test_pypi_natnet_client_reads_the_same_poses(serve, client_for, version, multicast):
    natnet = needs.module("natnet")
    fake = serve(version, multicast)
    theirs = natnet.NatNetClient(server_ip_address=LO, local_ip_address=LO,
                                 command_port=fake.command_port, data_port=fake.data_port,
                                 use_multicast=multicast)
    frames, defs = [], []
    theirs.on_data_frame_received_event.handlers.append(frames.append)
    theirs.on_data_description_received_event.handlers.append(defs.append)
    ours = client_for(fake, multicast=multicast)  # side by side on the same group and port
    try:
        theirs.connect(timeout=2.0)
        assert theirs.server_info.nat_net_protocol_version.components[:2] == version
        theirs.request_modeldef()
        ours.connect()
        ours.request_model_defs()
        mine = []
        end = time.monotonic() + 2.0
        while (len(frames) < 5 or not defs or len(mine) < 5) and time.monotonic() < end:
            theirs.update_sync()
            f = ours.poll(0.01)
            if f is not None:
                mine.append(f)
    finally:
        theirs.shutdown()
    assert defs and {d.id_num: d.name for d in defs[-1].rigid_bodies} == {1: "robot1", 7: "load"}
    assert ours.names == {1: "robot1", 7: "load"}
    assert len(frames) >= 5 and len(mine) >= 5
    by_number = {f.frame_number: f for f in mine}
    for df in frames:
        k = df.prefix.frame_number - FIRST
        want = expected(k)
        assert {rb.id_num for rb in df.rigid_bodies} == set(want)
        for rb in df.rigid_bodies:
            _name, pos, quat = want[rb.id_num]
            assert tuple(rb.pos) == pos and tuple(rb.rot) == quat
            assert rb.tracking_valid is True
        if version < (4, 1):  # natnet 0.3.0 does not read 4.1's precision timestamp
            assert df.suffix.timestamp == pytest.approx(df.prefix.frame_number / RATE)
            assert df.suffix.stamp_camera_mid_exposure < df.suffix.stamp_data_received
        ref = by_number.get(df.prefix.frame_number)
        if ref is not None:  # both read this frame: identical poses
            assert [(rb.id, rb.position, rb.orientation) for rb in ref.rigid_bodies] == \
                [(rb.id_num, tuple(rb.pos), tuple(rb.rot)) for rb in df.rigid_bodies]


_MOTIONCAPTURE_CHILD = textwrap.dedent("""
    import json, sys
    import motioncapture
    port, n = sys.argv[1], int(sys.argv[2])
    mc = motioncapture.connect("optitrack", {"hostname": "127.0.0.1", "interface_ip": "127.0.0.1",
                                             "port_command": port})
    for _ in range(n):
        mc.waitForNextFrame()
        out = {name: [[float(v) for v in rb.position],
                      [rb.rotation.x, rb.rotation.y, rb.rotation.z, rb.rotation.w]]
               for name, rb in mc.rigidBodies.items()}
        print(json.dumps(out), flush=True)
""")

_MOCAP_SOURCE_CHILD = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, sys.argv[3])
    from host.relay import mocap
    src = mocap.make_source("motioncapture", hostname="127.0.0.1", interface_ip="127.0.0.1",
                            port_command=sys.argv[1], up_axis="y")
    src.open()
    got = 0
    for _ in range(200):
        snap = src.poll(0.05)
        if snap is None:
            continue
        print(json.dumps({n: [list(b.position), list(b.quaternion)] for n, b in snap.bodies.items()}),
              flush=True)
        got += 1
        if got == int(sys.argv[2]):
            break
    src.close()
""")


def _run_child(code, args, timeout_s=15.0):
    """Run a Python child (it may block in C forever): its stdout lines, killed by pid if late."""
    def no_core_dump():  # a crashing child (libmotioncapture on 4.2) leaves no core file
        import resource
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))

    proc = subprocess.Popen([sys.executable, "-c", code] + [str(a) for a in args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=no_core_dump if sys.platform != "win32" else None)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail("child timed out after %g s; stderr: %s" % (timeout_s, err[-500:]))
    assert proc.returncode == 0, err[-1000:]
    return [json.loads(line) for line in out.splitlines() if line.startswith("{")]


def _check_named_poses(snap, up_axis):
    k = frame_index_from_x(snap["robot1"][0][0])
    assert set(snap) == {"robot1", "load"}
    for _id, (name, pos, quat) in expected(k).items():
        if up_axis == "y":
            pos, quat = mocap.to_pack_frame(pos, quat, "y")
        got_pos, got_quat = snap[name]
        assert close(got_pos, pos) and close(got_quat, quat), (k, name, snap[name])
    return k


@pytest.mark.skipif(not MULTICAST_OK, reason="libmotioncapture's optitrack backend needs multicast, "
                    "which does not work on this machine's loopback")
@pytest.mark.parametrize("version", VERSIONS[:4] + [pytest.param((4, 2), marks=pytest.mark.xfail(
    reason="libmotioncapture 1.1 segfaults on NatNet 4.2 model definitions (it does not read the "
           "rigid body orientation 4.2 added); it reads them in the 4.1 layout"))], ids=vid)
def test_libmotioncapture_reads_the_same_poses(serve, version):
    needs.module("motioncapture")
    needs.module("numpy", "the install brings it")
    fake = serve(version, True)
    snaps = _run_child(_MOTIONCAPTURE_CHILD, [fake.command_port, 4])
    assert len(snaps) == 4
    ks = [_check_named_poses(s, "z") for s in snaps]  # raw Motive axes
    assert ks == sorted(ks) and ks[-1] > ks[0]
    st = fake.stats()
    assert st["connects"] == 1 and st["modeldef_requests"] == 1


@pytest.mark.skipif(not MULTICAST_OK, reason="libmotioncapture needs multicast on loopback")
def test_motioncapture_source_adapter(serve):
    needs.module("motioncapture")
    import pathlib
    fake = serve((4, 1), True)
    root = pathlib.Path(__file__).resolve().parents[1]
    snaps = _run_child(_MOCAP_SOURCE_CHILD, [fake.command_port, 3, root])
    assert len(snaps) == 3
    for s in snaps:  # pack axes: Motive (x, y, z) -> (x, -z, y); robot1.x is still Motive's x
        _check_named_poses(s, "y")
