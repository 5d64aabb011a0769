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

Sessions (docs/WIRE.md, Sessions and replay): a Link draws its own nonce, and takes only robot
packets that carry it (so no captured ack or telemetry of another run). Its numbers start at the
wall clock in microseconds, above any earlier run's. A ping, a stop and an e-stop go at once
(a robot takes them whatever their nonce and number: `pack estop` needs no round trip); any
other command first pings each robot whose boot nonce this Link does not know, learns the nonce
and the newest number the robot took from TOOL from the telemetry that answers the ping, and
then sends the command bound to that nonce, numbered above it (so a tool whose clock is behind,
or a stream pushed far ahead, never locks a robot out). A robot reached only through the
broadcast address is pinged there and then sent the command at the address it answered from.
"""
import socket
import time

from shared_algo import wire

TOOL = wire.HOST_CLI  # 241, sender id of the pack command-line tools (the relay is wire.HOST, 240)


class Ack:
    __slots__ = ("result", "ms", "sends", "pings", "error")

    def __init__(self):
        self.result = None  # wire.RESULT_NAMES entry, None: no ack
        self.ms = None  # from the first packet sent in this call to the ack [ms]
        self.sends = 0  # packets that left this host (the pings among them too)
        self.pings = 0  # pings sent to learn the robot's boot nonce before the command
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
        self.tx = wire.Sender(key, TOOL)  # a new nonce; numbered from the clock in us
        self.rx = wire.Receiver(key, TOOL, self.tx.nonce)
        self.tel = {}  # robot id -> (monotonic time received, telemetry dict)
        self.addr = {}  # robot id -> the address its packets came from
        self._cmd = (time.time_ns() // 1000000) & 0xFFFF
        self.broadcast_error = None  # why the last command's broadcast could not be sent

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        self.sock.close()

    def _next_cmd(self):
        self._cmd = self._cmd % 0xFFFF + 1  # 1..65535
        return self._cmd

    def _recv(self, timeout_s):
        """One valid packet -> (kind, x, sender), or None on timeout; telemetry is kept."""
        self.sock.settimeout(max(timeout_s, 0.0005))
        try:
            data, addr = self.sock.recvfrom(wire.MAX_PACKET + 1)
        except (socket.timeout, BlockingIOError):
            return None
        except OSError:
            return ()  # e.g. ICMP port unreachable from a robot that is not there
        kind, x = self.rx.decode(data)  # only robots' packets carrying this Link's nonce
        if kind is None:
            return ()
        rid = self.rx.sender
        self.addr[rid] = addr
        if kind == wire.TELEMETRY:
            self.tel[rid] = (time.monotonic(), x)
            self.tx.bind(rid, self.rx.from_nonce, x["seen"])  # its boot nonce, what it took
        return kind, x, rid

    def command(self, robots, op, arg=None, deadline_s=1.0, resend_s=0.1, broadcast=None):
        """Send op to every robot of {id: (host, port)} at once, resend to the silent ones every
        resend_s until deadline_s; -> {id: Ack}. broadcast (host, port): also one packet to all
        robots (destination 255) there, resent the same way; a robot given as {id: None} is
        only listened for (its answer to the broadcast). An op other than ping, stop and estop
        is sent once the robot's nonce is known (a ping first, see the module docstring)."""
        cmd = self._next_cmd()
        bound = op not in wire.UNBOUND  # needs the robot's boot nonce
        ping = self._next_cmd() if bound else None
        tries = dict.fromkeys(robots, 0)  # bound: commands sent since the last ping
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
        def send(rid):
            dst = to.get(rid) or (self.addr.get(rid) if bound else None)
            if dst is None:
                return
            # bound: a ping while the nonce is unknown, and again after two commands went
            # unanswered (the robot may have booted since: a new nonce)
            asks = bound and (self.tx.bound(rid) is None or tries[rid] >= 2)
            if asks:
                tries[rid] = 0
                pkt = self.tx.command(rid, ping, wire.PING)
            else:
                tries[rid] += 1
                pkt = self.tx.command(rid, cmd, op, arg)
            err = self._send(pkt, dst)
            if err is None:
                acks[rid].sends += 1
                acks[rid].pings += asks
            elif not acks[rid].sends:
                acks[rid].error = "cannot send to %s:%d (%s)" % (dst + (err,))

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
                    send(rid)
                if broadcast and (not bound or any(r not in to and r not in self.addr for r in waiting)):
                    # bound: a ping there, for the robots known by no address yet
                    err = self._send(self.tx.command(wire.BROADCAST, ping, wire.PING) if bound
                                     else self.tx.command(wire.BROADCAST, cmd, op, arg), broadcast)
                    if err is not None:
                        self.broadcast_error = "cannot send to %s:%d (%s)" % (broadcast + (err,))
                next_send = now + resend_s
            got = self._recv(min(next_send, t_end) - time.perf_counter())
            if not got or got[2] not in acks:
                continue
            a = acks[got[2]]
            if got[0] == wire.ACK and got[1][0] == cmd and a.result is None:
                a.result = wire.RESULT_NAMES[got[1][1]]
                a.ms = (time.perf_counter() - t0) * 1000.0
            elif got[0] == wire.TELEMETRY and bound and a.result is None and tries[got[2]] == 0:
                send(got[2])  # the answer to its ping: its nonce is known, the command at once

    def _send(self, pkt, addr):
        """Send one packet; -> None, or why it could not leave (no route ...): the caller says so."""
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
