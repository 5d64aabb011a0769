"""NatNet message ids, the error class, version handling and message classes.

Part of the NatNet message layer (see ``host/natnet/__init__.py``, which re-exports all
of this together with the parser and the encoders). Pure data: no sockets.

Conventions
- Vectors are tuples: positions ``(x, y, z)``, quaternions ``(qx, qy, qz, qw)``
  (NatNet order). Floats travel as float32, so a value only survives
  encode -> parse unchanged if it is representable as a float32.
- A field a given NatNet version does not carry is ``None`` after parsing
  (e.g. ``Frame.timestamp`` for 2.5, ``Frame.precision_timestamp_secs`` before
  4.1, ``RigidBody.markers`` from 3.0 on). The encoders write what the target
  version carries: fields it lacks are left out, ``None`` where it needs a
  value is written as 0.
- ``params`` fields are the raw 16-bit flag words as sent; the named flags
  (``tracking_valid``, ``occluded``, ``is_recording`` ...) are properties.
- Strings are decoded as UTF-8 with ``surrogateescape``, so any bytes Motive
  sends survive parse -> encode unchanged.
"""

import struct
from dataclasses import dataclass, field
from typing import ClassVar, Optional, Union

Vec3 = tuple  # (x, y, z)
Quat = tuple  # (qx, qy, qz, qw)
Version4 = tuple  # (major, minor, build, revision) as carried in sender blocks

# --- message ids (NatNetTypes.h) -------------------------------------------
NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_REQUEST = 2
NAT_RESPONSE = 3
NAT_REQUEST_MODELDEF = 4
NAT_MODELDEF = 5
NAT_REQUEST_FRAMEOFDATA = 6
NAT_FRAMEOFDATA = 7
NAT_MESSAGESTRING = 8
NAT_DISCONNECT = 9
NAT_KEEPALIVE = 10
NAT_DISCONNECTBYTIMEOUT = 11
NAT_ECHOREQUEST = 12
NAT_ECHORESPONSE = 13
NAT_DISCOVERY = 14
NAT_UNRECOGNIZED_REQUEST = 100

MESSAGE_NAMES = {
    NAT_CONNECT: "NAT_CONNECT",
    NAT_SERVERINFO: "NAT_SERVERINFO",
    NAT_REQUEST: "NAT_REQUEST",
    NAT_RESPONSE: "NAT_RESPONSE",
    NAT_REQUEST_MODELDEF: "NAT_REQUEST_MODELDEF",
    NAT_MODELDEF: "NAT_MODELDEF",
    NAT_REQUEST_FRAMEOFDATA: "NAT_REQUEST_FRAMEOFDATA",
    NAT_FRAMEOFDATA: "NAT_FRAMEOFDATA",
    NAT_MESSAGESTRING: "NAT_MESSAGESTRING",
    NAT_DISCONNECT: "NAT_DISCONNECT",
    NAT_KEEPALIVE: "NAT_KEEPALIVE",
    NAT_DISCONNECTBYTIMEOUT: "NAT_DISCONNECTBYTIMEOUT",
    NAT_ECHOREQUEST: "NAT_ECHOREQUEST",
    NAT_ECHORESPONSE: "NAT_ECHORESPONSE",
    NAT_DISCOVERY: "NAT_DISCOVERY",
    NAT_UNRECOGNIZED_REQUEST: "NAT_UNRECOGNIZED_REQUEST",
}

# data description types in NAT_MODELDEF
DESC_MARKERSET = 0
DESC_RIGIDBODY = 1
DESC_SKELETON = 2
DESC_FORCEPLATE = 3
DESC_DEVICE = 4
DESC_CAMERA = 5
DESC_ASSET = 6

MAX_PAYLOAD = 0xFFFF  # the header's payload length is a uint16
NAME_FIELD = 256  # fixed-size name field of sender blocks


class NatNetError(Exception):
    """A NatNet packet that cannot be parsed (or a message that cannot be encoded).

    The message is one line naming the message and the byte offset.
    """


