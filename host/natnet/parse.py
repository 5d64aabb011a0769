"""NatNet packet parser: bytes -> message objects (see host/natnet/types.py).

``parse_packet(data, version)`` reads one UDP payload (the 4-byte ``<HH``
message id / payload length header included). The frame and model-definition
layouts depend on the server's NatNet version (from its NAT_SERVERINFO reply),
so it is an explicit argument. Every failure is a NatNetError whose one-line
message names the message and the byte offset (from the start of the packet).

Layout rules, by version (v = (major, minor)):
  frame      frame number; marker sets; "other" (unlabelled) markers; rigid
             bodies; skeletons (2.1+); assets (4.1+); labelled markers (2.3+);
             force plates (2.9+); devices (2.11+); latency float (2.x only);
             timecode, timecode sub; timestamp (float 2.6, double 2.7+);
             camera mid-exposure / data received / transmit ticks (3.0+);
             precision timestamp secs, frac (4.1+); params short (2.6+);
             end-of-data tag int32.
             From 4.1 every section's count is followed by its byte size.
  rigid body id, position, quaternion; markers (positions, ids, sizes) before
             3.0; mean error; params short (2.6+).
  labelled   id, position, size; params short (2.6+); residual (3.0+).
  modeldef   count; per description: type, byte size (4.1+), body. Rigid
             body: name, id, parent, offset, rotation (4.2+), markers (3.0+:
             offsets, active labels, names 4.0+).

Cost. A datagram's parse costs in proportion to what it really holds, and at most a few
milliseconds for any 64 KB: every count is checked before its items are read, against
- the bytes left, less the least the rest of the message needs (a frame's later sections and
  tail): 13,000 empty marker sets filling a 65 KB datagram are refused at their count, not after
  reading them all (each tiny item is a Python object: that made such a datagram cost 33-112 ms);
- the NatNet SDK's own limits (NatNetTypes.h: MAX_MARKERSETS 1000, MAX_RIGIDBODIES 1000,
  MAX_SKELETONS 100, MAX_SKELRIGIDBODIES 200, MAX_LABELED_MARKERS 1000, MAX_DEVICES 32,
  MAX_ANALOG_CHANNELS 32, MAX_ANALOG_SUBFRAMES 30, MAX_MODELS 2000 descriptions; force plates 32;
  1000 where the SDK has none): Motive never sends more than its own client can hold.
Runs of plain numbers (markers) and of strings (marker names) are read in one call each.
"""

import functools
import struct

from .types import (
    MESSAGE_NAMES, NAME_FIELD, NAT_CONNECT, NAT_DISCONNECT, NAT_DISCONNECTBYTIMEOUT,
    NAT_DISCOVERY, NAT_ECHOREQUEST, NAT_ECHORESPONSE, NAT_FRAMEOFDATA, NAT_KEEPALIVE,
    NAT_MESSAGESTRING, NAT_MODELDEF, NAT_REQUEST, NAT_REQUEST_FRAMEOFDATA,
    NAT_REQUEST_MODELDEF, NAT_RESPONSE, NAT_SERVERINFO, NAT_UNRECOGNIZED_REQUEST,
    DESC_ASSET, DESC_CAMERA, DESC_DEVICE, DESC_FORCEPLATE, DESC_MARKERSET,
    DESC_RIGIDBODY, DESC_SKELETON,
    AnalogDevice, Asset, AssetDescription, AssetMarker, AssetMarkerDescription,
    AssetRigidBody, CameraDescription, ConnectRequest, DeviceDescription,
    Disconnect, DisconnectByTimeout, DiscoveryRequest, EchoRequest, EchoResponse,
    ForcePlateDescription, Frame, KeepAlive, LabeledMarker, MarkerSet,
    MarkerSetDescription, MessageString, ModelDefs, NatNetError, Request,
    RequestFrameOfData, RequestModelDef, Response, RigidBody, RigidBodyDescription,
    RigidBodyMarker, RigidBodyMarkerDescription, ServerInfo, Skeleton,
    SkeletonDescription, UnknownDescription, UnrecognizedRequest, natnet_version,
)

__all__ = ["parse_packet", "try_parse_packet", "peek_message_id"]

