"""Recording of a relay session to MCAP (https://mcap.dev), the file Foxglove opens.

    rec = Recorder("session.mcap", config=cfg)    # cfg: the PackConfig (its key never goes in)
    relay = Relay(cfg, key, sock=sock, recorder=rec)
    rec.attach(relay)                              # handled_s: the relay's own time of each frame
    host.relay.relay.run(relay, source)                  # calls rec.mocap / packet / telemetry, and
    rec.close()                                    # rec.flush() after each frame, rec.status()

Channels, one per topic, every message JSON (message encoding "json") with a JSON Schema
(schema encoding "jsonschema"), log_time in nanoseconds since the Unix epoch (Foxglove's
timeline), taken from a monotonic clock anchored once at the start so it never steps back:

    /mocap/frame      each frame the relay handled: seq (1, 2, ... in this file), time_s,
                      frame_number, received_s (time.monotonic() of the relay's host),
                      handled_s (the relay's clock as it handled it), latency, bodies [{id, name, position {x,y,z}, orientation {x,y,z,w},
                      tracking_valid, mean_error}] (metres, pack frame, Z up)
    /tf               the same poses as foxglove.FrameTransforms (parent "world"), so the 3D
                      panel draws every tracked body (schema: host.live.channels, the live view's)
    /relay/packet     each packet sent: robot_id, mocap_seq (the frame it followed; 0 before
                      the first), type, sender, dest, seq, length, fields (the decoded payload:
                      measurement, velocity or command; the relay made it, so it parses) and
                      raw (the datagram in hex: header, payload, HMAC tag)
    /robot/telemetry  each telemetry packet a robot sent: robot_id and its fields, enums named
    /relay/status     the relay's status dict (rates, latency, tilt, stops, warnings)

A metadata record "pack" holds the pack config the session ran with, without the key file
(the key itself is never given to the recorder). host.relay.replay reads these files back.

The file is owner-only (mode 0600) from the moment it is created, as the pack key is: it holds
every signed datagram whole, and a capture must not be anyone's to replay.

The relay's calls only queue (a reference and the log time); flush() encodes and writes, so
the JSON and the compression run after a frame's packets are out, not between them.
Writing never raises into the relay: an OSError (disk full ...) is kept in ``error`` and
recording stops; close() then raises RecordingError with it.
"""

import dataclasses
import json
import math
import os
import stat
import time

from host.live import channels as live_channels
from shared_algo import wire

__all__ = ["Recorder", "RecordingError", "TOPICS", "SCHEMAS", "packet_record", "config_record",
           "telemetry_record", "snapshot_record", "COMPRESSIONS"]

COMPRESSIONS = ("zstd", "lz4", "none")
CHUNK_SIZE = 256 * 1024  # bytes of messages per chunk: each chunk is compressed when full
MAX_PENDING = 4096  # calls kept before a flush is forced (when nobody calls flush())
_MOCAP, _PACKET, _TELEMETRY, _STATUS = range(4)
PROFILE = ""  # no MCAP profile: plain JSON channels
LIBRARY = "robotic-pack host.relay.recording"


class RecordingError(Exception):
    """A recording cannot be opened or written (one line)."""


# ---- JSON Schemas (pieces shared with the live view's channels) ------------------------------
_num, _int = live_channels.num, live_channels.integer
_VEC3, _QUAT = live_channels.VEC3, live_channels.QUAT

