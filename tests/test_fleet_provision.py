"""`pack provision`: the key and the robot configs in a private pack home, never in the repo,
never printed; the configs pass the firmware's own check under CPython and MicroPython."""
import json
import os
import pathlib
import stat
import subprocess
import sys

import pytest

from host.fleet import firmware, home, packfile, provision
from host.fleet.errors import FleetError

ROOT = pathlib.Path(__file__).resolve().parents[1]
KEY = bytes(range(101, 133))  # a known key, to look for on stdout/stderr
PASSWORD = "Tr0ub4dor&3-not-in-logs"

PACK = """
[pack]
name = "lab"
wifi_ssid = "pack-lab"
port = 5800
mode = "onboard"
controller = "toggle"
preset = "lab"
wheel_radius_m = 0.029
base_radius_m = 0.08
motor_pins = [[25, 26], [27, 14], [32, 33]]

[[robot]]
id = 0
address = "127.0.0.10"

[[robot]]
id = 1
motor_invert = [false, true, false]
wheel_offset_rad = 0.1

[[robot]]
id = 5
motor_pins = [[4, 5], [18, 19], [21, 22]]
"""


def pack_cmd(args, env, stdin=subprocess.DEVNULL):
    """`pack ...` as a user runs it: a process, with host/cli.py's parser and error lines."""
    return subprocess.run([sys.executable, "-m", "host.cli"] + args, cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=60, stdin=stdin)


@pytest.fixture
def env(tmp_path):
    e = dict(os.environ, PACK_HOME=str(tmp_path / "home"), PACK_WIFI_PASSWORD=PASSWORD)
    e.pop("PACK_WIFI_SSID", None)
    return e


def write_pack(tmp_path, text=PACK):
    p = tmp_path / "pack.toml"
    p.write_text(text)
    return p


def test_provision_writes_private_checked_configs_and_prints_no_secret(tmp_path, env):
    h = tmp_path / "home"
    h.mkdir(mode=0o755)
    (h / "key.hex").write_text(KEY.hex() + "\n")
    os.chmod(h / "key.hex", 0o600)
    r = pack_cmd(["provision", "--pack", str(write_pack(tmp_path))], env)
    assert r.returncode == 0, r.stderr
    both = r.stdout + r.stderr
    for secret in (PASSWORD, KEY.hex(), KEY.hex().upper(), repr(KEY)):
        assert secret not in both
    assert "key id %s" % home.key_id(KEY) in r.stdout
    assert stat.S_IMODE(h.stat().st_mode) == 0o700  # tightened
    for rid in (0, 1, 5):
        d = h / "robots" / ("pack-%d" % rid)
        for f in (d / "config.json", d / "key.hex"):
            assert stat.S_IMODE(f.stat().st_mode) == 0o600
        for folder in (d, d.parent):
            assert stat.S_IMODE(folder.stat().st_mode) == 0o700
        assert (d / "key.hex").read_text().strip() == KEY.hex()
        cfg = json.loads((d / "config.json").read_text())
        assert cfg["id"] == rid and cfg["_hostname"] == "pack-%d" % rid
        assert cfg["wifi_ssid"] == "pack-lab" and cfg["wifi_password"] == PASSWORD
        assert "key_file" not in cfg  # key.hex beside it, the firmware's default
        got, errors = firmware.fwconfig().load(str(d / "config.json"), firmware.esp32_hal())
        assert errors == [] and got["key"] == KEY
    cfg1 = json.loads((h / "robots/pack-1/config.json").read_text())
    assert cfg1["motor_invert"] == [False, True, False] and cfg1["wheel_offset_rad"] == 0.1
    assert json.loads((h / "robots/pack-5/config.json").read_text())["motor_pins"][0] == [4, 5]
    assert (h / "pack.toml").read_text() == PACK
    # again: the key is kept
    r = pack_cmd(["provision", "--pack", str(write_pack(tmp_path))], env)
    assert r.returncode == 0 and "key: kept" in r.stdout
    assert (h / "key.hex").read_text().strip() == KEY.hex()