_I32 = struct.Struct("<i")
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_F32 = struct.Struct("<f")
_F64 = struct.Struct("<d")
_VEC3 = struct.Struct("<3f")
_QUAT = struct.Struct("<4f")
_RB_POSE = struct.Struct("<i7f")  # id, x, y, z, qx, qy, qz, qw
_RB_3 = struct.Struct("<i7ffH")  # 3.0+: the pose, mean error, params in one read (the relay's hot path)
_TAIL_3 = struct.Struct("<IIdQQQHI")  # 3.0-4.0: timecode, sub, timestamp, 3 ticks, params, eod
_TAIL_41 = struct.Struct("<IIdQQQIIHI")  # 4.1+: ... and the precision timestamp before params
_LABELED = struct.Struct("<i4f")  # id, x, y, z, size
_ASSET_RB = struct.Struct("<i7ffH")
_ASSET_MARKER = struct.Struct("<i4fHf")
_HEADER = struct.Struct("<HH")
_SENDER_TAIL = struct.Struct("<4B4B")
_SERVER_EXTRA = struct.Struct("<QH?4B")
_CONNECT_OPTIONS = struct.Struct("<?4B")  # NatNet 4: subscribed data only, bitstream version

# the NatNet SDK's limits (NatNetTypes.h), so one datagram's parse stays cheap (module docstring)
MAX_MARKERSETS = 1000
MAX_RIGIDBODIES = 1000
MAX_SKELETONS = 100
MAX_SKELRIGIDBODIES = 200
MAX_ASSETS = 1000  # the SDK names none
MAX_LABELED_MARKERS = 1000
MAX_FORCEPLATES = 32
MAX_DEVICES = 32
MAX_ANALOG_CHANNELS = 32
MAX_ANALOG_SUBFRAMES = 30
MAX_MODELS = 2000
MAX_NAMES = 1000  # marker names in one description; the SDK names none
MAX_ITEMS = 10000  # items counted in one datagram (a run of marker positions is one item)


class _Reader:
    """Bounds-checked little-endian reads over data[pos:end]."""

    __slots__ = ("data", "pos", "end", "what", "items")

    def __init__(self, data: bytes, pos: int, end: int, what: str):
        self.data, self.pos, self.end, self.what = data, pos, end, what
        self.items = 0  # counted so far: each costs a Python object or more

    def fail(self, reason: str, at=None):
        raise NatNetError(f"{self.what}: {reason} at offset {self.pos if at is None else at}")

    def left(self) -> int:
        return self.end - self.pos

    def unpack(self, st: struct.Struct, field: str) -> tuple:
        if self.end - self.pos < st.size:
            self.fail(f"truncated reading {field} (need {st.size} bytes, {self.end - self.pos} left)")
        v = st.unpack_from(self.data, self.pos)
        self.pos += st.size
        return v

    def one(self, st: struct.Struct, field: str):
        return self.unpack(st, field)[0]

    def count(self, field: str, min_item_size: int, limit=None, reserve: int = 0, run=False) -> int:
        """A count of items of at least min_item_size bytes each, followed by at least reserve
        bytes (the rest of the message): refused if they cannot fit, exceed limit, or take the
        datagram past MAX_ITEMS (run: plain numbers read in one call, one item in all)."""
        at = self.pos
        n = self.one(_I32, field + " count")
        left = self.end - self.pos
        if n < 0 or n * min_item_size > left - reserve:
            need = " and the %d bytes the rest needs" % reserve if reserve and n >= 0 else ""
            self.fail(f"implausible {field} count {n} ({left} bytes left for them{need})", at)
        if limit is not None and n > limit:
            self.fail(f"{field} count {n} is past the NatNet limit of {limit}", at)
        self.items += 1 if run else n
        if self.items > MAX_ITEMS:
            self.fail(f"more than {MAX_ITEMS} items in one datagram ({field} count {n})", at)
        return n

    def cstrings(self, n: int, field: str) -> list:
        """n NUL-terminated strings (a loop of bytes.find: no per-string method call)."""
        data, pos, end, find = self.data, self.pos, self.end, self.data.find
        raw = []
        for _ in range(n):
            nul = find(b"\0", pos, end)
            if nul < 0:
                self.pos = pos
                self.fail(f"unterminated string for {field} ({len(raw)} of {n})")
            raw.append(data[pos:nul])
            pos = nul + 1
        self.pos = pos
        return [b.decode("utf-8", "surrogateescape") for b in raw]

    def floats(self, n: int, field: str) -> tuple:
        return self.unpack(struct.Struct("<%df" % n), field) if n else ()

    def ints(self, n: int, field: str) -> tuple:
        return self.unpack(struct.Struct("<%di" % n), field) if n else ()

    def raw(self, n: int, field: str) -> bytes:
        if n < 0 or self.end - self.pos < n:
            self.fail(f"truncated reading {field} (need {n} bytes, {self.end - self.pos} left)")
        v = self.data[self.pos:self.pos + n]
        self.pos += n
        return v

    def cstring(self, field: str) -> str:
        nul = self.data.find(b"\0", self.pos, self.end)
        if nul < 0:
            self.fail(f"unterminated string for {field}")
        s = self.data[self.pos:nul].decode("utf-8", "surrogateescape")
        self.pos = nul + 1
        return s

    def cstring_or_rest(self, field: str) -> tuple:
        """(text up to the first NUL, bytes after it); no NUL: the rest is text."""
        nul = self.data.find(b"\0", self.pos, self.end)
        if nul < 0:
            text, tail = self.data[self.pos:self.end], b""
        else:
            text, tail = self.data[self.pos:nul], self.data[nul + 1:self.end]
        self.pos = self.end
        return text.decode("utf-8", "surrogateescape"), tail

    def fixed_name(self, field: str) -> str:
        raw = self.raw(NAME_FIELD, field)
        return raw.split(b"\0", 1)[0].decode("utf-8", "surrogateescape")