MOCAP_FRAME = {
    "title": "robotic_pack.MocapFrame",
    "description": "One mocap frame as the relay handled it (metres, pack frame, Z up)",
    "type": "object",
    "properties": {
        "seq": _int("frame count in this recording, from 1"),
        "time_s": _num("the mocap system's capture time [s]"),
        "frame_number": _int("the mocap system's frame number"),
        "received_s": _num("time.monotonic() when the frame arrived at the relay [s]"),
        "handled_s": {"type": ["number", "null"],
                      "description": "the relay's clock when it handled the frame [s] (replay runs on it)"},
        "latency": {"type": ["object", "null"], "description": "the system's own latency [s]",
                    "additionalProperties": {"type": "number"}},
        "bodies": {"type": "array", "items": {
            "type": "object",
            "properties": {"id": {"type": ["integer", "null"]}, "name": {"type": "string"},
                           "position": _VEC3, "orientation": _QUAT,
                           "tracking_valid": {"type": "boolean"},
                           "mean_error": {"type": ["number", "null"], "description": "[m]"}},
            "required": ["name", "position", "orientation", "tracking_valid"]}},
    },
    "required": ["seq", "time_s", "frame_number", "received_s", "bodies"],
}

FRAME_TRANSFORMS = live_channels.FRAME_TRANSFORMS  # /tf: one definition, the live view's too

RELAY_PACKET = {
    "title": "robotic_pack.RelayPacket",
    "description": "One datagram the relay sent to a robot (shared_algo.wire, docs/WIRE.md)",
    "type": "object",
    "properties": {
        "robot_id": _int("the robot it was sent to, 0..5"),
        "mocap_seq": _int("seq of the /mocap/frame it followed (0: before the first)"),
        "type": {"type": "string", "enum": [n for n in wire.TYPE_NAMES if n] + ["unknown"]},
        "type_id": _int("wire message type"),
        "sender": _int("sender id (240: the host)"),
        "dest": _int("destination id (255: every robot)"),
        "seq": _int("wire sequence number"),
        "to_nonce": {"type": "string", "description": "the robot's boot nonce the packet is bound to, hex (zeros: not known yet)"},
        "from_nonce": {"type": "string", "description": "the relay's session nonce, hex"},
        "length": _int("payload length [bytes]"),
        "fields": {"type": ["object", "null"], "description": "the decoded payload"},
        "error": {"type": "string", "description": "why fields is null"},
        "raw": {"type": "string", "description": "the whole datagram, hex"},
    },
    "required": ["robot_id", "mocap_seq", "type", "type_id", "seq", "length", "fields", "raw"],
}

ROBOT_TELEMETRY = {
    "title": "robotic_pack.RobotTelemetry",
    "description": "One telemetry packet from a robot (accepted by the relay)",
    "type": "object",
    "properties": {
        "robot_id": _int("the robot, 0..5"),
        "state": {"type": "string", "enum": list(wire.STATE_NAMES) + ["unknown"]},
        "mode": {"type": "string", "enum": list(wire.MODE_NAMES) + ["unknown"]},
        "wheels": {"type": "array", "items": {"type": "number"}, "description": "[rad/s]"},
        "toggle": _int("the toggle rule's delta"),
        "rx": _int("packets accepted"), "rejected": _int("packets rejected"),
        "missed": _int("sequence numbers missed"), "last_ack": _int("last command acknowledged"),
        "fw": {"type": "string", "description": "firmware version"},
        "free_heap": _int("[bytes]"), "loop_us": _int("control loop time [us]"),
    },
    "required": ["robot_id"],
}

RELAY_STATUS = {
    "title": "robotic_pack.RelayStatus",
    "description": "The relay's status (host.relay.relay.Relay.status)",
    "type": "object",
    "properties": {
        "mocap_hz": _num("mocap frames per second"),
        "frames": _int("frames handled"),
        "latency_ms_p50": {"type": ["number", "null"]},
        "latency_ms_p99": {"type": ["number", "null"]},
        "tilt_deg": {"type": ["number", "null"]},
        "pack_stop": {"type": ["string", "null"]},
        "robots": {"type": "array", "items": {"type": "object", "properties": {
            "id": {"type": "integer"}, "packet_hz": {"type": "number"}, "sent": {"type": "integer"},
            "stops": {"type": "integer"}, "telemetry_age_s": {"type": ["number", "null"]},
            "stopped_for": {"type": ["string", "null"]}}}},
        "warnings": {"type": "array", "items": {"type": "string"}},
    },
}

