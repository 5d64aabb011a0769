"""The pack's one wire format, relay/host <-> robot over UDP. docs/WIRE.md gives every byte.

    tx = Sender(key, me, seq0=0)       key: the pack's 32-byte key; me: own id (HOST or 0..5)
    pkt = tx.measurement(dest, m)      a memoryview into tx's buffer, valid until the next call
    tx.velocity(dest, vx, vy, wz, heading)
    tx.command(dest, cmd_id, op, arg=None)    arg: (x, y) | {gain: value} | controller id | None
    tx.telemetry(dest, state, mode, wheels, toggle, rx, rejected, missed, last_ack, fw,
                 free_heap, loop_us)
    tx.ack(dest, cmd_id, result)
    Each takes seq=None (None: the next number of tx's counter for dest).

    rx = Receiver(key, me, late=False) me: own id, or None to accept every destination
    kind, x = rx.decode(data, m=None)  never raises on bytes-like data
        kind None: x is the reason (one of REASONS); the packet was counted and dropped
        MEASUREMENT: x is m, filled in place (a new sensing.Measurement if m is None)
        VELOCITY: (vx, vy, wz, heading)   COMMAND: (cmd_id, op, arg)   ACK: (cmd_id, result)
        TELEMETRY: a dict keyed by TELEMETRY_FIELDS
    rx.sender, rx.dest, rx.seq: of the last accepted packet; rx.rx_ok, rx.rx_bad, rx.missed,
    rx.restarts, rx.counts() -> {"ok", "missed", "restarts", one key per reason};
    rx.forget(sender=None) resyncs.

Replay rule, per stream (sender, dest): the first valid packet opens it at any seq; then a
packet must be newer than the newest accepted (mod 2^32). Within WINDOW behind the newest, a
seen number is 'replayed' and an unseen one 'out_of_order' (accepted if late=True); further
back is 'stale'. In a stream that has carried a setpoint or telemetry (one that runs at a rate),
a newer packet adds the numbers it skips to `missed` and a late one takes one off; a stream of
commands alone comes when someone types them (each `pack` command is a process numbering from
its clock), so its jumps are no loss. A packet WINDOW or more ahead opens the stream afresh
(`restarts`: a sender started again from its clock) and adds nothing. State changes only for a
packet whose tag and payload are valid.
"""

# Packet: header (12) + payload + tag (16), little-endian, no padding:
#   0 magic "RP" | 2 version u8 | 3 type u8 | 4 sender u8 | 5 dest u8 (255 = all)
#   6 seq u32 | 10 payload length u16 | 12 payload | 12+len tag = HMAC-SHA256(key, [0, 12+len))[:16]
# Checks in order: short, long, magic, version, type, short/long (the datagram against the length
# field), not_for_me, tag, replayed/stale/out_of_order, then the payload's length and value.

import hashlib
import struct

from shared_algo.wire_fmt import *  # noqa: F401,F403  types, ops, enums, REASONS, put_*, parse
from shared_algo.wire_fmt import (ACK, COMMAND, HEADER, MEASUREMENT, REASONS, TELEMETRY,
                                  VELOCITY, parse, put_ack, put_command, put_measurement,
                                  put_telemetry, put_velocity)

try:
    from micropython import const
except ImportError:
    def const(x):
        return x

VERSION = const(1)
KEY_LEN = const(32)
BROADCAST = const(255)
HOST = const(240)  # sender id of the relay; robots are 0..N_AGENTS-1
# Every host tool signs with its own id, so each has its own sequence stream at the robot: two
# tools sharing an id would make the robot reject the one whose numbers are behind as stale.
HOST_CLI = const(241)   # pack arm / start / stop / estop ...
HOST_TEST = const(242)  # test harnesses (host-in-the-loop, soak)
TAG_LEN = const(16)
MAX_PACKET = const(256)  # longer datagrams are 'long' unread; the largest valid one is 133
WINDOW = const(32)  # replay window [sequence numbers]
_U32 = const(0xFFFFFFFF)


def _pads(key):
    if len(key) > 64:
        key = hashlib.sha256(key).digest()
    k = bytes(key) + bytes(64 - len(key))
    return bytes(x ^ 0x36 for x in k), bytes(x ^ 0x5C for x in k)


def _mac(pads, msg):
    # MicroPython's sha256 has no copy(): both passes are hashed anew
    h = hashlib.sha256(pads[0])
    h.update(msg)
    inner = h.digest()
    h = hashlib.sha256(pads[1])
    h.update(inner)
    return h.digest()


def hmac_sha256(key, msg):
    """HMAC-SHA256 (RFC 2104), 32 bytes; MicroPython has no hmac module."""
    return _mac(_pads(key), msg)


def _key_pads(key):
    if len(key) != KEY_LEN:
        raise ValueError("wire key must be 32 bytes (not hex text), got %d" % len(key))
    if not any(key):
        raise ValueError("wire key is all zeros (not configured)")
    return _pads(key)