def _triples(flat) -> list:
    return [tuple(flat[i:i + 3]) for i in range(0, len(flat), 3)]


# --- frame of data -------------------------------------------------------------
def _section(r: _Reader, sized: bool, label: str, min_item: int, item, limit=None, reserve=0,
             bulk=None) -> list:
    """A counted section: item(k) per item, or bulk(n) for all n at once. reserve: the least
    the message needs after the section."""
    n = r.count(label, min_item, limit, reserve + (4 if sized else 0), run=bulk is not None)
    if sized:
        at = r.pos
        nbytes = r.one(_I32, label + " byte size")
        if nbytes < 0 or nbytes > r.left():
            r.fail(f"{label} byte size {nbytes} exceeds the {r.left()} bytes left", at)
        start = r.pos
    out = bulk(n) if bulk is not None else [item(k) for k in range(n)]
    if sized and r.pos - start != nbytes:
        r.fail(f"{label} section is {r.pos - start} bytes but its size prefix says {nbytes}", start)
    return out


def _rigid_body(r: _Reader, v: tuple, label, reserve: int = 0) -> RigidBody:
    """label: its name in errors, or a callable giving it (formatted only for an error)."""
    if v >= (3, 0) and r.end - r.pos >= _RB_3.size:  # every field in one read
        rid, x, y, z, qx, qy, qz, qw, err, params = _RB_3.unpack_from(r.data, r.pos)
        r.pos += _RB_3.size
        return RigidBody(rid, (x, y, z), (qx, qy, qz, qw), err, params, None)
    if callable(label):
        label = label()
    rid, x, y, z, qx, qy, qz, qw = r.unpack(_RB_POSE, label)
    markers = None
    if v < (3, 0):
        n = r.count(label + " marker", 20, reserve=reserve, run=True)
        pos = _triples(r.floats(3 * n, label + " marker positions"))
        ids = r.ints(n, label + " marker ids")
        sizes = r.floats(n, label + " marker sizes")
        markers = [RigidBodyMarker(p, i, s) for p, i, s in zip(pos, ids, sizes)]
    err = r.one(_F32, label + " mean error")
    params = r.one(_U16, label + " params") if v >= (2, 6) else None
    return RigidBody(rid, (x, y, z), (qx, qy, qz, qw), err, params, markers)


def _labeled_marker(r: _Reader, v: tuple) -> LabeledMarker:
    mid, x, y, z, size = r.unpack(_LABELED, "labeled marker")
    params = r.one(_U16, "labeled marker params") if v >= (2, 6) else None
    residual = r.one(_F32, "labeled marker residual") if v >= (3, 0) else None
    return LabeledMarker(mid, (x, y, z), size, params, residual)


