"""Waiting for the other side, within a bound, instead of sleeping a fixed time and hoping.

    wait_until(lambda: fake.clients == [], 5.0, "the fake to drop the client")
    wait_queued(sock, 10)      # 10 datagrams wait in sock's receive queue (none taken)
    wait_read(port)            # nothing waits any more at the UDP socket on 127.0.0.1:port
    end_process(proc)          # SIGTERM a process this test started, SIGKILL if it lingers
"""
import os
import signal
import socket
import subprocess
import time

SO_PEEK_OFF = getattr(socket, "SO_PEEK_OFF", 42)  # Linux; Python names it from 3.13


def wait_until(cond, timeout_s, what, step_s=0.002):
    """Poll cond() until it is true; AssertionError naming `what` after timeout_s."""
    end = time.monotonic() + timeout_s
    while True:
        v = cond()
        if v:
            return v
        if time.monotonic() >= end:
            raise AssertionError("waited %.1f s for %s" % (timeout_s, what))
        time.sleep(step_s)


def queued(sock, most=100000):
    """How many datagrams wait in sock's receive queue, counted with MSG_PEEK and a peek offset
    (SO_PEEK_OFF), so that none is taken from the socket."""
    sock.setsockopt(socket.SOL_SOCKET, SO_PEEK_OFF, 0)
    n = 0
    try:
        for _ in range(most):
            sock.recv(1 << 17, socket.MSG_PEEK | socket.MSG_DONTWAIT)
            n += 1
    except (BlockingIOError, InterruptedError):
        pass
    finally:
        sock.setsockopt(socket.SOL_SOCKET, SO_PEEK_OFF, -1)
    return n


def wait_queued(sock, n, timeout_s=5.0):
    """Wait until at least n datagrams wait in sock's receive queue (none is taken)."""
    return wait_until(lambda: queued(sock) >= n, timeout_s, "%d datagrams at %s" % (n, sock.getsockname()))


def rx_queue(port, host="127.0.0.1"):
    """Bytes waiting in the receive queue of the UDP socket bound to host:port (another
    process's too), from /proc/net/udp; None if there is none."""
    a, b, c, d = (int(x) for x in host.split("."))
    want = "%02X%02X%02X%02X:%04X" % (d, c, b, a, port)  # little-endian address, as the kernel shows it
    with open("/proc/net/udp") as f:
        for line in f.readlines()[1:]:
            fields = line.split()
            if fields[1] == want:
                return int(fields[4].split(":")[1], 16)
    return None


def wait_read(port, timeout_s=5.0, host="127.0.0.1"):
    """Wait until the process reading host:port has taken every datagram waiting there."""
    return wait_until(lambda: rx_queue(port, host) == 0, timeout_s,
                      "the reader of %s:%d to take what waits there" % (host, port))


# -- when a datagram arrived, by the kernel's clock ----------------------------------------------
_SO_TIMESTAMPNS = 35  # Linux (asm-generic/socket.h): SO_TIMESTAMPNS, and SCM_TIMESTAMPNS


def stamp_arrivals(sock):
    """Have the kernel stamp every datagram sock receives (SO_TIMESTAMPNS): recv_stamped() then
    gives its arrival time, which no scheduling delay of the test's process moves."""
    sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)


def recv_stamped(sock, timeout_s, size=2048):
    """(data, arrival time on time.time()'s clock) of the next datagram, or None after timeout_s."""
    import struct
    sock.settimeout(max(timeout_s, 0.0))
    try:
        data, anc, _flags, _addr = sock.recvmsg(size, socket.CMSG_SPACE(16))
    except (socket.timeout, BlockingIOError):
        return None
    t = time.time()
    for level, kind, payload in anc:
        if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(payload) >= 16:
            sec, ns = struct.unpack("@qq", payload[:16])
            t = sec + ns * 1e-9
    return data, t


def end_process(proc, timeout_s=10.0):
    """End a process this test started, by its pid: SIGTERM (as Ctrl-C would), then SIGKILL if
    it has not ended within timeout_s. Nothing if it has ended already."""
    if proc.poll() is not None:
        return
    os.kill(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout_s)
