# Wire format tests, run by pytest (CPython) and by tests/algo/run.py (MicroPython, 64 KB heap).
# The example packets and the bad-packet corpus are read from docs/WIRE.md, so the page a C
# client is written from is tested, and the heap is spared (compiled code costs it far more).
import struct
from binascii import unhexlify

from shared_algo import wire  # before sensing: the larger compile goes first
from shared_algo.sensing import Measurement

DOC = "/".join(__file__.split("/")[:-3]) or "."
DOC += "/docs/WIRE.md"
KEY = bytes(range(1, 33))  # the fixed test key of docs/WIRE.md
R = 3  # the robot under test
GAINS = {"v_max": 0.25, "k1": 0.125}
TELE = (2, 0, (1.5, -2.25, 0.75), -1, 1000, 3, 2, 7, (0, 1, 0), 51200, 2500)


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def meas(n_obs=2):
    m = Measurement()
    (m.t, m.heading, m.node_dx, m.node_dy, m.node_z, m.centre_dx, m.centre_dy, m.goal_dx,
     m.goal_dy) = (12.5, 0.5, 0.125, -0.25, 0.4375, 0.0625, 0.1875, 1.0, 2.0)
    m.n_obs = n_obs
    for k in range(n_obs):
        m.obs_dx[k] = 0.375 - 0.625 * k
        m.obs_dy[k] = 0.125 * k
    return m


def fields(m):
    n = m.n_obs
    return (m.t, m.heading, m.node_dx, m.node_dy, m.node_z, m.centre_dx, m.centre_dy, m.goal_dx,
            m.goal_dy, n, m.obs_dx[:n], m.obs_dy[:n])


def doc_block(tag):
    """Yields (head, packet) from the ```tag block of docs/WIRE.md: lines "head: hex",
    indented lines continue the hex."""
    head = None
    hexed = ""
    inside = False
    with open(DOC) as f:
        for line in f:
            line = line.rstrip()
            if not inside:
                inside = line == "```" + tag
            elif line.startswith("    "):
                hexed += line.strip()
            else:
                if head is not None:
                    yield head, unhexlify(hexed)
                if line == "```":
                    return
                head, hexed = line.split(":")
                hexed = hexed.strip()


def examples():
    """The example packets of docs/WIRE.md: [(name, packet)]."""
    h = wire.Sender(KEY, wire.HOST)
    r = wire.Sender(KEY, R)
    return [("measurement", bytes(h.measurement(R, meas(), seq=1))),
            ("velocity", bytes(h.velocity(R, 0.25, -0.125, 0.5, 1.5, seq=2))),
            ("arm", bytes(h.command(255, 1, wire.ARM, seq=1))),
            ("set_goal", bytes(h.command(R, 7, wire.SET_GOAL, (1.5, -0.5), seq=3))),
            ("set_gains", bytes(h.command(R, 8, wire.SET_GAINS, GAINS, seq=4))),
            ("set_controller", bytes(h.command(R, 9, wire.SET_CONTROLLER, 2, seq=5))),
            ("telemetry", bytes(r.telemetry(wire.HOST, *TELE, seq=1))),
            ("ack", bytes(r.ack(wire.HOST, 7, 0, seq=2)))]


def test_examples_encode_and_decode_every_type():
    ex = examples()
    assert list(doc_block("wire-examples")) == ex
    made = [p for name, p in ex]
    bot = wire.Receiver(KEY, R)
    got = [bot.decode(p) for p in made[:6]]
    assert got[0][0] == wire.MEASUREMENT and fields(got[0][1]) == fields(meas())
    assert got[1:] == [(wire.VELOCITY, (0.25, -0.125, 0.5, 1.5)),
                       (wire.COMMAND, (1, wire.ARM, None)),
                       (wire.COMMAND, (7, wire.SET_GOAL, (1.5, -0.5))),
                       (wire.COMMAND, (8, wire.SET_GAINS, GAINS)),
                       (wire.COMMAND, (9, wire.SET_CONTROLLER, 2))]
    assert (bot.sender, bot.dest, bot.seq, bot.rx_ok, bot.missed) == (wire.HOST, R, 5, 6, 0)
    host = wire.Receiver(KEY, wire.HOST)
    kind, t = host.decode(made[6])
    assert kind == wire.TELEMETRY and host.sender == R
    assert tuple(t[f] for f in wire.TELEMETRY_FIELDS) == TELE
    assert host.decode(made[7]) == (wire.ACK, (7, 0))


