"""`pack monitor`: read-only, timestamped, logged; over a pyserial socket:// URL (a TCP server
plays the board) and over a pty pair (a real tty device, as a USB serial port is)."""
import os
import pty
import re
import socket
import subprocess
import sys
import threading
import time
import tty

import pytest

from host.fleet import monitor
from host.fleet.errors import FleetError

BOOT = (b"pack: boot, reset cause: power on\r\npack-0: wifi pack-lab, address 192.0.2.7\r\n"
        b"pack-0: idle; onboard toggle/lab; udp *:5800; clock realtime\r\n")
STAMP = r"\d\d:\d\d:\d\d\.\d\d\d"


def test_socket_url_lines_stamped_logged_and_nothing_written(tmp_path):
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    received = []
    opened, shown = threading.Event(), threading.Event()

    def board():
        srv.settimeout(10)
        c, _ = srv.accept()
        with c:
            # pyserial drops what is waiting as it opens the port: the board speaks once the
            # monitor says it has opened it
            assert opened.wait(10)
            c.sendall(BOOT[:40])  # a line split over two writes keeps its first timestamp
            assert shown.wait(10)  # the first write read and stamped: the second comes 0.2 s later
            time.sleep(0.2)
            c.sendall(BOOT[40:] + b">>> ")  # a prompt without a newline shows after a pause
            c.settimeout(10)  # until the monitor closes its end (recv gives b"")
            try:
                while True:
                    d = c.recv(100)
                    if not d:
                        break
                    received.append(d)
            except OSError:
                pass

    th = threading.Thread(target=board, daemon=True)
    th.start()
    url = "socket://127.0.0.1:%d" % srv.getsockname()[1]
    lines = []

    def out(line):
        lines.append(line)
        if line.startswith("monitor: %s, read-only" % url):
            opened.set()
        if line.endswith("pack: boot, reset cause: power on"):
            shown.set()
    # 0.2 s between the writes and 0.5 s before the prompt shows: 2.5 s leaves room on a loaded machine
    readers = monitor.monitor([url], log_dir=str(tmp_path), duration_s=2.5, out=out)
    th.join(timeout=10)
    srv.close()
    assert received == []  # read-only: not a byte to the board
    shown = [ln for ln in lines if not ln.startswith("monitor:")]
    assert [re.sub("^" + STAMP + " ", "", ln) for ln in shown] == [
        "pack: boot, reset cause: power on", "pack-0: wifi pack-lab, address 192.0.2.7",
        "pack-0: idle; onboard toggle/lab; udp *:5800; clock realtime", ">>> "]
    assert all(re.match(STAMP + " ", ln) for ln in shown)
    log = open(readers[0].log_path).read().splitlines()
    assert os.stat(readers[0].log_path).st_mode & 0o077 == 0  # owner-only, as the pack home
    assert len(log) == 4 and all(re.match(r"\d{4}-\d\d-\d\dT" + STAMP + " ", ln) for ln in log)
    assert log[0].endswith("pack: boot, reset cause: power on")

    def t(ln):
        h, m, sec = ln.split("T")[1].split()[0].split(":")
        return float(sec) + 60 * int(m)
    assert abs(t(log[1]) - t(log[0])) < 0.1  # began in the first write: stamped then
    assert t(log[2]) - t(log[0]) > 0.15  # came with the second
    assert lines[-1] == "monitor: 4 lines logged"


def test_pty_device_read_only(tmp_path):
    m, s = pty.openpty()
    tty.setraw(s)
    name = os.ttyname(s)
    try:
        r = subprocess.Popen([sys.executable, "-m", "host.cli", "monitor", "--port", name,
                              "--log-dir", str(tmp_path), "--duration-s", "3"],
                             cwd=os.path.dirname(os.path.dirname(__file__)),
                             env=dict(os.environ, PYTHONUNBUFFERED="1"),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        first = r.stdout.readline()  # "monitor: PORT, read-only; ...": it has the port open
        os.write(m, BOOT)
        out, err = r.communicate(timeout=30)
        out = first + out
        assert r.returncode == 0, err
        assert "pack-0: idle; onboard toggle/lab" in out
        assert out.splitlines()[0].startswith("monitor: %s, read-only; logging to %s" % (
            name, tmp_path))
        os.set_blocking(m, False)
        try:
            written = os.read(m, 100)
        except BlockingIOError:
            written = b""
        assert written == b""
    finally:
        os.close(m)
        os.close(s)


def test_opened_without_flow_control_and_with_the_lines_as_the_os_leaves_them(monkeypatch):
    import serial
    seen = {}
    real = serial.serial_for_url

    def spy(url, *a, **kw):
        s = real(url, *a, **kw)
        seen.update(kw, opened=s.is_open)
        orig_open = s.open

        def open_():
            seen["dtr_at_open"], seen["rts_at_open"] = s.dtr, s.rts
            orig_open()
        s.open = open_
        s.write = lambda *_: pytest.fail("monitor wrote to the port")
        return s

    monkeypatch.setattr(serial, "serial_for_url", spy)
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    s = monitor.open_port("socket://127.0.0.1:%d" % srv.getsockname()[1])
    s.close()
    srv.close()
    assert seen["dsrdtr"] is False and seen["rtscts"] is False and seen["xonxoff"] is False
    assert seen["do_not_open"] is True and seen["opened"] is False
    assert seen["dtr_at_open"] is monitor.DTR and seen["rts_at_open"] is monitor.RTS
    assert monitor.DTR == monitor.RTS  # never the EN-low combination (RTS on, DTR off)


def test_a_missing_port():
    with pytest.raises(FleetError, match=r"no serial port /dev/ttyUSB97 \(serial ports here"):
        monitor.monitor(["/dev/ttyUSB97"], duration_s=0.1)
