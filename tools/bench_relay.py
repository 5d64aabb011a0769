"""Benchmark of the mocap relay on loopback with real UDP sockets (prints figures; not a test).

    python tools/bench_relay.py                  # 30 s per case: 6 robots at 360 Hz, 60 at 120 Hz
    python tools/bench_relay.py --duration-s 5 --record --multicast
    python tools/bench_relay.py --cases 1x360 --live   # and with a live view a client never reads

The chain, as in the lab: a FakeMotive (host.standin.fake_motive, its own process) streams NatNet
4.1 frames, unicast to the client (or multicast, --multicast) on 127.0.0.1 -> host.relay.mocap's
NatNetSource -> host.relay.relay.Relay (one per pack of six, every one handling the same frame) ->
sendto 127.0.0.1 robot ports, plain UDP sinks in a third process that count what arrives
(reading every 10 ms, not woken by each datagram: robots are other machines, and a sink woken
by each sendto would preempt the relay on a small host).
The bodies are the balance scenario's start pose (paper-sim), each pack 3 m from the next,
swaying 5 mm at 0.5 Hz; rate_hz = 1000, so every frame sends every robot a packet.

Figures, over the measurement window (after --warmup-s):
  relay latency   Relay.latencies: frame received by the NatNet client (time.monotonic()
                  after recv, before parsing) -> the last robot packet's sendto returned;
                  with several packs, to the last packet of the last pack
  end to end      the frame's NatNet transmit time stamp (the fake's perf_counter clock, one
                  CLOCK_MONOTONIC across processes on Linux) -> the same last sendto
  intake          received -> the relays start: NatNet parse and the Snapshot
  handle          the relays' own time per frame (on_snapshot of every pack)
  cpu             handle time / window: the share of one core the relays need
  frames          served (frame numbers the fake sent while measuring) = handled +
                  superseded (a newer frame arrived before the relay took it: backlog) +
                  missing (never arrived) ; the fake's own schedule slips are counted too
  packets         sent by the relays, received by the sinks
"""

import argparse
import json
import math
import os
import pathlib
import select
import socket
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

KEY = bytes(range(101, 133))  # a bench key (never a real pack's)
PACK_SPACING_M = 3.0  # packs side by side along x [m]
SWAY_M = 0.005  # every body sways this much along x [m] ...
SWAY_HZ = 0.5  # ... at this frequency
CHILD_START_TIMEOUT_S = 20.0
SINK_POLL_S = 0.01  # the sinks read what arrived this often [s]


# ---- the bodies (shared by the fake and the config) -------------------------------------------
def pack_poses():
    """Agents (x, y, heading) x6 and nodes (x, y, z) x3 of the balance scenario's start [m, rad]."""
    from sim_harness import scenario
    from sim_harness.placement import start_configuration
    st = start_configuration(scenario.load("balance"))
    return [(st.ax[i], st.ay[i], st.headings[i]) for i in range(6)], [tuple(n) for n in st.nodes]


def robot_body(k, i):
    return "p%dr%d" % (k, i)


def corner_body(k, j):
    return "p%dc%d" % (k, j)


def bodies_fn(n_packs):
    """bodies_fn(t) for FakeMotive: every pack's robots and corners in Motive's axes (Y up)."""
    agents, nodes = pack_poses()

    def motive(x, y, z):  # pack (Z up) -> Motive (Y up): inverse of host.relay.mocap.to_pack_frame
        return (x, z, -y)

    def fn(t):
        dx = SWAY_M * math.sin(2 * math.pi * SWAY_HZ * t)
        out = []
        for k in range(n_packs):
            ox = k * PACK_SPACING_M + dx
            for i, (x, y, h) in enumerate(agents):
                out.append((100 * k + i + 1, robot_body(k, i), motive(x + ox, y, 0.05),
                            (0.0, math.sin(h / 2), 0.0, math.cos(h / 2))))
            for j, (x, y, z) in enumerate(nodes):
                out.append((100 * k + 10 + j, corner_body(k, j), motive(x + ox, y, z), (0.0, 0.0, 0.0, 1.0)))
        return out
    return fn


