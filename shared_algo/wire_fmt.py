"""The wire format's layout (docs/WIRE.md): header offsets, ids, sizes, the tag (HMAC-SHA256),
nonces, and the payloads: types, enums, pack and parse. shared_algo.wire frames, signs and
numbers packets (Sender), shared_algo.wire_rx checks them (Receiver); shared_algo.wire
re-exports every name here and in wire_rx: use that."""

import hashlib
import math
import struct

from shared_algo.params import MAX_OBS

try:
    from micropython import const
except ImportError:
    def const(x):
        return x

VERSION = const(3)
KEY_LEN = const(32)
NONCE_LEN = const(8)
BROADCAST = const(255)
HOST = const(240)  # sender id of the relay; robots are 0..239 (a pack uses 0..N_AGENTS-1)
# Every host tool signs with its own id, 240..HOST_LAST, so each has its own sequence stream at
# the robot: two tools sharing an id would make the robot drop the one whose numbers are behind.
HOST_CLI = const(241)   # pack arm / start / stop / estop ...
HOST_TEST = const(242)  # test harnesses (host-in-the-loop, soak)
HOST_LAST = const(254)  # the highest host id: a robot takes packets from 240..254 only
TAG_LEN = const(16)
MAX_PACKET = const(256)  # longer datagrams are 'long' unread; the largest valid one is 229
WINDOW = const(32)  # replay window [sequence numbers]
HEADER = const(32)  # payloads start at this offset of a packet (docs/WIRE.md, Packet):
# magic 0-1, version 2, type 3, sender 4, dest 5, to_nonce 6-13, from_nonce 14-21, seq 22-29
# (u64), payload length 30-31 (u16)
TO_AT = const(6)  # the receiver's nonce as the sender knows it (8 bytes; zeros: not known)
FROM_AT = const(14)  # the sender's own nonce (8 bytes)
SEQ_AT = const(22)  # sequence number, u64
LEN_AT = const(30)  # payload length, u16

MEASUREMENT = const(1)  # relay -> robot (onboard mode): a sensing.Measurement
VELOCITY = const(2)  # relay -> robot (offboard mode): vx, vy [m/s, world], wz [rad/s], heading
COMMAND = const(3)  # host -> robot
TELEMETRY = const(4)  # robot -> host
ACK = const(5)  # robot -> host
TYPE_NAMES = (None, "measurement", "velocity", "command", "telemetry", "ack")

# Command ops. arg: SET_GOAL (x, y) [m]; SET_GAINS {name: value}, names from GAIN_NAMES
# (wire id = index); SET_CONTROLLER a controller id 0..255; SET_TRAJECTORY (first, total, t0,
# rows): waypoints first.. of a trajectory of `total` (0: none), rows of (t, x, y, z, tilt,
# tilt_dir, yaw) [s, m, rad], t0 [s] the measurement time of its time 0; the others None.
(ARM, START, STOP, ESTOP, CLEAR_ESTOP, PING, SET_GOAL, SET_GAINS, SET_CONTROLLER,
 SET_TRAJECTORY) = range(1, 11)
MAX_WAYPOINTS = const(16)  # in one trajectory (set_trajectory's layout: shared_algo/wire_traj.py)
PART_WAYPOINTS = const(6)  # in one set_trajectory packet (13 + 28 * 6 = 181 payload bytes)
UNBOUND = (PING, ESTOP, STOP)  # ops a robot takes whatever their nonce and number
OP_NAMES = (None, "arm", "start", "stop", "estop", "clear_estop", "ping", "set_goal",
            "set_gains", "set_controller", "set_trajectory")
GAIN_NAMES = ("k1", "k2", "k3", "v_max", "node_z", "z_tol")
STATE_NAMES = ("idle", "armed", "running", "stopped", "estop", "fault")  # telemetry state
MODE_NAMES = ("onboard", "offboard")  # telemetry mode
RESULT_NAMES = ("ok", "refused", "invalid", "error")  # ack result
TELEMETRY_FIELDS = ("state", "mode", "wheels", "toggle", "rx", "rejected", "missed",
                    "last_ack", "fw", "free_heap", "loop_us", "seen", "digest")
