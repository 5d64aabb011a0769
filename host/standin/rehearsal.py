"""`pack rehearse --pack pack.toml`: the lab day on one machine, closed loop.

What is real: six stand-in boards (the MicroPython unix port, host/fleet/unixboard.py) deployed
by `pack deploy`'s own code (deploy.deploy_one, --resume) and running the unchanged firmware,
with the pack key and the configs `pack provision` made; the wire (signed UDP on 127.0.0.1, at
each robot's address and port from the pack file); NatNet (host/standin/fake_motive.py, NatNet
4.1 unicast, read by the relay's own NatNetSource); the relay (host.relay.relay.Relay, built
from the same pack file as `pack relay --config pack.toml`, run by relay.run, status lines and
all). What is simulated: the motors (each board's virtual motors: its app runs with PACK_DEBUG=1,
so hal_unix prints each change of the wheel speeds on the board's console, and the agent moves
at the new speed from that moment, through the forward omniwheel kinematics,
hil.wheel_velocity; the telemetry's wheels, at 10 Hz, lagged the command by up to 100 ms, and
the toggle rule does not survive such a drive lag: 1 rehearsal in 8 ran away to a blocked tilt),
the room (sim_harness's kinematic pack: the load on its six agents, a scenario's start and
obstacles) and the WiFi (loopback: no loss, no delay).

The relay talks as `pack relay` does (host/relay/status.py: the short line, each warning
once, the summary; --verbose: the long line), reads the operator's log (host/fleet/oplog.py)
and, with --record, records the session, the operator's commands included.

The operator works it from another terminal with the fleet commands, against the stand-in
boards' addresses (those of the pack file): `pack arm --pack pack.toml`, `pack start`, `pack
stop`, `pack estop`, `pack clear-estop`. The rehearsal says what happened, one line each
("rehearse: ..."): the robots' states as they change, when the load is level (tilt below
2 degrees) after the pack started, when every agent has stopped after an e-stop or a stop.

Refused before anything moves, naming both sides: a world (the [rehearsal] scenario) of
another preset than the pack file's, obstacles the world has that the relay does not name, a
load the relay reads as one rigid body (the fake Motive streams its three corners), a robot
address not on this machine, a pack file other than the one provisioned (deploy copies the
provisioned configs).

Ctrl-C, SIGTERM or SIGHUP end it between two frames: every robot is sent a stop, the fake
Motive stops, every board's micropython is killed by its pid (and waited for).

    [rehearsal]                 # optional; flags win
    scenario = "balance"        # the world: a built-in scenario or a TOML file (default: the
                                # preset's: balance on paper-sim, lab-balance on lab)
    mocap_hz = 100              # the fake Motive's frame rate
    mpy = true                  # deploy as `pack deploy --mpy`
"""

import os
import random
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time

from host.args import PackError
from host.fleet.firmware import ROBOT_HEAP
from host.live import feeds
from host.live.server import add_live_flag
from host.standin import motive_world
from host.standin.hil import wheel_velocity
from shared_algo import omni, wire
from shared_algo.params import N_AGENTS

DEFAULT_SCENARIO = {"paper-sim": "balance", "lab": "lab-balance"}
FIELDS = {"scenario": str, "mocap_hz": (int, float), "mpy": bool}
LEVEL_DEG = 2.0  # "level": the paper's criterion
STILL_M_S = 1e-6  # an agent slower than this has stopped
RUNNING = wire.STATE_NAMES.index("running")


class RehearsalError(PackError):
    """A rehearsal that cannot start; one line."""


_SAY = threading.Lock()


def line_out(text):
    """One line, whole (the boards' threads say their consoles' lines too)."""
    with _SAY:
        sys.stdout.write(text + "\n")
        sys.stdout.flush()


def say(text):
    line_out("rehearse: " + text)