def pack_config(k, ports, key_file, mode="onboard"):
    from host.relay import packconfig
    robots = "".join('[[robots]]\nid = %d\nbody = "%s"\naddress = "127.0.0.1"\nport = %d\n'
                     % (i, robot_body(k, i), ports[i]) for i in range(6))
    text = ('[pack]\npreset = "paper-sim"\nmode = "%s"\nkey_file = "%s"\nrate_hz = 1000\n'
            'room_m = 100\n'  # ten packs side by side reach 30 m from the origin
            '[mocap]\nsource = "natnet"\n[load]\ncorners = [%s]\n%s'
            % (mode, key_file, ", ".join('"%s"' % corner_body(k, j) for j in range(3)), robots))
    return packconfig.parse(__import__("tomllib").loads(text), "<bench pack %d>" % k)


# ---- child processes ------------------------------------------------------------------------------
def _serve_fake(args):
    from host.standin.fake_motive import FakeMotive
    fake = FakeMotive(bodies_fn(args.packs), version=(4, 1), rate_hz=args.rate_hz, command_port=0,
                      data_port=0, multicast=args.multicast, interface="127.0.0.1",
                      max_duration_s=args.serve_s)
    print(json.dumps({"command_port": fake.command_port, "data_port": fake.data_port}), flush=True)
    try:
        fake.start(args.serve_s)  # a daemon thread that ends by itself after serve_s ...
        select.select([sys.stdin.fileno()], [], [], args.serve_s)  # ... or when the parent closes stdin
    finally:
        stats = fake.stats()
        stats["next_frame"] = fake._k + fake.first_frame_number
        fake.stop()
    print(json.dumps(stats), flush=True)


def _serve_sinks(args):
    socks = []
    for _ in range(args.packs * 6):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        socks.append(s)
    counts = [0] * len(socks)
    print(json.dumps({"ports": [s.getsockname()[1] for s in socks]}), flush=True)
    end = time.monotonic() + args.serve_s
    index = {s.fileno(): n for n, s in enumerate(socks)}
    stdin = sys.stdin.fileno()
    while time.monotonic() < end:  # ends at serve_s, or when the parent closes stdin
        # every SINK_POLL_S, not on each datagram: robots are other machines, and a sink woken
        # by each sendto would preempt the relay on a small host
        r, _, _ = select.select([stdin], [], [], SINK_POLL_S)
        if r:
            break
        for s in socks:
            n = index[s.fileno()]
            for _ in range(1000):
                try:
                    s.recv(512)
                except BlockingIOError:
                    break
                counts[n] += 1
    for s in socks:  # what is still queued
        n = index[s.fileno()]
        for _ in range(100000):
            try:
                s.recv(512)
            except BlockingIOError:
                break
            counts[n] += 1
    print(json.dumps({"received": counts}), flush=True)


def _child(role, packs, rate_hz, serve_s, multicast):
    cmd = [sys.executable, str(pathlib.Path(__file__).resolve()), "--_serve", role, "--packs", str(packs),
           "--rate-hz", repr(rate_hz), "--_serve-s", repr(serve_s)]
    if multicast:
        cmd.append("--multicast")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, cwd=str(ROOT), env=env, text=True)
    r, _, _ = select.select([p.stdout], [], [], CHILD_START_TIMEOUT_S)
    line = p.stdout.readline() if r else ""
    if not line:
        p.kill()
        p.wait()
        raise RuntimeError("bench: the %s process did not start" % role)
    return p, json.loads(line)


def _finish_child(p, timeout_s=10.0):
    """Close the child's stdin (it then ends), return its last JSON line."""
    try:
        out, _ = p.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        p.kill()  # only this child, by its own handle
        out, _ = p.communicate()
    lines = [ln for ln in (out or "").splitlines() if ln.strip()]
    return json.loads(lines[-1]) if lines else {}


