"""Host-in-the-loop: six copies of the unchanged firmware (firmware/main.py) on the real
MicroPython unix port, the simulator as their world, over UDP on 127.0.0.1. Two clocks:

lockstep (deterministic): each tick the simulator's state goes through the one sensing function,
is signed into the wire format and sent to each robot (onboard mode: its measurement; offboard
mode: the velocity the host's own controller for that robot computed from that measurement
alone); the simulator waits until every robot has answered the tick with telemetry, turns each
robot's wheel speeds into a world velocity by the forward omniwheel kinematics and its heading,
and moves the agents. The robots run `clock: lockstep` (the packet's time is their clock).

realtime: the robots run `clock: realtime` (their own 250 ms timeout, telemetry at
telemetry_hz). The simulator ticks at the scenario's rate against time.monotonic(): at each tick
it sends every robot its packet, then, until the next tick is due, takes whatever telemetry
arrives (non-blocking, selectors) and moves each agent by the wheel speeds its robot reported
last, weighted by how long each report was the newest within the tick. Nothing waits for a
robot; a robot that sends nothing for reply_timeout_s, or whose process ends, is a HilError.

Link model (realtime only; host process, seeded random.Random per robot and direction): between
the simulator and each robot, each packet is dropped with probability `loss`, else held for
`delay_ms` plus uniform(0, `jitter_ms`) and sent when due. sim -> robot always; robot -> sim
too when `uplink` (the simulator then keeps moving each agent by the last wheel speeds it
heard, as a lossy motor readout would). `link` is a dict:

    {"loss": 0.2, "delay_ms": 5, "jitter_ms": 3, "uplink": False, "seed": 1,
     "robots": {2: {"loss": 0.5}}}          # per-robot overrides of loss/delay_ms/jitter_ms

Hooks: on_tick(t, pack, session) is called after each tick. `session` (a Session) can cut a
robot's link (`cut(i)`: nothing more is sent to it; the halt is timed), send a broadcast e-stop
(`estop()`: the ack and the first stopped telemetry of each robot are timed), and inject raw
datagrams from a socket of its own (`inject(i, data)`), e.g. forged packets or replays of
`captured[i]`, the valid packets the session sent robot i (commands and setpoints).

Every robot process is killed by its pid when run_hil returns or raises (HilError,
KeyboardInterrupt, anything); HilError.pids lists the session's robot pids.
"""

import heapq
import math
import os
import random
import selectors
import socket
import subprocess
import sys
import time
from collections import deque

from host.fleet.firmware import ROBOT_HEAP
from shared_algo import omni, wire, wire_fmt
from shared_algo.controller import make_controller, params_for
from shared_algo.params import N_AGENTS
from shared_algo.sensing import Measurement, sense
from host.fleet.soak import FirmwareProcess, find_micropython
from sim_harness.metrics import Metrics
from sim_harness.placement import start_configuration
from sim_harness.runner import Trace, plan_route, sync_state, world_state


CLOCKS = ("lockstep", "realtime")
WORLDS = ("direct", "motive", "mujoco")  # run_hil(world=...): see its docstring
MODES = ("onboard", "offboard")
ESTOP_STATE = wire.STATE_NAMES.index("estop")
_LINK_KEYS = ("loss", "delay_ms", "jitter_ms")
_RECV_BURST = 64  # most datagrams read from one robot's socket per wake-up


class HilError(RuntimeError):
    """A robot did not start, did not take a command, or stopped answering. `pids`: the pids of
    the session's robot processes (all of them gone by the time the error reaches the caller)."""

    pids = ()


def cause(text, name=True):
    """The useful line of a robot's console or of mpy-cross's output: a config fault's errors
    (the robot refusing a command), else the last line (a traceback's message) after the file
    and line of the last frame its traceback names ("mine.py line 24: "; name=False: "line 24: ")."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    for ln in reversed(lines):
        if ": fault: refusing " in ln:
            return ln.split(": fault: refusing ", 1)[1].split(": ", 1)[-1]
    if not lines:
        return "no console output"
    last = lines[-1]
    for ln in reversed(lines[:-1]):
        if ln.startswith("Traceback"):
            break
        if ln.startswith('File "') and ", line " in ln:
            f = ln.split('"')
            at = f[2].split(",")[1].strip()
            return "%s%s: %s" % (f[1].rsplit("/", 1)[-1] + " " if name else "", at, last)
    return last


def heap_hint(text, heap, mpy):
    """What to do about a MemoryError in text ("" if there is none)."""
    if "MemoryError" not in text:
        return ""
    if not mpy:
        return " (out of heap: as mpy-cross bytecode, --mpy, the firmware needs less)"
    return (" (out of heap even as mpy-cross bytecode: a %s heap is too small for this controller, "
            "or its step allocates too much)" % heap)


def interpreter():
    """What sys.implementation says in the robots' interpreter (the same micropython binary)."""
    exe = find_micropython()
    out = subprocess.run([exe, "-c", "import sys; print(sys.implementation)"],
                         capture_output=True, text=True, timeout=10)
    return out.stdout.strip()