# --- versions ----------------------------------------------------------------
SUPPORTED_VERSIONS = (
    (2, 5), (2, 6), (2, 7), (2, 8), (2, 9), (2, 10), (2, 11),
    (3, 0), (3, 1),
    (4, 0), (4, 1), (4, 2),
)


def natnet_version(version) -> tuple:
    """Normalise a NatNet version to ``(major, minor)``.

    Accepts ``(3, 0)``, ``(3, 0, 0, 0)``, ``[4, 1]``, ``"4.1"`` or ``"3.0.0.0"``;
    raises NatNetError for anything else or for a version this module does not
    know the layout of (see SUPPORTED_VERSIONS).
    """
    try:
        if isinstance(version, str):
            parts = tuple(int(p) for p in version.strip().split("."))
        else:
            parts = tuple(int(p) for p in version)
            if any(isinstance(p, bool) for p in version):
                raise TypeError
    except (TypeError, ValueError):
        raise NatNetError(f"NatNet version {version!r}: expected (major, minor[, build, revision])") from None
    if not 2 <= len(parts) <= 4:
        raise NatNetError(f"NatNet version {version!r}: expected 2 to 4 numbers")
    mm = parts[:2]
    if mm not in SUPPORTED_VERSIONS:
        known = ", ".join("%d.%d" % v for v in SUPPORTED_VERSIONS)
        raise NatNetError(f"NatNet version {mm[0]}.{mm[1]} not supported (known: {known})")
    return mm


def timecode_string(timecode: int, timecode_sub: int) -> str:
    """SMPTE timecode as the NatNet SDK prints it: ``HH:MM:SS:FF.sub``."""
    return "%02d:%02d:%02d:%02d.%d" % (
        (timecode >> 24) & 0xFF, (timecode >> 16) & 0xFF, (timecode >> 8) & 0xFF,
        timecode & 0xFF, timecode_sub)


# --- command-channel messages -------------------------------------------------
@dataclass
class _SenderRequest:
    """A client's sender block (name, app version, NatNet version), optionally
    followed by the NatNet 4 connection options.

    ``subscribed_data_only`` and ``bitstream_version`` are those options (None
    when the client sent the bare 264-byte block); ``tail`` keeps any bytes
    after them (the SDK's Python client sends two).
    """
    name: str = "NatNetLib"
    app_version: Version4 = (0, 0, 0, 0)
    natnet_version: Version4 = (0, 0, 0, 0)
    subscribed_data_only: Optional[bool] = None
    bitstream_version: Optional[Version4] = None
    tail: bytes = b""


@dataclass
class ConnectRequest(_SenderRequest):
    """NAT_CONNECT: a client asks the server for its NAT_SERVERINFO."""
    MESSAGE_ID: ClassVar[int] = NAT_CONNECT


@dataclass
class DiscoveryRequest(_SenderRequest):
    """NAT_DISCOVERY: broadcast by a client looking for servers (answered with NAT_SERVERINFO)."""
    MESSAGE_ID: ClassVar[int] = NAT_DISCOVERY


@dataclass
class ServerInfo:
    """NAT_SERVERINFO: the server's reply to connect / discovery (the "ping" reply).

    The high-res clock frequency (ticks per second, for the frame's
    camera/transmit timestamps) and the data-port / multicast fields exist
    from NatNet 3.0; they are None in a 2.x reply.
    """
    MESSAGE_ID: ClassVar[int] = NAT_SERVERINFO
    app_name: str
    app_version: Version4
    natnet_version: Version4
    high_res_clock_frequency: Optional[int] = None
    data_port: Optional[int] = None
    is_multicast: Optional[bool] = None
    multicast_address: Optional[str] = None

    @property
    def version(self) -> tuple:
        """The server's stream version as ``(major, minor)``: pass it to parse_packet."""
        return tuple(self.natnet_version[:2])


@dataclass
class Request:
    """NAT_REQUEST: a command string ("FrameRate", "TimelinePlay", ...).

    The command is everything up to the first NUL; ``tail`` is whatever
    follows that NUL (normally nothing).
    """
    MESSAGE_ID: ClassVar[int] = NAT_REQUEST
    command: str
    tail: bytes = b""