# ---- one case -------------------------------------------------------------------------------------
def _pct(xs, q):
    if not xs:
        return None
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))]


def run_case(packs=1, rate_hz=360.0, duration_s=30.0, warmup_s=1.0, multicast=False, mode="onboard",
             record=None, live=False):
    """Run the chain for warmup_s + duration_s; returns a dict of figures (see the module docstring).
    record: an MCAP path to record the first pack's session to (host.relay.recording); live: the
    first pack also serves a live view (host.live, as `pack relay --live`) to a Foxglove client
    that subscribes to every channel and then reads nothing (tests/live_client.py)."""
    from host.relay import mocap, relay as rl
    serve_s = warmup_s + duration_s + 15.0
    fake = sinks = None
    socks = []
    relays = []
    rec = view = quiet = None
    tmp = tempfile.TemporaryDirectory(prefix="bench-relay-")
    try:
        sinks, sink_info = _child("sinks", packs, rate_hz, serve_s, False)
        fake, fake_info = _child("fake", packs, rate_hz, serve_s, multicast)
        key_file = pathlib.Path(tmp.name) / "pack.key"
        key_file.write_text(KEY.hex())
        ports = sink_info["ports"]
        for k in range(packs):
            cfg = pack_config(k, ports[6 * k:6 * k + 6], key_file, mode)
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
            socks.append(s)
            if record is not None and k == 0:
                from host.relay.recording import Recorder
                rec = Recorder(record, config=cfg)
            if live and k == 0:
                from host.live.feeds import RelayFeed
                from host.live.server import LiveView
                if str(ROOT / "tests") not in sys.path:
                    sys.path.insert(0, str(ROOT / "tests"))
                from live_client import SilentClient
                view = LiveView("127.0.0.1", 0, name="bench")
                rec = RelayFeed(view, rec)
                quiet = SilentClient(view.port)
            relays.append(rl.Relay(cfg, cfg.key(), sock=s, recorder=rec if k == 0 else None))
            if rec is not None and k == 0:
                rec.attach(relays[0])
        src = mocap.NatNetSource("127.0.0.1", up_axis="y", command_port=fake_info["command_port"],
                                 local_ip="127.0.0.1", multicast=multicast)
        src.open()
        try:
            figures = _measure(src, relays, warmup_s, duration_s, rate_hz)
        finally:
            src.close()
    finally:
        fake_stats = _finish_child(fake) if fake is not None else {}
        sink_stats = _finish_child(sinks) if sinks is not None else {}
        for s in socks:
            s.close()
        if rec is not None:
            rec.close()
        if quiet is not None:
            quiet.vanish()
        if view is not None:
            live_sent = dict(view.published)
            view.close()
        tmp.cleanup()
    received = sum(sink_stats.get("received", []))
    figures.update(packs=packs, robots=6 * packs, rate_hz=rate_hz, mode=mode, multicast=multicast,
                   recording=record is not None, live=view is not None, packets_received=received,
                   fake_frames_sent=fake_stats.get("frames_sent"),
                   fake_frames_skipped=fake_stats.get("frames_skipped"))
    if record is not None:
        figures["recording_bytes"] = pathlib.Path(record).stat().st_size
    if view is not None:
        figures["live_published"] = live_sent
    return figures


