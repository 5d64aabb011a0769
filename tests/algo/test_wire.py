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
R_NONCE = unhexlify("a1a2a3a4a5a6a7a8")  # robot 3's boot nonce in the examples
H_NONCE = unhexlify("b1b2b3b4b5b6b7b8")  # the host's session nonce
T0 = 1767225600000000  # the host's numbers: its clock in us (2026-01-01 00:00 UTC)
GAINS = {"v_max": 0.25, "k1": 0.125}
TELE = (2, 0, (1.5, -2.25, 0.75), -1, 1000, 3, 2, 7, (0, 4, 0), 51200, 2500, T0 + 5, 0x5EED1234)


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


def host_and_robot():
    """The examples' two ends: the host (240) bound to robot 3's nonce, and robot 3."""
    h = wire.Sender(KEY, wire.HOST, T0, H_NONCE)
    h.bind(R, R_NONCE)
    return h, wire.Sender(KEY, R, 1, R_NONCE)


def examples(trajectory=True):
    """The example packets of docs/WIRE.md: [(name, packet)] (but the last, set_trajectory's,
    unless trajectory: test_wire_corpus.py checks that one, so that this module's heap does not
    load shared_algo/wire_traj.py)."""
    h, r = host_and_robot()
    return [("measurement", bytes(h.measurement(R, meas()))),
            ("velocity", bytes(h.velocity(R, 0.25, -0.125, 0.5, 1.5))),
            ("arm", bytes(h.command(R, 1, wire.ARM))),
            ("set_goal", bytes(h.command(R, 7, wire.SET_GOAL, (1.5, -0.5)))),
            ("set_gains", bytes(h.command(R, 8, wire.SET_GAINS, GAINS))),
            ("set_controller", bytes(h.command(R, 9, wire.SET_CONTROLLER, 2))),
            ("estop", bytes(h.command(255, 10, wire.ESTOP))),  # to all: no nonce, unchecked
            ("telemetry", bytes(r.telemetry(wire.HOST, *TELE, to=H_NONCE))),
            ("ack", bytes(r.ack(wire.HOST, 7, 0, to=H_NONCE)))] + (
        [("set_trajectory", bytes(h.command(R, 11, wire.SET_TRAJECTORY, (0, 2, 12.5, [  # test_wire_corpus.TRAJ
            (0.0, 1.0, 2.0, 0.25, 0.0, 0.0, 0.0), (4.0, 1.5, 2.0, 0.1875, 0.125, 1.5, -0.5)]))))] if trajectory else [])


def test_examples_encode_and_decode_every_type():
    ex = examples(trajectory=False)
    k = 0
    for line in doc_block("wire-examples"):  # the page's, one by one; its last is test_wire_corpus's
        assert line == ex[k] if k < len(ex) else line[0] == "set_trajectory", line[0]
        k += 1
    assert k == len(ex) + 1
    made = [p for name, p in ex]
    bot = wire.Receiver(KEY, R, R_NONCE)
    got = []
    for p in made[:7]:
        got.append(bot.decode(p) + (bot.checked,))
    assert got[0][0] == wire.MEASUREMENT and fields(got[0][1]) == fields(meas())
    assert got[1:] == [(wire.VELOCITY, (0.25, -0.125, 0.5, 1.5), True),
                       (wire.COMMAND, (1, wire.ARM, None), True),
                       (wire.COMMAND, (7, wire.SET_GOAL, (1.5, -0.5)), True),
                       (wire.COMMAND, (8, wire.SET_GAINS, GAINS), True),
                       (wire.COMMAND, (9, wire.SET_CONTROLLER, 2), True),
                       (wire.COMMAND, (10, wire.ESTOP, None), False)]
    assert (bot.sender, bot.dest, bot.seq, bot.rx_ok, bot.missed) == (wire.HOST, 255, T0, 7, 0)
    assert bot.newest(wire.HOST) == T0 + 5 and bytes(bot.from_nonce) == H_NONCE
    host = wire.Receiver(KEY, wire.HOST, H_NONCE)
    kind, t = host.decode(made[7])
    assert kind == wire.TELEMETRY and host.sender == R and bytes(host.from_nonce) == R_NONCE
    assert tuple(t[f] for f in wire.TELEMETRY_FIELDS) == TELE
    assert host.decode(made[8]) == (wire.ACK, (7, 0)) and host.seq == 2


def test_hmac_rfc4231():
    # test case 2 (short key) and 6 (key longer than the 64-byte block)
    d = wire.hmac_sha256(b"Jefe", b"what do ya want for nothing?")
    assert d == unhexlify("5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843")
    d = wire.hmac_sha256(b"\xaa" * 131, b"Test Using Larger Than Block-Size Key - Hash Key First")
    assert d == unhexlify("60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54")


def test_measurement_fills_in_place():
    tx = host_and_robot()[0]
    rx = wire.Receiver(KEY, R, R_NONCE)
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


def test_sequence_numbers_per_destination_64_bit_no_wrap():
    tx = wire.Sender(KEY, wire.HOST, 0xFFFFFFFF, H_NONCE)

    def seq(p):
        return struct.unpack_from("<Q", p, 22)[0]
    assert [seq(tx.ack(d, 0, 0)) for d in (1, 1, 2, 1, 255)] == [
        0xFFFFFFFF, 0x100000000, 0xFFFFFFFF, 0x100000001, 0xFFFFFFFF]  # no wrap at 2^32
    assert seq(tx.ack(1, 0, 0, seq=77)) == 77
    assert seq(tx.ack(1, 0, 0)) == 0x100000002  # seq=77 left the counter alone
    tx.bind(1, R_NONCE, 5000000000)  # the robot took 5e9 from us: jump past it
    assert seq(tx.ack(1, 0, 0)) == 5000000001
    tx.bind(1, R_NONCE, 7)  # ... never back
    p = tx.ack(1, 0, 0)
    assert seq(p) == 5000000002 and bytes(p[6:14]) == R_NONCE and bytes(p[14:22]) == H_NONCE
    tx = wire.Sender(KEY, wire.HOST, 0xFFFFFFFFFFFFFFFF, H_NONCE)
    assert seq(tx.ack(1, 0, 0)) == 0xFFFFFFFFFFFFFFFF
    try:
        tx.ack(1, 0, 0)  # the numbers are used up: an error, never a wrap
        assert False
    except ValueError:
        pass
