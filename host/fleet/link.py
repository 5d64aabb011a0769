"""Pack commands over the wire format (shared_algo/wire.py): sent, acknowledged, retried.

    with Link(key) as ln:
        res = ln.command({0: ("192.168.4.10", 5800), ...}, wire.ESTOP, deadline_s=1.0,
                         resend_s=0.02, broadcast=("192.168.4.255", 5800))
        res[0] -> Ack(result "ok" | "refused" | ... | None, ms since the first send, sends)
        ln.telemetry(rid, wait_s) -> the newest telemetry dict of robot rid (or None)

Sender id: the pack tools sign as TOOL (241), not as the relay (wire.HOST, 240). Sequence numbers
count per (sender, destination) stream; had the tools shared the relay's id, a tool starting its
counter from the clock would jump the relay's stream ahead, and the robots would drop the relay's
next measurements as stale. The robot answers to whoever sent the packet, whatever its id.

The first number of a Link is the wall clock in ms, and close() waits until the clock has passed
the highest number it used (at most a few ms), so the next run of a tool starts above it and the
robots' replay windows take its first packet (two tools running at the same moment may still
collide; a resend gets through). Those jumps are not counted as missed packets on the robots:
only gaps in setpoint and telemetry streams are (docs/WIRE.md, Replay).
"""
import socket
import time

from shared_algo import wire

TOOL = wire.HOST_CLI  # 241, sender id of the pack command-line tools (the relay is wire.HOST, 240)


def _now_ms():
    return (time.time_ns() // 1000000) & 0xFFFFFFFF


class Ack:
    __slots__ = ("result", "ms", "sends", "error")

    def __init__(self):
        self.result = None  # wire.RESULT_NAMES entry, None: no ack
        self.ms = None  # from the first packet sent in this call to the ack [ms]
        self.sends = 0  # packets that left this host
        self.error = None  # why none could be sent (the address does not resolve, no route ...)

    def __repr__(self):
        return "Ack(%r, %s ms, %d sends%s)" % (self.result, self.ms, self.sends,
                                               ", error %r" % self.error if self.error else "")


def resolve(addr):
    """(host, port) -> (IPv4 address, port) for sendto; raises OSError naming the host."""
    host, port = addr
    try:
        return socket.gethostbyname(host), port
    except (OSError, UnicodeError) as e:
        raise OSError("cannot resolve %r (%s)" % (host, getattr(e, "strerror", None) or e)) from None


class Link:
    def __init__(self, key, bind=("", 0)):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        self.sock.bind(bind)
        self._seq0 = _now_ms()
        self._sent = 0  # packets sent: no stream has used a number above seq0 + _sent
        self.tx = wire.Sender(key, TOOL, seq0=self._seq0)
        self.rx = wire.Receiver(key, TOOL)
        self.tel = {}  # robot id -> (monotonic time received, telemetry dict)
        self._cmd = (time.time_ns() // 1000000) & 0xFFFF
        self.broadcast_error = None  # why the last command's broadcast could not be sent

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        self.sock.close()
        t_end = time.monotonic() + 1.0
        while _now_ms() <= self._seq0 + self._sent and time.monotonic() < t_end:
            time.sleep(0.001)

    def _next_cmd(self):
        self._cmd = self._cmd % 0xFFFF + 1  # 1..65535
        return self._cmd

    def _recv(self, timeout_s):
        """One valid packet -> (kind, x, sender), or None on timeout; telemetry is kept."""
        self.sock.settimeout(max(timeout_s, 0.0005))
        try:
            data, _ = self.sock.recvfrom(wire.MAX_PACKET + 1)
        except (socket.timeout, BlockingIOError):
            return None
        except OSError:
            return ()  # e.g. ICMP port unreachable from a robot that is not there
        kind, x = self.rx.decode(data)
        if kind is None:
            return ()
        if kind == wire.TELEMETRY:
            self.tel[self.rx.sender] = (time.monotonic(), x)
        return kind, x, self.rx.sender

    def command(self, robots, op, arg=None, deadline_s=1.0, resend_s=0.1, broadcast=None):
        """Send op to every robot of {id: (host, port)} at once, resend to the silent ones every
        resend_s until deadline_s; -> {id: Ack}. broadcast (host, port): also one packet to all
        robots (destination 255) there, resent the same way; a robot given as {id: None} is
        only listened for (its answer to the broadcast)."""
        cmd = self._next_cmd()
        acks = {rid: Ack() for rid in robots}
        to = {}  # id -> resolved address; a robot whose address does not resolve is not sent to
        for rid, addr in robots.items():
            if addr is not None:
                try:
                    to[rid] = resolve(addr)
                except OSError as e:
                    acks[rid].error = str(e)
        self.broadcast_error = None
        if broadcast:
            try:
                broadcast = resolve(broadcast)
            except OSError as e:
                self.broadcast_error, broadcast = str(e), None
        t0 = time.perf_counter()
        t_end = t0 + deadline_s
        next_send = t0
        while True:
            now = time.perf_counter()
            waiting = [rid for rid in robots if acks[rid].result is None]
            if not waiting or now >= t_end:
                return acks
            if now >= next_send:
                for rid in waiting:
                    if rid in to:
                        err = self._send(self.tx.command(rid, cmd, op, arg), to[rid])
                        if err is None:
                            acks[rid].sends += 1
                        elif not acks[rid].sends:
                            acks[rid].error = "cannot send to %s:%d (%s)" % (to[rid] + (err,))
                if broadcast:
                    err = self._send(self.tx.command(wire.BROADCAST, cmd, op, arg), broadcast)
                    if err is not None:
                        self.broadcast_error = "cannot send to %s:%d (%s)" % (broadcast + (err,))
                next_send = now + resend_s
            got = self._recv(min(next_send, t_end) - time.perf_counter())
            if got and got[0] == wire.ACK and got[1][0] == cmd and got[2] in acks:
                a = acks[got[2]]
                if a.result is None:
                    a.result = wire.RESULT_NAMES[got[1][1]]
                    a.ms = (time.perf_counter() - t0) * 1000.0

    def _send(self, pkt, addr):
        """Send one packet; -> None, or why it could not leave (no route ...): the caller says so."""
        self._sent += 1
        try:
            self.sock.sendto(pkt, addr)
        except OSError as e:
            return e.strerror or str(e)
        return None

    def telemetry(self, rids, wait_s):
        """Wait up to wait_s for a telemetry packet from each robot in rids; -> {id: (age_s,
        telemetry)} of those heard (robots send it to the sender of their newest packet)."""
        t_end = time.monotonic() + wait_s
        while any(r not in self.tel for r in rids) and time.monotonic() < t_end:
            self._recv(t_end - time.monotonic())
        now = time.monotonic()
        return {r: (now - self.tel[r][0], self.tel[r][1]) for r in rids if r in self.tel}