OPERATOR_COMMAND = {
    "title": "robotic_pack.OperatorCommand",
    "description": "A pack command an operator gave (host/fleet/oplog.py): when, from which tool, "
                   "to whom, and who acknowledged",
    "type": "object",
    "properties": {
        "wall_time_s": _num("when the command was given [s since the epoch]"),
        "command": {"type": "string"}, "tool": {"type": "string"}, "pid": {"type": "integer"},
        "host": {"type": "string"}, "targets": {"type": "array", "items": {"type": "integer"}},
        "broadcast": {"type": "boolean"}, "acknowledged": {"type": "array", "items": {"type": "integer"}},
        "acks": {"type": "object"}, "ok": {"type": "boolean"},
    },
    "required": ["command"],
}

TOPICS = {  # topic -> schema
    "/mocap/frame": MOCAP_FRAME,
    "/tf": FRAME_TRANSFORMS,
    "/relay/packet": RELAY_PACKET,
    "/robot/telemetry": ROBOT_TELEMETRY,
    "/relay/status": RELAY_STATUS,
    "/pack/operator": OPERATOR_COMMAND,
}
SCHEMAS = {t: s["title"] for t, s in TOPICS.items()}


# ---- records (plain dicts) -------------------------------------------------------------------
def snapshot_record(snap, seq, handled_s=None):
    """A host.relay.mocap.Snapshot -> the /mocap/frame message dict."""
    bodies = []
    for b in snap.bodies.values():
        p, q = b.position, b.quaternion
        bodies.append({"id": b.id, "name": b.name,
                       "position": {"x": p[0], "y": p[1], "z": p[2]},
                       "orientation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]},
                       "tracking_valid": bool(b.tracking_valid), "mean_error": b.mean_error})
    return {"seq": seq, "time_s": snap.time_s, "frame_number": snap.frame_number,
            "received_s": snap.received_s, "handled_s": handled_s, "latency": snap.latency, "bodies": bodies}


def _j(v):
    """One JSON value; a float exactly as json.dumps writes it (repr), NaN and inf as null."""
    t = type(v)
    if t is float:
        return repr(v) if v - v == 0.0 else "null"
    if t is int or t is bool or v is None:
        return json.dumps(v)
    return _encode(v).decode()


