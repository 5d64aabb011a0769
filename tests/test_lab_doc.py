"""docs/LAB.md, run as written (issue 18, "docs that run as written"). Every message LAB.md
quotes (a `backticked` span in its prose that reads as an error or a warning) is read from
LAB.md itself and compared with what the tool prints when that happens, here on loopback with no
robots, or stand-ins for them: so the test fails when the doc or the tool drifts. A quote's
`...` stands for anything, N and K for a number; a case marked loose also lets every number
differ (a timing, an example's figures). A quote no case checks must be listed in NOT_CHECKED
with the reason, so a new quote cannot go unchecked. And every `pack` command LAB.md gives
parses with the real command line, its TOML examples parse, and the pack file of section 1 is
one `pack provision` takes."""
import os
import pathlib
import re
import shutil
import tempfile
import tomllib

import pytest

from host.cli import main as pack_main, parser as pack_parser

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "LAB.md").read_text(encoding="utf-8")
FENCES = re.findall(r"```(\w*)\n(.*?)```", DOC, flags=re.S)
PROSE = re.sub(r"```.*?```", "", DOC, flags=re.S)
QUOTES = [" ".join(q.split()) for q in re.findall(r"`([^`]+)`", PROSE)]  # a line break inside is a space
MESSAGE = re.compile(r"WARNING|STOPPED|NOT SENT|must |refused|cannot|unknown|is not |not among|is outside|corrupt|"
                     r"did not|no way|ends early|holds no|lost|readable by others|not in |Failed|no answer|"
                     r"no reply|no serial port|MemoryError|could not|not a pack file|stopped the pack|built on preset"
                     r"|no telemetry|received \d+ of|is wired to|but the provisioned")
PASSWORD = "w1fi-secret-doc"


def quoted(start):
    """The one message of LAB.md that starts with `start` (the longest, if several do)."""
    found = sorted((q for q in QUOTES if q.startswith(start)), key=len)
    assert found, "docs/LAB.md no longer quotes a message starting %r" % start
    return found[-1]


def pattern(quote, loose=False):
    """The quote as a regex: `...` anything, N and K a number; loose: every number any number."""
    out = []
    for part in re.split(r"(\s*\.\.\.\s*|\bN\b|\bK\b|-?\d+(?:\.\d+)?(?:e[+-]?\d+)?)" if loose
                         else r"(\s*\.\.\.\s*|\bN\b|\bK\b)", quote):
        if part.strip() == "...":
            out.append(".*?")
        elif part in ("N", "K") or (loose and part and re.fullmatch(r"-?\d+(?:\.\d+)?(?:e[+-]?\d+)?", part)):
            out.append(r"-?\d+(?:\.\d+)?(?:e[+-]?\d+)?")
        else:
            out.append(re.escape(part))
    return re.compile("".join(out))


def says(start, text, loose=False):
    """The tool's text holds LAB.md's quote starting with `start`."""
    q = quoted(start)
    flat = " ".join(text.split())
    assert pattern(q, loose).search(flat), "docs/LAB.md quotes\n  %s\nthe tool printed\n  %s" % (q, flat[-3000:])


# ---- the tools, on loopback ----------------------------------------------------------------------
PACK = ('[pack]\nwifi_ssid = "pack-lab"\nmode = "onboard"\ncontroller = "toggle"\npreset = "paper-sim"\n'
        'motor_pins = [[25, 26], [27, 14], [32, 33]]\n%s')


def robots(n=6, extra=None, base=47810):
    return "".join('[[robot]]\nid = %d\naddress = "127.0.0.1"\nport = %d\n%s' % (i, base + i, (extra or {}).get(i, ""))
                   for i in range(n))


@pytest.fixture
def home(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)  # undone after the test, as a case's os.chdir is
    monkeypatch.setenv("PACK_HOME", str(tmp_path / "home"))
    monkeypatch.setenv("PACK_WIFI_PASSWORD", PASSWORD)
    monkeypatch.delenv("PACK_WIFI_SSID", raising=False)
    return tmp_path


def pack(capsys, *args):
    """`pack ARGS` in this process -> stdout + stderr."""
    capsys.readouterr()
    pack_main([str(a) for a in args])
    out = capsys.readouterr()
    return out.out + out.err