# -- the link model -----------------------------------------------------------------------------
class Link:
    """One direction of one robot's link: put() drops a packet with probability `loss`, else
    queues it to be due delay_ms + uniform(0, jitter_ms) later; due(now) pops those due."""

    def __init__(self, rng, loss=0.0, delay_ms=0.0, jitter_ms=0.0):
        self.rng = rng
        self.loss = float(loss)
        self.delay_s = delay_ms / 1000.0
        self.jitter_s = jitter_ms / 1000.0
        self.q = []
        self._n = 0
        self.dropped = 0
        self.passed = 0
        self.overtaken = 0  # packets that left after a later one (a receiver takes them as old)
        self._out = 0  # the highest number of a packet that has left
        self.last_out = None  # monotonic time the newest packet left the link

    def spec(self):
        return {"loss": self.loss, "delay_ms": self.delay_s * 1000.0, "jitter_ms": self.jitter_s * 1000.0}

    def put(self, data, now):
        """Take one packet (bytes) at time now; False if it was dropped."""
        if self.rng.random() < self.loss:  # one draw per packet whatever the loss: reproducible
            self.dropped += 1
            return False
        due = now + self.delay_s
        if self.jitter_s > 0.0:
            due += self.rng.uniform(0.0, self.jitter_s)
        self._n += 1
        heapq.heappush(self.q, (due, self._n, data))
        return True

    def next_due(self):
        return self.q[0][0] if self.q else math.inf

    def due(self, now):
        while self.q and self.q[0][0] <= now:
            self.passed += 1
            _, n, data = heapq.heappop(self.q)
            if n < self._out:
                self.overtaken += 1
            else:
                self._out = n
            yield data


def link_specs(link):
    """Check a link dict (see the module docstring); returns (per-robot spec list, uplink, seed).
    Raises HilError naming the bad field."""
    link = dict(link or {})
    unknown = set(link) - set(_LINK_KEYS) - {"uplink", "seed", "robots"}
    if unknown:
        raise HilError("link: unknown field(s) %s" % ", ".join(sorted(unknown)))
    base = {k: link.get(k, 0.0) for k in _LINK_KEYS}
    specs = [dict(base) for _ in range(N_AGENTS)]
    for i, over in (link.get("robots") or {}).items():
        if not isinstance(i, int) or not 0 <= i < N_AGENTS:
            raise HilError("link: robot %r: must be 0..%d" % (i, N_AGENTS - 1))
        for k in over:
            if k not in _LINK_KEYS:
                raise HilError("link: robot %d: unknown field %r" % (i, k))
        specs[i].update(over)
    for i, s in enumerate(specs):
        for k, v in s.items():
            if not isinstance(v, (int, float)) or v != v or v < 0 or (k == "loss" and v > 1):
                raise HilError("link: robot %d: %s must be %s, got %r" % (
                    i, k, "in [0, 1]" if k == "loss" else "a number >= 0", v))
    return specs, bool(link.get("uplink", False)), int(link.get("seed", 1))


def _idle_link(specs):
    return all(s["loss"] == 0 and s["delay_ms"] == 0 and s["jitter_ms"] == 0 for s in specs)


