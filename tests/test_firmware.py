"""The robot firmware (firmware/) on the real MicroPython unix port, driven over real UDP on
127.0.0.1 by CPython. Expected wheel speeds are computed here with the same shared_algo code.
Every wait is bounded; every robot process is killed by its pid when its test ends."""
import math
import os
import pathlib
import signal
import socket
import subprocess
import tempfile
import time

import pytest

from shared_algo import wire
from shared_algo.controller import CONTROLLER_IDS, make_controller
from shared_algo.omni import Omni
from shared_algo.params import controller_params

ROOT = pathlib.Path(__file__).resolve().parents[1]
ROBOT_HEAP = "110K"  # host.fleet.firmware.ROBOT_HEAP (test_the_stand_ins_have_the_robots_heap)
from host.fleet import soak  # noqa: E402
Firmware = soak.FirmwareProcess
example_measurement = soak.example_measurement

GEOM = {"wheel_radius_m": 0.03, "base_radius_m": 0.1, "max_wheel_speed_rad_s": 10.0,
        "wheel_offset_rad": 0.3}
LOCKSTEP = dict(GEOM, id=3, clock="lockstep", preset="lab", controller="toggle")


def omni():
    return Omni(GEOM["wheel_radius_m"], GEOM["base_radius_m"], GEOM["max_wheel_speed_rad_s"],
                GEOM["wheel_offset_rad"])


def f32(x):
    import struct
    return struct.unpack("<f", struct.pack("<f", x))[0]


def close(wheels, expected):
    return all(math.isclose(a, f32(b), rel_tol=1e-5, abs_tol=1e-6)
               for a, b in zip(wheels, expected))


def running(fw):
    assert fw.command(wire.ARM) == "ok"
    assert fw.command(wire.START) == "ok"


def decoded(pkt):
    """What the robot sees of a packet we sent (f32 fields), decoded under CPython."""
    k, x = wire.Receiver(soak.KEY, None).decode(bytes(pkt))
    assert k is not None, x
    return x