def _measure(src, relays, warmup_s, duration_s, rate_hz):
    freq = src.client.server_info.high_res_clock_frequency if src.client.server_info else None
    e2e_ok = freq and time.get_clock_info("perf_counter").implementation.endswith("(CLOCK_MONOTONIC)")
    last = relays[-1]
    lat, e2e, handle, intake = [], [], [], []
    handled = 0
    flush_s = 0.0
    first_frame = last_frame = None
    stats0 = None
    t_start = time.monotonic()
    t_measure = t_start + warmup_s
    t_end = t_measure + duration_s
    next_status = t_start + 1.0
    measuring = False
    max_polls = int((warmup_s + duration_s) * (rate_hz + 200)) + 1000
    for _ in range(max_polls):  # host.relay.relay.run's loop, for every pack
        now = time.monotonic()
        if now >= t_end:
            break
        if not measuring and now >= t_measure:
            measuring = True
            stats0 = src.stats()
        snap = src.poll(0.01)
        if snap is not None:
            t0 = time.perf_counter()
            for r in relays:
                r.on_snapshot(snap)
            t1 = time.perf_counter()
            if measuring:
                handled += 1
                if first_frame is None:
                    first_frame = snap.frame_number
                last_frame = snap.frame_number
                handle.append(t1 - t0)
                intake.append(t0 - snap.received_s)  # perf_counter and monotonic: one clock here
                lat.append(last.latencies[-1])
                if e2e_ok:
                    e2e.append(t1 - src.client.last_frame.transmit_timestamp / freq)
        else:
            for r in relays:
                r.on_silence()
        for r in relays:
            r.drain()
            if r.recorder is not None:
                t2 = time.perf_counter()
                r.recorder.flush()
                if measuring:
                    flush_s += time.perf_counter() - t2
        if now >= next_status:
            for r in relays:
                r.status(1.0)
            next_status += 1.0
    stats1 = src.stats()
    window = time.monotonic() - t_measure
    d = {k: stats1[k] - stats0[k] for k in ("frames", "superseded", "missing_frames", "out_of_order")} \
        if stats0 else {}
    served = (last_frame - first_frame + 1) if first_frame is not None else 0
    sent = sum(link.sent + link.stops + link.pings for r in relays for link in r.links)  # all, as the sinks count
    stops = [w for r in relays for w in r.warnings]
    ms = lambda v: None if v is None else 1000.0 * v  # noqa: E731
    return {"window_s": window, "frames_served": served, "frames_handled": handled,
            "superseded": d.get("superseded"), "missing": d.get("missing_frames"),
            "out_of_order": d.get("out_of_order"), "frames_received": d.get("frames"),
            "latency_ms_p50": ms(_pct(lat, 0.5)), "latency_ms_p99": ms(_pct(lat, 0.99)),
            "latency_ms_max": ms(max(lat) if lat else None),
            "e2e_ms_p50": ms(_pct(e2e, 0.5)), "e2e_ms_p99": ms(_pct(e2e, 0.99)),
            "intake_ms_p50": ms(_pct(intake, 0.5)) if e2e_ok else None,
            "intake_ms_p99": ms(_pct(intake, 0.99)) if e2e_ok else None,
            "handle_ms_mean": ms(sum(handle) / len(handle)) if handle else None,
            "handle_ms_p99": ms(_pct(handle, 0.99)),
            "relay_cpu_fraction": sum(handle) / window if window > 0 else None,
            "record_ms_per_frame": ms(flush_s / handled) if handled and flush_s else None,
            "packets_sent": sent, "stops": stops[:5]}


# ---- the table --------------------------------------------------------------------------------------
def _f(v, fmt="%.3f"):
    return "-" if v is None else fmt % v


