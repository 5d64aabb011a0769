"""Mocap sources: one small interface in front of every motion-capture system.

    src = make_source("natnet", server_ip="192.168.1.10", local_ip="192.168.1.20")
    src.open()
    snap = src.poll(0.05)        # Snapshot or None
    if snap: snap.bodies["robot1"].position     # metres, pack frame (Z up)
    src.stats(); src.close()

A source gives ``Snapshot``s: ``time_s`` (the system's capture time stamp in
seconds, or the local receive time when the system sends none),
``frame_number``, ``received_s`` (time.monotonic() on arrival), ``latency``
(a dict of seconds, or None) and ``bodies``: name -> ``RigidBody`` (id,
name, position (x, y, z) m, quaternion (qx, qy, qz, qw), tracking_valid,
mean_error). ``poll(timeout_s)`` returns the newest snapshot not returned
before, or None after at most ``timeout_s``; it does not raise for bad input
from the network.

Axes. The pack works Z up, right-handed. Motive streams Y up, right-handed,
by default (the floor is its x-z plane). ``up_axis="y"`` converts with the
rotation of +90 degrees about x, which takes Motive's up (y) to the pack's up
(z) and keeps x:

    position    (x, y, z)        -> (x, -z, y)
    quaternion  (qx, qy, qz, qw) -> (qx, -qz, qy, qw)

The quaternion's vector part is rotated like a position, i.e. the same
physical rotation written in pack axes (R' = C R C^T), so a body whose
orientation reads identity in Motive reads identity here and a yaw about
Motive's y is a yaw about the pack's z. ``up_axis="z"`` passes values through
unchanged: use it when Motive's streaming "Up Axis" is set to Z (or for
another system that is already Z up).

Sources (``make_source(name, **options)``; ``register_source`` adds more):
- ``natnet``: host.natnet.client against Motive or host.standin.fake_motive.
- ``motioncapture``: the optional PyPI package ``motioncapture`` (the Python
  module of libmotioncapture: OptiTrack, Vicon, Qualisys, VRPN ...).
"""

import math
import threading
import time
from typing import NamedTuple, Optional

from host.natnet import client as _nc

__all__ = ["RigidBody", "Snapshot", "MocapSource", "MocapError", "NatNetSource",
           "MotionCaptureSource", "to_pack_frame", "make_source", "register_source",
           "SOURCES", "UP_AXES"]

UP_AXES = ("y", "z")


class MocapError(Exception):
    """A source cannot be opened (missing package, no server, bad option); one line."""


class RigidBody(NamedTuple):
    id: Optional[int]  # None when the system does not say
    name: str
    position: tuple  # (x, y, z) metres, pack frame
    quaternion: tuple  # (qx, qy, qz, qw), pack frame
    tracking_valid: bool
    mean_error: Optional[float]  # metres (NatNet's mean marker error), None if unknown


class Snapshot(NamedTuple):
    time_s: float
    frame_number: int
    received_s: float
    latency: Optional[dict]
    bodies: dict  # name -> RigidBody


def _check_up_axis(up_axis) -> str:
    if up_axis not in UP_AXES:
        raise MocapError("up_axis must be 'y' (Motive's default) or 'z', got %r" % (up_axis,))
    return up_axis


def to_pack_frame(position, quaternion, up_axis="y"):
    """(position, quaternion) in the system's axes -> pack axes (Z up); see the module docstring."""
    x, y, z = position
    qx, qy, qz, qw = quaternion
    if up_axis == "y":
        return (x, -z, y), (qx, -qz, qy, qw)
    if up_axis == "z":
        return (x, y, z), (qx, qy, qz, qw)
    raise MocapError("up_axis must be 'y' or 'z', got %r" % (up_axis,))


class MocapSource:
    """The plug-in interface. Subclasses implement open / poll / close / stats."""

    name = "abstract"

    def open(self):
        raise NotImplementedError

    def poll(self, timeout_s: float = 0.0) -> Optional[Snapshot]:
        raise NotImplementedError

    def body_names(self):
        """The names of every body the system defines (tracked or not), or None if it does not
        say: host.relay.relay then names a configured body it does not stream."""
        return None

    def news(self) -> list:
        """One-line warnings of what the source refused or dropped since the last call
        (host.relay.relay shows them on its status line); [] when there is nothing to say."""
        return []

    def frames_received(self):
        """Frames the source has received so far, handed over or not (host.relay.relay tells a stall
        of its own from a silent mocap by it); None if the source does not count them."""
        return None

    def close(self):
        raise NotImplementedError

    def stats(self) -> dict:
        raise NotImplementedError

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc):
        self.close()