def wait_telemetry(fw, pred, timeout_s=2.0):
    """Real-time mode: the first telemetry satisfying pred within timeout_s (else None)."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        tel = fw.expect(wire.TELEMETRY, t_end - time.monotonic())
        if tel is not None and pred(tel):
            return tel
    return None


def test_answers_ping():
    with Firmware(LOCKSTEP) as fw:
        assert fw.command(wire.PING) == "ok"
        assert "pack-3: idle; onboard toggle/lab" in fw.console()


def test_a_host_takes_a_restarted_robots_new_boot_and_refuses_its_earlier_one():
    # each boot draws a nonce and numbers its packets from 1: a host that keeps its receiver
    # across the restart takes the new boot's packets (its nonce opens a new stream), after
    # learning the new nonce from a ping answer, and refuses the earlier boot's, captured
    cfg = dict(LOCKSTEP, port=soak.free_port())
    with Firmware(cfg) as fw:
        for k in range(50):
            assert fw.measurement(example_measurement(t=0.02 * k)) is not None
        fw.send(fw.tx.measurement(fw.rid, example_measurement(t=1.0)))
        captured = fw.sock.recv(512)  # its telemetry, as a sniffer on the network has it
        kept, first = (fw.tx, fw.rx), bytes(fw.tx.bound(fw.rid))
    with Firmware(cfg) as fw:
        fw.tx, fw.rx = kept
        fw.send(fw.tx.measurement(fw.rid, example_measurement()))  # bound to the earlier boot
        assert fw.expect(wire.TELEMETRY, 0.3) is None
        assert fw.hello() is not None  # a ping needs no nonce; its answer has the new one
        assert fw.tx.bound(fw.rid) != first and fw.rx.seq < 10  # numbered from 1 again
        tel = fw.measurement(example_measurement())
        assert tel is not None and tel["rejected"] == 1 and tel["rx"] == 2, tel
        assert fw.rx.decode(captured) == (None, "nonce")  # the earlier boot, refused
        assert fw.rx.counts()["restarts"] == 1


def test_robot_packets_sent_to_a_robot_are_not_answered():
    # telemetry and acks go robot -> host: signed or not, a robot does not take the sender of
    # one for its host (its telemetry would follow it)
    with Firmware(dict(LOCKSTEP, clock="realtime", telemetry_hz=50)) as fw:
        assert fw.command(wire.CLEAR_ESTOP) == "ok"  # a checked command: we are its peer
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            other.bind(("127.0.0.1", 0))
            other.settimeout(0.3)
            nonce = fw.tx.bound(fw.rid)
            for who in (4, wire.HOST_CLI):  # as a robot (refused: 'sender'), as a host tool
                tx = wire.Sender(soak.KEY, who)
                other.sendto(bytes(tx.telemetry(fw.rid, 0, 0, (0.0, 0.0, 0.0), 0, 0, 0, 0, 0,
                                                (0, 2, 0), 1, 1, 0, to=nonce)), fw.addr)
                other.sendto(bytes(tx.ack(fw.rid, 1, 0, to=nonce)), fw.addr)
            with pytest.raises(socket.timeout):
                other.recv(512)  # nothing comes to the sender of those
        finally:
            other.close()
        tel = fw.expect(wire.TELEMETRY, 1.0)
        assert tel is not None and tel["rejected"] == 2, tel  # it still reports to us


def test_onboard_measurement_gives_the_shared_algo_wheel_speeds():
    p = controller_params("lab")
    ctrl = make_controller("toggle", 3, p)
    om = omni()
    out = [0.0, 0.0, 0.0]
    with Firmware(LOCKSTEP) as fw:
        running(fw)
        # below the desired height, then a rising and a falling node (the toggle must follow)
        for i, z in enumerate((0.40, 0.41, 0.405, 0.40, 0.39)):
            m = example_measurement(node_z=z, t=0.02 * i)
            m.heading = 0.3 + 0.5 * i
            pkt = fw.tx.measurement(fw.rid, m)
            seen = decoded(pkt)
            fw.send(pkt)
            tel = fw.expect(wire.TELEMETRY)
            assert tel is not None, fw.console()
            vx, vy = ctrl.step(seen)
            om.drive(vx, vy, 0.0, seen.heading, out)
            assert any(abs(w) > 0.1 for w in tel["wheels"]), tel
            assert close(tel["wheels"], out), (i, tel["wheels"], out)
            assert tel["toggle"] == ctrl.delta
            assert tel["state"] == wire.STATE_NAMES.index("running") and tel["mode"] == 0


def test_config_params_set_the_robots_controller():
    p = controller_params("lab", k1=0.3, v_max=0.05)
    ctrl = make_controller("toggle", 3, p)
    out = [0.0, 0.0, 0.0]
    with Firmware(dict(LOCKSTEP, params={"k1": 0.3, "v_max": 0.05})) as fw:
        assert "onboard toggle/lab k1=0.3 v_max=0.05;" in fw.wait_console("clock", 5.0)
        running(fw)
        for i, z in enumerate((0.40, 0.41, 0.39)):
            pkt = fw.tx.measurement(fw.rid, example_measurement(node_z=z, t=0.02 * i))
            seen = decoded(pkt)
            fw.send(pkt)
            tel = fw.expect(wire.TELEMETRY)
            vx, vy = ctrl.step(seen)
            omni().drive(vx, vy, 0.0, seen.heading, out)
            assert close(tel["wheels"], out), (i, tel["wheels"], out)
            assert math.hypot(vx, vy) <= 0.05 + 1e-9


# Wheel speeds worked out by hand (shared_algo/omni.py's geometry: r = 0.03 m, R = 0.1 m here;
# wheel k at a_k = offset + k * 120 deg in the body frame; w_k = (-sin a_k vx + cos a_k vy +
# R wz) / r for the body-frame twist), not by the Omni the robot runs.
S3 = 0.8660254037844386  # sin(120 deg)


def test_offboard_velocity_gives_the_wheel_speeds_worked_out_by_hand():
    cases = [  # (vx, vy [m/s, world], wz [rad/s], heading [rad]) -> wheels [rad/s], offset 0
        ((0.06, 0.0, 0.0, 0.0), (0.0, -2.0 * S3, 2.0 * S3)),  # straight ahead: wheel 0 still
        ((0.0, 0.0, 1.5, 0.0), (5.0, 5.0, 5.0)),  # on the spot: R wz / r each
        ((0.03, 0.0, 0.0, math.pi / 2), (-1.0, 0.5, 0.5)),  # world +x is its right (body -y)
        ((0.06, 0.0, 0.0, math.pi), (0.0, 2.0 * S3, -2.0 * S3)),  # ... its back
        ((0.6, 0.0, 0.0, 0.0), (0.0, -10.0, 10.0)),  # 17.3 rad/s asked: all scaled to the 10 limit
    ]
    with Firmware(dict(LOCKSTEP, mode="offboard", wheel_offset_rad=0.0)) as fw:
        running(fw)
        for v, want in cases:
            tel = fw.velocity(*v)
            assert tel is not None and tel["mode"] == 1
            assert close(tel["wheels"], want), (v, tel["wheels"], want)
        # offboard does not obey measurements; lockstep still answers them (mode in telemetry)
        tel2 = fw.measurement(example_measurement())
        assert tel2["mode"] == 1 and tel2["wheels"] == tel["wheels"]
    with Firmware(dict(LOCKSTEP, mode="offboard")) as fw:  # wheel 0 at 0.3 rad
        running(fw)
        # along wheel 0's axle: it slides, still; w_k = v sin(a_0 - a_k) / r for the others
        tel = fw.velocity(0.06 * math.cos(0.3), 0.06 * math.sin(0.3), 0.0, 0.0)
        assert close(tel["wheels"], (0.0, -2.0 * S3, 2.0 * S3)), tel["wheels"]


def test_onboard_toggle_gives_the_wheel_speeds_worked_out_by_hand():
    """Robot 3 (the lab preset: k1 0.08 m/s, desired height 0.44 m +- 0.02, v_max 0.1), at its
    goal, nothing near, on its own side of the Fig. 10 line (0.2 m in), its node's floor
    projection 0.2 m ahead (+x): Eq. 6 is k1 * delta * v_b_hat alone."""
    k1 = 0.08
    w_ahead = (0.0, -k1 / 0.03 * S3, k1 / 0.03 * S3)  # (k1, 0) in the body frame, offset 0
    w_back = tuple(-w for w in w_ahead)
    steps = [  # node height, heading -> toggle, wheels
        (0.40, 0.0, 1, w_ahead),   # below: towards the projection (lifts, Sec. IV.B)
        (0.39, 0.0, -1, w_back),   # it fell instead: the toggle flips, away
        (0.395, 0.0, -1, w_back),  # it rises now: keep going
        (0.40, math.pi / 2, -1, (k1 / 0.03, -0.5 * k1 / 0.03, -0.5 * k1 / 0.03)),  # world -x: body +y
    ]
    with Firmware(dict(LOCKSTEP, wheel_offset_rad=0.0)) as fw:
        running(fw)
        for i, (z, heading, toggle, want) in enumerate(steps):
            m = example_measurement(node_z=z, t=0.02 * i, n_obs=0)
            m.heading = heading
            m.node_dx, m.node_dy = 0.2, 0.0
            m.centre_dx, m.centre_dy = 0.2, -0.3
            m.goal_dx = m.goal_dy = 0.0
            tel = fw.measurement(m)
            assert tel is not None, fw.console()
            assert tel["toggle"] == toggle and close(tel["wheels"], want), (i, tel, want)


# How late after its timeout a robot's telemetry may show the wheels stopped: one telemetry
# period (10 ms at 100 Hz), and the scheduling of the robot's process on a loaded 2-core machine
# (measured: docs/TIMING.md). The robot's clock counts whole milliseconds, so "250 ms since the
# last setpoint" can be 249.x ms of real time: the lower bound is 1 ms short.
TIMEOUT_MARGIN_S = 0.1
# firmware/fwconfig.py's default, and app.py's own when a Robot is given a config without one
DEFAULT_TIMEOUT_S = 0.25

# a Robot made from a config that has no timeout_ms at all: app.py's fallback, not fwconfig's
_NO_TIMEOUT_IN_CONFIG = """import sys
sys.path.insert(0, %(firmware)r)
sys.path.append(%(root)r)
import app, fwconfig, hal_unix
hal = hal_unix.Hal(sys.argv)
cfg, errors = fwconfig.load(hal.config_path(), hal)
del cfg["timeout_ms"]
errors += hal.setup(cfg)
app.Robot(hal, cfg, errors).run()
"""


def halt_after_last_setpoint(fw, give_up_s=3.0):
    """Send a running offboard robot one velocity, then nothing: (seconds from just before it was
    sent to the arrival of the last telemetry still showing the wheels turning, ... to the first
    showing them stopped (None: still turning after give_up_s), that telemetry). Arrival times
    are the kernel's (waiting.recv_stamped): the test process's own scheduling does not count."""
    import waiting
    fw.drain()
    waiting.stamp_arrivals(fw.sock)
    pkt = bytes(fw.tx.velocity(fw.rid, 0.05, 0.0, 0.0, 0.0))
    t_sent = time.time()
    fw.send(pkt)
    last_moving = None
    while time.time() - t_sent < give_up_s:
        got = waiting.recv_stamped(fw.sock, t_sent + give_up_s - time.time())
        if got is None:
            break
        k, tel = fw.rx.decode(got[0])
        if k != wire.TELEMETRY:
            continue
        if any(tel["wheels"]):
            last_moving = got[1] - t_sent
        elif last_moving is not None:
            return last_moving, got[1] - t_sent, tel
    return last_moving, None, None


@pytest.mark.parametrize("where", ["fwconfig", "app"])
def test_the_default_timeout_stops_the_motors_250_ms_after_the_last_setpoint(where, tmp_path):
    """No timeout_ms in the config (fwconfig.py's default), or a Robot given a config without
    the field (app.py's fallback): the wheels turn until 250 ms after the last valid setpoint
    and are stopped within TIMEOUT_MARGIN_S of it."""
    main = None
    if where == "app":
        main = tmp_path / "robot_without_timeout.py"
        main.write_text(_NO_TIMEOUT_IN_CONFIG % {"firmware": str(ROOT / "firmware"), "root": str(ROOT)})
    cfg = dict(GEOM, id=1, mode="offboard", telemetry_hz=100)
    assert "timeout_ms" not in cfg
    with Firmware(cfg, main=main) as fw:
        running(fw)
        moving, halted, tel = halt_after_last_setpoint(fw)
        print("\n%s: last setpoint -> last telemetry turning %s ms, first stopped %s ms" % (
            where, moving and round(1000 * moving, 1), halted and round(1000 * halted, 1)))
        assert moving is not None, fw.console()
        assert halted is not None, "wheels still turning 3 s after the last setpoint: %s" % fw.console()
        assert DEFAULT_TIMEOUT_S - 0.001 <= halted < DEFAULT_TIMEOUT_S + TIMEOUT_MARGIN_S, (moving, halted)
        assert tel["state"] == wire.STATE_NAMES.index("running")  # a new setpoint moves it


def test_no_packet_for_longer_than_timeout_stops_the_wheels():
    cfg = dict(GEOM, id=1, mode="offboard", timeout_ms=150, telemetry_hz=100)
    with Firmware(cfg) as fw:
        running(fw)
        moving, halted, tel = halt_after_last_setpoint(fw)
        assert moving is not None and halted is not None, fw.console()
        assert 0.149 <= halted < 0.15 + TIMEOUT_MARGIN_S, (moving, halted)
        assert tel["state"] == wire.STATE_NAMES.index("running")  # a new setpoint moves it
        fw.sock.settimeout(1.0)
        fw.send(fw.tx.velocity(fw.rid, 0.05, 0.0, 0.0, 0.0))
        assert wait_telemetry(fw, lambda t: any(t["wheels"])) is not None


@pytest.mark.parametrize("noise", ["junk", "pings", "measurements"])
def test_in_lockstep_datagrams_that_are_no_setpoint_do_not_hold_off_the_timeout(noise):
    # an offboard robot obeys only velocities: junk, pings and measurements are heard, but
    # after timeout_ms without a velocity its wheels stop all the same
    cfg = dict(LOCKSTEP, mode="offboard", timeout_ms=150)
    with Firmware(cfg) as fw:
        running(fw)
        assert any(fw.velocity(0.05, 0.0, 0.0, 0.0)["wheels"])
        t_end = time.monotonic() + 0.5
        for k in range(40):  # every 20 ms for 0.5 s: never 150 ms of silence
            if time.monotonic() > t_end:
                break
            if noise == "junk":
                fw.send(bytes(40))
            elif noise == "pings":
                fw.send(fw.tx.command(fw.rid, 1000 + k, wire.PING))
            else:
                fw.send(fw.tx.measurement(fw.rid, example_measurement(t=0.02 * k)))
            time.sleep(0.02)
        fw.drain()
        tel = fw.measurement(example_measurement(t=1.0))  # answered, not obeyed: shows the wheels
        assert not any(tel["wheels"]), fw.console()
        assert any(fw.velocity(0.05, 0.0, 0.0, 0.0)["wheels"])  # the next setpoint moves it


def test_estop_latches_until_clear_estop():
    with Firmware(LOCKSTEP) as fw:
        running(fw)
        assert any(fw.measurement(example_measurement(t=0.0))["wheels"])
        assert fw.command(wire.ESTOP) == "ok"
        for i in range(3):
            tel = fw.measurement(example_measurement(t=0.02 * (i + 1)))
            assert tel["state"] == wire.STATE_NAMES.index("estop") and not any(tel["wheels"])
        assert fw.command(wire.START) == "refused"
        assert fw.command(wire.ARM) == "refused"
        assert fw.command(wire.STOP) == "ok"
        assert not any(fw.measurement(example_measurement(t=0.1))["wheels"])
        assert fw.command(wire.CLEAR_ESTOP) == "ok"
        tel = fw.measurement(example_measurement(t=0.12))
        assert tel["state"] == wire.STATE_NAMES.index("idle") and not any(tel["wheels"])
        running(fw)
        assert any(fw.measurement(example_measurement(t=0.14))["wheels"])
        assert "estop (latched until clear_estop)" in fw.console()


def test_forged_and_replayed_packets_are_rejected_counted_and_do_not_move_it():
    cfg = dict(GEOM, id=4, mode="offboard", timeout_ms=5000, telemetry_hz=50)
    forger = wire.Sender(bytes(range(2, 34)), wire.HOST)
    with Firmware(cfg) as fw:
        running(fw)
        go = bytes(fw.tx.velocity(fw.rid, 0.08, 0.0, 0.0, 0.0))
        fw.send(go)
        assert wait_telemetry(fw, lambda t: any(t["wheels"])) is not None
        fw.send(fw.tx.velocity(fw.rid, 0.0, 0.0, 0.0, 0.0))
        tel = wait_telemetry(fw, lambda t: not any(t["wheels"]))
        base = tel["rejected"]
        fw.send(forger.velocity(fw.rid, 0.08, 0.0, 0.0, 0.0))  # wrong key
        fw.send(go)  # replayed
        fw.send(forger.command(fw.rid, 99, wire.ESTOP))  # a forged command is not obeyed either
        tel = wait_telemetry(fw, lambda t: t["rejected"] >= base + 3)
        assert tel is not None, fw.console()
        assert tel["rejected"] == base + 3
        assert not any(tel["wheels"]) and tel["state"] == wire.STATE_NAMES.index("running")
        for _ in range(5):  # and it stays still
            tel = fw.expect(wire.TELEMETRY)
            assert not any(tel["wheels"]), tel


def test_forged_packets_get_no_answer_in_lockstep():
    forger = wire.Sender(bytes(range(2, 34)), wire.HOST)
    with Firmware(LOCKSTEP) as fw:
        running(fw)
        fw.send(forger.measurement(fw.rid, example_measurement()))
        assert fw.expect(wire.TELEMETRY, 0.3) is None
        tel = fw.measurement(example_measurement())
        assert tel["rejected"] == 1 and tel["rx"] == 4  # the ping that learnt its nonce, arm, start, this


@pytest.mark.parametrize("field,value,message", [
    ("wheel_radius_m", "x", "wheel_radius_m: must be a number > 0, got 'x'"),
    ("timeout_ms", -5, "timeout_ms: must be an integer in 10..60000, got -5"),
    ("mode", "fast", "mode: must be one of onboard, offboard, got 'fast'"),
    ("preset", "moon", "preset: must be one of lab, paper-sim, got 'moon'"),
    ("telemetry_hz", 0, "telemetry_hz: must be a number in (0, 100], got 0"),
    ("wheel_radius", 0.03, "wheel_radius: unknown field"),
    ("params", [1], "params: must be an object of numbers"),
    ("params", {"k1": "x"}, "params: k1: must be a number, got 'x'"),
    ("params", {"trim_tau": 0.1}, "params: toggle: unknown controller parameter 'trim_tau' (known: "),
    ("params", {"k1": -0.3}, "params: toggle: k1: must be >= 0, got -0.3"),  # set_gains refuses it too
    ("params", {"v_max": 0}, "params: toggle: v_max: must be > 0, got 0"),
])
def test_bad_config_refuses_to_move_and_names_the_field(field, value, message):
    cfg = dict(LOCKSTEP)
    cfg[field] = value
    with Firmware(cfg) as fw:
        out = fw.wait_console("refusing to move", 5.0)
        assert fw.config_path + ": " + message in out, out
        assert fw.command(wire.PING) == "ok"  # still answers
        assert fw.command(wire.ARM) == "refused"
        assert fw.command(wire.START) == "refused"
        tel = fw.measurement(example_measurement())
        assert tel["state"] == wire.STATE_NAMES.index("fault") and not any(tel["wheels"])


def test_a_gain_too_large_for_a_float_is_refused():
    import json
    port = soak.free_port()
    raw = json.dumps(dict(LOCKSTEP, port=port, params={"k1": "BIG"})).replace('"BIG"', "1e400")
    with Firmware(dict(LOCKSTEP, port=port), raw_config=raw) as fw:  # MicroPython: 1e400 is inf
        out = fw.wait_console("refusing to move", 5.0)
        assert fw.config_path + ": params: toggle: k1: must be a finite number, got inf" in out, out
        assert fw.command(wire.START) == "refused"


def test_bad_json_and_missing_id_are_reported():
    with Firmware({"port": soak.free_port()}, raw_config='{"id": 2, port: 9}') as fw:
        out = fw.wait_console("refusing to move", 5.0)
        assert fw.config_path + ": not valid JSON" in out
    with Firmware({"clock": "lockstep"}) as fw:
        out = fw.wait_console("refusing to move", 5.0)
        assert fw.config_path + ": id: missing (required)" in out
        assert "cannot answer: no valid id/key" in out


def test_bad_key_file_is_reported():
    with Firmware(dict(LOCKSTEP, key_file="nothere.hex")) as fw:
        out = fw.wait_console("refusing to move", 5.0)
        assert ": key_file: cannot read " in out and "nothere.hex" in out


def test_keyboard_interrupt_stops_the_motors():
    with Firmware(LOCKSTEP) as fw:
        running(fw)
        assert any(fw.measurement(example_measurement())["wheels"])
        os.kill(fw.proc.pid, signal.SIGINT)
        assert fw.proc.wait(timeout=5) == 0
        assert "pack: KeyboardInterrupt: motors stopped" in fw.console()


def test_commands_gains_controller_goal_stop():
    with Firmware(LOCKSTEP) as fw:
        assert fw.command(wire.START) == "refused"  # arm first
        running(fw)
        assert fw.command(wire.SET_GAINS, {"k1": 0.2, "v_max": 0.03}) == "ok"
        assert fw.command(wire.SET_GAINS, {"v_max": -1.0}) == "invalid"
        p = controller_params("lab", k1=0.2, v_max=0.03)
        ctrl = make_controller("toggle", 3, p)
        out = [0.0, 0.0, 0.0]
        pkt = fw.tx.measurement(fw.rid, example_measurement())
        seen = decoded(pkt)
        fw.send(pkt)
        tel = fw.expect(wire.TELEMETRY)
        vx, vy = ctrl.step(seen)
        omni().drive(vx, vy, 0.0, seen.heading, out)
        assert close(tel["wheels"], out), (tel["wheels"], out)
        assert tel["toggle"] == ctrl.delta != 0
        assert fw.command(wire.SET_CONTROLLER, 0) == "refused"  # not while running
        assert fw.command(wire.SET_GOAL, (1.0, 2.0)) == "refused"
        assert fw.command(wire.STOP) == "ok"
        tel = fw.measurement(example_measurement(t=0.02))
        assert tel["state"] == wire.STATE_NAMES.index("stopped") and not any(tel["wheels"])
        assert tel["toggle"] == 0  # no controller decision while it does not run
        assert fw.command(wire.SET_CONTROLLER, 200) == "invalid"
        assert fw.command(wire.SET_CONTROLLER, 0) == "ok"
        assert fw.command(wire.START) == "ok"
        assert any(fw.measurement(example_measurement(t=0.04))["wheels"])


def test_a_controller_that_does_not_fit_the_heap_is_an_error_not_a_crash():
    # 90 KB runs the toggle compiled from source (85 KB), not trim (101 KB: docs/HEAP.md)
    with Firmware(LOCKSTEP, heap="90K") as fw:
        trim = CONTROLLER_IDS.index("trim")
        assert fw.command(wire.SET_CONTROLLER, trim) == "error"
        assert "set_controller trim: out of heap loading it (deploy with --mpy)" in fw.console()
        running(fw)  # still the toggle, still moving
        tel = fw.measurement(example_measurement())
        assert any(tel["wheels"]) and tel["state"] == wire.STATE_NAMES.index("running")


def test_telemetry_rate_and_newest_setpoint_wins():
    cfg = dict(GEOM, id=5, mode="offboard", telemetry_hz=20, timeout_ms=2000)
    om = omni()
    out = [0.0, 0.0, 0.0]
    with Firmware(cfg) as fw:
        running(fw)
        for k in range(10):  # a burst: the last one is what the wheels follow
            fw.send(fw.tx.velocity(fw.rid, 0.01 * k, 0.0, 0.0, 0.0))
        om.drive(f32(0.09), 0.0, 0.0, 0.0, out)
        assert wait_telemetry(fw, lambda t: close(t["wheels"], out)) is not None
        fw.drain()
        t0 = time.monotonic()
        n = 0
        while time.monotonic() - t0 < 1.0:
            if fw.expect(wire.TELEMETRY, 0.2) is not None:
                n += 1
        assert 12 <= n <= 25, n


# as robots are deployed (README: trim with `pack deploy --mpy`; compiled from source its import
# needs nearly all of the heap), on the heap an ESP32 without PSRAM leaves MicroPython
@pytest.mark.parametrize("controller, mpy", [("toggle", False), ("trim", True)])
def test_short_soak_keeps_20_kb_free_after_gc_and_does_not_trend_down(controller, mpy):
    r = soak.soak(3000, heap=ROBOT_HEAP, controller=controller, mpy=mpy)
    assert r["mpy"] is mpy and r["heap"] == ROBOT_HEAP
    assert r["iterations"] == 3000 and r["rejected"] == 0
    assert r["min_after_gc"] >= 20 * 1024, r  # docs/HEAP.md: what the robot keeps to spare
    # a leak of one 32-byte block per loop would be -32000 per 1000 iterations; the sustained
    # trend is not moved by a one-time step (test_heap_figures_tell_a_leak_from_a_step)
    assert r["sustained_per_1000"] > -500.0, r
    assert r["end"] > r["start"] - 1024, r


def test_telemetry_free_heap_is_measured_after_a_collection():
    # gc.mem_free() alone counts the loop's garbage as used: it falls by a loop's allocation
    # every loop and jumps back at each collection. After a collection it holds still between
    # collections (at most one every 100 ms) and is what the robot really has free.
    cfg = {"id": 0, "clock": "lockstep", "mode": "onboard", "preset": "lab", "controller": "trim"}
    with soak.FirmwareProcess(cfg, heap=ROBOT_HEAP, mpy=True) as fw:
        for op in (wire.ARM, wire.START):
            assert fw.command(op) == "ok"
        m = soak.example_measurement(n_obs=3)
        free = []
        for i in range(200):
            m.t = i * 0.02
            tel = fw.measurement(m, 2.0)
            assert tel is not None, fw.console()
            free.append(tel["free_heap"])
    changes = sum(1 for a, b in zip(free, free[1:]) if a != b)
    # 200 lockstep loops take well under a second: a handful of collections, not one a loop
    assert changes < 50, (changes, free[:20])
    assert min(free) >= 20 * 1024, free


def _heap_samples(n, after, every=4):
    # one sample per loop: the free heap after the robot's last collection, one collection
    # every `every` loops finding after(i) live
    out, free = [], after(0)
    for i in range(n):
        if i % every == 0:
            free = after(i)
        out.append((i, free))
    return out


def test_heap_figures_tell_a_leak_from_a_step():
    flat = soak.heap_figures(_heap_samples(3000, lambda i: 40000))
    assert flat["sustained_per_1000"] == 0.0 and flat["min_after_gc"] == 40000
    step = soak.heap_figures(_heap_samples(3000, lambda i: 40000 - (2700 if i > 1400 else 0)))
    assert step["slope_per_1000"] < -500.0  # the least-squares slope calls a one-time step a leak
    assert step["sustained_per_1000"] == 0.0 and step["min_after_gc"] == 37300
    leak = soak.heap_figures(_heap_samples(3000, lambda i: 40000 - 16 * (i // 4)))  # 4 B a loop
    assert leak["sustained_per_1000"] == pytest.approx(-4000.0, rel=0.01)


# -- the ESP32 HAL, run under MicroPython against stand-ins for machine and network -------------
_STUBS = {
    "machine.py": '''
log = []
PWRON_RESET, HARD_RESET, WDT_RESET, DEEPSLEEP_RESET, SOFT_RESET = 1, 2, 3, 4, 5
boot_button = 1
class Pin:
    IN, OUT, PULL_UP = 1, 2, 3
    def __init__(self, n, mode=None, pull=None):
        self.n = n
    def value(self):
        return boot_button if self.n == 0 else 1
class PWM:
    all = {}
    def __init__(self, pin, freq=0, duty_u16=0):
        self.pin, self.freq, self.d = pin.n, freq, duty_u16
        PWM.all[pin.n] = self
    def duty_u16(self, d):
        self.d = d
class WDT:
    def __init__(self, timeout=0):
        log.append(("wdt", timeout))
    def feed(self):
        log.append("feed")
class Timer:
    PERIODIC = 1
    def __init__(self, n):
        pass
    def init(self, period=0, mode=0, callback=None):
        log.append(("timer", period))
        callback(self)
    def deinit(self):
        log.append("deinit")
rtc_memory = b""
class RTC:
    def memory(self, b=None):
        global rtc_memory
        if b is None:
            return rtc_memory
        rtc_memory = b
cause = WDT_RESET
def reset_cause():
    return cause
''',
    "network.py": '''
import machine
STA_IF = 0
def hostname(name):
    machine.log.append(("hostname", name))
class WLAN:
    PM_NONE = 0
    def __init__(self, i):
        self.up = False
    def active(self, on):
        machine.log.append(("active", on))
    def config(self, **kw):
        machine.log.append(("config", kw))
    def connect(self, ssid, pw):
        machine.log.append(("connect", ssid, pw))
        self.up = True
    def isconnected(self):
        return self.up
    def ifconfig(self):
        return ("10.0.0.7", "", "", "")
    def status(self):
        return 0
''',
}

_ESP32_SCRIPT = '''
import machine, hal_esp32, fwconfig
h = hal_esp32.Hal()
assert h.safe_mode() is None
machine.boot_button = 0
assert h.safe_mode() == "BOOT button held"
assert h.check_pin(35) == "is input only" and h.check_pin(7) and h.check_pin(25) is None
raw = {"id": 2, "wifi_ssid": "lab", "wifi_password": "pw", "port": %(port)d,
       "motor_pins": [[25, 26], [27, 14], [35, 13]], "motor_invert": [False, True, False],
       "max_wheel_speed_rad_s": 12.0}
cfg, err = fwconfig.check(raw, "/config.json", h)
assert err == ["/config.json: motor_pins: GPIO 35 is input only",
               "/config.json: key_file: cannot read '/key.hex' ([Errno 2] ENOENT)"], err
del raw["wifi_ssid"]
raw["motor_pins"][2][0] = 12
cfg, err = fwconfig.check(raw, "/config.json", h)
assert "/config.json: wifi_ssid: missing (required)" in err, err
raw["wifi_ssid"] = "lab"
cfg, err = fwconfig.check(raw, "/config.json", h)
assert len(err) == 1, err  # only the key file
assert h.setup(cfg) == []
log = machine.log
names = [e[0] for e in log]
assert names.index("hostname") < names.index("active") < names.index("connect"), log
assert ("hostname", "pack-2") in log and ("config", {"pm": 0}) in log
assert ("connect", "lab", "pw") in log
P = machine.PWM.all
assert sorted(P) == [12, 13, 14, 25, 26, 27] and P[25].freq == 20000
h.motors([6.0, 3.0, -24.0])
assert (P[25].d, P[26].d) == (32767, 0), (P[25].d, P[26].d)
assert (P[27].d, P[14].d) == (0, 16383)  # wheel 1 inverted
assert (P[12].d, P[13].d) == (0, 65535)  # clamped at full duty
h.stop()
assert all(p.d == 0 for p in P.values())
h.feed()
assert "feed" not in log  # no watchdog until armed
assert not hal_esp32.after_reset() and machine.rtc_memory == b""  # a hard reset: none runs
h.wdt_start(2000); h.wdt_start(2000); h.feed()
assert log.count(("wdt", 2000)) == 1 and "feed" in log and machine.rtc_memory == b"wdt"
h.release()  # Ctrl-C: a timer feeds it
assert ("timer", 500) in log
h.wdt_start(2000)  # armed again: the loop feeds it, the timer stops
assert "deinit" in log
del log[:]
machine.cause = machine.SOFT_RESET  # soft reset of an armed robot: boot.py keeps it fed
exec(open("%(boot)s").read())
assert ("wdt", 2000) in log and ("timer", 500) in log, log
machine.cause = machine.HARD_RESET
assert not hal_esp32.after_reset() and machine.rtc_memory == b""
assert h.recv(0) is None
print("ESP32 HAL OK")
'''


def test_esp32_hal_under_micropython_with_stand_in_machine_and_network(micropython):
    exe = micropython
    with tempfile.TemporaryDirectory() as d:
        for name, text in _STUBS.items():
            with open(os.path.join(d, name), "w") as f:
                f.write(text)
        env = dict(os.environ, MICROPYPATH="%s:%s:%s" % (d, ROOT / "firmware", ROOT))
        script = _ESP32_SCRIPT % {"port": soak.free_port(), "boot": ROOT / "firmware" / "boot.py"}
        r = subprocess.run([exe, "-X", "heapsize=100K", "-c", script],
                           cwd=d, env=env, capture_output=True, text=True, timeout=30)
    assert r.returncode == 0 and "ESP32 HAL OK" in r.stdout, r.stdout + r.stderr


def test_a_failed_compile_is_one_error_and_leaves_no_folder(monkeypatch):
    from host.fleet import mpy
    from host.fleet.errors import FleetError

    def broken(src, name, march=None):
        raise FleetError("mpy-cross %s: SyntaxError" % name)
    monkeypatch.setattr(mpy, "compile_file", broken)
    monkeypatch.setattr(soak, "_COMPILED", {})
    before = set(os.listdir(tempfile.gettempdir()))
    with pytest.raises(RuntimeError, match=r"^mpy-cross shared_algo/.*\.py: SyntaxError$"):
        Firmware(LOCKSTEP, mpy=True)
    assert {d for d in os.listdir(tempfile.gettempdir()) if d.startswith("fw-")} <= before
