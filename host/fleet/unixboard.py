"""A stand-in board with no hardware: the MicroPython unix port's REPL, on a pty, served on a
TCP socket on 127.0.0.1, so that mpremote (and `pack deploy`) reach it as
`socket://127.0.0.1:PORT`. Its filesystem is the folder it runs in.

    with UnixBoard(folder) as b:        # micropython started in folder, killed by pid on exit
        pack deploy --port b.url --robot-id 0 --resume

One client at a time; a new connection after the last one closed is served too. The pty is
raw (no echo, no line editing), so the bytes are what a UART would carry. A board running the
app: UnixBoard(folder, ("-i", "main.py"), isig=True, ready=b"pack-0: ") - Ctrl-C on the line
interrupts it (SIGINT, as a UART Ctrl-C on the ESP32) and -i leaves a REPL, as on the ESP32;
with isig=False a Ctrl-C is just a byte the running app never reads: a board that cannot be
entered. on_output(data) (bytes, from the board's thread) gets everything the board prints
after its banner, client or no client, so nothing waits in the pty for a reader that never
comes (a full pty blocks the board's print, and with it the app); env: the board's environment
(PACK_DEBUG=1 makes hal_unix print each change of its virtual motors).

The board's folder holds what a robot's flash holds, its key.hex and its config.json (the WiFi
password) among it: it is made 0700, and the board writes every file 0600 (micropython runs
with umask 077), as the pack home is kept; a key.hex or config.json already there is made 0600.
"""
import os
import pty
import select
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import tty

from host.fleet.firmware import ROBOT_HEAP


def find_micropython():
    here = os.path.join(os.path.dirname(sys.executable), "micropython")
    return here if os.path.exists(here) else shutil.which("micropython")


SECRET_FILES = ("key.hex", "config.json")


def private_folder(folder):
    """Make folder (and its parents) if need be; folder 0700, its key.hex and config.json 0600."""
    os.makedirs(folder, mode=0o700, exist_ok=True)
    os.chmod(folder, 0o700)
    for name in SECRET_FILES:
        p = os.path.join(folder, name)
        if os.path.isfile(p) and not os.path.islink(p):
            os.chmod(p, 0o600)


def _controlling_tty():
    # in the child: a session of its own with the pty as its terminal, so that the line's
    # Ctrl-C (with ISIG) reaches it as SIGINT; what it writes is the owner's only (umask 077)
    import fcntl
    import termios
    os.umask(0o077)
    os.setsid()
    fcntl.ioctl(0, termios.TIOCSCTTY, 0)


class UnixBoard:
    def __init__(self, folder, args=(), isig=False, ready=b">>> ", heap="2M", ready_s=10.0, env=None,
                 on_output=None):
        exe = find_micropython()
        if exe is None:
            raise RuntimeError("micropython (the unix port) not found")
        self.folder = str(folder)
        private_folder(self.folder)
        master, slave = pty.openpty()
        tty.setraw(slave)
        if isig:
            import termios
            mode = termios.tcgetattr(slave)
            mode[3] |= termios.ISIG  # Ctrl-C -> SIGINT
            termios.tcsetattr(slave, termios.TCSANOW, mode)
        self.proc = subprocess.Popen([exe, "-X", "heapsize=" + heap, *args], stdin=slave,
                                     stdout=slave, stderr=slave, cwd=self.folder, close_fds=True,
                                     preexec_fn=_controlling_tty, env=env)
        os.close(slave)
        self.master = master
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(1)
        self.url = "socket://127.0.0.1:%d" % self.server.getsockname()[1]
        self.banner = self._read_until(ready, ready_s)
        self.on_output = on_output
        self._stop = False
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _read_until(self, marker, timeout_s):
        out = b""
        t_end = time.monotonic() + timeout_s
        while marker not in out and time.monotonic() < t_end:
            r, _, _ = select.select([self.master], [], [], 0.05)
            if r:
                out += os.read(self.master, 4096)
        if marker not in out:
            self.close()
            raise RuntimeError("micropython REPL did not start: %r" % out)
        return out

    def _serve(self):
        while not self._stop:
            watch = [self.server] if self.on_output is None else [self.server, self.master]
            r, _, _ = select.select(watch, [], [], 0.1)
            if self.master in r:
                try:
                    self.on_output(os.read(self.master, 4096))
                except OSError:  # the board has ended
                    return
            if self.server not in r:
                continue
            try:
                conn, _ = self.server.accept()
            except OSError:
                return
            with conn:
                self._pump(conn)

    def _pump(self, conn):
        while not self._stop:
            r, _, _ = select.select([conn, self.master], [], [], 0.1)
            try:
                if conn in r:
                    data = conn.recv(4096)
                    if not data:
                        return  # client gone; the REPL stays where it is
                    os.write(self.master, data)
                if self.master in r:
                    data = os.read(self.master, 4096)
                    if self.on_output is not None:
                        self.on_output(data)
                    conn.sendall(data)
            except OSError:
                return

    def alive(self):
        return self.proc.poll() is None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        self._stop = True
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=10)
        th = getattr(self, "_thread", None)
        if th is not None:
            th.join(timeout=2)
        for c in (self.server.close, lambda: os.close(self.master)):
            try:
                c()
            except OSError:
                pass


def main(argv=None):
    """python -m host.fleet.unixboard FOLDER: serve a unix-port board until Ctrl-C."""
    import argparse
    ap = argparse.ArgumentParser(prog="unixboard", description="a MicroPython unix port REPL "
                                 "on socket://127.0.0.1:PORT, its filesystem FOLDER")
    ap.add_argument("folder")
    ap.add_argument("--heap", default=ROBOT_HEAP,
                    help="micropython -X heapsize (default %s, the robot's)" % ROBOT_HEAP)
    args = ap.parse_args(argv)

    def end(signum, frame):  # `kill PID`, a closed terminal: end as Ctrl-C does, board and all
        raise KeyboardInterrupt

    for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if sig is not None:
            signal.signal(sig, end)
    try:  # a signal at any moment once the board runs (right after its line, too) ends both
        with UnixBoard(args.folder, heap=args.heap) as b:
            print("board %s at %s, micropython pid %d (Ctrl-C or kill %d ends both); e.g. pack deploy "
                  "--port %s --robot-id N --resume [--mpy]" % (args.folder, b.url, b.proc.pid, os.getpid(), b.url),
                  flush=True)
            while b.alive():
                time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
