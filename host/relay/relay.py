"""The mocap relay: each mocap frame -> the pack's state -> each robot's OWN measurement (the one
sensing function, shared_algo.sensing.sense) -> a signed wire packet to that robot. In offboard
mode (the paper's lab setup) the relay runs six independent shared_algo controllers, each fed
only its own robot's measurement, and sends velocity commands instead.

With `route = "planned"` the goal each robot is told is a point along a route round the
obstacles too wide to pass under the load (sim_harness.route), planned at the first tracked frame and
again when a tracked obstacle moves; when no way round is left the pack is stopped.

Safety: a robot whose rigid body loses tracking gets a stop; when the load loses tracking, when
frames stop for frame_timeout_ms, or when the load tilts past tilt_stop_deg, every robot gets a
stop (robots also halt by themselves after their own 250 ms without a valid packet). Stops are
latched in the robots until `pack start`. A pose out of the room, not a unit quaternion, or a jump
no body makes counts as lost tracking, a value a packet cannot carry is never signed, and a stall
is a warning (host/relay/guard.py); the telemetry drain is bounded (DRAIN_MAX, DRAIN_MAX_S).
"""

import collections
import difflib
import math
import re
import socket
import struct
import time

from host.fleet import oplog
from host.relay.guard import RelayGuard
from sim_harness.route import Route, RouteError
from shared_algo import wire
from shared_algo.controller import make_controller
from shared_algo.params import N_AGENTS, geometry
from shared_algo.sensing import Measurement, PackState, sense

SILENT_S = 1.0        # a robot sent packets but silent this long (no telemetry) is warned of
PING_SILENT_S = 0.5   # a robot whose boot nonce is not known, or silent this long, is pinged ...
PING_EVERY_S = 0.5    # ... at most this often (its telemetry answers with its nonce: docs/WIRE.md)
LOSS_WARN = 0.1       # a robot that lost more than this share of the packets sent to it is warned of
REPLAN_S = 1.0        # route "planned": replanned at most this often ...
REPLAN_MOVE_M = 0.05  # ... when a tracked obstacle has moved this far, come or gone
MAX_WARNINGS = 200     # the relay's warning log (Relay.warnings) keeps at most this many lines
DRAIN_MAX = 64         # telemetry read per drain() at most ...
DRAIN_MAX_S = 0.002    # ... and for at most this long: a flood waits in the socket, frames go on
_PLACEHOLDER = re.compile(r"^id\d+$")  # host.relay.mocap's name of a body whose definition is not known yet


class AddressError(OSError):
    """A robot's address cannot be resolved; the message names the config field."""


def yaw_of(q):
    """Heading [rad] of a Z-up quaternion (qx, qy, qz, qw): rotation about z of the body x axis."""
    qx, qy, qz, qw = q
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def rotate(q, v):
    """The vector v rotated by the unit quaternion q = (qx, qy, qz, qw)."""
    qx, qy, qz, qw = q
    vx, vy, vz = v
    # v' = v + 2 w (u x v) + 2 u x (u x v), u = (qx, qy, qz)
    cx = qy * vz - qz * vy
    cy = qz * vx - qx * vz
    cz = qx * vy - qy * vx
    return (vx + 2.0 * (qw * cx + qy * cz - qz * cy),
            vy + 2.0 * (qw * cy + qz * cx - qx * cz),
            vz + 2.0 * (qw * cz + qx * cy - qy * cx))


class RobotLink:
    """What the relay knows of one robot: address, packets sent, its last telemetry."""

    def __init__(self, robot, addr):
        self.id = robot.id
        self.body = robot.body
        self.addr = addr
        self.sent = 0
        self.stops = 0
        self.telemetry = None
        self.telemetry_at = None
        self.telemetry_count = 0
        self.next_due = None  # when the next packet to this robot is due [s]
        self.sent_times = []  # send times in the last status window [s]
        self.stopped_for = None  # why this robot was sent a stop, while it lasts
        self.first_sent_at = None  # when the relay first sent it a packet [s]
        self.sent_at_telemetry = 0  # packets sent when its newest telemetry came
        self.loss_mark = None  # (sent_at_telemetry, the robot's rx count) at the last status
        self.config_bad = None  # why its deployed config is refused (packconfig digests), once told
        self.traj_pending = {}  # set_trajectory cmd_id -> when sent [s], until the robot acks it
        self.traj_refused = 0  # set_trajectory packets it answered other than ok
        self.pinged_at = None  # when it was last pinged for its boot nonce [s]
        self.pings = 0  # pings sent to it (not in sent: they carry no setpoint)