def _analog(r: _Reader, label: str, reserve: int = 0) -> AnalogDevice:
    did = r.one(_I32, label + " id")
    channels = []
    for _ in range(r.count(label + " channel", 4, MAX_ANALOG_CHANNELS, reserve)):
        n = r.count(label + " sample", 4, MAX_ANALOG_SUBFRAMES, reserve, run=True)
        channels.append(list(r.floats(n, label + " samples")))
    return AnalogDevice(did, channels)


def _asset(r: _Reader, reserve: int = 0) -> Asset:
    aid = r.one(_I32, "asset id")
    rbs = []
    for _ in range(r.count("asset rigid body", _ASSET_RB.size, MAX_RIGIDBODIES, reserve)):
        i, x, y, z, qx, qy, qz, qw, err, params = r.unpack(_ASSET_RB, "asset rigid body")
        rbs.append(AssetRigidBody(i, (x, y, z), (qx, qy, qz, qw), err, params))
    markers = []
    for _ in range(r.count("asset marker", _ASSET_MARKER.size, MAX_LABELED_MARKERS, reserve)):
        i, x, y, z, size, params, residual = r.unpack(_ASSET_MARKER, "asset marker")
        markers.append(AssetMarker(i, (x, y, z), size, params, residual))
    return Asset(aid, rbs, markers)


@functools.lru_cache(maxsize=64)
def _frame_reserves(v: tuple) -> tuple:
    """The least a frame of version v needs after each of its sections (their counts, byte
    sizes from 4.1, and the fixed tail), in the order of the sections present in v."""
    sized = v >= (4, 1)
    present = [True, True, True, v >= (2, 1), v >= (4, 1), v >= (2, 3), v >= (2, 9), v >= (2, 11)]
    tail = ((4 if v < (3, 0) else 0) + 8 + (8 if v >= (2, 7) else 4 if v >= (2, 6) else 0)
            + (24 if v >= (3, 0) else 0) + (8 if v >= (4, 1) else 0) + (2 if v >= (2, 6) else 0) + 4)
    out = []
    n = sum(present)
    for k in range(n):
        out.append(tail + (n - 1 - k) * (8 if sized else 4))
    return tuple(out)


def _parse_frame(r: _Reader, v: tuple) -> Frame:
    sized = v >= (4, 1)
    f = Frame(frame_number=r.one(_I32, "frame number"))
    reserves = iter(_frame_reserves(v))

    res = next(reserves)

    def marker_set(_):
        name = r.cstring("marker set name")
        n = r.count("marker set marker", 12, reserve=res, run=True)
        return MarkerSet(name, _triples(r.floats(3 * n, "marker set markers")))

    f.marker_sets = _section(r, sized, "marker set", 5, marker_set, MAX_MARKERSETS, res)
    f.unlabeled_markers = _section(r, sized, "other marker", 12, None, reserve=next(reserves),
                                   bulk=lambda n: _triples(r.floats(3 * n, "other markers")))
    res = next(reserves)
    f.rigid_bodies = _section(r, sized, "rigid body", 32,
                              lambda k: _rigid_body(r, v, lambda: "rigid body %d" % k, res), MAX_RIGIDBODIES, res)
    if v >= (2, 1):
        res_sk = next(reserves)

        def skeleton(k):
            sid = r.one(_I32, "skeleton id")
            n = r.count("skeleton rigid body", 32, MAX_SKELRIGIDBODIES, res_sk)
            return Skeleton(sid, [_rigid_body(r, v, "skeleton %d bone %d" % (k, j), res_sk) for j in range(n)])
        f.skeletons = _section(r, sized, "skeleton", 8, skeleton, MAX_SKELETONS, res_sk)
    if v >= (4, 1):
        res_as = next(reserves)
        f.assets = _section(r, sized, "asset", 12, lambda _: _asset(r, res_as), MAX_ASSETS, res_as)
    if v >= (2, 3):
        f.labeled_markers = _section(r, sized, "labeled marker", _LABELED.size,
                                     lambda _: _labeled_marker(r, v), MAX_LABELED_MARKERS, next(reserves))
    if v >= (2, 9):
        res_fp = next(reserves)
        f.force_plates = _section(r, sized, "force plate", 8, lambda _: _analog(r, "force plate", res_fp),
                                  MAX_FORCEPLATES, res_fp)
    if v >= (2, 11):
        res_dv = next(reserves)
        f.devices = _section(r, sized, "device", 8, lambda _: _analog(r, "device", res_dv), MAX_DEVICES, res_dv)

    tail = _TAIL_41 if v >= (4, 1) else _TAIL_3
    if v >= (3, 0) and r.end - r.pos >= tail.size:  # the fixed tail in one read (the slow path names a short one)
        t = tail.unpack_from(r.data, r.pos)
        r.pos += tail.size
        (f.timecode, f.timecode_sub, f.timestamp, f.camera_mid_exposure_timestamp,
         f.camera_data_received_timestamp, f.transmit_timestamp) = t[:6]
        if tail is _TAIL_41:
            f.precision_timestamp_secs, f.precision_timestamp_frac_secs = t[6:8]
        f.params, f.eod = t[-2:]
        return f
    if v < (3, 0):
        f.latency = r.one(_F32, "latency")
    f.timecode = r.one(_U32, "timecode")
    f.timecode_sub = r.one(_U32, "timecode sub")
    if v >= (2, 7):
        f.timestamp = r.one(_F64, "timestamp")
    elif v >= (2, 6):
        f.timestamp = r.one(_F32, "timestamp")
    if v >= (3, 0):
        f.camera_mid_exposure_timestamp = r.one(_U64, "camera mid-exposure timestamp")
        f.camera_data_received_timestamp = r.one(_U64, "camera data received timestamp")
        f.transmit_timestamp = r.one(_U64, "transmit timestamp")
    if v >= (4, 1):
        f.precision_timestamp_secs = r.one(_U32, "precision timestamp secs")
        f.precision_timestamp_frac_secs = r.one(_U32, "precision timestamp frac secs")
    f.params = r.one(_U16, "frame params") if v >= (2, 6) else None
    f.eod = r.one(_U32, "end-of-data tag")
    return f


