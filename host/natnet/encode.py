"""NatNet packet encoder: message objects -> bytes, for the server ("fake Motive") side.

Mirror image of host/natnet/parse.py: ``parse_packet(encode_packet(m, v), v) == m``
for every message whose floats are float32 values and whose fields fit
version ``v`` (see natnet_types for what each version carries). Real Motive
packets re-encode to the original bytes (except the uninitialised padding
Motive leaves after the NUL of a sender block's 256-byte name field, which is
written as zeros here).
"""

import functools
import struct

from .types import (
    MAX_PAYLOAD, MESSAGE_NAMES, NAME_FIELD,
    AssetDescription, CameraDescription, ConnectRequest, DeviceDescription,
    Disconnect, DisconnectByTimeout, DiscoveryRequest, EchoRequest, EchoResponse,
    ForcePlateDescription, Frame, KeepAlive, MarkerSetDescription, MessageString,
    ModelDefs, NatNetError, Request, RequestFrameOfData, RequestModelDef, Response,
    RigidBodyDescription, ServerInfo, SkeletonDescription, UnknownDescription,
    UnrecognizedRequest, natnet_version,
)

__all__ = [
    "encode_packet", "encode_frame", "encode_modeldef", "encode_serverinfo",
    "encode_connect", "encode_discovery", "encode_request", "encode_response",
    "encode_message_string", "encode_echo_request", "encode_echo_response",
    "encode_request_modeldef", "encode_request_frame", "encode_keepalive",
    "encode_disconnect", "encode_unrecognized_request",
]


class _Writer:
    __slots__ = ("buf", "what")

    def __init__(self, what: str):
        self.buf = bytearray()
        self.what = what

    def pack(self, fmt: str, *values, field: str = "value"):
        try:
            self.buf += struct.pack(fmt, *values)
        except (struct.error, TypeError, ValueError, OverflowError) as exc:
            raise NatNetError(f"{self.what}: cannot encode {field} {values!r} ({exc}) "
                              f"at offset {len(self.buf) + 4}") from None

    def vec(self, values, n: int, field: str):
        if values is None:
            values = (0.0,) * n
        if len(values) != n:
            raise NatNetError(f"{self.what}: {field} needs {n} numbers, got {len(values)} "
                              f"at offset {len(self.buf) + 4}")
        self.pack("<%df" % n, *values, field=field)

    def cstring(self, text, field: str):
        raw = (text or "").encode("utf-8", "surrogateescape")
        if b"\0" in raw:
            raise NatNetError(f"{self.what}: {field} {text!r} contains a NUL at offset {len(self.buf) + 4}")
        self.buf += raw + b"\0"

    def fixed_name(self, text, field: str):
        raw = (text or "").encode("utf-8", "surrogateescape")
        if len(raw) >= NAME_FIELD or b"\0" in raw:
            raise NatNetError(f"{self.what}: {field} must be under {NAME_FIELD} bytes without NUL "
                              f"(offset {len(self.buf) + 4})")
        self.buf += raw.ljust(NAME_FIELD, b"\0")

    def section(self, items, sized: bool, write_item):
        """A count, (4.1+) a byte size, then the items."""
        self.pack("<i", len(items), field="count")
        if sized:
            at = len(self.buf)
            self.buf += b"\0\0\0\0"
        for k, item in enumerate(items):
            write_item(k, item)
        if sized:
            struct.pack_into("<i", self.buf, at, len(self.buf) - at - 4)


