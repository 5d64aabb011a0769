"""set_trajectory's argument (docs/WIRE.md, 3 COMMAND): first u8, total u8, t0 f64, then up to
PART_WAYPOINTS waypoints of 7 f32 (t, x, y, z, tilt, tilt_dir, yaw). A module of its own, which
shared_algo.wire_fmt imports when a set_trajectory is packed or parsed: a robot never given a
trajectory keeps none of it on its heap (docs/HEAP.md)."""

import math
import struct


# HEADER (where the payload starts), PART_WAYPOINTS and MAX_WAYPOINTS are wire_fmt's, given by it
# (no import back: wire_fmt imports this module, not the other way round)
def put_trajectory(b, arg, HEADER, PART_WAYPOINTS, MAX_WAYPOINTS):
    """Write (first, total, t0, rows) after cmd_id and op; returns the payload length."""
    first, total, t0, rows = arg
    if not (len(rows) <= PART_WAYPOINTS and 0 <= total <= MAX_WAYPOINTS and 0 <= first
            and first + len(rows) <= total):
        raise ValueError("set_trajectory: %d waypoints from %d of %d (at most %d a packet, %d in all)"
                         % (len(rows), first, total, PART_WAYPOINTS, MAX_WAYPOINTS))
    struct.pack_into("<BBd", b, HEADER + 3, first, total, t0)
    o = HEADER + 13
    for w in rows:
        struct.pack_into("<7f", b, o, *w)
        o += 28
    return o - HEADER


def parse_trajectory(d, n, HEADER, PART_WAYPOINTS, MAX_WAYPOINTS):
    """The argument of a set_trajectory payload of n bytes in d -> (first, total, t0, rows), or
    'length' (n is not 13 + 28 k, k <= PART_WAYPOINTS) or 'value' (total above MAX_WAYPOINTS,
    waypoints past total, none in a trajectory of some or some in one of none, not finite)."""
    k = (n - 13) // 28
    if n < 13 or n != 13 + 28 * k or k > PART_WAYPOINTS:
        return "length"
    first, total, t0 = struct.unpack_from("<BBd", d, HEADER + 3)
    if (total > MAX_WAYPOINTS or first + k > total or (k == 0) != (total == 0)
            or (total == 0 and first != 0) or not math.isfinite(t0)):
        return "value"
    rows = []
    for o in range(HEADER + 13, HEADER + n, 28):
        w = struct.unpack_from("<7f", d, o)
        for x in w:
            if not math.isfinite(x):
                return "value"
        rows.append(w)
    return (first, total, t0, rows)