def test_new_key_is_random_and_replaces(tmp_path, env):
    p = write_pack(tmp_path)
    assert pack_cmd(["provision", "--pack", str(p)], env).returncode == 0
    h = tmp_path / "home"
    k1 = home.load_key(h / "key.hex")
    r = pack_cmd(["provision", "--pack", str(p), "--new-key"], env)
    assert r.returncode == 0 and "replaced" in r.stdout and "deploy every robot again" in r.stdout
    k2 = home.load_key(h / "key.hex")
    assert len(k1) == len(k2) == 32 and k1 != k2
    assert (h / "robots/pack-0/key.hex").read_text().strip() == k2.hex()
    assert k1.hex() not in r.stdout + r.stderr and k2.hex() not in r.stdout + r.stderr


def test_configs_pass_the_firmware_check_on_micropython(tmp_path, env, micropython):
    exe = micropython
    assert pack_cmd(["provision", "--pack", str(write_pack(tmp_path))], env).returncode == 0
    script = tmp_path / "check.py"
    # the ESP32 HAL's rules (hal_esp32 imports machine, absent on the unix port): REQUIRED and
    # check_pin as in firmware/hal_esp32.py
    script.write_text(
        "import sys\nsys.path[:0] = [%r, %r]\nimport fwconfig\n"
        "class Esp32Rules:\n"
        "    platform = 'esp32'\n    REQUIRED = ('wifi_ssid', 'motor_pins')\n"
        "    CLOCKS = ('realtime',)\n"
        "    def check_pin(self, g):\n"
        "        return 'flash' if 6 <= g <= 11 else 'input only' if g >= 34 else None\n"
        "for rid in (0, 1, 5):\n"
        "    cfg, errors = fwconfig.load(%r %% rid, Esp32Rules())\n"
        "    assert not errors, errors\n"
        "    assert cfg['id'] == rid and len(cfg['key']) == 32\n"
        "    print('ok', rid)\n" % (str(ROOT), str(ROOT / "firmware"),
                                   str(tmp_path / "home/robots/pack-%d/config.json")))
    r = subprocess.run([exe, str(script)], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.split() == ["ok", "0", "ok", "1", "ok", "5"]


def test_refuses_a_pack_home_inside_a_git_work_tree(tmp_path, env):
    inside = ROOT / "out" / "pack-home-should-not-exist"
    e = dict(env, PACK_HOME=str(inside))
    r = pack_cmd(["provision", "--pack", str(write_pack(tmp_path))], e)
    assert r.returncode == 1
    assert r.stderr.startswith("pack: provision: refusing to keep secrets in ")
    assert "inside the git work tree" in r.stderr and len(r.stderr.splitlines()) == 1
    assert not inside.exists()
    other = tmp_path / "repo"
    (other / ".git").mkdir(parents=True)
    with pytest.raises(FleetError, match="git work tree"):
        home.refuse_repo(other / "a" / "b")


def test_password_from_the_environment_or_a_prompt_never_from_the_pack_file(tmp_path, env):
    bad = PACK.replace('wifi_ssid = "pack-lab"', 'wifi_ssid = "pack-lab"\nwifi_password = "x"')
    r = pack_cmd(["provision", "--pack", str(write_pack(tmp_path, bad))], env)
    assert r.returncode == 1
    assert "pack.wifi_password: not allowed here: a secret" in r.stderr
    e = dict(env)
    del e["PACK_WIFI_PASSWORD"]
    r = pack_cmd(["provision", "--pack", str(write_pack(tmp_path))], e)  # stdin: not a terminal
    assert r.returncode == 1
    assert "no WiFi password for 'pack-lab'" in r.stderr and "PACK_WIFI_PASSWORD" in r.stderr
    e = dict(env, PACK_WIFI_SSID="other-net")
    assert pack_cmd(["provision", "--pack", str(write_pack(tmp_path))], e).returncode == 0
    cfg = json.loads((tmp_path / "home/robots/pack-0/config.json").read_text())
    assert cfg["wifi_ssid"] == "other-net"


def test_the_prompt_is_getpass(tmp_path, monkeypatch):
    monkeypatch.setenv("PACK_HOME", str(tmp_path / "home"))
    monkeypatch.delenv("PACK_WIFI_PASSWORD", raising=False)
    monkeypatch.delenv("PACK_WIFI_SSID", raising=False)
    monkeypatch.setattr(sys.stdin, "isatty", lambda: True, raising=False)
    asked = []
    monkeypatch.setattr(provision.getpass, "getpass", lambda prompt: asked.append(prompt)
                        or PASSWORD)
    lines = []
    provision.provision(str(write_pack(tmp_path)), out=lines.append)
    assert len(asked) == 1 and "pack-lab" in asked[0]
    assert PASSWORD not in "\n".join(lines) and "the prompt" in "\n".join(lines)


@pytest.mark.parametrize("change, message", [
    (("motor_pins = [[25, 26], [27, 14], [32, 33]]", "motor_pins = [[25, 26], [27, 14]]"),
     "pack.toml: pack.motor_pins: must be 3 pairs of distinct GPIO numbers"),
    (("id = 5", "id = 6"), "pack.toml: robot[2].id: must be an integer in 0..5, got 6"),
    (("id = 5", "id = 1"), "pack.toml: robot[2].id: robot 1 is given twice"),
    (("wheel_offset_rad = 0.1", "wheel_offset_rad = \"x\""),
     "pack.toml: robot[1].wheel_offset_rad: must be a number, got 'x'"),
    (("mode = \"onboard\"", "mode = \"remote\""),
     "pack.toml: pack.mode: must be one of onboard, offboard, got 'remote'"),
    (("preset = \"lab\"", "prest = \"lab\""), "pack.toml: pack.prest: unknown field (known: "),
    (("address = \"127.0.0.10\"", "address = \"127.0.0.10:99999\""),
     "pack.toml: robot[0].address: must be 'host' or 'host:port' with a port 1..65535"),
    (("address = \"127.0.0.10\"", "address = \"127.0.0.10:5801\""),
     "pack.toml: robot[0].address: port 5801 is not the robot's port 5800"),
    (("[[robot]]\nid = 5\nmotor_pins = [[4, 5], [18, 19], [21, 22]]",
      "[[robot]]\nid = 5\nmotor_pins = [[4, 5], [18, 19], [21, 7]]"),
     "pack.toml: robot 5: motor_pins: GPIO 7 is wired to the SPI flash"),
    (("port = 5800", "port = 5800\nkey_file = \"k.bin\""), "pack.toml: pack.key_file: not allowed"),
    (("id = 5\n", "id = 5\nparams = {trim_tau = 0.1}\n"),
     "pack.toml: robot 5: params: toggle: unknown controller parameter 'trim_tau' (known: "),
    (("id = 5\n", "id = 5\nparams = {k1 = true}\n"),
     "pack.toml: robot[2].params: k1: must be a number, got true"),
    # in [pack], for every robot: named there, once
    (("port = 5800", "port = 5800\nparams = {trim_tau = 0.1}"),
     "pack.toml: pack.params: toggle: unknown controller parameter 'trim_tau' (known: "),
    (("wifi_ssid = \"pack-lab\"", ""), "pack.toml: pack.wifi_ssid: missing"),
    (("[pack]", "[pak]"), "pack.toml: pak: unknown table"),
    (("[pack]", "[pack"), "pack.toml: not valid TOML"),
])
def test_pack_file_errors_are_one_line_naming_the_field(tmp_path, env, change, message):
    write_pack(tmp_path, PACK.replace(*change))
    assert PACK.replace(*change) != PACK
    r = subprocess.run([sys.executable, "-m", "host.cli", "provision", "--pack", "pack.toml"],
                       cwd=tmp_path, env=dict(env, PYTHONPATH=str(ROOT)), capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 1 and r.stdout == ""
    lines = r.stderr.splitlines()
    assert any(ln.startswith("pack: provision: " + message) for ln in lines), r.stderr
    assert all(ln.startswith("pack: provision: ") for ln in lines)
    assert not (tmp_path / "home" / "robots").exists()


def test_pack_file_api(tmp_path):
    p = packfile.load(write_pack(tmp_path))
    assert p.ids() == [0, 1, 5] and p.name == "lab"
    assert p.robot(0)["address"] == ("127.0.0.10", 5800) and p.robot(1)["address"] is None
    assert p.port(5) == 5800
    with pytest.raises(FleetError, match="no robot with id 3"):
        p.robot(3)
    assert packfile.parse_address("h:7", 1) == ("h", 7)
    assert packfile.parse_address("h", 1) == ("h", 1)


def test_the_example_pack_file_provisions(tmp_path, env):
    example = ROOT / "host" / "fleet" / "pack.example.toml"
    r = pack_cmd(["provision", "--pack", str(example)], env)
    assert r.returncode == 0, r.stderr
    assert [ln.split(":")[0] for ln in r.stdout.splitlines() if ln.startswith("robot ")] == [
        "robot %d" % i for i in range(6)]
    assert packfile.load(example).broadcast == ("192.168.4.255", 5800)
