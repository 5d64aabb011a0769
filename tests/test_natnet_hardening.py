"""The NatNet side of issue 13, with real Motive bytes (tests/natnet_testdata.py: Motive 2.1,
NatNet 3.0) over loopback UDP to host.natnet.client / host.relay.mocap, where the defects were found:

- defect 7: a 65 KB datagram of 13,000 empty marker sets took 33-112 ms to reject (the parser's
  cost), and the drain had a count budget but no time budget;
- defect 5: one frame numbered ahead made every genuine frame after it "out of order";
- defect 6: frames and replies taken from anyone, unsolicited MODELDEF / SERVERINFO believed;
- defect 9a: every frame flagged "tracked models changed" made a MODELDEF request.
Each test failed on the code the issue was filed against."""
import socket
import struct
import threading
import time

import pytest

from host.relay import mocap
from host import natnet as nn
from host.natnet.client import NatNetClient
from natnet_testdata import natnet_testdata
from host.standin.fake_motive import FakeMotive
import waiting

LO = "127.0.0.1"
V3 = (3, 0)


def real(name):
    return (natnet_testdata() / "motive-2.1-natnet-3.0" / name).read_bytes()


def real_frames(n):
    """The first n frames of the real Motive session (traffic.pcapng), as sent."""
    from host.natnet.pcapng import iter_udp
    out = []
    for d in iter_udp(natnet_testdata() / "motive-2.1-natnet-3.0" / "traffic.pcapng"):
        if nn.peek_message_id(d.payload) == nn.NAT_FRAMEOFDATA:
            out.append(d.payload)
            if len(out) == n:
                break
    return out


def stuffed(frame, n):
    """A real 3.0 frame (it has no marker sets) carrying n empty marker sets (a NUL name and a
    zero count each) before the rest of its real content."""
    assert struct.unpack_from("<i", frame, 8)[0] == 0
    payload = frame[4:8] + struct.pack("<i", n) + (b"\0" + bytes(4)) * n + frame[12:]
    return struct.pack("<HH", nn.NAT_FRAMEOFDATA, len(payload)) + payload


def renumbered(frame, number=None, xor=0, timestamp=None):
    """A real 3.0 frame with another frame number (or one XOR-ed) or time stamp."""
    b = bytearray(frame)
    n = struct.unpack_from("<i", b, 4)[0]
    struct.pack_into("<i", b, 4, (n ^ xor) if number is None else number)
    if timestamp is not None:  # 3.0 tail: timestamp f64, 3 x u64 ticks, params u16, eod u32
        struct.pack_into("<d", b, len(b) - 38, timestamp)
    return bytes(b)


def cost_ms(data, version, runs=5):
    best = None
    for _ in range(runs):
        t = time.perf_counter()
        msg, err = nn.try_parse_packet(data, version)
        dt = time.perf_counter() - t
        best = dt if best is None else min(best, dt)
    return 1000 * best, msg, err


# ---- defect 7: the parser's cost ------------------------------------------------------------
def test_defect7_a_datagram_of_13000_empty_marker_sets_is_refused_at_its_count():
    frame = real("mocapframe_packet_v3.bin")
    n = (nn.MAX_PAYLOAD - (len(frame) - 4)) // 5  # as many as a datagram holds: 13,000
    big = stuffed(frame, n)
    assert 65000 <= len(big) <= 65539 and n >= 12900
    ms, msg, err = cost_ms(big, V3)
    print("65 KB datagram of %d empty marker sets: refused in %.3f ms (%s)" % (n, ms, err))
    assert msg is None and "marker set count %d is past the NatNet limit of 1000" % n in str(err)
    assert ms < 3.0  # was 33-112 ms
    # the issue's own: nothing but marker sets, no room for the rest of a frame
    payload = struct.pack("<ii", 1, 13000) + (b"\0" + bytes(4)) * 13000
    junk = struct.pack("<HH", nn.NAT_FRAMEOFDATA, len(payload)) + payload
    ms, msg, err = cost_ms(junk, V3)
    assert msg is None and "implausible marker set count 13000" in str(err) and "the rest needs" in str(err)
    assert ms < 3.0
    # up to the SDK's limit, a frame parses, at a cost in proportion to what it holds
    ok = stuffed(frame, 1000)
    _ms, msg, err = cost_ms(ok, V3)
    assert err is None and len(msg.marker_sets) == 1000 and msg.frame_number == 162734
    _ms, real_msg, _err = cost_ms(frame, V3)
    assert real_msg.rigid_bodies[0].position == msg.rigid_bodies[0].position