REASONS = ("short", "long", "magic", "version", "type", "length", "tag", "replayed", "stale",
           "out_of_order", "not_for_me", "value", "sender", "nonce", "memory")

# Fixed part of each payload, by type (little-endian, no padding):
#   measurement  t f64 [s]; heading, node dx dy z, centre dx dy, goal dx dy f32; n_obs u8;
#                then n_obs pairs (obs dx, obs dy) f32
#   velocity     vx vy wz heading f32
#   command      cmd_id u16, op u8, then the op's argument
#   telemetry    state mode u8, wheels 3 f32 [rad/s], toggle i8, rx rejected missed u32,
#                last_ack u16, fw 3 u8, free_heap u32 [bytes], loop_us u32 [us], seen u64 (the
#                newest number the robot took in the stream of the telemetry's destination),
#                digest u32 (of the robot's deployed config: firmware/fwconfig.py digest())
#   ack          cmd_id u16, result u8
_FMT = (None, "<d8fB", "<4f", "<HB", "<BB3fbIIIH3BIIQI", "<HB")
_LEN = (0, 41, 16, 3, 52, 3)
_OBS = tuple("<%df" % (2 * k) for k in range(MAX_OBS + 1))
_pack = struct.pack_into
_unpack = struct.unpack_from
_finite = math.isfinite


# put_*(buf, ...) write a payload at HEADER and return its length.
def put_measurement(b, m):
    n = m.n_obs
    if not 0 <= n <= MAX_OBS:
        raise ValueError("n_obs %r not in 0..%d" % (n, MAX_OBS))
    _pack(_FMT[1], b, HEADER, m.t, m.heading, m.node_dx, m.node_dy, m.node_z, m.centre_dx,
          m.centre_dy, m.goal_dx, m.goal_dy, n)
    for k in range(n):
        _pack("<2f", b, HEADER + 41 + 8 * k, m.obs_dx[k], m.obs_dy[k])
    return 41 + 8 * n


def put_velocity(b, vx, vy, wz, heading):
    _pack(_FMT[2], b, HEADER, vx, vy, wz, heading)
    return 16


def put_command(b, cmd_id, op, arg):
    _pack("<HB", b, HEADER, cmd_id, op)
    if op == SET_GOAL:
        _pack("<2f", b, HEADER + 3, arg[0], arg[1])
        return 11
    if op == SET_CONTROLLER:
        b[HEADER + 3] = arg
        return 4
    if op == SET_TRAJECTORY:  # its layout in a module of its own: loaded only when one is used
        from shared_algo.wire_traj import put_trajectory
        return put_trajectory(b, arg, HEADER, PART_WAYPOINTS, MAX_WAYPOINTS)
    if op == SET_GAINS:
        for g in arg:
            if g not in GAIN_NAMES:
                raise ValueError("unknown gain %r (known: %s)" % (g, " ".join(GAIN_NAMES)))
        if not arg:
            raise ValueError("set_gains needs at least one gain")
        b[HEADER + 3] = len(arg)
        o = HEADER + 4
        for i in range(6):  # in id order: the bytes do not depend on dict order
            if GAIN_NAMES[i] in arg:
                _pack("<Bf", b, o, i, arg[GAIN_NAMES[i]])
                o += 5
        return o - HEADER
    if not ARM <= op <= PING:
        raise ValueError("unknown command op %r" % op)
    return 3


def put_telemetry(b, state, mode, wheels, toggle, rx, rejected, missed, last_ack, fw, free_heap,
                  loop_us, seen, digest):
    _pack(_FMT[4], b, HEADER, state, mode, wheels[0], wheels[1], wheels[2], toggle, rx,
          rejected, missed, last_ack, fw[0], fw[1], fw[2], free_heap, loop_us, seen, digest)
    return 52


def put_ack(b, cmd_id, result):
    _pack(_FMT[5], b, HEADER, cmd_id, result)
    return 3