# ---- what to rehearse: the pack file's tables, checked ------------------------------------------
def settings(cfg, args):
    """The [rehearsal] table of the pack file, flags over it -> dict(scenario, mocap_hz, mpy)."""
    path = cfg.path
    table = dict(cfg.pack.tables.get("rehearsal", {}))
    for k, v in table.items():
        if k not in FIELDS:
            raise RehearsalError("%s: rehearsal.%s: unknown field (known: %s)" % (path, k, ", ".join(sorted(FIELDS))))
        if isinstance(v, bool) is not (FIELDS[k] is bool) or not isinstance(v, FIELDS[k]):
            raise RehearsalError("%s: rehearsal.%s: must be %s, got %r" % (
                path, k, {str: "a string", bool: "true or false"}.get(FIELDS[k], "a number"), v))
    out = {"scenario": table.get("scenario", DEFAULT_SCENARIO.get(cfg.preset, "balance")),
           "mocap_hz": float(table.get("mocap_hz", 100.0)), "mpy": table.get("mpy", True)}
    if getattr(args, "scenario", None):
        out["scenario"] = args.scenario
    if getattr(args, "mocap_hz", None):
        out["mocap_hz"] = args.mocap_hz
    if getattr(args, "no_mpy", False):
        out["mpy"] = False
    if not 1.0 <= out["mocap_hz"] <= 1000.0:
        raise RehearsalError("%s: rehearsal.mocap_hz: %g is outside [1, 1000]" % (path, out["mocap_hz"]))
    return out


def check_world(sc, cfg, where):
    """The world against the relay's config (the pack file): refused naming both."""
    if sc.preset != cfg.preset:
        raise RehearsalError(
            "%s: the world %r is built on preset %r (edges %.3f m), the pack file's robots and relay run "
            "preset %r (edges %.3f m): give a scenario on %r (%s), or preset = %r in [pack]" % (
                where, sc.name, sc.preset, sc.geometry["edge_m"], cfg.preset, _edge(cfg.preset), cfg.preset,
                DEFAULT_SCENARIO.get(cfg.preset, "a TOML file with preset = %r" % cfg.preset), sc.preset))
    if sc.polygons:
        raise RehearsalError("%s: the world %r has polygon obstacles, which Motive cannot stream as rigid "
                             "bodies: use disc obstacles" % (where, sc.name))
    if cfg.load_body is not None:
        raise RehearsalError("%s: relay.load.body = %r: the fake Motive streams the load as its three "
                             "corners: give relay.load = {corners = [...]} for the rehearsal"
                             % (cfg.path, cfg.load_body))
    if len(sc.discs) != len(cfg.obstacle_bodies):
        raise RehearsalError("%s: the world %r has %d disc obstacle(s), the relay names %d "
                             "([[relay.obstacles]]): it would not avoid them; name one per obstacle, in "
                             "the scenario's order" % (cfg.path, sc.name, len(sc.discs), len(cfg.obstacle_bodies)))
    for k, ((_x, _y, r), (name, radius)) in enumerate(zip(sc.discs, cfg.obstacle_bodies)):
        if abs(r - radius) > 1e-3:
            raise RehearsalError("%s: relay.obstacles[%d] (%r) has radius_m %g, the world's obstacle %d %g"
                                 % (cfg.path, k, name, radius, k, r))


def _edge(preset):
    from shared_algo.params import geometry
    return geometry(preset)["edge_m"]