# -- the session --------------------------------------------------------------------------------
class Session:
    """The robots of one run and what the host did with them (see the module docstring)."""

    def __init__(self, clock, key, specs, uplink, seed, reply_timeout_s):
        self.clock = clock
        self.key = key
        self.nonce = wire.new_nonce()  # the session's, of every robot's link and of _bcast
        self.reply_timeout_s = reply_timeout_s
        self.robots = []
        self.heap, self.mpy = ROBOT_HEAP, False  # the robots' (start)
        self.down = [Link(random.Random("down:%d:%d" % (seed, i)), **specs[i]) for i in range(N_AGENTS)]
        self.up = ([Link(random.Random("up:%d:%d" % (seed, i)), **specs[i]) for i in range(N_AGENTS)]
                   if uplink else None)
        self.uplink = uplink
        self.sent = [0] * N_AGENTS  # setpoints the simulator sent (handed to the link)
        self.answered = [0] * N_AGENTS  # telemetry packets the simulator took in
        self.injected = [0] * N_AGENTS
        self.last_tel = [None] * N_AGENTS
        self.worst_free = [None] * N_AGENTS  # lowest telemetry free_heap (after the robot's gc)
        self.captured = [deque(maxlen=64) for _ in range(N_AGENTS)]  # valid packets sent robot i
        self.t = 0.0  # simulated time of the last tick
        self.halts = {}  # robot -> {"cut_t", "moving", "zero_at", "halt_s"}
        self.estops = None
        self._estop_ids = None
        self._attacker = None
        self._sel = None
        self._last_heard = [0.0] * N_AGENTS
        self._tel_wall = [0.0] * N_AGENTS  # monotonic time of the newest telemetry taken in
        self._cmd = 0
        # the broadcast e-stop's own numbering (a robot takes an e-stop whatever its number and
        # nonce), signed with the session's nonce: each robot's ack of it is its link's
        self._bcast = wire.Sender(key, wire.HOST_TEST, nonce=self.nonce)
        # realtime motion: world velocity from the newest telemetry, and its integral this tick
        self.vel = [(0.0, 0.0)] * N_AGENTS
        self._acc = [[0.0, 0.0] for _ in range(N_AGENTS)]
        self._seg = [0.0] * N_AGENTS
        self.headings = None
        self._omni = omni.Omni()

    # -- processes -----------------------------------------------------------------------------
    def pids(self):
        return [r.proc.pid for r in self.robots if r.proc is not None]

    def start(self, cfg, heap, mpy=False):
        self.heap, self.mpy = heap, mpy
        try:
            # in self.robots from the moment its process exists (started=): a Ctrl-C before the
            # robot has answered still finds it there, and close() kills it
            FirmwareProcess(cfg, heap=heap, key=self.key, mpy=mpy, nonce=self.nonce, started=self.robots)
        except RuntimeError as e:  # no micropython, mpy-cross failed, no banner in time
            head, _, rest = str(e).partition("\n")
            if rest:  # "mpy-cross x.py: Traceback ...:\n...", "robot console has no 'pack' ...:\n..."
                c = cause(rest, name=not head.startswith("mpy-cross "))
                head = "%s: %s%s" % (head.split(": Traceback")[0].rstrip(":"), c, heap_hint(c, heap, mpy))
            raise HilError("robot %s: %s%s" % (cfg["id"], head, "\n" + rest if rest else "")) from None

    def why(self, r):
        """Robot r's console: its useful line (cause()) with the heap hint, then the console."""
        out = r.console()
        c = cause(out.replace(r.config_path + ": ", ""))
        return "%s%s\n%s" % (c, heap_hint(c, self.heap, self.mpy), out[-2000:])

    def close(self):
        """Kill every robot by its pid and close the sockets. A Ctrl-C (KeyboardInterrupt) that
        comes meanwhile spares no robot: it is raised once all are killed, never swallowed;
        nothing else is raised."""
        interrupted = None
        for r in self.robots:
            try:
                r.close()
            except BaseException as e:  # noqa: BLE001  (one stuck robot must not spare the others)
                if isinstance(e, KeyboardInterrupt) and interrupted is None:
                    interrupted = e
                try:
                    if r.proc is not None:
                        r.proc.kill()
                except OSError:
                    pass
        if self._attacker is not None:
            self._attacker.close()
        if self._sel is not None:
            self._sel.close()
        if interrupted is not None:
            raise interrupted

    def check_alive(self):
        for r in self.robots:
            rc = r.proc.poll()
            if rc is not None:
                raise HilError("robot %d: its process ended (exit %s): %s" % (r.rid, rc, self.why(r)))

    # -- commands ------------------------------------------------------------------------------
    def command(self, i, op, arg=None, timeout_s=None):
        """Send robot i a command (captured for replays) and wait for its ack; the result name."""
        r = self.robots[i]
        if r.tx.bound(r.rid) is None and r.hello(timeout_s or self.reply_timeout_s) is None:
            return None  # no answer to a ping: it cannot learn the robot's boot nonce
        self._cmd += 1
        pkt = bytes(r.tx.command(r.rid, self._cmd, op, arg))
        self.captured[i].append(pkt)
        r.send(pkt)
        t_end = time.monotonic() + (timeout_s or self.reply_timeout_s)
        while True:
            a = r.expect(wire.ACK, t_end - time.monotonic())
            if a is None:
                return None
            if a[0] == self._cmd:
                return wire.RESULT_NAMES[a[1]]

    def estop(self):
        """E-stop every robot now: one broadcast (dest 255) command, sent to each robot's
        address from the socket its setpoints come from, outside the link model. In real time
        each robot's ack and its first telemetry showing estop with zero wheels are timed."""
        self._cmd += 1
        pkt = bytes(self._bcast.command(wire.BROADCAST, self._cmd, wire.ESTOP))
        self._estop_ids = self._cmd
        self.estops = []
        for r in self.robots:
            sent = time.monotonic()
            r.send(pkt)
            self.estops.append({"robot": r.rid, "sent": sent, "t": self.t, "ack_s": None,
                                "telemetry_s": None, "result": None})
        return pkt

    def cut(self, i):
        """From now on nothing more reaches robot i (its link drops everything); in real time
        the time from the last packet it was sent to its first telemetry with zero wheels is
        recorded in halts[i]. Real time only (lockstep would wait for its answer)."""
        if self.clock != "realtime":
            raise HilError("cut(%d): only with the realtime clock" % i)
        self.down[i].loss = 1.0
        tel = self.last_tel[i]
        self.halts[i] = {"robot": i, "cut_t": self.t, "moving": bool(tel and any(tel["wheels"])),
                         "last_sent": self.down[i].last_out, "zero_at": None, "halt_s": None}

    def inject(self, i, data):
        """Send robot i a raw datagram from a socket of the session's own (not a setpoint)."""
        if self._attacker is None:
            self._attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._attacker.bind(("127.0.0.1", 0))
        self._attacker.sendto(bytes(data), self.robots[i].addr)
        self.injected[i] += 1

    # -- setpoints -----------------------------------------------------------------------------
    def send_setpoint(self, i, pkt, now):
        pkt = bytes(pkt)
        self.sent[i] += 1
        if self.clock == "lockstep":
            self.captured[i].append(pkt)
            self.robots[i].send(pkt)
        elif self.down[i].put(pkt, now):
            self._flush(i, now)

    def _flush(self, i, now):
        link = self.down[i]
        if link.q and link.q[0][0] <= now:
            r = self.robots[i]
            for pkt in link.due(now):
                r.send(pkt)
                self.captured[i].append(pkt)
                link.last_out = time.monotonic()

    # -- real time: receiving ------------------------------------------------------------------
    def begin_realtime(self, headings):
        self.headings = headings
        self._sel = selectors.DefaultSelector()
        for i, r in enumerate(self.robots):
            r.drain()
            r.sock.setblocking(False)
            self._sel.register(r.sock, selectors.EVENT_READ, i)
        now = time.monotonic()
        self._last_heard = [now] * N_AGENTS
        self._seg = [now] * N_AGENTS

    def service(self, until):
        """Until monotonic time `until`: send due packets, take in whatever the robots send.
        Returns at `until` (at once if it has passed, after one non-blocking look)."""
        while True:
            now = time.monotonic()
            for i in range(N_AGENTS):
                self._flush(i, now)
                if self.up is not None:
                    for data in self.up[i].due(now):
                        self._take(i, data, now)
            for i in range(N_AGENTS):
                if now - self._last_heard[i] > self.reply_timeout_s:
                    self.check_alive()
                    raise HilError("robot %d sent nothing for %.1f s (more than %.1f s): %s" % (
                        i, now - self._last_heard[i], self.reply_timeout_s, self.why(self.robots[i])))
            wake = until
            for i in range(N_AGENTS):
                wake = min(wake, self.down[i].next_due())
                if self.up is not None:
                    wake = min(wake, self.up[i].next_due())
            ready = self._sel.select(max(0.0, wake - now))
            now = time.monotonic()
            for key, _ in ready:
                i = key.data
                sock = self.robots[i].sock
                for _ in range(_RECV_BURST):
                    try:
                        data = sock.recv(512)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        break  # e.g. ECONNREFUSED: nothing to take
                    self._last_heard[i] = now
                    if self.up is None:
                        self._take(i, data, now)
                    elif self.up[i].put(data, now):
                        for d in self.up[i].due(now):
                            self._take(i, d, now)
            if now >= until:
                return

    def await_counts(self, until):
        """Real time, at the end of a run: service() until every queued packet is out and each
        robot's newest telemetry counts every datagram it was sent (rx + rejected), so that its
        counters are complete; at most until monotonic time `until`. True if they are.
        Waiting for that, not for a fixed time: on a loaded machine a robot's process, or the
        last telemetry's way through a lossy uplink, can take longer than any fixed linger."""
        while True:
            if all(self._counted(i) for i in range(N_AGENTS)):
                return True
            now = time.monotonic()
            if now >= until:
                return False
            self.service(min(until, now + 0.005))

    def _counted(self, i):
        tel = self.last_tel[i]
        if self.down[i].q or tel is None:  # (an uplink always holds the next telemetry or so)
            return False
        return tel["rx"] + tel["rejected"] >= self.robots[i].datagrams + self.injected[i]

    def took(self, i, tel):
        """Robot i's telemetry taken in: the newest, and the worst free heap so far."""
        self.answered[i] += 1
        self.last_tel[i] = tel
        f = tel["free_heap"]
        if self.worst_free[i] is None or f < self.worst_free[i]:
            self.worst_free[i] = f

    def _take(self, i, data, now):
        """A datagram from robot i reaches the simulator."""
        kind, x = self.robots[i].rx.decode(data)
        if kind == wire.TELEMETRY:
            self.took(i, x)
            self._tel_wall[i] = now
            vx, vy = self._world_velocity(i, x["wheels"])
            acc, v = self._acc[i], self.vel[i]
            dt = now - self._seg[i]
            acc[0] += v[0] * dt
            acc[1] += v[1] * dt
            self._seg[i] = now
            self.vel[i] = (vx, vy)
            stopped = not any(x["wheels"])
            h = self.halts.get(i)
            if (h is not None and h["zero_at"] is None and stopped and not self.down[i].q
                    and h["last_sent"] is not None):
                last = self.down[i].last_out
                h["last_sent"] = last
                if now > last:
                    h["zero_at"] = now
                    h["halt_s"] = now - last
            if self.estops is not None and stopped and x["state"] == ESTOP_STATE:
                e = self.estops[i]
                if e["telemetry_s"] is None:
                    e["telemetry_s"] = now - e["sent"]
        elif kind == wire.ACK:
            if self.estops is not None and x[0] == self._estop_ids:
                e = self.estops[i]
                if e["ack_s"] is None:
                    e["ack_s"] = now - e["sent"]
                    e["result"] = wire.RESULT_NAMES[x[1]]

    def _world_velocity(self, i, w):
        return wheel_velocity(self._omni, w, self.headings[i])

    def displacement(self, i, now, span, dt):
        """Robot i's move over the tick that ended at `now` and lasted `span` wall seconds,
        scaled to dt simulated seconds."""
        acc, v = self._acc[i], self.vel[i]
        seg = now - self._seg[i]
        x = acc[0] + v[0] * seg
        y = acc[1] + v[1] * seg
        acc[0] = acc[1] = 0.0
        self._seg[i] = now
        k = dt / span if span > 0.0 else 1.0
        return x * k, y * k


