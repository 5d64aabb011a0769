"""The firmware's safety state machine (firmware/app.py Robot._do), command by command in every
state, on the real MicroPython unix port over UDP on 127.0.0.1 (host/fleet/soak.py's
FirmwareProcess, as tests/test_firmware.py): only the running state moves the wheels; arm works
from idle or stopped, start needs an arm (a stopped robot starts again without one) and starts
the controller afresh; stop stops an armed or running robot and leaves idle alone; e-stop stops
it in any state and latches (tuning still allowed, arm and start refused) until clear_estop,
which changes nothing in another state; a robot in the fault state takes e-stop and stop and
refuses everything else, and never leaves it; a setpoint of the other mode is answered but not
obeyed. The expected states are the ones docs/WIRE.md and the README give each command
(docs/MUTATION.md: these kill the mutants tools/mutation.sh --scope firmware-safety found)."""
import os
import pathlib
import socket
import time

from shared_algo import wire
from shared_algo.controller import make_controller
from shared_algo.params import controller_params

import waiting

ROOT = pathlib.Path(__file__).resolve().parents[1]
from host.fleet import soak  # noqa: E402
Firmware = soak.FirmwareProcess
example_measurement = soak.example_measurement

GEOM = {"wheel_radius_m": 0.03, "base_radius_m": 0.1, "max_wheel_speed_rad_s": 10.0,
        "wheel_offset_rad": 0.3}
LOCKSTEP = dict(GEOM, id=3, clock="lockstep", preset="lab", controller="toggle")
IDLE, ARMED, RUNNING, STOPPED, ESTOP, FAULT = (wire.STATE_NAMES.index(n) for n in (
    "idle", "armed", "running", "stopped", "estop", "fault"))


class Robot:
    """One lockstep robot: commands by name, the state and wheels of its answer to a setpoint."""

    def __init__(self, fw):
        self.fw = fw
        self.t = 0.0

    def do(self, op, arg=None):
        return self.fw.command(op, arg)

    def setpoint(self):
        """(state, wheels moving?) of the telemetry answering a measurement (a velocity if the
        robot is offboard)."""
        self.t += 0.02
        if self.fw.cfg.get("mode") == "offboard":
            tel = self.fw.velocity(0.05, 0.02, 0.0, 0.0)
        else:
            tel = self.fw.measurement(example_measurement(t=self.t))
        assert tel is not None, self.fw.console()
        return tel["state"], any(tel["wheels"])


def test_arm_start_stop_in_every_state():
    with Firmware(LOCKSTEP) as fw:
        r = Robot(fw)
        assert r.setpoint() == (IDLE, False)
        assert r.do(wire.STOP) == "ok" and r.setpoint() == (IDLE, False)  # idle stays idle
        assert r.do(wire.CLEAR_ESTOP) == "ok" and r.setpoint() == (IDLE, False)
        assert r.do(wire.START) == "refused" and r.setpoint() == (IDLE, False)  # arm first
        assert r.do(wire.ARM) == "ok" and r.setpoint() == (ARMED, False)  # armed: still
        assert r.do(wire.ARM) == "ok" and r.setpoint() == (ARMED, False)
        assert r.do(wire.STOP) == "ok" and r.setpoint() == (STOPPED, False)
        assert r.do(wire.START) == "ok" and r.setpoint() == (RUNNING, True)  # from stopped
        assert r.do(wire.ARM) == "ok" and r.setpoint() == (RUNNING, True)  # no step back
        assert r.do(wire.CLEAR_ESTOP) == "ok" and r.setpoint() == (RUNNING, True)
        assert r.do(wire.START) == "ok" and r.setpoint() == (RUNNING, True)
        assert r.do(wire.STOP) == "ok" and r.setpoint() == (STOPPED, False)
        assert r.do(wire.ARM) == "ok" and r.setpoint() == (ARMED, False)  # from stopped
        assert r.do(wire.START) == "ok" and r.setpoint() == (RUNNING, True)