def test_hmac_rfc4231():
    # test case 2 (short key) and 6 (key longer than the 64-byte block)
    d = wire.hmac_sha256(b"Jefe", b"what do ya want for nothing?")
    assert d == unhexlify("5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843")
    d = wire.hmac_sha256(b"\xaa" * 131, b"Test Using Larger Than Block-Size Key - Hash Key First")
    assert d == unhexlify("60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54")


def test_measurement_fills_in_place():
    tx = wire.Sender(KEY, wire.HOST)
    rx = wire.Receiver(KEY, R)
    m = meas(8)
    m.heading = 0.1  # not exact in float32
    m.t = 1700000000.125  # a wall-clock stamp survives: t is float64
    out = meas(0)
    kind, got = rx.decode(tx.measurement(R, m), out)
    assert kind == wire.MEASUREMENT and got is out
    assert out.heading == f32(0.1) and fields(out)[2:] == fields(m)[2:]
    assert out.t == m.t
    m.n_obs = 3
    assert rx.decode(tx.measurement(R, m), out)[1] is out and out.n_obs == 3
    assert out.obs_dx[7] == m.obs_dx[7]  # beyond n_obs: left as the last packet set it
    kind, fresh = rx.decode(tx.measurement(R, meas(0)))
    assert kind == wire.MEASUREMENT and fresh is not out and fresh.n_obs == 0


def test_sequence_numbers_per_destination_and_wrap():
    tx = wire.Sender(KEY, wire.HOST, seq0=0xFFFFFFFF)
    seqs = [struct.unpack_from("<I", tx.ack(d, 0, 0), 6)[0] for d in (1, 1, 2, 1, 255)]
    assert seqs == [0xFFFFFFFF, 0, 0xFFFFFFFF, 1, 0xFFFFFFFF]
    assert struct.unpack_from("<I", tx.ack(1, 0, 0, seq=77), 6)[0] == 77
    assert struct.unpack_from("<I", tx.ack(1, 0, 0), 6)[0] == 2  # seq=77 left the counter alone


def test_bad_packet_corpus():
    for form in (bytes, bytearray, memoryview):
        rx = wire.Receiver(KEY, R)
        m = meas(1)
        want = dict.fromkeys(wire.REASONS, 0)
        for head, pkt in doc_block("wire-corpus"):  # reason (ok: accepted) and name
            reason = head.split(" ")[0]
            got = rx.decode(form(pkt), m)
            if reason == "ok":
                assert got[0] == wire.VELOCITY, head
            else:
                assert got == (None, reason), (head, got)
                want[reason] += 1
            assert fields(m) == fields(meas(1))  # m untouched by every reject
        c = rx.counts()
        for reason in wire.REASONS:
            assert want[reason] > 0, "the corpus lacks " + reason
            assert c[reason] == want[reason], reason
        assert c["ok"] == rx.rx_ok == 2 and c["missed"] == 1
        assert rx.rx_bad == sum(want.values())
        assert rx.decode(bytes(300)) == (None, "long")


# Replay window scripts, one Receiver each: "seq:result" (seq mod 2^32), "m=N" checks rx.missed.
STRICT = """1000:ok 1000:replayed 999:replayed 1001:ok 1004:ok m=2 1003:out_of_order
    1002:out_of_order 1001:replayed 1004:replayed 973:replayed 972:stale
    1035:ok m=32 1034:out_of_order 1036:ok m=32
    1136:ok m=32 1135:replayed 1105:replayed 1104:stale 1137:ok m=32 1139:ok m=33"""
# late=True; -2 is 2^32 - 2, and 2 follows it in serial order
LATE = "-2:ok 2:ok m=3 0:ok m=2 0:replayed -2:replayed -1:ok m=1 -30:stale -29:replayed 1:ok m=0"