# -- the run ------------------------------------------------------------------------------------
def run_hil(sc, mode="onboard", horizon_s=None, heap=ROBOT_HEAP, reply_timeout_s=2.0, on_tick=None,
            clock="lockstep", link=None, telemetry_hz=100.0, world="direct", mpy=False):
    """Run scenario `sc` host-in-the-loop; returns (summary dict, Trace).
    clock: "lockstep" or "realtime"; link: the link model (realtime only, see the module
    docstring); telemetry_hz: the robots' telemetry rate in real time (lockstep answers every
    setpoint); on_tick(t, pack, session) after every tick.
    world: "direct" (the simulator's state goes straight to the one sensing function) or
    "motive" (lockstep only: the simulator's bodies are served by a fake Motive over real
    NatNet, and the relay - NatNet client, state estimate, sensing, wire - talks to the robots,
    exactly as in the lab), or "mujoco" (direct, with the pack moved by MuJoCo's physics at
    1 ms instead of the kinematic world: each robot's wheel speeds, through the forward
    omniwheel kinematics, are its drive servo's velocity set-point,
    sim_harness.worlds.mujoco_model.MujocoWorld; the sensing reads MuJoCo's state; needs the
    `physics` extra).
    mpy: the robots run the firmware compiled by mpy-cross, as `pack deploy --mpy` leaves a
    board (trim compiled from source needs 94 of the robot's 110 KB at its import: docs/HEAP.md)."""
    if world not in WORLDS:
        raise HilError("world must be %s, not %r" % (", ".join(WORLDS), world))
    if world == "motive" and clock != "lockstep":
        raise HilError("world=motive runs in lockstep only")
    if mode not in MODES:
        raise HilError("mode must be onboard or offboard, not %r" % mode)
    if clock not in CLOCKS:
        raise HilError("clock must be lockstep or realtime, not %r" % clock)
    specs, uplink, link_seed = link_specs(link)
    if clock == "lockstep" and (not _idle_link(specs) or uplink):
        raise HilError("packet loss, delay and jitter need the realtime clock (lockstep waits for every answer)")
    if not 0 < telemetry_hz <= 100:
        raise HilError("telemetry_hz must be in (0, 100], not %r" % telemetry_hz)
    if not reply_timeout_s > 0:
        raise HilError("reply_timeout_s must be > 0, not %r" % reply_timeout_s)
    traj = sc.trajectory_plan() if getattr(sc, "trajectory", None) else None
    start = start_configuration(sc, random.Random(sc.seed))
    pack, headings = start.pack, start.headings
    g = sc.geometry
    if world == "mujoco":  # the same start, assembled, handed to MuJoCo (runner.run's way)
        try:
            from sim_harness.worlds.mujoco_model import MujocoWorld
        except ImportError as e:
            raise HilError("world=mujoco needs the physics extra (pip install -e '.[physics]'): %s" % e) from None
        pack = MujocoWorld(g, sc.body_params(), pack, 1.0 / sc.rate_hz, headings=headings)
    params = sc.controller_params()
    # set_gains carries Eq. 6's six gains; the rest reach a robot through its config's params
    unsent = dict((k, sc.gains[k]) for k in sc.gains if k not in wire_fmt.GAIN_NAMES)
    if mode == "onboard" and unsent:
        try:
            params_for(sc.controller, sc.preset, unsent)
        except ValueError as e:
            raise HilError("%s: controller: %s (a robot running %s takes its own parameters only)"
                           % (sc.name, e, sc.controller)) from None
    key = os.urandom(32)  # a fresh pack key per session, never written outside the temp folders
    dt = 1.0 / sc.rate_hz
    n_steps = int(round((horizon_s if horizon_s is not None else sc.duration_s) * sc.rate_hz))
    c = pack.centre()
    goal = sc.goal if sc.goal is not None else (c[0], c[1])
    if traj is not None:  # as sim_harness.runner: the metrics' goal is where it ends
        goal = (traj.rows[-1][1], traj.rows[-1][2])
    state = world_state(sc, pack, headings)
    state.goal_x, state.goal_y = goal
    metrics = Metrics(sc, g, goal)
    trace = Trace()
    meas = [Measurement() for _ in range(N_AGENTS)]
    host_ctrl = [make_controller(sc.controller, i, params) for i in range(N_AGENTS)] if mode == "offboard" else None
    if traj is not None and host_ctrl is not None:  # offboard: the host's controllers follow it
        for k in host_ctrl:
            k.set_trajectory(traj)
    ses = Session(clock, key, specs, uplink, link_seed, reply_timeout_s)
    timing = {}
    try:
        for i in range(N_AGENTS):
            cfg = {"id": i, "clock": clock, "mode": mode, "preset": sc.preset, "controller": sc.controller,
                   "params": unsent if mode == "onboard" else {}}
            if clock == "realtime":
                cfg["telemetry_hz"] = telemetry_hz
            ses.start(cfg, heap, mpy)
        gains = {k: params[k] for k in wire_fmt.GAIN_NAMES}
        # onboard: each robot is sent the trajectory (set_trajectory, time 0 at the simulation's
        # start), and follows it itself; offboard: the host's controllers do
        # (world motive: the relay sends it, when it sees every robot running: relay.start_trajectory)
        parts = (wire.trajectory_parts(sc.waypoints(), 0.0)
                 if traj is not None and mode == "onboard" and world == "direct" else [])
        ops = [(wire.SET_GAINS, gains)] + [(wire.SET_TRAJECTORY, a) for a in parts] + [(wire.ARM, None),
                                                                                      (wire.START, None)]
        for i, r in enumerate(ses.robots):
            for op, arg in ops:
                res = ses.command(i, op, arg)
                if res != "ok":
                    if res is None and r.proc.poll() is not None:
                        ses.check_alive()  # it has gone: say why
                    raise HilError("robot %d: %s was answered %r: %s" % (r.rid, wire.OP_NAMES[op], res, ses.why(r)))
        tilt = pack.tilt_deg()
        metrics.observe(0.0, tilt, pack, 1.0)
        trace.add(0.0, tilt, pack)
        if world == "motive":  # the relay plans its own route from the tracked bodies
            _run_lockstep_motive(sc, mode, pack, headings, goal, metrics, trace, on_tick, ses, dt, n_steps)
        else:
            step_args = (sc, mode, pack, headings, state, meas, host_ctrl, metrics, trace, on_tick, ses, dt,
                         n_steps, FollowPose(traj) if traj is not None else plan_route(sc, pack))
            if clock == "lockstep":
                _run_lockstep(*step_args)
            else:
                timing = _run_realtime(*step_args)
        ses.check_alive()
        said = ["robot %d: %s" % (r.rid, ln.split(": ", 1)[-1]) for r in ses.robots
                for ln in r.console().splitlines() if "returned a non-finite velocity" in ln]
        if said:  # the robots stopped their motors (firmware/app.py): the run failed for that
            metrics.end_early("controller_not_finite", "; ".join(said))
        interp = interpreter()
    except HilError as e:
        e.pids = ses.pids()
        raise
    finally:
        ses.close()
    metrics.finish(pack, host_ctrl or [])
    s = metrics.summary()
    per_robot = []
    for i in range(N_AGENTS):
        tel = ses.last_tel[i] or {}
        d = {"robot": i, "sent": ses.sent[i], "dropped": ses.down[i].dropped, "answered": ses.answered[i],
             "received": tel.get("rx"), "rejected": tel.get("rejected"), "missed": tel.get("missed"),
             "injected": ses.injected[i], "free_heap": tel.get("free_heap"),
             "worst_free_heap": ses.worst_free[i], "loop_us": tel.get("loop_us"),
             "state": wire.STATE_NAMES[tel["state"]] if tel else None}
        if clock == "realtime":
            d["overtaken"] = ses.down[i].overtaken  # the link's reordering: rejected as old
        if ses.up is not None:
            d["telemetry_dropped"] = ses.up[i].dropped
        per_robot.append(d)
    summary = {
        "scenario": sc.name, "success": s["success"], "failures": s["failures"],
        "failure_notes": s["failure_notes"], "robots": N_AGENTS,
        "interpreter": interp, "mode": mode, "clock": clock, "world": world,
        "first_below_s": s["first_below_2deg_s"], "stays_below_s": s["settle_s"],
        "settle_s": s["settle_s"],  # settle = stays below (docs/RESULTS.md, "Two times")
        "final_tilt_deg": s["final_tilt_deg"], "goal_error_m": s["goal_error_m"],
        "max_residual_m": s["max_residual_m"], "compression_violations": s["compression_violations"],
        "horizon_s": n_steps * dt, "rate_hz": sc.rate_hz,
        "per_robot": per_robot,
    }
    for k in ("physical_failures", "rod_max_compression_n", "rod_max_tension_n", "min_slide_margin_n",
              "min_tip_margin_nm"):
        summary[k] = s.get(k)
    if world == "mujoco":  # the ground a rod's push took from a robot (MujocoWorld.ground_lost_m)
        summary["ground_lost_m"] = pack.ground_lost_m
        summary["physics_steps"] = pack.physics_steps
    summary.update((k, v) for k, v in s.items() if k.startswith("trajectory_"))  # [[trajectory]]
    if clock == "realtime":
        summary["telemetry_hz"] = telemetry_hz
        summary["link"] = {"uplink": uplink, "seed": link_seed, "robots": [ses.down[i].spec() for i in range(N_AGENTS)]}
        summary.update(timing)
    if ses.halts:
        summary["halts"] = [{k: h[k] for k in ("robot", "cut_t", "moving", "halt_s")}
                            for _, h in sorted(ses.halts.items())]
    if ses.estops is not None:
        summary["estop"] = [{k: e[k] for k in ("robot", "t", "result", "ack_s", "telemetry_s")}
                            for e in ses.estops]
    return summary, trace


