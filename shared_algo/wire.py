"""The pack's one wire format, host <-> robot over UDP: docs/WIRE.md has every byte, the
rules and the threat model. Here: numbering and signing (Sender); wire_rx the checks
(Receiver), wire_fmt the layout; every name of both is here too.

    tx = Sender(key, me, seq0=None, nonce=None)  me: own id; seq0: first number per dest (None:
        the wall clock in us, as host tools; robots 1); nonce: own (None: new_nonce()), tx.nonce
    tx.bind(dest, nonce, seen=0)   to_nonce of packets to dest, numbered above seen
    pkt = tx.measurement(dest, m)  a memoryview into tx's buffer, valid until the next call;
        velocity(dest, vx, vy, wz, heading), command(dest, cmd_id, op, arg=None),
        telemetry(dest, <TELEMETRY_FIELDS in order>), ack(dest, cmd_id, result); each takes
        seq=None (the next of dest's) and to=None (the nonce bound to dest, else zeros)
    rx = Receiver(key, me, nonce=None)  me: own id, nonce: its Sender's; me None: a logger
    kind, x = rx.decode(data, m=None)   never raises; kind None: x is the reason (REASONS)
        MEASUREMENT: m filled in place (a new Measurement if None); VELOCITY: (vx, vy, wz,
        heading); COMMAND: (cmd_id, op, arg); TELEMETRY: dict; ACK: (cmd_id, result)
    rx.sender, .dest, .seq, .from_nonce, .checked: of the last accepted packet (checked False:
    a ping/stop/estop a robot took without the nonce and replay checks); rx.newest(sender);
    rx.rx_ok, .rx_bad, .missed, .restarts, .unchecked, rx.counts()
"""

import struct

from shared_algo.wire_fmt import *  # noqa: F401,F403  ids, sizes, types, ops, enums, REASONS
from shared_algo.wire_fmt import (ACK, COMMAND, HEADER, MAX_PACKET, MAX_WAYPOINTS, MEASUREMENT,
                                  NONCE_LEN, PART_WAYPOINTS, TAG_LEN, TELEMETRY, VELOCITY, VERSION, key_pads, mac,
                                  new_nonce, nonce_of, put_ack, put_command, put_measurement,
                                  put_telemetry, put_velocity)
from shared_algo.wire_rx import Receiver  # noqa: F401

try:
    from micropython import const
except ImportError:
    def const(x):
        return x

_U64 = const(0xFFFFFFFFFFFFFFFF)
_ZERO = bytes(8)


def trajectory_parts(rows, t0=0.0):
    """The set_trajectory arguments that carry a trajectory's waypoints rows [(t, x, y, z, tilt,
    tilt_dir, yaw)] (at most MAX_WAYPOINTS) from time t0 [s] of the measurements: one a packet,
    PART_WAYPOINTS at most each, in order; [] rows: one that clears the robot's trajectory."""
    n = len(rows)
    if n > MAX_WAYPOINTS:
        raise ValueError("a trajectory on the wire has at most %d waypoints, got %d" % (MAX_WAYPOINTS, n))
    if not n:
        return [(0, 0, t0, [])]
    return [(k, n, t0, [tuple(w) for w in rows[k:k + PART_WAYPOINTS]]) for k in range(0, n, PART_WAYPOINTS)]


def clock_us():
    """The wall clock in microseconds: a host tool's first sequence number."""
    import time
    return time.time_ns() // 1000


class Sender:
    """Encodes, numbers and signs the packets of sender id `me` (see the module docstring)."""

    def __init__(self, key, me, seq0=None, nonce=None):
        self._pads = key_pads(key)
        self.me = me
        self.nonce = new_nonce() if nonce is None else nonce_of(nonce)
        self._seq0 = clock_us() if seq0 is None else seq0
        self._seq = {}  # dest -> next seq
        self._to = {}  # dest -> its nonce (bind)
        self._buf = bytearray(MAX_PACKET)
        self._mv = memoryview(self._buf)
        self._buf[14:22] = self.nonce

    def bind(self, dest, nonce, seen=0):
        """Packets to dest carry `nonce` from now on, numbered above `seen` (a robot's telemetry
        says what it took last from us: a tool whose clock is behind jumps past it)."""
        if len(nonce) != NONCE_LEN:
            raise ValueError("a nonce is 8 bytes, got %d" % len(nonce))
        self._to[dest] = bytes(nonce)
        if seen >= self._seq.get(dest, self._seq0):
            self._seq[dest] = seen + 1

    def bound(self, dest):
        """The nonce packets to dest carry (None: none bound, they carry zeros)."""
        return self._to.get(dest)

    def _seal(self, mtype, dest, plen, seq, to):
        if seq is None:
            seq = self._seq.get(dest, self._seq0)
            self._seq[dest] = seq + 1
        if not 0 <= seq <= _U64:
            raise ValueError("sequence number %r is not a u64" % (seq,))
        if to is None:
            to = self._to.get(dest, _ZERO)
        if len(to) != NONCE_LEN:
            raise ValueError("a nonce is 8 bytes, got %d" % len(to))
        b = self._buf
        struct.pack_into("<BBBBBB", b, 0, 0x52, 0x50, VERSION, mtype, self.me, dest)
        b[6:14] = to
        struct.pack_into("<QH", b, 22, seq, plen)
        n = HEADER + plen
        b[n:n + TAG_LEN] = mac(self._pads, self._mv[:n])[:TAG_LEN]
        return self._mv[:n + TAG_LEN]

    def raw(self, mtype, dest, payload, seq=None, to=None):
        """Frame and sign any payload as message type mtype (tests, extensions)."""
        n = len(payload)
        if n > MAX_PACKET - HEADER - TAG_LEN:
            raise ValueError("payload too long: %d bytes" % n)
        self._buf[HEADER:HEADER + n] = payload
        return self._seal(mtype, dest, n, seq, to)

    def measurement(self, dest, m, seq=None, to=None):
        return self._seal(MEASUREMENT, dest, put_measurement(self._buf, m), seq, to)

    def velocity(self, dest, vx, vy, wz, heading, seq=None, to=None):
        return self._seal(VELOCITY, dest, put_velocity(self._buf, vx, vy, wz, heading), seq, to)

    def command(self, dest, cmd_id, op, arg=None, seq=None, to=None):
        return self._seal(COMMAND, dest, put_command(self._buf, cmd_id, op, arg), seq, to)

    def telemetry(self, dest, state, mode, wheels, toggle, rx, rejected, missed, last_ack, fw,
                  free_heap, loop_us, seen, digest=0, seq=None, to=None):
        n = put_telemetry(self._buf, state, mode, wheels, toggle, rx, rejected, missed,
                          last_ack, fw, free_heap, loop_us, seen, digest)
        return self._seal(TELEMETRY, dest, n, seq, to)

    def ack(self, dest, cmd_id, result, seq=None, to=None):
        return self._seal(ACK, dest, put_ack(self._buf, cmd_id, result), seq, to)