def _frame_json(snap, seq, log_ns, names, with_tf, handled_s=None):
    """(the /mocap/frame JSON, the /tf JSON or None) as bytes: each pose is formatted once and
    used by both (what snapshot_record and _transforms give, without the dicts; a third of the
    time on the relay's host)."""
    j = _j
    parts, tfs = [], []
    stamp = '{"sec":%d,"nsec":%d}' % (log_ns // 1_000_000_000, log_ns % 1_000_000_000)
    for b in snap.bodies.values():
        name = names.get(b.name)
        if name is None:
            name = json.dumps(str(b.name))
            if len(names) < 100000:
                names[b.name] = name
        p, q = b.position, b.quaternion
        pos = '{"x":%s,"y":%s,"z":%s}' % (j(p[0]), j(p[1]), j(p[2]))
        rot = '{"x":%s,"y":%s,"z":%s,"w":%s}' % (j(q[0]), j(q[1]), j(q[2]), j(q[3]))
        valid = bool(b.tracking_valid)
        parts.append('{"id":%s,"name":%s,"position":%s,"orientation":%s,"tracking_valid":%s,"mean_error":%s}'
                     % (j(b.id), name, pos, rot, "true" if valid else "false", j(b.mean_error)))
        if with_tf and valid:
            tfs.append('{"timestamp":%s,"parent_frame_id":"world","child_frame_id":%s,"translation":%s,'
                       '"rotation":%s}' % (stamp, name, pos, rot))
    frame = ('{"seq":%d,"time_s":%s,"frame_number":%s,"received_s":%s,"handled_s":%s,"latency":%s,"bodies":[%s]}'
             % (seq, j(snap.time_s), j(snap.frame_number), j(snap.received_s), j(handled_s), j(snap.latency),
                ",".join(parts)))
    tf = ('{"transforms":[%s]}' % ",".join(tfs)).encode() if with_tf else None
    return frame.encode(), tf


def _transforms(frame, log_ns):
    stamp = {"sec": log_ns // 1_000_000_000, "nsec": log_ns % 1_000_000_000}
    return {"transforms": [{"timestamp": stamp, "parent_frame_id": "world",
                            "child_frame_id": b["name"], "translation": b["position"],
                            "rotation": b["orientation"]}
                           for b in frame["bodies"] if b["tracking_valid"]]}


def _name(names, i):
    return names[i] if 0 <= i < len(names) and names[i] else "unknown"


def _fields(kind, x):
    if kind == wire.MEASUREMENT:
        n = x.n_obs
        return {"t": x.t, "heading": x.heading, "node_dx": x.node_dx, "node_dy": x.node_dy,
                "node_z": x.node_z, "centre_dx": x.centre_dx, "centre_dy": x.centre_dy,
                "goal_dx": x.goal_dx, "goal_dy": x.goal_dy, "n_obs": n,
                "obs_dx": list(x.obs_dx[:n]), "obs_dy": list(x.obs_dy[:n])}
    if kind == wire.VELOCITY:
        return dict(zip(("vx", "vy", "wz", "heading"), x))
    if kind == wire.COMMAND:
        cmd_id, op, arg = x
        if isinstance(arg, tuple):
            arg = list(arg)
        return {"cmd_id": cmd_id, "op": _name(wire.OP_NAMES, op), "op_id": op, "arg": arg}
    if kind == wire.TELEMETRY:
        return telemetry_record(None, x)
    if kind == wire.ACK:
        return {"cmd_id": x[0], "result": _name(wire.RESULT_NAMES, x[1])}
    return None


def packet_record(robot_id, data, mocap_seq=0):
    """A datagram the relay sent -> the /relay/packet message dict. Its payload is parsed
    without the key (no tag check: the relay signed it); nothing here raises."""
    data = bytes(data)
    out = {"robot_id": robot_id, "mocap_seq": mocap_seq, "type": "unknown", "type_id": -1,
           "sender": -1, "dest": -1, "seq": -1, "length": len(data), "fields": None,
           "raw": data.hex()}
    if len(data) < wire.HEADER + wire.TAG_LEN or data[:2] != b"RP":
        out["error"] = "not a wire packet"
        return out
    if data[2] != wire.VERSION:
        out["error"] = "wire version %d, not %d" % (data[2], wire.VERSION)
        return out
    t = data[3]
    plen = data[wire.LEN_AT] | data[wire.LEN_AT + 1] << 8
    out.update(type=_name(wire.TYPE_NAMES, t), type_id=t, sender=data[4], dest=data[5],
               seq=int.from_bytes(data[wire.SEQ_AT:wire.SEQ_AT + 8], "little"), length=plen,
               to_nonce=data[wire.TO_AT:wire.TO_AT + 8].hex(),
               from_nonce=data[wire.FROM_AT:wire.FROM_AT + 8].hex())
    if not wire.MEASUREMENT <= t <= wire.ACK or len(data) != wire.HEADER + plen + wire.TAG_LEN:
        out["error"] = "bad type or length"
        return out
    try:
        x = wire.parse(t, data, plen, None)
    except Exception as e:  # a malformed payload is recorded, never raised
        x = "%s: %s" % (type(e).__name__, e)
    if isinstance(x, str):
        out["error"] = x
    else:
        out["fields"] = _fields(t, x)
    return out


def telemetry_record(robot_id, fields):
    """A decoded telemetry dict (shared_algo.wire) -> the /robot/telemetry message dict."""
    out = {} if robot_id is None else {"robot_id": robot_id}
    for k, v in fields.items():
        if k == "state":
            v = _name(wire.STATE_NAMES, v)
        elif k == "mode":
            v = _name(wire.MODE_NAMES, v)
        elif k == "fw" and isinstance(v, (tuple, list)):
            v = ".".join(str(c) for c in v)
        elif isinstance(v, tuple):
            v = list(v)
        out[k] = v
    return out


_CONFIG_SKIP = ("key_file", "source_options")  # the key's location and the source's options stay out


def config_record(cfg):
    """A PackConfig -> a JSON-ready dict of what the relay ran with, without key_file."""
    d = dataclasses.asdict(cfg)
    for k in _CONFIG_SKIP:
        d.pop(k, None)
    return d


def _finite(o):
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o


_ENCODER = json.JSONEncoder(separators=(",", ":"), allow_nan=False)


def _encode(obj):
    try:
        return _ENCODER.encode(obj).encode()
    except ValueError:  # NaN or inf: JSON has none, Foxglove would reject the message
        return _ENCODER.encode(_finite(obj)).encode()


# ---- the recorder ----------------------------------------------------------------------------
def open_private(path):
    """path opened for writing, owner-only (0600) from its creation: a recording holds every
    packet the relay signed. An existing file is emptied and made 0600 before a byte is
    written; one that is not ours to make private is refused (a device such as /dev/null is
    written as it is)."""
    flags = os.O_WRONLY | os.O_CREAT | getattr(os, "O_BINARY", 0)  # emptied once it is private
    try:
        fd = os.open(path, flags, 0o600)
    except OSError as e:
        raise RecordingError("cannot write %s: %s" % (path, e.strerror)) from None
    try:
        st = os.fstat(fd)
        if os.name == "posix" and stat.S_ISREG(st.st_mode) and stat.S_IMODE(st.st_mode) & 0o077:
            # it was there already, wider: made private while still empty
            try:
                os.fchmod(fd, 0o600)
            except OSError as e:
                raise RecordingError("cannot write %s: it is readable by others (mode %04o) and cannot "
                                     "be made owner-only: %s" % (path, stat.S_IMODE(st.st_mode), e.strerror)) from None
        if stat.S_ISREG(st.st_mode):
            os.ftruncate(fd, 0)
        return os.fdopen(fd, "wb")
    except BaseException:
        os.close(fd)
        raise


class Recorder:
    """An MCAP recording of one relay session (see the module docstring).

    config: the PackConfig (stored as metadata "pack", without its key file); transforms: also
    write /tf for Foxglove's 3D panel; compression: "zstd", "lz4" or "none";
    clock_ns: log-time source in ns since the epoch (tests inject one); relay_clock: read as
    each frame is handed over, recorded as handled_s (replay runs the relay's clock on it):
    attach(relay) makes it the relay's own time of the frame, exactly.

    mocap / packet / telemetry / status only keep a reference and the log time (a microsecond
    or so: the relay calls them between a frame and its packets); flush() encodes and writes,
    by itself every max_pending calls, and close() flushes."""

    def __init__(self, path, config=None, transforms=True, compression="zstd",
                 chunk_size=CHUNK_SIZE, clock_ns=None, max_pending=MAX_PENDING, relay_clock=time.monotonic):
        try:
            from mcap.writer import CompressionType, Writer  # noqa: PLC0415  imported when used
        except ImportError:
            raise RecordingError("recording needs the 'mcap' package (pip install mcap)") from None
        if compression not in COMPRESSIONS:
            raise RecordingError("compression must be one of %s, got %r" % (", ".join(COMPRESSIONS), compression))
        self.path = str(path)
        self.transforms = bool(transforms)
        self._file = open_private(self.path)
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}[compression]
        self._w = Writer(self._file, chunk_size=chunk_size, compression=comp)
        if clock_ns is None:
            epoch, perf0 = time.time_ns(), time.perf_counter_ns()
            clock_ns = lambda: epoch + time.perf_counter_ns() - perf0  # noqa: E731
        self._clock = clock_ns
        self._relay_clock = relay_clock
        self._last_ns = 0
        self._frames = 0
        self._pending = []
        self._names = {}  # body name -> its JSON string
        self.max_pending = int(max_pending)
        self.counts = dict.fromkeys(TOPICS, 0)
        self.error = None
        self.closed = False
        self._w.start(profile=PROFILE, library=LIBRARY)
        self._chan = {}
        for topic, schema in TOPICS.items():
            if topic == "/tf" and not self.transforms:
                continue
            sid = self._w.register_schema(schema["title"], "jsonschema",
                                          json.dumps(schema, separators=(",", ":")).encode())
            self._chan[topic] = self._w.register_channel(topic, "json", sid)
        if config is not None:
            self._w.add_metadata("pack", {"config": json.dumps(_finite(config_record(config)))})

    def attach(self, relay):
        """Record each frame's handled_s as the relay's own clock reading for it (relay.now()
        at the start of on_snapshot, kept in relay.last_frame_at), so a replay on the
        recording's clock takes the same rate-limit and timeout decisions."""
        self._relay_clock = lambda: relay.last_frame_at
        return self

    def _now(self):
        t = self._clock()
        if t < self._last_ns:
            t = self._last_ns
        self._last_ns = t
        return t

    # the calls the relay makes: cheap, they keep references; flush() encodes and writes
    def mocap(self, snap):
        self._frames += 1
        self._pending.append((self._now(), _MOCAP, snap, self._frames, self._relay_clock()))
        if len(self._pending) >= self.max_pending:
            self.flush()

    def packet(self, robot_id, data):
        self._pending.append((self._now(), _PACKET, robot_id, bytes(data), self._frames))
        if len(self._pending) >= self.max_pending:
            self.flush()

    def telemetry(self, robot_id, fields):
        self._pending.append((self._now(), _TELEMETRY, robot_id, dict(fields)))
        if len(self._pending) >= self.max_pending:
            self.flush()

    def status(self, status):
        self._pending.append((self._now(), _STATUS, status))
        if len(self._pending) >= self.max_pending:
            self.flush()

    def operator(self, record):
        """A pack command from the operator's log (host/fleet/oplog.py), written at once."""
        self._write("/pack/operator", dict(record), self._now())

    def flush(self):
        """Encode and write what the relay handed over since the last flush. host.relay.relay.run
        calls it after each frame's packets are out, so encoding stays off the latency path."""
        pending, self._pending = self._pending, []
        for item in pending:
            t, kind = item[0], item[1]
            if kind == _MOCAP:
                frame, tf = _frame_json(item[2], item[3], t, self._names, self.transforms, item[4])
                self._write("/mocap/frame", frame, t, encoded=True)
                if tf is not None:
                    self._write("/tf", tf, t, encoded=True)
            elif kind == _PACKET:
                self._write("/relay/packet", packet_record(item[2], item[3], item[4]), t)
            elif kind == _TELEMETRY:
                self._write("/robot/telemetry", telemetry_record(item[2], item[3]), t)
            else:
                self._write("/relay/status", item[2], t)

    def _write(self, topic, obj, t, encoded=False):
        if self.error is not None or self.closed:
            return
        n = self.counts[topic]
        try:
            self._w.add_message(self._chan[topic], log_time=t, data=obj if encoded else _encode(obj),
                                publish_time=t, sequence=n & 0xFFFFFFFF)
        except OSError as e:
            self.error = "writing %s failed: %s" % (self.path, e.strerror or e)
            return
        self.counts[topic] = n + 1

    def close(self):
        """Flush, finish the file (summary and index). Idempotent; raises RecordingError if a
        write failed."""
        if not self.closed:
            try:
                self.flush()
            finally:
                self.closed = True
            try:
                self._w.finish()
                self._file.close()
            except (OSError, ValueError) as e:
                self.error = self.error or "finishing %s failed: %s" % (self.path, getattr(e, "strerror", None) or e)
                try:
                    self._file.close()
                except (OSError, ValueError):
                    pass
        if self.error is not None:
            raise RecordingError(self.error)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