# --- model definitions ---------------------------------------------------------
def _rigid_body_description(r: _Reader, v: tuple) -> RigidBodyDescription:
    name = r.cstring("rigid body name")
    rid = r.one(_I32, "rigid body id")
    parent = r.one(_I32, "rigid body parent id")
    offset = r.unpack(_VEC3, "rigid body offset")
    orientation = r.unpack(_QUAT, "rigid body orientation") if v >= (4, 2) else None
    markers = None
    if v >= (3, 0):
        n = r.count("rigid body marker", 16, MAX_NAMES)
        offsets = _triples(r.floats(3 * n, "rigid body marker offsets"))
        labels = r.ints(n, "rigid body marker active labels")
        names = r.cstrings(n, "rigid body marker name") if v >= (4, 0) else [None] * n
        markers = [RigidBodyMarkerDescription(o, a, nm) for o, a, nm in zip(offsets, labels, names)]
    return RigidBodyDescription(name, rid, parent, offset, orientation, markers)


def _marker_set_description(r, v):
    name = r.cstring("marker set name")
    n = r.count("marker set marker name", 1, MAX_NAMES)
    return MarkerSetDescription(name, r.cstrings(n, "marker name"))


def _skeleton_description(r, v):
    name = r.cstring("skeleton name")
    sid = r.one(_I32, "skeleton id")
    n = r.count("skeleton bone", 21, MAX_SKELRIGIDBODIES)
    return SkeletonDescription(name, sid, [_rigid_body_description(r, v) for _ in range(n)])


def _force_plate_description(r, v):
    fid = r.one(_I32, "force plate id")
    serial = r.cstring("force plate serial number")
    width = r.one(_F32, "force plate width")
    length = r.one(_F32, "force plate length")
    origin = r.unpack(_VEC3, "force plate origin")
    cal = r.floats(144, "force plate calibration matrix")
    corners = r.floats(12, "force plate corners")
    plate_type = r.one(_I32, "force plate type")
    data_type = r.one(_I32, "force plate channel data type")
    n = r.count("force plate channel name", 1, MAX_ANALOG_CHANNELS)
    names = r.cstrings(n, "force plate channel name")
    return ForcePlateDescription(fid, serial, width, length, origin,
                                 tuple(tuple(cal[i:i + 12]) for i in range(0, 144, 12)),
                                 tuple(_triples(corners)), plate_type, data_type, names)