class FollowPose:
    """The goal each tick as the trajectory's desired centre at that time (as sim_harness.runner
    sets it): what each robot's measurement reports, goal minus load centre."""

    def __init__(self, traj):
        from shared_algo.trajectory import Pose
        self.traj = traj
        self.pose = Pose()

    def aim(self, state):
        p = self.traj.pose_at(state.t, self.pose)
        state.goal_x = p.x
        state.goal_y = p.y


def _setpoint(mode, i, r, m, host_ctrl):
    if mode == "onboard":
        return r.tx.measurement(i, m)
    vx, vy = host_ctrl[i].step(m)
    return r.tx.velocity(i, vx, vy, 0.0, m.heading)


def _run_lockstep(sc, mode, pack, headings, state, meas, host_ctrl, metrics, trace, on_tick, ses, dt, n_steps, route):
    g = sc.geometry
    wheels = omni.Omni()
    new_ax = [0.0] * N_AGENTS
    new_ay = [0.0] * N_AGENTS
    robots = ses.robots
    for step in range(1, n_steps + 1):
        t = step * dt
        sync_state(state, pack, t)
        if route is not None:
            route.aim(state)
        ses.check_alive()  # a robot that has gone is an error now, not after reply_timeout_s
        for i, r in enumerate(robots):
            m = sense(state, i, sc.sensor_range_m, g["agent_radius_m"], meas[i])
            ses.send_setpoint(i, _setpoint(mode, i, r, m, host_ctrl), 0.0)
        for i, r in enumerate(robots):
            tel = r.expect(wire.TELEMETRY, ses.reply_timeout_s)
            if tel is None:
                ses.check_alive()
                raise HilError("robot %d did not answer tick %d within %.1f s: %s" % (
                    i, step, ses.reply_timeout_s, ses.why(r)))
            _take_wheels(ses, i, tel, wheels, pack, headings, dt, new_ax, new_ay)
        _end_tick(t, pack, new_ax, new_ay, metrics, trace, ses, on_tick)