def test_estop_from_every_state_latches_and_allows_only_tuning():
    for before in ((), (wire.ARM,), (wire.ARM, wire.START), (wire.ARM, wire.START, wire.STOP)):
        with Firmware(LOCKSTEP) as fw:
            r = Robot(fw)
            for op in before:
                assert r.do(op) == "ok"
            assert r.do(wire.ESTOP) == "ok" and r.setpoint() == (ESTOP, False), before
            assert r.do(wire.ARM) == "refused" and r.do(wire.START) == "refused"
            assert r.do(wire.STOP) == "ok" and r.setpoint() == (ESTOP, False)
            assert r.do(wire.ESTOP) == "ok" and r.setpoint() == (ESTOP, False)
            assert r.do(wire.SET_GAINS, {"k1": 0.2}) == "ok"  # tuning while latched
            assert r.do(wire.SET_GAINS, {"k1": -1.0}) == "invalid"
            assert r.do(wire.CLEAR_ESTOP) == "ok" and r.setpoint() == (IDLE, False)
            assert r.do(wire.START) == "refused"  # cleared to idle: arm again first
            assert r.do(wire.ARM) == "ok" and r.do(wire.START) == "ok"
            assert r.setpoint() == (RUNNING, True)


def test_a_robot_in_the_fault_state_takes_estop_and_stop_and_never_leaves_it():
    with Firmware(dict(LOCKSTEP, timeout_ms=5)) as fw:  # below the 10 ms minimum: a bad config
        assert "timeout_ms: must be an integer in 10..60000, got 5" in fw.wait_console("refusing", 5.0)
        r = Robot(fw)
        assert r.setpoint() == (FAULT, False)
        assert r.do(wire.ESTOP) == "ok" and r.setpoint() == (FAULT, False)  # not estop: fault
        assert r.do(wire.STOP) == "ok" and r.setpoint() == (FAULT, False)
        for op, arg in ((wire.CLEAR_ESTOP, None), (wire.ARM, None), (wire.START, None),
                        (wire.SET_GAINS, {"k1": 0.2}), (wire.SET_CONTROLLER, 0)):
            assert r.do(op, arg) == "refused", op
            assert r.setpoint() == (FAULT, False), op


def test_start_starts_the_controller_afresh():
    # the toggle remembers the last node height (Sec. IV.B): a node that fell flips it. After a
    # stop and a start the first measurement is the controller's first again, not a continuation
    p = controller_params("lab")
    heights = (0.40, 0.39)  # below the desired height, then falling: the toggle flips
    with Firmware(LOCKSTEP) as fw:
        assert fw.command(wire.ARM) == "ok" and fw.command(wire.START) == "ok"
        kept = make_controller("toggle", 3, p)
        for k, z in enumerate(heights):
            tel = fw.measurement(example_measurement(node_z=z, t=0.02 * k))
            kept.step(example_measurement(node_z=z, t=0.02 * k))
            assert tel["toggle"] == kept.delta, (k, tel)
        assert fw.command(wire.STOP) == "ok" and fw.command(wire.START) == "ok"
        m = example_measurement(node_z=0.395, t=0.1)
        fresh = make_controller("toggle", 3, p)
        fresh.step(m)
        kept.step(m)
        assert fresh.delta != kept.delta  # the test tells the two apart
        assert fw.measurement(m)["toggle"] == fresh.delta


def test_a_setpoint_of_the_other_mode_is_answered_and_not_obeyed():
    with Firmware(LOCKSTEP) as fw:  # onboard: velocities are not its setpoints
        assert fw.command(wire.ARM) == "ok" and fw.command(wire.START) == "ok"
        tel = fw.velocity(0.05, 0.0, 0.0, 0.0)
        assert tel is not None and tel["state"] == RUNNING and not any(tel["wheels"])
        assert any(fw.measurement(example_measurement())["wheels"])
        tel = fw.velocity(0.0, 0.0, 0.0, 0.0)  # nor does one stop it: it holds its setpoint
        assert any(tel["wheels"])
    with Firmware(dict(LOCKSTEP, mode="offboard")) as fw:
        assert fw.command(wire.ARM) == "ok" and fw.command(wire.START) == "ok"
        tel = fw.measurement(example_measurement())
        assert tel is not None and tel["state"] == RUNNING and not any(tel["wheels"])
        assert any(fw.velocity(0.05, 0.0, 0.0, 0.0)["wheels"])


# ---- the realtime loop: on time, at its rate, asleep between packets ---------------------------
def cpu_s(pid):
    """CPU time [s] the process has used (Linux /proc: user + system)."""
    with open("/proc/%d/stat" % pid) as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def telemetry_for(fw, seconds, each=None):
    """The telemetry the robot sends within `seconds` (each(k, tel) called on the k-th)."""
    got = []
    t_end = time.monotonic() + seconds
    while True:
        left = t_end - time.monotonic()
        if left <= 0:
            return got
        tel = fw.expect(wire.TELEMETRY, left)
        if tel is None:
            return got
        got.append(tel)
        if each is not None:
            each(len(got), tel)


