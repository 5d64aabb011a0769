"""A fake OptiTrack Motive: a NatNet server on real UDP sockets.

It lets the relay (and any other NatNet client) run against the simulator
exactly as it runs against Motive in the lab: same ports, same messages, same
bytes (encoded by ``host.natnet``, whose layouts are checked against real
Motive captures).

What it does, modelled on a real Motive 2.1 session (testdata traffic.pcapng):

- command socket (``command_port``, 1510 like Motive; 0 = ephemeral):
  NAT_CONNECT / NAT_DISCOVERY -> NAT_SERVERINFO (any payload is accepted:
  some clients send a bare header or "Ping"); NAT_REQUEST_MODELDEF ->
  NAT_MODELDEF; NAT_ECHOREQUEST -> NAT_ECHORESPONSE (server ticks);
  NAT_REQUEST_FRAMEOFDATA -> the latest frame; NAT_REQUEST "FrameRate" ->
  float, "AnalogSamplesPerMocapFrame" -> int 0, any other command ->
  NAT_UNRECOGNIZED_REQUEST (as Motive 2.1 answers "TestRequest");
  NAT_KEEPALIVE -> no answer. A connect or keep-alive registers its sender
  address as a unicast subscriber (dropped after ``client_timeout_s`` of
  silence, or on NAT_DISCONNECT). Unparseable commands are counted, never
  answered.
- data socket, bound to (``interface``, ``data_port``) like Motive's 1511
  (0 = ephemeral: its own port is then the data port it advertises): frames
  at ``rate_hz``, multicast to (``multicast_group``, data port) out of
  ``interface`` (IP_MULTICAST_IF) or, in unicast mode, to every subscriber
  address (the client's command socket, as Motive does).

Frames: frame numbers increase by one per camera frame; the frame timestamp
is ``frame_number / rate_hz`` seconds (as in the real capture:
162734 / 120 = 1356.1167 s). The three high-resolution stamps count ticks of
a ``clock_frequency`` Hz clock (default 10 MHz) derived from
time.perf_counter: mid-exposure is the frame's nominal camera time, data
received = mid-exposure + ``camera_latency_s``, transmit = the actual send
time (about data received + ``software_latency_s``). The 4.1+ precision (PTP)
timestamp is sent as 0 (no precision clock). Rigid bodies carry id, pose,
mean error and the tracking-valid flag; no markers are streamed. Model
definitions list one rigid body per served body (parent -1, zero offset);
when the set of bodies changes, the definitions follow and that frame sets
the "tracked models changed" flag.

``bodies_fn(t)`` gets the frame's time in seconds since the first frame and
returns rigid bodies in Motive's frame (Y up, metres) as tuples
``(id, name, position, quaternion)`` with an optional 5th item tracking_valid
(default True) and 6th mean_error (default 0.0); quaternions are
(qx, qy, qz, qw).

    with FakeMotive(lambda t: [(1, "robot1", (t, 0.1, 0.0), (0, 0, 0, 1))],
                    version=(4, 1), command_port=0, data_port=0) as fake:
        ...  # a client connects to fake.command_address

``stream=False`` sends no frames by itself: the caller sends frame k with
``send_frame(k)`` (deterministic tests); the command channel is still served.

Every loop is bounded: ``start(duration_s)`` serves from a daemon thread that
stops by itself after duration_s (default ``max_duration_s``); ``stop()``
ends it sooner. ``serve_for(seconds)`` serves from the calling thread.
"""

import argparse
import math
import select
import socket
import sys
import threading
import time

from host import natnet as nn

DEFAULT_COMMAND_PORT = 1510
DEFAULT_DATA_PORT = 1511
DEFAULT_MULTICAST_GROUP = "239.255.42.99"
DEFAULT_CLOCK_FREQUENCY = 10_000_000  # ticks per second of the high-res clock

_MAX_COMMANDS_PER_WAKE = 256  # commands handled between two frame deadlines, at most
_MAX_CATCH_UP_S = 0.5  # later than this behind schedule: skip frames instead of bursting
_MAX_WAIT_S = 0.05  # the serving loop looks at stop() at least this often


def _body_tuple(item):
    """(id, name, position, quaternion[, tracking_valid[, mean_error]]) -> 6-tuple."""
    if len(item) < 4 or len(item) > 6:
        raise ValueError("a body is (id, name, position, quaternion[, tracking_valid[, mean_error]]), "
                         "got %r" % (item,))
    body_id, name, pos, quat = item[:4]
    valid = bool(item[4]) if len(item) > 4 else True
    err = float(item[5]) if len(item) > 5 else 0.0
    pos = tuple(float(p) for p in pos)
    quat = tuple(float(q) for q in quat)
    if len(pos) != 3 or len(quat) != 4:
        raise ValueError("body %r: position needs 3 numbers and quaternion 4" % (name,))
    return int(body_id), str(name), pos, quat, valid, err


