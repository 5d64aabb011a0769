"""What a lab user meets when something is wrong: a mis-named mocap body is named on the status
line, a bad [mocap] option or address is one line naming the field, the relay's key is the one
`pack provision` made (and refused when others can read it), stale robot folders go, a bad
fake-motive option is one line, and a recording that is offboard, cut short or corrupt is
replayed or refused with a plain message."""
import argparse
import os
import pathlib
import re
import shutil
import socket

import pytest

from host.relay import packconfig, relay as rl
from host.cli import main as pack_main
from host.fleet import commands, deploy, home, provision
from host.fleet.errors import FleetError
from host.fleet.link import Link
from host.relay.mocap import RigidBody
from shared_algo import wire
from test_relay import CONFIG, KEY, Capture, decoded, make_cfg, snapshot, start

ROBOTS = "".join('[[robots]]\nid = %d\nbody = "robot%d"\naddress = "127.0.0.1"\nport = %d\n' % (i, i, 6000 + i)
                 for i in range(6))


def cfg_with(tmp_path, old, new, text=None):
    """make_cfg's config with one piece of text replaced (a mis-named body, an option ...)."""
    key = tmp_path / "pack.key"
    key.write_text(KEY.hex())
    key.chmod(0o600)
    text = text or CONFIG.format(mode="onboard", key=key, robots=ROBOTS)
    assert old in text
    p = tmp_path / "r.toml"
    p.write_text(text.replace(old, new, 1))
    return p


def status_after(r, snaps, names=None):
    for s in snaps:
        if names is not None:
            r.set_streamed(names)
        r.on_snapshot(s)
    return rl.status_line(r.status())


STREAMED = ["robot%d" % i for i in range(6)] + ["c0", "c1", "c2", "box"]


# ---- 1-3: a configured body the mocap does not stream --------------------------------------
@pytest.mark.parametrize("names", [STREAMED, None])  # from the model definitions / the frames seen
def test_a_misnamed_robot_body_is_named_and_the_robot_kept_stopped(tmp_path, names):
    cfg = packconfig.load(cfg_with(tmp_path, 'body = "robot0"', 'body = "robot_0"'))
    ax, ay, hd, nodes = start()
    cap = Capture()
    r = rl.Relay(cfg, KEY, sock=cap)
    line = status_after(r, [snapshot(ax, ay, hd, nodes)] * 3, names)
    assert ("WARNING: robots[0].body = 'robot_0' is not among the bodies the mocap streams (box, c0, c1, c2, "
            "robot0, robot1, robot2, robot3, robot4, robot5): robot 0 is kept stopped (did you mean 'robot0'?)"
            in line), line
    assert "r0  0Hz tel - stopped" in line
    assert [k for k, _ in decoded(cap, 6000)] == [wire.COMMAND]  # a stop, never a measurement
    assert all(wire.MEASUREMENT in [k for k, _ in decoded(cap, 6000 + i)] for i in range(1, 6))
    assert line.count("robot_0") == 1  # the stop is not said twice
    # the warning holds on every status line while the body is missing
    assert "robots[0].body = 'robot_0'" in status_after(r, [snapshot(ax, ay, hd, nodes)], names)


def test_a_misnamed_obstacle_body_is_named(tmp_path):
    text = CONFIG.format(mode="onboard", key="K", robots=ROBOTS) + '[[obstacles]]\nbody = "Obstacle1"\nradius_m = 0.3\n'
    cfg = packconfig.load(cfg_with(tmp_path, 'key_file = "K"', 'key_file = "%s"' % (tmp_path / "pack.key"), text))
    cfg.route = "planned"
    ax, ay, hd, nodes = start()
    r = rl.Relay(cfg, KEY, sock=Capture())
    line = status_after(r, [snapshot(ax, ay, hd, nodes)], STREAMED)
    assert ("WARNING: obstacles[1].body = 'Obstacle1' is not among the bodies the mocap streams (box, c0, "
            in line and "it is not avoided nor routed round" in line), line
    assert "obstacles[0]" not in line


