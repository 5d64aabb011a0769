# Wire v2 sessions (docs/WIRE.md, Sessions and replay), CPython and MicroPython: boot nonces,
# 64-bit numbers, the ping/stop/estop exception, hosts' checks, the bounded stream table.
from shared_algo import wire

KEY = bytes(range(1, 33))
R = 3
BOOT1 = b"\x11" * 8  # robot 3's nonce at one boot ...
BOOT2 = b"\x22" * 8  # ... and at the next
HOST_N = b"\x33" * 8  # a host tool's session nonce
OTHER_N = b"\x44" * 8  # another run's


def tool(me=wire.HOST, seq0=1000, nonce=HOST_N, boot=BOOT1):
    tx = wire.Sender(KEY, me, seq0, nonce)
    tx.bind(R, boot)
    return tx


def vel(tx, seq=None, to=None):
    return bytes(tx.velocity(R, 0.0, 0.0, 0.0, 0.0, seq=seq, to=to))


def test_a_capture_of_an_earlier_boot_is_refused_and_stops_are_taken_unchecked():
    tx = tool()
    cap = [vel(tx), bytes(tx.command(R, 1, wire.ARM)), bytes(tx.command(R, 2, wire.START)),
           vel(tx), bytes(tx.command(R, 3, wire.STOP)), bytes(tx.command(R, 4, wire.PING))]
    before = wire.Receiver(KEY, R, BOOT1)
    assert [before.decode(p)[0] for p in cap] == [2, 3, 3, 2, 3, 3] and before.unchecked == 0
    after = wire.Receiver(KEY, R, BOOT2)  # the robot booted again: a new nonce
    got = []
    for p in cap:
        k, x = after.decode(p)
        got.append(x if k is None else after.checked)
    assert got == ["nonce", "nonce", "nonce", "nonce", False, False]  # stop, ping: unchecked
    assert after.newest(wire.HOST) == 1005  # ... newer than the stream: it moves (to the ping)
    # the same boot: a capture is replayed (or stale), whatever its age; e-stop still goes
    assert [before.decode(p)[1] for p in cap[:4]] == ["replayed"] * 4
    old = bytes(tx.command(R, 5, wire.ESTOP, seq=1))  # far behind, even bound to nothing
    assert before.decode(old)[0] == wire.COMMAND and not before.checked
    assert before.newest(wire.HOST) == 1005  # it moved nothing
    held = vel(tx)  # held back by an attacker, never delivered ...
    assert before.decode(tx.command(R, 6, wire.STOP, to=bytes(8)))[0] == wire.COMMAND
    assert before.decode(held) == (None, "out_of_order")  # ... dies with the next stop
    assert before.decode(vel(tx))[0] == wire.VELOCITY and before.checked


def test_no_mod_2_32_and_a_stream_far_ahead_locks_out_no_estop():
    rx = wire.Receiver(KEY, R, BOOT1)
    tx = tool(seq0=5)
    assert rx.decode(vel(tx))[0] == wire.VELOCITY
    # v1 compared mod 2^32: 2^32 - 2^30 back counted as newer; here it is ahead, a restart
    assert rx.decode(vel(tx, 5 + 2**32 - 2**30))[0] == wire.VELOCITY and rx.restarts == 1
    assert rx.decode(vel(tx, 6)) == (None, "stale")
    assert rx.decode(vel(tx, 2**64 - 1))[0] == wire.VELOCITY  # a key holder at the very end
    assert rx.decode(vel(tx, 2**63)) == (None, "stale")
    for op in wire.UNBOUND:  # still: an e-stop, a stop, a ping from the locked stream
        assert rx.decode(tx.command(R, op, op, seq=7))[0] == wire.COMMAND and not rx.checked
    fresh = tool(me=wire.HOST_CLI)  # any other host id has a stream of its own
    assert rx.decode(fresh.command(R, 9, wire.ARM))[0] == wire.COMMAND and rx.checked