class FakeMotive:
    """A NatNet server streaming ``bodies_fn(t)`` (see the module docstring)."""

    def __init__(self, bodies_fn, version=(4, 1), rate_hz=120.0,
                 command_port=DEFAULT_COMMAND_PORT, data_port=DEFAULT_DATA_PORT,
                 multicast=True, interface="127.0.0.1",
                 multicast_group=DEFAULT_MULTICAST_GROUP, multicast_ttl=1,
                 clock_frequency=DEFAULT_CLOCK_FREQUENCY, camera_latency_s=0.004,
                 software_latency_s=0.001, app_name="Motive", app_version=None,
                 client_timeout_s=10.0, max_duration_s=3600.0, first_frame_number=1,
                 stream=True):
        self.version = nn.natnet_version(version)
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError("rate_hz must be positive, got %r" % (rate_hz,))
        for name, port in (("command_port", command_port), ("data_port", data_port)):
            if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
                raise ValueError("%s must be a UDP port 0..65535, got %r" % (name, port))
        if multicast:
            _multicast(multicast_group)  # ValueError for a group outside 224.0.0.0/4
        self.bodies_fn = bodies_fn
        self.rate_hz = float(rate_hz)
        self.multicast = bool(multicast)
        self.interface = interface
        self.multicast_group = multicast_group
        self.clock_frequency = int(clock_frequency)
        self.camera_latency_s = float(camera_latency_s)
        self.software_latency_s = float(software_latency_s)
        self.app_name = app_name
        self.app_version = tuple(app_version) if app_version else self._default_app_version()
        self.client_timeout_s = float(client_timeout_s)
        self.max_duration_s = float(max_duration_s)
        self.first_frame_number = int(first_frame_number)
        self.stream = bool(stream)  # False: frames only when send_frame(k) is called

        self._cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._cmd.bind((interface, command_port))
            # SO_REUSEADDR so that clients on this host can bind 0.0.0.0:data_port too
            # (libmotioncapture does, with SO_REUSEADDR)
            self._data.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._data.bind((interface, data_port))
            if self.multicast:
                self._data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF,
                                      socket.inet_aton(interface))
                self._data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, int(multicast_ttl))
                self._data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        except OSError:
            self._cmd.close()
            self._data.close()
            raise
        self._cmd.setblocking(False)
        self._data.setblocking(False)
        self.command_port = self._cmd.getsockname()[1]
        self.data_port = self._data.getsockname()[1]

        self._clients = {}  # unicast subscriber address -> monotonic time last heard
        self._defs_ids = None  # the body ids the model definitions were built for
        self._defs = nn.ModelDefs([])
        self._last_frame = None  # bytes of the latest frame
        self._k = 0  # index of the next frame to send
        self._t0 = None  # perf_counter of frame 0's mid-exposure
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = None
        self._closed = False
        self.counters = {"frames_sent": 0, "frames_skipped": 0, "send_errors": 0,
                         "commands": 0, "bad_commands": 0, "connects": 0,
                         "modeldef_requests": 0, "echo_requests": 0, "keepalives": 0,
                         "bodies_fn_errors": 0}

    def _default_app_version(self):
        # a Motive release that speaks this NatNet version by default
        return {(3, 0): (2, 1, 0, 0), (3, 1): (2, 2, 0, 0), (4, 0): (3, 0, 0, 0),
                (4, 1): (3, 1, 0, 0), (4, 2): (3, 2, 0, 0)}.get(self.version, (0, 0, 0, 0))

    # --- addresses and stats ---------------------------------------------------------
    @property
    def command_address(self):
        return (self.interface, self.command_port)

    @property
    def clients(self):
        with self._lock:
            return sorted(self._clients)

    def stats(self) -> dict:
        with self._lock:
            out = dict(self.counters)
            out["unicast_clients"] = len(self._clients)
        return out

    # --- clock --------------------------------------------------------------------------
    def ticks(self, at=None) -> int:
        """The high-res clock (``clock_frequency`` ticks/s) at perf_counter time ``at`` (now)."""
        return int((time.perf_counter() if at is None else at) * self.clock_frequency)

    # --- messages -------------------------------------------------------------------------
    def server_info(self) -> nn.ServerInfo:
        info = nn.ServerInfo(self.app_name, self.app_version, self.version + (0, 0))
        if self.version >= (3, 0):
            info.high_res_clock_frequency = self.clock_frequency
            info.data_port = self.data_port
            info.is_multicast = self.multicast
            info.multicast_address = self.multicast_group if self.multicast else "0.0.0.0"
        return info

    def model_defs(self) -> nn.ModelDefs:
        return self._defs

    def _bodies(self, t):
        try:
            return [_body_tuple(b) for b in self.bodies_fn(t)]
        except Exception:  # a broken scenario must not kill the server; it is counted
            self.counters["bodies_fn_errors"] += 1
            return None

    def _update_defs(self, bodies) -> bool:
        ids = tuple((b[0], b[1]) for b in bodies)
        if ids == self._defs_ids:
            return False
        changed = self._defs_ids is not None
        self._defs_ids = ids
        self._defs = nn.ModelDefs([nn.RigidBodyDescription(name=name, id=i, parent_id=-1,
                                                           offset=(0.0, 0.0, 0.0), markers=[])
                                   for i, name in ids])
        return changed

    def make_frame(self, k: int, transmit_at=None) -> nn.Frame:
        """Frame index ``k`` (0 = the first), with the bodies of bodies_fn(k / rate)."""
        t = k / self.rate_hz
        bodies = self._bodies(t)
        if bodies is None:
            bodies = []
        changed = self._update_defs(bodies)
        t0 = self._t0 if self._t0 is not None else time.perf_counter()
        mid = t0 + t
        received = mid + self.camera_latency_s
        transmit = transmit_at if transmit_at is not None else received + self.software_latency_s
        number = self.first_frame_number + k
        return nn.Frame(
            frame_number=number,
            rigid_bodies=[nn.RigidBody(id=i, position=p, orientation=q, mean_error=e,
                                       params=1 if valid else 0)
                          for i, _name, p, q, valid, e in bodies],
            timestamp=number / self.rate_hz,
            camera_mid_exposure_timestamp=self.ticks(mid),
            camera_data_received_timestamp=self.ticks(received),
            transmit_timestamp=max(self.ticks(transmit), self.ticks(received)),
            precision_timestamp_secs=0, precision_timestamp_frac_secs=0,
            params=0x02 if changed else 0,
        )

    # --- command channel -------------------------------------------------------------
    def _reply(self, data: bytes, addr):
        try:
            self._cmd.sendto(data, addr)
        except OSError:
            self.counters["send_errors"] += 1

    def _subscribe(self, addr, now):
        with self._lock:
            self._clients[addr] = now

    def handle_command(self, data: bytes, addr, now=None):
        """Answer one command-channel datagram from ``addr``."""
        now = time.monotonic() if now is None else now
        self.counters["commands"] += 1
        mid = nn.peek_message_id(data)
        if mid in (nn.NAT_CONNECT, nn.NAT_DISCOVERY):
            # answered whatever the payload (libmotioncapture sends a bare header, the
            # PyPI natnet client "Ping"); the sender's NatNet version does not matter
            # to a server that streams one bitstream version
            self.counters["connects"] += 1
            if mid == nn.NAT_CONNECT:
                self._subscribe(addr, now)
            self._reply(nn.encode_serverinfo(self.server_info()), addr)
            return
        msg, err = nn.try_parse_packet(data, self.version)
        if err is not None:
            self.counters["bad_commands"] += 1
            return
        if isinstance(msg, nn.RequestModelDef):
            self.counters["modeldef_requests"] += 1
            if self._defs_ids is None:
                bodies = self._bodies(0.0)
                self._update_defs(bodies or [])
            self._reply(nn.encode_modeldef(self._defs, self.version), addr)
        elif isinstance(msg, nn.EchoRequest):
            self.counters["echo_requests"] += 1
            self._reply(nn.encode_echo_response(nn.EchoResponse(msg.timestamp, self.ticks())), addr)
        elif isinstance(msg, nn.KeepAlive):
            self.counters["keepalives"] += 1
            self._subscribe(addr, now)
        elif isinstance(msg, nn.Disconnect):
            with self._lock:
                self._clients.pop(addr, None)
        elif isinstance(msg, nn.RequestFrameOfData):
            if self._last_frame is not None:
                self._reply(self._last_frame, addr)
        elif isinstance(msg, nn.Request):
            command = msg.command.split(",", 1)[0].strip()
            if command == "FrameRate":
                self._reply(nn.encode_response(nn.Response.of_float(self.rate_hz)), addr)
            elif command == "AnalogSamplesPerMocapFrame":
                self._reply(nn.encode_response(nn.Response.of_int(0)), addr)
            else:
                block = nn.encode_connect(nn.ConnectRequest("NatNetLib", self.app_version,
                                                            self.version + (0, 0)))[4:]
                self._reply(nn.encode_unrecognized_request(nn.UnrecognizedRequest(block)), addr)
        else:  # a server-side message sent to a server: ignore
            self.counters["bad_commands"] += 1

    def _drain_commands(self):
        for _ in range(_MAX_COMMANDS_PER_WAKE):
            try:
                data, addr = self._cmd.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP port unreachable reported on Windows
                continue
            self.handle_command(data, addr)

    # --- data channel ------------------------------------------------------------------
    def _targets(self, now):
        if self.multicast:
            return [(self.multicast_group, self.data_port)]
        with self._lock:
            for addr, heard in list(self._clients.items()):
                if now - heard > self.client_timeout_s:
                    del self._clients[addr]
            return list(self._clients)

    def send_frame(self, k: int):
        """Build and send frame ``k`` now."""
        frame = self.make_frame(k, transmit_at=time.perf_counter())
        data = nn.encode_frame(frame, self.version)
        self._last_frame = data
        for target in self._targets(time.monotonic()):
            try:
                self._data.sendto(data, target)
            except OSError:
                self.counters["send_errors"] += 1
        self.counters["frames_sent"] += 1

    def _send_due(self):
        """Send every frame whose send time has come; return the next send time."""
        if not self.stream:
            return math.inf
        period = 1.0 / self.rate_hz
        delay = self.camera_latency_s + self.software_latency_s
        now = time.perf_counter()
        due = self._t0 + self._k * period + delay
        if now - due > _MAX_CATCH_UP_S:  # far behind (process stalled): drop, as cameras would
            skip = int((now - due) / period)
            self._k += skip
            self.counters["frames_skipped"] += skip
            due = self._t0 + self._k * period + delay
        for _ in range(int(_MAX_CATCH_UP_S * self.rate_hz) + 1):
            if due > now:
                break
            self.send_frame(self._k)
            self._k += 1
            due = self._t0 + self._k * period + delay
        return due

    # --- serving -----------------------------------------------------------------------
    def serve_for(self, seconds: float):
        """Serve commands and stream frames from this thread for ``seconds``."""
        if self._closed:
            raise RuntimeError("FakeMotive is closed")
        end = time.perf_counter() + max(0.0, float(seconds))
        if self._t0 is None:
            self._t0 = time.perf_counter() - self.camera_latency_s - self.software_latency_s
        max_wakes = int((seconds + 1.0) * (self.rate_hz + 1000 + 1.0 / _MAX_WAIT_S)) + 10
        for _ in range(max_wakes):
            if self._stop.is_set():
                break
            next_due = self._send_due()
            now = time.perf_counter()
            if now >= end:
                break
            wait = max(0.0, min(next_due, end, now + _MAX_WAIT_S) - now)
            try:
                readable, _, _ = select.select([self._cmd], [], [], wait)
            except (OSError, ValueError):  # socket closed under us
                break
            if readable:
                self._drain_commands()

    def start(self, duration_s=None):
        """Serve from a daemon thread for ``duration_s`` (default max_duration_s) or until stop()."""
        if self._thread is not None and self._thread.is_alive():
            raise RuntimeError("FakeMotive already started")
        self._stop.clear()
        duration = self.max_duration_s if duration_s is None else float(duration_s)
        self._thread = threading.Thread(target=self.serve_for, args=(duration,),
                                        name="fake-motive", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s=2.0):
        """Stop the thread (if any) and close the sockets."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        if not self._closed:
            self._closed = True
            self._cmd.close()
            self._data.close()

    close = stop

    def __enter__(self):
        if self._thread is None:
            self.start()
        return self

    def __exit__(self, *exc):
        self.stop()


# --- demo bodies and the command line ------------------------------------------------------
def demo_bodies(t: float, n: int = 3):
    """``n`` bodies circling at 0.5 m/s, yawing about Motive's vertical (Y) axis."""
    out = []
    for i in range(n):
        phase = 2.0 * math.pi * i / max(n, 1)
        w = 0.5  # rad/s on a 1 m circle
        a = w * t + phase
        pos = (math.cos(a), 0.11, -math.sin(a))  # Y up: the floor is the x-z plane
        yaw = a + math.pi / 2  # facing along the circle
        quat = (0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2))
        out.append((i + 1, "robot%d" % (i + 1), pos, quat))
    return out


