"""A robot whose loop runs late: the unchanged firmware (firmware/app.py and hal_unix) under the
real MicroPython unix port, with a clock that jumps forward at one chosen moment, as it does
for a robot whose process is held off the CPU (or whose turn takes longer than its timeout)
between two statements. Such a robot finds its motor timeout already overdue when it next
computes how long to wait for a datagram; it must still stop the wheels then, at once, and go
on running its loop when no packet comes, not block until the next one (`hal.recv(-1)` waits
for ever: docs/MUTATION.md, the firmware-safety scope's "overdue wait" mutants).

The stand-in (_STALLING below) is firmware/main.py's start with two things changed: the
`time` module the firmware imports is the real one with `ticks_ms` shifted by a jump the HAL
makes, and the HAL (hal_unix.Hal) makes that jump once, right after the robot took a velocity,
and says on its console when its virtual motors start and stop, with the robot's clock."""
import re
import time

from shared_algo import wire

import waiting
from host.fleet import soak

Firmware = soak.FirmwareProcess

GEOM = {"wheel_radius_m": 0.03, "base_radius_m": 0.1, "max_wheel_speed_rad_s": 10.0,
        "wheel_offset_rad": 0.3}

# realtime: the jump [ms] after the velocity is taken, and the robot's timeout: the setpoint is
# overdue by 500 ms by the robot's clock when the loop next computes its wait
REALTIME_TIMEOUT_MS = 1000
REALTIME_JUMP_MS = 1500
LOCKSTEP_TIMEOUT_MS = 150

_STALLING = """import sys
sys.path.insert(0, %(firmware)r)
sys.path.append(%(root)r)
import time as _time


class Clock:
    # the time module as the firmware sees it: the real one, its ticks_ms shifted by `offset`;
    # pin(v): the next ticks_ms() reads exactly v, and the clock runs on from there
    def __init__(self):
        for name in dir(_time):
            if not name.startswith("_") and name != "ticks_ms":
                setattr(self, name, getattr(_time, name))
        self.offset = 0
        self.pinned = None
        self.last = 0

    def ticks_ms(self):
        if self.pinned is not None:
            v = self.pinned
            self.pinned = None
            self.offset = _time.ticks_diff(v, _time.ticks_ms())
        else:
            v = _time.ticks_add(_time.ticks_ms(), self.offset)
        self.last = v
        return v


clock = Clock()
sys.modules["time"] = clock  # before the firmware's modules import it
import app, fwconfig, hal_unix

MODE = %(mode)r
JUMP_MS = %(jump_ms)d
VELOCITY = 2  # wire type, packet byte 3


class StallingHal(hal_unix.Hal):
    stalls = 1
    _next = False
    on_at = 0

    def recv(self, ms):
        # realtime: the stall comes in the turn that took the velocity, after its datagram was
        # taken and before the turn reads the clock to act on it
        if self._next:
            self._next = False
            clock.offset += JUMP_MS
            print("stall: clock +%%d ms" %% JUMP_MS)
        got = hal_unix.Hal.recv(self, ms)
        if MODE == "realtime" and got is not None and self.stalls and got[0][3] == VELOCITY:
            self.stalls -= 1
            self._next = True
        return got

    def motors(self, w):
        moving = self.wheels[0] or self.wheels[1] or self.wheels[2]
        hal_unix.Hal.motors(self, w)
        if not moving and (w[0] or w[1] or w[2]):
            self.on_at = clock.last  # lockstep: the real time the app took just before acting
            print("motors on at %%d ms" %% clock.ticks_ms())

    def stop(self):
        moving = self.wheels[0] or self.wheels[1] or self.wheels[2]
        hal_unix.Hal.stop(self)
        if moving:
            print("motors stopped at %%d ms" %% clock.ticks_ms())

    def feed(self):
        # lockstep: the stall comes between the end of the turn that acted on the velocity and
        # the next turn's wait: that wait reads the timeout overdue by exactly 1 ms
        if MODE == "lockstep" and self.stalls and (self.wheels[0] or self.wheels[1] or self.wheels[2]):
            self.stalls -= 1
            clock.pinned = _time.ticks_add(self.on_at, app_timeout + 1)
            print("stall: clock to %%d ms" %% clock.pinned)


hal = StallingHal(sys.argv)
cfg, errors = fwconfig.load(hal.config_path(), hal)
app_timeout = cfg.get("timeout_ms")
errors += hal.setup(cfg)
app.Robot(hal, cfg, errors).run()
"""


def stalling(tmp_path, mode, jump_ms=0):
    main = tmp_path / ("stalling_%s.py" % mode)
    main.write_text(_STALLING % {"firmware": str(soak.ROOT / "firmware"), "root": str(soak.ROOT),
                                 "mode": mode, "jump_ms": jump_ms})
    return main