def provision_text(capsys, path, text):
    path.write_text(text)
    return pack(capsys, "provision", "--pack", path)


def case_params(home, capsys):
    text = provision_text(capsys, home / "pack.toml", PACK % robots(extra={3: "params = {trim_tau = 0.08}\n"}))
    says("params: toggle: unknown controller parameter 'trim_tau'", text)


def case_motor_pins(home, capsys):
    text = provision_text(capsys, home / "pack.toml", PACK % robots(extra={2: "motor_pins = [[25, 25], [27, 14], [32, 33]]\n"}))
    says("pack.toml: robot[2].motor_pins: must be 3 pairs", text)


def case_gpio(home, capsys):
    text = provision_text(capsys, home / "pack.toml", PACK % robots(extra={1: "motor_pins = [[7, 26], [27, 14], [32, 33]]\n"}))
    says("GPIO 7 is wired", text)


def case_address(home, capsys):
    text = provision_text(capsys, home / "pack.toml", PACK % robots().replace('"127.0.0.1"', '"192.168.4.256"', 1))
    says("robot[0].address: '192.168.4.256'", text)


def case_removed(home, capsys):
    os.chdir(home)  # `pack provision --pack pack.toml`, as LAB.md types it (the home fixture's
    # monkeypatch puts the working folder back)
    provision_text(capsys, home / "pack.toml", PACK % robots())
    five = "".join('[[robot]]\nid = %d\naddress = "127.0.0.1"\nport = %d\n' % (i, 47810 + i) for i in (0, 1, 2, 3, 5))
    (home / "pack.toml").write_text(PACK % five)
    text = pack(capsys, "provision", "--pack", "pack.toml")
    says("robot 4: not in pack.toml: removed", text)


def case_estop_unacknowledged(home, capsys):
    provision_text(capsys, home / "pack.toml", PACK % robots())  # nobody listens at the robots' ports
    text = pack(capsys, "estop", "--pack", home / "pack.toml", "--robot", "4")
    says("pack: estop: robot 4 did not acknowledge", text)


def case_not_sent(home, capsys):
    provision_text(capsys, home / "pack.toml", PACK % robots().replace('"127.0.0.1"', '"pack-0.local"', 1))
    text = pack(capsys, "stop", "--pack", home / "pack.toml", "--robot", "0")  # no mDNS resolver here
    if "cannot resolve 'pack-0.local'" not in text:
        pytest.skip("pack-0.local resolves on this machine")
    says("NOT SENT: cannot resolve 'pack-0.local'", text)


def case_other_mode(home, capsys):
    from host.relay import packconfig
    p = home / "pack.toml"
    p.write_text(PACK % robots(extra={4: 'mode = "offboard"\n'}))
    with pytest.raises(packconfig.PackConfigError) as e:
        packconfig.load(p)
    says("robot 4 runs mode 'offboard'", str(e.value))


def case_trajectory_unreachable(home, capsys):
    """LAB.md's own [[relay.trajectory]] block loads; raised past the rods' reach it is refused."""
    from host.relay import packconfig
    block = [b for lang, b in FENCES if lang == "toml" and b.lstrip().startswith("[[relay.trajectory]]")]
    assert len(block) == 1, "docs/LAB.md's [[relay.trajectory]] example"
    p = home / "lab.toml"
    p.write_text(PACK % robots() + block[0])
    assert [w[0] for w in packconfig.load(p).trajectory] == [1.0, 4.0]
    p.write_text(PACK % robots() + block[0].replace("height_m = 0.19334", "height_m = 0.28"))
    with pytest.raises(packconfig.PackConfigError) as e:
        packconfig.load(p)
    says("lab.toml: relay.trajectory[1]: cannot be reached", str(e.value).replace(str(home) + "/", ""))


RELAY_TOML = '[pack]\npreset = "lab"\n[load]\ncorners = ["a", "b", "c"]\n' + "".join(
    '[[robots]]\nid = %d\nbody = "robot%d"\naddress = "127.0.0.1"\nport = %d\n' % (i, i, 47810 + i) for i in range(6))


def case_old_relay_config_other_preset(home, capsys):
    provision_text(capsys, home / "pack.toml", PACK % robots())
    (home / "relay.toml").write_text(RELAY_TOML)
    text = pack(capsys, "relay", "--config", home / "relay.toml", "--no-advertise", "--duration-s", "0.1")
    says("relay.toml: pack.preset is 'lab', but the provisioned pack file", text)


