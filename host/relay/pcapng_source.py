"""A Wireshark / tcpdump capture of a Motive session, played as if Motive were live.

    src = PcapngSource("motive.pcapng", speed=1.0)     # a MocapSource like NatNetSource
    src.open(); snap = src.poll(0.01); src.body_names(); src.stats(); src.close()

``open()`` reads the capture (host.natnet.pcapng) and picks what Motive sent: the server is the host
that sends NatNet frames (message id 7; ``server_ip`` picks one when several do), the data port
the port its frames go to (``data_port`` overrides). The layout version is the server's
NAT_SERVERINFO reply in the capture, anywhere in it; with none, ``natnet`` (e.g. "3.0") says.
Of the server's datagrams, frames to the data port and its NAT_SERVERINFO / NAT_MODELDEF replies
are played, in capture order; everything else (the client's requests, other hosts) is passed by.

``poll()`` returns frames at the capture's pace times ``speed`` (frames that fall due together:
the newest is returned, the others counted ``superseded``, as a live source does) or, with
``speed=0``, one per poll as fast as asked. The clock starts at the first poll, at the first
frame: what was captured before it (the connect, the model definitions) is played at once.
Bodies are named by the capture's first model definitions from the first frame on (a live
client has them from its connect), then by each later one as it is played; ``id<N>`` for a body
they do not define (as NatNetSource names them). ``finished`` turns True after the last frame; host.relay.relay.run then ends.

Bad input is one line naming the file (MocapError): unreadable, not pcapng (a classic pcap file
is told how to convert), no NatNet frames, no version. A capture cut short is played up to the
cut and said once (stderr; ``stats()["truncated"]``). A packet that does not parse is skipped and
counted (``stats()["malformed"]``, ``last_error`` "packet N: ..."). Packet N counts the UDP
datagrams of the capture from 1: Wireshark's number when it holds only unfragmented UDP.
"""

import sys
import time
from collections import Counter

from host import natnet as nn
from host.relay.mocap import MocapError, MocapSource, RigidBody, Snapshot, _check_up_axis, to_pack_frame
from host.natnet.pcapng import PcapngError, iter_udp

__all__ = ["PcapngSource", "read_capture"]

MAX_POLL_STEPS = 100000  # a poll sleeps at most this many times (bounded loop)
_PCAPNG_MAGIC = b"\x0a\x0d\x0d\x0a"
_PCAP_MAGICS = {bytes.fromhex(m) for m in ("a1b2c3d4", "d4c3b2a1", "a1b23c4d", "4d3cb2a1")}


def read_capture(path):
    """(the UDP datagrams of a pcapng file, a note if it is cut short or None); MocapError."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(4)
    except OSError as e:
        raise MocapError("pcapng: cannot read %s: %s" % (path, e.strerror or e)) from None
    if head in _PCAP_MAGICS:
        raise MocapError("pcapng: %s is a classic pcap file (tcpdump's format), not pcapng: convert it "
                         "(editcap -F pcapng IN OUT) or capture with dumpcap / tshark" % path)
    if head != _PCAPNG_MAGIC:
        raise MocapError("pcapng: %s is not a pcapng capture (no section header block first)" % path)
    datagrams = []
    try:
        for d in iter_udp(path):
            datagrams.append(d)
    except OSError as e:
        raise MocapError("pcapng: cannot read %s: %s" % (path, e.strerror or e)) from None
    except PcapngError as e:  # cut short (or damaged) here: what came before stands
        return datagrams, "%s ends early (%s): played the %d UDP packets before it" % (
            path, e, len(datagrams))
    return datagrams, None


def _is_frame(payload) -> bool:
    """A NatNet frame by its header: message id 7 and a payload length that fits."""
    return (nn.peek_message_id(payload) == nn.NAT_FRAMEOFDATA
            and 4 + int.from_bytes(payload[2:4], "little") <= len(payload))


def _latency(freq, frame):
    """As NatNetSource: seconds from the server's high-resolution ticks, or None."""
    mid = frame.camera_mid_exposure_timestamp
    if not freq or mid is None:
        return None
    received, transmit = frame.camera_data_received_timestamp, frame.transmit_timestamp
    return {"camera_s": (received - mid) / freq, "software_s": (transmit - received) / freq,
            "system_s": (transmit - mid) / freq}


