"""What the commands hand the live view: a tick of their own made into a channels.View.

- RelayFeed: stands where the relay's recorder stands (Relay(recorder=feed)) and passes every
  call on to the real recorder, if any; the relay's calls only keep a reference, and the view is
  published in flush(), which host.relay.relay.run calls after a frame's packets are out. The
  relay itself is read duck-typed (attach(relay)), never imported.
- run_sim: sim_harness.runner.run with an on_tick that publishes each tick, paced at `speed`
  times real time (0: as fast as the simulator goes).
- pack_view: a simulator pack (sim_harness) as a View, for `pack hil` too.
"""

import math
import random
import time

from host.live import channels as ch
from shared_algo import omni
from shared_algo.params import N_AGENTS, geometry
from shared_algo.wire_fmt import STATE_NAMES

__all__ = ["RelayFeed", "run_sim", "pack_view", "start"]


def start(address, what, print_fn=print, **options):
    """A LiveView on address (host, port), its URL printed; options go to LiveView (max_hz ...);
    raises host.live.server.LiveError."""
    from host.live.server import LiveView  # noqa: PLC0415
    host, port = address
    view = LiveView(host, port, name="robotic-pack %s" % what, **options)
    note = "" if host in ("127.0.0.1", "localhost", "::1") else " (reachable from the network on %s)" % host
    print_fn("live: Foxglove WebSocket on ws://%s:%d%s; open it in Foxglove (docs/LIVE.md)"
             % (host, view.port, note))
    return view


def _state_name(v):
    if isinstance(v, int):
        return STATE_NAMES[v] if 0 <= v < len(STATE_NAMES) else "unknown"
    return v or "unknown"