@dataclass
class Response:
    """NAT_RESPONSE: the reply to a NAT_REQUEST, kept as raw payload.

    Motive answers with a 4-byte int (status), a 4-byte float (e.g. FrameRate),
    a NUL-terminated string, or opaque bytes; the payload alone does not say
    which, so read it through the property that fits the request.
    """
    MESSAGE_ID: ClassVar[int] = NAT_RESPONSE
    payload: bytes = b""

    @classmethod
    def of_int(cls, value: int) -> "Response":
        return cls(struct.pack("<i", value))

    @classmethod
    def of_float(cls, value: float) -> "Response":
        return cls(struct.pack("<f", value))

    @classmethod
    def of_text(cls, text: str) -> "Response":
        raw = text.encode("utf-8", "surrogateescape") + b"\0"
        if len(raw) == 4:  # a 4-byte payload reads as an int in the SDK clients
            raw += b"\0"
        return cls(raw)

    @property
    def as_int(self) -> Optional[int]:
        return struct.unpack("<i", self.payload)[0] if len(self.payload) == 4 else None

    @property
    def as_float(self) -> Optional[float]:
        return struct.unpack("<f", self.payload)[0] if len(self.payload) == 4 else None

    @property
    def text(self) -> str:
        return self.payload.split(b"\0", 1)[0].decode("utf-8", "surrogateescape")


@dataclass
class MessageString:
    """NAT_MESSAGESTRING: a text message from the server."""
    MESSAGE_ID: ClassVar[int] = NAT_MESSAGESTRING
    text: str
    tail: bytes = b""


@dataclass
class EchoRequest:
    """NAT_ECHOREQUEST: a client's clock-sync ping carrying its own timestamp."""
    MESSAGE_ID: ClassVar[int] = NAT_ECHOREQUEST
    timestamp: int


@dataclass
class EchoResponse:
    """NAT_ECHORESPONSE: the request's timestamp echoed, plus the server's (ticks)."""
    MESSAGE_ID: ClassVar[int] = NAT_ECHORESPONSE
    request_timestamp: int
    server_timestamp: int


@dataclass
class RequestModelDef:
    MESSAGE_ID: ClassVar[int] = NAT_REQUEST_MODELDEF
    payload: bytes = b""


@dataclass
class RequestFrameOfData:
    MESSAGE_ID: ClassVar[int] = NAT_REQUEST_FRAMEOFDATA
    payload: bytes = b""


@dataclass
class Disconnect:
    MESSAGE_ID: ClassVar[int] = NAT_DISCONNECT
    payload: bytes = b""


@dataclass
class KeepAlive:
    MESSAGE_ID: ClassVar[int] = NAT_KEEPALIVE
    payload: bytes = b""


@dataclass
class DisconnectByTimeout:
    MESSAGE_ID: ClassVar[int] = NAT_DISCONNECTBYTIMEOUT
    payload: bytes = b""


@dataclass
class UnrecognizedRequest:
    """NAT_UNRECOGNIZED_REQUEST (Motive 2.1 sends a 264-byte sender block here)."""
    MESSAGE_ID: ClassVar[int] = NAT_UNRECOGNIZED_REQUEST
    payload: bytes = b""


# --- model definitions (NAT_MODELDEF) -----------------------------------------
@dataclass
class MarkerSetDescription:
    TYPE: ClassVar[int] = DESC_MARKERSET
    name: str
    marker_names: list = field(default_factory=list)


@dataclass
class RigidBodyMarkerDescription:
    """A rigid body's marker: offset in the body frame, active label, name (4.0+)."""
    offset: Vec3
    active_label: int = 0
    name: Optional[str] = None


@dataclass
class RigidBodyDescription:
    """Rigid body (or skeleton bone) definition.

    ``markers`` from NatNet 3.0 (None before); marker names from 4.0;
    ``orientation`` (a rotation offset) from 4.2.
    """
    TYPE: ClassVar[int] = DESC_RIGIDBODY
    name: str
    id: int
    parent_id: int = -1
    offset: Vec3 = (0.0, 0.0, 0.0)
    orientation: Optional[Quat] = None
    markers: Optional[list] = None


