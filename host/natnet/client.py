"""NatNet client: talks to OptiTrack Motive (or host.standin.fake_motive) over UDP.

No threads; the caller drives it::

    client = NatNetClient("192.168.1.10", local_ip="192.168.1.20")
    info = client.connect()             # NAT_CONNECT -> NAT_SERVERINFO (version, multicast group)
    names = client.request_model_defs().rigid_body_names()   # {id: name}
    frame = client.poll(0.05)           # the newest NAT_FRAMEOFDATA, or None
    client.stats()                      # frames, superseded, gaps, malformed by reason ...
    client.close()

Channels, as Motive uses them:
- command: one UDP socket bound to (``local_ip``, ephemeral), talking to the
  server's command port (1510). Connect, model definitions, keep-alives and
  any other reply arrive here.
- data, multicast (the server says so in NAT_SERVERINFO, or ``multicast=True``):
  a socket bound to the data port (from NAT_SERVERINFO, default 1511) and
  joined to the group (from NAT_SERVERINFO, default 239.255.42.99) on the
  interface ``local_ip``. SO_REUSEADDR, so several clients on one host can
  listen.
- data, unicast: Motive sends frames to the address its client's connect /
  keep-alives come from, i.e. the command socket; the client sends
  NAT_KEEPALIVE every ``keepalive_interval_s`` (from poll()). A server that
  unicasts to a fixed port instead: pass ``data_port`` and a data socket is
  bound there too.

``poll(timeout_s)`` waits at most ``timeout_s`` for news, drains every socket
(up to ``max_packets_per_poll`` datagrams and ``max_drain_s`` of work: what is
left waits for the next poll) and returns the newest frame not returned
before, or None. It never raises for what arrives: packets that do not parse
are counted by reason (``short``, ``unknown_message``, ``truncated``,
``malformed``, ``no_version`` = a frame before the server's version is known,
``unexpected`` = a non-frame on a data socket) and dropped.

Only the server is listened to. Before anything is parsed, a datagram is
refused and counted (``stats()["refused"]``, by reason) when it
- comes from another address than the server's (``server_ip`` resolved), or
  from another port than its command port and its data port (the one
  NAT_SERVERINFO gives, else the multicast ``data_port``, else 1511; real
  Motive replies from 1510 and sends frames from 1511): ``not_server``;
- is a NAT_SERVERINFO or NAT_MODELDEF nobody asked for: each connect / model
  definition request lets one answer in, within ``reply_window_s``:
  ``unsolicited_serverinfo``, ``unsolicited_modeldef``.

Frame bookkeeping (``stats()``):
  frames        parsed frames received;
  returned      frames poll() returned;
  superseded    frames overtaken by a newer one before poll() returned them;
  out_of_order  frames not newer than one already seen (dropped);
  resets        backward jumps of more than ``reset_frames`` frame numbers,
                taken as a server restart / playback loop (the frame is kept);
  renumbered    frames kept although their number is not newer: newer by
                their time stamp than the newest seen, or the
                ``renumber_after``-th of a run of consecutive numbers. So one
                frame numbered far ahead (a flipped bit, a spoofed frame) costs
                at most renumber_after - 1 frames, not every frame after it;
  gaps, missing_frames   jumps forward in frame numbers and the frames skipped;
  drain_cut     polls that left datagrams waiting (count or time budget).
so ``frames == returned + superseded + out_of_order + (1 if a frame is pending)``.
"""

import select
import socket
import sys
import time

from host import natnet as nn

__all__ = ["NatNetClient", "NatNetClientError", "CLIENT_NATNET_VERSION",
           "DEFAULT_COMMAND_PORT", "DEFAULT_DATA_PORT", "DEFAULT_MULTICAST_GROUP"]

DEFAULT_COMMAND_PORT = 1510
DEFAULT_DATA_PORT = 1511
DEFAULT_MULTICAST_GROUP = "239.255.42.99"
CLIENT_NATNET_VERSION = (4, 2, 0, 0)  # the newest layout host.natnet parses
_RECV_SIZE = 65536
_RCVBUF = 1 << 20
_MAX_ANSWERS = 8  # answers let in by requests not yet answered, at most
_REFUSED_NAMES = {nn.NAT_SERVERINFO: "unsolicited_serverinfo", nn.NAT_MODELDEF: "unsolicited_modeldef"}