def _device_description(r, v):
    did = r.one(_I32, "device id")
    name = r.cstring("device name")
    serial = r.cstring("device serial number")
    dtype = r.one(_I32, "device type")
    data_type = r.one(_I32, "device channel data type")
    n = r.count("device channel name", 1, MAX_ANALOG_CHANNELS)
    return DeviceDescription(did, name, serial, dtype, data_type, r.cstrings(n, "device channel name"))


def _camera_description(r, v):
    name = r.cstring("camera name")
    return CameraDescription(name, r.unpack(_VEC3, "camera position"),
                             r.unpack(_QUAT, "camera orientation"))


def _asset_description(r, v):
    name = r.cstring("asset name")
    atype = r.one(_I32, "asset type")
    aid = r.one(_I32, "asset id")
    rbs = [_rigid_body_description(r, v) for _ in range(r.count("asset rigid body", 21, MAX_RIGIDBODIES))]
    markers = []
    for _ in range(r.count("asset marker", 23, MAX_LABELED_MARKERS)):
        mname = r.cstring("asset marker name")
        mid = r.one(_I32, "asset marker id")
        pos = r.unpack(_VEC3, "asset marker position")
        size = r.one(_F32, "asset marker size")
        params = r.one(_U16, "asset marker params")
        markers.append(AssetMarkerDescription(mname, mid, pos, size, params))
    return AssetDescription(name, atype, aid, rbs, markers)


_DESCRIPTION_PARSERS = {
    DESC_MARKERSET: _marker_set_description,
    DESC_RIGIDBODY: _rigid_body_description,
    DESC_SKELETON: _skeleton_description,
    DESC_FORCEPLATE: _force_plate_description,
    DESC_DEVICE: _device_description,
    DESC_CAMERA: _camera_description,
    DESC_ASSET: _asset_description,
}


def _parse_modeldef(r: _Reader, v: tuple) -> ModelDefs:
    sized = v >= (4, 1)
    descriptions = []
    for k in range(r.count("description", 8 if sized else 4, MAX_MODELS)):
        at = r.pos
        dtype = r.one(_I32, "description %d type" % k)
        if sized:
            nbytes = r.one(_I32, "description %d byte size" % k)
            if nbytes < 0 or nbytes > r.left():
                r.fail(f"description {k} byte size {nbytes} exceeds the {r.left()} bytes left", at + 4)
            start = r.pos
        parser = _DESCRIPTION_PARSERS.get(dtype)
        if parser is None:
            if not sized:
                r.fail(f"unknown description type {dtype}", at)
            descriptions.append(UnknownDescription(dtype, r.raw(nbytes, "description %d" % k)))
            continue
        descriptions.append(parser(r, v))
        if sized and r.pos - start != nbytes:
            r.fail(f"description {k} is {r.pos - start} bytes but its size prefix says {nbytes}", start)
    return ModelDefs(descriptions)


# --- command-channel messages ----------------------------------------------------
def _parse_sender_request(cls):
    def parse(r: _Reader, v):
        name = r.fixed_name("sender name")
        b = r.unpack(_SENDER_TAIL, "sender versions")
        msg = cls(name, tuple(b[:4]), tuple(b[4:]))
        if r.left() >= _CONNECT_OPTIONS.size:
            opts = r.unpack(_CONNECT_OPTIONS, "connection options")
            msg.subscribed_data_only, msg.bitstream_version = opts[0], tuple(opts[1:])
        msg.tail = r.raw(r.left(), "tail")
        return msg
    return parse


def _parse_serverinfo(r: _Reader, v) -> ServerInfo:
    name = r.fixed_name("application name")
    b = r.unpack(_SENDER_TAIL, "versions")
    info = ServerInfo(name, tuple(b[:4]), tuple(b[4:]))
    if r.left():
        if r.left() != _SERVER_EXTRA.size:
            r.fail(f"expected 0 or {_SERVER_EXTRA.size} bytes after the sender block, got {r.left()}")
        clock, port, multicast, a, b2, c, d = r.unpack(_SERVER_EXTRA, "server details")
        info.high_res_clock_frequency = clock
        info.data_port = port
        info.is_multicast = multicast
        info.multicast_address = "%d.%d.%d.%d" % (a, b2, c, d)
    return info


