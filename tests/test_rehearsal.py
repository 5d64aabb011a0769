"""`pack rehearse`: the lab day on one machine, closed loop, and the one pack file behind it.

End to end on loopback: six stand-in boards (the MicroPython unix port) deployed by `pack
deploy`, the fake Motive over NatNet, the relay from the pack file; the operator's `pack arm`,
`start` and `estop` from other processes, as from another terminal. Then SIGTERM: every process
the rehearsal started is gone. The pack file's other readers (`pack relay`, `pack provision`)
and the refusals before anything moves are checked without boards."""
import json
import os
import pathlib
import re
import signal
import socket
import subprocess
import sys
import threading

import pytest

from host.relay import packconfig
from tests.waiting import wait_until

ROOT = pathlib.Path(__file__).resolve().parents[1]
PASSWORD = "w1fi-secret-rehearse"


def free_udp_ports(n):
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def pack_text(ports, preset="paper-sim", extra="", robot_extra=None):
    robots = "".join('[[robot]]\nid = %d\naddress = "127.0.0.1"\nport = %d\n%s' % (
        i, p, (robot_extra or {}).get(i, "")) for i, p in enumerate(ports))
    return ('[pack]\nwifi_ssid = "pack-lab"\nmode = "onboard"\ncontroller = "toggle"\npreset = "%s"\n'
            'motor_pins = [[25, 26], [27, 14], [32, 33]]\n%s'
            '[relay]\nrate_hz = 50\ntilt_stop_deg = 30\nframe_timeout_ms = 2000\n'  # 2 cores shared with other jobs
            '[mocap]\nserver_ip = "127.0.0.1"\nmulticast = false\n%s' % (preset, robots, extra))