def times(console, what):
    return [int(x) for x in re.findall(r"motors %s at (-?\d+) ms" % what, console)]


def running(fw):
    assert fw.command(wire.ARM) == "ok" and fw.command(wire.START) == "ok", fw.console()


def telemetry_for(fw, seconds):
    """Every telemetry the robot sends within `seconds` (real time), sending it nothing."""
    got = []
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        tel = fw.expect(wire.TELEMETRY, t_end - time.monotonic())
        if tel is not None:
            got.append(tel)
    return got


def test_realtime_a_turn_that_ends_past_the_timeout_stops_the_wheels_and_the_loop_runs_on(tmp_path):
    cfg = dict(GEOM, id=1, mode="offboard", timeout_ms=REALTIME_TIMEOUT_MS, telemetry_hz=100)
    with Firmware(cfg, main=stalling(tmp_path, "realtime", REALTIME_JUMP_MS)) as fw:
        running(fw)
        fw.drain()
        t_sent = time.monotonic()
        fw.send(fw.tx.velocity(fw.rid, 0.05, 0.0, 0.0, 0.0))
        # the robot took it, its clock jumped 1.5 s, it acted on it: then, no packet coming,
        # it must find the timeout overdue and stop, long before 1 s of real time has passed
        out = waiting.wait_until(lambda: "motors stopped" in fw.console(), 3.0,
                                 "the wheels stopped after the stall")
        took = time.monotonic() - t_sent
        out = fw.console()
        print("\nrealtime, clock +%d ms after the velocity: stopped %.0f ms (real) after it was sent"
              % (REALTIME_JUMP_MS, 1000 * took))
        assert "stall: clock +%d ms" % REALTIME_JUMP_MS in out, out
        (on,), (off,) = times(out, "on"), times(out, "stopped")
        assert 0 <= off - on < REALTIME_TIMEOUT_MS, out  # stopped at once, by its own clock too
        assert took < REALTIME_TIMEOUT_MS / 1000.0, took  # not by a real second's wait
        # and its loop runs on without a packet: telemetry at its rate, the wheels stopped
        # (the first may be the stall turn's own, sent before the stop: wheels turning)
        tels = telemetry_for(fw, 0.3)
        k = next((i for i, t in enumerate(tels) if not any(t["wheels"])), len(tels))
        assert k <= 1 and len(tels) - k >= 3, ([t["wheels"] for t in tels], fw.console())
        assert all(not any(t["wheels"]) and t["state"] == wire.STATE_NAMES.index("running") for t in tels[k:])
        # a new setpoint moves it again
        fw.send(fw.tx.velocity(fw.rid, 0.05, 0.0, 0.0, 0.0))
        t_end = time.monotonic() + 2.0
        tel = None
        while time.monotonic() < t_end:
            tel = fw.expect(wire.TELEMETRY, t_end - time.monotonic())
            if tel is not None and any(tel["wheels"]):
                break
        assert tel is not None and any(tel["wheels"]), fw.console()


def test_lockstep_a_wait_found_1_ms_overdue_stops_the_wheels_without_waiting_for_a_packet(tmp_path):
    # the lockstep loop's real-time guard: the robot acted on a velocity at real time T; the
    # clock then reads T + timeout + 1 ms when the next turn computes its wait, 1 ms overdue
    cfg = dict(GEOM, id=3, clock="lockstep", preset="lab", controller="toggle", mode="offboard",
               timeout_ms=LOCKSTEP_TIMEOUT_MS)
    with Firmware(cfg, main=stalling(tmp_path, "lockstep")) as fw:
        running(fw)
        tel = fw.velocity(0.05, 0.0, 0.0, 0.0)
        assert tel is not None and any(tel["wheels"]), fw.console()
        # no packet now: the robot must stop the wheels by itself, not block in recv
        waiting.wait_until(lambda: "motors stopped" in fw.console(), 3.0, "the wheels stopped after the stall")
        out = fw.console()
        assert "stall: clock to" in out, out
        (on,), (off,) = times(out, "on"), times(out, "stopped")
        print("\nlockstep, clock at +%d ms when the next wait was computed: stopped at +%d ms"
              % (LOCKSTEP_TIMEOUT_MS + 1, off - on))
        assert LOCKSTEP_TIMEOUT_MS + 1 <= off - on < LOCKSTEP_TIMEOUT_MS + 100, out
        # the answer to the next datagram shows them stopped; the next velocity moves it again
        from host.fleet.soak import example_measurement
        tel = fw.measurement(example_measurement(t=1.0))
        assert tel is not None and not any(tel["wheels"]), fw.console()
        assert any(fw.velocity(0.05, 0.0, 0.0, 0.0)["wheels"])