def run_window(script, late):
    tx = wire.Sender(KEY, wire.HOST)
    rx = wire.Receiver(KEY, R, late)
    for step in script.split():
        if step.startswith("m="):
            assert rx.missed == int(step[2:]), (step, rx.missed)
            continue
        seq, want = step.split(":")
        kind, x = rx.decode(tx.velocity(R, 0.0, 0.0, 0.0, 0.0, seq=int(seq) & 0xFFFFFFFF))
        assert (x if kind is None else "ok") == want, (step, x)
    return rx


def test_replay_window_strict():
    rx = run_window(STRICT, False)
    # 1004 -> 1035 skips 30 (31 ahead, inside the window); 1036 -> 1136 is 100 ahead: the
    # sender started again (a new process from its clock), not 99 lost packets
    assert rx.seq == 1139 and rx.rx_ok == 8 and rx.restarts == 1 and rx.counts()["restarts"] == 1


def test_replay_window_late_and_wrap():
    rx = run_window(LATE, True)
    assert rx.seq == 1 and rx.counts()["replayed"] == 3 and rx.counts()["stale"] == 1


def test_gaps_in_commands_are_no_loss():
    # each `pack` command is a process numbering from its clock: a few ms apart, its first
    # packet lands a few numbers above the last one's; a setpoint stream's gaps are losses
    tool = wire.Sender(KEY, wire.HOST_CLI)
    relay = wire.Sender(KEY, wire.HOST)
    rx = wire.Receiver(KEY, R)
    for seq in (100, 101, 106, 109, 141, 142):  # commands: no gap is a loss, 141 a restart
        assert rx.decode(tool.command(R, seq, wire.PING, seq=seq))[0] == wire.COMMAND
    assert rx.missed == 0 and rx.restarts == 1
    for seq in (7, 8, 10, 13, 14):  # setpoints: 9, 11 and 12 never came
        assert rx.decode(relay.velocity(R, 0.0, 0.0, 0.0, 0.0, seq=seq))[0] == wire.VELOCITY
    assert rx.missed == 3
    # the relay's stop commands share its stream: 15..19 lost before one is a loss all the same
    assert rx.decode(relay.command(R, 1, wire.STOP, seq=20))[0] == wire.COMMAND
    assert rx.missed == 8
    assert rx.decode(relay.velocity(R, 0.0, 0.0, 0.0, 0.0, seq=21))[0] == wire.VELOCITY
    assert rx.missed == 8


def test_streams_broadcast_and_forget():
    tx = wire.Sender(KEY, wire.HOST)
    other = wire.Sender(KEY, 200)
    rx = wire.Receiver(KEY, R)
    assert rx.decode(tx.command(R, 1, wire.STOP, seq=50))[0] == wire.COMMAND
    # broadcast and unicast are separate streams, and each sender has its own
    assert rx.decode(tx.command(255, 2, wire.ESTOP, seq=3))[0] == wire.COMMAND and rx.dest == 255
    assert rx.decode(other.command(R, 3, wire.PING, seq=1))[0] == wire.COMMAND
    assert rx.decode(tx.command(R, 4, wire.STOP, seq=1)) == (None, "stale")
    rx.forget(wire.HOST)  # e.g. the relay restarted from 0
    assert rx.decode(tx.command(R, 4, wire.STOP, seq=1))[0] == wire.COMMAND
    assert rx.decode(other.command(R, 3, wire.PING, seq=1)) == (None, "replayed")
    rx.forget()
    assert rx.decode(other.command(R, 3, wire.PING, seq=1))[0] == wire.COMMAND
    sniff = wire.Receiver(KEY, None)  # me=None: every destination (a logger)
    assert sniff.decode(tx.ack(17, 0, 0))[0] == wire.ACK and sniff.dest == 17
    c = wire.Receiver(KEY, R).counts()
    assert sorted(c) == sorted(("ok", "missed", "restarts") + wire.REASONS) and sum(c.values()) == 0