class RelayFeed:
    """A recorder for the relay that feeds the live view (and the recording, if given)."""

    def __init__(self, live, recorder=None):
        self.live = live
        self.recorder = recorder
        self.relay = None
        self._snap = None
        self._tick = -1
        self._geometry = {}
        self._states = {}
        self._acks = {}
        self._stop = None
        self._warned = set()

    def attach(self, relay):
        self.relay = relay
        self._geometry = geometry(relay.cfg.preset)
        if self.recorder is not None and hasattr(self.recorder, "attach"):
            self.recorder.attach(relay)
        return self

    # the recorder's calls: passed on; the frame kept for flush()
    def mocap(self, snap):
        self._tick += 1
        self._snap = snap
        if self.recorder is not None:
            self.recorder.mocap(snap)

    def packet(self, robot_id, data):
        if self.recorder is not None:
            self.recorder.packet(robot_id, data)

    def telemetry(self, robot_id, fields):
        if self.recorder is not None:
            self.recorder.telemetry(robot_id, fields)
        state = _state_name(fields.get("state"))
        old = self._states.get(robot_id)
        if old != state:
            self._states[robot_id] = state
            if old is not None:
                self.live.log("robot %d: %s -> %s" % (robot_id, old, state), ch.INFO, "robot%d" % robot_id)
        ack = fields.get("last_ack")
        if ack is not None and self._acks.get(robot_id, ack) != ack:
            self.live.log("robot %d acknowledged command %d" % (robot_id, ack), ch.INFO, "robot%d" % robot_id)
        self._acks[robot_id] = ack

    def operator(self, record):
        """An operator's pack command (the relay reads host/fleet/oplog.py's log): recorded, if
        the recorder records them, and on /pack/log."""
        if self.recorder is not None and getattr(self.recorder, "operator", None) is not None:
            self.recorder.operator(record)
        self.live.log(ch.operator_text(record), ch.INFO if record.get("ok", True) else ch.WARNING, "operator")

    def status(self, status):
        if self.recorder is not None:
            self.recorder.status(status)
        now = set(status.get("warnings") or ())
        for w in sorted(now - self._warned):
            self.live.log(w, ch.WARNING, "relay")
        self._warned = now

    def flush(self):
        if self.recorder is not None:
            self.recorder.flush()
        r, snap = self.relay, self._snap
        if r is None:
            return
        if r.pack_stop != self._stop:
            self._stop = r.pack_stop
            if r.pack_stop is not None:
                self.live.log("pack stopped: %s" % r.pack_stop, ch.ERROR, "relay")
        if snap is None:
            return
        self._snap = None
        self.live.publish(self.view(snap), r.last_frame_at if r.last_frame_at is not None else time.monotonic())

    def view(self, snap):
        """The relay's state after this frame as a View."""
        r = self.relay
        st = r.state
        agents, heads, states, robots, framed = [], [], [], [], set()
        for i, link in enumerate(r.links):
            b = snap.bodies.get(link.body)
            z = b.position[2] if b is not None else 0.0
            agents.append((st.ax[i], st.ay[i], z))
            heads.append(st.heading[i])
            framed.add(link.body)
            t = link.telemetry
            state = _state_name(t.get("state")) if t is not None else "unknown"
            if r.pack_stop is not None or link.stopped_for is not None:
                state = "stopped" if state in ("running", "unknown", "armed") else state
            states.append(state)
            quality = None
            if t is not None and link.sent_at_telemetry and link.loss_mark is not None:
                sent = link.sent_at_telemetry - link.loss_mark[0]
                got = t.get("rx", 0) - link.loss_mark[1]
                quality = max(0.0, min(1.0, got / sent)) if sent > 0 else None
            robots.append({"id": link.id, "state": state,
                           "toggle": None if t is None else t.get("toggle"),
                           "estimate": None if t is None else t.get("estimate"),
                           "wheels": None if t is None or t.get("wheels") is None else list(t["wheels"]),
                           "missed": None if t is None else t.get("missed"),
                           "rejected": None if t is None else t.get("rejected"),
                           "link": quality, "stopped_for": link.stopped_for})
        cfg = r.cfg
        nodes = None
        if r.tilt_deg is not None:
            nodes = [(st.nx[j], st.ny[j], st.nz[j]) for j in range(3)]
        framed.update(cfg.corner_bodies or ())
        extra = [(b.name, tuple(b.position), tuple(b.quaternion)) for b in snap.bodies.values()
                 if b.tracking_valid and b.name not in framed and b.name not in ("load",)]
        goal = cfg.goal if cfg.goal is not None else ((st.goal_x, st.goal_y) if r.goal_set else None)
        return ch.View(t=snap.time_s, tick=self._tick, agents=agents, headings=heads, nodes=nodes,
                       tilt_deg=r.tilt_deg, states=states, robots=robots, extra=extra,
                       discs=list(st.discs), polygons=[], goal=goal,
                       route=None if r.route is None else [tuple(p) for p in r.route.path],
                       geometry=self._geometry)

    def close(self):
        if self.recorder is not None:
            self.recorder.close()


def pack_view(t, tick, pack, sc, headings, route=None, states=None, robots=None):
    """A simulator pack (sim_harness: ax, ay, nx, ny, nz, tilt_deg()) and its scenario as a View."""
    return ch.View(t=t, tick=tick, agents=[(pack.ax[i], pack.ay[i], 0.0) for i in range(N_AGENTS)],
                   headings=list(headings), nodes=[(pack.nx[j], pack.ny[j], pack.nz[j]) for j in range(3)],
                   tilt_deg=pack.tilt_deg(), states=states or ["running"] * N_AGENTS, robots=robots or [],
                   discs=list(sc.discs), polygons=[list(p) for p in sc.polygons], goal=sc.goal,
                   goal_tol_m=sc.goal_tol_m, route=route, geometry=sc.geometry)