def run(args, env, timeout=120):
    return subprocess.run([sys.executable, "-m", "host.cli"] + args, cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def lab(tmp_path):
    env = dict(os.environ, PACK_HOME=str(tmp_path / "home"), PACK_WIFI_PASSWORD=PASSWORD)
    path = tmp_path / "pack.toml"
    path.write_text(pack_text(free_udp_ports(6), extra='[rehearsal]\nscenario = "balance"\n'))
    r = run(["provision", "--pack", str(path)], env, timeout=60)
    assert r.returncode == 0, r.stderr
    return env, path


# ---- one pack file --------------------------------------------------------------------------------
def test_the_pack_file_is_the_relays_config(tmp_path):
    ports = free_udp_ports(6)
    path = tmp_path / "pack.toml"
    path.write_text(pack_text(ports, robot_extra={2: 'body = "rb2"\n'}))
    cfg = packconfig.load(path)
    assert cfg.kind == "pack file"
    assert (cfg.mode, cfg.controller, cfg.preset, cfg.rate_hz, cfg.tilt_stop_deg) == \
        ("onboard", "toggle", "paper-sim", 50.0, 30.0)
    assert [(r.id, r.host, r.port, r.body) for r in cfg.robots] == \
        [(i, "127.0.0.1", p, "rb2" if i == 2 else "robot%d" % i) for i, p in enumerate(ports)]
    assert cfg.corner_bodies == ["corner0", "corner1", "corner2"]
    assert cfg.source == "natnet" and cfg.source_options == {"server_ip": "127.0.0.1", "multicast": False}

    # a mistake in the relay's table is named as the pack file names it
    path.write_text(pack_text(ports).replace("tilt_stop_deg = 30", "tilt_stop_deg = 99"))
    with pytest.raises(packconfig.PackConfigError, match=r"pack.toml: relay.tilt_stop_deg: 99 is outside"):
        packconfig.load(path)
    path.write_text(pack_text(ports).replace("rate_hz = 50", "rate = 50"))
    with pytest.raises(packconfig.PackConfigError, match=r"relay.rate: unknown field \(known: .*rate_hz"):
        packconfig.load(path)


def test_pack_relay_runs_from_the_pack_file_and_says_which_kind_it_is(lab):
    env, path = lab
    path.write_text(path.read_text().replace('server_ip = "127.0.0.1"\nmulticast = false\n',
                                             'source = "sim"\nscenario = "balance"\n'))
    r = run(["relay", "--config", str(path), "--no-advertise", "--bind", "127.0.0.1", "--duration-s", "1"], env)
    assert r.returncode == 0, r.stderr
    first = r.stdout.splitlines()[0]
    assert first.startswith("relay: %s (pack file): onboard mode, toggle controller, 6 robots, mocap sim" % path), first


def test_a_robot_of_another_mode_or_preset_than_the_relays_is_refused_naming_both(tmp_path):
    path = tmp_path / "pack.toml"
    path.write_text(pack_text(free_udp_ports(6), robot_extra={4: 'mode = "offboard"\n'}))
    with pytest.raises(packconfig.PackConfigError) as e:
        packconfig.load(path)
    assert "robot 4 runs mode 'offboard', the pack (and so the relay) mode 'onboard'" in str(e.value)


def test_each_kind_of_file_where_the_other_was_expected(tmp_path):
    env = dict(os.environ, PACK_HOME=str(tmp_path / "home"), PACK_WIFI_PASSWORD=PASSWORD)
    relay_toml = tmp_path / "relay.toml"
    relay_toml.write_text('[pack]\npreset = "lab"\n[load]\ncorners = ["a", "b", "c"]\n' + "".join(
        '[[robots]]\nid = %d\nbody = "robot%d"\n' % (i, i) for i in range(6)))
    r = run(["provision", "--pack", str(relay_toml)], env, timeout=60)
    assert r.returncode == 1
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert "relay.toml: this is a relay config ([[robots]], [load]), not a pack file: give the pack " \
           "file" in err, err
    # the pack file where a relay config was expected: it is read as one (and says so)
    pack = tmp_path / "pack.toml"
    pack.write_text(pack_text(free_udp_ports(6)))
    assert packconfig.load(pack).kind == "pack file"
    # an old relay config whose preset is not the provisioned pack's: refused, naming both
    r = run(["provision", "--pack", str(pack)], env, timeout=60)
    assert r.returncode == 0, r.stderr
    r = run(["relay", "--config", str(relay_toml), "--no-advertise", "--duration-s", "0.1"], env)
    assert r.returncode == 1
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert "relay.toml: pack.preset is 'lab', but the provisioned pack file" in err
    assert "says 'paper-sim'" in err and "give `pack relay --config" in err, err


def test_a_world_of_another_preset_is_refused_before_anything_moves(lab):
    env, path = lab
    r = run(["rehearse", "--pack", str(path), "--scenario", "lab-balance"], env)
    assert r.returncode == 1
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert "the world 'lab-balance' is built on preset 'lab'" in err
    assert "the pack file's robots and relay run preset 'paper-sim'" in err, err
    assert "deploying" not in r.stdout  # nothing started


def test_robots_not_on_this_machine_and_a_pack_file_changed_since_provision(lab, tmp_path):
    env, path = lab
    text = path.read_text()
    path.write_text(text.replace('address = "127.0.0.1"', 'address = "192.168.4.10"', 1))
    r = run(["rehearse", "--pack", str(path)], env)
    assert r.returncode == 1
    assert "robot[0].address: '192.168.4.10' is not on this machine" in r.stderr, r.stderr
    path.write_text(text.replace("rate_hz = 50", "rate_hz = 40"))
    r = run(["rehearse", "--pack", str(path)], env)
    assert r.returncode == 1
    assert "differs from the provisioned pack file" in r.stderr
    assert "run `pack provision --pack %s` again" % path in r.stderr, r.stderr


# ---- the rehearsal, end to end ----------------------------------------------------------------------
class Lines:
    """A process's stdout, line by line, read by a thread of its own."""

    def __init__(self, proc):
        self.lines = []
        self.thread = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self.thread.start()

    def _read(self, proc):
        for line in proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def find(self, pattern):
        for ln in self.lines:
            m = re.search(pattern, ln)
            if m:
                return m
        return None

    def wait(self, pattern, timeout_s):
        return wait_until(lambda: self.find(pattern), timeout_s, "a line matching %r in:\n%s"
                          % (pattern, "\n".join(ln[:200] for ln in self.lines[-30:])), step_s=0.05)

    def text(self):
        return "\n".join(self.lines)


def gone(pid):
    try:
        with open("/proc/%d/stat" % pid) as f:
            return f.read().split(") ")[-1].startswith("Z")  # a zombie has ended too
    except FileNotFoundError:
        return True


SHORT = re.compile(r"^ *\d+s \| tilt [\d.]+ deg \| running (\d)/6 \| mocap")


@pytest.mark.usefixtures("micropython")
def test_the_lab_day_rehearsed_closed_loop(lab, tmp_path):
    from mcap.reader import make_reader

    from host.relay.status import SHORT_MAX
    env, path = lab
    session = tmp_path / "session.mcap"
    proc = subprocess.Popen([sys.executable, "-u", "-m", "host.cli", "rehearse", "--pack", str(path),
                             "--record", str(session)],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out = Lines(proc)
    try:
        out.wait(r"^rehearse: ready: fake Motive 127\.0\.0\.1:\d+ \(NatNet 4\.1", 180)
        boards = out.find(r"^rehearse: boards: (.*)").group(1)
        board_pids = [int(p) for p in re.findall(r"micropython pid (\d+)", boards)]
        assert len(board_pids) == 6
        assert "deploy: self-test: linux" in out.text()  # deployed by `pack deploy` itself
        out.wait(r"robots 0 1 2 3 4 5 idle; tilt (9|10)\.\d deg", 20)  # the world's 10-degree start

        for cmd in ("arm", "start"):
            r = run([cmd, "--pack", str(path)], env, timeout=30)
            assert r.returncode == 0, r.stdout + r.stderr
        out.wait(r"robots 0 1 2 3 4 5 running", 10)
        level = out.wait(r"^rehearse: level: tilt ([\d.]+) deg \(below 2\), ([\d.]+) s after", 30)
        assert float(level.group(1)) <= 2.0  # below 2, printed to 2 decimals
        settle_s = float(level.group(2))
        assert not out.find("the relay stopped the pack"), out.text()[-2000:]

        r = run(["estop", "--pack", str(path)], env, timeout=30)
        assert r.returncode == 0, r.stdout + r.stderr
        assert "acknowledged within 100 ms: 0 1 2 3 4 5" in r.stdout
        out.wait(r"robots 0 1 2 3 4 5 estop", 5)
        stopped = out.wait(r"^rehearse: every agent stopped: estop; ([\d.]+) s after", 5)
        assert float(stopped.group(1)) < 1.0
        out.wait(r"\| running 0/6 \|", 5)  # the relay's own (short) status line says so too
        out.wait(r"^operator: estop from pack estop \(sender 241\) .* acknowledged by 0 1 2 3 4 5$", 5)

        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0, out.text()[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    out.thread.join(timeout=10)
    ended = out.find(r"^rehearse: ended by SIGTERM .*\(pids ([\d ]+): (\d+) of (\d+) gone\)")
    assert ended, out.text()[-2000:]
    pids = [int(p) for p in ended.group(1).split()]
    assert set(board_pids) <= set(pids) and ended.group(2) == ended.group(3)
    assert all(gone(p) for p in pids), [p for p in pids if not gone(p)]
    # the relay talks as `pack relay` does: a short line, warnings on lines of their own, a summary
    lines = out.lines
    short = [ln for ln in lines if SHORT.match(ln)]
    assert len(short) >= 3 and all(len(ln) <= SHORT_MAX for ln in short), short
    assert not any("WARNING" in ln or "missed" in ln for ln in short), short  # not the long line
    assert not any(ln.startswith("mocap ") for ln in lines)  # nor the long line's start
    summary = lines[lines.index(next(ln for ln in lines if ln.startswith("relay summary: "))):]
    assert all(re.search(r"robot %d: \d+ packets sent, \d+ missed, \d+ rejected, estop" % i, "\n".join(summary))
               for i in range(6)), summary
    assert "  operator commands: 3 (in the recording's /pack/operator)" in summary, summary
    assert "  recording: %s" % session in summary, summary
    # ... and the operator's commands are in the session's recording: who pressed what, who acknowledged
    with open(session, "rb") as f:
        ops = [json.loads(m.data) for _, ch, m in make_reader(f).iter_messages() if ch.topic == "/pack/operator"]
    assert [(o["command"], o["tool"], o["acknowledged"]) for o in ops] == [
        (c, "pack %s (sender 241)" % c, [0, 1, 2, 3, 4, 5]) for c in ("arm", "start", "estop")], ops
    print("level %.2f s after start; stopped %.2f s after estop" % (settle_s, float(stopped.group(1))))
