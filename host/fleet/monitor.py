"""`pack monitor --port PORT`: a board's serial console, read-only, each line timestamped, to
the screen and to a log file (in the pack home's logs/ unless --log-dir).

Never writes to the port, and does not reset the board by opening it: flow control off
(dsrdtr, rtscts, xonxoff False) and DTR and RTS set before the port opens, both asserted. On an
ESP32 DevKit the auto-reset circuit pulls EN low only when RTS is asserted and DTR is not; Linux
asserts both as it opens a port, so asking for both asserted changes neither line (asking for
both off would drop DTR before RTS, a brief reset pulse). MicroPython's native USB (ESP32-S2/S3)
also only sends while DTR is asserted. Several --port: one reader each, lines prefixed.
"""
import os
import threading
import time

from host.fleet import home
from host.fleet.board import is_url, port_missing
from host.fleet.errors import FleetError

DTR = RTS = True  # asserted, as the OS leaves them on open: no edge on either line
IDLE_FLUSH_S = 0.5  # a partial line (a prompt) is shown after this long without more


def open_port(port, baud=115200):
    import serial
    why = port_missing(port)
    if why:
        raise FleetError(why)
    s = serial.serial_for_url(port, do_not_open=True, baudrate=baud, timeout=0.1,
                              dsrdtr=False, rtscts=False, xonxoff=False,
                              exclusive=not is_url(port))
    s.dtr = DTR  # applied as the port opens, before any read
    s.rts = RTS
    try:
        s.open()
    except (serial.SerialException, OSError) as e:
        raise FleetError("cannot open %s (%s)" % (port, e),
                         hint="is `pack deploy` or another monitor using it?") from None
    return s


def stamp(t, date=False):
    ms = int(t * 1000) % 1000
    return time.strftime("%Y-%m-%dT%H:%M:%S" if date else "%H:%M:%S", time.localtime(t)) + \
        ".%03d" % ms


class Reader:
    """One port: lines -> screen (out) and log file."""

    def __init__(self, port, log_path, out, prefix="", baud=115200):
        self.port = port
        self.out = out
        self.prefix = prefix
        self.lines = 0
        self.s = open_port(port, baud)
        # owner-only from the first byte, as every file of the pack home (a console may show
        # what a robot was told)
        self.log = open(os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600), "a", encoding="utf-8")
        self.log_path = log_path

    def emit(self, text, t):
        text = text.rstrip("\r")
        self.out("%s%s %s" % (self.prefix, stamp(t), text))
        self.log.write("%s %s\n" % (stamp(t, date=True), text))
        self.log.flush()
        self.lines += 1

    def run(self, stop):
        buf, t_line, last = b"", None, 0.0
        try:
            while not stop.is_set():
                data = self.s.read(256)  # the only call on the port: read
                now = time.time()
                if data:
                    last = now
                    if t_line is None:
                        t_line = now
                    buf += data
                    while b"\n" in buf:
                        line, buf = buf.split(b"\n", 1)
                        self.emit(line.decode("utf-8", "replace"), t_line)
                        t_line = now if buf else None
                elif buf and now - last > IDLE_FLUSH_S:
                    self.emit(buf.decode("utf-8", "replace"), t_line)
                    buf, t_line = b"", None
        except Exception as e:  # the board went away (USB unplugged): say so, end this reader
            self.out("%s%s monitor: %s: %s" % (self.prefix, stamp(time.time()), self.port, e))
        finally:
            if buf:
                self.emit(buf.decode("utf-8", "replace"), t_line or time.time())

    def close(self):
        self.s.close()
        self.log.close()


def log_name(port):
    base = port.split("://")[-1].replace("/", "_").replace(":", "_").strip("_")
    return "monitor-%s-%s.log" % (base, time.strftime("%Y%m%d-%H%M%S"))


def monitor(ports, log_dir=None, duration_s=None, baud=115200, out=print):
    d = log_dir or home.ensure_home("logs")
    os.makedirs(d, exist_ok=True)
    lock = threading.Lock()

    def say(line):
        with lock:
            out(line)

    readers = []
    try:
        for p in ports:
            readers.append(Reader(p, os.path.join(d, log_name(p)), say,
                                  "[%s] " % p if len(ports) > 1 else "", baud))
    except FleetError:
        for r in readers:
            r.close()
        raise
    say("monitor: %s, read-only; logging to %s; Ctrl-C ends" % (
        ", ".join(ports), ", ".join(r.log_path for r in readers)))
    stop = threading.Event()
    threads = [threading.Thread(target=r.run, args=(stop,), daemon=True) for r in readers]
    for t in threads:
        t.start()
    t_end = None if duration_s is None else time.monotonic() + duration_s
    try:
        while any(t.is_alive() for t in threads):
            if t_end is not None and time.monotonic() >= t_end:
                break
            time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    finally:
        stop.set()
        for t in threads:
            t.join(timeout=2)
        for r in readers:
            r.close()
    say("monitor: %d lines logged" % sum(r.lines for r in readers))
    return readers


def add_monitor(p):
    p.add_argument("--port", action="append", required=True,
                   help="serial port or pyserial URL; repeat for several boards")
    p.add_argument("--baud", type=int, default=115200)
    p.add_argument("--log-dir", help="folder of the log files (default: the pack home's logs/)")
    p.add_argument("--duration-s", type=float, help="stop after this long (default: Ctrl-C)")


def do_monitor(args):
    monitor(args.port, args.log_dir, args.duration_s, args.baud)
    return 0