# A robot waiting for packets sleeps in its socket's poll (50 ms at most, the watchdog fed at
# each wake): a loop that spins instead takes a whole core. Over half a second an idle robot
# uses a few ms; the bound, a quarter of the time, holds for a spinning one that gets even half
# a core of a loaded machine.
CPU_BOUND = 0.25


def test_the_realtime_loop_keeps_its_telemetry_rate_and_sleeps_idle_moving_and_stopped():
    cfg = dict(GEOM, id=1, mode="offboard", telemetry_hz=100, timeout_ms=150)
    with Firmware(cfg) as fw:
        assert fw.command(wire.CLEAR_ESTOP) == "ok"  # a checked command: its telemetry is ours
        for phase in ("idle", "moving", "stopped"):
            if phase == "moving":
                assert fw.command(wire.ARM) == "ok" and fw.command(wire.START) == "ok"
                fw.send(fw.tx.velocity(fw.rid, 0.05, 0.0, 0.0, 0.0))
                assert any(fw.expect(wire.TELEMETRY)["wheels"]) or any(fw.expect(wire.TELEMETRY)["wheels"])

                def keep_going(k, tel):  # a velocity every 5 telemetry periods (50 ms < 150 ms)
                    if k % 5 == 0:
                        fw.send(fw.tx.velocity(fw.rid, 0.05, 0.0, 0.0, 0.0))
                each = keep_going
            else:
                each = None
            fw.drain()
            c0 = cpu_s(fw.proc.pid)
            got = telemetry_for(fw, 0.5, each)
            used = cpu_s(fw.proc.pid) - c0
            # 100 Hz for 0.5 s: 50 (a late loop skips, it never bursts)
            assert 35 <= len(got) <= 52, (phase, len(got))
            assert used < CPU_BOUND * 0.5, (phase, used)
            if phase == "moving":
                assert all(any(t["wheels"]) for t in got), phase
                # the timeout: 150 ms after the last velocity the wheels stop
                tel = fw.expect(wire.TELEMETRY, 1.0)
                while tel is not None and any(tel["wheels"]):
                    tel = fw.expect(wire.TELEMETRY, 1.0)
                assert tel is not None and tel["state"] == RUNNING
            else:
                assert not any(any(t["wheels"]) for t in got), phase


def test_the_lockstep_loop_sleeps_idle_and_moving():
    with Firmware(dict(LOCKSTEP, mode="offboard", timeout_ms=50)) as fw:
        r = Robot(fw)
        assert r.setpoint() == (IDLE, False)
        c0 = cpu_s(fw.proc.pid)
        assert fw.expect(wire.TELEMETRY, 0.5) is None  # half a second of nothing, 10 timeouts long
        assert cpu_s(fw.proc.pid) - c0 < CPU_BOUND * 0.5
    with Firmware(dict(LOCKSTEP, mode="offboard", timeout_ms=5000)) as fw:
        r = Robot(fw)
        assert r.do(wire.ARM) == "ok" and r.do(wire.START) == "ok"
        assert r.setpoint() == (RUNNING, True)  # moving, its timeout 5 s away
        c0 = cpu_s(fw.proc.pid)
        assert fw.expect(wire.TELEMETRY, 0.5) is None
        assert cpu_s(fw.proc.pid) - c0 < CPU_BOUND * 0.5
        assert r.setpoint() == (RUNNING, True)


def test_a_setpoint_sent_before_start_does_not_move_the_robot_after_it():
    # "move only on a setpoint that comes after start": a measurement or velocity taken while
    # armed is not acted on when start comes, in either mode
    for mode in ("onboard", "offboard"):
        cfg = dict(GEOM, id=3, mode=mode, telemetry_hz=100, preset="lab", controller="toggle")
        with Firmware(cfg) as fw:
            assert fw.command(wire.ARM) == "ok"
            if mode == "onboard":
                go = lambda: fw.send(fw.tx.measurement(fw.rid, example_measurement()))  # noqa: E731
            else:
                go = lambda: fw.send(fw.tx.velocity(fw.rid, 0.05, 0.0, 0.0, 0.0))  # noqa: E731
            go()
            assert fw.command(wire.START) == "ok"
            got = telemetry_for(fw, 0.4)
            assert len(got) > 20 and not any(any(t["wheels"]) for t in got), mode
            go()  # a setpoint after start moves it
            assert any(any(t["wheels"]) for t in telemetry_for(fw, 0.2)), mode