def check_robots(cfg, provisioned):
    """Every robot on this machine (127.x.x.x), each address and port once; the pack file the
    one provisioned (deploy copies the provisioned configs)."""
    seen = {}
    for r in cfg.robots:
        where = "%s: robot[%d].address" % (cfg.path, cfg.robot_index[r.id])
        if not r.host.startswith("127."):
            raise RehearsalError("%s: %r is not on this machine: a rehearsal's robots are stand-in boards "
                                 "on loopback: give address = \"127.0.0.1\" and a port of its own (port = "
                                 "5810 + id) in a pack file for the rehearsal, and provision it" % (where, r.host))
        if (r.host, r.port) in seen:
            raise RehearsalError("%s: %s:%d is robot %d's too: give each robot a port of its own"
                                 % (where, r.host, r.port, seen[(r.host, r.port)]))
        seen[(r.host, r.port)] = r.id
    try:
        with open(cfg.path) as f:
            mine = f.read()
        with open(provisioned) as f:
            theirs = f.read()
    except OSError as e:
        raise RehearsalError("%s: cannot read %s (%s): run `pack provision --pack %s`"
                             % (cfg.path, e.filename, e.strerror, cfg.path)) from None
    if mine != theirs:
        raise RehearsalError("%s differs from the provisioned pack file %s (the configs deploy copies): "
                             "run `pack provision --pack %s` again" % (cfg.path, provisioned, cfg.path))


# ---- the room ----------------------------------------------------------------------------------
class World:
    """The simulated room: scenario sc's load on its six agents (sim_harness's kinematic pack),
    each agent moved, over wall-clock time, at the velocity its robot's virtual motors were last
    set to (set_wheels: from the board's console as the motors change, so the world follows a
    command at once, as a real drive would, not at the next 10 Hz telemetry); served as Motive's
    rigid bodies, named as the relay's config names them, each frame the world as it is then
    (advance). Board threads set the motors, the fake Motive's thread advances: one lock."""

    def __init__(self, sc, cfg):
        from sim_harness.placement import start_configuration
        start = start_configuration(sc, random.Random(sc.seed))
        self.sc, self.pack, self.headings = sc, start.pack, start.headings
        self.names = {"robots": [r.body for r in cfg.robots], "corners": list(cfg.corner_bodies),
                      "obstacles": [n for n, _r in cfg.obstacle_bodies]}
        self.index = {r.id: i for i, r in enumerate(cfg.robots)}  # robot id -> its agent
        self.omni = omni.Omni()
        self.lock = threading.Lock()
        self.speed = [0.0] * N_AGENTS
        self.vel = [(0.0, 0.0)] * N_AGENTS
        self.moved = [[0.0, 0.0] for _ in range(N_AGENTS)]  # travel not yet given to the pack
        self.t0 = time.monotonic()
        self.since = [self.t0] * N_AGENTS
        self.bodies = motive_world.pack_bodies(sc, self.pack, self.headings, self.names)

    def tilt_deg(self):
        with self.lock:
            return self.pack.tilt_deg()

    def _carry(self, i, now):
        dt = now - self.since[i]
        if dt > 0:
            self.moved[i][0] += self.vel[i][0] * dt
            self.moved[i][1] += self.vel[i][1] * dt
            self.since[i] = now

    def set_wheels(self, robot_id, wheels, now=None):
        """Robot robot_id's virtual motors are now at wheels (rad/s x3): its agent has moved at
        the old velocity until now, and moves at the new one from now."""
        i = self.index[robot_id]
        with self.lock:
            self._carry(i, time.monotonic() if now is None else now)
            vx, vy = wheel_velocity(self.omni, wheels, self.headings[i])
            self.vel[i] = (vx, vy)
            self.speed[i] = (vx * vx + vy * vy) ** 0.5

    def advance(self, now=None):
        """The world at `now`: each agent moved by what its velocities carried it since the
        last advance (piecewise, exactly), the load with them (Eq. 5) -> Motive's bodies."""
        with self.lock:
            now = time.monotonic() if now is None else now
            p = self.pack
            ax, ay = list(p.ax), list(p.ay)
            moved = False
            for i in range(N_AGENTS):
                self._carry(i, now)
                dx, dy = self.moved[i]
                if dx or dy:
                    ax[i] += dx
                    ay[i] += dy
                    self.moved[i] = [0.0, 0.0]
                    moved = True
            if moved:
                p.move_agents(ax, ay)
                self.bodies = motive_world.pack_bodies(self.sc, p, self.headings, self.names)
            return self.bodies

    def fastest(self):
        return max(self.speed)


