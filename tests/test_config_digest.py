"""Each robot's config digest in its telemetry (issue 18, docs/WIRE.md "Config digest"): the real
firmware on the MicroPython unix port reports the digest the host computes from the pack file,
and `pack relay` refuses a robot deployed otherwise before it sends anything that moves it."""
import os
import pathlib
import subprocess
import sys

import pytest

from host.fleet import firmware, home, packfile
from host.fleet.soak import FirmwareProcess, free_port
from shared_algo import wire

ROOT = pathlib.Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.usefixtures("micropython")  # missing: fails (tests/needs.py)
KEY = bytes(range(7, 39))


def _checked(cfg):
    fw = firmware.fwconfig()
    got, _errors = fw.check(dict(cfg, key_file=""), "config.json", packfile._AnyBoard())
    return got


def test_the_robot_reports_the_digest_the_host_computes_and_each_field_changes_it():
    fw = firmware.fwconfig()
    cfg = {"id": 2, "controller": "trim", "params": {"k1": 0.123, "trim_tau": 0.07},
           "wheel_offset_rad": 0.1, "motor_invert": [True, False, False], "timeout_ms": 300}
    with FirmwareProcess(cfg, key=KEY) as robot:
        tel = robot.hello()
    assert tel is not None, "no telemetry"
    want = fw.digest(_checked(robot.cfg))
    assert tel["digest"] == want, ("%08x on MicroPython, %08x on CPython" % (tel["digest"], want))
    assert tuple(tel["fw"]) == firmware.version()
    # what pack deploy wrote is in it (node, controller, gains, geometry, ...), the secrets not
    seen = {want}
    for k, v in (("id", 3), ("controller", "toggle"), ("params", {"k1": 0.124, "trim_tau": 0.07}),
                 ("preset", "paper-sim"), ("wheel_offset_rad", 0.2), ("mode", "offboard"),
                 ("timeout_ms", 400), ("motor_invert", [False, False, False])):
        d = fw.digest(_checked(dict(robot.cfg, **{k: v})))
        assert d not in seen, k
        seen.add(d)
    for k, v in (("wifi_ssid", "other"), ("wifi_password", "secret"), ("_comment", "x"),
                 ("port", robot.cfg["port"] + 1), ("bind", "127.0.0.2")):  # where it listens: not in it
        assert fw.digest(_checked(dict(robot.cfg, **{k: v}))) == want, k


def _pack_home(tmp_path, ports, params_of_2):
    """A pack home with its key and a pack file of six loopback robots; robot 2's entry given
    params_of_2 (what the pack file says, not what it runs)."""
    env = dict(os.environ, PACK_HOME=str(tmp_path / "home"))
    (tmp_path / "home").mkdir(mode=0o700)
    key_path = tmp_path / "home" / "key.hex"
    key_path.write_text(KEY.hex() + "\n")
    key_path.chmod(0o600)
    text = "[pack]\nname = \"t\"\n"
    for i, port in enumerate(ports):
        text += "[[robot]]\nid = %d\naddress = \"127.0.0.1:%d\"\nport = %d\nbind = \"127.0.0.1\"\n" % (i, port, port)
        if i == 2:
            text += "params = { k1 = %r }\n" % params_of_2
    path = tmp_path / "pack.toml"
    path.write_text(text)
    return env, path


def test_pack_relay_refuses_a_robot_deployed_from_another_pack_file_before_anything_moves(tmp_path):
    ports = [free_port() for _ in range(6)]
    robots = []
    try:
        for i in range(6):  # as deployed: robot 2 with k1 = 0.11, which the pack file now says 0.12
            robots.append(FirmwareProcess({"id": i, "port": ports[i], "bind": "127.0.0.1",
                                           "params": {"k1": 0.11} if i == 2 else {}}, key=KEY))
        env, path = _pack_home(tmp_path, ports, 0.12)
        pack = packfile.load(path)
        r = subprocess.run([sys.executable, "-m", "host.cli", "relay", "--config", str(path), "--no-advertise",
                            "--bind", "127.0.0.1", "--duration-s", "3"], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 1, r.stdout + r.stderr
        err = r.stderr.strip().splitlines()
        assert len(err) == 1, err  # one line, naming both sides and what to do
        got = robots[2].hello()["digest"]
        assert err[0] == ("pack: relay: robot 2 reports config digest %08x, firmware %d.%d.%d (its deployed "
                          "config); the pack file %s says %08x, firmware %d.%d.%d: run `pack provision --pack "
                          "%s`, then `pack deploy --robot-id 2` to that robot"
                          % (got, *firmware.version(), path, packfile.digest(pack, 2), *firmware.version(), path))
        for i in (0, 1, 3, 4, 5):  # the others agree with the pack file
            assert robots[i].hello()["digest"] == packfile.digest(pack, i)
    finally:
        for rb in robots:
            rb.close()


def test_a_mismatch_the_relay_hears_later_stops_the_pack_naming_both(tmp_path):
    from host.relay import packconfig
    from host.relay.relay import Relay
    ports = [free_port() for _ in range(6)]
    env, path = _pack_home(tmp_path, ports, 0.12)
    old = os.environ.get("PACK_HOME")
    os.environ["PACK_HOME"] = env["PACK_HOME"]
    try:
        cfg = packconfig.load(path)
        assert cfg.digests[2] == (packfile.digest(cfg.pack, 2), firmware.version())
        relay = Relay(cfg, cfg.key(), sock=None)
    finally:
        if old is None:
            del os.environ["PACK_HOME"]
        else:
            os.environ["PACK_HOME"] = old
    boot = wire.Sender(KEY, 2, 1)
    fw = firmware.version()
    tel = (0, 0, (0.0, 0.0, 0.0), 0, 1, 0, 0, 0, fw, 40000, 800, 0)
    relay.on_datagram(bytes(boot.telemetry(wire.HOST, *tel, digest=cfg.digests[2][0], to=relay.tx.nonce)))
    assert relay.pack_stop is None
    relay.on_datagram(bytes(boot.telemetry(wire.HOST, *tel, digest=cfg.digests[2][0] ^ 1, to=relay.tx.nonce)))
    assert relay.pack_stop is not None and relay.pack_stop.startswith(
        "robot 2 reports config digest %08x, firmware %d.%d.%d (its deployed config); the pack file %s says %08x"
        % (cfg.digests[2][0] ^ 1, *fw, path, cfg.digests[2][0])), relay.pack_stop
    # a robot of other firmware is refused alike, even with the same digest
    other = Relay(cfg, KEY, sock=None)
    boot = wire.Sender(KEY, 3, 1)
    tel3 = (0, 0, (0.0, 0.0, 0.0), 0, 1, 0, 0, 0, (0, 3, 0), 40000, 800, 0)
    other.on_datagram(bytes(boot.telemetry(wire.HOST, *tel3, digest=cfg.digests[3][0], to=other.tx.nonce)))
    assert "firmware 0.3.0 (its deployed config)" in other.pack_stop and "firmware %d.%d.%d:" % fw in other.pack_stop