# ---- what a robot answers, and to whom -----------------------------------------------------------
def test_datagrams_of_0_1_and_2_bytes_do_not_crash_the_robot():
    with Firmware(LOCKSTEP) as fw:
        for junk in (b"", b"R", b"RP", b"RP\x02"):
            fw.send(junk)
        assert fw.command(wire.PING) == "ok" and fw.proc.poll() is None
        tel = fw.measurement(example_measurement())
        assert tel is not None and tel["rejected"] == 4, tel
        assert "refusing wire" not in fw.console()  # short, not of another version


def test_robot_packets_get_no_answer_in_lockstep():
    # telemetry and acks go robot -> host: a lockstep robot answers every setpoint with
    # telemetry, but neither of these is one, signed and bound to its boot as they are
    with Firmware(LOCKSTEP) as fw:
        assert fw.hello() is not None  # the ping's ack and telemetry taken: nothing waits
        nonce = fw.tx.bound(fw.rid)
        tx = wire.Sender(soak.KEY, wire.HOST_CLI)
        fw.send(tx.telemetry(fw.rid, 0, 0, (0.0, 0.0, 0.0), 0, 0, 0, 0, 0, (0, 3, 0), 1, 1, 0, to=nonce))
        fw.send(tx.ack(fw.rid, 1, 0, to=nonce))
        assert fw.expect(wire.TELEMETRY, 0.3) is None
        assert fw.command(wire.PING) == "ok" and fw.proc.poll() is None


def test_telemetry_goes_to_the_last_checked_sender_not_to_a_ping_or_an_unchecked_stop():
    cfg = dict(GEOM, id=2, mode="offboard", telemetry_hz=50)
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.1", 0))
    tx = wire.Sender(soak.KEY, wire.HOST_CLI)
    rx = wire.Receiver(soak.KEY, wire.HOST_CLI, tx.nonce)

    def from_other(op, n):
        other.sendto(bytes(tx.command(2, n, op)), fw.addr)

    def heard_by_other(seconds):
        """[(kind, x)] the other host receives within `seconds`."""
        out = []
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            other.settimeout(max(0.001, t_end - time.monotonic()))
            try:
                k, x = rx.decode(other.recv(512))
            except socket.timeout:
                break
            if k == wire.TELEMETRY:
                tx.bind(2, rx.from_nonce, x["seen"])
            out.append((k, x))
        return out

    try:
        with Firmware(cfg) as fw:
            assert fw.command(wire.CLEAR_ESTOP) == "ok"  # checked: telemetry comes to us
            from_other(wire.STOP, 1)  # unchecked (it knows no nonce): obeyed, acked, no more
            assert [k for k, _ in heard_by_other(0.3)] == [wire.ACK]
            from_other(wire.PING, 2)  # unchecked too: answered with its telemetry, no more
            got = heard_by_other(0.3)
            assert [k for k, _ in got] == [wire.ACK, wire.TELEMETRY], got
            assert tx.bound(2) is not None  # it has learnt the boot's nonce from that answer
            fw.drain()
            assert len(telemetry_for(fw, 0.2)) >= 5  # ours goes on
            from_other(wire.PING, 3)  # checked now (bound to the boot): still only the answer
            assert [k for k, _ in heard_by_other(0.3)] == [wire.ACK, wire.TELEMETRY]
            fw.drain()
            assert len(telemetry_for(fw, 0.2)) >= 5
            from_other(wire.CLEAR_ESTOP, 4)  # a checked command: the other host is the peer now
            got = heard_by_other(0.3)
            assert got[0][0] == wire.ACK and len([k for k, _ in got if k == wire.TELEMETRY]) >= 5, got
            fw.drain()
            assert telemetry_for(fw, 0.2) == []
    finally:
        other.close()


def test_a_boots_packets_are_numbered_from_1():
    with Firmware(LOCKSTEP) as fw:
        assert fw.hello() is not None  # the ping's ack (1), then its telemetry (2)
        assert fw.rx.seq == 2