def _parse_request(r, v):
    return Request(*r.cstring_or_rest("command"))


def _parse_message_string(r, v):
    return MessageString(*r.cstring_or_rest("text"))


def _raw_payload(cls):
    return lambda r, v: cls(r.raw(r.left(), "payload"))


def _parse_echo_request(r, v):
    return EchoRequest(r.one(_U64, "timestamp"))


def _parse_echo_response(r, v):
    return EchoResponse(r.one(_U64, "request timestamp"), r.one(_U64, "server timestamp"))


# message id -> (parser, needs version)
_PARSERS = {
    NAT_CONNECT: (_parse_sender_request(ConnectRequest), False),
    NAT_DISCOVERY: (_parse_sender_request(DiscoveryRequest), False),
    NAT_SERVERINFO: (_parse_serverinfo, False),
    NAT_REQUEST: (_parse_request, False),
    NAT_RESPONSE: (_raw_payload(Response), False),
    NAT_REQUEST_MODELDEF: (_raw_payload(RequestModelDef), False),
    NAT_MODELDEF: (_parse_modeldef, True),
    NAT_REQUEST_FRAMEOFDATA: (_raw_payload(RequestFrameOfData), False),
    NAT_FRAMEOFDATA: (_parse_frame, True),
    NAT_MESSAGESTRING: (_parse_message_string, False),
    NAT_DISCONNECT: (_raw_payload(Disconnect), False),
    NAT_KEEPALIVE: (_raw_payload(KeepAlive), False),
    NAT_DISCONNECTBYTIMEOUT: (_raw_payload(DisconnectByTimeout), False),
    NAT_ECHOREQUEST: (_parse_echo_request, False),
    NAT_ECHORESPONSE: (_parse_echo_response, False),
    NAT_UNRECOGNIZED_REQUEST: (_raw_payload(UnrecognizedRequest), False),
}


def peek_message_id(data) -> int:
    """The message id of a packet (first two bytes), or -1 if it is too short."""
    return _U16.unpack_from(data)[0] if len(data) >= 2 else -1


def parse_packet(data, version):
    """Parse one NatNet UDP payload into a message object.

    ``version`` is the server's NatNet version, ``(major, minor)`` or a longer
    tuple, e.g. ``server_info.version``; it is needed for frames and model
    definitions and may be None for the command-channel messages.
    Bytes beyond the header's payload length are ignored (the SDK's Python
    client sends a NUL past it); inside it every byte must be accounted for.
    Raises NatNetError, and nothing else, for anything malformed.
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise NatNetError(f"packet: expected bytes, got {type(data).__name__} at offset 0")
    data = bytes(data)
    if len(data) < _HEADER.size:
        raise NatNetError(f"packet: {len(data)} bytes, shorter than the 4-byte header, at offset 0")
    mid, nbytes = _HEADER.unpack_from(data)
    entry = _PARSERS.get(mid)
    if entry is None:
        raise NatNetError(f"packet: unknown message id {mid} at offset 0")
    name = MESSAGE_NAMES[mid]
    parser, needs_version = entry
    v = None
    if needs_version:
        if version is None:
            raise NatNetError(f"{name}: the layout depends on the NatNet version; none given (offset 0)")
        v = natnet_version(version)
        name = "%s (NatNet %d.%d)" % (name, v[0], v[1])
    if len(data) - 4 < nbytes:
        raise NatNetError(f"{name}: truncated: header says {nbytes} payload bytes, "
                          f"{len(data) - 4} present (offset {len(data)})")
    r = _Reader(data, 4, 4 + nbytes, name)
    try:
        msg = parser(r, v)
    except NatNetError:
        raise
    except Exception as exc:  # defensive: the contract is "NatNetError only"
        raise NatNetError(f"{name}: malformed ({type(exc).__name__}: {exc}) at offset {r.pos}") from exc
    if r.pos != r.end:
        r.fail(f"{r.end - r.pos} unexpected trailing bytes")
    return msg


def try_parse_packet(data, version):
    """Like parse_packet but never raises: returns ``(message, None)`` or ``(None, error)``."""
    try:
        return parse_packet(data, version), None
    except NatNetError as exc:
        return None, exc
