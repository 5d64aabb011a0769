"""A MicroPython board's raw REPL through mpremote's own transport (serial port or any pyserial
URL such as socket://127.0.0.1:PORT), with one-line errors and hints.

    with Board(port, soft_reset=True, timeout_s=10) as b:
        b.eval("sys.platform")          # after b.exec("import sys")
        b.write(path, data); b.hashes([paths]) -> {path: sha256 hex | None}
"""
import contextlib
import io
import os

from host.fleet.errors import FleetError

SAFE_MODE_HINT = ("the board may be running the pack app or a busy loop that does not answer "
                  "Ctrl-C: press EN and try again, or start it in safe mode: hold BOOT while "
                  "main.py starts, or create /nomain (see firmware/README.md)")


def is_url(port):
    return "://" in port


def port_missing(port):
    """None if port looks usable, else a one-line reason with a hint."""
    if is_url(port) or os.path.exists(port):
        return None
    try:
        from serial.tools import list_ports
        found = sorted(p.device for p in list_ports.comports())
    except Exception:  # listing is only a hint
        found = []
    return ("no serial port %s (serial ports here: %s; plug the board in with a data cable, "
            "and on Linux join the dialout group)" % (port, ", ".join(found) or "none"))


CHUNK = 1024  # bytes per write on the board (mpremote's default is 256)
BIG_CHUNK = 4096  # on a board with over BIG_HEAP free (PSRAM, the unix port)
BIG_HEAP = 512 * 1024

_HASH = """import hashlib, binascii
def _h(p):
    try:
        f = open(p, 'rb')
    except OSError:
        return None
    h = hashlib.sha256()
    b = bytearray(256)
    while True:
        n = f.readinto(b)
        if not n:
            break
        h.update(b if n == 256 else b[:n])
    f.close()
    return binascii.hexlify(h.digest()).decode()
print(repr([_h(p) for p in %r]))
del _h
"""


class Board:
    def __init__(self, port, soft_reset=True, timeout_s=10.0):
        from mpremote.transport import TransportError
        from mpremote.transport_serial import SerialTransport
        self.port = port
        self.chunk = CHUNK
        why = port_missing(port)
        if why:
            raise FleetError(why)
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                self.t = SerialTransport(port, baudrate=115200)
        except (TransportError, OSError, ValueError) as e:
            raise FleetError("cannot open %s (%s)" % (port, e),
                             hint="is another program (a monitor, mpremote) using it?") from None
        seen = io.StringIO()
        try:
            with contextlib.redirect_stdout(seen):  # mpremote prints what it got on failure
                self.t.enter_raw_repl(soft_reset=soft_reset, timeout_overall=timeout_s)
        except (TransportError, OSError):
            self.close()
            raise FleetError("could not enter raw REPL on %s: %s" % (port, SAFE_MODE_HINT)) \
                from None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        t, self.t = getattr(self, "t", None), None
        if t is None:
            return
        try:
            if t.in_raw_repl:
                t.exit_raw_repl()
        except OSError:
            pass
        try:
            t.close()
        except OSError:
            pass

    def _err(self, what, e):
        last = str(getattr(e, "error_output", e)).strip().splitlines()
        return FleetError("%s on %s: %s" % (what, self.port, last[-1] if last else e))

    def exec(self, code):
        from mpremote.transport import TransportError
        try:
            return self.t.exec(code).decode("utf-8", "replace")
        except (TransportError, OSError) as e:
            raise self._err("board code failed", e) from None

    def eval(self, expr):
        import ast
        return ast.literal_eval(self.exec("print(repr(%s))" % expr).strip())

    def fit_chunk(self, free_heap):
        """Larger writes where the heap allows (each is compiled on the board as a literal)."""
        self.chunk = BIG_CHUNK if free_heap > BIG_HEAP else CHUNK

    def hashes(self, paths):
        import ast
        return dict(zip(paths, ast.literal_eval(self.exec(_HASH % (list(paths),)).strip())))

    def mkdir(self, path):
        self.exec("import os\ntry:\n os.mkdir(%r)\nexcept OSError:\n pass" % path)

    def write(self, path, data):
        """Write data to a temporary name, then rename it over path."""
        from mpremote.transport import TransportError
        tmp = path + ".part"
        try:
            self.t.fs_writefile(tmp, data, chunk_size=self.chunk)
        except (TransportError, OSError) as e:
            raise self._err("cannot write %s" % path, e) from None
        self.exec("import os\ntry:\n os.remove(%r)\nexcept OSError:\n pass\nos.rename(%r, %r)"
                  % (path, tmp, path))

    def remove(self, path):
        self.exec("import os\ntry:\n os.remove(%r)\nexcept OSError:\n pass" % path)

    def soft_reset(self):
        """Leave the raw REPL and soft-reset: boot.py then main.py run (the app starts)."""
        self.t.exit_raw_repl()
        self.t.serial.write(b"\x04")

    def read_for(self, seconds, until=None):
        """What the board prints within `seconds` (stops early once `until` is seen)."""
        import time
        out = b""
        t_end = time.monotonic() + seconds
        s = self.t.serial
        while time.monotonic() < t_end:
            n = s.in_waiting
            if n:
                out += s.read(n)
                if until and until.encode() in out:
                    break
            else:
                time.sleep(0.02)
        return out.decode("utf-8", "replace")