def case_relay_config_given_to_provision(home, capsys):
    text = provision_text(capsys, home / "relay.toml", RELAY_TOML)
    says("relay.toml: this is a relay config", text)


def case_key_readable(home, capsys):
    from host.relay import packconfig
    shared = pathlib.Path(tempfile.mkdtemp(prefix="lab-doc-", dir="/tmp"))  # others pass through /tmp
    try:
        key = shared / "key.hex"
        key.write_text("ab" * 32)
        key.chmod(0o644)
        shared.chmod(0o755)
        (home / "relay.toml").write_text(RELAY_TOML.replace('preset = "lab"', 'preset = "lab"\nkey_file = "%s"' % key))
        with pytest.raises(packconfig.PackConfigError) as e:
            packconfig.load(home / "relay.toml").key()
        says("pack.key_file: ... is readable by others", str(e.value))
    finally:
        shutil.rmtree(shared)


def case_key_missing(home, capsys):
    (home / "relay.toml").write_text(RELAY_TOML)
    text = pack(capsys, "relay", "--config", home / "relay.toml", "--no-advertise", "--duration-s", "0.1")
    says("pack.key_file: cannot read", text)


def relay_refusal(home, capsys, old, new):
    (home / "relay.toml").write_text(RELAY_TOML.replace(old, new, 1))
    return pack(capsys, "relay", "--config", home / "relay.toml", "--no-advertise", "--duration-s", "0.1")


def case_mocap_port(home, capsys):
    says("mocap.command_port: must be", relay_refusal(home, capsys, "[load]", '[mocap]\ncommand_port = "abc"\n[load]'))


def case_mocap_unknown(home, capsys):
    says("unknown option for source 'natnet'", relay_refusal(home, capsys, "[load]", "[mocap]\ncommand_prot = 1\n[load]"))


def case_room(home, capsys):
    says("relay.toml: pack.room_m: 0", relay_refusal(home, capsys, 'preset = "lab"', 'preset = "lab"\nroom_m = 0'))


def relay_line(tmp_path, old=None, new=None, snaps=None, names=None, clock=None):
    """A Relay (tests/test_relay.py's config, its snapshots) -> its status line after the frames."""
    from test_lab_errors import cfg_with, status_after
    from test_relay import KEY, Capture, snapshot, start
    from host.relay import packconfig, relay as rl
    cfg = packconfig.load(cfg_with(tmp_path, old or "x", new or "x"))
    ax, ay, hd, nodes = start()
    r = rl.Relay(cfg, KEY, sock=Capture(), **({"now": clock} if clock else {}))
    return status_after(r, [snapshot(ax, ay, hd, nodes, **k) for k in (snaps or [{}] * 3)], names)


def case_misnamed_body(home, capsys):
    names = ["corner0", "corner1", "corner2"] + ["robot%d" % i for i in range(6)]
    line = relay_line(home, 'body = "robot0"', 'body = "robot_0"', names=names).replace('"c0", "c1", "c2"', "")
    says("WARNING: robots[0].body = 'robot_0' is not among", line)
    says("WARNING: robots[0].body = ... is not among the bodies the mocap streams", line)


def case_misnamed_corner(home, capsys):
    from test_lab_errors import STREAMED
    says("STOPPED: load.corners[2] = ... is not among", relay_line(home, '"c2"]', '"Corner2"]', names=STREAMED))


def case_lost_tracking(home, capsys):
    says("WARNING: robot 3 stopped: its rigid body 'robot3' lost tracking",
         relay_line(home, snaps=[{"lost": ("robot3",)}, {}]))


def case_outside_room(home, capsys):
    from test_relay import RigidBody, quat_yaw, start
    ax, ay, hd, nodes = start()
    far = {"robot0": RigidBody(1, "robot0", (1e38, -0.2, 0.05), quat_yaw(hd[0]), True, 0.0)}
    says("WARNING: robots[0].body 'robot0': position", relay_line(home, snaps=[{"extra": far}]))