class Sender:
    """Encodes, numbers and signs the packets of sender id `me`. seq0: first number per dest."""

    def __init__(self, key, me, seq0=0):
        self._pads = _key_pads(key)
        self.me = me
        self._seq0 = seq0 & _U32
        self._seq = {}  # dest -> next seq
        self._buf = bytearray(MAX_PACKET)
        self._mv = memoryview(self._buf)

    def _seal(self, mtype, dest, plen, seq):
        if seq is None:
            seq = self._seq.get(dest, self._seq0)
            self._seq[dest] = (seq + 1) & _U32
        struct.pack_into("<BBBBBBIH", self._buf, 0, 0x52, 0x50, VERSION, mtype, self.me, dest,
                         seq, plen)
        n = HEADER + plen
        self._buf[n:n + TAG_LEN] = _mac(self._pads, self._mv[:n])[:TAG_LEN]
        return self._mv[:n + TAG_LEN]

    def raw(self, mtype, dest, payload, seq=None):
        """Frame and sign any payload as message type mtype (tests, extensions)."""
        n = len(payload)
        if n > MAX_PACKET - HEADER - TAG_LEN:
            raise ValueError("payload too long: %d bytes" % n)
        self._buf[HEADER:HEADER + n] = payload
        return self._seal(mtype, dest, n, seq)

    def measurement(self, dest, m, seq=None):
        return self._seal(MEASUREMENT, dest, put_measurement(self._buf, m), seq)

    def velocity(self, dest, vx, vy, wz, heading, seq=None):
        return self._seal(VELOCITY, dest, put_velocity(self._buf, vx, vy, wz, heading), seq)

    def command(self, dest, cmd_id, op, arg=None, seq=None):
        return self._seal(COMMAND, dest, put_command(self._buf, cmd_id, op, arg), seq)

    def telemetry(self, dest, state, mode, wheels, toggle, rx, rejected, missed, last_ack, fw,
                  free_heap, loop_us, seq=None):
        n = put_telemetry(self._buf, state, mode, wheels, toggle, rx, rejected, missed,
                          last_ack, fw, free_heap, loop_us)
        return self._seal(TELEMETRY, dest, n, seq)

    def ack(self, dest, cmd_id, result, seq=None):
        return self._seal(ACK, dest, put_ack(self._buf, cmd_id, result), seq)


class Receiver:
    """Checks, authenticates and de-duplicates the packets for `me` (None: for anyone)."""

    def __init__(self, key, me, late=False):
        self._pads = _key_pads(key)
        self.me = me
        self.late = late
        self._win = {}  # sender << 8 | dest -> [newest seq, seen bitmap (bit k: newest - k),
        #                                        whether it has carried setpoints/telemetry]
        self._n = dict.fromkeys(REASONS, 0)
        self.rx_ok = self.rx_bad = 0
        self.missed = 0  # numbers skipped over by accepted setpoints/telemetry, less late ones
        self.restarts = 0  # streams opened afresh by a jump of WINDOW or more (not counted missed)
        self.sender = self.dest = self.seq = None

    def counts(self):
        return dict(self._n, ok=self.rx_ok, missed=self.missed, restarts=self.restarts)

    def forget(self, sender=None):
        """Drop the replay state of `sender` (of all if None): its next valid packet reopens."""
        for k in list(self._win):
            if sender is None or k >> 8 == sender:
                del self._win[k]

    def _bad(self, reason):
        self._n[reason] += 1
        self.rx_bad += 1
        return None, reason

    def decode(self, data, m=None):
        n = len(data)
        if n < HEADER + TAG_LEN:
            return self._bad("short")
        if n > MAX_PACKET:
            return self._bad("long")
        if data[0] != 0x52 or data[1] != 0x50:
            return self._bad("magic")
        if data[2] != VERSION:
            return self._bad("version")
        t = data[3]
        if not MEASUREMENT <= t <= ACK:
            return self._bad("type")
        plen = data[10] | data[11] << 8
        o = HEADER + plen
        if n != o + TAG_LEN:
            return self._bad("short" if n < o + TAG_LEN else "long")
        dest = data[5]
        if self.me is not None and dest != self.me and dest != BROADCAST:
            return self._bad("not_for_me")
        tag = _mac(self._pads, memoryview(data)[:o])
        diff = 0
        for i in range(TAG_LEN):  # no early exit
            diff |= tag[i] ^ data[o + i]
        if diff:
            return self._bad("tag")
        seq = struct.unpack_from("<I", data, 6)[0]
        key = data[4] << 8 | dest
        w = self._win.get(key)
        ahead = back = 0
        if w is not None:
            ahead = (seq - w[0]) & _U32
            if ahead == 0:
                return self._bad("replayed")
            if ahead >= 0x80000000:  # older than the newest
                back = 0x100000000 - ahead
                if back >= WINDOW:
                    return self._bad("stale")
                if w[1] >> back & 1:
                    return self._bad("replayed")
                if not self.late:
                    return self._bad("out_of_order")
        x = parse(t, data, plen, m)
        if type(x) is str:
            return self._bad(x)
        steady = t != COMMAND and t != ACK  # a setpoint or telemetry: a stream at a rate
        if w is None or WINDOW <= ahead < 0x80000000:
            # the first packet of a stream, or one a window or more ahead (a sender started
            # again from its clock: a new `pack` command, a restarted relay): the stream opens
            # here and the numbers before count as seen, not as missed
            self._win[key] = [seq, _U32, steady or (w is not None and w[2])]
            if w is not None:
                self.restarts += 1
        else:
            steady = steady or w[2]  # gaps count in a stream that has carried setpoints/telemetry
            w[2] = steady
            if back:
                w[1] |= 1 << back
                if steady and self.missed > 0:
                    self.missed -= 1
            else:
                w[1] = (w[1] << ahead | 1) & _U32
                w[0] = seq
                if steady:
                    self.missed += ahead - 1
        self.rx_ok += 1
        self.sender = data[4]
        self.dest = dest
        self.seq = seq
        return t, x
