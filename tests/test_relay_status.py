"""What `pack relay` tells the operator (issue 18, part 3; host/relay/status.py): a short status
line each second, each warning once when it starts and once when it clears, `--verbose` for the
long line, and a summary at the end with the recording's path. Unit checks on status dicts, then
the real `pack relay` against a fake Motive on loopback (tests/relay_rig.py)."""
import json
import os
import re
import socket

from host.relay import relay as rl
from host.relay.status import SHORT_MAX, Reporter, warning_key

from relay_rig import RelayRig


def status(warnings=(), news=(), tilt=1.0, stop=None, robots=6, state="running", age=0.1):
    return {"mocap_hz": 120.0, "frames": 500, "latency_ms_p50": 0.1, "latency_ms_p99": 0.3,
            "tilt_deg": tilt, "pack_stop": stop, "news": list(news),
            "warnings": list(warnings) + list(news),
            "robots": [{"id": i, "packet_hz": 50.0, "sent": 50 * (i + 1), "stops": 0, "telemetry_age_s": age,
                        "stopped_for": None, "missed": i, "rejected": 2 * i, "state": state}
                       for i in range(robots)]}


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_a_lasting_warning_is_said_when_it_starts_and_when_it_clears():
    clock = Clock()
    r = Reporter(clock=clock)
    said = []
    for k, age in enumerate((1.5, 2.5, 3.5)):  # the same condition, its number growing
        clock.t += 1
        said += r.lines(status(["robot 4: no telemetry for %.1f s while it is sent 50 packets a second" % age]))
    clock.t += 1
    said += r.lines(status())
    clock.t += 1
    said += r.lines(status())
    warn = [x for x in said if x.startswith("WARNING: ")]
    clear = [x for x in said if x.startswith("cleared: ")]
    assert warn == ["WARNING: robot 4: no telemetry for 1.5 s while it is sent 50 packets a second"], said
    assert clear == ["cleared: robot 4: no telemetry for 3.5 s while it is sent 50 packets a second"], said
    status_lines = [x for x in said if not x.startswith(("WARNING", "cleared"))]
    assert len(status_lines) == 5
    assert [int(re.search(r"warnings (\d+)", x).group(1)) for x in status_lines] == [1, 1, 1, 0, 0]


def test_two_robots_with_the_same_warning_are_two_warnings_and_a_one_off_is_said_once():
    r = Reporter()
    a = "robots[0].body = 'robot_0' is not among the bodies the mocap streams (x): robot 0 is kept stopped"
    b = "robots[3].body = 'robot_3' is not among the bodies the mocap streams (x): robot 3 is kept stopped"
    once = "robot 2: send to 127.0.0.1:6002 failed: [Errno 101] Network is unreachable (2 times)"
    said = r.lines(status([a, b], news=[once])) + r.lines(status([a, b]))
    assert [x for x in said if x.startswith("WARNING")] == ["WARNING: " + a, "WARNING: " + b, "WARNING: " + once]
    assert not [x for x in said if x.startswith("cleared")]  # a one-off has nothing to clear
    assert warning_key(a) != warning_key(b)
    assert warning_key("mocap rate 10 Hz is below 60 Hz") == warning_key("mocap rate 31 Hz is below 60 Hz")


def test_the_status_line_is_short_whatever_is_going_on():
    r = Reporter()
    many = ["robot %d: received %d of the 100 packets sent to it since the last status (%d %% lost: WiFi?)"
            % (i, 50 + i, 50 - i) for i in range(6)]
    for s in (status(), status(many, stop="the load lost tracking", tilt=None, state="idle", age=None)):
        line = r.lines(s)[-1]
        assert len(line) <= SHORT_MAX, line
        assert "tilt" in line and "running" in line and "mocap 120 Hz" in line and "warnings" in line
    assert "running 6/6" in Reporter().lines(status())[-1]
    assert "running 0/6" in line and "STOPPED" in line and "worst link r0 silent" in line
    stopped = Reporter().lines(status(stop="the load lost tracking"))
    assert stopped.count("STOPPED: the load lost tracking") == 1


