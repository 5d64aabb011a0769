# The robot app: packets in, wheel speeds out. Same file on the ESP32 and the unix port; all
# hardware is behind `hal` (hal_esp32.Hal or hal_unix.Hal, see either for the interface).
#
# One loop iteration: wait for a datagram (at most until the next telemetry or timeout is due),
# drain the socket (every datagram is decoded, so the replay window and the counters see them
# all; commands are carried out and acknowledged at once; the newest valid measurement or
# velocity is kept), then turn that setpoint into wheel speeds:
#   onboard:  measurement -> shared_algo controller -> world (vx, vy)
#   offboard: velocity packet -> world (vx, vy), wz
#   -> body frame with the compass heading (hal.compass(), else the packet's heading field)
#   -> 3-omniwheel inverse kinematics and wheel limit (shared_algo.omni) -> hal.motors()
# Safety: only the running state moves; no valid setpoint for timeout_ms -> motors stop;
# estop latches until clear_estop; a bad config means the fault state for good.
# Lockstep clock (hal.lockstep, unix port): one datagram per iteration, the packet's time t is
# the clock, and every measurement/velocity is answered at once with telemetry.

import gc
import time

from shared_algo import wire
from shared_algo.controller import CONTROLLER_IDS, make_controller, params_for
from shared_algo.omni import Omni
from shared_algo.params import check_param, params_text
from shared_algo.sensing import Measurement

try:
    from micropython import const
except ImportError:
    def const(x):
        return x

FW = (0, 4, 0)  # firmware version in telemetry (0.2: a ping and a refusal are answered with
# telemetry; 0.3: wire v2, a boot nonce, packets bound to it; 0.4: wire v3, the config digest)
IDLE, ARMED, RUNNING, STOPPED, ESTOP, FAULT = range(6)  # wire.STATE_NAMES
OK, REFUSED, INVALID, ERROR = range(4)  # wire.RESULT_NAMES
_DRAIN = const(16)  # most datagrams handled per iteration, so a flood cannot starve the loop
_POLL_MS = const(50)  # longest wait per iteration in real time (the watchdog is fed as often)
_WDT_MS = const(2000)  # hardware watchdog timeout once armed
_GC_MS = const(100)  # telemetry's free heap: a collection at most this often [ms, real time]
# Controller ids on the wire (set_controller): shared_algo.controller.CONTROLLER_IDS

_ticks_us = time.ticks_us
_ticks_diff = time.ticks_diff
_ticks_add = time.ticks_add