def test_a_misnamed_load_corner_stops_the_pack_naming_it(tmp_path):
    cfg = packconfig.load(cfg_with(tmp_path, '"c2"]', '"Corner2"]'))
    ax, ay, hd, nodes = start()
    cap = Capture()
    r = rl.Relay(cfg, KEY, sock=cap)
    line = status_after(r, [snapshot(ax, ay, hd, nodes)], STREAMED)
    assert "STOPPED: load.corners[2] = 'Corner2' is not among the bodies the mocap streams (" in line, line
    assert "robot5): the pack is kept stopped" in line and line.count("Corner2") == 1
    assert "lost tracking" not in line
    assert all(k == wire.COMMAND for i in range(6) for k, _ in decoded(cap, 6000 + i))


def test_what_happened_between_status_lines_is_on_the_next_one(tmp_path):
    cfg = make_cfg(tmp_path)
    ax, ay, hd, nodes = start()

    class Failing(Capture):
        def sendto(self, data, addr):
            if addr[1] == 6002:
                raise OSError(101, "Network is unreachable")
            super().sendto(data, addr)

    clock = [0.0]
    r = rl.Relay(cfg, KEY, sock=Failing(), now=lambda: clock[0])
    r.on_snapshot(snapshot(ax, ay, hd, nodes, lost=("robot3",)))
    clock[0] += 0.01
    r.on_snapshot(snapshot(ax, ay, hd, nodes))
    line = rl.status_line(r.status())
    assert "WARNING: robot 3 stopped: its rigid body 'robot3' lost tracking" in line, line
    assert "WARNING: robot 2: send to 127.0.0.1:6002 failed: [Errno 101] Network is unreachable (2 times)" in line
    assert "robot 3 stopped" not in rl.status_line(r.status())  # said once
    assert any(w.startswith("robot 3 stopped") for w in r.warnings)  # and kept in the log


def test_pack_relay_names_a_misnamed_body_against_a_fake_motive(tmp_path, capsys):
    """The user's view: `pack relay` against (fake) Motive, whose model definitions name the
    bodies it streams."""
    from host.standin import motive_world
    from sim_harness import runner, scenario
    from host.standin.fake_motive import FakeMotive
    run = runner.run(scenario.load("balance"), horizon_s=1.0)
    with FakeMotive(motive_world.trace_bodies_fn(run), version=(4, 1), rate_hz=120, command_port=0,
                    data_port=0, multicast=False) as fake:
        text = CONFIG.format(mode="onboard", key=tmp_path / "pack.key", robots=ROBOTS).replace(
            'server_ip = "127.0.0.1"', 'server_ip = "127.0.0.1"\ncommand_port = %d\nmulticast = false'
            % fake.command_port).replace('["c0", "c1", "c2"]', '["corner0", "corner1", "corner2"]')
        text = text.replace('[[obstacles]]\nbody = "box"\nradius_m = 0.1\n', "")
        p = cfg_with(tmp_path, 'body = "robot0"', 'body = "robot_0"', text)
        rc = pack_main(["relay", "--config", str(p), "--duration-s", "1.2", "--bind", "127.0.0.1",
                        "--no-advertise", "--verbose"])
    out = capsys.readouterr().out
    assert rc == 0
    status = [ln for ln in out.splitlines() if ln.startswith("mocap")]
    assert status and all("WARNING: robots[0].body = 'robot_0' is not among the bodies the mocap streams "
                          "(corner0, corner1, corner2, robot0, robot1" in ln for ln in status), out


# ---- 4, 11: the relay's key ---------------------------------------------------------------------
def test_the_default_key_is_the_provisioned_one(tmp_path, monkeypatch):
    monkeypatch.setenv("PACK_HOME", str(tmp_path / "home"))
    p = cfg_with(tmp_path, 'key_file = "%s"\n' % (tmp_path / "pack.key"), "")
    cfg = packconfig.load(p)
    with pytest.raises(packconfig.PackConfigError) as e:
        cfg.key()
    msg = str(e.value)
    assert msg.startswith("%s: pack.key_file: cannot read %s" % (p, tmp_path / "home" / "key.hex"))
    assert "run `pack provision --pack pack.toml`" in msg and "pack.key " not in msg and "\n" not in msg
    key = home.create_key(home.ensure_home() / "key.hex")
    assert cfg.key() == key


