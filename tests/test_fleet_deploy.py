"""`pack deploy` end to end, against the real MicroPython unix port standing in for a board: its
REPL on a pty, bridged to a TCP socket on 127.0.0.1, reached by mpremote's own transport as
`socket://127.0.0.1:PORT` (host/fleet/unixboard.py). The board's filesystem is the folder it runs
in; after the deploy the firmware is started from that folder and answers a signed ping.
--resume throughout: a soft reset would end the unix port's REPL process."""
import ast
import hashlib
import json
import os
import pathlib
import shutil
import socket
import subprocess
import sys
import threading
import time

import pytest

from host.fleet import deploy, firmware, home, mpy
from host.fleet.errors import FleetError
from host.fleet.link import Link
from host.fleet.unixboard import UnixBoard, find_micropython
from shared_algo import wire
from shared_algo.controller import CONTROLLERS

ROOT = pathlib.Path(__file__).resolve().parents[1]
PASSWORD = "w1fi-secret-deploy"
N = len(firmware.board_files("linux")) + 2  # files on a unix "board": modules, config, key
pytestmark = pytest.mark.usefixtures("micropython")  # missing: fails (tests/needs.py)


def free_udp_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A provisioned pack home (robots 0 and 1 on a free UDP port; robot 1 runs trim with a
    parameter of its own), PACK_HOME set to it."""
    tmp = tmp_path_factory.mktemp("lab")
    port = free_udp_port()
    (tmp / "pack.toml").write_text(
        "[pack]\nwifi_ssid = \"pack-lab\"\nport = %d\nmotor_pins = [[25, 26], [27, 14], [32, 33]]"
        "\n[[robot]]\nid = 0\n[[robot]]\nid = 1\ncontroller = \"trim\"\n"
        "params = {trim_tau = 0.08}\n" % port)
    env = dict(os.environ, PACK_HOME=str(tmp / "home"), PACK_WIFI_PASSWORD=PASSWORD)
    r = subprocess.run([sys.executable, "-m", "host.cli", "provision", "--pack",
                        str(tmp / "pack.toml")], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "onboard trim/lab trim_tau=0.08," in r.stdout  # robot 1, as its robot will say
    old = os.environ.get("PACK_HOME")
    os.environ["PACK_HOME"] = env["PACK_HOME"]
    yield env, port
    if old is None:
        del os.environ["PACK_HOME"]
    else:
        os.environ["PACK_HOME"] = old


@pytest.fixture(scope="module")
def deployed(lab, tmp_path_factory):
    """A board folder with robot 0 deployed (.mpy), to start other tests from."""
    d = tmp_path_factory.mktemp("deployed")
    with UnixBoard(d, heap="100K") as b:
        deploy.deploy_one(b.url, 0, use_mpy=True, resume=True, out=[].append)
    return d


def board_from(tmp_path, template=None, name="board"):
    d = tmp_path / name
    if template is None:
        d.mkdir()
    else:
        shutil.copytree(template, d)
    return d


def pack(args, env):
    return subprocess.run([sys.executable, "-m", "host.cli"] + args, cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)


def sha(data):
    return hashlib.sha256(data).hexdigest()


def run_board(board, rid, port, banner):
    """Start main.py from a deployed board folder, as the ESP32 does; check its banner, that
    it answers a signed ping and reports its firmware version; stop it."""
    console = board / "console.txt"
    with open(console, "wb") as f:
        proc = subprocess.Popen([find_micropython(), "-X", "heapsize=100K", "main.py"],
                                cwd=board, stdout=f, stderr=subprocess.STDOUT)
    try:
        t_end = time.monotonic() + 10
        while b"pack-%d: " % rid not in console.read_bytes() and time.monotonic() < t_end:
            assert proc.poll() is None, console.read_text()
            time.sleep(0.02)
        assert "pack-%d: idle; %s; udp 127.0.0.1:%d" % (rid, banner, port) \
            in console.read_text(), console.read_text()
        with Link(home.load_key()) as ln:
            acks = ln.command({rid: ("127.0.0.1", port)}, wire.PING, deadline_s=2.0)
            assert acks[rid].result == "ok", console.read_text()
            tel = ln.telemetry([rid], 1.0)
        assert tel[rid][1]["fw"] == firmware.version() and tel[rid][1]["state"] == 0
    finally:
        proc.kill()
        proc.wait(timeout=10)


def test_deploy_over_socket_then_run_the_firmware_from_the_board(lab, tmp_path):
    env, port = lab
    board = board_from(tmp_path)
    with UnixBoard(board, heap="100K") as b:
        r = pack(["deploy", "--port", b.url, "--robot-id", "0", "--resume", "--mpy"], env)
        assert r.returncode == 0, r.stdout + r.stderr
        out = r.stdout
        assert "-> robot 0: linux, %d files: %d copied, 0 up to date; modules as .mpy " % (N, N) + \
            "(mpy-cross -march=x64)" in out
        assert "self-test: linux, MicroPython 1.29" in out
        assert "firmware %d.%d.%d, wire v%d; config ok (id 0, udp port %d" % (
            *firmware.version(), wire.VERSION, port) in out
        assert "key id %s" % home.key_id(home.load_key()) in out
        assert "motors off (virtual motors)" in out
        assert PASSWORD not in out + r.stderr and home.load_key().hex() not in out + r.stderr

        # what is on the board: compiled modules, main.py as source, config and key
        names = sorted(str(p.relative_to(board)) for p in board.rglob("*") if p.is_file())
        assert names == sorted(["app.mpy", "config.json", "fwconfig.mpy", "fwtraj.mpy", "hal_unix.mpy",
                                "key.hex", "main.py"] + ["shared_algo/" + n[:-3] + ".mpy"
                                                        for n in firmware.SHARED_FILES]
                               + sorted({c.split(":")[0].replace(".", "/") + ".mpy"  # controllers
                                         for c in CONTROLLERS.values() if isinstance(c, str)}))
        for bpath, src in firmware.board_files("linux"):
            if bpath == "main.py":
                assert (board / bpath).read_bytes() == src.read_bytes()
            else:
                want = mpy.compile_file(src, bpath, "x64")
                assert (board / (bpath[:-3] + ".mpy")).read_bytes() == want
        h = home.home()
        assert (board / "config.json").read_bytes() == \
            (h / "robots/pack-0/config.json").read_bytes()
        assert (board / "key.hex").read_bytes() == (h / "key.hex").read_bytes()

        # again: nothing to copy (the board hashes its files, compared with the host's)
        r = pack(["deploy", "--port", b.url, "--robot-id", "0", "--resume", "--mpy"], env)
        assert r.returncode == 0, r.stderr
        assert "%d files: 0 copied, %d up to date" % (N, N) in r.stdout
        assert b.alive()

    # the "board" runs what was deployed: main.py from its folder, as on the ESP32
    run_board(board, 0, port, "onboard toggle/lab")


def test_the_self_test_makes_the_robots_controller(lab, tmp_path):
    # robot 1 runs trim: compiled from source on a 90 KB board the firmware imports, but trim's
    # module does not fit; the self-test makes the controller as the app will, so the deploy
    # says so (with the hint) instead of leaving a robot that crashes at boot. As .mpy it fits.
    # (The window is narrow, and moves as the firmware grows: session 5, at CI's checkout path
    # and here, 84 to 90 KB passed; with firmware 0.2, 85 to 90 KB pass, 84 KB fails (the app's
    # own import; 83 KB, oddly, passes: the heap is not monotone), at 91 KB trim's compile fits;
    # with firmware 0.4 (the config digest, set_trajectory) 87 KB fails now and then in the app's
    # import, 88 to 93 KB pass: the source board runs at 90 KB.)
    env, port = lab
    with UnixBoard(board_from(tmp_path, name="src"), heap="90K") as b:
        r = pack(["deploy", "--port", b.url, "--robot-id", "1", "--resume"], env)
    assert r.returncode == 1
    assert "firmware %d.%d.%d" % firmware.version() in r.stdout  # app.py itself imported
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and "self-test failed: self-test raised MemoryError" in err
    assert err.endswith("(deploy with --mpy: compiling on the board takes heap)"), err
    with UnixBoard(board_from(tmp_path, name="mpy"), heap="87K") as b:
        r = pack(["deploy", "--port", b.url, "--robot-id", "1", "--resume", "--mpy"], env)
    assert r.returncode == 0, r.stderr


def test_a_config_whose_params_the_robot_refuses_fails_the_self_test_as_a_config_error(lab, tmp_path):
    # a config edited by hand after provision (which would have refused it): the self-test
    # checks the params as the app will, and names the field, not "raised ValueError"
    env, port = lab
    home_copy = tmp_path / "home"
    shutil.copytree(env["PACK_HOME"], home_copy)
    cfg = home_copy / "robots" / "pack-1" / "config.json"
    c = json.loads(cfg.read_text())
    c["params"] = {"trim_tau": 0.0}
    cfg.write_text(json.dumps(c))
    with UnixBoard(board_from(tmp_path), heap="100K") as b:
        r = pack(["deploy", "--port", b.url, "--robot-id", "1", "--resume", "--mpy"],
                 dict(env, PACK_HOME=str(home_copy)))
    assert r.returncode == 1
    assert "config BAD (id 1, udp port %d, onboard trim/lab trim_tau=0," % port in r.stdout, r.stdout
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert "self-test failed: config.json: params: trim: trim_tau: must be > 0, got 0" in err, err


def test_a_changed_config_is_the_only_file_copied_and_a_running_app_is_interrupted(
        lab, deployed, tmp_path):
    board = board_from(tmp_path, deployed)
    # the board runs the app (as after a reset); Ctrl-C on its line reaches it (SIGINT, as a
    # UART Ctrl-C on the ESP32), the app stops its motors and -i leaves the REPL
    cfg = home.home() / "robots/pack-0/config.json"
    saved = cfg.read_text()
    doc = json.loads(saved)
    doc["timeout_ms"] = 300
    home.write_secret(cfg, json.dumps(doc))
    try:
        with UnixBoard(board, ("-i", "main.py"), isig=True, ready=b"pack-0: idle",
                       heap="100K") as b:
            lines = []
            deploy.deploy_one(b.url, 0, use_mpy=True, resume=True, out=lines.append)
            assert "%d files: 1 copied (config.json), %d up to date" % (N, N - 1) in lines[0]
            assert json.loads((board / "config.json").read_text())["timeout_ms"] == 300
    finally:
        home.write_secret(cfg, saved)


def test_a_board_that_cannot_be_entered(lab, deployed, tmp_path):
    """The app running with Ctrl-C not reaching it (no ISIG on the line): a busy board."""
    env, port = lab
    board = board_from(tmp_path, deployed)
    with UnixBoard(board, ("main.py",), isig=False, ready=b"pack-0: idle", heap="100K") as b:
        t0 = time.monotonic()
        r = pack(["deploy", "--port", b.url, "--robot-id", "0", "--resume", "--timeout-s", "1"],
                 env)
        assert time.monotonic() - t0 < 20
    assert r.returncode == 1 and r.stdout == ""
    assert r.stderr.startswith("pack: deploy: could not enter raw REPL on %s: the board may be "
                               "running the pack app" % b.url), r.stderr
    assert "create /nomain (see firmware/README.md)" in r.stderr
    assert len(r.stderr.splitlines()) == 1


def test_a_silent_socket_and_a_missing_port(lab):
    env, port = lab
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    got = []

    def accept():
        srv.settimeout(10)
        try:
            c, _ = srv.accept()
            c.settimeout(5)
            while True:
                d = c.recv(100)
                if not d:
                    break
                got.append(d)
        except OSError:
            pass

    th = threading.Thread(target=accept, daemon=True)
    th.start()
    url = "socket://127.0.0.1:%d" % srv.getsockname()[1]
    with pytest.raises(FleetError, match="could not enter raw REPL on " + url):
        deploy.deploy_one(url, 0, resume=True, timeout_s=0.5)
    th.join(timeout=10)
    srv.close()
    assert b"\x03" in b"".join(got)  # it did try: Ctrl-C, then Ctrl-A
    r = pack(["deploy", "--port", "/dev/ttyUSB97", "--robot-id", "0"], env)
    assert r.returncode == 1
    assert r.stderr.startswith("pack: deploy: no serial port /dev/ttyUSB97 (")
    r = pack(["deploy", "--port", "/dev/ttyUSB97", "--robot-id", "4"], env)
    assert "no " in r.stderr and "robot 4" in r.stderr and "pack provision" in r.stderr


def test_several_boards_in_one_call(lab, deployed, tmp_path):
    env, port = lab
    board = board_from(tmp_path, deployed)
    board1 = board_from(tmp_path, name="board1")
    with UnixBoard(board) as b0, UnixBoard(board1) as b1:
        r = pack(["deploy", "--port", b0.url, "--robot-id", "0", "--port", b1.url,
                  "--robot-id", "1", "--resume", "--mpy"], env)
        assert r.returncode == 0, r.stderr
        assert "-> robot 0: linux, %d files: 0 copied, %d up to date" % (N, N) in r.stdout
        assert "-> robot 1: linux, %d files: %d copied, 0 up to date" % (N, N) in r.stdout
        assert json.loads((board1 / "config.json").read_text())["id"] == 1
    run_board(board1, 1, port, "onboard trim/lab trim_tau=0.08")  # as its pack file says
    with UnixBoard(board) as b0:
        r = pack(["deploy", "--port", b0.url, "--robot-id", "0", "--port", "/dev/ttyUSB97",
                  "--robot-id", "1", "--resume", "--mpy"], env)
    assert r.returncode == 1
    assert "pack: deploy: /dev/ttyUSB97 (robot 1): no serial port" in r.stderr
    assert r.stderr.splitlines()[-1] == "pack: deploy: 1 of 2 boards failed"
    r = pack(["deploy", "--port", "a", "--robot-id", "0", "--robot-id", "1"], env)
    assert "give one --robot-id per --port" in r.stderr


def _local_imports(path, known):
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module] + [node.module + "." + a.name for a in node.names]
        out |= {n for n in names if n in known}
    return out


@pytest.mark.parametrize("platform, hal", [("esp32", "hal_esp32"), ("linux", "hal_unix")])
def test_the_deploy_list_is_what_the_firmware_imports(platform, hal):
    """Every local module main.py (and boot.py) reach is deployed, the controllers the registry
    imports by name too, and nothing else."""
    mods = {p.stem: p for p in firmware.FIRMWARE.glob("*.py")}
    mods.update({"shared_algo." + p.stem: p for p in firmware.SHARED.glob("*.py")
                 if p.stem != "__init__"})
    mods["shared_algo"] = firmware.SHARED / "__init__.py"
    todo = ["main"] + (["boot"] if platform == "esp32" else [])
    seen = set()
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        todo += [n for n in _local_imports(mods[m], mods)
                 if not (n.startswith("hal_") and n != hal)]
        if m.startswith("shared_algo."):
            todo.append("shared_algo")
        if m == "shared_algo.controller":  # the registry imports a controller's module by name
            todo += [c.split(":")[0] for c in CONTROLLERS.values() if isinstance(c, str)]
    want = {str(mods[m].relative_to(ROOT)).replace("firmware/", "") for m in seen}
    got = {b for b, _ in firmware.board_files(platform)}
    assert got == want


def test_killing_a_stand_in_board_by_its_pid_ends_its_micropython_too(tmp_path):
    # LAB.md starts the boards in the background: `kill PID` must not leave the robot running
    import re
    import signal
    proc = subprocess.Popen([sys.executable, "-m", "host.fleet.unixboard", str(tmp_path / "board")],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    child = None
    try:
        line = proc.stdout.readline()  # the board line comes once it serves
        m = re.search(r"micropython pid (\d+) \(Ctrl-C or kill (\d+) ends both\)", line)
        assert m and int(m.group(2)) == proc.pid, line
        child = int(m.group(1))
        os.kill(child, 0)  # it runs
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0
        t_end = time.monotonic() + 5.0
        while time.monotonic() < t_end:
            try:
                os.kill(child, 0)
            except ProcessLookupError:
                break
            time.sleep(0.05)
        with pytest.raises(ProcessLookupError):
            os.kill(child, 0)
        child = None
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        if child is not None:
            try:
                os.kill(child, signal.SIGKILL)
            except ProcessLookupError:
                pass
