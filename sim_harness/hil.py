"""Host-in-the-loop: six copies of the unchanged firmware (firmware/main.py) on the real
MicroPython unix port, the simulator as their world, in lockstep.

Each tick: the simulator's state goes through the one sensing function, is signed into the wire
format and sent over UDP on 127.0.0.1 to each robot (onboard mode: its measurement; offboard
mode: the velocity the host's own controller for that robot computed from that measurement
alone); the simulator waits until every robot has answered the tick with telemetry, turns each
robot's wheel speeds into a world velocity by the forward omniwheel kinematics and its heading,
and moves the agents. The simulator advances only when all six have answered: deterministic.
"""

import math
import os
import random
import subprocess
import sys

from shared_algo import omni, wire
from shared_algo.controller import make_controller
from shared_algo.params import N_AGENTS
from shared_algo.sensing import Measurement, sense
from sim_harness.metrics import Metrics
from sim_harness.placement import start_configuration
from sim_harness.runner import Trace, sync_state, world_state

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "firmware"))
from soak import FirmwareProcess, find_micropython  # noqa: E402


class HilError(RuntimeError):
    """A robot did not start, did not take a command, or stopped answering."""


def interpreter():
    """What sys.implementation says in the robots' interpreter (the same micropython binary)."""
    exe = find_micropython()
    out = subprocess.run([exe, "-c", "import sys; print(sys.implementation)"],
                         capture_output=True, text=True, timeout=10)
    return out.stdout.strip()


def run_hil(sc, mode="onboard", horizon_s=None, heap="100K", reply_timeout_s=2.0, on_tick=None):
    """Run scenario `sc` host-in-the-loop; returns (summary dict, Trace)."""
    if mode not in ("onboard", "offboard"):
        raise HilError("mode must be onboard or offboard, not %r" % mode)
    start = start_configuration(sc, random.Random(sc.seed))
    pack, headings = start.pack, start.headings
    g = sc.geometry
    params = sc.controller_params()
    key = os.urandom(32)  # a fresh pack key per session, never written outside the temp folders
    dt = 1.0 / sc.rate_hz
    n_steps = int(round((horizon_s if horizon_s is not None else sc.duration_s) * sc.rate_hz))
    c = pack.centre()
    goal = sc.goal if sc.goal is not None else (c[0], c[1])
    state = world_state(sc, pack, headings)
    state.goal_x, state.goal_y = goal
    metrics = Metrics(sc, g, goal)
    trace = Trace()
    wheels = omni.Omni()
    meas = [Measurement() for _ in range(N_AGENTS)]
    host_ctrl = [make_controller(sc.controller, i, params) for i in range(N_AGENTS)] if mode == "offboard" else None
    robots = []
    sent = [0] * N_AGENTS
    answered = [0] * N_AGENTS
    last_tel = [None] * N_AGENTS
    try:
        for i in range(N_AGENTS):
            robots.append(FirmwareProcess({"id": i, "clock": "lockstep", "mode": mode, "preset": sc.preset,
                                           "controller": sc.controller}, heap=heap, key=key))
        gains = {k: params[k] for k in ("k1", "k2", "k3", "v_max", "node_z", "z_tol")}
        for r in robots:
            for op, arg in ((wire.SET_GAINS, gains), (wire.ARM, None), (wire.START, None)):
                res = r.command(op, arg)
                if res != "ok":
                    raise HilError("robot %d: %s was answered %r:\n%s" % (r.rid, wire.OP_NAMES[op], res, r.console()))
        tilt = pack.tilt_deg()
        metrics.observe(0.0, tilt, pack, 1.0)
        trace.add(0.0, tilt, pack)
        new_ax = [0.0] * N_AGENTS
        new_ay = [0.0] * N_AGENTS
        for step in range(1, n_steps + 1):
            t = step * dt
            sync_state(state, pack, t)
            for i, r in enumerate(robots):
                m = sense(state, i, sc.sensor_range_m, g["agent_radius_m"], meas[i])
                if mode == "onboard":
                    r.send(r.tx.measurement(i, m))
                else:
                    vx, vy = host_ctrl[i].step(m)
                    r.send(r.tx.velocity(i, vx, vy, 0.0, m.heading))
                sent[i] += 1
            for i, r in enumerate(robots):
                tel = r.expect(wire.TELEMETRY, reply_timeout_s)
                if tel is None:
                    raise HilError("robot %d did not answer tick %d:\n%s" % (i, step, r.console()[-2000:]))
                answered[i] += 1
                last_tel[i] = tel
                bx, by, _wz = wheels.forward(tel["wheels"])  # what the robot's wheels do
                vx, vy = omni.body_to_world(bx, by, headings[i])
                new_ax[i] = pack.ax[i] + vx * dt
                new_ay[i] = pack.ay[i] + vy * dt
            frac = pack.move_agents(new_ax, new_ay)
            tilt = pack.tilt_deg()
            metrics.observe(t, tilt, pack, frac)
            trace.add(t, tilt, pack)
            if on_tick is not None:
                on_tick(t, pack, robots)
        interp = interpreter()
    finally:
        for r in robots:
            r.close()
    metrics.finish(pack, host_ctrl or [])
    s = metrics.summary()
    per_robot = []
    for i in range(N_AGENTS):
        tel = last_tel[i] or {}
        per_robot.append({"robot": i, "sent": sent[i], "answered": answered[i],
                          "received": tel.get("rx"), "rejected": tel.get("rejected"),
                          "missed": tel.get("missed"), "free_heap": tel.get("free_heap"),
                          "loop_us": tel.get("loop_us")})
    summary = {
        "scenario": sc.name, "success": s["success"], "failures": s["failures"], "robots": N_AGENTS,
        "interpreter": interp, "mode": mode, "clock": "lockstep",
        "settle_s": s["first_below_2deg_s"], "stays_below_s": s["settle_s"],
        "final_tilt_deg": s["final_tilt_deg"], "goal_error_m": s["goal_error_m"],
        "max_residual_m": s["max_residual_m"], "compression_violations": s["compression_violations"],
        "per_robot": per_robot,
    }
    return summary, trace


def max_deviation_m(trace_a, trace_b):
    """Largest distance between the same agent at the same tick of two traces [m]."""
    worst = 0.0
    for a, b in zip(trace_a.agents, trace_b.agents):
        for i in range(N_AGENTS):
            worst = max(worst, math.hypot(a[2 * i] - b[2 * i], a[2 * i + 1] - b[2 * i + 1]))
    return worst