def test_an_all_zero_key_is_refused_naming_the_file(tmp_path):
    p = cfg_with(tmp_path, "x", "x")
    (tmp_path / "pack.key").write_text("00" * 32 + "\n")
    with pytest.raises(packconfig.PackConfigError) as e:
        packconfig.load(p).key()
    assert str(e.value) == "%s: pack.key_file: %s is all zeros, not a key: run `pack provision`" % (
        p, tmp_path / "pack.key")


def test_a_key_others_can_read_is_refused(tmp_path):
    import tempfile
    shared = pathlib.Path(tempfile.mkdtemp(prefix="lab-errors-", dir="/tmp"))  # /tmp: others pass through
    try:
        key = shared / "k.hex"
        key.write_text(KEY.hex())
        key.chmod(0o644)
        shared.chmod(0o755)
        p = cfg_with(tmp_path, 'key_file = "%s"' % (tmp_path / "pack.key"), 'key_file = "%s"' % key)
        with pytest.raises(packconfig.PackConfigError) as e:
            packconfig.load(p).key()
        assert str(e.value) == ("%s: pack.key_file: %s is readable by others (mode 0644): chmod 600 %s"
                                % (p, key, key))
        shared.chmod(0o700)  # a folder only its owner enters: nobody else reaches the file
        assert packconfig.load(p).key() == KEY
        shared.chmod(0o755)
        key.chmod(0o600)
        assert packconfig.load(p).key() == KEY
        # the pack commands' key (home.load_key) by the same rule: refused, then reachable only by
        # its owner, then private itself
        key.chmod(0o644)
        with pytest.raises(FleetError, match=r"k.hex is readable by others \(mode 0644\)"):
            home.load_key(key)
        shared.chmod(0o700)
        assert home.load_key(key) == KEY
    finally:
        shutil.rmtree(shared)


