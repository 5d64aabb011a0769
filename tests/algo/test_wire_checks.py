# The receiver's checks at their documented bounds (docs/WIRE.md, Receiving: checks and
# reasons), and command payloads that must come out as they went in. CPython (pytest) and
# MicroPython (tests/algo/run.py). Each test here kills mutants that tools/mutation.sh --scope
# wire found alive (docs/MUTATION.md): a bound one off, a byte written at the wrong offset.
from shared_algo import wire
from shared_algo.sensing import Measurement

KEY = bytes(range(1, 33))
R = 3
BOOT = b"\x5a\x01\xc3\x7e\x09\x96\x2b\xf0"  # robot 3's boot nonce: no two bytes alike
HOST_N = b"\x33\x34\x35\x36\x37\x38\x39\x3a"


def robot():
    return wire.Receiver(KEY, R, BOOT)


def host_tx(me=wire.HOST, seq0=1000):
    tx = wire.Sender(KEY, me, seq0, HOST_N)
    tx.bind(R, BOOT)
    return tx


def test_datagram_size_bounds_of_steps_1_2_and_5():
    rx = robot()
    # step 1: more than 256 bytes is long, unread; 256 itself is read (here: its magic is bad)
    assert rx.decode(bytes(257)) == (None, "long")
    assert rx.decode(bytes(256)) == (None, "magic")
    # step 2: fewer than 4 bytes is short whatever they hold; 4 are read (magic, version)
    assert rx.decode(b"XP\x02") == (None, "short")
    assert rx.decode(b"XP\x02\x01") == (None, "magic")
    assert rx.decode(b"RP\x02") == (None, "short")
    assert rx.decode(b"RP\x01\x02") == (None, "version")
    assert rx.decode(b"RP\x03\x02") == (None, "short")  # step 5: fewer than 48 bytes
    assert rx.rx_ok == 0 and rx.rx_bad == 7


def test_a_length_field_above_255_is_never_read_as_its_low_byte():
    # step 7: the length is u16 little-endian; a set high byte claims 256 more bytes
    good = bytes(host_tx().velocity(R, 0.1, 0.2, 0.3, 0.4))
    for bit in range(8):
        bad = bytearray(good)
        bad[31] |= 1 << bit
        assert robot().decode(bytes(bad)) == (None, "short"), bit
    # 176 bytes whose length field says 256 (00 01): short, whatever a tag would say
    claim = good[:30] + b"\x00\x01" + good[32:] + bytes(176 - len(good))
    assert robot().decode(claim) == (None, "short")
    assert robot().decode(good)[0] == wire.VELOCITY


def test_a_host_tool_takes_packets_from_robots_only():
    # step 9 at a host tool: 240..255 are hosts (or broadcast), never a robot
    host = wire.Receiver(KEY, wire.HOST_CLI, HOST_N)
    for sender in (wire.HOST, wire.HOST_CLI, wire.HOST_LAST, 255):
        p = wire.Sender(KEY, sender, 1, BOOT).ack(wire.HOST_CLI, 1, 0, to=HOST_N)
        assert host.decode(p) == (None, "sender"), sender
    p = wire.Sender(KEY, 239, 1, BOOT).ack(wire.HOST_CLI, 1, 0, to=HOST_N)
    assert host.decode(p) == (wire.ACK, (1, 0))


def test_before_any_packet_nothing_is_trusted():
    rx = robot()
    assert rx.checked is False and rx.sender is None and rx.seq is None
    assert [rx.newest(s) for s in range(wire.HOST, wire.HOST_LAST + 1)] == [0] * 15


def test_a_command_too_short_to_hold_an_op_is_never_taken_for_a_stop():
    # Steps 11-12 let a ping, stop or e-stop through unbound; a command of 2 bytes has no op,
    # so the byte after it (the tag's first) must not be read as one, whatever it is.
    tx = wire.Sender(KEY, wire.HOST, 1000, HOST_N)  # bound to nothing: to_nonce zeros
    seen = {}
    cmd_id = 0
    while len(seen) < 3 and cmd_id < 4000:
        p = tx.raw(wire.COMMAND, R, bytes((cmd_id & 255, cmd_id >> 8)))
        if p[34] in (wire.PING, wire.STOP, wire.ESTOP) and p[34] not in seen:
            seen[p[34]] = bytes(p)
        cmd_id += 1
    assert len(seen) == 3  # a tag starting with each op's byte was found
    for op in seen:
        assert robot().decode(seen[op]) == (None, "nonce"), op
    # a stop with one byte too many, unbound: let through steps 11-12, then too long (15)
    p = tx.raw(wire.COMMAND, R, bytes((1, 0, wire.STOP, 0)))
    assert robot().decode(p) == (None, "length")


def test_every_gain_and_controller_id_comes_out_as_it_went_in():
    tx = host_tx()
    rx = robot()
    for i in range(len(wire.GAIN_NAMES)):
        g = {wire.GAIN_NAMES[i]: 0.5 + i}
        assert rx.decode(tx.command(R, 20 + i, wire.SET_GAINS, g)) == (
            wire.COMMAND, (20 + i, wire.SET_GAINS, g)), g
    every = {}
    for i in range(len(wire.GAIN_NAMES)):
        every[wire.GAIN_NAMES[i]] = 0.25 * (i + 1)
    assert rx.decode(tx.command(R, 30, wire.SET_GAINS, every))[1] == (30, wire.SET_GAINS, every)
    # the sender's buffer is reused: each id must be written, not left from the last packet
    for cid in (1, 0, 7, 255, 2):
        got = rx.decode(tx.command(R, 40 + cid, wire.SET_GAINS, {"k1": 1.0}))
        assert got[0] == wire.COMMAND
        assert rx.decode(tx.command(R, 40 + cid, wire.SET_CONTROLLER, cid)) == (
            wire.COMMAND, (40 + cid, wire.SET_CONTROLLER, cid)), cid


def test_a_measurement_with_an_impossible_obstacle_count_is_not_sent():
    tx = host_tx()
    m = Measurement()
    for n in (-1, -2, len(m.obs_dx) + 1):
        m.n_obs = n
        try:
            tx.measurement(R, m)
            raise AssertionError("n_obs %d was encoded" % n)
        except ValueError:
            pass