def _positive(text, hi=1e7):
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and 0 < v <= hi):
        raise ValueError("must be a number in (0, %g]" % hi)
    return v


def _rate(text):
    return _positive(text, 10000)


def _port(text):
    try:
        v = int(text)
    except ValueError:
        v = -1
    if not 0 <= v <= 65535:
        raise ValueError("must be a UDP port 0..65535 (0: any free one)")
    return v


def _ipv4(text):
    from host.args import host_problem  # noqa: PLC0415
    if host_problem(text) or not all(c.isdigit() or c == "." for c in text):
        raise ValueError("must be an IPv4 address (four numbers 0..255)")
    return text


def _multicast(text):
    from host.args import is_multicast  # noqa: PLC0415
    if not (isinstance(text, str) and is_multicast(text)):
        raise ValueError("must be a multicast IPv4 address (224.0.0.0 to 239.255.255.255)")
    return text


def _checked(convert):
    """An argparse action that converts with `convert` and, for a bad value, ends the program
    with one line `pack: fake-motive: --flag: problem, got 'value'` and exit status 1."""
    class Checked(argparse.Action):
        def __call__(self, parser, namespace, values, option_string=None):
            try:
                setattr(namespace, self.dest, convert(values))
            except ValueError as e:
                parser.exit(1, "%s: %s: %s, got %r\n" % (parser.prog.replace(" ", ": ", 1), option_string,
                                                          e, values))
    return Checked


