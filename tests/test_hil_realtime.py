"""Host-in-the-loop in real time (robots on their own clock, the simulator against the wall clock,
a seeded link model between them), the firmware's safety behaviour seen from the simulator, and
that every robot process of a session ends whatever happens. Every run is bounded in ticks and
wall time; every robot is killed by its pid when its run returns or raises.

The figures are printed (pytest -s shows them)."""
import json
import os
import signal

import pytest

from host.cli import main
from shared_algo import wire
from shared_algo.params import N_AGENTS
from shared_algo.sensing import Measurement
from host.standin import hil
from sim_harness import scenario

FORGER_KEY = bytes(range(2, 34))  # not the session's key (that one is os.urandom per session)


def gone(pid):
    """No live micropython process of ours has this pid any more."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    try:
        with open("/proc/%d/cmdline" % pid, "rb") as f:
            cmd = f.read()
    except OSError:
        return True
    return b"micropython" not in cmd and b"firmware/main.py" not in cmd  # pid reused by another


def still(trace, i, k0):
    """Agent i has not moved from tick k0 to the end of the trace."""
    x0, y0 = trace.agents[k0][2 * i], trace.agents[k0][2 * i + 1]
    return all(abs(a[2 * i] - x0) < 1e-12 and abs(a[2 * i + 1] - y0) < 1e-12 for a in trace.agents[k0:])


def test_balance_succeeds_with_20_percent_loss_both_ways():
    sc = scenario.load("balance")
    link = {"loss": 0.2, "delay_ms": 5, "jitter_ms": 3, "uplink": True, "seed": 1}
    s, _ = hil.run_hil(sc, clock="realtime", horizon_s=15.0, link=link)
    print("\n20%% loss both ways, 5 ms + U(0, 3) ms, 15 s of balance: success %s, below 2 deg after "
          "%.2f s, final tilt %.2f deg, %d late ticks (worst lag %.1f ms); counters complete %.0f ms "
          "after the last tick" % (s["success"], s["settle_s"], s["final_tilt_deg"], s["late_ticks"],
                                   s["max_tick_lag_ms"], s["counts_wait_ms"]))
    for r in s["per_robot"]:
        print("  robot %d: sent %d dropped %d overtaken %d received %d missed %d rejected %d; telemetry "
              "taken %d, dropped %d" % (r["robot"], r["sent"], r["dropped"], r["overtaken"], r["received"],
                                        r["missed"], r["rejected"], r["answered"], r["telemetry_dropped"]))
    assert s["success"], s["failures"]
    # Real time: the link's drops are seeded, but which tick a robot acts on, and how long it
    # holds its wheels, follow the machine's scheduling, and the toggle rule's flips follow
    # those. Measured over 68 runs of 8 s, most with one or two more busy processes: below 2 deg
    # after 0.66-0.80 s in 62, 1.5-3.5 s in 5 (a wrong flip or two on the way down; one of them
    # a CI run), not within the 8 s in one with both cores oversubscribed (two more simulator
    # workers beside the six robots); with two busy loops and a second copy of the suite beside
    # it (docs/TIMING.md), 0.66-0.84 s in 22 runs, and 5.06 s in one more. So the bar is the
    # paper's, not a tighter one of ours: below 2 degrees within 15 s, and level at the end.
    assert s["clock"] == "realtime" and s["final_tilt_deg"] < 2.0 and s["settle_s"] < 15.0
    assert s["stays_below_s"] is not None and s["stays_below_s"] < 15.0
    # the robots' counters are read once each has counted every datagram it was sent (a fixed
    # 0.1 s linger after the last tick was a wall-clock deadline a loaded machine could miss)
    assert s["counts_complete"], s["counts_wait_ms"]
    for r in s["per_robot"]:
        assert r["sent"] == 750
        assert 0.1 < r["dropped"] / r["sent"] < 0.3, r
        # every packet the link let through reached the robot: accepted, or rejected as out of
        # order + the ping that learnt its boot nonce, gains, arm, start
        assert r["received"] + r["rejected"] == r["sent"] - r["dropped"] + 4, r
        # rejected: exactly the packets the link's jitter let a later one overtake. How many
        # that is follows the machine's speed (only ticks that bunch up under load come within
        # the 3 ms of jitter of each other), so it is counted, not bounded (it was "<= 8")
        assert r["rejected"] == r["overtaken"], r
        lost = r["dropped"] + r["rejected"]
        assert lost - 5 <= r["missed"] <= lost, r  # the gaps; drops after the last one unseen
        assert 0.1 < r["telemetry_dropped"] / (r["answered"] + r["telemetry_dropped"]) < 0.3, r


def test_robot_whose_packets_stop_halts_within_300_ms():
    sc = scenario.load("obstacle-course")  # every robot is moving throughout
    seen = {}

    def on_tick(t, pack, ses):
        if "cut" not in seen and t >= 0.5:
            seen["cut"] = round(t / 0.02)
            ses.cut(3)

    s, trace = hil.run_hil(sc, clock="realtime", horizon_s=1.5, on_tick=on_tick)
    (h,) = s["halts"]
    print("\nrobot 3 cut at t=%.2f s: last packet sent -> first telemetry with zero wheels %s"
          % (h["cut_t"], "never" if h["halt_s"] is None else "%.1f ms" % (1000 * h["halt_s"])))
    assert h["robot"] == 3 and h["moving"], h
    assert h["halt_s"] is not None, "robot 3 still moving %.2f s after its packets stopped" % (
        s["horizon_s"] - h["cut_t"])
    # the firmware's own 250 ms timeout did it (its clock counts whole milliseconds, so it can
    # fire a fraction of a millisecond early); the requirement is the 300 ms
    assert 0.24 <= h["halt_s"] < 0.3, h
    r3 = s["per_robot"][3]
    assert r3["sent"] == 75 and r3["sent"] - r3["dropped"] == seen["cut"]
    assert still(trace, 3, seen["cut"] + 16)  # 0.32 s after the cut it has not moved again
    assert not still(trace, 0, seen["cut"] + 16)  # while the others go on


def test_estop_halts_all_six_within_100_ms():
    sc = scenario.load("obstacle-course")
    seen = {}

    def on_tick(t, pack, ses):
        if "k" not in seen and t >= 0.6:
            seen["k"] = round(t / 0.02)
            seen["moving"] = [any(tel["wheels"]) for tel in ses.last_tel]
            ses.estop()

    s, trace = hil.run_hil(sc, clock="realtime", horizon_s=1.5, on_tick=on_tick)
    print("\ne-stop (broadcast, dest 255) at t=%.2f s, per robot: ack / telemetry estop+zero wheels [ms]"
          % s["estop"][0]["t"])
    for e in s["estop"]:
        print("  robot %d: ack %.2f ms, telemetry %.2f ms" % (e["robot"], 1000 * e["ack_s"], 1000 * e["telemetry_s"]))
    assert all(seen["moving"]), seen
    assert [e["robot"] for e in s["estop"]] == list(range(N_AGENTS))
    for e in s["estop"]:
        assert e["result"] == "ok", e
        assert e["ack_s"] < 0.1 and e["telemetry_s"] < 0.1, e
    for i in range(N_AGENTS):
        assert still(trace, i, seen["k"] + 5), i  # nothing moves 0.1 s after the e-stop
        assert s["per_robot"][i]["rejected"] == 0 and s["per_robot"][i]["state"] == "estop"


def _forged_and_replayed(ses, i, forger):
    """Packets for robot i that must all be rejected: wrong key, and replays of captured ones."""
    m = Measurement()
    m.t, m.node_z, m.goal_dx = ses.t, 0.1, 5.0  # would make it move, and fast
    cap = ses.captured[i]
    return [
        bytes(forger.measurement(i, m)),
        bytes(forger.velocity(i, 0.3, 0.0, 0.0, 0.0)),
        bytes(forger.command(i, 1, wire.ESTOP)),
        bytes(forger.command(wire.BROADCAST, 2, wire.STOP)),
        cap[-1],  # the newest valid measurement, again: replayed
        cap[-4],  # one of a few ticks ago: replayed (seen, in the window)
        cap[0],  # the oldest captured (the setup commands, then 32+ behind): replayed or stale
    ]


def test_forged_and_replayed_packets_are_rejected_counted_and_change_nothing():
    sc = scenario.load("obstacle-course")
    horizon = 2.0
    ref, ref_trace = hil.run_hil(sc, horizon_s=horizon)
    forger = wire.Sender(FORGER_KEY, wire.HOST, 1 << 20)
    expected = [0] * N_AGENTS
    mismatches = []

    def on_tick(t, pack, ses):
        k = round(t / 0.02)
        for i in range(N_AGENTS):  # the telemetry of this tick counts what came before it
            if ses.last_tel[i]["rejected"] != expected[i]:
                mismatches.append((k, i, ses.last_tel[i]["rejected"], expected[i]))
        if k % 15 == 0 and k < 95:  # between ticks: after this tick's answers, before the next
            for i in range(N_AGENTS):
                for pkt in _forged_and_replayed(ses, i, forger):
                    ses.inject(i, pkt)
                    expected[i] += 1

    s, trace = hil.run_hil(sc, horizon_s=horizon, on_tick=on_tick)
    print("\nforged + replayed, lockstep: injected %s, rejected %s; trajectory deviation %.1e m"
          % ([r["injected"] for r in s["per_robot"]], [r["rejected"] for r in s["per_robot"]],
             hil.max_deviation_m(trace, ref_trace)))
    assert not mismatches, mismatches[:5]
    for r, r0 in zip(s["per_robot"], ref["per_robot"]):
        assert r["injected"] == 6 * 7 == expected[r["robot"]]
        assert r["rejected"] == r["injected"], r  # every one, exactly
        assert r0["rejected"] == 0
        assert r["received"] == r0["received"] and r["missed"] == r0["missed"] == 0
    assert trace.agents == ref_trace.agents and trace.tilt == ref_trace.tilt  # bit for bit
    assert trace.nodes == ref_trace.nodes


@pytest.mark.parametrize("clock,how", [("lockstep", "kill"), ("lockstep", "stop"), ("realtime", "kill"), ("realtime", "stop")])
def test_every_robot_process_ends_after_a_hil_error(clock, how):
    """A robot killed mid-run (its process ends), or stopped (it no longer answers within
    reply_timeout_s): HilError, and no micropython process of the session is left."""
    sc = scenario.load("balance")
    seen = {}

    def on_tick(t, pack, ses):
        if "pids" not in seen and t >= 0.2:
            seen["pids"] = ses.pids()
            os.kill(seen["pids"][2], signal.SIGKILL if how == "kill" else signal.SIGSTOP)

    with pytest.raises(hil.HilError) as ei:
        hil.run_hil(sc, clock=clock, horizon_s=3.0, reply_timeout_s=0.5, on_tick=on_tick)
    msg = str(ei.value)
    assert msg.startswith("robot 2"), msg
    assert ("process ended" in msg) if how == "kill" else ("within 0.5 s" in msg or "sent nothing" in msg), msg
    assert ei.value.pids == seen["pids"] and len(seen["pids"]) == N_AGENTS
    assert all(gone(p) for p in seen["pids"]), [p for p in seen["pids"] if not gone(p)]


def test_keyboard_interrupt_ends_every_robot_process():
    sc = scenario.load("balance")
    seen = {}

    def on_tick(t, pack, ses):
        if t >= 0.2:
            seen["pids"] = ses.pids()
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        hil.run_hil(sc, clock="realtime", horizon_s=3.0, on_tick=on_tick)
    assert len(seen["pids"]) == N_AGENTS and all(gone(p) for p in seen["pids"])


def test_link_model_is_seeded_and_checked():
    import random
    a = hil.Link(random.Random(5), loss=0.3, delay_ms=5, jitter_ms=3)
    b = hil.Link(random.Random(5), loss=0.3, delay_ms=5, jitter_ms=3)
    for k in range(200):
        assert a.put(b"%d" % k, k * 0.02) == b.put(b"%d" % k, k * 0.02)
    assert a.dropped == b.dropped and 30 < a.dropped < 90 and a.q == b.q
    assert all(0.005 <= due - int(d) * 0.02 <= 0.008 + 1e-12 for due, _, d in a.q)
    assert list(a.due(1.0)) == [d for due, _n, d in sorted(b.q) if due <= 1.0]
    for bad, text in (({"loss": 1.5}, "loss must be in [0, 1]"), ({"robots": {7: {"loss": 0.1}}}, "robot 7"),
                      ({"delay_ms": -1}, "delay_ms must be a number >= 0"), ({"los": 0.1}, "unknown field")):
        with pytest.raises(hil.HilError, match=text.replace("[", r"\[").replace("]", r"\]")):
            hil.link_specs(bad)
    with pytest.raises(hil.HilError, match="need the realtime clock"):
        hil.run_hil(scenario.load("balance"), link={"loss": 0.1})


def test_cli_realtime_with_per_robot_loss(tmp_path, capsys):
    out = tmp_path / "hil.json"
    rc = main(["hil", "--clock", "realtime", "--mode", "offboard", "--duration-s", "1.5", "--loss", "0.1", "--delay-ms", "2",
               "--jitter-ms", "1", "--loss-robot", "2=0.5", "--json", str(out)])
    assert rc == 0, capsys.readouterr()
    rep = json.loads(out.read_text())
    for k in ("success", "robots", "interpreter", "mode", "clock", "settle_s", "final_tilt_deg",
              "goal_error_m", "per_robot", "link", "telemetry_hz", "late_ticks"):
        assert k in rep, k
    assert rep["clock"] == "realtime" and rep["link"]["robots"][2]["loss"] == 0.5
    assert rep["link"]["robots"][1] == {"loss": 0.1, "delay_ms": 2.0, "jitter_ms": 1.0}
    for r in rep["per_robot"]:
        for k in ("sent", "dropped", "received", "rejected", "missed"):
            assert isinstance(r[k], int), (k, r)
    assert rep["per_robot"][2]["dropped"] > rep["per_robot"][1]["dropped"]
    text = capsys.readouterr().out
    assert "(offboard, realtime, 6 robots on micropython)" in text
    assert "robot 2: sent 75" in text and "loss 0.5" in text
    assert main(["hil", "--loss", "0.1", "--json", str(out)]) == 1  # lockstep cannot lose packets
    assert "need --clock realtime" in capsys.readouterr().err
    assert main(["hil", "--clock", "realtime", "--loss-robot", "9=0.1", "--json", str(out)]) == 1
    assert "--loss-robot: expected ROBOT=VALUE" in capsys.readouterr().err


def _children(pid):
    """Pids of the live processes whose parent is pid (from /proc)."""
    out = []
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open("/proc/%s/stat" % name) as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                out.append(int(name))
    return out


def _ignore_sigint():
    # in the child, before it runs: as a shell without job control starts a background job
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.parametrize("sig, when, inherited", [
    (signal.SIGINT, "running", "default"),
    (signal.SIGTERM, "running", "default"),
    (signal.SIGHUP, "running", "default"),
    (signal.SIGINT, "running", "ignored"),  # `pack hil ... &` from a script: SIGINT came ignored
    (signal.SIGINT, "starting", "default"),  # while the robots start and take their commands
    (signal.SIGTERM, "starting", "default"),
], ids=["SIGINT", "SIGTERM", "SIGHUP", "SIGINT-inherited-ignored", "SIGINT-starting", "SIGTERM-starting"])
def test_pack_hil_interrupted_or_terminated_ends_every_robot(tmp_path, sig, when, inherited):
    """Ctrl-C (SIGINT to the command only, not its robots), SIGTERM or SIGHUP while a real-time
    run is going, or while its robots are starting: `pack hil` exits 130 within seconds and none
    of its micropython processes is left, whatever signal dispositions it inherited."""
    import subprocess
    import sys
    import threading
    import time
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    p = subprocess.Popen([sys.executable, "-m", "host.cli", "hil", "--clock", "realtime",
                          "--duration-s", "30", "--json", str(tmp_path / "h.json")],
                         cwd=root, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=_ignore_sigint if inherited == "ignored" else None)
    err = []
    on = threading.Event()

    def read_err():
        for line in p.stderr:
            err.append(line)
            if "robots running" in line:
                on.set()

    reader = threading.Thread(target=read_err, daemon=True)
    reader.start()
    kids, seen = [], set()
    try:
        t_end = time.monotonic() + 30
        while time.monotonic() < t_end and p.poll() is None:
            kids = _children(p.pid)
            seen.update(kids)
            if (when == "starting" and kids) or (when == "running" and on.is_set()):
                break
            time.sleep(0.005)
        assert p.poll() is None and (kids if when == "starting" else on.is_set()), (kids, err)
        t_sig = time.monotonic()
        p.send_signal(sig)
        t_end = time.monotonic() + 20
        while p.poll() is None and time.monotonic() < t_end:  # which robots it had started by then
            seen.update(_children(p.pid))
            time.sleep(0.005)
        p.wait(timeout=max(0.1, t_end - time.monotonic()))
        took = time.monotonic() - t_sig
        reader.join(5)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(timeout=10)
        left = [k for k in seen if not gone(k)]
        for k in left:  # it did not end them: the robots this test made it start, by their pids
            try:
                os.kill(k, signal.SIGKILL)
            except OSError:
                pass
    print("\n%s while %s (%s): exit %s after %.2f s, %d robot(s) started" % (
        signal.Signals(sig).name, when, inherited, p.returncode, took, len(seen)))
    assert p.returncode == 130, (p.returncode, "".join(err))
    assert err[-1] == "pack: hil: interrupted\n", err
    assert took < 10.0, took
    if when == "running":
        assert len(seen) == N_AGENTS, seen
    assert seen and not left, left