def _command(d, n, cmd_id, op):
    arg = None
    if op == SET_GOAL:
        if n != 11:
            return "length"
        arg = _unpack("<2f", d, HEADER + 3)
        if not (_finite(arg[0]) and _finite(arg[1])):
            return "value"
    elif op == SET_CONTROLLER:
        if n != 4:
            return "length"
        arg = d[HEADER + 3]
    elif op == SET_TRAJECTORY:
        from shared_algo.wire_traj import parse_trajectory
        arg = parse_trajectory(d, n, HEADER, PART_WAYPOINTS, MAX_WAYPOINTS)
        if type(arg) is str:
            return arg
    elif op == SET_GAINS:
        if n < 4 or n != 4 + 5 * d[HEADER + 3]:
            return "length"
        arg = {}
        for o in range(HEADER + 4, HEADER + n, 5):
            g, x = _unpack("<Bf", d, o)
            if g >= 6 or GAIN_NAMES[g] in arg or not _finite(x):
                return "value"
            arg[GAIN_NAMES[g]] = x
        if not arg:
            return "value"
    elif not ARM <= op <= PING:
        return "value"
    elif n != 3:
        return "length"
    return (cmd_id, op, arg)


def parse(t, d, n, m):
    """Payload of type t (n bytes at HEADER in d) -> its fields, or a reason: 'length' (the
    size does not fit the type) or 'value' (NaN, inf, an out-of-range enum or count).
    A measurement fills m (a new sensing.Measurement if m is None) only when all is valid."""
    if n < _LEN[t]:
        return "length"
    v = _unpack(_FMT[t], d, HEADER)
    for x in v:
        if not _finite(x):
            return "value"
    if t == MEASUREMENT:
        k = v[9]
        if n != 41 + 8 * k:
            return "length"
        if k > MAX_OBS:
            return "value"
        ob = _unpack(_OBS[k], d, HEADER + 41)
        for x in ob:
            if not _finite(x):
                return "value"
        if m is None:
            from shared_algo.sensing import Measurement
            m = Measurement()
        (m.t, m.heading, m.node_dx, m.node_dy, m.node_z, m.centre_dx, m.centre_dy, m.goal_dx,
         m.goal_dy, m.n_obs) = v
        for j in range(k):
            m.obs_dx[j] = ob[2 * j]
            m.obs_dy[j] = ob[2 * j + 1]
        return m
    if t == COMMAND:
        return _command(d, n, v[0], v[1])
    if n != _LEN[t]:
        return "length"
    if t == TELEMETRY:
        if v[0] >= len(STATE_NAMES) or v[1] >= len(MODE_NAMES):
            return "value"
        return dict(zip(TELEMETRY_FIELDS, v[:2] + (v[2:5],) + v[5:10] + (v[10:13],) + v[13:]))
    if t == ACK and v[1] >= len(RESULT_NAMES):
        return "value"
    return v


# -- the tag and the nonces -------------------------------------------------------------------
def new_nonce():
    import os
    while True:
        n = os.urandom(NONCE_LEN)
        if any(n):
            return n


def _pads(key):
    if len(key) > 64:
        key = hashlib.sha256(key).digest()
    k = bytes(key) + bytes(64 - len(key))
    return bytes(x ^ 0x36 for x in k), bytes(x ^ 0x5C for x in k)


def mac(pads, msg):
    # MicroPython's sha256 has no copy(): both passes are hashed anew
    h = hashlib.sha256(pads[0])
    h.update(msg)
    inner = h.digest()
    h = hashlib.sha256(pads[1])
    h.update(inner)
    return h.digest()


def hmac_sha256(key, msg):
    """HMAC-SHA256 (RFC 2104), 32 bytes; MicroPython has no hmac module."""
    return mac(_pads(key), msg)


def key_pads(key):
    if len(key) != KEY_LEN:
        raise ValueError("wire key must be 32 bytes (not hex text), got %d" % len(key))
    if not any(key):
        raise ValueError("wire key is all zeros (not configured)")
    return _pads(key)


def nonce_of(n):
    if n is None or len(n) != NONCE_LEN or not any(n):
        raise ValueError("a nonce is 8 bytes, not all zero (wire.new_nonce()), got %r" % (n,))
    return bytes(n)


def same_nonce(d, o, n):
    """Whether the 8 bytes of d at o are n (no slice, no allocation)."""
    for i in range(NONCE_LEN):
        if d[o + i] != n[i]:
            return False
    return True
