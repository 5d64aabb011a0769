# Host HAL for the MicroPython unix port (host-in-the-loop): virtual motors, UDP on loopback,
# and a clock the simulator can drive.
#
#   micropython -X heapsize=100K firmware/main.py [config.json]     (or PACK_CONFIG=path)
#
# Virtual motors: the commanded wheel speeds are kept and reported in telemetry (the simulator
# integrates them); PACK_DEBUG=1 also prints every change. No compass: the heading field of
# each measurement/velocity packet stands for it.
# Clock: config "clock": "realtime" uses time.ticks_ms; "lockstep" makes the time t of the
# newest measurement the clock (advance()), and the app blocks on the socket for the next
# packet, one loop iteration per packet.
#
# The HAL interface (hal_esp32.Hal has the same methods):
#   platform, REQUIRED, CLOCKS        config fields this platform needs; clock modes it has
#   config_path()                     where config.json is
#   safe_mode() -> reason | None      don't start the app (main.py)
#   check_pin(gpio) -> why | None     motor pin usable? (None: yes)
#   setup(cfg) -> [error lines]       motors, network and socket from the checked config
#   motors(w)  stop()                 wheel speeds [rad/s] x3; all off
#   compass() -> heading [rad] | None
#   recv(ms) -> (data, addr) | None   wait up to ms for one datagram (0: don't wait)
#   send(pkt, addr)
#   ticks_ms()  advance(t)            the loop's clock; the newest packet's time t [s]
#   wdt_start(ms)  feed()  release()  watchdog; release() after Ctrl-C before the REPL

import os
import select
import socket
import time

try:
    from micropython import const
except ImportError:
    def const(x):
        return x

_RX_MAX = const(257)  # wire.MAX_PACKET + 1: a longer datagram still reads as too long


class Hal:
    platform = "linux"
    REQUIRED = ()
    CLOCKS = ("realtime", "lockstep")

    def __init__(self, argv=()):
        self._path = argv[1] if len(argv) > 1 else (os.getenv("PACK_CONFIG") or "config.json")
        self._debug = bool(os.getenv("PACK_DEBUG"))
        self.wheels = [0.0, 0.0, 0.0]  # the virtual motors [rad/s]
        self._max = 0.0
        self._sock = None
        self._poll = None
        self._lockstep = False
        self._now = 0  # lockstep clock [ms]
        self._t0 = 0.0

    def config_path(self):
        return self._path

    def safe_mode(self):
        return None  # on the host, just don't start it

    def check_pin(self, gpio):
        return None  # virtual motors: any pin numbers will do

    def setup(self, cfg):
        errors = []
        self._lockstep = cfg.get("clock") == "lockstep"
        self._max = cfg.get("max_wheel_speed_rad_s") or 0.0
        port = cfg.get("port")
        if port is None:
            return errors
        if not cfg.get("bind"):
            cfg["bind"] = "127.0.0.1"
        try:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(socket.getaddrinfo(cfg["bind"], port)[0][-1])
            s.setblocking(False)
        except OSError as e:
            errors.append("%s: port: cannot bind udp %s:%d (%s)" % (
                self._path, cfg["bind"], port, e))
            return errors
        self._sock = s
        self._poll = select.poll()
        self._poll.register(s, select.POLLIN)
        return errors

    # -- motors --------------------------------------------------------------------------------
    def motors(self, w):
        v = self.wheels
        if self._debug and (v[0] != w[0] or v[1] != w[1] or v[2] != w[2]):
            print("wheels %.3f %.3f %.3f" % (w[0], w[1], w[2]))
        v[0] = w[0]
        v[1] = w[1]
        v[2] = w[2]

    def stop(self):
        v = self.wheels
        if self._debug and (v[0] or v[1] or v[2]):
            print("wheels 0 0 0")
        v[0] = v[1] = v[2] = 0.0

    def compass(self):
        return None

    # -- network -------------------------------------------------------------------------------
    def recv(self, ms):
        if self._sock is None:
            if ms > 0:
                time.sleep_ms(ms)
            return None
        for _ in self._poll.ipoll(ms):  # ipoll: no allocation
            try:
                return self._sock.recvfrom(_RX_MAX)
            except OSError:
                return None
        return None

    def send(self, pkt, addr):
        try:
            self._sock.sendto(pkt, addr)
        except OSError:
            pass  # the peer has gone: UDP, nothing to do

    # -- clock ---------------------------------------------------------------------------------
    def ticks_ms(self):
        if self._lockstep:
            return self._now
        return time.ticks_ms()

    def advance(self, t):
        if self._lockstep:
            self._now = time.ticks_add(0, int(t * 1000.0) & 0x1FFFFFFF)

    # -- watchdog: none on the host ------------------------------------------------------------
    def wdt_start(self, ms):
        pass

    def feed(self):
        pass

    def release(self):
        pass
