"""The receiving side of the wire format: checks, tag, nonces, replay windows (docs/WIRE.md,
Receiving and Sessions and replay). Use it as shared_algo.wire.Receiver."""

import struct

from shared_algo.wire_fmt import (ACK, BROADCAST, COMMAND, ESTOP, HEADER, HOST, HOST_LAST,
                                  MAX_PACKET, MEASUREMENT, NONCE_LEN, PING, REASONS, STOP,
                                  TAG_LEN, VERSION, WINDOW, key_pads, mac, nonce_of, parse,
                                  same_nonce)

try:
    from micropython import const
except ImportError:
    def const(x):
        return x

_U32 = const(0xFFFFFFFF)
_SLOTS = const(30)  # a robot's streams: 15 host ids x (to it, to all)
_RETIRED = const(16)  # nonces of a robot's earlier boots a host remembers and refuses


class Receiver:
    """Checks, authenticates and de-duplicates the packets for `me` (None: a logger)."""

    def __init__(self, key, me, nonce=None):
        self._pads = key_pads(key)
        self.me = me
        self.nonce = None if me is None else nonce_of(nonce)
        self.robot = me is not None and me < HOST  # a robot's receiver (else a host tool's)
        # streams: a robot's in _SLOTS fixed slots, (host sender - HOST) * 2 + (to all), a host
        # tool's by robot id: [newest seq, seen bitmap (bit k: newest - k), whether it has
        # carried setpoints/telemetry, (a host's:) the robot's boot nonce]
        self._slot = [None] * (_SLOTS if self.robot else 0)
        self._win = {}
        self._old = {}  # a host's: robot id -> nonces of its earlier boots, refused
        self._n = dict.fromkeys(REASONS, 0)
        self._r = {}
        for r in REASONS:  # a reject allocates nothing (floods, and a heap that has run out)
            self._r[r] = (None, r)
        self.rx_ok = self.rx_bad = self.unchecked = 0
        self.missed = 0  # numbers skipped over by accepted setpoints/telemetry
        self.restarts = 0  # streams opened afresh (a jump of WINDOW or more, a robot's new boot)
        self.sender = self.dest = self.seq = None
        self.from_nonce = bytearray(NONCE_LEN)
        self.checked = False

    def counts(self):
        return dict(self._n, ok=self.rx_ok, missed=self.missed, restarts=self.restarts,
                    unchecked=self.unchecked)

    def newest(self, sender):
        """The newest number a robot's receiver took from host `sender` to it (0: none)."""
        w = self._slot[(sender - HOST) * 2] if self.robot and HOST <= sender <= HOST_LAST else None
        return 0 if w is None else w[0]

    def _bad(self, reason):
        self._n[reason] += 1
        self.rx_bad += 1
        return self._r[reason]

    def decode(self, data, m=None):
        try:
            return self._decode(data, m)
        except MemoryError:  # a new stream's window, a payload's objects, the hash: dropped
            return self._bad("memory")

    def _decode(self, data, m):
        n = len(data)
        if n > MAX_PACKET:
            return self._bad("long")
        if n < 4:
            return self._bad("short")
        if data[0] != 0x52 or data[1] != 0x50:
            return self._bad("magic")
        if data[2] != VERSION:
            return self._bad("version")
        if n < HEADER + TAG_LEN:
            return self._bad("short")
        t = data[3]
        if not MEASUREMENT <= t <= ACK:
            return self._bad("type")
        plen = data[30] | data[31] << 8
        o = HEADER + plen
        if n != o + TAG_LEN:
            return self._bad("short" if n < o + TAG_LEN else "long")
        src = data[4]
        dest = data[5]
        me = self.me
        robot = self.robot
        if me is not None:
            if dest != me and dest != BROADCAST:
                return self._bad("not_for_me")
            if (src < HOST or src > HOST_LAST) if robot else src >= HOST:
                return self._bad("sender")
        tag = mac(self._pads, memoryview(data)[:o])
        diff = 0
        for i in range(TAG_LEN):  # no early exit
            diff |= tag[i] ^ data[o + i]
        if diff:
            return self._bad("tag")
        seq = struct.unpack_from("<Q", data, 22)[0]
        why = w = None  # why the nonce rule refuses it (None: it is bound to us)
        old = None  # why the replay window does (None: newer than its stream)
        k = ahead = 0
        if me is not None:
            if robot:
                k = (src - HOST) * 2 + (dest == BROADCAST)
                w = self._slot[k]
            else:
                k = src
                w = self._win.get(k)
                if w is not None and not same_nonce(data, 14, w[3]):
                    w = None  # the robot booted again: its new nonce opens a new stream
                for x in self._old.get(k, ()):
                    if same_nonce(data, 14, x):
                        why = "nonce"  # an earlier boot of that robot: a capture
            if not same_nonce(data, 6, self.nonce):
                why = "nonce"
            if w is not None:
                ahead = seq - w[0]
                if ahead == 0 or 0 < -ahead < WINDOW and w[1] >> -ahead & 1:
                    old = "replayed"
                elif ahead <= -WINDOW:
                    old = "stale"
                elif ahead < 0:
                    old = "out_of_order"  # robots act on the newest setpoint only
            # a robot takes a ping, a stop and an e-stop whatever their nonce and number:
            # stopping is the safe direction, and a ping is how a host learns the nonce
            if (why or old) and not (robot and t == COMMAND and plen >= 3 and (
                    data[34] == PING or data[34] == STOP or data[34] == ESTOP)):
                return self._bad(why or old)
        x = parse(t, data, plen, m)
        if type(x) is str:
            return self._bad(x)
        if me is not None and old is None:
            # newer than its stream: the window moves, for an unbound ping/stop/estop too (it
            # can only make more numbers stale: a packet held back dies with it)
            self._take(k, w, t != COMMAND and t != ACK, seq, ahead, data)
        self.checked = me is not None and why is None and old is None
        if why or old:
            self.unchecked += 1
        self.rx_ok += 1
        self.sender = src
        self.dest = dest
        self.seq = seq
        f = self.from_nonce
        for i in range(NONCE_LEN):
            f[i] = data[14 + i]
        return t, x

    def _take(self, k, w, steady, seq, ahead, data):
        # steady: a setpoint or telemetry, a stream at a rate, whose gaps are losses
        if w is not None and ahead < WINDOW:
            steady = steady or w[2]
            bits = (w[1] << ahead | 1) & _U32
            w[0] = seq
            w[1] = bits
            w[2] = steady
            if steady:
                self.missed += ahead - 1
            return
        # the first packet of a stream, one a window or more ahead (a sender started again
        # from its clock: a new `pack` command, a restarted relay), or a robot's new boot: the
        # stream opens here and the numbers before count as seen, not as missed
        nw = [seq, _U32, steady or (w is not None and w[2])]
        if not self.robot:
            nw.append(bytes(data[14:22]))
            old = self._win.get(k)
            if old is not None and old is not w:  # a new boot: the old one's nonce is retired
                r = self._old.get(k) or []
                r.append(old[3])
                self._old[k] = r[-_RETIRED:]
                self.restarts += 1
        if self.robot:
            self._slot[k] = nw
        else:
            self._win[k] = nw
        if w is not None:
            self.restarts += 1