def wheel_velocity(wheels, speeds, heading):
    """The world velocity (vx, vy) [m/s] of an agent whose three wheels turn at `speeds`
    [rad/s] (a robot's telemetry), by the forward omniwheel kinematics (wheels: an omni.Omni)
    and its heading [rad]."""
    bx, by, _wz = wheels.forward(speeds)
    return omni.body_to_world(bx, by, heading)


def _take_wheels(ses, i, tel, wheels, pack, headings, dt, new_ax, new_ay):
    # robot i's telemetry: its wheel speeds, through the forward kinematics, move its agent
    ses.took(i, tel)
    vx, vy = wheel_velocity(wheels, tel["wheels"], headings[i])
    new_ax[i] = pack.ax[i] + vx * dt
    new_ay[i] = pack.ay[i] + vy * dt


def _end_tick(t, pack, new_ax, new_ay, metrics, trace, ses, on_tick):
    frac = pack.move_agents(new_ax, new_ay)
    tilt = pack.tilt_deg()
    metrics.observe(t, tilt, pack, frac)
    trace.add(t, tilt, pack)
    ses.t = t
    if on_tick is not None:
        on_tick(t, pack, ses)


def _run_lockstep_motive(sc, mode, pack, headings, goal, metrics, trace, on_tick, ses, dt, n_steps):
    # sim -> fake Motive (NatNet 4.1, unicast) -> NatNetSource -> Relay -> UDP -> robots ->
    # telemetry -> relay socket -> wheel speeds -> sim
    from host.relay.mocap import MocapError, NatNetSource
    from host.relay.relay import Relay
    from host.standin import motive_world
    from host.standin.fake_motive import FakeMotive
    try:
        cfg = motive_world.relay_config(sc, [r.port for r in ses.robots], mode=mode, goal=goal)
    except ValueError as e:
        raise HilError(str(e)) from None
    if getattr(sc, "trajectory", None):  # as the pack file's [[relay.trajectory]]: the relay runs it
        cfg.trajectory = sc.waypoints()
    current = [motive_world.pack_bodies(sc, pack, headings)]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    wheels = omni.Omni()
    new_ax = [0.0] * N_AGENTS
    new_ay = [0.0] * N_AGENTS
    try:
        relay = Relay(cfg, ses.key, sock=sock)
        for ln in relay.links:  # the relay learns each robot's boot nonce before the first frame
            relay.ping(ln)
        _await_telemetry(relay, sock, [0] * len(relay.links), ses.reply_timeout_s, 0)
        with FakeMotive(lambda t: current[0], version=(4, 1), rate_hz=sc.rate_hz, command_port=0,
                        data_port=0, multicast=False, stream=False) as fake:
            source = NatNetSource(server_ip="127.0.0.1", command_port=fake.command_port, up_axis="y",
                                  multicast=False)
            try:
                source.open()
            except MocapError as e:
                raise HilError("relay could not connect to fake Motive: %s" % e) from None
            try:
                for step in range(1, n_steps + 1):
                    t = step * dt
                    ses.check_alive()
                    current[0] = motive_world.pack_bodies(sc, pack, headings)
                    fake.send_frame(step)
                    snap = _next_snapshot(source, fake.first_frame_number + step, ses.reply_timeout_s)
                    if snap is None:
                        raise HilError("the relay did not receive frame %d from fake Motive" % step)
                    before = [ln.telemetry_count for ln in relay.links]
                    relay.on_snapshot(snap)
                    if relay.pack_stop is not None:
                        raise HilError("the relay stopped the pack: %s" % relay.pack_stop)
                    _await_telemetry(relay, sock, before, ses.reply_timeout_s, step)
                    for i, ln in enumerate(relay.links):
                        ses.sent[i] = ln.sent
                        _take_wheels(ses, i, ln.telemetry, wheels, pack, headings, dt, new_ax, new_ay)
                    _end_tick(t, pack, new_ax, new_ay, metrics, trace, ses, on_tick)
            finally:
                source.close()
    finally:
        sock.close()


