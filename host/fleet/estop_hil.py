"""E-stop acknowledgement times, host-in-the-loop: six robots (the real firmware on the
MicroPython unix port, host/fleet/soak.py's FirmwareProcess) on 127.0.0.10..15, one UDP port, armed
and running while a stand-in relay sends each one measurements at 50 Hz; then `pack estop` as the
user runs it (commands.send, a pack file and key in a temporary pack home), round after round.

    python -m host.fleet.estop_hil [--rounds 20] [--load-hz 50]

Prints, per robot, the time from the first e-stop packet sent to its acknowledgement: median,
95th percentile and maximum over the rounds, how many were within 100 ms, and in how many rounds
the packet had to be sent again (resent every 10 ms until acknowledged).
"""
import argparse
import os
import socket
import sys
import tempfile
import threading
import time

from host.fleet import commands, firmware, home, soak
from shared_algo import wire

N = 6


def _relay(key, robots, hz, stop, example):
    """Measurements to every robot at hz, as the relay would (sender wire.HOST): a robot
    whose boot nonce it does not know yet is pinged (every 10th period) and learnt from the
    telemetry that answers."""
    tx = wire.Sender(key, wire.HOST)
    rx = wire.Receiver(key, wire.HOST, tx.nonce)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setblocking(False)
    m = example()
    t0 = time.monotonic()
    k = 0
    while not stop.is_set():
        m.t = time.monotonic() - t0
        for rid, addr in robots.items():
            if tx.bound(rid) is None and k % 10 == 0:
                s.sendto(tx.command(rid, 0, wire.PING), addr)
            s.sendto(tx.measurement(rid, m), addr)
        try:
            for _ in range(100):  # telemetry back: its nonce kept, the rest dropped
                kind, x = rx.decode(s.recv(512))
                if kind == wire.TELEMETRY:
                    tx.bind(rx.sender, rx.from_nonce, x["seen"])
        except OSError:
            pass
        k += 1
        stop.wait(max(0.0, t0 + k / hz - time.monotonic()))
    s.close()


def measure(rounds=20, load_hz=50.0, out=print):
    """-> {robot id: [link.Ack per round]} (.ms: first packet sent to acknowledgement)"""
    old = os.environ.get(home.ENV)
    tmp = tempfile.mkdtemp(prefix="pack-estop-")
    os.environ[home.ENV] = tmp
    fws = []
    stop = threading.Event()
    relay = None
    try:
        key = home.create_key(home.ensure_home() / "key.hex")
        port = soak.free_port()
        robots = {i: ("127.0.0.%d" % (10 + i), port) for i in range(N)}
        (home.home() / "pack.toml").write_text(
            "[pack]\nport = %d\n" % port +
            "".join("[[robot]]\nid = %d\naddress = \"%s\"\n" % (i, robots[i][0]) for i in robots))
        fws = [soak.FirmwareProcess({"id": i, "port": port, "bind": robots[i][0]}, key=key)
               for i in robots]
        if load_hz:
            relay = threading.Thread(target=_relay, args=(key, robots, load_hz, stop,
                                                          soak.example_measurement), daemon=True)
            relay.start()
        quiet = [].append
        times = {i: [] for i in robots}
        for r in range(rounds):
            commands.send("arm", out=quiet)
            commands.send("start", out=quiet)
            time.sleep(0.05)  # running on the relay's measurements
            acks = commands.send("estop", out=quiet)
            for i, a in acks.items():
                times[i].append(a)
            commands.send("clear-estop", out=quiet)
        for f in fws:
            if f.proc.poll() is not None:
                raise RuntimeError("robot exited:\n" + f.console())
        return times
    finally:
        stop.set()
        if relay is not None:
            relay.join(timeout=2)
        for f in fws:
            f.close()
        if old is None:
            os.environ.pop(home.ENV, None)
        else:
            os.environ[home.ENV] = old
        import shutil
        shutil.rmtree(tmp, ignore_errors=True)


def report(acks):
    lines = ["robot  median     p95       max       within 100 ms  resent"]
    for i in sorted(acks):
        t = sorted(a.ms if a.ms is not None else float("inf") for a in acks[i])
        n = len(t)
        lines.append("%-6d %6.2f ms  %6.2f ms  %6.2f ms  %3d/%-3d        %d" % (
            i, t[n // 2], t[min(n - 1, int(n * 0.95))], t[-1],
            sum(x <= commands.ESTOP_WITHIN_MS for x in t), n,
            sum(a.sends > 1 for a in acks[i])))
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="estop_hil", description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--load-hz", type=float, default=50.0,
                    help="measurements per second to each robot meanwhile (0: none)")
    args = ap.parse_args(argv)
    t = measure(args.rounds, args.load_hz)
    print("e-stop ack times, %d rounds, 6 robots on the MicroPython unix port (real firmware), "
          "loopback UDP, relay load %g Hz:" % (args.rounds, args.load_hz))
    print(report(t))
    return 0


if __name__ == "__main__":
    sys.exit(main())