def run_sim(sc, live, controller=None, speed=1.0, wait_s=0.0, print_fn=print, world="kinematic"):
    """runner.run(sc, controller, world=world) with each tick published to `live`, paced at
    `speed` times real time (0: unpaced); wait_s: first wait up to this long for a client to
    subscribe. Returns the Run, the same as runner.run's (the same start, drawn from the
    scenario's seed); in the MuJoCo world the poses published are MuJoCo's."""
    from sim_harness import runner  # noqa: PLC0415
    from sim_harness.placement import start_configuration  # noqa: PLC0415
    start_ = start_configuration(sc, random.Random(sc.seed))
    route = runner.plan_route(sc, start_.pack)
    path = None if route is None else [tuple(p) for p in route.path]
    headings = list(start_.headings)
    cos_h = [math.cos(h) for h in headings]
    sin_h = [math.sin(h) for h in headings]
    dt = 1.0 / sc.rate_hz
    wheels = omni.Omni()
    link = round(1.0 - sc.loss, 6)
    prev = [list(start_.pack.ax), list(start_.pack.ay)]
    if wait_s > 0:
        print_fn("live: waiting up to %g s for a client to subscribe" % wait_s)
        live.wait_for_client(wait_s)
    live.publish(pack_view(0.0, 0, start_.pack, sc, headings, path), 0.0)
    live.log("sim: %s, %s controller, seed %d%s" % (sc.name, controller or sc.controller, sc.seed,
                                                   "" if world == "kinematic" else ", %s world" % world), ch.INFO, "sim")
    t0 = time.monotonic()

    def on_tick(t, pack):
        tick = int(round(t * sc.rate_hz))
        if speed > 0:
            lag = t / speed - (time.monotonic() - t0)
            if lag > 0:
                time.sleep(lag)
        if live.wants(ch.ROBOTS):
            robots = []
            for i in range(N_AGENTS):
                vx, vy = (pack.ax[i] - prev[0][i]) / dt, (pack.ay[i] - prev[1][i]) / dt
                out = [0.0, 0.0, 0.0]
                wheels.inverse(cos_h[i] * vx + sin_h[i] * vy, cos_h[i] * vy - sin_h[i] * vx, 0.0, out)
                robots.append({"id": i, "state": "running", "toggle": None, "estimate": None,
                               "wheels": out, "missed": None, "rejected": None, "link": link, "stopped_for": None})
        else:
            robots = None
        prev[0][:], prev[1][:] = pack.ax, pack.ay
        live.publish(pack_view(t, tick, pack, sc, headings, path, robots=robots), t)

    run = runner.run(sc, controller=controller, start=start_, on_tick=on_tick, world=world)
    wall = time.monotonic() - t0
    print_fn("live: %d ticks in %.3f s of wall time (%s)" % (
        len(run.trace.t), wall, "%g times real time" % speed if speed > 0 else "unpaced"))
    s = run.metrics.summary()
    live.log("sim: %s" % ("goal reached" if s.get("success") else "failed: %s" % ", ".join(s.get("failures") or ())),
             ch.INFO if s.get("success") else ch.ERROR, "sim")
    return run


def hil_tick(live, sc):
    """on_tick(t, pack, session) for host.standin.hil.run_hil: each tick to `live`, every robot
    as its newest telemetry says (state, toggle, wheels, missed, rejected) and its link as the
    share of the setpoints sent that it answered. The session is read duck-typed."""
    from sim_harness import runner  # noqa: PLC0415
    from sim_harness.placement import start_configuration  # noqa: PLC0415
    start_ = start_configuration(sc, random.Random(sc.seed))  # run_hil's start, drawn the same way
    route = runner.plan_route(sc, start_.pack)
    path = None if route is None else [tuple(p) for p in route.path]
    headings = list(start_.headings)
    seen = {}

    def on_tick(t, pack, ses):
        tick = int(round(t * sc.rate_hz))
        states, robots = [], []
        for i in range(N_AGENTS):
            tel = ses.last_tel[i] if i < len(ses.last_tel) else None
            state = "unknown" if tel is None else _state_name(tel.get("state"))
            if seen.get(i) not in (None, state):
                live.log("robot %d: %s -> %s" % (i, seen[i], state), ch.INFO, "robot%d" % i)
            seen[i] = state
            states.append(state)
            sent = ses.sent[i]
            robots.append({"id": i, "state": state,
                           "toggle": None if tel is None else tel.get("toggle"), "estimate": None,
                           "wheels": None if tel is None or tel.get("wheels") is None else list(tel["wheels"]),
                           "missed": None if tel is None else tel.get("missed"),
                           "rejected": None if tel is None else tel.get("rejected"),
                           "link": min(1.0, ses.answered[i] / sent) if sent else None, "stopped_for": None})
        live.publish(pack_view(t, tick, pack, sc, headings, path, states=states, robots=robots), t)
    return on_tick