class PcapngSource(MocapSource):
    """The frames of a pcapng capture of Motive as a mocap source (see the module docstring).

    ``clock`` and ``sleep`` (time.monotonic, time.sleep) are injectable for tests;
    ``warn`` says the one note on a capture cut short (default: a line on stderr).
    """

    name = "pcapng"

    def __init__(self, path, speed=1.0, up_axis="y", natnet=None, data_port=None, server_ip=None,
                 clock=time.monotonic, sleep=time.sleep, warn=None):
        self.path = str(path)
        if isinstance(speed, bool) or not isinstance(speed, (int, float)) or not 0 <= speed < float("inf"):
            raise MocapError("pcapng: speed must be a number >= 0 (0: as fast as possible), got %r" % (speed,))
        self.speed = float(speed)
        self.up_axis = _check_up_axis(up_axis)
        self.natnet = None
        if natnet is not None:
            try:
                self.natnet = nn.natnet_version(natnet)
            except nn.NatNetError as e:
                raise MocapError("pcapng: mocap.natnet: %s" % e) from None
        self.data_port = data_port
        self.server_ip = server_ip
        self.clock, self.sleep = clock, sleep
        self.warn = warn or (lambda line: print("pack: mocap: " + line, file=sys.stderr))
        self.finished = False
        self._queue = None
        self._reset()

    def _reset(self):
        self.server_info = None
        self.version = None
        self.truncated = None
        self._pos = 0
        self._w0 = None
        self._pending = None
        self._names = {}
        self._body_names = None
        self._counters = {"datagrams": 0, "played": 0, "frames": 0, "returned": 0, "superseded": 0,
                          "malformed": 0, "other_messages": 0, "unnamed_bodies": 0}
        self.last_error = None
        self.last_frame_number = None

    # --- opening: which server, which port, which version ---------------------------------
    def open(self):
        self.close()
        self._reset()
        datagrams, self.truncated = read_capture(self.path)
        self._counters["datagrams"] = len(datagrams)
        numbered = list(enumerate(datagrams, 1))
        server, port = self._pick(numbered)
        self.server_ip, self.data_port = server, port
        self.version = self._find_version(numbered, server)
        self._queue = self._schedule(numbered, server, port)
        self._check_frames()
        self._first_names()
        if self.truncated:
            self.warn(self.truncated)
        self.finished = False
        return self

    def _no_frames(self, what):
        cut = " (%s)" % self.truncated if self.truncated else ""
        return MocapError("pcapng: %s holds no NatNet frames (message id 7)%s%s" % (self.path, what, cut))

    def _pick(self, numbered):
        """(server ip, data port): the only ones sending / receiving frames, or the ones set."""
        frames = Counter((d.src_ip, d.dst_port) for _n, d in numbered if _is_frame(d.payload))
        servers = sorted({ip for ip, _p in frames})
        if not servers:
            raise self._no_frames("")
        server = self.server_ip
        if server is None:
            if len(servers) > 1:
                raise MocapError("pcapng: %s holds frames from several servers (%s): set mocap.server_ip"
                                 % (self.path, ", ".join(servers)))
            server = servers[0]
        elif server not in servers:
            raise self._no_frames(" from mocap.server_ip = %s (frames come from %s)" % (server, ", ".join(servers)))
        ports = Counter({p: n for (ip, p), n in frames.items() if ip == server})
        port = self.data_port
        if port is None:
            port = ports.most_common(1)[0][0]
        elif port not in ports:
            raise self._no_frames(" to mocap.data_port = %d (%s sends them to port %s)" % (
                port, server, ", ".join(map(str, sorted(ports)))))
        return server, port

    def _find_version(self, numbered, server):
        """The server's NatNet version from its first NAT_SERVERINFO, else mocap.natnet."""
        for n, d in numbered:
            if d.src_ip != server or nn.peek_message_id(d.payload) != nn.NAT_SERVERINFO:
                continue
            info, err = nn.try_parse_packet(d.payload, None)
            if err is not None:
                continue
            try:
                version = nn.natnet_version(info.natnet_version)
            except nn.NatNetError:
                raise MocapError("pcapng: %s: packet %d: server %s speaks NatNet %s, which host.natnet "
                                 "cannot parse" % (self.path, n, server,
                                                   ".".join(map(str, info.natnet_version)))) from None
            self.server_info = info
            return version
        if self.natnet is None:
            raise MocapError("pcapng: %s holds no NAT_SERVERINFO reply from %s (captured after the client "
                             "connected?): set mocap.natnet to the NatNet version Motive streams, e.g. "
                             "\"3.0\"" % (self.path, server))
        return self.natnet

    def _schedule(self, numbered, server, port):
        """[(seconds after the first frame, packet number, payload)] of what is played, up to the
        last frame; the times never step back."""
        played = [(n, d) for n, d in numbered if d.src_ip == server and (
            d.dst_port == port or nn.peek_message_id(d.payload) in (nn.NAT_SERVERINFO, nn.NAT_MODELDEF))]
        last = max(k for k, (_n, d) in enumerate(played) if _is_frame(d.payload))
        t0 = next(d.timestamp for _n, d in played if _is_frame(d.payload))
        out, t = [], 0.0
        for n, d in played[:last + 1]:
            t = max(t, d.timestamp - t0)
            out.append((t, n, d.payload))
        return out

    def _check_frames(self):
        """At least one frame parses in the version found, else one line saying why not."""
        first = None
        for _t, n, payload in self._queue:
            if _is_frame(payload):
                _msg, err = nn.try_parse_packet(payload, self.version)
                if err is None:
                    return
                first = first or (n, err)
        raise MocapError("pcapng: %s: no frame parses as NatNet %d.%d (packet %d: %s)%s" % (
            self.path, self.version[0], self.version[1], first[0], first[1],
            "" if self.server_info else ": is mocap.natnet right?"))

    def _first_names(self):
        """Name the bodies by the capture's first model definitions from the first frame on: a
        live client asks for them as it connects (NatNetSource.open), while a capture often
        holds a few frames before the client it watched did."""
        for _t, _n, payload in self._queue:
            if nn.peek_message_id(payload) == nn.NAT_MODELDEF:
                msg, err = nn.try_parse_packet(payload, self.version)
                if err is None and isinstance(msg, nn.ModelDefs):
                    self._names = msg.rigid_body_names()
                    self._body_names = frozenset(self._names.values())
                    return

    # --- playing ---------------------------------------------------------------------------
    def _play(self, n, payload):
        """One packet of the server's: a frame becomes pending (newest wins), model definitions
        name the bodies; one that does not parse is counted."""
        c = self._counters
        c["played"] += 1
        msg, err = nn.try_parse_packet(payload, self.version)
        if err is not None:
            c["malformed"] += 1
            self.last_error = "packet %d: %s" % (n, err)
        elif isinstance(msg, nn.Frame):
            c["frames"] += 1
            if self._pending is not None:
                c["superseded"] += 1
            self._pending = msg
        elif isinstance(msg, nn.ModelDefs):
            self._names = msg.rigid_body_names()
            self._body_names = frozenset(self._names.values())
        elif isinstance(msg, nn.ServerInfo):
            self.server_info = msg
        else:
            c["other_messages"] += 1

    def _due(self, k):
        return self._w0 + self._queue[k][0] / self.speed

    def _play_due(self, now):
        """Play every packet due by ``now`` (speed 0: up to the next frame)."""
        q = self._queue
        while self._pos < len(q):
            if self.speed == 0.0 and self._pending is not None:
                return
            if self.speed > 0.0 and self._due(self._pos) > now:
                return
            _t, n, payload = q[self._pos]
            self._pos += 1
            self._play(n, payload)

    def _snapshot(self, frame):
        bodies = {}
        for rb in frame.rigid_bodies:
            name = self._names.get(rb.id)
            if name is None:
                self._counters["unnamed_bodies"] += 1
                name = "id%d" % rb.id
            pos, quat = to_pack_frame(rb.position, rb.orientation, self.up_axis)
            bodies[name] = RigidBody(rb.id, name, pos, quat, rb.tracking_valid is not False, rb.mean_error)
        received = self.clock()
        freq = self.server_info.high_res_clock_frequency if self.server_info else None
        return Snapshot(frame.timestamp if frame.timestamp is not None else received,
                        frame.frame_number, received, _latency(freq, frame), bodies)

    def _take(self):
        frame, self._pending = self._pending, None
        self._counters["returned"] += 1
        self.last_frame_number = frame.frame_number
        self.finished = self._pos >= len(self._queue)
        return self._snapshot(frame)

    def poll(self, timeout_s: float = 0.0):
        if self._queue is None:
            return None
        start = self.clock()
        if self._w0 is None:
            self._w0 = start
        deadline = start + max(0.0, float(timeout_s))
        for _ in range(MAX_POLL_STEPS):
            now = self.clock()
            self._play_due(now)
            if self._pending is not None:
                return self._take()
            if self._pos >= len(self._queue):  # played out (the last frames did not parse)
                self.finished = True
                if now < deadline:
                    self.sleep(deadline - now)
                return None
            if now >= deadline:
                return None
            self.sleep(min(self._due(self._pos), deadline) - now)
        return None

    def body_names(self):
        """The rigid bodies of the model definitions played so far, or None before any."""
        return self._body_names

    def close(self):
        self._queue = None

    def stats(self) -> dict:
        out = dict(self._counters)
        out.update(server_ip=self.server_ip, data_port=self.data_port, finished=self.finished,
                   natnet_version=".".join(map(str, self.version)) if self.version else None,
                   last_frame_number=self.last_frame_number, last_error=self.last_error,
                   truncated=self.truncated)
        return out