class Console:
    """One board's console, fed by its thread (UnixBoard on_output): each `wheels a b c` line
    (hal_unix with PACK_DEBUG=1: its virtual motors changed) sets the agent's motors in the
    world; any other line (the app's own: "pack-3: estop ...") is said."""

    MAX_LINE = 4096

    def __init__(self, robot_id, world, out=say):
        self.robot_id, self.world, self.out = robot_id, world, out
        self.buf = b""

    def __call__(self, data):
        self.buf += data
        *lines, self.buf = self.buf.split(b"\n")
        if len(self.buf) > self.MAX_LINE:  # not a line of ours: said cut
            lines.append(self.buf)
            self.buf = b""
        for raw in lines:
            line = raw.decode("utf-8", "replace").strip()
            if line.startswith("wheels "):
                try:
                    w = [float(x) for x in line.split()[1:4]]
                except ValueError:
                    w = []
                if len(w) == 3:
                    self.world.set_wheels(self.robot_id, w)
                    continue
            if line:
                self.out("robot %d console: %s" % (self.robot_id, line[:200]))


class Watch:
    """What the operator is told: robots' states as they change, the load level after start,
    every agent stopped after an e-stop or a stop. Also the figures of the summary."""

    def __init__(self, world, relay, out=say):
        self.world, self.relay, self.out = world, relay, out
        self.states = None
        self.started_at = None  # the first telemetry with every robot running
        self.level_s = None
        self.halt_from = None  # the first telemetry of a robot in estop/stopped after running
        self.halt_s = None
        self.min_tilt = None
        self.pack_stop = None

    def __call__(self, now):
        if self.relay.pack_stop != self.pack_stop:  # latched in the relay: said once
            self.pack_stop = self.relay.pack_stop
            self.out("the relay stopped the pack: %s (as in the lab it stays stopped until the relay "
                     "restarts: end the rehearsal and start it again)" % self.pack_stop)
        tel = [ln.telemetry for ln in self.relay.links]
        states = tuple(wire.STATE_NAMES[t["state"]] if t else "silent" for t in tel)
        t = now - self.world.t0
        tilt = self.world.tilt_deg()
        if states != self.states:
            self.states = states
            groups = {}
            for i, s in enumerate(states):
                groups.setdefault(s, []).append(str(i))
            self.out("t %.1f s: %s; tilt %.1f deg" % (t, "; ".join(
                "robot%s %s %s" % ("s" if len(v) > 1 else "", " ".join(v), k) for k, v in groups.items()), tilt))
            if all(s == "running" for s in states):
                self.started_at, self.level_s, self.halt_from, self.halt_s = now, None, None, None
            elif self.started_at is not None and self.halt_from is None and any(
                    s in ("estop", "stopped") for s in states):
                self.halt_from = now
        if self.started_at is not None and self.halt_from is None and self.level_s is None and tilt < LEVEL_DEG:
            self.level_s = now - self.started_at
            self.out("level: tilt %.2f deg (below %g), %.2f s after every robot was running"
                     % (tilt, LEVEL_DEG, self.level_s))
        if self.halt_from is not None and self.halt_s is None and self.world.fastest() < STILL_M_S \
                and all(s != "running" for s in states):
            self.halt_s = now - self.halt_from
            self.out("every agent stopped: %s; %.2f s after the first robot left running; tilt %.1f deg"
                     % (", ".join(sorted(set(states))), self.halt_s, tilt))
        if self.min_tilt is None or tilt < self.min_tilt:
            self.min_tilt = tilt


class Stepping:
    """The source the relay polls: the watch looks, then the NatNet source is polled as usual
    (the room moves on its own: the boards' motors set it, each fake Motive frame advances it)."""

    def __init__(self, source, watch):
        self.source, self.watch = source, watch

    def poll(self, timeout_s):
        self.watch(time.monotonic())
        return self.source.poll(timeout_s)

    def __getattr__(self, name):  # body_names, frames_received, news, finished: the source's
        return getattr(self.source, name)