def add_server_arguments(p):
    """The server's command-line options (shared by `pack fake-motive`); a bad value is one line
    naming the option, exit status 1."""
    p.add_argument("--natnet", default="4.1",
                   help="NatNet version to speak: 2.5 to 2.11, 3.0, 3.1, 4.0, 4.1 or 4.2 (default 4.1)")
    p.add_argument("--rate-hz", action=_checked(_rate), default=120.0,
                   help="frames per second, in (0, 10000] (default 120)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--multicast", dest="multicast", action="store_true", default=True)
    mode.add_argument("--unicast", dest="multicast", action="store_false")
    p.add_argument("--command-port", action=_checked(_port), default=DEFAULT_COMMAND_PORT,
                   help="UDP port for commands (default 1510; 0: any free one)")
    p.add_argument("--data-port", action=_checked(_port), default=DEFAULT_DATA_PORT,
                   help="UDP port frames are sent from and to (default 1511; 0: any free one)")
    p.add_argument("--interface", action=_checked(_ipv4), default="127.0.0.1",
                   help="local IP to serve on (and multicast from)")
    p.add_argument("--multicast-group", action=_checked(_multicast), default=DEFAULT_MULTICAST_GROUP)
    p.add_argument("--duration-s", action=_checked(_positive), default=600.0, help="stop after this long")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="pack fake-motive",
                                description="Serve moving demo rigid bodies over NatNet, as Motive does.")
    add_server_arguments(p)
    p.add_argument("--bodies", type=int, default=3, help="number of demo bodies")
    args = p.parse_args(argv)
    try:
        version = nn.natnet_version(args.natnet)
    except nn.NatNetError as exc:
        p.error(str(exc))
    try:
        fake = FakeMotive(lambda t: demo_bodies(t, args.bodies), version=version,
                          rate_hz=args.rate_hz, command_port=args.command_port,
                          data_port=args.data_port, multicast=args.multicast,
                          interface=args.interface, multicast_group=args.multicast_group)
    except OSError as exc:
        print("fake-motive: cannot open sockets on %s (command %d, data %d): %s"
              % (args.interface, args.command_port, args.data_port, exc), file=sys.stderr)
        return 1
    where = ("multicast %s:%d" % (args.multicast_group, fake.data_port) if args.multicast
             else "unicast to subscribers")
    print("fake-motive: NatNet %d.%d, %g Hz, command %s:%d, frames by %s, for %g s"
          % (version + (args.rate_hz, args.interface, fake.command_port, where, args.duration_s)),
          flush=True)
    serve_and_report(fake, args.duration_s)
    return 0


def serve_and_report(fake, duration_s):
    """Serve from this thread until duration_s or Ctrl-C, then stop and print the counts."""
    try:
        fake.serve_for(duration_s)
    except KeyboardInterrupt:
        pass
    finally:
        fake.stop()
    print("fake-motive: %(frames_sent)d frames sent, %(commands)d commands" % fake.stats())


if __name__ == "__main__":
    sys.exit(main())