def test_the_real_session_still_parses_whole():
    """Every NatNet datagram Motive sent in the real session parses as before."""
    from host.natnet.pcapng import iter_udp
    frames = 0
    for d in iter_udp(natnet_testdata() / "motive-2.1-natnet-3.0" / "traffic.pcapng"):
        if d.src_port in (1510, 1511):
            msg, err = nn.try_parse_packet(d.payload, V3)
            assert err is None, err
            frames += isinstance(msg, nn.Frame)
    assert frames == 518


# ---- a scripted Motive: real replies, frames sent by the test ---------------------------------
class RealMotive:
    """Answers NAT_CONNECT with Motive 2.1's real NAT_SERVERINFO and NAT_REQUEST_MODELDEF with
    its real NAT_MODELDEF, from one socket (its command port); the test sends frames from it."""

    def __init__(self, modeldef=None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((LO, 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.info = real("serverinfo_packet_v3.bin")
        self.modeldef = modeldef or real("modeldef_packet_v3.bin")
        self.requests = {}
        self.client = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self):
        end = time.monotonic() + 30
        while not self._stop.is_set() and time.monotonic() < end:
            try:
                data, addr = self.sock.recvfrom(65536)
            except socket.timeout:
                continue
            except OSError:
                return
            mid = nn.peek_message_id(data)
            self.requests[mid] = self.requests.get(mid, 0) + 1
            if mid == nn.NAT_CONNECT:
                self.client = addr
                self.sock.sendto(self.info, addr)
            elif mid == nn.NAT_REQUEST_MODELDEF:
                self.sock.sendto(self.modeldef, addr)

    def send(self, data):
        self.sock.sendto(data, self.client)

    def close(self):
        self._stop.set()
        self._thread.join(5)
        self.sock.close()


@pytest.fixture
def motive():
    made = []

    def make(**kw):
        m = RealMotive(**kw)
        c = NatNetClient(LO, command_port=m.port, local_ip=LO, multicast=False)
        made.append((m, c))
        c.connect(timeout_s=2.0)
        c.request_model_defs(timeout_s=2.0)
        assert c.version == V3 and c.names == {2: "RaceQuad"}
        return m, c

    yield make
    for m, c in made:
        c.close()
        m.close()


def wait_frame(c, timeout_s=0.3):
    return c.poll(timeout_s)


# ---- defect 5: frame numbers ----------------------------------------------------------------------
@pytest.mark.parametrize("jump", ["one flipped bit", "spoofed, time stamp and all"])
def test_defect5_one_frame_numbered_ahead_costs_at_most_two_frames(motive, jump):
    m, c = motive()
    frames = real_frames(40)
    numbers = [struct.unpack_from("<i", f, 4)[0] for f in frames]
    assert numbers == list(range(numbers[0], numbers[0] + 40))  # Motive numbers them one by one
    for f in frames[:10]:
        m.send(f)
        assert wait_frame(c).frame_number == struct.unpack_from("<i", f, 4)[0]
    if jump == "one flipped bit":  # a zero bit set: up to 512 ahead (within reset_frames), its real time stamp
        bit = next(b for b in (9, 8, 7, 6, 5) if not numbers[10] >> b & 1)
        bad = renumbered(frames[10], xor=1 << bit)
    else:
        bad = renumbered(frames[10], number=numbers[10] + 500, timestamp=1e6)
    m.send(bad)
    assert wait_frame(c).frame_number >= numbers[10] + 32
    got = []
    for f in frames[11:]:
        m.send(f)
        g = wait_frame(c, 0.2)
        if g is not None:
            got.append(g.frame_number)
    assert got == numbers[11 + (0 if jump == "one flipped bit" else 2):], got
    st = c.stats()
    assert st["renumbered"] == 1 and st["out_of_order"] == (0 if jump == "one flipped bit" else 2)
    assert st["frames"] == st["returned"] + st["superseded"] + st["out_of_order"]


# ---- defect 6: only the server, only what was asked -----------------------------------------------
def test_defect6_frames_and_replies_from_others_or_unasked_are_refused(motive):
    m, c = motive()
    frames = real_frames(20)
    m.send(frames[0])
    assert wait_frame(c) is not None
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        renamed = real("modeldef_packet_v3.bin").replace(b"RaceQuad\0", b"Intruder\0", 1)
        claims_25 = bytearray(real("serverinfo_packet_v3.bin"))
        claims_25[4 + 256 + 4:4 + 256 + 8] = bytes((2, 5, 0, 0))  # NatNet version 2.5
        client = c.sockets[0].getsockname()
        # from another program: a frame (newer), a MODELDEF renaming body 2, a SERVERINFO 2.5
        for data in (frames[5], renamed, bytes(claims_25)):
            other.sendto(data, client)
        assert wait_frame(c, 0.2) is None
        # from the server's own port, but nobody asked
        m.send(renamed)
        m.send(bytes(claims_25))
        m.send(frames[1])
        f = wait_frame(c)
        assert f is not None and f.frame_number == struct.unpack_from("<i", frames[1], 4)[0]
        assert c.names == {2: "RaceQuad"} and c.version == V3
        st = c.stats()
        assert st["refused"] == {"not_server": 3, "unsolicited_modeldef": 1, "unsolicited_serverinfo": 1}, st
        assert st["malformed_total"] == 0
        assert "from 127.0.0.1:%d" % m.port in st["last_refused"]
        # asked: the answer is taken
        m.modeldef = renamed
        c.send_modeldef_request()
        end = time.monotonic() + 2
        while c.names != {2: "Intruder"} and time.monotonic() < end:
            c.poll(0.05)
        assert c.names == {2: "Intruder"}
    finally:
        other.close()


# ---- defect 7: the drain's time budget -------------------------------------------------------------
def test_defect7_one_poll_reads_for_max_drain_s_not_until_the_socket_is_empty(motive):
    m, c = motive()
    frames = real_frames(31)
    costly = [stuffed(f, 1000) for f in frames[:30]]  # valid frames, each about 2.5 ms to parse
    ms, _msg, err = cost_ms(costly[0], V3)
    assert err is None and ms > 1.0
    for data in costly:
        m.send(data)
    m.send(frames[30])
    waiting.wait_queued(c.sockets[0], 31)  # all 31 wait in the client's socket, none taken
    before = c.stats()["frames"]
    t = time.perf_counter()
    c.poll(0.0)
    took = time.perf_counter() - t
    first = c.stats()["frames"] - before
    print("one poll with 31 frames waiting (30 costing %.1f ms each): %d parsed in %.1f ms" % (ms, first, 1000 * took))
    assert first <= 10, first  # the budget (5 ms) and one datagram past it; it was all 31
    got = None
    for _ in range(50):  # the rest on the next polls, the newest last
        got = c.poll(0.0) or got
        if c.stats()["frames"] - before == 31:
            break
    assert c.stats()["frames"] - before == 31 and c.stats()["drain_cut"] >= 1
    assert got.frame_number == struct.unpack_from("<i", frames[30], 4)[0]


# ---- defect 9a: MODELDEF requests -----------------------------------------------------------------
def test_defect9a_frames_flagged_models_changed_make_a_request_a_second_not_one_each():
    bodies = [(1, "robot0", (0.1, 0.05, 0.2), (0.0, 0.0, 0.0, 1.0))]
    fake = FakeMotive(lambda t: bodies, version=(4, 1), rate_hz=120.0, command_port=0, data_port=0,
                      multicast=False, interface=LO, stream=False).start(30)
    src = mocap.NatNetSource(LO, command_port=fake.command_port, local_ip=LO, multicast=False)
    try:
        src.open()
        client = fake.clients[0]
        before = fake.stats()["modeldef_requests"]
        t0 = time.monotonic()
        for k in range(240):  # 2 s at 120 Hz, from the server's data socket, each flagged "changed"
            f = fake.make_frame(k)
            f.params = 0x02
            fake._data.sendto(nn.encode_frame(f, (4, 1)), client)
            assert src.poll(0.5) is not None
            due = t0 + (k + 1) / 120.0
            while time.monotonic() < due:
                src.poll(max(0.0, due - time.monotonic()))
        spent = time.monotonic() - t0
        end = time.monotonic() + 2
        while time.monotonic() < end and fake.stats()["modeldef_requests"] == before:
            src.poll(0.01)
        made = fake.stats()["modeldef_requests"] - before
        print("240 frames flagged 'tracked models changed' in %.2f s: %d MODELDEF requests" % (spent, made))
        assert 1 <= made <= 2 + int(spent), made  # was 240
        assert src.stats()["modeldef_requests"] == made
    finally:
        src.close()
        fake.stop()