@dataclass
class SkeletonDescription:
    TYPE: ClassVar[int] = DESC_SKELETON
    name: str
    id: int
    rigid_bodies: list = field(default_factory=list)


@dataclass
class ForcePlateDescription:
    TYPE: ClassVar[int] = DESC_FORCEPLATE
    id: int
    serial_number: str
    width: float
    length: float
    origin: Vec3
    calibration_matrix: tuple  # 12 rows of 12 floats
    corners: tuple  # 4 corners of (x, y, z)
    plate_type: int
    channel_data_type: int
    channel_names: list = field(default_factory=list)


@dataclass
class DeviceDescription:
    TYPE: ClassVar[int] = DESC_DEVICE
    id: int
    name: str
    serial_number: str
    device_type: int
    channel_data_type: int
    channel_names: list = field(default_factory=list)


@dataclass
class CameraDescription:
    TYPE: ClassVar[int] = DESC_CAMERA
    name: str
    position: Vec3
    orientation: Quat


@dataclass
class AssetMarkerDescription:
    name: str
    id: int
    position: Vec3
    size: float
    params: int


@dataclass
class AssetDescription:
    TYPE: ClassVar[int] = DESC_ASSET
    name: str
    asset_type: int
    id: int
    rigid_bodies: list = field(default_factory=list)  # RigidBodyDescription
    markers: list = field(default_factory=list)  # AssetMarkerDescription


@dataclass
class UnknownDescription:
    """A 4.1+ description of a type this module does not know, kept as raw bytes."""
    type: int
    data: bytes


Description = Union[MarkerSetDescription, RigidBodyDescription, SkeletonDescription,
                    ForcePlateDescription, DeviceDescription, CameraDescription,
                    AssetDescription, UnknownDescription]


@dataclass
class ModelDefs:
    """NAT_MODELDEF: the data descriptions, in the order the server sent them."""
    MESSAGE_ID: ClassVar[int] = NAT_MODELDEF
    descriptions: list = field(default_factory=list)

    def _of(self, cls):
        return [d for d in self.descriptions if type(d) is cls]

    @property
    def marker_sets(self) -> list:
        return self._of(MarkerSetDescription)

    @property
    def rigid_bodies(self) -> list:
        return self._of(RigidBodyDescription)

    @property
    def skeletons(self) -> list:
        return self._of(SkeletonDescription)

    @property
    def force_plates(self) -> list:
        return self._of(ForcePlateDescription)

    @property
    def devices(self) -> list:
        return self._of(DeviceDescription)

    @property
    def cameras(self) -> list:
        return self._of(CameraDescription)

    @property
    def assets(self) -> list:
        return self._of(AssetDescription)

    def rigid_body_names(self) -> dict:
        """``{rigid body id: name}`` for the top-level rigid bodies."""
        return {rb.id: rb.name for rb in self.rigid_bodies}


# --- frame of data (NAT_FRAMEOFDATA) --------------------------------------------
@dataclass
class MarkerSet:
    name: str
    markers: list = field(default_factory=list)  # [(x, y, z)]


@dataclass
class RigidBodyMarker:
    """A marker attached to a rigid body in a NatNet 2.x frame."""
    position: Vec3
    id: int
    size: float


@dataclass
class RigidBody:
    """A rigid body (or skeleton bone) pose.

    ``params`` bit 0 is "tracking valid" (NatNet 2.6+, None before);
    ``markers`` only in 2.x frames (None from 3.0, where it was removed).
    """
    id: int
    position: Vec3
    orientation: Quat
    mean_error: float = 0.0
    params: Optional[int] = 1
    markers: Optional[list] = None

    @property
    def tracking_valid(self) -> Optional[bool]:
        return None if self.params is None else bool(self.params & 0x01)


@dataclass
class Skeleton:
    id: int
    rigid_bodies: list = field(default_factory=list)  # RigidBody; ids are (skeleton << 16) | bone


@dataclass
class AssetRigidBody:
    id: int
    position: Vec3
    orientation: Quat
    mean_error: float = 0.0
    params: int = 1