# --- NatNet (OptiTrack Motive, fake Motive) ----------------------------------------------
class NatNetSource(MocapSource):
    """Motive over NatNet via host.natnet.client.

    Options: ``server_ip``, ``up_axis`` ("y"), ``connect_timeout_s``, and any
    NatNetClient keyword (command_port, local_ip, multicast, multicast_group,
    data_port, keepalive_interval_s, max_drain_s ...). A body id missing from
    the model definitions is named ``"id<N>"`` until the definitions are fetched
    again: requested when a frame says the tracked models changed or while an id
    is unknown, at most once every ``modeldef_interval_s`` (a change flagged
    sooner is asked for when that time is up), so frames flagged "changed" by
    the hundred make a request a second, not one each.
    """

    name = "natnet"

    def __init__(self, server_ip="127.0.0.1", up_axis="y", connect_timeout_s=2.0,
                 modeldef_timeout_s=1.0, modeldef_interval_s=1.0, **client_options):
        self.up_axis = _check_up_axis(up_axis)
        self.connect_timeout_s = float(connect_timeout_s)
        self.modeldef_timeout_s = float(modeldef_timeout_s)
        self.modeldef_interval_s = float(modeldef_interval_s)
        self.client = _nc.NatNetClient(server_ip, **client_options)
        self._last_defs_request = None
        self._defs_wanted = False  # a change flagged before the interval was up
        self._defs_requests = 0
        self._news_mark = None  # the client's counts at the last news()
        self._unnamed = 0
        self._snapshots = 0
        self._names_of = self._body_names = None

    def open(self):
        try:
            self.client.connect(self.connect_timeout_s)
            self.client.request_model_defs(self.modeldef_timeout_s)
        except _nc.NatNetClientError as exc:
            self.client.close()
            raise MocapError("natnet: %s" % exc) from None
        self._last_defs_request = None  # answered: the first change is asked for at once
        return self

    def _refresh_defs(self, now, changed):
        # at most once per modeldef_interval_s; a change flagged sooner is asked for then
        self._defs_wanted = self._defs_wanted or changed
        if self._last_defs_request is None or now - self._last_defs_request >= self.modeldef_interval_s:
            self.client.send_modeldef_request()
            self._last_defs_request = now
            self._defs_wanted = False
            self._defs_requests += 1

    def _latency(self, frame) -> Optional[dict]:
        freq = self.client.server_info.high_res_clock_frequency if self.client.server_info else None
        mid = frame.camera_mid_exposure_timestamp
        if not freq or mid is None:
            return None
        received = frame.camera_data_received_timestamp
        transmit = frame.transmit_timestamp
        return {"camera_s": (received - mid) / freq,  # mid-exposure -> data at the PC
                "software_s": (transmit - received) / freq,  # Motive's processing
                "system_s": (transmit - mid) / freq}  # mid-exposure -> transmit

    def poll(self, timeout_s: float = 0.0) -> Optional[Snapshot]:
        frame = self.client.poll(timeout_s)
        if frame is None:
            return None
        now = time.monotonic()
        names = self.client.names
        bodies = {}
        missing = False
        for rb in frame.rigid_bodies:
            name = names.get(rb.id)
            if name is None:
                missing = True
                self._unnamed += 1
                name = "id%d" % rb.id
            pos, quat = to_pack_frame(rb.position, rb.orientation, self.up_axis)
            bodies[name] = RigidBody(rb.id, name, pos, quat, bool(rb.tracking_valid is not False),
                                     rb.mean_error)
        if missing or frame.tracked_models_changed or self._defs_wanted:
            self._refresh_defs(now, bool(frame.tracked_models_changed))
        received = self.client.last_frame_received_at
        self._snapshots += 1
        return Snapshot(frame.timestamp if frame.timestamp is not None else received,
                        frame.frame_number, received, self._latency(frame), bodies)

    def body_names(self):
        """The names of every rigid body in Motive's model definitions (streamed in each frame,
        tracked or not), or None before they are known."""
        names = self.client.names if self.client.model_defs is not None else None
        if names is None:
            return None
        if names is not self._names_of:
            self._names_of, self._body_names = names, frozenset(names.values())
        return self._body_names

    def close(self):
        self.client.close()

    def stats(self) -> dict:
        out = self.client.stats()
        out["snapshots"] = self._snapshots
        out["unnamed_bodies"] = self._unnamed
        out["modeldef_requests"] = self._defs_requests
        return out

    def frames_received(self):
        return self.client._counters["frames"]

    def news(self) -> list:
        """What the client refused, could not parse or left waiting since the last call (one
        line each), and a frame numbering it took anew."""
        st = self.client.stats()
        now = (st["refused"], st["malformed"], st["drain_cut"], st["renumbered"])
        old, self._news_mark = self._news_mark, now
        old = old or ({}, {}, 0, 0)
        out = []
        refused = {k: v - old[0].get(k, 0) for k, v in now[0].items() if v > old[0].get(k, 0)}
        if refused:
            c = self.client
            out.append("mocap: refused %d datagram(s) since the last status (%s; the last: %s): only the "
                       "server %s, ports %s, is listened to, and only for what was asked of it"
                       % (sum(refused.values()), ", ".join("%d %s" % (v, k.replace("_", " "))
                                                           for k, v in sorted(refused.items())),
                          st["last_refused"], c.server_address or c.server_ip,
                          " and ".join(map(str, c.server_ports()))))
        bad = {k: v - old[1].get(k, 0) for k, v in now[1].items() if v > old[1].get(k, 0)}
        if bad:
            kinds = ", ".join("%d %s" % (v, k) for k, v in sorted(bad.items()))
            out.append("mocap: %d datagram(s) from the server did not parse since the last status (%s; "
                       "the last: %s)" % (sum(bad.values()), kinds, st["last_error"]))
        if now[2] > old[2]:
            c = self.client
            out.append("mocap: %d poll(s) left datagrams waiting (more than %d, or %.0f ms of work, at once: "
                       "a flood?)" % (now[2] - old[2], c.max_packets_per_poll, 1000 * c.max_drain_s))
        if now[3] > old[3]:
            out.append("mocap: frame numbers went back and the new numbering was taken %d time(s) (after a "
                       "frame numbered ahead: a flipped bit or a spoofed frame; or a restarted server)"
                       % (now[3] - old[3]))
        return out


