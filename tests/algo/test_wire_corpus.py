# The bad-packet corpus of docs/WIRE.md, replayed through one robot receiver, and the example
# set_trajectory packet, under CPython and MicroPython (tests/algo/run.py): a module of its own,
# so that neither shares the 64 KB test heap with test_wire's examples (docs/HEAP.md, table 2).
# Its helpers are test_wire's (a module imported from here would cost this one's heap).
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
# the set_trajectory example: waypoints 0 and 1 of 2, from t0 12.5 s (every value exact in f32)
TRAJ = (0, 2, 12.5, [(0.0, 1.0, 2.0, 0.25, 0.0, 0.0, 0.0), (4.0, 1.5, 2.0, 0.1875, 0.125, 1.5, -0.5)])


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


def test_bad_packet_corpus():
    for form in (bytes, bytearray, memoryview):
        rx = wire.Receiver(KEY, R, R_NONCE)
        m = meas(1)
        want = dict.fromkeys(wire.REASONS, 0)
        ok = 0
        for head, pkt in doc_block("wire-corpus"):  # reason (ok: accepted) and name
            reason = head.split(" ")[0]
            got = rx.decode(form(pkt), m)
            if reason == "ok":
                assert got[0] in (wire.VELOCITY, wire.COMMAND), (head, got)
                assert rx.checked == (got[0] == wire.VELOCITY), head  # a stop, unchecked
                ok += 1
            else:
                assert got == (None, reason), (head, got)
                want[reason] += 1
            assert fields(m) == fields(meas(1))  # m untouched by every reject
        c = rx.counts()
        for reason in wire.REASONS:
            assert want[reason] > 0 or reason == "memory", "the corpus lacks " + reason
            assert c[reason] == want[reason], reason
        assert c["ok"] == rx.rx_ok == ok and c["missed"] == 1 and c["unchecked"] == ok - 3
        assert rx.rx_bad == sum(want.values())
        assert rx.decode(bytes(300)) == (None, "long")


def test_the_set_trajectory_example():
    # test_wire.examples()'s last line: cmd_id 11, numbered after the six examples before it
    h = wire.Sender(KEY, wire.HOST, T0 + 6, H_NONCE)
    h.bind(R, R_NONCE)
    pkt = bytes(h.command(R, 11, wire.SET_TRAJECTORY, TRAJ))
    doc = [p for name, p in doc_block("wire-examples") if name == "set_trajectory"]
    assert doc == [pkt] and len(pkt) == 48 + 13 + 28 * 2
    bot = wire.Receiver(KEY, R, R_NONCE)
    assert bot.decode(pkt) == (wire.COMMAND, (11, wire.SET_TRAJECTORY, TRAJ)) and bot.checked
    assert bot.seq == T0 + 6