class Robot:
    """One robot. cfg, errors: from fwconfig.load(); any error -> the fault state."""

    def __init__(self, hal, cfg, errors):
        self.hal = hal
        self.cfg = cfg
        self.errors = errors
        self.id = cfg.get("id")
        self.name = "pack-%s" % ("?" if self.id is None else self.id)
        self.state = FAULT if errors else IDLE
        self.mode = 1 if cfg.get("mode") == "offboard" else 0
        self.lockstep = cfg.get("clock") == "lockstep"
        self.timeout = cfg.get("timeout_ms") or 250
        self.tel_ms = int(1000 / (cfg.get("telemetry_hz") or 10.0))
        self.wheels = [0.0, 0.0, 0.0]
        self.m = Measurement()  # the newest accepted measurement
        self._spare = Measurement()  # decoded into, then swapped with self.m if valid
        self.vel = (0.0, 0.0, 0.0, 0.0)  # newest velocity: vx, vy [m/s world], wz, heading
        self.fresh = 0  # wire type of a setpoint not yet acted on (0: none)
        self.last_rx = 0  # ticks_ms of the newest valid setpoint
        self.moving = False  # wheels commanded nonzero since the last setpoint
        self.peer = None  # address of the newest checked packet (not a ping): telemetry goes there
        self.peer_id = wire.HOST
        self.peer_nonce = bytearray(8)  # ... and that sender's nonce: its telemetry carries it
        self.last_ack = 0
        self.loop_us = 0
        self.digest = cfg.get("digest") or 0  # of the deployed config (main.py: fwconfig.digest)
        self.traj = None  # the trajectory set_trajectory gave (shared_algo.trajectory), or None
        self.parts = None  # a set_trajectory under way: [total, t0, waypoints so far]
        self.told = 0  # set_goal explained once
        self.bad_steps = 0  # setpoints the controller answered with nan/inf or an exception
        self.old_wire = 0  # packets of another wire version (said once)
        self.oom = 0  # datagrams dropped for want of heap outside the decoder (said once)
        self.free = 0  # free heap right after the last collection [bytes]: telemetry's free_heap
        self.gc_at = None  # time.ticks_ms() of that collection
        self.rx = self.tx = None
        self.ctrl = self.omni = None
        if self.id is not None and cfg.get("key") is not None:
            # a boot nonce, new at every boot (after hal.setup: on the ESP32 the RNG is random
            # once the radio is on): host packets must carry it, so no capture from an earlier
            # boot is taken; this boot's own packets number from 1 (hosts key them by it)
            n = wire.new_nonce()
            self.rx = wire.Receiver(cfg["key"], self.id, n)
            self.tx = wire.Sender(cfg["key"], self.id, 1, n)
        if not errors:
            self.params = self._params(cfg)
        if not errors:
            self.ctrl = make_controller(cfg["controller"], self.id, self.params)
            self.omni = Omni(cfg["wheel_radius_m"], cfg["base_radius_m"],
                             cfg["max_wheel_speed_rad_s"], cfg["wheel_offset_rad"])

    def _params(self, cfg):
        """The preset's controller parameters with the config's `params` over them; a name the
        controller does not take is a config error (and the fault state)."""
        try:
            return params_for(cfg["controller"], cfg["preset"], cfg["params"])
        except ValueError as e:
            self.errors.append("%s: params: %s: %s" % (self.hal.config_path(), cfg["controller"], e))
            self.state = FAULT
            return None

    # -- console -------------------------------------------------------------------------------
    def say(self, msg):
        print("%s: %s" % (self.name, msg))

    def banner(self):
        for e in self.errors:
            print(e)
        c = self.cfg
        where = "udp %s:%s" % (c.get("bind") or "*", c.get("port")) if c.get("port") else "no udp port"
        if self.state == FAULT:
            self.say("fault: bad config, motors off, refusing to move (%s%s)" % (
                where, "" if self.rx else "; cannot answer: no valid id/key"))
        else:
            self.say("%s; %s %s/%s%s; %s; clock %s" % (
                wire.STATE_NAMES[self.state], c["mode"], c["controller"], c["preset"],
                params_text(c["params"]), where,
                c["clock"]))

    # -- motors --------------------------------------------------------------------------------
    def halt(self):
        w = self.wheels
        w[0] = w[1] = w[2] = 0.0
        self.hal.stop()
        self.moving = False

    def act(self, kind):
        """Wheel speeds from the newest setpoint of wire type `kind`."""
        if self.state != RUNNING:
            return
        h = self.hal.compass()
        w = self.wheels
        if kind == wire.MEASUREMENT:
            m = self.m
            try:
                vx, vy = self.ctrl.step(m)
                bad = vx - vx or vy - vy  # nan or inf: no wheel speeds
            except Exception as e:  # a bug in the controller: the robot stops, and listens on
                bad = e
            if bad:  # stop, say so once, count it; the next setpoint tries again
                self.bad_steps += 1
                if self.bad_steps == 1:
                    self.say("controller %s %s: motors stopped" % (self.ctrl.name, "returned a non-finite "
                             "velocity" if type(bad) is float else "raised %r" % (bad,)))
                return self.halt()
            self.omni.drive(vx, vy, 0.0, m.heading if h is None else h, w)
        else:
            v = self.vel
            self.omni.drive(v[0], v[1], v[2], v[3] if h is None else h, w)
        self.hal.motors(w)
        self.moving = w[0] != 0.0 or w[1] != 0.0 or w[2] != 0.0

    # -- packets -------------------------------------------------------------------------------
    def handle(self, data, addr):
        """Decode one datagram and take it in; returns its wire type, 0 if it was dropped."""
        rx = self.rx
        kind, x = rx.decode(data, self._spare)
        if kind is None:
            if x == "version" and not self.old_wire:
                self.old_wire = 1
                self.say("refusing wire v%d packets: this firmware speaks v%d (update the host "
                         "tools, or deploy the firmware they came with)" % (data[2], wire.VERSION))
            return 0  # counted by the receiver (rejected in telemetry)
        if kind == wire.TELEMETRY or kind == wire.ACK:
            return 0  # a robot's packet type (robot -> host): not ours to act on or answer
        if rx.checked and (kind != wire.COMMAND or x[1] != wire.PING):
            # bound to this boot and newer than its stream: its sender is who we answer; a
            # ping, a stop or an e-stop taken unchecked (a replay, a host that does not know
            # the nonce yet) is answered where it came from but takes nothing over
            self.peer = addr
            self.peer_id = rx.sender
            self.peer_nonce[:] = rx.from_nonce
        if kind == wire.MEASUREMENT:
            self.hal.advance(x.t)
            if self.mode != 0:
                return kind  # a setpoint of the other mode: answered (lockstep), not obeyed
            self._spare = self.m
            self.m = x
        elif kind == wire.VELOCITY:
            if self.mode != 1:
                return kind
            self.vel = x
        else:  # wire.COMMAND
            self.command(x[0], x[1], x[2], addr)
            return kind
        self.fresh = kind
        self.last_rx = self.hal.ticks_ms()
        return kind

    def command(self, cmd_id, op, arg, addr):
        r = self._do(op, arg)
        self.last_ack = cmd_id
        rx = self.rx
        self.hal.send(self.tx.ack(rx.sender, cmd_id, r, to=rx.from_nonce), addr)
        if r == REFUSED or op == wire.PING:
            # to the sender now, not at the next period (by then a relay's packet has taken the
            # telemetry back): a ping's answer is the state (and this boot's nonce, and the
            # newest number taken from the sender), a refusal's reason is in it
            self.telemetry(addr, rx.sender, rx.from_nonce)

    def _do(self, op, arg):
        s = self.state
        if op == wire.PING:
            return OK
        if op == wire.ESTOP:
            self.halt()
            if s != FAULT:
                self.state = ESTOP
                self.say("estop (latched until clear_estop)")
            return OK
        if s == FAULT:
            if op == wire.STOP:
                return OK
            self.say("fault: refusing %s: %s" % (wire.OP_NAMES[op], "; ".join(self.errors)))
            return REFUSED
        if op == wire.STOP:
            if s in (ARMED, RUNNING):
                self.halt()
                self.state = STOPPED
            return OK
        if op == wire.CLEAR_ESTOP:
            if s == ESTOP:
                self.state = IDLE
                self.say("estop cleared: idle")
            return OK
        if s == ESTOP:
            return REFUSED if op in (wire.ARM, wire.START) else self._tune(op, arg)
        if op == wire.ARM:
            if s in (IDLE, STOPPED):
                self.hal.wdt_start(_WDT_MS)
                self.state = ARMED
            return OK
        if op == wire.START:
            if s == IDLE:
                return REFUSED  # arm first
            if s != RUNNING:
                self.ctrl.reset()
                self.fresh = 0  # move only on a setpoint that comes after start
                self.state = RUNNING
            return OK
        return self._tune(op, arg)

    def _tune(self, op, arg):
        if op == wire.SET_GAINS:
            for g in arg:  # each as a config's params would be checked (v_max > 0, k1 >= 0 ...)
                try:
                    check_param(g, arg[g])
                except ValueError:
                    return INVALID
            for g in arg:
                self.params[g] = arg[g]
            self.ctrl.set_params(self.params)
            return OK
        if op == wire.SET_CONTROLLER:
            if arg >= len(CONTROLLER_IDS):
                return INVALID
            if self.state == RUNNING:
                return REFUSED  # stop first: a new controller starts from scratch
            try:
                ctrl = make_controller(CONTROLLER_IDS[arg], self.id, self.params)
                if self.traj is not None:  # the trajectory stays: the new one follows it too
                    ctrl.set_trajectory(self.traj)
                self.ctrl = ctrl
            except Exception as e:  # noqa: BLE001  (compiling its module...): the old one stays
                gc.collect()
                self.say("set_controller %s: %s" % (CONTROLLER_IDS[arg], "out of heap loading it (deploy "
                         "with --mpy)" if isinstance(e, MemoryError) else repr(e)))
                return ERROR
            return OK
        if op == wire.SET_TRAJECTORY:
            try:
                import fwtraj  # only a robot given a trajectory loads it (docs/HEAP.md)
                return fwtraj.take(self, arg)
            except MemoryError:
                self.parts = None
                gc.collect()
                self.say("set_trajectory: out of heap (deploy with --mpy)")
                return ERROR
        if op == wire.SET_GOAL:
            # The robot cannot place a world-frame goal: it knows no absolute position, only
            # what its measurement gives (goal minus load centre), which the relay computes.
            if not self.told:
                self.say("set_goal refused: the relay owns the goal (measurements carry it)")
                self.told = 1
            return REFUSED
        return INVALID

    def free_heap(self):
        """Free heap right after a collection, collected again when the last is _GC_MS old:
        what is really free (gc.mem_free() alone counts garbage as used and swings by a loop's
        allocation), at a cost of one collection a telemetry period."""
        now = time.ticks_ms()
        if self.gc_at is None or _ticks_diff(now, self.gc_at) >= _GC_MS:
            gc.collect()
            self.free = gc.mem_free()
            self.gc_at = now
        return self.free

    def telemetry(self, addr=None, dest=0, to=None):
        """Telemetry to addr (sender id dest, its nonce to), by default to the peer."""
        if addr is None:
            addr, dest, to = self.peer, self.peer_id, self.peer_nonce
            if addr is None:
                return
        rx = self.rx
        self.hal.send(self.tx.telemetry(
            dest, self.state, self.mode, self.wheels,
            self.ctrl.delta if self.ctrl is not None and self.state == RUNNING else 0, rx.rx_ok, rx.rx_bad,
            rx.missed if rx.missed > 0 else 0, self.last_ack, FW, self.free_heap(),
            self.loop_us, rx.newest(dest), self.digest, to=to), addr)

    def take(self, pkt):
        """handle() one datagram; out of heap outside the decoder (which counts its own), the
        datagram is dropped, never the robot."""
        try:
            return self.handle(pkt[0], pkt[1])
        except MemoryError:
            gc.collect()
            self.oom += 1
            if self.oom == 1:
                try:
                    self.say("out of heap handling a packet: dropped")
                except MemoryError:
                    pass
            return 0

    # -- the loop ------------------------------------------------------------------------------
    def run(self):
        """Run until KeyboardInterrupt (main.py stops the motors then)."""
        self.halt()
        self.banner()
        hal = self.hal
        if self.rx is None:
            while True:  # nothing can be authenticated (no valid id or key): sit still
                hal.recv(_POLL_MS)
                hal.feed()
        if self.lockstep:
            self._run_lockstep()
        now = hal.ticks_ms()
        next_tel = _ticks_add(now, self.tel_ms)
        while True:
            wait = _ticks_diff(next_tel, now)
            if self.moving:
                left = _ticks_diff(_ticks_add(self.last_rx, self.timeout), now)
                if left < wait:
                    wait = left
            if wait > _POLL_MS:
                wait = _POLL_MS
            pkt = hal.recv(wait if wait > 0 else 0)
            t0 = _ticks_us()
            n = 0
            while pkt is not None:
                self.take(pkt)
                n += 1
                if n >= _DRAIN:
                    break
                pkt = hal.recv(0)
            now = hal.ticks_ms()
            if self.fresh:
                self.act(self.fresh)
                self.fresh = 0
            elif self.moving and _ticks_diff(now, self.last_rx) >= self.timeout:
                self.halt()  # no valid setpoint for timeout_ms
            if n:
                self.loop_us = _ticks_diff(_ticks_us(), t0)
            if _ticks_diff(now, next_tel) >= 0:
                self.telemetry()
                next_tel = _ticks_add(next_tel, self.tel_ms)
                if _ticks_diff(next_tel, now) <= 0:  # fell behind: no burst to catch up
                    next_tel = _ticks_add(now, self.tel_ms)
            hal.feed()

    def _run_lockstep(self):
        # One datagram per iteration; the simulator waits for the telemetry of each setpoint.
        # The timeout here is a real-time guard: no valid setpoint for timeout_ms -> motors stop
        # (the simulator has paused or gone; the next setpoint is acted on as usual). Other
        # datagrams (junk, pings, a measurement an offboard robot ignores) do not hold it off.
        # hal.ticks_ms() is the simulator's clock here; the guard runs on the real one.
        hal = self.hal
        last = time.ticks_ms()  # real time of the newest setpoint acted on
        while True:
            wait = self.timeout
            if self.moving:
                wait = _ticks_diff(_ticks_add(last, self.timeout), time.ticks_ms())
                if wait < 0:
                    wait = 0
            pkt = hal.recv(wait)
            if pkt is not None:
                t0 = _ticks_us()
                kind = self.take(pkt)
                if kind == wire.MEASUREMENT or kind == wire.VELOCITY:
                    if self.fresh:
                        last = time.ticks_ms()
                        self.act(kind)
                        self.fresh = 0
                    self.loop_us = _ticks_diff(_ticks_us(), t0)
                    self.telemetry()  # every setpoint is answered: the simulator waits for it
            if self.moving and _ticks_diff(time.ticks_ms(), last) >= self.timeout:
                self.halt()
            hal.feed()