# ---- the boards ------------------------------------------------------------------------------
def start_boards(cfg, folder, mpy, heap=ROBOT_HEAP, boards=None, out=say, at_once=3, console=None):
    """Six stand-in boards: each a unix-port REPL deployed by `pack deploy` itself (a process of
    its own per board, --resume, at_once of them at a time), then started again running main.py
    (the reset after a deploy), ready when its banner says idle. Each board and each deploy
    process is in `boards` (a Boards) as soon as it exists, so an interrupt finds it to kill.
    console(robot id) -> the board's on_output (a Console): its app runs with PACK_DEBUG=1, so
    that it prints each change of its virtual motors there."""
    from host.fleet.unixboard import UnixBoard
    boards = Boards() if boards is None else boards
    repls = {r.id: boards.add(UnixBoard(os.path.join(folder, "board%d" % r.id), heap=heap)) for r in cfg.robots}
    todo = list(cfg.robots)
    errors = []
    while todo:
        batch, todo = todo[:at_once], todo[at_once:]
        procs = []
        for r in batch:
            cmd = [sys.executable, "-m", "host.cli", "deploy", "--port", repls[r.id].url, "--robot-id", str(r.id),
                   "--resume"] + (["--mpy"] if mpy else [])
            procs.append((r, boards.spawn(cmd)))
        for r, proc in procs:
            text, _ = proc.communicate(timeout=300)
            for ln in text.splitlines():
                out("deploy: " + ln.strip())
            if proc.returncode != 0:
                errors.append("robot %d: %s" % (r.id, (text.strip().splitlines() or ["pack deploy failed"])[-1]))
        if errors:
            raise RehearsalError("; ".join(errors))
    for r in cfg.robots:
        repl = repls[r.id]
        repl.close()
        boards.remove(repl)
        b = boards.add(UnixBoard(repl.folder, ("-i", "main.py"), isig=True, ready=b"pack-%d: " % r.id, heap=heap,
                                 env=dict(os.environ, PACK_DEBUG="1") if console else None,
                                 on_output=console(r.id) if console else None))
        b.rid = r.id
        banner = b.banner.decode("utf-8", "replace")
        if "pack-%d: idle" % r.id not in banner:
            raise RehearsalError("robot %d did not start idle: %s" % (r.id, banner.strip().splitlines()[-1]))
    return boards


class Boards(list):
    """The boards started so far; once closing, a board started late (a deploy thread still
    running after a Ctrl-C) is killed as it is added."""

    def __init__(self):
        super().__init__()
        self.lock = threading.Lock()
        self.closing = False
        self.pids = []
        self.procs = []  # the `pack deploy` processes

    def spawn(self, cmd):
        import subprocess
        with self.lock:
            if self.closing:
                raise RuntimeError("the rehearsal is ending")
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            self.procs.append(proc)
            return proc

    def add(self, b):
        with self.lock:
            if not self.closing:
                self.append(b)
                return b
        close_boards([b], self.pids)
        raise RuntimeError("the rehearsal is ending")


def close_boards(boards, pids=None):
    """Kill every board's micropython by its pid, wait for it -> the pids."""
    pids = [] if pids is None else pids
    if isinstance(boards, Boards):
        with boards.lock:
            boards.closing = True
            pids = boards.pids
        for proc in boards.procs:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=10)
            pids.append(proc.pid)
    for b in list(boards):
        pids.append(b.proc.pid)
        try:
            b.close()
        except BaseException:  # noqa: BLE001  (one stuck board must not spare the others)
            try:
                b.proc.kill()
            except OSError:
                pass
    return pids