class NatNetClientError(Exception):
    """No answer from the server, or an answer this client cannot use (one line)."""


def _is_multicast_address(addr) -> bool:
    try:
        first = int(str(addr).split(".")[0])
        return 224 <= first <= 239 and len(socket.inet_aton(addr)) == 4
    except (ValueError, OSError):
        return False


def _udp_socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _RCVBUF)
    except OSError:
        pass
    return s


def open_multicast_socket(group: str, port: int, local_ip: str = "0.0.0.0") -> socket.socket:
    """A non-blocking socket receiving ``group``:``port`` on the interface with IP ``local_ip``."""
    s = _udp_socket()
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        # binding the group address filters out other groups on this port (Linux, macOS);
        # Windows only binds local addresses
        s.bind(("" if sys.platform == "win32" else group, port))
        s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                     socket.inet_aton(group) + socket.inet_aton(local_ip or "0.0.0.0"))
    except OSError:
        s.close()
        raise
    s.setblocking(False)
    return s


class NatNetClient:
    """One NatNet server's command and data channels (see the module docstring)."""

    def __init__(self, server_ip="127.0.0.1", *, command_port=DEFAULT_COMMAND_PORT,
                 local_ip="0.0.0.0", multicast=None, multicast_group=None, data_port=None,
                 natnet_version=CLIENT_NATNET_VERSION, app_name="robotic-pack",
                 app_version=(0, 1, 0, 0), keepalive_interval_s=1.0,
                 max_packets_per_poll=10000, reset_frames=1000, max_drain_s=0.005,
                 renumber_after=3, reply_window_s=2.0):
        self.server_ip = server_ip
        self.command_port = int(command_port)
        self.local_ip = local_ip or "0.0.0.0"
        self.multicast = multicast  # None: as the server says (multicast for 2.x servers)
        self.multicast_group = multicast_group
        self.data_port = data_port
        self.natnet_version = tuple(natnet_version)
        self.app_name = app_name
        self.app_version = tuple(app_version)
        self.keepalive_interval_s = float(keepalive_interval_s)
        self.max_packets_per_poll = int(max_packets_per_poll)
        self.reset_frames = int(reset_frames)
        self.max_drain_s = float(max_drain_s)
        self.renumber_after = max(1, int(renumber_after))
        self.reply_window_s = float(reply_window_s)

        self.server_info = None
        self.model_defs = None
        self.names = {}  # rigid body id -> name
        self.version = None  # the server's (major, minor)
        self.last_frame = None  # the last frame poll() returned
        self.last_frame_received_at = None  # time.monotonic() when it arrived
        self.last_response = None  # the last NAT_RESPONSE / NAT_ECHORESPONSE / message string
        self._pending = None  # (frame, received_at) newest frame not yet returned
        self._last_seen = None  # newest frame number seen
        self._last_stamp = None  # ... and its time stamp (None: the version sends none)
        self._run = None  # (frame number, length): consecutive frames refused as out of order
        self._asked = {nn.NAT_SERVERINFO: [0.0, 0], nn.NAT_MODELDEF: [0.0, 0]}  # [until, answers]
        self._last_keepalive = None
        self._data_socks = []
        self._cmd = None
        self._server_addr = None
        self._counters = {"packets": 0, "bytes": 0, "frames": 0, "returned": 0,
                          "superseded": 0, "out_of_order": 0, "resets": 0, "gaps": 0,
                          "missing_frames": 0, "keepalives_sent": 0, "socket_errors": 0,
                          "other_messages": 0, "renumbered": 0, "drain_cut": 0}
        self._malformed = {}
        self._cut = False  # the last poll left datagrams waiting
        self._work = 0.0  # seconds the last _pump spent reading and parsing
        self._refused = {}
        self.last_refused = None  # what the last refused datagram was, and where it came from
        self.last_error = None

    # --- sockets ------------------------------------------------------------------------
    @property
    def unicast(self) -> bool:
        return self.multicast is False

    @property
    def sockets(self) -> list:
        """The open sockets (command first); tests send junk to their addresses."""
        return ([self._cmd] if self._cmd is not None else []) + list(self._data_socks)

    def _open_command(self):
        if self._cmd is not None:
            return
        try:
            self._server_addr = (socket.gethostbyname(self.server_ip), self.command_port)
            s = _udp_socket()
            s.bind((self.local_ip, 0))
        except OSError as exc:
            raise NatNetClientError("cannot open the command socket on %s for server %s:%d: %s"
                                    % (self.local_ip, self.server_ip, self.command_port, exc)) from None
        s.setblocking(False)
        self._cmd = s

    def _open_data(self):
        info = self.server_info
        if self.multicast is None:
            self.multicast = True if info.is_multicast is None else bool(info.is_multicast)
        port = self.data_port
        if port is None and self.multicast:
            port = info.data_port or DEFAULT_DATA_PORT
        if self.multicast:
            group = self.multicast_group
            if group is None:
                group = info.multicast_address if _is_multicast_address(info.multicast_address) \
                    else DEFAULT_MULTICAST_GROUP
            try:
                self._data_socks.append(open_multicast_socket(group, port, self.local_ip))
            except OSError as exc:
                raise NatNetClientError("cannot receive multicast %s:%d on interface %s: %s"
                                        % (group, port, self.local_ip, exc)) from None
            self.multicast_group, self.data_port = group, port
        elif port:  # unicast to a fixed data port
            try:
                s = _udp_socket()
                s.bind((self.local_ip, port))
            except OSError as exc:
                raise NatNetClientError("cannot bind the data port %s:%d: %s"
                                        % (self.local_ip, port, exc)) from None
            s.setblocking(False)
            self._data_socks.append(s)

    def _ask(self, mid: int):
        """A request was sent: let one more answer of type mid in, within reply_window_s."""
        a = self._asked[mid]
        a[0] = time.monotonic() + self.reply_window_s
        a[1] = min(a[1] + 1, _MAX_ANSWERS)

    def _answer_expected(self, mid: int) -> bool:
        a = self._asked.get(mid)
        if a is None:
            return True
        if a[1] > 0 and time.monotonic() <= a[0]:
            a[1] -= 1
            return True
        return False

    @property
    def server_address(self):
        """The server's IPv4 address (server_ip resolved), once the command socket is open."""
        return self._server_addr[0] if self._server_addr else None

    def server_ports(self):
        """The ports the server sends from: its command port (replies) and data port (frames)."""
        return self._server_ports()

    def _server_ports(self):
        info = self.server_info
        data = (info.data_port if info is not None and info.data_port else None) or \
            (self.data_port if self.multicast and self.data_port else DEFAULT_DATA_PORT)
        return self.command_port, data

    def _send(self, data: bytes):
        try:
            self._cmd.sendto(data, self._server_addr)
        except OSError as exc:
            self._counters["socket_errors"] += 1
            self.last_error = "send: %s" % exc

    # --- command channel ---------------------------------------------------------------
    def connect(self, timeout_s=2.0, retry_s=0.5) -> nn.ServerInfo:
        """NAT_CONNECT until NAT_SERVERINFO arrives (at most ``timeout_s``); open the data socket."""
        self._open_command()
        request = nn.encode_connect(nn.ConnectRequest(self.app_name, self.app_version,
                                                      self.natnet_version))
        self.server_info = self.version = None
        self._wait(lambda: self.server_info is not None, timeout_s, request, retry_s, nn.NAT_SERVERINFO)
        if self.server_info is None:
            raise NatNetClientError("no NAT_SERVERINFO from %s:%d within %g s"
                                    % (self.server_ip, self.command_port, timeout_s))
        if self.version is None:
            v = self.server_info.natnet_version
            raise NatNetClientError("server %r speaks NatNet %s, which this client cannot parse"
                                    % (self.server_info.app_name, ".".join(map(str, v))))
        if not self._data_socks:
            self._open_data()
        if self.unicast:
            self.send_keepalive()
        return self.server_info

    def request_model_defs(self, timeout_s=1.0, retry_s=0.5) -> nn.ModelDefs:
        """NAT_REQUEST_MODELDEF until NAT_MODELDEF arrives; updates ``names``."""
        if self.version is None:
            raise NatNetClientError("connect() first: the model definitions' layout depends "
                                    "on the server's NatNet version")
        self.model_defs = None
        self._wait(lambda: self.model_defs is not None, timeout_s,
                   nn.encode_request_modeldef(), retry_s, nn.NAT_MODELDEF)
        if self.model_defs is None:
            raise NatNetClientError("no NAT_MODELDEF from %s:%d within %g s"
                                    % (self.server_ip, self.command_port, timeout_s))
        return self.model_defs

    def send_modeldef_request(self):
        """NAT_REQUEST_MODELDEF without waiting: the answer updates ``names`` during poll()."""
        self._send(nn.encode_request_modeldef())
        self._ask(nn.NAT_MODELDEF)

    def send_keepalive(self):
        self._send(nn.encode_keepalive())
        self._counters["keepalives_sent"] += 1
        self._last_keepalive = time.monotonic()

    def send_request(self, command: str):
        """Send a NAT_REQUEST command string; the answer lands in ``last_response`` (via poll)."""
        self._send(nn.encode_request(nn.Request(command)))

    def _wait(self, done, timeout_s, request, retry_s, answer=None):
        end = time.monotonic() + timeout_s
        next_send = 0.0
        for _ in range(int(timeout_s / 0.0001) + 10):  # bounded; each turn sleeps in select
            now = time.monotonic()
            if done() or now >= end:
                return
            if now >= next_send:
                self._send(request)
                if answer is not None:
                    self._ask(answer)
                next_send = now + retry_s
            self._pump(min(end, next_send) - now)

    # --- receiving ------------------------------------------------------------------------
    def _bad(self, reason: str, detail=None):
        self._malformed[reason] = self._malformed.get(reason, 0) + 1
        self.last_error = "%s: %s" % (reason, detail) if detail else reason

    def _classify(self, data) -> str:
        if len(data) < 4:
            return "short"
        mid = nn.peek_message_id(data)
        if mid not in nn.MESSAGE_NAMES:
            return "unknown_message"
        if int.from_bytes(data[2:4], "little") > len(data) - 4:
            return "truncated"
        return "malformed"

    def _refuse(self, reason: str, mid: int, addr):
        self._refused[reason] = self._refused.get(reason, 0) + 1
        self.last_refused = "%s from %s:%s" % (nn.MESSAGE_NAMES.get(mid, "message id %d" % mid),
                                               addr[0] if addr else "?", addr[1] if addr else "?")

    def _handle(self, data: bytes, received_at: float, on_data_socket: bool, addr=None):
        self._counters["packets"] += 1
        self._counters["bytes"] += len(data)
        mid = nn.peek_message_id(data)
        if addr is not None:  # only the server, and only what was asked of it (module docstring)
            if addr[0] != self._server_addr[0] or addr[1] not in self._server_ports():
                self._refuse("not_server", mid, addr)
                return
            if mid in _REFUSED_NAMES and not on_data_socket and not self._answer_expected(mid):
                self._refuse(_REFUSED_NAMES[mid], mid, addr)
                return
        if mid in (nn.NAT_FRAMEOFDATA, nn.NAT_MODELDEF) and self.version is None:
            self._bad("no_version", nn.MESSAGE_NAMES[mid])
            return
        msg, err = nn.try_parse_packet(data, self.version)
        if err is not None:
            self._bad(self._classify(data), err)
            return
        if isinstance(msg, nn.Frame):
            self._on_frame(msg, received_at)
        elif on_data_socket:
            self._bad("unexpected", type(msg).__name__)
        elif isinstance(msg, nn.ServerInfo):
            # the version first: frames may follow in the same drain
            self.server_info = msg
            try:
                self.version = nn.natnet_version(msg.natnet_version)
            except nn.NatNetError:
                self.version = None
        elif isinstance(msg, nn.ModelDefs):
            self.model_defs = msg
            self.names = msg.rigid_body_names()
        elif isinstance(msg, (nn.Response, nn.EchoResponse, nn.MessageString,
                              nn.UnrecognizedRequest)):
            self.last_response = msg
            self._counters["other_messages"] += 1
        else:
            self._counters["other_messages"] += 1

    def _on_frame(self, frame: nn.Frame, received_at: float):
        c = self._counters
        c["frames"] += 1
        n = frame.frame_number
        stamp = frame.timestamp
        last = self._last_seen
        if last is not None and n <= last:
            if last - n > self.reset_frames:
                c["resets"] += 1
            elif stamp is not None and self._last_stamp is not None and stamp > self._last_stamp:
                c["renumbered"] += 1  # newer by its time stamp: the frame numbered `last` jumped
            else:
                run = self._run
                k = run[1] + 1 if run is not None and 0 < n - run[0] <= 16 else 1
                if k < self.renumber_after:
                    self._run = (n, k)
                    c["out_of_order"] += 1
                    return
                c["renumbered"] += 1  # a run of consecutive numbers: the new numbering
        elif last is not None and n > last + 1:
            c["gaps"] += 1
            c["missing_frames"] += n - last - 1
        self._last_seen = n
        self._last_stamp = stamp if isinstance(stamp, float) and stamp == stamp else None
        self._run = None
        if self._pending is not None:
            c["superseded"] += 1
        self._pending = (frame, received_at)

    def _drain(self, sock, on_data_socket: bool, budget: int, until: float) -> int:
        """Read what is waiting on ``sock``: at most ``budget`` datagrams, and none once
        time.monotonic() has passed ``until`` (one at least); return the count."""
        n = 0
        while n < budget:
            try:
                data, addr = sock.recvfrom(_RECV_SIZE)
            except (BlockingIOError, InterruptedError):
                return n
            except OSError as exc:  # e.g. ICMP errors surfacing on Windows
                self._counters["socket_errors"] += 1
                self.last_error = "recv: %s" % exc
                n += 1
                continue
            n += 1
            now = time.monotonic()
            self._handle(data, now, on_data_socket, addr)
            if time.monotonic() >= until:
                break
        self._cut = True  # datagrams may be waiting still
        return n

    def _pump(self, timeout_s: float, work_s=None) -> int:
        """Wait up to ``timeout_s`` for any socket, then drain all for at most ``work_s``
        (default max_drain_s); return datagrams read. self._work: the time it drained."""
        self._work = 0.0
        socks = self.sockets
        if not socks:
            return 0
        try:
            readable, _, _ = select.select(socks, [], [], max(0.0, timeout_s))
        except (OSError, ValueError) as exc:
            self._counters["socket_errors"] += 1
            self.last_error = "select: %s" % exc
            return 0
        if not readable:
            return 0
        budget = self.max_packets_per_poll
        t0 = time.monotonic()
        until = t0 + (self.max_drain_s if work_s is None else work_s)
        total = 0
        for s in socks:  # drain every socket, not only the readable ones: frames are newest-wins
            if total >= budget or (total and time.monotonic() >= until):
                self._cut = True
                break
            total += self._drain(s, s is not self._cmd, budget - total, until)
        self._work = time.monotonic() - t0
        return total

    def poll(self, timeout_s: float = 0.0):
        """The newest frame not returned before, waiting at most ``timeout_s``; or None.

        Sends the unicast keep-alive when it is due. Never raises for received data.
        """
        if self._cmd is None:
            return None
        now = time.monotonic()
        if self.unicast and self.server_info is not None and (
                self._last_keepalive is None or now - self._last_keepalive >= self.keepalive_interval_s):
            self.send_keepalive()
        end = now + max(0.0, timeout_s)
        self._cut = False
        work = self.max_drain_s  # of reading and parsing, this poll; the rest waits for the next
        for _ in range(int(max(0.0, timeout_s) / 0.0005) + 2):  # bounded; select sleeps
            self._pump(0.0 if self._pending is not None else max(0.0, end - time.monotonic()), work)
            work -= self._work
            if self._pending is not None or time.monotonic() >= end or work <= 0.0:
                break
        if self._cut:
            self._counters["drain_cut"] += 1
        if self._pending is None:
            return None
        frame, received_at = self._pending
        self._pending = None
        self._counters["returned"] += 1
        self.last_frame, self.last_frame_received_at = frame, received_at
        return frame

    # --- stats, closing -----------------------------------------------------------------
    def stats(self) -> dict:
        out = dict(self._counters)
        out["malformed"] = dict(self._malformed)
        out["malformed_total"] = sum(self._malformed.values())
        out["refused"] = dict(self._refused)
        out["refused_total"] = sum(self._refused.values())
        out["last_refused"] = self.last_refused
        out["last_frame_number"] = self._last_seen
        out["last_error"] = self.last_error
        return out

    def close(self):
        """Close every socket (a NAT_DISCONNECT first, in unicast mode). Idempotent."""
        if self._cmd is not None and self.unicast and self.server_info is not None:
            self._send(nn.encode_disconnect())
        for s in self.sockets:
            try:
                s.close()
            except OSError:
                pass
        self._cmd = None
        self._data_socks = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