def test_a_robot_without_a_valid_id_sits_still_and_keeps_reading():
    with Firmware({"clock": "lockstep"}) as fw:
        assert "cannot answer: no valid id/key" in fw.wait_console("refusing to move", 5.0)
        for junk in (bytes(40), fw.tx.command(0, 1, wire.PING)):
            fw.send(junk)
            waiting.wait_read(fw.port)  # taken, and the next is taken too: it did not crash
        assert fw.proc.poll() is None


# Wheel offsets where two wheels' angles have exactly the same cosine in floating point (found
# by a search over offsets, the same in MicroPython as in CPython): with the base radius that
# cosine's size, the command (vx, vy, wz) = (0, -+1, 1) is a turn about the point where those two
# wheels roll freely, and their speeds come out exactly 0.0 while the third turns.
ONE_WHEEL = ((270.1769682087222, 0), (89.01179185171081, 1), (181.1651763570114, 2))


def test_a_command_that_turns_one_wheel_alone_still_times_out():
    import math
    for offset, k in ONE_WHEEL:
        i, j = [n for n in range(3) if n != k]
        c = math.cos(offset + i * 2.0 * math.pi / 3.0)
        assert c == math.cos(offset + j * 2.0 * math.pi / 3.0)
        by = 1.0 if c < 0 else -1.0
        radius = abs(c)
        num = math.cos(offset + k * 2.0 * math.pi / 3.0) * by + radius
        cfg = dict(LOCKSTEP, mode="offboard", timeout_ms=50, wheel_offset_rad=offset,
                   base_radius_m=radius, wheel_radius_m=abs(num), max_wheel_speed_rad_s=10.0)
        with Firmware(cfg) as fw:
            assert fw.command(wire.ARM) == "ok" and fw.command(wire.START) == "ok"
            for sign in (1.0, -1.0):
                t0 = time.monotonic()
                w = fw.velocity(0.0, sign * by, sign, 0.0)["wheels"]
                want = [0.0, 0.0, 0.0]
                want[k] = sign * math.copysign(1.0, num)
                assert list(w) == want, (offset, sign, w)  # one wheel turning, two exactly still
                # answered, not obeyed (offboard): each measurement shows the wheels, until the
                # timeout stops them 50 ms after the velocity (a poll, every 5 ms, for 1 s)
                n = 0
                while any(fw.measurement(example_measurement(t=0.01 * n))["wheels"]):
                    n += 1
                    assert time.monotonic() - t0 < 1.0, "still turning 1 s after its last velocity"
                    time.sleep(0.005)
                assert time.monotonic() - t0 >= 0.049


def test_a_flood_of_junk_neither_holds_off_the_timeout_nor_stops_the_telemetry():
    # the loop takes at most 16 datagrams per turn, then acts, checks the timeout and reports:
    # a sender flooding the robot cannot keep it in its socket
    import threading
    cfg = dict(GEOM, id=1, mode="offboard", telemetry_hz=100, timeout_ms=150)
    with Firmware(cfg) as fw:
        assert fw.command(wire.ARM) == "ok" and fw.command(wire.START) == "ok"
        stop = threading.Event()
        flood = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        junk = bytes(40)

        def run():
            while not stop.is_set():
                for _ in range(200):
                    try:
                        flood.sendto(junk, fw.addr)
                    except OSError:  # the robot's socket buffer is full: it is flooded
                        pass
        sender = threading.Thread(target=run, daemon=True)
        try:
            fw.drain()
            t0 = time.monotonic()
            fw.send(fw.tx.velocity(fw.rid, 0.05, 0.0, 0.0, 0.0))  # before the flood: it gets in
            tel = fw.expect(wire.TELEMETRY)
            while tel is not None and not any(tel["wheels"]):
                tel = fw.expect(wire.TELEMETRY)
            assert tel is not None, fw.console()
            sender.start()
            moved = stopped = None
            tels = 0
            while time.monotonic() - t0 < 2.0 and stopped is None:
                tel = fw.expect(wire.TELEMETRY, 0.5)
                if tel is None:
                    break
                tels += 1
                if any(tel["wheels"]):
                    moved = time.monotonic() - t0
                elif moved is not None:
                    stopped = time.monotonic() - t0
        finally:
            stop.set()
            sender.join(5.0)
            flood.close()
        assert moved is not None and stopped is not None, (moved, stopped, tels, fw.console()[-500:])
        assert 0.149 <= stopped < 0.15 + 0.25, stopped
        assert tels >= 10, tels  # it kept reporting while flooded