# ---- 7: [mocap] and robot addresses ---------------------------------------------------------------
@pytest.mark.parametrize("option, message", [
    ('command_port = "abc"', "mocap.command_port: must be an integer in 1..65535, got 'abc'"),
    ("command_port = -5", "mocap.command_port: must be an integer in 1..65535, got -5"),
    ("data_port = 99999", "mocap.data_port: must be an integer in 1..65535, got 99999"),
    ("multicsat = true", "mocap.multicsat: unknown option for source 'natnet' (known: source, app_name,"),
    ("server_ip = 5", "mocap.server_ip: expected an IPv4 address or a hostname, got 5"),
    ('up_axis = "x"', "mocap.up_axis: must be 'y' or 'z', got 'x'"),
    ('multicast = "yes"', "mocap.multicast: must be true or false, got 'yes'"),
    ('multicast_group = "1.2.3.4"', "mocap.multicast_group: must be a multicast IPv4 address"),
    ('local_ip = "10.0.0.300"', "mocap.local_ip: must be an IPv4 address (four numbers 0..255), got '10.0.0.300'"),
])
def test_a_bad_mocap_option_is_one_line_naming_it(tmp_path, capsys, option, message):
    text = CONFIG.format(mode="onboard", key=tmp_path / "pack.key", robots=ROBOTS).replace(
        'server_ip = "127.0.0.1"\n', "" if option.startswith("server_ip") else 'server_ip = "127.0.0.1"\n')
    p = cfg_with(tmp_path, 'source = "natnet"\n', 'source = "natnet"\n%s\n' % option, text)
    with pytest.raises(packconfig.PackConfigError) as e:
        packconfig.load(p)
    assert str(e.value).startswith("%s: %s" % (p, message)) and "\n" not in str(e.value)
    assert pack_main(["relay", "--config", str(p), "--duration-s", "0.1", "--no-advertise"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("pack: relay: %s: %s" % (p, message)) and err.count("\n") == 1


def test_an_unknown_source_and_a_replay_without_path(tmp_path):
    p = cfg_with(tmp_path, 'source = "natnet"', 'source = "vicon"')
    with pytest.raises(packconfig.PackConfigError, match=r"r.toml: mocap.source: unknown mocap source 'vicon' "
                       r"\(known: motioncapture, natnet, pcapng, replay, sim\)"):
        packconfig.load(p)
    p = cfg_with(tmp_path, 'source = "natnet"\nserver_ip = "127.0.0.1"', 'source = "replay"')
    with pytest.raises(packconfig.PackConfigError, match=r"mocap.path: missing \(source 'replay' needs it\)"):
        packconfig.load(p)


def test_robot_addresses(tmp_path):
    p = cfg_with(tmp_path, 'address = "127.0.0.1"', 'address = "127.0.0.256"')
    with pytest.raises(packconfig.PackConfigError) as e:
        packconfig.load(p)
    assert str(e.value) == "%s: robots[0].address: '127.0.0.256' is not an IPv4 address (four numbers 0..255)" % p
    p = cfg_with(tmp_path, 'id = 2\nbody = "robot2"\naddress = "127.0.0.1"', 'id = 2\nbody = "robot2"\naddress = "pack-2.invalid"')
    cfg = packconfig.load(p)

    def resolve(host):
        if host.endswith(".invalid"):
            raise socket.gaierror(-2, "Name or service not known")
        return host

    with pytest.raises(OSError) as e:  # host/cli.py: "cannot resolve a robot address: <this>"
        rl.Relay(cfg, KEY, sock=Capture(), resolve=resolve)
    assert str(e.value) == "%s: robots[2].address: cannot resolve 'pack-2.invalid' (Name or service not known)" % p


# ---- 5, 6: provision and the fleet commands -------------------------------------------------------
PACK = '[pack]\nwifi_ssid = "pack-lab"\nmotor_pins = [[25, 26], [27, 14], [32, 33]]\n%s' + "".join(
    "[[robot]]\nid = %d\n" % i for i in range(2, 6))


@pytest.fixture
def pack_home(tmp_path, monkeypatch):
    monkeypatch.setenv("PACK_HOME", str(tmp_path / "home"))
    monkeypatch.setenv("PACK_WIFI_PASSWORD", "old-secret")
    monkeypatch.delenv("PACK_WIFI_SSID", raising=False)
    return tmp_path / "home"


@pytest.mark.parametrize("text, message", [
    ('broadcast = "192.168.4.300"\n[[robot]]\nid = 0\n[[robot]]\nid = 1\n',
     "pack.broadcast: '192.168.4.300' is not an IPv4 address (four numbers 0..255)"),
    ('[[robot]]\nid = 0\naddress = "192.168.4.256"\n[[robot]]\nid = 1\n',
     "robot[0].address: '192.168.4.256' is not an IPv4 address (four numbers 0..255)"),
    ('[[robot]]\nid = 0\n[[robot]]\nid = 1\naddress = "not an ip"\n',
     "robot[1].address: 'not an ip' is not an IPv4 address or a hostname"),
    ('broadcast = "lab-net"\n[[robot]]\nid = 0\n[[robot]]\nid = 1\n',
     "pack.broadcast: must be an IPv4 address (four numbers 0..255), got 'lab-net'"),
])
def test_provision_refuses_a_bad_address_naming_it(tmp_path, pack_home, text, message):
    p = tmp_path / "pack.toml"
    p.write_text(PACK % text)
    with pytest.raises(FleetError) as e:
        provision.provision(str(p), out=[].append)
    assert str(e.value).startswith("%s: %s" % (p, message)) and "\n" not in str(e.value)
    assert not pack_home.exists()  # nothing written


def test_commands_say_an_address_could_not_be_resolved_not_no_ack(tmp_path, pack_home, monkeypatch):
    real = socket.gethostbyname

    def resolve(host):
        if host.endswith(".invalid"):
            raise socket.gaierror(-2, "Name or service not known")
        return real(host)

    monkeypatch.setattr(socket, "gethostbyname", resolve)
    home.create_key(home.ensure_home() / "key.hex")
    p = tmp_path / "pack.toml"
    p.write_text(PACK % '[[robot]]\nid = 0\naddress = "pack-0.invalid"\n[[robot]]\nid = 1\naddress = "127.0.0.1"\n')
    lines = []
    with pytest.raises(FleetError) as e:
        commands.send("estop", str(p), only=[0, 1], deadline_s=0.2, bind=("127.0.0.1", 0), out=lines.append)
    assert re.search(r"robot 0  pack-0.invalid:5800 +NOT SENT: cannot resolve 'pack-0.invalid' \(Name or service "
                     r"not known\)", "\n".join(lines)), lines
    assert not any("robot 0" in ln and "NO ACK" in ln for ln in lines)
    assert e.value.lines[0] == "robot 0: cannot resolve 'pack-0.invalid' (Name or service not known)"
    assert e.value.lines[-1] == "robots 0 1 did not acknowledge: stop them by hand (power switch)"
    with pytest.raises(FleetError) as e:
        commands.send("arm", str(p), only=[0], deadline_s=0.2, bind=("127.0.0.1", 0), out=lines.append)
    assert str(e.value).startswith("robot 0: cannot resolve 'pack-0.invalid'") and "no acknowledgement" not in str(e.value)
    with Link(bytes(range(1, 33)), ("127.0.0.1", 0)) as ln:
        acks = ln.command({0: ("pack-0.invalid", 5800)}, wire.PING, deadline_s=0.05)
    assert acks[0].sends == 0 and acks[0].result is None and "cannot resolve" in acks[0].error


def test_reprovisioning_with_fewer_robots_removes_the_stale_ones(tmp_path, pack_home):
    p = tmp_path / "pack.toml"
    p.write_text(PACK % "[[robot]]\nid = 0\n[[robot]]\nid = 1\n")
    provision.provision(str(p), out=[].append)
    assert sorted(d.name for d in (pack_home / "robots").iterdir()) == ["pack-%d" % i for i in range(6)]
    p.write_text('[pack]\nwifi_ssid = "pack-lab"\nmotor_pins = [[25, 26], [27, 14], [32, 33]]\n'
                 "[[robot]]\nid = 0\n[[robot]]\nid = 1\n[[robot]]\nid = 2\n")
    os.environ["PACK_WIFI_PASSWORD"] = "new-secret"  # restored by the fixture's monkeypatch
    out = []
    provision.provision(str(p), out=out.append)
    assert sorted(d.name for d in (pack_home / "robots").iterdir()) == ["pack-0", "pack-1", "pack-2"]
    assert "robot 4: not in %s: removed %s" % (p, pack_home / "robots" / "pack-4") in out
    assert not any("old-secret" in f.read_text() for f in (pack_home / "robots").rglob("*") if f.is_file())
    with pytest.raises(FleetError) as e:  # before any board is touched
        deploy.robot_files(4)
    assert str(e.value).startswith("no robot 4 in the provisioned pack %s (robots 0 1 2)" % (pack_home / "pack.toml"))
    assert deploy.robot_files(2)[2] == "new-secret"


# ---- 8: fake-motive options -------------------------------------------------------------------
@pytest.mark.parametrize("args, message", [
    (["--rate-hz", "0"], "--rate-hz: must be a number in (0, 10000], got '0'"),
    (["--rate-hz", "-5"], "--rate-hz: must be a number in (0, 10000], got '-5'"),
    (["--command-port", "70000"], "--command-port: must be a UDP port 0..65535 (0: any free one), got '70000'"),
    (["--data-port", "x"], "--data-port: must be a UDP port 0..65535 (0: any free one), got 'x'"),
    (["--multicast-group", "1.2.3.4"], "--multicast-group: must be a multicast IPv4 address (224.0.0.0 to "
                                       "239.255.255.255), got '1.2.3.4'"),
])
def test_a_bad_fake_motive_option_is_one_line(capsys, args, message):
    from host.standin import fake_motive
    for run in (fake_motive.main, lambda a: pack_main(["fake-motive"] + a)):
        try:
            rc = run(args)
        except SystemExit as e:
            rc = e.code
        assert rc == 1
        err = capsys.readouterr().err
        assert err == "pack: fake-motive: %s\n" % message


# ---- 9, 10: replays ---------------------------------------------------------------------------------
def replay_args(*argv):
    from host.relay import replay as rp
    p = argparse.ArgumentParser()
    rp.add_replay(p)
    return p.parse_args([str(a) for a in argv])


def record(tmp_path, name, mode="onboard", frames=240, chunk_size=None):
    """A recorded session (test_replay's), optionally in small chunks."""
    import test_replay
    from host.relay import recording
    path = tmp_path / name
    if chunk_size is None:
        test_replay.record_session(tmp_path, path, mode=mode, frames=frames, gap_at=None, rate_hz=1000.0)
        return path
    real = recording.Recorder

    def small(*a, **k):
        k.setdefault("chunk_size", chunk_size)
        return real(*a, **k)

    test_replay.Recorder = small
    try:
        test_replay.record_session(tmp_path, path, mode=mode, frames=frames, gap_at=None, rate_hz=1000.0)
    finally:
        test_replay.Recorder = real
    return path


def test_an_offboard_recording_replays_offboard(tmp_path, capsys):
    from host.relay import replay as rp
    off = record(tmp_path, "off.mcap", mode="offboard")
    onboard = tmp_path / "on"
    onboard.mkdir()
    make_cfg(onboard, "onboard")
    assert rp.do_replay(replay_args(off, "--config", onboard / "pack.toml", "--speed", "0", "--quiet", "--check")) == 0
    out = capsys.readouterr().out
    assert "through the relay (offboard mode" in out and "0 different, 0 missing, 0 extra" in out
    assert ("note: the recording was made in offboard mode (pack relay --offboard): replayed offboard, not as "
            "the config's onboard") in out
    assert "differs from the recorded one in: mode" not in out


def test_a_truncated_recording_is_compared_over_what_it_holds(tmp_path, capsys):
    from host.relay import replay as rp
    full = record(tmp_path, "s.mcap", frames=240, chunk_size=2048)
    cut = tmp_path / "cut.mcap"
    data = full.read_bytes()
    cut.write_bytes(data[:len(data) // 2])
    assert rp.do_replay(replay_args(cut, "--config", tmp_path / "pack.toml", "--speed", "0", "--quiet",
                                    "--check")) == 0
    out = capsys.readouterr().out
    k = int(out.split("compared the first ")[1].split()[0])
    assert 20 < k < 240 and "0 different, 0 missing, 0 extra" in out and "extra packet" not in out, out
    assert ("note: the recording ends early at byte %d (truncated; complete up to byte " % (len(data) // 2)) in out
    assert "EndOfFile" not in out


def test_a_corrupt_recording_is_named_with_the_byte(tmp_path):
    from host.relay import replay as rp
    from host.cli import PackError
    good = record(tmp_path, "s.mcap", frames=120)
    data = bytearray(good.read_bytes())
    pos = 8  # past the magic: records (opcode, length, content) up to the first chunk
    while data[pos] != 0x06:
        pos += 9 + int.from_bytes(data[pos + 1:pos + 9], "little")
    for i in range(pos + 80, pos + 120):
        data[i] ^= 0x5A
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    for through in (["--through", "relay", "--config", tmp_path / "pack.toml"], ["--through", "sim"]):
        with pytest.raises(PackError) as e:
            rp.do_replay(replay_args(bad, *through, "--speed", "0", "--quiet"))
        msg = str(e.value)
        assert msg.startswith("%s: corrupt MCAP (chunk at byte %d: " % (bad, pos)), msg
        assert ("decompression failed" in msg or "CRC mismatch" in msg) and "\n" not in msg


def test_replay_messages_and_output_paths(tmp_path):
    from host.relay import replay as rp
    from host.cli import PackError
    from host.relay.recording import Recorder
    empty = tmp_path / "empty.mcap"
    Recorder(empty).close()
    make_cfg(tmp_path)
    with pytest.raises(PackError) as e:
        rp.do_replay(replay_args(empty, "--config", tmp_path / "pack.toml", "--speed", "0"))
    assert str(e.value) == "%s has no /mocap/frame messages" % empty  # no "replay: " in front
    path = record(tmp_path, "s.mcap", frames=60)
    missing = tmp_path / "no" / "such" / "x.json"
    with pytest.raises(PackError, match=r"^--json .*x.json: no folder .*/no/such \(make it first\)$"):
        rp.do_replay(replay_args(path, "--config", tmp_path / "pack.toml", "--json", missing))
    assert not (tmp_path / "no").exists()
    with pytest.raises(PackError, match=r"^--json .*: is a folder; give a file name \(.*/replay.json\)$"):
        rp.do_replay(replay_args(path, "--config", tmp_path / "pack.toml", "--json", tmp_path))
    with pytest.raises(PackError, match=r"^--check: only with --through relay"):
        rp.do_replay(replay_args(path, "--through", "sim", "--check"))
    assert rp.do_replay(replay_args(path, "--config", tmp_path / "pack.toml", "--speed", "0", "--quiet",
                                    "--json", tmp_path / "x.json")) == 0
    assert (tmp_path / "x.json").exists()


def test_a_packet_capture_given_to_replay_points_to_the_pcapng_source(tmp_path):
    from host.relay import replay as rp
    from host.cli import PackError
    from natnet_testdata import natnet_testdata
    cap = natnet_testdata() / "motive-2.1-natnet-3.0" / "traffic.pcapng"
    with pytest.raises(PackError) as e:
        rp.do_replay(replay_args(cap, "--through", "sim"))
    assert str(e.value) == ("%s is a packet capture (pcapng), not a relay recording (MCAP): play it to "
                            "the relay as its mocap, [mocap] source = \"pcapng\", path = \"%s\" "
                            "(docs/LAB.md)" % (cap, cap))


def test_natnet_source_names_the_bodies_of_its_model_definitions():
    from host.relay.mocap import NatNetSource
    from host.standin.fake_motive import FakeMotive
    bodies = lambda t: [(1, "robot0", (0.0, 0.0, 0.0), (0, 0, 0, 1)), (2, "box", (1.0, 0.0, 0.0), (0, 0, 0, 1))]  # noqa: E731
    with FakeMotive(bodies, version=(4, 1), rate_hz=100, command_port=0, data_port=0, multicast=False) as fake:
        src = NatNetSource("127.0.0.1", command_port=fake.command_port, multicast=False)
        assert src.body_names() is None
        src.open()
        try:
            assert src.body_names() == {"robot0", "box"}
            assert src.body_names() is src.body_names()  # cached: asked once per frame
        finally:
            src.close()
    assert RigidBody  # (imported for the snapshots above)


# ---- a robot that has gone silent, or runs the other mode ------------------------------------
def _run_relay_with_telemetry(tmp_path, relay_mode, robot_mode_of, silent_after=None, seconds=2.0,
                              missed_of=lambda i, k: 0, state_of=lambda i: 2, received_of=lambda i, k: k):
    """Drive a relay (fake clock, 100 Hz frames) whose robots answer with telemetry in their own
    mode; robot k falls silent after silent_after[k] seconds; robot i's telemetry at tick k
    reports received_of(i, k) received (the relay sends one packet a tick) and missed_of(i, k)
    missed. Returns the last status line."""
    cfg = packconfig.load(cfg_with(tmp_path, 'mode = "onboard"', 'mode = "%s"' % relay_mode))
    ax, ay, hd, nodes = start()
    clock = [0.0]
    r = rl.Relay(cfg, KEY, sock=Capture(), now=lambda: clock[0])
    robots = [wire.Sender(KEY, i) for i in range(6)]
    silent_after = silent_after or {}
    line = None
    for k in range(int(seconds * 100)):
        clock[0] += 0.01
        r.on_snapshot(snapshot(ax, ay, hd, nodes, t=clock[0]))
        for i in range(6):
            if clock[0] < silent_after.get(i, 1e9) and k % 5 == 0:
                mode = wire.MODE_NAMES.index(robot_mode_of(i))
                r.on_datagram(bytes(robots[i].telemetry(wire.HOST, state_of(i), mode, (0.0, 0.0, 0.0), 1,
                                                        received_of(i, k), 0,
                                                        missed_of(i, k), 0, (1, 0, 0), 40000, 800, 0,
                                                        to=r.tx.nonce)))
        if k % 100 == 99:
            line = rl.status_line(r.status(1.0))
    return line


def test_a_robot_that_goes_silent_is_warned_of(tmp_path):
    line = _run_relay_with_telemetry(tmp_path, "onboard", lambda i: "onboard", silent_after={4: 0.5})
    assert "WARNING: robot 4: no telemetry for 1.5 s while it is sent 100 packets a second" in line, line
    assert "robot 3:" not in line  # the others answer


def test_a_robot_that_misses_many_packets_is_warned_of(tmp_path):
    # robot 1 receives four in five of the packets sent to it (its telemetry's rx count), robot 2
    # 49 in 50, robot 3 restarted (its counts went back to 0): only robot 1 is warned of; the
    # robots' own missed counts are shown
    def received_of(i, k):
        return {1: k - k // 5, 2: k - k // 50, 3: k if k < 120 else k - 120}.get(i, k)

    def missed_of(i, k):
        return {1: k // 5, 2: k // 50}.get(i, 0)
    line = _run_relay_with_telemetry(tmp_path, "onboard", lambda i: "onboard", seconds=3.0,
                                     missed_of=missed_of, received_of=received_of)
    assert ("WARNING: robot 1: received 80 of the 100 packets sent to it since the last status "
            "(20 % lost: WiFi?)") in line, line
    assert "robot 2: received" not in line and "robot 3: received" not in line
    assert " tel 0.0s missed 59 | r2 " in line and " tel 0.0s missed 5 | r3 " in line, line


def test_a_long_outage_is_a_loss_too(tmp_path):
    # 40 packets in a row lost (more than the 30 `missed` counts): the rx count still shows it
    line = _run_relay_with_telemetry(tmp_path, "onboard", lambda i: "onboard", seconds=2.0,
                                     received_of=lambda i, k: k - 40 if i == 4 and k >= 140 else k)
    assert "WARNING: robot 4: received 60 of the 100 packets sent to it since the last status " \
        "(40 % lost: WiFi?)" in line, line


def test_the_status_line_shows_a_robot_that_does_not_run(tmp_path):
    # the robots' own states, from their telemetry: an estopped or idle robot ignores the relay
    line = _run_relay_with_telemetry(tmp_path, "onboard", lambda i: "onboard",
                                     state_of=lambda i: {1: 4, 3: 0}.get(i, 2))
    assert "| r1 100Hz tel 0.0s [estop] |" in line and "| r3 100Hz tel 0.0s [idle] |" in line, line
    assert "| r0 100Hz tel 0.0s |" in line, line  # running: the normal case, not shown


def test_a_robot_in_the_other_mode_is_warned_of(tmp_path):
    line = _run_relay_with_telemetry(tmp_path, "offboard", lambda i: "offboard" if i != 2 else "onboard")
    assert ("WARNING: robot 2 runs onboard, the relay sends offboard setpoints: it ignores them "
            "(provision it offboard, or run the relay onboard)") in line, line
    assert "robot 1 runs" not in line