def _encoder(fn):
    """Public encoders raise NatNetError, not TypeError & co., for unencodable input."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except NatNetError:
            raise
        except (TypeError, ValueError, AttributeError, IndexError, OverflowError, struct.error) as exc:
            raise NatNetError(f"{fn.__name__}: cannot encode ({type(exc).__name__}: {exc}) "
                              f"at offset 0") from exc
    return wrapper


def _finish(message_id: int, body) -> bytes:
    if len(body) > MAX_PAYLOAD:
        raise NatNetError(f"{MESSAGE_NAMES[message_id]}: payload of {len(body)} bytes exceeds "
                          f"the {MAX_PAYLOAD}-byte limit of the header (offset 2)")
    return struct.pack("<HH", message_id, len(body)) + bytes(body)


def _zero(v):
    return 0 if v is None else v


# --- frame of data ---------------------------------------------------------------
def _rigid_body(w: _Writer, v: tuple, rb, label: str):
    w.pack("<i", rb.id, field=label + " id")
    w.vec(rb.position, 3, label + " position")
    w.vec(rb.orientation, 4, label + " orientation")
    if v < (3, 0):
        markers = rb.markers or []
        w.pack("<i", len(markers), field=label + " marker count")
        for m in markers:
            w.vec(m.position, 3, label + " marker position")
        for m in markers:
            w.pack("<i", m.id, field=label + " marker id")
        for m in markers:
            w.pack("<f", m.size, field=label + " marker size")
    w.pack("<f", _zero(rb.mean_error), field=label + " mean error")
    if v >= (2, 6):
        w.pack("<H", _zero(rb.params), field=label + " params")


def _analog(w: _Writer, dev, label: str):
    w.pack("<ii", dev.id, len(dev.channels), field=label)
    for samples in dev.channels:
        w.pack("<i%df" % len(samples), len(samples), *samples, field=label + " samples")


@_encoder
def encode_frame(frame: Frame, version) -> bytes:
    """NAT_FRAMEOFDATA for the given NatNet version."""
    v = natnet_version(version)
    sized = v >= (4, 1)
    w = _Writer("NAT_FRAMEOFDATA (NatNet %d.%d)" % v)
    w.pack("<i", frame.frame_number, field="frame number")

    def marker_set(_, ms):
        w.cstring(ms.name, "marker set name")
        w.pack("<i", len(ms.markers), field="marker set count")
        for p in ms.markers:
            w.vec(p, 3, "marker set marker")

    w.section(frame.marker_sets, sized, marker_set)
    w.section(frame.unlabeled_markers, sized, lambda _, p: w.vec(p, 3, "other marker"))
    w.section(frame.rigid_bodies, sized, lambda k, rb: _rigid_body(w, v, rb, "rigid body %d" % k))
    if v >= (2, 1):
        def skeleton(k, sk):
            w.pack("<ii", sk.id, len(sk.rigid_bodies), field="skeleton %d" % k)
            for j, rb in enumerate(sk.rigid_bodies):
                _rigid_body(w, v, rb, "skeleton %d bone %d" % (k, j))
        w.section(frame.skeletons, sized, skeleton)
    if v >= (4, 1):
        def asset(k, a):
            w.pack("<ii", a.id, len(a.rigid_bodies), field="asset %d" % k)
            for rb in a.rigid_bodies:
                w.pack("<i", rb.id, field="asset rigid body id")
                w.vec(rb.position, 3, "asset rigid body position")
                w.vec(rb.orientation, 4, "asset rigid body orientation")
                w.pack("<fH", rb.mean_error, rb.params, field="asset rigid body")
            w.pack("<i", len(a.markers), field="asset marker count")
            for m in a.markers:
                w.pack("<i", m.id, field="asset marker id")
                w.vec(m.position, 3, "asset marker position")
                w.pack("<fHf", m.size, m.params, m.residual, field="asset marker")
        w.section(frame.assets, sized, asset)
    if v >= (2, 3):
        def labeled(_, m):
            w.pack("<i", m.id, field="labeled marker id")
            w.vec(m.position, 3, "labeled marker position")
            w.pack("<f", m.size, field="labeled marker size")
            if v >= (2, 6):
                w.pack("<H", _zero(m.params), field="labeled marker params")
            if v >= (3, 0):
                w.pack("<f", _zero(m.residual), field="labeled marker residual")
        w.section(frame.labeled_markers, sized, labeled)
    if v >= (2, 9):
        w.section(frame.force_plates, sized, lambda k, d: _analog(w, d, "force plate %d" % k))
    if v >= (2, 11):
        w.section(frame.devices, sized, lambda k, d: _analog(w, d, "device %d" % k))

    if v < (3, 0):
        w.pack("<f", _zero(frame.latency), field="latency")
    w.pack("<II", frame.timecode, frame.timecode_sub, field="timecode")
    if v >= (2, 7):
        w.pack("<d", _zero(frame.timestamp), field="timestamp")
    elif v >= (2, 6):
        w.pack("<f", _zero(frame.timestamp), field="timestamp")
    if v >= (3, 0):
        w.pack("<QQQ", _zero(frame.camera_mid_exposure_timestamp),
               _zero(frame.camera_data_received_timestamp), _zero(frame.transmit_timestamp),
               field="high-resolution timestamps")
    if v >= (4, 1):
        w.pack("<II", _zero(frame.precision_timestamp_secs),
               _zero(frame.precision_timestamp_frac_secs), field="precision timestamp")
    if v >= (2, 6):
        w.pack("<H", _zero(frame.params), field="frame params")
    w.pack("<I", frame.eod, field="end-of-data tag")
    return _finish(Frame.MESSAGE_ID, w.buf)


# --- model definitions -------------------------------------------------------------
def _rigid_body_description(w: _Writer, v: tuple, d: RigidBodyDescription):
    w.cstring(d.name, "rigid body name")
    w.pack("<ii", d.id, d.parent_id, field="rigid body id / parent id")
    w.vec(d.offset, 3, "rigid body offset")
    if v >= (4, 2):
        w.vec(d.orientation if d.orientation is not None else (0.0, 0.0, 0.0, 1.0), 4,
              "rigid body orientation")
    if v >= (3, 0):
        markers = d.markers or []
        w.pack("<i", len(markers), field="rigid body marker count")
        for m in markers:
            w.vec(m.offset, 3, "rigid body marker offset")
        for m in markers:
            w.pack("<i", m.active_label, field="rigid body marker active label")
        if v >= (4, 0):
            for m in markers:
                w.cstring(m.name, "rigid body marker name")


def _description(w: _Writer, v: tuple, d):
    if isinstance(d, MarkerSetDescription):
        w.cstring(d.name, "marker set name")
        w.pack("<i", len(d.marker_names), field="marker name count")
        for n in d.marker_names:
            w.cstring(n, "marker name")
    elif isinstance(d, RigidBodyDescription):
        _rigid_body_description(w, v, d)
    elif isinstance(d, SkeletonDescription):
        w.cstring(d.name, "skeleton name")
        w.pack("<ii", d.id, len(d.rigid_bodies), field="skeleton")
        for rb in d.rigid_bodies:
            _rigid_body_description(w, v, rb)
    elif isinstance(d, ForcePlateDescription):
        w.pack("<i", d.id, field="force plate id")
        w.cstring(d.serial_number, "force plate serial number")
        w.pack("<ff", d.width, d.length, field="force plate size")
        w.vec(d.origin, 3, "force plate origin")
        w.vec([x for row in d.calibration_matrix for x in row], 144, "force plate calibration matrix")
        w.vec([x for c in d.corners for x in c], 12, "force plate corners")
        w.pack("<iii", d.plate_type, d.channel_data_type, len(d.channel_names), field="force plate")
        for n in d.channel_names:
            w.cstring(n, "force plate channel name")
    elif isinstance(d, DeviceDescription):
        w.pack("<i", d.id, field="device id")
        w.cstring(d.name, "device name")
        w.cstring(d.serial_number, "device serial number")
        w.pack("<iii", d.device_type, d.channel_data_type, len(d.channel_names), field="device")
        for n in d.channel_names:
            w.cstring(n, "device channel name")
    elif isinstance(d, CameraDescription):
        w.cstring(d.name, "camera name")
        w.vec(d.position, 3, "camera position")
        w.vec(d.orientation, 4, "camera orientation")
    elif isinstance(d, AssetDescription):
        w.cstring(d.name, "asset name")
        w.pack("<iii", d.asset_type, d.id, len(d.rigid_bodies), field="asset")
        for rb in d.rigid_bodies:
            _rigid_body_description(w, v, rb)
        w.pack("<i", len(d.markers), field="asset marker count")
        for m in d.markers:
            w.cstring(m.name, "asset marker name")
            w.pack("<i", m.id, field="asset marker id")
            w.vec(m.position, 3, "asset marker position")
            w.pack("<fH", m.size, m.params, field="asset marker")
    elif isinstance(d, UnknownDescription):
        if v < (4, 1):
            raise NatNetError(f"{w.what}: an unknown description (type {d.type}) can only be "
                              f"sent from NatNet 4.1 (offset {len(w.buf) + 4})")
        w.buf += d.data
    else:
        raise NatNetError(f"{w.what}: not a data description: {type(d).__name__} "
                          f"(offset {len(w.buf) + 4})")


@_encoder
def encode_modeldef(defs: ModelDefs, version) -> bytes:
    """NAT_MODELDEF for the given NatNet version."""
    v = natnet_version(version)
    w = _Writer("NAT_MODELDEF (NatNet %d.%d)" % v)
    w.pack("<i", len(defs.descriptions), field="description count")
    for d in defs.descriptions:
        w.pack("<i", d.type if isinstance(d, UnknownDescription) else getattr(d, "TYPE", -1),
               field="description type")
        if v >= (4, 1):
            at = len(w.buf)
            w.buf += b"\0\0\0\0"
        _description(w, v, d)
        if v >= (4, 1):
            struct.pack_into("<i", w.buf, at, len(w.buf) - at - 4)
    return _finish(ModelDefs.MESSAGE_ID, w.buf)


# --- command-channel messages ----------------------------------------------------------
def _version4(w: _Writer, ver, field: str):
    ver = tuple(ver or ())
    ver = ver + (0,) * (4 - len(ver))
    w.pack("<4B", *ver[:4], field=field)


def _sender_request(msg) -> bytes:
    w = _Writer(MESSAGE_NAMES[msg.MESSAGE_ID])
    w.fixed_name(msg.name, "sender name")
    _version4(w, msg.app_version, "app version")
    _version4(w, msg.natnet_version, "NatNet version")
    if msg.subscribed_data_only is not None or msg.bitstream_version is not None:
        w.pack("<B", 1 if msg.subscribed_data_only else 0, field="subscribed data only")
        _version4(w, msg.bitstream_version, "bitstream version")
    w.buf += msg.tail
    return _finish(msg.MESSAGE_ID, w.buf)


@_encoder
def encode_connect(msg: ConnectRequest) -> bytes:
    return _sender_request(msg)


@_encoder
def encode_discovery(msg: DiscoveryRequest) -> bytes:
    return _sender_request(msg)


@_encoder
def encode_serverinfo(info: ServerInfo) -> bytes:
    """NAT_SERVERINFO; the 3.0+ clock / data port / multicast block is sent
    when ``high_res_clock_frequency`` is set."""
    w = _Writer("NAT_SERVERINFO")
    w.fixed_name(info.app_name, "application name")
    _version4(w, info.app_version, "app version")
    _version4(w, info.natnet_version, "NatNet version")
    if info.high_res_clock_frequency is not None:
        try:
            group = [int(p) for p in (info.multicast_address or "0.0.0.0").split(".")]
        except ValueError:
            group = []
        if len(group) != 4:
            raise NatNetError(f"NAT_SERVERINFO: bad multicast address {info.multicast_address!r} "
                              f"(offset {len(w.buf) + 4})")
        w.pack("<QH?4B", info.high_res_clock_frequency, _zero(info.data_port),
               bool(info.is_multicast), *group, field="server details")
    return _finish(ServerInfo.MESSAGE_ID, w.buf)


@_encoder
def encode_request(msg: Request) -> bytes:
    w = _Writer("NAT_REQUEST")
    w.cstring(msg.command, "command")
    w.buf += msg.tail
    return _finish(Request.MESSAGE_ID, w.buf)


@_encoder
def encode_message_string(msg: MessageString) -> bytes:
    w = _Writer("NAT_MESSAGESTRING")
    w.cstring(msg.text, "text")
    w.buf += msg.tail
    return _finish(MessageString.MESSAGE_ID, w.buf)


def _raw(msg) -> bytes:
    return _finish(msg.MESSAGE_ID, bytes(msg.payload))


@_encoder
def encode_response(msg: Response) -> bytes:
    return _raw(msg)


@_encoder
def encode_request_modeldef(msg: RequestModelDef = RequestModelDef()) -> bytes:
    return _raw(msg)


@_encoder
def encode_request_frame(msg: RequestFrameOfData = RequestFrameOfData()) -> bytes:
    return _raw(msg)


@_encoder
def encode_keepalive(msg: KeepAlive = KeepAlive()) -> bytes:
    return _raw(msg)


@_encoder
def encode_disconnect(msg: Disconnect = Disconnect()) -> bytes:
    return _raw(msg)


@_encoder
def encode_unrecognized_request(msg: UnrecognizedRequest = UnrecognizedRequest()) -> bytes:
    return _raw(msg)


@_encoder
def encode_echo_request(msg: EchoRequest) -> bytes:
    w = _Writer("NAT_ECHOREQUEST")
    w.pack("<Q", msg.timestamp, field="timestamp")
    return _finish(EchoRequest.MESSAGE_ID, w.buf)


@_encoder
def encode_echo_response(msg: EchoResponse) -> bytes:
    w = _Writer("NAT_ECHORESPONSE")
    w.pack("<QQ", msg.request_timestamp, msg.server_timestamp, field="timestamps")
    return _finish(EchoResponse.MESSAGE_ID, w.buf)


_ENCODERS = {
    ConnectRequest: encode_connect,
    DiscoveryRequest: encode_discovery,
    ServerInfo: encode_serverinfo,
    Request: encode_request,
    Response: encode_response,
    MessageString: encode_message_string,
    EchoRequest: encode_echo_request,
    EchoResponse: encode_echo_response,
    RequestModelDef: _raw,
    RequestFrameOfData: _raw,
    Disconnect: _raw,
    KeepAlive: _raw,
    DisconnectByTimeout: _raw,
    UnrecognizedRequest: _raw,
}


@_encoder
def encode_packet(msg, version=None) -> bytes:
    """Encode any message; ``version`` is needed for Frame and ModelDefs."""
    if isinstance(msg, Frame):
        return encode_frame(msg, version)
    if isinstance(msg, ModelDefs):
        return encode_modeldef(msg, version)
    enc = _ENCODERS.get(type(msg))
    if enc is None:
        raise NatNetError(f"encode: not a NatNet message: {type(msg).__name__} (offset 0)")
    return enc(msg)