def test_a_tool_behind_jumps_above_what_the_robot_reports():
    rx = wire.Receiver(KEY, R, BOOT1)
    ahead = tool(seq0=10**12)
    assert rx.decode(vel(ahead))[0] == wire.VELOCITY
    behind = tool(seq0=5)  # a later run whose clock is behind
    assert rx.decode(bytes(behind.command(R, 1, wire.ARM))) == (None, "stale")
    behind.bind(R, BOOT1, rx.newest(wire.HOST))  # what a ping's telemetry says ("seen")
    assert rx.decode(bytes(behind.command(R, 2, wire.ARM)))[0] == wire.COMMAND and rx.checked


def test_a_host_takes_only_its_session_and_the_robots_newest_boot():
    host = wire.Receiver(KEY, wire.HOST, HOST_N)
    boot1 = wire.Sender(KEY, R, 1, BOOT1)
    boot2 = wire.Sender(KEY, R, 1, BOOT2)
    tel = (0, 0, (0.0, 0.0, 0.0), 0, 0, 0, 0, 0, (0, 3, 0), 0, 0, 0)
    old = bytes(boot1.telemetry(wire.HOST, *tel, to=HOST_N))
    assert host.decode(old)[0] == wire.TELEMETRY and bytes(host.from_nonce) == BOOT1
    assert host.decode(boot1.ack(wire.HOST, 1, 0, to=OTHER_N)) == (None, "nonce")  # another run's
    assert host.decode(boot1.ack(wire.HOST, 1, 0)) == (None, "nonce")  # to nobody
    assert host.decode(boot2.telemetry(wire.HOST, *tel, to=HOST_N))[0] == wire.TELEMETRY
    assert bytes(host.from_nonce) == BOOT2 and host.seq == 1 and host.restarts == 1
    assert host.decode(old) == (None, "nonce")  # the earlier boot, replayed: refused
    assert host.decode(boot1.ack(wire.HOST, 2, 0, to=HOST_N)) == (None, "nonce")
    assert host.decode(boot2.ack(wire.HOST, 3, 0, to=HOST_N)) == (wire.ACK, (3, 0))
    cmd = wire.Sender(KEY, wire.HOST_CLI).command(wire.HOST, 1, wire.STOP, to=HOST_N)
    assert host.decode(cmd) == (None, "sender")  # hosts take robots' packets only


def test_the_stream_table_is_bounded_by_the_host_ids():
    rx = wire.Receiver(KEY, R, BOOT1)
    for s in range(256):
        tx = wire.Sender(KEY, s, 1, HOST_N)
        for d in (R, 255):
            kind, x = rx.decode(tx.velocity(d, 0.0, 0.0, 0.0, 0.0, to=BOOT1))
            assert (kind == wire.VELOCITY) == (wire.HOST <= s <= wire.HOST_LAST), (s, d, x)
    assert rx.rx_ok == 30 and rx.counts()["sender"] == 2 * 241
    assert len([w for w in rx._slot if w is not None]) == 30


def test_a_logger_keeps_nothing_per_stream():
    # wire v1's logger kept a window per (sender, destination): 73 of them filled a 64 KB heap
    log = wire.Receiver(KEY, None)
    for s in range(0, 256, 2):
        tx = wire.Sender(KEY, s, 1, HOST_N)
        for d in (1, 2, 255):
            assert log.decode(tx.ack(d, 1, 0))[0] == wire.ACK
    assert log.rx_ok == 384 and not log._win and log.counts()["memory"] == 0


def test_out_of_heap_is_a_reject_not_a_raise():
    try:
        import micropython
    except ImportError:
        return  # CPython: the heap cannot be locked; MicroPython runs this
    tx = tool()
    p = vel(tx)
    for rx in (wire.Receiver(KEY, R, BOOT1), wire.Receiver(KEY, None)):  # a robot, a logger
        micropython.heap_lock()
        try:
            got = rx.decode(p)
        except MemoryError:
            got = "raised"
        micropython.heap_unlock()
        assert got == (None, "memory"), got
        assert rx.counts()["memory"] == 1 and rx.decode(p)[0] == wire.VELOCITY