def _next_snapshot(source, frame_number, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        snap = source.poll(0.05)
        if snap is not None and snap.frame_number >= frame_number:
            return snap
    return None


def _await_telemetry(relay, sock, before, timeout_s, step):
    deadline = time.monotonic() + timeout_s
    while any(ln.telemetry_count <= b for ln, b in zip(relay.links, before)):
        left = deadline - time.monotonic()
        if left <= 0:
            late = [ln.id for ln, b in zip(relay.links, before) if ln.telemetry_count <= b]
            raise HilError("robots %s did not answer the relay at tick %d" % (late, step))
        sock.settimeout(left)
        try:
            data = sock.recv(512)
        except socket.timeout:
            continue
        relay.on_datagram(data)


def _run_realtime(sc, mode, pack, headings, state, meas, host_ctrl, metrics, trace, on_tick, ses, dt, n_steps, route):
    g = sc.geometry
    new_ax = [0.0] * N_AGENTS
    new_ay = [0.0] * N_AGENTS
    robots = ses.robots
    ses.begin_realtime(headings)
    late = 0
    worst_lag = 0.0
    t0 = time.monotonic()
    w0 = t0
    for step in range(1, n_steps + 1):
        t = step * dt
        sync_state(state, pack, t)
        if route is not None:
            route.aim(state)
        for i, r in enumerate(robots):
            m = sense(state, i, sc.sensor_range_m, g["agent_radius_m"], meas[i])
            ses.send_setpoint(i, _setpoint(mode, i, r, m, host_ctrl), time.monotonic())
        lag = time.monotonic() - (t0 + (step - 1) * dt)  # the last of this tick's sends vs its due time
        worst_lag = max(worst_lag, lag)
        if lag > 0.5 * dt:
            late += 1
        ses.service(t0 + step * dt)
        w1 = time.monotonic()
        for i in range(N_AGENTS):
            dx, dy = ses.displacement(i, w1, w1 - w0, dt)
            new_ax[i] = pack.ax[i] + dx
            new_ay[i] = pack.ay[i] + dy
        w0 = w1
        frac = pack.move_agents(new_ax, new_ay)
        tilt = pack.tilt_deg()
        metrics.observe(t, tilt, pack, frac)
        trace.add(t, tilt, pack)
        ses.t = t
        ses.check_alive()
        if on_tick is not None:
            on_tick(t, pack, ses)
    wall = time.monotonic() - t0
    # let queued packets out and the last telemetry in, so the robots' counters are complete
    w1 = time.monotonic()
    complete = ses.await_counts(w1 + ses.reply_timeout_s)
    return {"wall_s": wall, "late_ticks": late, "max_tick_lag_ms": 1000.0 * worst_lag,
            "counts_complete": complete, "counts_wait_ms": 1000.0 * (time.monotonic() - w1)}


def max_deviation_m(trace_a, trace_b):
    """Largest distance between the same agent at the same tick of two traces [m]."""
    worst = 0.0
    for a, b in zip(trace_a.agents, trace_b.agents):
        for i in range(N_AGENTS):
            worst = max(worst, math.hypot(a[2 * i] - b[2 * i], a[2 * i + 1] - b[2 * i + 1]))
    return worst