def case_silent_and_lossy_robots(home, capsys):
    from test_lab_errors import _run_relay_with_telemetry
    line = _run_relay_with_telemetry(home, "onboard", lambda i: "onboard", silent_after={4: 0.5})
    says("robot 4: no telemetry for", line, loose=True)
    line = _run_relay_with_telemetry(home, "onboard", lambda i: "onboard", seconds=3.0,
                                     missed_of=lambda i, k: k // 5 if i == 1 else 0,
                                     received_of=lambda i, k: k - k // 5 if i == 1 else k)
    says("robot 1: received 80 of the 100 packets sent to it", line)
    says("WARNING: robot 1: received 80 of the 100 packets", line)
    says("r1 50Hz tel 0.1s missed 59", line, loose=True)


def case_route(home, capsys):
    from shared_algo.params import geometry
    from sim_harness.route import Route, RouteError
    box = [[(-1.0, 1.0), (1.0, 1.0), (1.0, 1.4), (-1.0, 1.4)], [(-1.0, -1.4), (1.0, -1.4), (1.0, -1.0), (-1.0, -1.0)],
           [(1.0, -1.4), (1.4, -1.4), (1.4, 1.4), (1.0, 1.4)], [(-1.4, -1.4), (-1.0, -1.4), (-1.0, 1.4), (-1.4, 1.4)]]
    with pytest.raises(RouteError) as e:
        Route((0.69, -0.04), (3.0, 0.0), [], box, geometry("paper-sim"))
    says("route: no way from", str(e.value), loose=True)


def case_world_preset(home, capsys):
    (home / "rehearse.toml").write_text(PACK % robots())
    text = pack(capsys, "fake-motive", home / "rehearse.toml", "--scenario", "lab-balance")
    says("the world 'lab-balance' is built on preset 'lab'", text)
    says("pack: fake-motive: rehearse.toml: --scenario 'lab-balance'", text.replace(str(home) + "/", ""))


def case_fake_motive_given_a_relay_config(home, capsys):
    (home / "relay.toml").write_text(RELAY_TOML)
    says("this is a relay config, not a pack file", pack(capsys, "fake-motive", home / "relay.toml"))


def case_relay_stopped_the_pack(home, capsys):
    from test_relay import KEY, Capture, RigidBody, snapshot, start
    from host.relay import packconfig, relay as rl
    from host.standin.rehearsal import Watch, World
    from sim_harness.scenario import load
    (home / "pack.toml").write_text(PACK % robots())
    cfg = packconfig.load(home / "pack.toml")
    clock = [0.0]
    r = rl.Relay(cfg, KEY, sock=Capture(), now=lambda: clock[0])
    ax, ay, hd, nodes = start()
    corners = {"corner%d" % j: RigidBody(10 + j, "corner%d" % j, tuple(nodes[j]), (0, 0, 0, 1), True, 0.0)
               for j in range(3)}
    r.on_snapshot(snapshot(ax, ay, hd, nodes, extra=corners))
    clock[0] = 0.2
    r.on_silence()
    said = []
    Watch(World(load("balance"), cfg), r, out=said.append)(0.2)
    says("rehearse: the relay stopped the pack: no mocap frame for 100 ms", "rehearse: " + "\n".join(said))


def case_recordings(home, capsys):
    from test_lab_errors import record, replay_args
    from host.args import PackError
    from host.relay import replay as rp
    full = record(home, "s.mcap", frames=240, chunk_size=2048)
    data = full.read_bytes()
    cut = home / "cut.mcap"
    cut.write_bytes(data[:len(data) // 2])
    capsys.readouterr()
    rp.do_replay(replay_args(cut, "--config", home / "pack.toml", "--speed", "0", "--quiet", "--check"))
    says("note: the recording ends early at byte N", capsys.readouterr().out)
    bad = bytearray(data)
    pos = 8
    while bad[pos] != 0x06:
        pos += 9 + int.from_bytes(bad[pos + 1:pos + 9], "little")
    for i in range(pos + 80, pos + 120):
        bad[i] ^= 0x5A
    (home / "bad.mcap").write_bytes(bytes(bad))
    with pytest.raises(PackError) as e:
        rp.do_replay(replay_args(home / "bad.mcap", "--through", "sim", "--speed", "0", "--quiet"))
    says("FILE: corrupt MCAP (chunk at byte N:", str(e.value).replace(str(home / "bad.mcap"), "FILE"))


def case_stall(home, capsys):
    from test_relay_guard import stall_rig
    g, _r, frame = stall_rig()  # the relay's guard, 50 Hz
    frame(10.0)
    frame(10.31, frames=30)  # 310 ms, frames kept coming
    out = {"warnings": []}
    g.status(out)
    says("WARNING: relay stalled 1 time(s): up to 310 ms", "WARNING: " + "; ".join(out["warnings"]))


def case_capture_cut_or_without_version(home, capsys):
    from natnet_testdata import natnet_testdata
    from test_pcapng_source import opened, write
    from host import natnet as nn
    from host.natnet.pcapng import read_udp
    from host.relay.mocap import make_source
    capture = natnet_testdata() / "motive-2.1-natnet-3.0" / "traffic.pcapng"
    cut = home / "motive.pcapng"
    cut.write_bytes(capture.read_bytes()[:50000])
    capsys.readouterr()
    make_source("pcapng", path=str(cut), speed=0).open().close()
    says("pack: mocap: motive.pcapng ends early", capsys.readouterr().err.replace(str(home) + "/", ""))
    no_info = write(home, [d for d in read_udp(capture) if nn.peek_message_id(d.payload) != nn.NAT_SERVERINFO])
    says("... holds no NAT_SERVERINFO reply from 192.168.1.10", opened(no_info), loose=True)


def case_serial_port(home, capsys):
    text = pack(capsys, "monitor", "--port", "/dev/ttyUSB0")
    if "no serial port /dev/ttyUSB0" not in text and os.path.exists("/dev/ttyUSB0"):
        pytest.skip("this machine has a /dev/ttyUSB0")
    says("no serial port /dev/ttyUSB0", text)


CASES = {  # the start of a quote in LAB.md -> the case that checks it
    "params: toggle: unknown controller parameter": case_params,
    "pack.toml: robot[2].motor_pins": case_motor_pins,
    "GPIO 7 is wired": case_gpio,
    "robot[0].address: '192.168.4.256'": case_address,
    "robot 4: not in pack.toml": case_removed,
    "pack: estop: robot 4 did not acknowledge": case_estop_unacknowledged,
    "NOT SENT: cannot resolve": case_not_sent,
    "robot 4 runs mode 'offboard'": case_other_mode,
    "relay.toml: pack.preset is 'lab'": case_old_relay_config_other_preset,
    "relay.toml: this is a relay config": case_relay_config_given_to_provision,
    "pack.key_file: ... is readable by others": case_key_readable,
    "pack.key_file: cannot read": case_key_missing,
    "mocap.command_port: must be": case_mocap_port,
    "unknown option for source 'natnet'": case_mocap_unknown,
    "relay.toml: pack.room_m": case_room,
    "WARNING: robots[0].body = ": case_misnamed_body,
    "STOPPED: load.corners[2]": case_misnamed_corner,
    "WARNING: robot 3 stopped": case_lost_tracking,
    "WARNING: robots[0].body 'robot0': position": case_outside_room,
    "robot 4: no telemetry": case_silent_and_lossy_robots,
    "robot 1: received 80": case_silent_and_lossy_robots,
    "WARNING: robot 1: received 80": case_silent_and_lossy_robots,
    "route: no way from": case_route,
    "the world 'lab-balance' is built on preset": case_world_preset,
    "pack: fake-motive: rehearse.toml": case_world_preset,
    "rehearse: the relay stopped the pack": case_relay_stopped_the_pack,
    "this is a relay config, not a pack file": case_fake_motive_given_a_relay_config,
    "note: the recording ends early": case_recordings,
    "FILE: corrupt MCAP": case_recordings,
    "no serial port": case_serial_port,
    "WARNING: relay stalled": case_stall,
    "pack: mocap: motive.pcapng ends early": case_capture_cut_or_without_version,
    "... holds no NAT_SERVERINFO": case_capture_cut_or_without_version,
    "lab.toml: relay.trajectory[1]: cannot be reached": case_trajectory_unreachable,
}
NOT_CHECKED = {  # the start of a quote -> why this test does not make it happen (and what does)
    "MemoryError": "a deploy of trim from source onto a small heap: tests/test_fleet_deploy.py (slow here)",
    "esptool ...: Failed to connect": "a board in the wrong boot mode: hardware",
    "could not enter raw REPL": "a board whose app does not answer Ctrl-C: tests/test_fleet_deploy.py",
    "no answer to mDNS": "pack discover's 2 s mDNS wait: tests/test_fleet_discover.py",
    "no reply to the signed ping": "pack discover against a robot of another key: tests/test_fleet_discover.py",
    "WARNING: mocap: refused": "datagrams from other addresses than the server's: tests/test_natnet_hardening.py",
    "rehearse: every agent stopped": "the closed-loop rehearsal: tests/test_rehearsal.py",
    "rehearse: robot 3 console": "the closed-loop rehearsal: tests/test_rehearsal.py",
    "STOPPED: robot 4 reports config digest": "a robot whose deployed config differs, heard after the start: "
                                              "tests/test_config_digest.py",
    "STOPPED: robot 2 answered set_trajectory invalid": "a robot refusing the trajectory three times: "
                                                        "tests/test_relay_trajectory.py",
}
WORDS = {"refused", "STOPPED: ...", "WARNING: ..."}  # quoted as a word or a prefix, not as a message


def test_every_message_lab_md_quotes_is_checked_or_said_why_not():
    messages = [q for q in QUOTES if MESSAGE.search(q)]
    assert len(messages) >= 30, messages  # the reading of LAB.md itself works
    claimed = list(CASES) + list(NOT_CHECKED)
    unclaimed = [q for q in messages if q not in WORDS and not any(q.startswith(c) for c in claimed)]
    assert not unclaimed, "quoted in docs/LAB.md, checked by no case here: %s" % unclaimed
    gone = [c for c in claimed if not any(q.startswith(c) for q in QUOTES)]
    assert not gone, "no longer quoted in docs/LAB.md: %s" % gone


@pytest.mark.parametrize("start", sorted(set(CASES.values()), key=lambda f: f.__name__), ids=lambda f: f.__name__)
def test_the_tool_prints_what_lab_md_quotes(start, home, capsys):
    start(home, capsys)


# ---- its commands and examples ------------------------------------------------------------------
def commands():
    """Every `pack ...` command LAB.md gives: the lines of its sh blocks, and its inline ones."""
    out = []
    for lang, body in FENCES:
        if lang == "sh":
            for line in body.splitlines():
                for part in re.split(r"&&|;", line.split("#")[0]):
                    part = re.sub(r"^\s*\w+='[^']*'\s+", "", part.strip())  # VAR='...' pack ...
                    if part.startswith("pack "):
                        out.append(part)
    return out


def test_every_pack_command_lab_md_gives_parses(capsys):
    """Its sh blocks' commands whole; the ones in its prose (often a part: `pack deploy --resume
    --mpy`) by their command and options."""
    cmds = commands()
    assert len(cmds) >= 15, cmds
    ap = pack_parser()
    sub = next(a for a in ap._actions if a.dest == "command").choices  # noqa: SLF001  (argparse's own table)
    inline = [q for q in QUOTES if q.startswith("pack ") and not q.startswith("pack:")]
    assert len(inline) >= 10, inline
    for cmd in inline:
        name = cmd.split()[1]
        assert name in sub, "docs/LAB.md: `%s`: no command %r" % (cmd, name)
        known = {o for a in sub[name]._actions for o in a.option_strings}  # noqa: SLF001
        bad = [w for w in cmd.split() if w.startswith("--") and w not in known]
        assert not bad, "docs/LAB.md: `%s`: pack %s has no %s" % (cmd, name, ", ".join(bad))
    for cmd in cmds:
        argv = [a.replace("PORT", "40803") for a in cmd.split()[1:] if a != "..."]
        try:
            ap.parse_args(argv)
        except SystemExit as e:
            raise AssertionError("docs/LAB.md: `%s`: %s" % (cmd, capsys.readouterr().err.strip())) from e


def test_its_toml_examples_parse_and_section_1s_pack_file_provisions(home, capsys):
    tomls = [body for lang, body in FENCES if lang == "toml"]
    assert len(tomls) >= 4
    for body in tomls:
        tomllib.loads(body)
    example = tomls[0]
    assert example.startswith("[pack]") and "[[robot]]" in example
    text = provision_text(capsys, home / "pack.toml", example.replace('address = "192.168.4.10"', 'address = "127.0.0.1"'))
    assert "pack: provision:" not in text, text
    assert (home / "home" / "robots" / "pack-3" / "config.json").exists(), text