def table(rows):
    """The figures as a small text table (times in ms)."""
    head = ("case", "served", "handled", "supers.", "missing", "relay p50/p99/max", "intake p50/p99",
            "handle mean/p99", "e2e p50/p99", "cpu", "packets sent/recv")
    fmt = "%-27s %6s %7s %7s %7s  %-19s %-14s %-15s %-13s %4s  %s"
    lines = [fmt % head]
    for r in rows:
        case = "%d robots @ %g Hz%s%s" % (r["robots"], r["rate_hz"], " mcast" if r["multicast"] else "",
                                         " +rec" if r["recording"] else "")
        if r.get("live"):
            case += " +live"
        if r["mode"] != "onboard":
            case += " " + r["mode"]
        lines.append(fmt % (
            case, r["frames_served"], r["frames_handled"], r["superseded"], r["missing"],
            "%s/%s/%s" % (_f(r["latency_ms_p50"]), _f(r["latency_ms_p99"]), _f(r["latency_ms_max"], "%.2f")),
            "%s/%s" % (_f(r["intake_ms_p50"]), _f(r["intake_ms_p99"])),
            "%s/%s" % (_f(r["handle_ms_mean"]), _f(r["handle_ms_p99"])),
            "%s/%s" % (_f(r["e2e_ms_p50"]), _f(r["e2e_ms_p99"])),
            "%.0f%%" % (100 * (r["relay_cpu_fraction"] or 0)), "%d/%d" % (r["packets_sent"], r["packets_received"])))
    lines.append("times in ms; relay = intake (NatNet parse, snapshot) + handle (every pack's Relay.on_snapshot); "
                 "e2e adds the fake's send and the kernel's loopback")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration-s", type=float, default=30.0, help="measurement per case [s] (default 30)")
    ap.add_argument("--warmup-s", type=float, default=1.0)
    ap.add_argument("--multicast", action="store_true", help="the fake multicasts (default: unicast)")
    ap.add_argument("--record", action="store_true", help="add the 6-robot case with an MCAP recording")
    ap.add_argument("--offboard", action="store_true", help="add the 6-robot case in offboard mode")
    ap.add_argument("--live", action="store_true",
                    help="add the 6-robot case with a live view (host.live) and a client that reads nothing")
    ap.add_argument("--cases", default="1x360,10x120", help="packs x rate, comma separated (default 1x360,10x120)")
    ap.add_argument("--json", help="also write the figures here")
    ap.add_argument("--_serve", choices=("fake", "sinks"), help=argparse.SUPPRESS)
    ap.add_argument("--_serve-s", dest="serve_s", type=float, default=60.0, help=argparse.SUPPRESS)
    ap.add_argument("--packs", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--rate-hz", type=float, default=360.0, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args._serve == "fake":
        return _serve_fake(args) or 0
    if args._serve == "sinks":
        return _serve_sinks(args) or 0
    cases = []
    for c in args.cases.split(","):
        packs, _, rate = c.partition("x")
        cases.append((int(packs), float(rate), "onboard", False, False))
    if args.offboard:
        cases.append((1, 360.0, "offboard", False, False))
    if args.record:
        cases.append((1, 360.0, "onboard", True, False))
    if args.live:
        cases.append((1, 360.0, "onboard", False, True))
    rows = []
    print("relay bench: %g s per case after %g s warm-up, %s, %d cores" % (
        args.duration_s, args.warmup_s, "multicast" if args.multicast else "unicast", os.cpu_count() or 0),
        flush=True)
    keep = tempfile.TemporaryDirectory(prefix="bench-relay-")  # the recordings, removed at the end
    for packs, rate, mode, rec, live in cases:
        path = os.path.join(keep.name, "bench-%d.mcap" % len(rows)) if rec else None
        r = run_case(packs, rate, args.duration_s, args.warmup_s, args.multicast, mode, path, live)
        rows.append(r)
        print("  done: %d robots @ %g Hz%s" % (r["robots"], rate, " (recorded %d bytes)" % r["recording_bytes"]
                                               if rec else ""), flush=True)
    print(table(rows))
    for r in rows:
        if r["record_ms_per_frame"] is not None and r["recording"]:
            print("recording (host.relay.recording, MCAP zstd, flushed after each frame): %.3f ms per frame, "
                  "%d bytes for %.0f s" % (r["record_ms_per_frame"], r["recording_bytes"], r["window_s"]))
        if r.get("live_published"):
            print("live view (host.live, one client subscribed to every channel, reading nothing): %.3f ms "
                  "per frame after the packets; messages logged %s" % (
                      r["record_ms_per_frame"] or 0.0, ", ".join("%s %d" % kv for kv in r["live_published"].items())))
        if r["stops"]:
            print("note: %d robots @ %g Hz: %s" % (r["robots"], r["rate_hz"], "; ".join(r["stops"])))
    keep.cleanup()
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
        print("wrote %s" % args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