class Relay:
    """One pack's relay. `send(data, addr)` and `now()` are injectable for tests."""

    def __init__(self, cfg, key, sock=None, now=time.monotonic, resolve=socket.gethostbyname, recorder=None):
        self.cfg = cfg
        self.now = now
        self.sock = sock
        self.recorder = recorder
        self.links = [RobotLink(r, (self._resolve(resolve, r), r.port)) for r in cfg.robots]
        self.tx = wire.Sender(key, wire.HOST)  # a nonce of its own, numbered from the clock in us
        self.rx = wire.Receiver(key, wire.HOST, self.tx.nonce)  # robot packets carrying it only
        self.params = cfg.controller_params()
        self.radius = self.params["agent_radius"]
        self.state = PackState()
        if cfg.goal is not None:
            self.state.goal_x, self.state.goal_y = cfg.goal
        self.goal_set = cfg.goal is not None
        self.route = None  # sim_harness.route.Route while route = "planned"
        self.route_at = None  # when it was planned [s, self.now()]
        self.route_discs = None  # the obstacles it was planned round
        self.plans = 0
        self.meas = [Measurement() for _ in range(N_AGENTS)]
        self.controllers = ([make_controller(cfg.controller, i, self.params) for i in range(N_AGENTS)]
                            if cfg.mode == "offboard" else None)
        self.frames = 0
        self.frame_times = []
        self.last_frame_at = None
        self.latencies = collections.deque(maxlen=1000)  # frame received -> last packet sent [s], newest
        self.pack_stop = None  # reason the whole pack was stopped (latched until restart)
        self.tilt_deg = None
        self._cmd = 0
        self.warnings = []  # what happened (stops, send failures), oldest first, MAX_WARNINGS at most
        self._news = {}  # warning -> times, since the last status(): shown on its status line
        self.streamed = None  # names of the bodies the mocap system streams, once known
        self._streamed_defined = False  # ... from its model definitions (else: the names seen so far)
        self._streamed_from = None
        self.missing = {}  # config field -> warning, for each configured body not streamed
        self.guard = RelayGuard(cfg)  # input checks, stall watch (host/relay/guard.py)
        self.traj = self.traj_t0 = None  # the desired pose trajectory, and its start [s, mocap time]
        if cfg.trajectory:
            from shared_algo.trajectory import Pose, Trajectory  # noqa: PLC0415
            self.traj = Trajectory(cfg.trajectory)
            self.traj_pose = Pose()
            self.state.goal_x, self.state.goal_y = cfg.trajectory[0][1], cfg.trajectory[0][2]
            self.goal_set = True  # until it starts, the goal is the first waypoint's centre

    def _resolve(self, resolve, robot):
        try:
            return resolve(robot.host)
        except (OSError, UnicodeError) as e:
            raise AddressError("%s: %s.address: cannot resolve %r (%s)" % (
                self.cfg.path, self._robot_field(robot.id), robot.host,
                getattr(e, "strerror", None) or e)) from None

    def _robot_field(self, rid):
        k = (getattr(self.cfg, "robot_index", None) or {}).get(rid)
        table = getattr(self.cfg, "robots_table", "robots")  # a pack file's are [[robot]]
        return "%s[%d]" % (table, k) if k is not None else "%s[id %d]" % (table, rid)

    def warn(self, text):
        """A warning: kept in self.warnings and shown on the next status line (repeats counted)."""
        if text not in self._news and len(self._news) >= MAX_WARNINGS:
            return  # nobody asks for the status: the log keeps the first ones
        self._news[text] = self._news.get(text, 0) + 1
        if self._news[text] == 1:
            self.warnings.append(text)
            del self.warnings[:-MAX_WARNINGS]

    # ---- the configured bodies against what the mocap system streams --------------------------
    def configured_bodies(self):
        """[(config field, body name, what it is: a RobotLink, "load" or "obstacle")]."""
        cfg = self.cfg
        out = [("%s.body" % self._robot_field(link.id), link.body, link) for link in self.links]
        if cfg.load_body is not None:
            out.append(("load.body", cfg.load_body, "load"))
        else:
            out += [("load.corners[%d]" % j, n, "load") for j, n in enumerate(cfg.corner_bodies or ())]
        out += [("obstacles[%d].body" % k, n, "obstacle") for k, (n, _r) in enumerate(cfg.obstacle_bodies)]
        return out

    def set_streamed(self, names):
        """The names of every body the mocap system defines (NatNet: its model definitions);
        None: not known (then the names seen in the frames so far stand in)."""
        if names is None or names is self._streamed_from:
            return
        self._streamed_from = names  # the source hands out the same set while it holds
        names = frozenset(names)
        if not self._streamed_defined or names != self.streamed:
            self._streamed_defined = True
            self.streamed = names
            self._check_bodies()

    def _see(self, bodies):
        if self._streamed_defined:
            return
        new = [n for n in bodies if n not in (self.streamed or ()) and not _PLACEHOLDER.match(n)]
        if new or self.streamed is None:
            self.streamed = frozenset(self.streamed or ()) | frozenset(new)
            self._check_bodies()

    def _check_bodies(self):
        known = sorted(self.streamed)
        shown = ", ".join(known[:12]) + (" and %d more" % (len(known) - 12) if len(known) > 12 else "")
        self.missing = {}
        for field, name, what in self.configured_bodies():
            if name in self.streamed:
                continue
            lower = {n.lower(): n for n in known}
            close = [lower[c] for c in difflib.get_close_matches(name.lower(), list(lower), n=1)]
            consequence = ("robot %d is kept stopped" % what.id if isinstance(what, RobotLink) else
                           "the pack is kept stopped" if what == "load" else
                           "it is not avoided" + (" nor routed round" if self.cfg.route == "planned" else ""))
            self.missing[field] = "%s = %r is not among the bodies the mocap streams (%s): %s%s" % (
                field, name, shown or "none", consequence, " (did you mean %r?)" % close[0] if close else "")

    def _missing_warning(self, name, what):
        for field, n, w in self.configured_bodies():
            if n == name and w is what and field in self.missing:
                return self.missing[field]
        return None

    # ---- the pack's state from one frame -------------------------------------------------
    def estimate(self, snap):
        """Fill self.state from a Snapshot; returns (agents_ok [6], load_ok, problem or None)."""
        st = self.state
        bodies = snap.bodies
        agents_ok = [False] * N_AGENTS
        for i, link in enumerate(self.links):
            b = bodies.get(link.body)
            if b is not None and b.tracking_valid:
                st.ax[i], st.ay[i] = b.position[0], b.position[1]
                st.heading[i] = yaw_of(b.quaternion)
                agents_ok[i] = True
        load_ok = True
        if self.cfg.load_body is not None:
            b = bodies.get(self.cfg.load_body)
            if b is None or not b.tracking_valid:
                load_ok = False
            else:
                for j, off in enumerate(self.cfg.node_offsets):
                    dx, dy, dz = rotate(b.quaternion, off)
                    st.nx[j] = b.position[0] + dx
                    st.ny[j] = b.position[1] + dy
                    st.nz[j] = b.position[2] + dz
        else:
            for j, name in enumerate(self.cfg.corner_bodies):
                b = bodies.get(name)
                if b is None or not b.tracking_valid:
                    load_ok = False
                    break
                st.nx[j], st.ny[j], st.nz[j] = b.position
        discs = []
        for name, r in self.cfg.obstacle_bodies:
            b = bodies.get(name)
            if b is not None and b.tracking_valid:
                discs.append((b.position[0], b.position[1], r))
        st.discs = discs
        st.t = snap.time_s
        if load_ok:
            self.tilt_deg = _tilt_deg(st)
            if not self.goal_set:  # hold: the goal is where the load first was
                st.goal_x = (st.nx[0] + st.nx[1] + st.nx[2]) / 3.0
                st.goal_y = (st.ny[0] + st.ny[1] + st.ny[2]) / 3.0
                self.goal_set = True
        return agents_ok, load_ok

    # ---- one frame in, packets out --------------------------------------------------------
    def on_snapshot(self, snap):
        """Handle one mocap snapshot: estimate, check safety, send each robot its packet."""
        self.frames += 1
        now = self.now()
        self.last_frame_at = now
        self.frame_times.append(now)
        self._see(snap.bodies)
        agents_ok, load_ok = self.estimate(self.guard.check(snap, now, self))  # bad poses: lost
        if self.traj_t0 is not None:  # the goal: the trajectory's centre now (trajectory_goal)
            self.trajectory_goal()
        if self.recorder is not None:
            self.recorder.mocap(snap)
        if not load_ok:
            missing = [self.missing[f] for f, _n, w in self.configured_bodies() if w == "load" and f in self.missing]
            self.stop_pack(missing[0] if missing else "the load lost tracking")
        elif self.tilt_deg > self.cfg.tilt_stop_deg:
            self.stop_pack("load tilt %.1f deg is past the %.1f deg limit" % (self.tilt_deg, self.cfg.tilt_stop_deg))
        elif self.cfg.route == "planned" and self.cfg.goal is not None and self.pack_stop is None:
            self.steer(now)
        if self.pack_stop is None:
            period = 1.0 / self.cfg.rate_hz
            for i, link in enumerate(self.links):
                if not agents_ok[i]:
                    if link.stopped_for is None:
                        self.stop_robot(link, self._missing_warning(link.body, link)
                                        or "its rigid body %r lost tracking" % link.body)
                    continue
                link.stopped_for = None
                # a schedule, not a minimum gap: the first frame after each due time is sent, so
                # the average rate is rate_hz whatever the frame rate
                if link.next_due is not None and now < link.next_due:
                    continue
                link.next_due = now + period if link.next_due is None else max(link.next_due + period, now - period)
                self.hello(link, now)
                m = sense(self.state, i, self.cfg.sensor_range_m, self.radius, self.meas[i])
                try:  # a value out of range is never signed; no packing error ends the relay
                    self.guard.check_measurement(m)
                    if self.controllers is None:
                        pkt = self.tx.measurement(link.id, m)
                    else:
                        vx, vy = self.controllers[i].step(m)
                        self.guard.check_velocity(vx, vy, 0.0, m.heading)
                        pkt = self.tx.velocity(link.id, vx, vy, 0.0, m.heading)
                except (ValueError, OverflowError, struct.error) as e:
                    self.guard.skip(link.id, e, now, self.warn)
                    continue
                self._send(link, pkt)
                link.sent += 1
                if link.first_sent_at is None:
                    link.first_sent_at = now
                link.sent_times.append(now)
        self.guard.after_frame(self, now)
        self.latencies.append(self.now() - snap.received_s)

    def steer(self, now):
        """Route "planned": tell the robots the route's carrot instead of the goal. The route is
        planned from the load centre at the first tracked frame, and again (at most once per
        REPLAN_S) when a tracked obstacle has moved REPLAN_MOVE_M, come or gone; with no way
        round the pack is stopped, the reason being the route's."""
        st = self.state
        if self.route is None or (now - self.route_at >= REPLAN_S and _moved(self.route_discs, st.discs)):
            cx = (st.nx[0] + st.nx[1] + st.nx[2]) / 3.0
            cy = (st.ny[0] + st.ny[1] + st.ny[2]) / 3.0
            try:
                self.route = Route((cx, cy), self.cfg.goal, st.discs, [], geometry(self.cfg.preset))
            except RouteError as e:
                self.route = None
                self.stop_pack(str(e))
                return
            self.route_at, self.route_discs = now, list(st.discs)
            self.plans += 1
        self.route.aim(st)

    # ---- the desired pose trajectory (cfg.trajectory, issue 16) -------------------------------
    def trajectory_goal(self):
        """The goal each robot is told: the trajectory's desired centre at this frame's time."""
        p = self.traj.pose_at(self.state.t - self.traj_t0, self.traj_pose)
        self.state.goal_x = p.x
        self.state.goal_y = p.y

    def start_trajectory(self):
        """Once every robot's telemetry says running (and a frame has given the time): the
        trajectory's time 0 is this frame's time. Onboard, each robot is sent it (set_trajectory,
        acknowledged, resent by resend_trajectory) and follows it itself; offboard, the relay's
        controllers do. Until then the goal is the first waypoint's centre."""
        running = wire.STATE_NAMES.index("running")
        if not self.frames or not all(ln.telemetry is not None and ln.telemetry["state"] == running
                                      for ln in self.links):
            return
        t0 = self.traj_t0 = self.state.t
        if self.controllers is not None:
            from shared_algo.trajectory import Trajectory  # noqa: PLC0415
            shifted = Trajectory([(w[0] + t0,) + tuple(w[1:]) for w in self.cfg.trajectory])
            for k in self.controllers:
                k.set_trajectory(shifted)
        else:
            for link in self.links:
                self.send_trajectory(link)
        self.warn("trajectory started at mocap time %.3f s, every robot running (%d waypoints, %.1f s)"
                  % (t0, len(self.cfg.trajectory), self.cfg.trajectory[-1][0]))

    def send_trajectory(self, link):
        """The whole trajectory to one robot, from waypoint 0 (its packets in order)."""
        link.traj_pending = {}
        for arg in wire.trajectory_parts(self.cfg.trajectory, self.traj_t0):
            self._cmd += 1
            link.traj_pending[self._cmd] = self.now()
            self._send(link, self.tx.command(link.id, self._cmd, wire.SET_TRAJECTORY, arg))

    def resend_trajectory(self, older_than_s=0.5):
        """Onboard: to each robot with a set_trajectory packet not acknowledged for older_than_s,
        the whole again (with the status, once a second)."""
        now = self.now()
        for link in self.links:
            if link.traj_pending and now - min(link.traj_pending.values()) > older_than_s:
                self.send_trajectory(link)

    def _trajectory_ack(self, link, cmd_id, result):
        if link.traj_pending.pop(cmd_id, None) is None or result == 0:
            return
        link.traj_refused += 1
        if link.traj_refused >= 3:  # checked as the robot checks it, so not for a reason of its own
            self.stop_pack("robot %d answered set_trajectory %s %d times (its console says why)"
                           % (link.id, wire.RESULT_NAMES[result], link.traj_refused))
        else:
            self.send_trajectory(link)  # a packet lost or out of order: the whole again

    def on_silence(self):
        """Call when no frame came: after frame_timeout_ms every robot gets a stop."""
        if self.last_frame_at is None:
            return
        if (self.now() - self.last_frame_at) * 1000.0 > self.cfg.frame_timeout_ms and self.pack_stop is None:
            self.stop_pack("no mocap frame for %.0f ms" % self.cfg.frame_timeout_ms)

    def stop_robot(self, link, why):
        link.stopped_for = why
        link.stops += 1
        self._cmd += 1
        self._send(link, self.tx.command(link.id, self._cmd, wire.STOP))
        self.warn("robot %d stopped: %s" % (link.id, why))

    def stop_pack(self, why):
        if self.pack_stop is None:
            self.pack_stop = why
            self.warnings.append("pack stopped: " + why)  # the status line says STOPPED: why
            del self.warnings[:-MAX_WARNINGS]
        for link in self.links:
            self._cmd += 1
            self._send(link, self.tx.command(link.id, self._cmd, wire.STOP))
            link.stops += 1

    def hello(self, link, now):
        """Ping a robot whose boot nonce the relay does not know, or that has been silent for
        PING_SILENT_S (it may have booted again: it refuses packets bound to its old nonce), at
        most every PING_EVERY_S; the telemetry answering it tells the nonce (on_datagram)."""
        if self.sock is None or (link.pinged_at is not None and now - link.pinged_at < PING_EVERY_S):
            return
        if (self.tx.bound(link.id) is not None and link.telemetry_at is not None
                and now - link.telemetry_at <= PING_SILENT_S):
            return
        link.pinged_at = now
        self.ping(link)

    def ping(self, link):
        """One ping to a robot (a robot takes one whatever its nonce), neither recorded nor
        counted as sent: it asks, it decides nothing. Its cmd_id is 0, so the stops number
        alike with a socket and without (`pack replay --through relay --check`)."""
        link.pings += 1
        try:
            self.sock.sendto(bytes(self.tx.command(link.id, 0, wire.PING)), link.addr)
        except OSError:
            pass  # the setpoint sent right after it to the same address says so (_send)

    def _send(self, link, pkt):
        data = bytes(pkt)
        if self.sock is not None:
            try:
                self.sock.sendto(data, link.addr)
            except OSError as e:
                self.warn("robot %d: send to %s:%d failed: %s" % (link.id, link.addr[0], link.addr[1], e))
        if self.recorder is not None:
            self.recorder.packet(link.id, data)

    # ---- telemetry back -----------------------------------------------------------------
    def on_datagram(self, data):
        """A datagram from a robot: telemetry is kept per robot; anything bad is counted."""
        kind, x = self.rx.decode(data)
        if kind == wire.TELEMETRY:
            sender = self.rx.sender
            for link in self.links:
                if link.id == sender:
                    link.telemetry = x
                    link.sent_at_telemetry = link.sent
                    link.telemetry_at = self.now()
                    link.telemetry_count += 1
                    self.tx.bind(sender, self.rx.from_nonce, x["seen"])  # its boot nonce
                    if self.cfg.digests:
                        self._check_config(link, x)
            if self.traj is not None and self.traj_t0 is None:
                self.start_trajectory()
            if self.recorder is not None:
                self.recorder.telemetry(sender, x)
        elif kind == wire.ACK and self.traj is not None:
            for link in self.links:
                if link.id == self.rx.sender:
                    self._trajectory_ack(link, x[0], x[1])

    def _check_config(self, link, x):
        """A robot whose deployed config (its telemetry's digest and firmware version) is not
        the pack file's stops the pack, the reason naming both (docs/WIRE.md, Config digest)."""
        from host.fleet.packfile import config_mismatch  # noqa: PLC0415
        want = self.cfg.digests.get(link.id)
        why = want and config_mismatch(link.id, (x["digest"], x["fw"]), want, self.cfg.path)
        if why and link.config_bad is None:
            link.config_bad = why
            self.stop_pack(why)

    def check_robots(self, timeout_s=1.0):
        """Before the first frame: ping every robot and wait up to timeout_s for each one's
        telemetry, so a deployed config that is not the pack file's is refused before anything
        moves. Returns (refusals [one line per robot], ids that did not answer)."""
        if self.sock is None:
            return [], []
        for link in self.links:
            link.pinged_at = self.now()
            self.ping(link)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and any(ln.telemetry is None for ln in self.links):
            self.drain()
            time.sleep(0.005)
        return ([ln.config_bad for ln in self.links if ln.config_bad],
                [ln.id for ln in self.links if ln.telemetry is None])

    def drain(self):
        """Read the robots' datagrams waiting: DRAIN_MAX and DRAIN_MAX_S at most (the rest
        waits for the next turn, so a flood cannot hold up the frames)."""
        if self.sock is None:
            return
        until = time.monotonic() + DRAIN_MAX_S
        for _ in range(DRAIN_MAX):
            try:
                data = self.sock.recv(512)
            except (BlockingIOError, socket.timeout):
                return
            except OSError:
                return
            self.on_datagram(data)
            if time.monotonic() >= until:
                return

    # ---- health ---------------------------------------------------------------------------
    def status(self, window_s=1.0):
        """Per-robot packet rate and telemetry age, mocap rate and latency; with warnings
        (like Crazyswarm2) when a rate is below its bound, for each configured body the mocap
        does not stream, and what happened since the last status (stops, send failures)."""
        now = self.now()
        cut = now - window_s
        self.frame_times = [t for t in self.frame_times if t >= cut]
        mocap_hz = len(self.frame_times) / window_s
        lat = sorted(self.latencies)
        out = {"mocap_hz": mocap_hz, "frames": self.frames,
               "latency_ms_p50": 1000 * lat[len(lat) // 2] if lat else None,
               "latency_ms_p99": 1000 * lat[min(len(lat) - 1, int(0.99 * len(lat)))] if lat else None,
               "tilt_deg": self.tilt_deg, "pack_stop": self.pack_stop, "robots": [], "warnings": []}
        if self.route is not None:
            out["route"] = {"length_m": self.route.length_m, "round": self.route.routed, "plans": self.plans,
                            "aim": [self.state.goal_x, self.state.goal_y]}
        if self.traj is not None:
            self.resend_trajectory()
            out["trajectory"] = {"t0": self.traj_t0, "end_s": self.traj.end_s(),
                                 "t_s": None if self.traj_t0 is None else self.state.t - self.traj_t0}
        out["warnings"] += list(self.missing.values())
        shown = set(self.missing.values())
        out["news"] = []  # the warnings among them that happened once (not conditions that last)
        for text, n in self._news.items():
            if not any(m in text for m in shown):  # a stop for a missing body: said above
                out["news"].append(text if n == 1 else "%s (%d times)" % (text, n))
        out["warnings"] += out["news"]
        self._news = {}
        if self.frames and mocap_hz < self.cfg.min_mocap_hz:
            out["warnings"].append("mocap rate %.0f Hz is below %.0f Hz" % (mocap_hz, self.cfg.min_mocap_hz))
        self.guard.status(out)  # stalls
        for link in self.links:
            link.sent_times = [t for t in link.sent_times if t >= cut]
            hz = len(link.sent_times) / window_s
            age = None if link.telemetry_at is None else now - link.telemetry_at
            t = link.telemetry
            state = None
            if t is not None:
                state = wire.STATE_NAMES[t["state"]] if isinstance(t["state"], int) else t["state"]
            out["robots"].append({"id": link.id, "packet_hz": hz, "sent": link.sent, "stops": link.stops,
                                  "telemetry_age_s": age, "stopped_for": link.stopped_for,
                                  "missed": None if t is None else t["missed"],
                                  "rejected": None if t is None else t["rejected"], "state": state})
            if self.pack_stop is None and link.stopped_for is None and self.frames and hz < self.cfg.min_packet_hz:
                out["warnings"].append("robot %d: packet rate %.0f Hz is below %.0f Hz"
                                       % (link.id, hz, self.cfg.min_packet_hz))
            out["warnings"] += self._robot_warnings(link, hz, age)
        return out

    def _robot_warnings(self, link, hz, age):
        """A robot that has gone silent, that runs the other mode (it ignores our packets), or
        that does not receive many of them: between two of its telemetry packets the relay sent
        it N, and its rx count grew by fewer (long outages too, which its `missed` count, gaps
        of up to 30, does not see)."""
        out = []
        t = link.telemetry
        if t is not None:
            mark, link.loss_mark = link.loss_mark, (link.sent_at_telemetry, t["rx"])
            if mark is not None:
                sent = link.sent_at_telemetry - mark[0]
                lost = sent - (t["rx"] - mark[1])  # a restarted robot's count went back: < 0
                if sent >= 10 and lost > LOSS_WARN * sent:
                    out.append("robot %d: received %d of the %d packets sent to it since the last "
                               "status (%.0f %% lost: WiFi?)" % (link.id, sent - lost, sent,
                                                                 100.0 * lost / sent))
        if (self.sock is not None and hz > 0 and link.sent  # sock None: nothing really goes out
                and (age if age is not None else self.now() - link.first_sent_at) > SILENT_S):
            out.append("robot %d: %s while it is sent %.0f packets a second (off, crashed, off the "
                       "network, or deployed with another pack key? compare the key id of `pack "
                       "deploy` with the relay's)" % (link.id, "no telemetry yet" if age is None else
                                                      "no telemetry for %.1f s" % age, hz))
        if t is not None and age is not None and age <= SILENT_S:
            mode = wire.MODE_NAMES[t["mode"]] if isinstance(t["mode"], int) else t["mode"]
            if mode != self.cfg.mode:
                out.append("robot %d runs %s, the relay sends %s setpoints: it ignores them (provision it "
                           "%s, or run the relay %s)" % (link.id, mode, self.cfg.mode, self.cfg.mode,
                                                       "--offboard" if mode == "offboard" else "onboard"))
        return out


def _moved(old, new):
    """Whether the tracked obstacles differ: one more or fewer, or one moved or resized by more
    than REPLAN_MOVE_M (in the order the config lists them)."""
    if len(old) != len(new):
        return True
    return any(math.hypot(a[0] - b[0], a[1] - b[1]) > REPLAN_MOVE_M or abs(a[2] - b[2]) > REPLAN_MOVE_M
               for a, b in zip(old, new))


def status_line(s):
    """One line for the terminal."""
    parts = ["mocap %3.0f Hz" % s["mocap_hz"]]
    if s["latency_ms_p99"] is not None:
        parts.append("relay p50/p99 %.2f/%.2f ms" % (s["latency_ms_p50"], s["latency_ms_p99"]))
    if s["tilt_deg"] is not None:
        parts.append("tilt %.1f deg" % s["tilt_deg"])
    if s.get("trajectory"):
        tr = s["trajectory"]
        parts.append("trajectory %s" % ("waits for every robot running" if tr["t_s"] is None else
                                        "%.1f of %.1f s" % (tr["t_s"], tr["end_s"])))
    if s.get("route"):
        r = s["route"]
        parts.append("route %.1f m round %d (plan %d)" % (r["length_m"], r["round"], r["plans"]))
    for r in s["robots"]:
        age = "-" if r["telemetry_age_s"] is None else "%.1fs" % r["telemetry_age_s"]
        state = r.get("state")  # the robot's own, from its telemetry: shown unless it runs
        parts.append("r%d %2.0fHz tel %s%s%s%s" % (r["id"], r["packet_hz"], age,
                                                   " [%s]" % state if state and state != "running" else "",
                                                   " missed %d" % r["missed"] if r.get("missed") else "",
                                                   " stopped" if r.get("stopped_for") else ""))
    line = " | ".join(parts)
    if s["pack_stop"]:
        line += " | STOPPED: " + s["pack_stop"]
    for w in s["warnings"]:
        if w != s["pack_stop"]:  # a missing load body is the stop's reason: said once
            line += " | WARNING: " + w
    return line


def _tilt_deg(st):
    ux, uy, uz = st.nx[1] - st.nx[0], st.ny[1] - st.ny[0], st.nz[1] - st.nz[0]
    vx, vy, vz = st.nx[2] - st.nx[0], st.ny[2] - st.ny[0], st.nz[2] - st.nz[0]
    nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    n = math.sqrt(nx * nx + ny * ny + nz * nz)
    return math.degrees(math.acos(min(1.0, abs(nz) / n))) if n > 0 else 90.0


def run(relay, source, duration_s=None, status_every_s=1.0, print_fn=print, max_poll_s=0.01,
        stop=None, report=None, operator=None):
    """The relay's loop: poll the source, handle frames, drain telemetry, print the status
    line (and give it to the recorder, if any). Ends after duration_s (None: until
    KeyboardInterrupt), when a finite source says it has `finished`, or when stop() (checked
    between frames, so a frame and its packets are always handled and recorded whole) returns
    something true; stops every robot on exit. report: a host.relay.status.Reporter, which
    prints the short line and the warnings' starts and clears (None: status_line each time).
    operator: a host.fleet.oplog.Tail, read with each status: the operator's pack commands,
    printed and recorded."""
    t_end = None if duration_s is None else relay.now() + duration_s
    next_status = relay.now() + status_every_s
    body_names = getattr(source, "body_names", None)  # the bodies the system defines, if it says
    relay.guard.frames_received = getattr(source, "frames_received", None)  # to tell a stall
    news = getattr(source, "news", None)  # what the source refused or dropped
    try:
        while (t_end is None or relay.now() < t_end) and not (stop is not None and stop()):
            snap = source.poll(max_poll_s)
            if snap is not None:
                if body_names is not None:
                    relay.set_streamed(body_names())
                relay.on_snapshot(snap)
            elif getattr(source, "finished", False):  # a finite source (a replay) has ended
                break
            else:
                relay.on_silence()
            relay.drain()
            if relay.recorder is not None and hasattr(relay.recorder, "flush"):
                relay.recorder.flush()  # encode and write the recording off the latency path
            if relay.now() >= next_status:
                for w in news() if news is not None else ():
                    relay.warn(w)
                s = relay.status(status_every_s)
                if relay.recorder is not None:
                    relay.recorder.status(s)
                for rec in operator.poll() if operator is not None else ():
                    if getattr(relay.recorder, "operator", None) is not None:
                        relay.recorder.operator(rec)
                    if report is not None:
                        report.commands += 1
                    print_fn(oplog.say(rec))
                for line in (report.lines(s, status_every_s) if report is not None else [status_line(s)]):
                    print_fn(line)
                next_status += status_every_s
    finally:
        relay.stop_pack("relay ended")