@dataclass
class AssetMarker:
    id: int
    position: Vec3
    size: float
    params: int = 0
    residual: float = 0.0


@dataclass
class Asset:
    """A NatNet 4.1+ asset (e.g. a trained markerset) in a frame."""
    id: int
    rigid_bodies: list = field(default_factory=list)
    markers: list = field(default_factory=list)


@dataclass
class LabeledMarker:
    """A labelled marker: ``id`` is (model id << 16) | marker id.

    ``params`` from 2.6 (None before), ``residual`` from 3.0 (as sent, in
    metres; the SDK prints it times 1000).
    """
    id: int
    position: Vec3
    size: float
    params: Optional[int] = 0
    residual: Optional[float] = 0.0

    @property
    def model_id(self) -> int:
        return self.id >> 16

    @property
    def marker_id(self) -> int:
        return self.id & 0xFFFF

    def _flag(self, bit):
        return None if self.params is None else bool(self.params & bit)

    occluded = property(lambda self: self._flag(0x01))
    point_cloud_solved = property(lambda self: self._flag(0x02))
    model_solved = property(lambda self: self._flag(0x04))
    has_model = property(lambda self: self._flag(0x08))  # 3.0+
    unlabeled = property(lambda self: self._flag(0x10))  # 3.0+
    active_marker = property(lambda self: self._flag(0x20))  # 3.0+


@dataclass
class AnalogDevice:
    """Force plate (2.9+) or device (2.11+) samples: one list of floats per channel."""
    id: int
    channels: list = field(default_factory=list)


ForcePlate = AnalogDevice
Device = AnalogDevice


@dataclass
class Frame:
    """NAT_FRAMEOFDATA: one frame of motion-capture data.

    Version-dependent fields: ``latency`` only in 2.x; ``timestamp`` (seconds)
    from 2.6 (float32 in 2.6, double from 2.7); the three high-resolution
    timestamps (ticks of ServerInfo.high_res_clock_frequency) from 3.0; the
    precision (PTP) timestamp from 4.1; ``params`` from 2.6; ``assets`` from
    4.1; force plates from 2.9; devices from 2.11. ``eod`` is the 4-byte
    end-of-data tag (0 in every real frame).
    """
    MESSAGE_ID: ClassVar[int] = NAT_FRAMEOFDATA
    frame_number: int
    marker_sets: list = field(default_factory=list)
    unlabeled_markers: list = field(default_factory=list)  # "other markers": [(x, y, z)]
    rigid_bodies: list = field(default_factory=list)
    skeletons: list = field(default_factory=list)
    assets: list = field(default_factory=list)
    labeled_markers: list = field(default_factory=list)
    force_plates: list = field(default_factory=list)
    devices: list = field(default_factory=list)
    latency: Optional[float] = None
    timecode: int = 0
    timecode_sub: int = 0
    timestamp: Optional[float] = None
    camera_mid_exposure_timestamp: Optional[int] = None
    camera_data_received_timestamp: Optional[int] = None
    transmit_timestamp: Optional[int] = None
    precision_timestamp_secs: Optional[int] = None
    precision_timestamp_frac_secs: Optional[int] = None
    params: Optional[int] = 0
    eod: int = 0

    @property
    def is_recording(self) -> Optional[bool]:
        return None if self.params is None else bool(self.params & 0x01)

    @property
    def tracked_models_changed(self) -> Optional[bool]:
        return None if self.params is None else bool(self.params & 0x02)

    def rigid_body(self, body_id: int) -> Optional[RigidBody]:
        """The rigid body with this id, or None."""
        for rb in self.rigid_bodies:
            if rb.id == body_id:
                return rb
        return None


Message = Union[ConnectRequest, DiscoveryRequest, ServerInfo, Request, Response,
                MessageString, EchoRequest, EchoResponse, RequestModelDef,
                RequestFrameOfData, Disconnect, KeepAlive, DisconnectByTimeout,
                UnrecognizedRequest, ModelDefs, Frame]


__all__ = [_n for _n in list(globals())
           if not _n.startswith("_")
           and _n not in ("struct", "dataclass", "field", "ClassVar", "Optional", "Union")]
