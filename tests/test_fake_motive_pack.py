"""`pack fake-motive PACKFILE` (or --pack FILE): the fake Motive the pack file's relay reads
(host/standin/motive_pack.py). Its world and frame rate from [rehearsal], the bodies named as the
relay names them, where to serve from [mocap]; a world on another preset than the pack file's
refused, naming both. End to end: the real `pack relay --config PACKFILE` reads it on loopback."""
import os
import pathlib
import re
import subprocess
import sys

from tests.test_rehearsal import PASSWORD, Lines, free_udp_ports, pack_text, run

ROOT = pathlib.Path(__file__).resolve().parents[1]


def one_line_error(r):
    assert r.returncode == 1, r.stdout + r.stderr
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1, err
    return err


def test_a_world_on_another_preset_than_the_pack_files_is_refused_naming_both(tmp_path):
    env = dict(os.environ, PACK_HOME=str(tmp_path / "home"))
    path = tmp_path / "pack.toml"
    path.write_text(pack_text(free_udp_ports(6)))  # preset paper-sim
    for args in (["fake-motive", str(path), "--scenario", "lab-balance"],
                 ["fake-motive", "--pack", str(path), "--scenario", "lab-balance"]):
        err = one_line_error(run(args, env))
        assert err.startswith("pack: fake-motive: %s: --scenario 'lab-balance': the world 'lab-balance' is built "
                              "on preset 'lab' (edges 0.350 m), the pack file's robots and relay run preset "
                              "'paper-sim'" % path), err
    path.write_text(pack_text(free_udp_ports(6), preset="lab", extra='[rehearsal]\nscenario = "balance"\n'))
    err = one_line_error(run(["fake-motive", str(path)], env))
    assert "rehearsal.scenario 'balance': the world 'balance' is built on preset 'paper-sim'" in err, err
    assert "the pack file's robots and relay run preset 'lab'" in err, err


def test_what_is_not_a_pack_file_for_a_fake_motive(tmp_path):
    env = dict(os.environ, PACK_HOME=str(tmp_path / "home"))
    relay_toml = tmp_path / "relay.toml"
    relay_toml.write_text('[pack]\npreset = "paper-sim"\n[load]\ncorners = ["a", "b", "c"]\n' + "".join(
        '[[robots]]\nid = %d\nbody = "robot%d"\naddress = "127.0.0.1"\nport = %d\n' % (i, i, 5810 + i)
        for i in range(6)))
    err = one_line_error(run(["fake-motive", str(relay_toml)], env))
    assert "relay.toml: this is a relay config, not a pack file: give the pack file" in err, err
    path = tmp_path / "pack.toml"
    path.write_text(pack_text(free_udp_ports(6)).replace('server_ip = "127.0.0.1"\nmulticast = false\n',
                                                         'source = "sim"\n'))
    err = one_line_error(run(["fake-motive", str(path)], env))
    assert "mocap.source is 'sim': the pack file's relay reads no NatNet server" in err, err
    err = one_line_error(run(["fake-motive", str(path), "--pack", str(relay_toml)], env))
    assert "two pack files, %s and --pack %s: give one" % (path, relay_toml) in err, err


def test_the_pack_files_relay_reads_the_pack_files_fake_motive(tmp_path):
    env = dict(os.environ, PACK_HOME=str(tmp_path / "home"), PACK_WIFI_PASSWORD=PASSWORD)
    command, = free_udp_ports(1)
    path = tmp_path / "pack.toml"
    path.write_text(pack_text(free_udp_ports(6), robot_extra={2: 'body = "rb2"\n'}, extra=(
        'command_port = %d\n[rehearsal]\nmocap_hz = 50\n' % command)))
    assert run(["provision", "--pack", str(path)], env, timeout=60).returncode == 0
    fake = subprocess.Popen([sys.executable, "-u", "-m", "host.cli", "fake-motive", str(path), "--duration-s", "30"],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out = Lines(fake)
    try:
        first = out.wait(r"^fake-motive: .*", 30).group(0)
        assert first.startswith("fake-motive: balance (preset paper-sim, from %s) (" % path), first
        assert ", 50 Hz, command 127.0.0.1:%d, frames by unicast, for 30 s" % command in first, first
        bodies = out.wait(r"^  bodies, as the pack file's relay names them: (.*)", 5).group(1)
        assert bodies == "robot0 robot1 rb2 robot3 robot4 robot5 (robots), corner0 corner1 corner2 (load corners)"
        r = run(["relay", "--config", str(path), "--no-advertise", "--bind", "127.0.0.1", "--duration-s", "2"], env)
        assert r.returncode == 0, r.stdout + r.stderr
        frames = int(re.search(r"^relay summary: [\d.]+ s, (\d+) mocap frames", r.stdout, re.M).group(1))
        assert frames >= 40, r.stdout  # 50 Hz for 2 s, less the connect
        assert "not among the bodies" not in r.stdout, r.stdout  # every name the relay looks for is served
    finally:
        fake.terminate()
        fake.wait(timeout=10)
