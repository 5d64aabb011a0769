# Streams, numbers and what a receiver counts (docs/WIRE.md, The replay window; Sessions and
# replay): each host id's streams apart, `seen` as the ping answer reports it, `missed` only for
# streams that run at a rate, a host tool through a robot's restart and its numbers' jumps.
# CPython (pytest) and MicroPython (tests/algo/run.py). Each test here kills mutants that
# tools/mutation.sh --scope wire found alive (docs/MUTATION.md).
from shared_algo import wire

KEY = bytes(range(1, 33))
R = 3
# nonces with no two bytes alike: an off-by-one offset into the 8 bytes cannot match by luck
BOOT1 = b"\x5a\x01\xc3\x7e\x09\x96\x2b\xf0"
BOOT2 = b"\xa5\x10\x3c\xe7\x90\x69\xb2\x0f"
HOST_N = b"\x33\x34\x35\x36\x37\x38\x39\x3a"
TEL = (2, 0, (0.0, 0.0, 0.0), 0, 0, 0, 0, 0, (0, 3, 0), 0, 0, 0)


def vel(tx, seq, dest=R):
    return tx.velocity(dest, 0.0, 0.0, 0.0, 0.0, seq=seq)


def cmd(tx, op, seq, dest=R):
    return tx.command(dest, seq & 0xFFFF, op, seq=seq)


def test_newest_is_each_host_ids_own_stream_to_the_robot():
    rx = wire.Receiver(KEY, R, BOOT1)
    for s in range(wire.HOST, wire.HOST_LAST + 1):
        tx = wire.Sender(KEY, s, 1, HOST_N)
        tx.bind(R, BOOT1)
        tx.bind(255, BOOT1)
        assert rx.decode(vel(tx, 100 + s))[0] == wire.VELOCITY
        assert rx.decode(vel(tx, 5000 + s, 255))[0] == wire.VELOCITY  # to all: another stream
    assert [rx.newest(s) for s in range(wire.HOST, wire.HOST_LAST + 1)] == [
        100 + s for s in range(wire.HOST, wire.HOST_LAST + 1)]
    assert rx.newest(R) == 0 and rx.newest(255) == 0  # no host id: no stream
    assert wire.Receiver(KEY, wire.HOST, HOST_N).newest(wire.HOST) == 0  # a host keeps none


def test_a_bind_numbers_above_what_the_robot_has_seen_and_only_then():
    rx = wire.Receiver(KEY, R, BOOT1)
    tx = wire.Sender(KEY, wire.HOST, 10, HOST_N)
    tx.bind(R, BOOT1)  # nothing seen: the numbering is left alone
    assert rx.decode(vel(tx, None))[0] == wire.VELOCITY and rx.seq == 10
    other = wire.Sender(KEY, wire.HOST, 11, HOST_N)  # another run with the same id took 11
    other.bind(R, BOOT1)
    assert rx.decode(vel(other, None))[0] == wire.VELOCITY and rx.newest(wire.HOST) == 11
    tx.bind(R, BOOT1, rx.newest(wire.HOST))  # what the ping's answer says: 11, our next number
    assert rx.decode(vel(tx, None))[0] == wire.VELOCITY and rx.seq == 12  # not 11: 'replayed'
    tx = wire.Sender(KEY, wire.HOST, 1, HOST_N)  # numbering from 1, as a robot's does
    tx.bind(R, BOOT1)
    assert wire.Receiver(KEY, R, BOOT1).decode(vel(tx, None))[0] == wire.VELOCITY
    assert tx.command(R, 1, wire.PING)[22] == 2  # the first was 1, as seq0 said


def test_missed_counts_gaps_of_setpoint_streams_only():
    tx = wire.Sender(KEY, wire.HOST_CLI, 1, HOST_N)
    tx.bind(R, BOOT1)
    rx = wire.Receiver(KEY, R, BOOT1)
    for seq in (10, 12, 15):  # a tool's commands, typed now and then: gaps are no loss
        assert rx.decode(cmd(tx, wire.PING, seq))[0] == wire.COMMAND
    assert rx.decode(cmd(tx, wire.PING, 100))[0] == wire.COMMAND  # far ahead: a restart
    assert rx.decode(cmd(tx, wire.PING, 102))[0] == wire.COMMAND
    assert rx.missed == 0 and rx.restarts == 1
    relay = wire.Sender(KEY, wire.HOST, 1, HOST_N)
    relay.bind(R, BOOT1)
    assert rx.decode(cmd(relay, wire.ARM, 50))[0] == wire.COMMAND  # opened by a command ...
    assert rx.decode(vel(relay, 51))[0] == wire.VELOCITY
    assert rx.decode(vel(relay, 53))[0] == wire.VELOCITY  # ... then setpoints: 52 was lost
    assert rx.missed == 1
    assert rx.decode(cmd(relay, wire.STOP, 56))[0] == wire.COMMAND  # 54, 55: lost setpoints
    assert rx.missed == 3
    # a setpoint stream that jumps far ahead opens afresh and stays one: its gaps still count
    assert rx.decode(vel(relay, 500))[0] == wire.VELOCITY and rx.restarts == 2
    assert rx.decode(cmd(relay, wire.STOP, 600))[0] == wire.COMMAND and rx.restarts == 3
    assert rx.decode(cmd(relay, wire.STOP, 602))[0] == wire.COMMAND
    assert rx.missed == 4


def test_a_host_follows_one_robot_boot_through_jumps_and_the_next_boot():
    host = wire.Receiver(KEY, wire.HOST, HOST_N)
    boot1 = wire.Sender(KEY, R, 1, BOOT1)
    for seq in (1, 2, 200, 201):  # 200: 198 telemetry packets lost (a WiFi outage)
        k, x = host.decode(boot1.telemetry(wire.HOST, *TEL, seq=seq, to=HOST_N))
        assert k == wire.TELEMETRY, (seq, x)
    assert host.restarts == 1 and host.missed == 0 and bytes(host.from_nonce) == BOOT1
    boot2 = wire.Sender(KEY, R, 1, BOOT2)
    assert host.decode(boot2.telemetry(wire.HOST, *TEL, to=HOST_N))[0] == wire.TELEMETRY
    assert host.restarts == 2
    assert host.decode(boot1.telemetry(wire.HOST, *TEL, seq=202, to=HOST_N)) == (None, "nonce")
    assert host.decode(boot2.telemetry(wire.HOST, *TEL, to=HOST_N))[0] == wire.TELEMETRY


def test_a_host_refuses_captures_of_all_16_earlier_boots():
    host = wire.Receiver(KEY, wire.HOST, HOST_N)
    caps = []
    for b in range(17):
        n = bytes((b + 1, 0x5A, b, 0xC3, 0x10 + b, 0x7E, b * 3, 0xF0))
        p = bytes(wire.Sender(KEY, R, 1, n).ack(wire.HOST, b, 0, to=HOST_N))
        assert host.decode(p)[0] == wire.ACK, b
        caps.append(p)
    assert host.restarts == 16
    for b in range(16):  # the 16 boots before the newest: each capture refused
        assert host.decode(caps[b]) == (None, "nonce"), b
