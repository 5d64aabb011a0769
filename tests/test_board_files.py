"""Issue 13, defect 9b: the stand-in boards (host/fleet/unixboard.py) wrote key.hex and
config.json (the WiFi password) 0644 in 0755 folders. A real `pack deploy` to a stand-in board,
under a usual umask (022): the board's folder is 0700 and every file the board wrote 0600."""
import os
import stat
import subprocess
import sys

import pytest

from host.fleet import deploy
from host.fleet.unixboard import UnixBoard

pytestmark = pytest.mark.usefixtures("micropython")  # missing: fails (tests/needs.py)
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def mode(p):
    return stat.S_IMODE(os.stat(p).st_mode)


def test_defect9b_a_deployed_stand_in_board_keeps_its_key_and_config_private(tmp_path, monkeypatch):
    old_umask = os.umask(0o022)
    try:
        (tmp_path / "pack.toml").write_text('[pack]\nwifi_ssid = "pack-lab"\n'
                                            'motor_pins = [[25, 26], [27, 14], [32, 33]]\n[[robot]]\nid = 0\n')
        env = dict(os.environ, PACK_HOME=str(tmp_path / "home"), PACK_WIFI_PASSWORD="w1fi-secret-9b")
        r = subprocess.run([sys.executable, "-m", "host.cli", "provision", "--pack", str(tmp_path / "pack.toml")],
                           cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        monkeypatch.setenv("PACK_HOME", env["PACK_HOME"])
        board = tmp_path / "board"
        board.mkdir()  # as a user makes it: 0755
        with UnixBoard(board, heap="100K") as b:
            deploy.deploy_one(b.url, 0, use_mpy=False, resume=True, out=[].append)
        assert mode(board) == 0o700
        assert (board / "key.hex").is_file() and (board / "config.json").is_file()
        assert "w1fi-secret-9b" in (board / "config.json").read_text()
        for name in ("key.hex", "config.json"):
            assert mode(board / name) == 0o600, (name, oct(mode(board / name)))
        for dirpath, dirnames, filenames in os.walk(board):  # everything the board wrote
            for d in dirnames:
                assert mode(os.path.join(dirpath, d)) == 0o700, d
            for f in filenames:
                assert mode(os.path.join(dirpath, f)) == 0o600, f
        # the stand-in's own command makes the folder so too
        other = tmp_path / "other"
        p = subprocess.Popen([sys.executable, "-m", "host.fleet.unixboard", str(other)], cwd=ROOT,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            first = p.stdout.readline()
            assert "board %s at socket://" % other in first, (first, p.stderr.read() if p.poll() is not None else "")
            assert mode(other) == 0o700
        finally:
            p.terminate()
            p.wait(10)
    finally:
        os.umask(old_umask)