def test_verbose_gives_the_long_line():
    s = status(["robot 4: something"])
    line = Reporter(verbose=True, long_line=rl.status_line).lines(s)[-1]
    assert line == rl.status_line(s) and line.startswith("mocap")


def test_the_summary_says_what_happened():
    clock = Clock()
    r = Reporter(clock=clock)
    for tilt in (3.0, 1.0, 2.0):
        clock.t += 1
        r.lines(status(tilt=tilt))
    out = r.summary("/tmp/x.mcap")
    assert out[0] == "relay summary: 3.0 s, 500 mocap frames, 0 warnings", out
    assert "min 1.00, median 2.00, max 3.00, last 2.00 deg" in out[1]
    assert "  robot 5: 300 packets sent, 5 missed, 10 rejected, running" in out
    assert out[-1] == "  recording: /tmp/x.mcap"


def test_pack_relay_prints_short_lines_each_warning_once_and_a_summary(tmp_path):
    rec = tmp_path / "s.mcap"

    def short_lines():
        return [text for _, text in list(rig.lines) if re.match(r"^ *\d+s \| tilt ", text)]
    with RelayRig(tmp_path, record=rec, duration_s=30, verbose=False) as rig:
        assert rig.wait(lambda: len(short_lines()) >= 3, 15), (rig.lines, rig.stderr())
        assert rig.end() == 130, rig.stderr()  # SIGTERM, as the operator's Ctrl-C: the summary still comes
    lines = [text for _, text in rig.lines]
    short = short_lines()
    assert all(len(x) <= SHORT_MAX for x in short), short
    # the stand-in robots never answer: each robot's silence is said once, not every second
    for i in range(6):
        said = [x for x in lines if x.startswith("WARNING: robot %d: no telemetry yet" % i)]
        assert len(said) == 1, lines
    summary = lines.index(next(x for x in lines if x.startswith("relay summary: ")))
    frames = int(re.search(r"(\d+) mocap frames", lines[summary]).group(1))
    assert frames >= 200, lines[summary]  # 120 Hz for 3 s and more
    sent = [int(re.search(r"robot %d: (\d+) packets sent" % i, "\n".join(lines[summary:])).group(1))
            for i in range(6)]
    assert all(s >= 100 for s in sent), sent  # 50 Hz for 3 s and more
    assert "  recording: %s" % rec in lines[summary:], lines[summary:]


def test_an_operator_command_during_a_session_is_printed_and_recorded(tmp_path):
    from mcap.reader import make_reader

    from host.fleet import oplog

    class Ack:
        def __init__(self, result, ms, sends):
            self.result, self.ms, self.sends = result, ms, sends
    rec = tmp_path / "s.mcap"
    with RelayRig(tmp_path, record=rec, duration_s=30, verbose=False) as rig:
        assert rig.wait(lambda: any("tilt" in t for _, t in list(rig.lines)), 15), rig.stderr()
        # what `pack estop` appends (tests/test_fleet_commands.py runs the real command)
        assert oplog.append(oplog.entry("estop", {0: Ack("ok", 1.5, 1), 1: Ack(None, 0.0, 100)}, [0, 1],
                                        False, "pack estop (sender 241)", ok=False))
        assert rig.wait(lambda: any(t.startswith("operator: estop") for _, t in list(rig.lines)), 5), rig.lines
        assert rig.end() == 130
    said = [t for _, t in rig.lines if t.startswith("operator: ")]
    assert said == ["operator: estop from pack estop (sender 241) (pid %d on %s) to robots 0 1: acknowledged "
                    "by 0; not by 1" % (os.getpid(), socket.gethostname())], said
    assert "  operator commands: 1 (in the recording's /pack/operator)" in [t for _, t in rig.lines]
    with open(rec, "rb") as f:
        msgs = [json.loads(m.data) for _, ch, m in make_reader(f).iter_messages() if ch.topic == "/pack/operator"]
    assert len(msgs) == 1 and msgs[0]["command"] == "estop" and msgs[0]["acknowledged"] == [0]
    assert msgs[0]["acks"]["1"] == {"result": None, "ms": None, "sends": 100}