# --- libmotioncapture (optional) -----------------------------------------------------------
class MotionCaptureSource(MocapSource):
    """Any system libmotioncapture knows, through the optional ``motioncapture`` package.

    ``MotionCaptureSource("optitrack", hostname="192.168.1.10", interface_ip="192.168.1.20")``;
    the keyword options are libmotioncapture's own (strings): for optitrack
    ``hostname``, ``interface_ip``, ``port_command``. ``up_axis`` defaults to
    "y" for optitrack and must be given for other systems.

    What libmotioncapture gives, and so what this source gives: names and
    poses of the bodies tracked in the frame (for optitrack only bodies with
    tracking valid, the position including the model definition's offset),
    no ids, no mean error, no frame number or time stamp in the Python module:
    ``frame_number`` counts frames here and ``time_s`` is the receive time.
    Its optitrack backend needs multicast streaming, and its connect blocks
    without a timeout while holding the GIL, so for optitrack the server is
    first asked for NAT_SERVERINFO by host.natnet.client (``connect_timeout_s``).
    Its ``waitForNextFrame`` also blocks, so a daemon thread reads frames; it
    ends after close() once a frame arrives, after ``max_duration_s``, or
    with the process. libmotioncapture 1.1 handles NatNet 3.0 to 4.1; it
    crashes (SIGSEGV) on NatNet 4.2 model definitions, which carry a rigid
    body orientation it does not read: use ``natnet`` for 4.2.
    """

    name = "motioncapture"

    def __init__(self, system="optitrack", up_axis=None, connect_timeout_s=2.0,
                 max_duration_s=86400.0, **options):
        self.system = str(system)
        if up_axis is None:
            if not self.system.startswith("optitrack"):
                raise MocapError("motioncapture %r: say up_axis='y' or 'z' for this system"
                                 % self.system)
            up_axis = "y"
        self.up_axis = _check_up_axis(up_axis)
        self.connect_timeout_s = float(connect_timeout_s)
        self.max_duration_s = float(max_duration_s)
        self.options = {str(k): str(v) for k, v in options.items()}
        self._mc = None
        self._thread = None
        self._closing = threading.Event()
        self._cond = threading.Condition()
        self._pending = None
        self._counters = {"frames": 0, "returned": 0, "superseded": 0, "reader_errors": 0}
        self.last_error = None

    def _probe_optitrack(self):
        host = self.options.get("hostname", "localhost")
        probe = _nc.NatNetClient(host, command_port=int(self.options.get("port_command", 1510)),
                                 local_ip=self.options.get("interface_ip", "0.0.0.0"))
        try:
            info = probe.connect(self.connect_timeout_s)
        except _nc.NatNetClientError as exc:
            raise MocapError("motioncapture optitrack: %s" % exc) from None
        finally:
            probe.close()
        if info.is_multicast is False:
            raise MocapError("motioncapture optitrack: the server streams unicast; "
                             "libmotioncapture needs multicast")

    def open(self):
        try:
            import motioncapture  # noqa: PLC0415  optional, imported only when used
        except ImportError:
            raise MocapError("the 'motioncapture' package is not installed "
                             "(pip install motioncapture; it needs numpy)") from None
        if self.system == "optitrack":
            self._probe_optitrack()
        try:
            self._mc = motioncapture.connect(self.system, self.options)
        except (RuntimeError, ValueError, TypeError) as exc:
            raise MocapError("motioncapture %s: %s" % (self.system, exc)) from None
        self._closing.clear()
        self._thread = threading.Thread(target=self._reader, name="motioncapture-reader",
                                        daemon=True)
        self._thread.start()
        return self

    def _reader(self):
        end = time.monotonic() + self.max_duration_s
        number = 0
        while not self._closing.is_set() and time.monotonic() < end:
            try:
                self._mc.waitForNextFrame()  # blocks, GIL released
                raw = self._mc.rigidBodies
                received = time.monotonic()
                bodies = {}
                for name, rb in raw.items():
                    p = tuple(float(v) for v in rb.position)
                    r = rb.rotation
                    q = (float(r.x), float(r.y), float(r.z), float(r.w))
                    if not all(math.isfinite(v) for v in p + q):
                        continue
                    pos, quat = to_pack_frame(p, q, self.up_axis)
                    bodies[name] = RigidBody(None, name, pos, quat, True, None)
            except Exception as exc:  # keep reading; the error is counted
                self._counters["reader_errors"] += 1
                self.last_error = "%s: %s" % (type(exc).__name__, exc)
                time.sleep(0.01)
                continue
            number += 1
            with self._cond:
                self._counters["frames"] += 1
                if self._pending is not None:
                    self._counters["superseded"] += 1
                self._pending = Snapshot(received, number, received, None, bodies)
                self._cond.notify_all()

    def poll(self, timeout_s: float = 0.0) -> Optional[Snapshot]:
        with self._cond:
            if self._pending is None and timeout_s > 0:
                self._cond.wait(timeout_s)
            snap, self._pending = self._pending, None
            if snap is not None:
                self._counters["returned"] += 1
        return snap

    def close(self, timeout_s=1.0):
        """Stop the reader: it ends after the frame it is waiting for (up to ``timeout_s``).

        A reader still blocked (no frames coming) stays a daemon thread; if a frame
        then arrives while the interpreter shuts down, libmotioncapture's thread
        may abort the process at exit, so close before exiting while frames flow.
        """
        self._closing.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)

    def frames_received(self):
        return self._counters["frames"]

    def stats(self) -> dict:
        with self._cond:
            out = dict(self._counters)
        out["reader_alive"] = self._thread is not None and self._thread.is_alive()
        out["last_error"] = self.last_error
        return out


# --- registry ---------------------------------------------------------------------------------
def _replay_source(**options):
    from .replay import ReplaySource  # a recorded session (MCAP), see host/relay/replay.py
    return ReplaySource(**options)


def _pcapng_source(**options):
    from .pcapng_source import PcapngSource  # a Wireshark / tcpdump capture of Motive, see there
    return PcapngSource(**options)


SOURCES = {
    "natnet": NatNetSource,
    "motioncapture": MotionCaptureSource,
    "replay": _replay_source,
    "pcapng": _pcapng_source,
}


def register_source(name: str, factory):
    """Make ``make_source(name, **options)`` call ``factory(**options)``."""
    SOURCES[name] = factory


def make_source(name: str, **options) -> MocapSource:
    """A mocap source by name (not opened yet)."""
    factory = SOURCES.get(name)
    if factory is None:
        raise MocapError("unknown mocap source %r (known: %s)" % (name, ", ".join(sorted(SOURCES))))
    return factory(**options)