# ---- the command ----------------------------------------------------------------------------
def do_rehearse(args):
    from host.fleet import home, known
    from host.fleet.errors import FleetError
    from host.natnet import NatNetError
    from host.relay import mocap, packconfig, relay as relay_mod
    from host.standin.fake_motive import FakeMotive
    from sim_harness.scenario import ScenarioError, load
    try:
        path = known.pack_path(args.pack)
        cfg = packconfig.load(path)
    except FleetError as e:
        raise RehearsalError("; ".join(e.lines)) from None
    except packconfig.PackConfigError as e:
        raise RehearsalError(str(e)) from None
    if getattr(cfg, "kind", None) != "pack file":
        raise RehearsalError("%s: this is a relay config, not a pack file: give the pack file (its "
                             "[[robot]] tables), which drives the relay too" % path)
    s = settings(cfg, args)
    try:
        sc = load(s["scenario"])
    except ScenarioError as e:
        raise RehearsalError("rehearsal.scenario: %s" % e) from None
    check_world(sc, cfg, "%s: rehearsal.scenario %r" % (cfg.path, s["scenario"]))
    check_robots(cfg, home.home() / "pack.toml")
    try:
        key = cfg.key()
    except packconfig.PackConfigError as e:
        raise RehearsalError(str(e)) from None
    own = args.boards is None
    folder = tempfile.mkdtemp(prefix="pack-rehearse-") if own else args.boards
    os.makedirs(folder, mode=0o700, exist_ok=True)
    asked = []

    def end(signum, frame):
        if asked or not running:
            asked.append(signal.Signals(signum).name)
            raise KeyboardInterrupt  # before the loop, or a second time: at once
        asked.append(signal.Signals(signum).name)

    running = []
    ends = [x for x in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)) if x is not None]
    old_handlers = {x: signal.signal(x, end) for x in ends}
    boards, fake, source, sock, r, watch, live, rec = Boards(), None, None, None, None, None, None, None
    from host.fleet import oplog
    from host.relay.status import Reporter
    report = None  # made as the relay starts: its clock is the session's
    record = getattr(args, "record", None)
    t_begin = time.monotonic()
    try:
        say("%s: %s, %s %s/%s; world %s; deploying six stand-in boards in %s%s" % (
            cfg.path, cfg.kind, cfg.mode, cfg.controller, cfg.preset, sc.name, folder,
            " (.mpy)" if s["mpy"] else ""))
        if record:
            from host.relay.recording import Recorder, RecordingError
            try:
                rec = Recorder(record, config=cfg)
            except RecordingError as e:
                raise RehearsalError(str(e)) from None
        world = World(sc, cfg)
        start_boards(cfg, folder, s["mpy"], boards=boards, console=lambda rid: Console(rid, world))
        by_id = {b.rid: b for b in boards}
        say("boards: %s" % ", ".join("robot %d %s:%d (micropython pid %d, %s)" % (
            rb.id, rb.host, rb.port, by_id[rb.id].proc.pid, by_id[rb.id].url) for rb in cfg.robots))
        world.t0 = time.monotonic()  # the room's clock starts with its first frame
        fake = FakeMotive(lambda t: world.advance(), version=(4, 1), rate_hz=s["mocap_hz"], command_port=0,
                          data_port=0, multicast=False, interface="127.0.0.1",
                          max_duration_s=30 * 24 * 3600.0)  # a lab day, and more
        fake.start(args.duration_s + 30.0 if args.duration_s else None)
        options = {k: v for k, v in cfg.source_options.items()
                   if k in ("connect_timeout_s", "modeldef_timeout_s", "keepalive_interval_s", "max_packets_per_poll",
                            "max_drain_s", "renumber_after", "reply_window_s", "modeldef_interval_s", "reset_frames")}
        source = mocap.make_source("natnet", server_ip="127.0.0.1", command_port=fake.command_port, up_axis="y",
                                   multicast=False, **options)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        live = None if args.live is None else feeds.start(args.live, "rehearse", print_fn=say)
        r = relay_mod.Relay(cfg, key, sock=sock, recorder=rec if live is None else feeds.RelayFeed(live, rec))
        if r.recorder is not None:
            r.recorder.attach(r)
        source.open()
        watch = Watch(world, r)
        from host.fleet.home import key_id
        flag = "" if args.pack is None else " --pack %s" % args.pack
        say("ready: fake Motive %s:%d (NatNet 4.1, unicast, %g Hz, %s's bodies); relay %s mode, %s "
            "controller, telemetry on UDP %d, key id %s" % (
                "127.0.0.1", fake.command_port, s["mocap_hz"], sc.name, cfg.mode, cfg.controller,
                sock.getsockname()[1], key_id(key)))
        say("in another terminal: pack arm%s && pack start%s; pack estop%s; Ctrl-C here ends it"
            % (flag, flag, flag))
        running.append(True)
        report = Reporter(verbose=getattr(args, "verbose", False), long_line=relay_mod.status_line)
        relay_mod.run(r, Stepping(source, watch), duration_s=args.duration_s, stop=lambda: asked,
                      report=report, operator=oplog.Tail(), print_fn=line_out)
    except (mocap.MocapError, NatNetError, OSError, relay_mod.AddressError, RuntimeError) as e:
        raise RehearsalError(str(e)) from None
    except KeyboardInterrupt:
        if not asked:
            asked.append("SIGINT")
    finally:
        for x, h in old_handlers.items():
            signal.signal(x, h)
        for c in (source, fake, sock, live):
            if c is not None:
                try:
                    c.close()
                except OSError:
                    pass
        if rec is not None:
            from host.relay.recording import RecordingError
            try:
                rec.close()
            except RecordingError as e:
                print("pack: rehearse: recording: %s" % e, file=sys.stderr)
                record = None
        pids = close_boards(boards)
        if own:
            shutil.rmtree(folder, ignore_errors=True)
        if pids:
            gone = [p for p in pids if not os.path.exists("/proc/%d" % p)]
            say("ended%s after %.1f s: every robot sent a stop; every process it started killed (pids %s: %d of %d gone)" % (
                " by %s" % asked[0] if asked else "", time.monotonic() - t_begin,
                " ".join(map(str, pids)), len(gone), len(pids)))
    if report is not None:
        for line in report.lines(r.status()) + report.summary(record if rec is not None else None):
            line_out(line)
    if watch is not None:
        say("summary: %d frames; level after start: %s; stopped after estop/stop: %s; lowest tilt %.2f deg" % (
            r.frames, "never" if watch.level_s is None else "%.2f s" % watch.level_s,
            "-" if watch.halt_s is None else "%.2f s" % watch.halt_s, watch.min_tilt or 0.0))
    return 0


def add_rehearse(p):
    p.epilog = ("Provision first: pack provision --pack pack.toml, with every robot at address "
                "\"127.0.0.1\" and a port of its own. Then work it from another terminal: pack arm, "
                "pack start, pack stop, pack estop, pack clear-estop.")
    p.add_argument("--pack", help="the pack file (default: the provisioned one in the pack home)")
    p.add_argument("--scenario", help="the world: a built-in scenario or a TOML file (default: "
                   "[rehearsal] scenario, else the preset's own: balance, lab-balance)")
    p.add_argument("--mocap-hz", type=float, help="the fake Motive's frame rate (default 100)")
    p.add_argument("--no-mpy", action="store_true", help="deploy the modules as source (default: .mpy)")
    p.add_argument("--duration-s", type=float, help="end after this long (default: until Ctrl-C)")
    p.add_argument("--boards", help="folder of the six boards' flash (default: a temporary one, removed)")
    p.add_argument("--verbose", action="store_true",
                   help="the relay's long status line each second, as pack relay --verbose")
    p.add_argument("--record", metavar="FILE.mcap",
                   help="record the session as pack relay --record does (the operator's commands included)")
    add_live_flag(p)


if __name__ == "__main__":
    sys.exit("run it as `pack rehearse`")
