"""Replay of a recorded relay session (host.relay.recording's MCAP files).

    src = ReplaySource("session.mcap", speed=1.0)     # a MocapSource like NatNetSource
    src.open(); snap = src.poll(0.01); src.close()

``ReplaySource`` yields the recorded Snapshots (/mocap/frame) in order: at the recorded pace
times ``speed`` (frames that fall due together: the newest is returned and the others are
counted ``superseded``, as a live source does), or, with ``speed=0``, as fast as they are
asked for. ``finished`` turns True after the last frame; host.relay.relay.run then ends.
``timebase``:
  "live" (default)  received_s is time.monotonic() when poll() returns the frame, and now() is
                    time.monotonic(): a relay runs on it as on a live source
                    (``[mocap] source = "replay"``, ``path = "session.mcap"`` in a pack config).
  "recording"       received_s is the recorded one and now() is the recording's clock (the
                    relay's clock as it handled each frame, handled_s), so a
                    Relay(now=src.now) makes the same decisions (packet rate limit, frame
                    timeout) as it made in the session. That clock is virtual: a poll(timeout_s)
                    that finds the next frame further than timeout_s ahead advances it by
                    timeout_s and returns None, as the relay saw silence; every frame is handed
                    over (none superseded). With speed > 0 each step is also waited for in wall
                    time (the recorded pace times speed), so the decisions are the same at any
                    speed.

``pack replay FILE.mcap``:
  --through relay --config PACK.toml   the recorded frames through a fresh Relay (the key from
      the config: it is never recorded); packets go nowhere unless --send; each frame's packets
      are compared with the recorded ones (decoded fields, robot and type; seq may differ). The
      relay runs in the recorded mode (a `pack relay --offboard` session replays offboard).
  --through sim [--config PACK.toml]   re-simulates from the first fully tracked frame (the
      recorded agents, headings and obstacles; the load solved on the assembly branch nearest
      the recorded nodes) with the simulator and the config's controller, and compares the
      recorded tilt, node heights and agent paths with the simulated ones. The config defaults
      to the one stored in the recording.

A recording cut short (the relay killed before close) replays up to its last complete chunk;
through the relay, the packets of the frames it holds are compared (but the last frame's, which
may lie past the cut), and the output says where it ends. A corrupt file is an error naming the
record and its byte offset (`FILE: corrupt MCAP (chunk at byte N: decompression failed)`).
"""

import dataclasses
import json
import math
import os
import pathlib
import socket
import sys
import time

from host.relay.mocap import MocapError, MocapSource, RigidBody, Snapshot, register_source

__all__ = ["ReplaySource", "ReplayError", "iter_frames", "read_packets", "recorded_config",
           "config_from_record", "PacketLog", "compare_packets", "replay_through_relay",
           "replay_through_sim", "do_replay", "add_replay", "TIMEBASES"]

TIMEBASES = ("live", "recording")
MAGIC = b"\x89MCAP0\r\n"
MAX_POLL_STEPS = 100000  # a poll sleeps at most this many times (bounded loop)


class ReplayError(Exception):
    """A recording cannot be read or replayed (one line)."""


# ---- reading --------------------------------------------------------------------------------
def _open(path):
    p = pathlib.Path(path)
    try:
        f = open(p, "rb")
    except OSError as e:
        raise ReplayError("cannot read %s: %s" % (p, e.strerror)) from None
    head = f.read(len(MAGIC))
    f.seek(0)
    if head != MAGIC:
        f.close()
        if head[:4] == b"\x0a\x0d\x0d\x0a":  # a pcapng section header: a Wireshark capture
            raise ReplayError("%s is a packet capture (pcapng), not a relay recording (MCAP): play it "
                              "to the relay as its mocap, [mocap] source = \"pcapng\", path = \"%s\" "
                              "(docs/LAB.md)" % (p, p))
        raise ReplayError("%s is not an MCAP file" % p)
    return f


def _reader_class():
    try:
        from mcap.reader import NonSeekingReader  # noqa: PLC0415  imported when used
    except ImportError:
        raise ReplayError("replay needs the 'mcap' package (pip install mcap)") from None
    return NonSeekingReader


def _records(f, path, info):
    """The records of an open MCAP file in file order, chunks opened; a file cut short ends the
    iteration with info["truncated_at"] (the byte where the incomplete record starts), a
    corrupt one raises ReplayError naming the record and its byte offset."""
    _reader_class()
    from mcap.exceptions import EndOfFile  # noqa: PLC0415
    from mcap.records import Chunk  # noqa: PLC0415
    from mcap.stream_reader import StreamReader, breakup_chunk  # noqa: PLC0415
    size = os.fstat(f.fileno()).st_size
    records = StreamReader(f, emit_chunks=True, record_size_limit=1 << 30).records
    pos = len(MAGIC)  # where the next record starts

    def cut_short():
        info["truncated_at"] = pos
        info["truncated"] = ("the recording ends early at byte %d (truncated; complete up to byte %d)"
                             % (size, pos))

    while True:
        try:
            rec = next(records)
        except StopIteration:
            return
        except EndOfFile:
            cut_short()
            return
        except Exception as e:  # noqa: BLE001  a record that does not parse
            if f.tell() >= size:  # it ran into the end of the file: cut short
                cut_short()
                return
            raise ReplayError("%s: corrupt MCAP (record at byte %d: %s)"
                              % (path, pos, str(e).splitlines()[0] if str(e) else type(e).__name__)) from None
        if isinstance(rec, Chunk):
            try:
                inner = breakup_chunk(rec, validate_crc=True)
            except Exception as e:  # noqa: BLE001  zstd/lz4 errors, a CRC mismatch
                if f.tell() >= size:
                    cut_short()
                    return
                what = "CRC mismatch" if "crc" in type(e).__name__.lower() else "decompression failed"
                raise ReplayError("%s: corrupt MCAP (chunk at byte %d: %s)" % (path, pos, what)) from None
            yield from inner
        else:
            yield rec
        pos = f.tell()


def _iter(path, topics, info=None):
    """(topic, message dict) in file order. A truncated tail ends the iteration (info["truncated"],
    info["truncated_at"]); a corrupt record raises ReplayError("FILE: corrupt MCAP (...)")."""
    from mcap.records import Channel, Message  # noqa: PLC0415
    info = {} if info is None else info
    f = _open(path)
    channels = {}
    try:
        for rec in _records(f, path, info):
            if isinstance(rec, Channel):
                channels[rec.id] = rec.topic
            elif isinstance(rec, Message):
                topic = channels.get(rec.channel_id)
                if topic is None or (topics is not None and topic not in topics):
                    continue
                try:
                    yield topic, json.loads(rec.data)
                except ValueError:
                    info["bad_messages"] = info.get("bad_messages", 0) + 1
    finally:
        f.close()


def _v(d, keys, default=0.0):
    return tuple(float(d.get(k, default)) if d.get(k) is not None else default for k in keys)


def snapshot_of(rec, received_s=None):
    """A /mocap/frame message dict -> host.relay.mocap.Snapshot (received_s: override)."""
    bodies = {}
    for b in rec.get("bodies", ()):
        name = b["name"]
        bodies[name] = RigidBody(b.get("id"), name, _v(b["position"], "xyz"),
                                 _v(b["orientation"], "xyzw"), bool(b.get("tracking_valid")),
                                 b.get("mean_error"))
    return Snapshot(rec["time_s"], rec.get("frame_number", 0),
                    rec["received_s"] if received_s is None else received_s,
                    rec.get("latency"), bodies)


def iter_frames(path, info=None):
    """(message dict, Snapshot with its recorded received_s) for each /mocap/frame, in order."""
    for _topic, rec in _iter(path, ["/mocap/frame"], info):
        yield rec, snapshot_of(rec)


def read_packets(path, info=None):
    """{mocap_seq: [packet message dicts in order]} of /relay/packet."""
    out = {}
    for _topic, rec in _iter(path, ["/relay/packet"], info):
        out.setdefault(rec.get("mocap_seq", 0), []).append(rec)
    return out


def recorded_config(path):
    """The pack config dict stored in the recording's "pack" metadata, or None."""
    NonSeekingReader = _reader_class()
    f = _open(path)
    try:
        for m in NonSeekingReader(f).iter_metadata():
            if m.name == "pack" and "config" in m.metadata:
                return json.loads(m.metadata["config"])
    except Exception:  # a cut-short file has its metadata at the end: none
        return None
    finally:
        f.close()
    return None


def config_from_record(d):
    """A host.relay.packconfig.PackConfig from recorded_config()'s dict (key_file left empty)."""
    from host.relay import packconfig  # noqa: PLC0415
    known = {f.name for f in dataclasses.fields(packconfig.PackConfig)}
    d = {k: v for k, v in d.items() if k in known}
    d["robots"] = [packconfig.Robot(**r) for r in d.get("robots", ())]
    if d.get("goal") is not None:
        d["goal"] = tuple(d["goal"])
    if d.get("node_offsets") is not None:
        d["node_offsets"] = [tuple(o) for o in d["node_offsets"]]
    d["obstacle_bodies"] = [tuple(o) for o in d.get("obstacle_bodies", ())]
    return packconfig.PackConfig(**d)


# ---- the source -----------------------------------------------------------------------------
class ReplaySource(MocapSource):
    """The recorded frames of an MCAP file as a mocap source (see the module docstring)."""

    name = "replay"

    def __init__(self, path, speed=1.0, timebase="live"):
        self.path = str(path)
        if isinstance(speed, bool) or not isinstance(speed, (int, float)) or not (
                math.isfinite(speed) and speed >= 0):
            raise MocapError("replay: speed must be a number >= 0 (0: as fast as possible), got %r" % (speed,))
        if timebase not in TIMEBASES:
            raise MocapError("replay: timebase must be 'live' or 'recording', got %r" % (timebase,))
        if not pathlib.Path(self.path).is_file():
            raise MocapError("replay: no recording at %s" % self.path)
        self.speed = float(speed)
        self.timebase = timebase
        self.info = {}
        self._it = None
        self._next = None  # (the relay's clock then: handled_s or received_s, Snapshot) of the next frame
        self._r0 = self._w0 = None
        self._vnow = 0.0
        self.finished = False
        self._counters = {"frames": 0, "returned": 0, "superseded": 0}

    def open(self):
        self.close()
        self._next = None
        self.info = {}
        try:
            self._it = iter_frames(self.path, self.info)
            self._advance()
        except ReplayError as e:
            raise MocapError("replay: %s" % e) from None
        if self._next is None:
            raise MocapError("replay: %s has no /mocap/frame messages%s"
                             % (self.path, ": %s" % self.info["truncated"] if "truncated" in self.info else ""))
        self._r0 = self._vnow = self._next[0]
        self._w0 = None
        self.finished = False
        return self

    def _advance(self):
        try:
            _rec, snap = next(self._it)
        except StopIteration:
            self._next = None
            return
        except ReplayError as e:
            if self._next is None:  # nothing read yet: open() says so
                raise
            self.info["corrupt"] = str(e)  # the frames before it were replayed
            self._next = None
            return
        t = _rec.get("handled_s")  # the relay's clock as it handled the frame, if recorded
        if t is None:
            t = snap.received_s
        if self._next is not None and t < self._next[0]:  # never step back in time
            t = self._next[0]
        self._next = (t, snap)
        self._counters["frames"] += 1

    def now(self):
        """The clock a Relay should run on: time.monotonic(), or the recording's (timebase)."""
        if self.timebase == "live":
            return time.monotonic()
        return self._vnow

    def _take(self, due_by=None):
        """Return the next frame; with due_by (a wall time), skip to the newest frame due by then."""
        while True:
            t, snap = self._next
            self._advance()
            if due_by is not None and self._next is not None and self._due(self._next[0]) <= due_by:
                self._counters["superseded"] += 1
                continue
            break
        if self._next is None:
            self.finished = True
        self._counters["returned"] += 1
        if self.timebase == "live":
            return snap._replace(received_s=time.monotonic())
        self._vnow = max(self._vnow, t)
        return snap

    def _due(self, t):
        return self._w0 + (t - self._r0) / self.speed

    def poll(self, timeout_s: float = 0.0):
        if self._it is None:
            return None
        timeout_s = max(0.0, float(timeout_s))
        if self.speed == 0.0:
            if self._next is None:
                if self.timebase == "live":
                    time.sleep(timeout_s)
                else:
                    self._vnow += timeout_s
                return None
            if self.timebase == "recording" and self._next[0] - self._vnow > timeout_s:
                self._vnow += timeout_s  # silence in the recording: the relay waited this long
                return None
            return self._take()
        start = time.monotonic()
        if self._w0 is None:
            self._w0 = start
        if self.timebase == "recording":
            return self._poll_recording(timeout_s)
        deadline = start + timeout_s
        for _ in range(MAX_POLL_STEPS):
            now = time.monotonic()
            if self._next is None:
                if now < deadline:
                    time.sleep(deadline - now)
                return None
            due = self._due(self._next[0])
            if due <= now:
                return self._take(due_by=now)
            if now >= deadline:
                return None
            time.sleep(min(due, deadline) - now)
        return None

    def _poll_recording(self, timeout_s):
        """The recording's clock at `speed` times the recorded pace: the same steps as with speed
        0 (every frame handed over at its recorded time, never one superseded; silence advances
        the clock by the timeout), each waited for in wall time. So a relay on now() makes the
        recorded decisions at any speed, as `--check` needs."""
        target = self._vnow + timeout_s
        if self._next is not None and self._next[0] <= target:
            self._wait_until(self._due(self._next[0]))
            return self._take()
        self._wait_until(self._due(target))
        self._vnow = target
        return None

    @staticmethod
    def _wait_until(wall):
        left = wall - time.monotonic()
        if left > 0:
            time.sleep(left)

    def close(self):
        if self._it is not None:
            self._it.close()
        self._it = None

    def stats(self) -> dict:
        out = dict(self._counters)
        out["finished"] = self.finished
        out.update(self.info)
        return out


register_source("replay", ReplaySource)


# ---- through the relay ----------------------------------------------------------------------
class PacketLog:
    """A recorder (host.relay.relay's interface) that keeps each frame's packets as /relay/packet
    dicts in memory, grouped by frame as in a recording; `also` receives every call too."""

    def __init__(self, also=None):
        self.frames = 0
        self.groups = {}
        self.also = also

    def mocap(self, snap):
        self.frames += 1
        if self.also is not None:
            self.also.mocap(snap)

    def packet(self, robot_id, data):
        from host.relay.recording import packet_record  # noqa: PLC0415
        self.groups.setdefault(self.frames, []).append(packet_record(robot_id, data, self.frames))
        if self.also is not None:
            self.also.packet(robot_id, data)

    def telemetry(self, robot_id, fields):
        if self.also is not None:
            self.also.telemetry(robot_id, fields)

    def status(self, s):
        if self.also is not None:
            self.also.status(s)

    def flush(self):
        if self.also is not None and hasattr(self.also, "flush"):
            self.also.flush()


def _key(p):
    return (p["robot_id"], p["type"], p["sender"], p["dest"], json.dumps(p["fields"], sort_keys=True))


def compare_packets(recorded, replayed, max_examples=5):
    """Compare {mocap_seq: [packet dicts]} groups: robot, type, sender, dest and decoded fields
    must be equal and in the same order within each frame (seq and tag may differ)."""
    same = differ = missing = extra = 0
    examples = []
    for seq in sorted(set(recorded) | set(replayed)):
        a, b = recorded.get(seq, []), replayed.get(seq, [])
        for k in range(max(len(a), len(b))):
            if k >= len(b):
                missing += 1
                what = "recorded packet not sent in the replay: robot %d %s" % (a[k]["robot_id"], a[k]["type"])
            elif k >= len(a):
                extra += 1
                what = "replay sent an extra packet: robot %d %s" % (b[k]["robot_id"], b[k]["type"])
            elif _key(a[k]) == _key(b[k]):
                same += 1
                continue
            else:
                differ += 1
                fa, fb = a[k]["fields"] or {}, b[k]["fields"] or {}
                keys = [f for f in sorted(set(fa) | set(fb)) if fa.get(f) != fb.get(f)]
                what = ("robot %d %s/%s differs in %s" % (a[k]["robot_id"], a[k]["type"], b[k]["type"],
                                                           ", ".join(keys) or "robot/type/address"))
            if len(examples) < max_examples:
                examples.append("frame %d packet %d: %s" % (seq, k, what))
    return {"identical": same, "different": differ, "missing": missing, "extra": extra,
            "equal": differ == 0 and missing == 0 and extra == 0, "examples": examples}


def _config_diff(cfg, path):
    from host.relay.recording import config_record  # noqa: PLC0415
    rec = recorded_config(path)
    if rec is None:
        return None
    now = json.loads(json.dumps(config_record(cfg)))
    skip = {"path"}
    return sorted(k for k in set(rec) | set(now) if k not in skip and rec.get(k) != now.get(k))


def recorded_mode(path, packets=None):
    """The mode the recorded relay ran in: from the recorded config, else from its packets
    (velocities: offboard, measurements: onboard); None if neither says."""
    rec = recorded_config(path)
    if rec and rec.get("mode") in ("onboard", "offboard"):
        return rec["mode"]
    types = {p.get("type") for group in (packets or {}).values() for p in group}
    if "velocity" in types and "measurement" not in types:
        return "offboard"
    if "measurement" in types and "velocity" not in types:
        return "onboard"
    return None


def replay_through_relay(path, cfg, key, speed=0.0, sock=None, recorder=None, print_fn=None):
    """Feed the recording through a fresh Relay(cfg, key) on the recording's clock; returns a
    summary with the packet comparison. The relay runs in the mode the recording was made in
    (a session of `pack relay --offboard` replays offboard whatever the config says; summary
    "mode_from_recording"). sock None: packets go nowhere (robot addresses are not resolved);
    recorder: also record the replayed session there. A recording cut short is compared over the
    frames it holds but its last (whose packets may lie past the cut): summary "truncated",
    "compared_frames"."""
    from host.relay import relay as rl  # noqa: PLC0415
    info = {}
    recorded = read_packets(path, info)  # first: a corrupt file is an error before anything runs
    mode = recorded_mode(path, recorded)
    mode_note = None
    if mode is not None and mode != cfg.mode:
        index = getattr(cfg, "robot_index", {})
        cfg = dataclasses.replace(cfg, mode=mode)
        cfg.robot_index = index
        mode_note = mode
    src = ReplaySource(path, speed=speed, timebase="recording")
    log = PacketLog(also=recorder)
    resolve = (lambda h: h) if sock is None else socket.gethostbyname
    r = rl.Relay(cfg, key, sock=sock, now=src.now, resolve=resolve, recorder=log)
    if recorder is not None and hasattr(recorder, "attach"):
        recorder.attach(r)
    try:
        src.open()
    except MocapError as e:
        raise ReplayError(str(e).removeprefix("replay: ")) from None
    wall = time.monotonic()
    try:
        rl.run(r, src, duration_s=None, print_fn=print_fn or (lambda line: None))
    finally:
        src.close()
    wall = time.monotonic() - wall
    if "corrupt" in src.info:
        raise ReplayError(src.info["corrupt"])
    out = {"recording": str(path), "through": "relay", "speed": speed, "mode": cfg.mode,
           "mode_from_recording": mode_note, "frames": log.frames,
           "recorded_frames": src.stats()["frames"], "superseded": src.stats()["superseded"],
           "packets": sum(len(g) for g in log.groups.values()),
           "recorded_packets": sum(len(g) for g in recorded.values()), "wall_s": wall,
           "warnings": r.warnings[:20], "config_differs_in": _config_diff(cfg, path)}
    replayed = log.groups
    if "truncated" in info or "truncated" in src.info:
        out["truncated"] = info.get("truncated") or src.info.get("truncated")
        k = src.stats()["frames"] - 1  # the last frame's packets may lie past the cut
        recorded = {seq: g for seq, g in recorded.items() if seq <= k}
        replayed = {seq: g for seq, g in replayed.items() if seq <= k}
        out["compared_frames"] = max(k, 0)
    out["compare"] = compare_packets(recorded, replayed)
    return out


# ---- through the simulator ------------------------------------------------------------------
_DUMMY_KEY = bytes(range(1, 33))  # the estimator never signs anything


def _settle(ts, tilts, bound):
    """Time (from ts[0]) after which the tilt stays below bound, None if it ends above."""
    last = None
    for t, v in zip(ts, tilts):
        if v >= bound:
            last = t
    if last is None:
        return 0.0
    if last >= ts[-1]:
        return None
    k = ts.index(last)
    return ts[k + 1] - ts[0]


def replay_through_sim(path, cfg=None, every_s=1.0):
    """Re-simulate from the recording's first fully tracked frame and compare (see the module
    docstring). Returns (summary dict, rows: one per frame compared)."""
    from host.relay import relay as rl  # noqa: PLC0415
    from shared_algo.params import N_AGENTS  # noqa: PLC0415
    from sim_harness import runner, scenario  # noqa: PLC0415
    from sim_harness.worlds.kinematics import Pack, all_branches  # noqa: PLC0415
    from sim_harness.metrics import TILT_BOUND_DEG  # noqa: PLC0415
    from sim_harness.placement import Start  # noqa: PLC0415
    if cfg is None:
        d = recorded_config(path)
        if d is None:
            raise ReplayError("%s holds no pack config: give --config PACK.toml" % path)
        cfg = config_from_record(d)
    est = rl.Relay(cfg, _DUMMY_KEY, sock=None, resolve=lambda h: h)
    info = {}
    recs = []  # (t, ax, ay, headings, nodes, tilt, discs)
    for _rec, snap in iter_frames(path, info):
        agents_ok, load_ok = est.estimate(snap)
        st = est.state
        if not recs and not (all(agents_ok) and load_ok):
            continue  # the start needs every body
        ok = all(agents_ok) and load_ok
        recs.append((snap.time_s, st.ax[:], st.ay[:], st.heading[:],
                     [(st.nx[j], st.ny[j], st.nz[j]) for j in range(3)],
                     est.tilt_deg if load_ok else None, list(st.discs), ok))
    if len(recs) < 2:
        raise ReplayError("%s: fewer than 2 frames with every agent and the load tracked%s"
                          % (path, " (%s)" % info["truncated"] if "truncated" in info else ""))
    t0 = recs[0][0]
    span = recs[-1][0] - t0
    if not span > 0:
        raise ReplayError("%s: the frames' time stamps do not advance" % path)
    dts = sorted(b[0] - a[0] for a, b in zip(recs, recs[1:]) if b[0] > a[0])
    mocap_hz = 1.0 / dts[len(dts) // 2]
    rate = max(1.0, min(1000.0, cfg.rate_hz, mocap_hz))
    sc = scenario.Scenario(name="replay", preset=cfg.preset, goal=cfg.goal, duration_s=span,
                           rate_hz=rate, sensor_range_m=cfg.sensor_range_m,
                           controller=cfg.controller, gains=dict(cfg.gains),
                           discs=[tuple(c) for c in recs[0][6]])
    g = sc.geometry
    _t, ax, ay, headings, nodes, tilt0, _d, _ok = recs[0]
    best, fit = None, math.inf
    for phi in all_branches(g, ax, ay):  # the assembly nearest the recorded nodes
        p = Pack(g)
        p.ax[:], p.ay[:], p.phi[:] = ax, ay, phi
        p._set_nodes(ax, ay, phi)
        err = max(math.dist((p.nx[j], p.ny[j], p.nz[j]), nodes[j]) for j in range(3))
        if err < fit:
            best, fit = p, err
    if best is None:
        raise ReplayError("%s: the load cannot be assembled on the first frame's agent positions "
                          "(preset %s)" % (path, cfg.preset))
    sim_nodes = [(best.nx[j], best.ny[j], best.nz[j]) for j in range(3)]
    start = Start(ax, ay, headings, sim_nodes, best, 0.0, 0.0, [], best.centre()[2],
                  ["start solved from the recorded agents: nodes within %.1f mm of the recorded" % (1000 * fit)])
    run = runner.run(sc, start=start, horizon_s=span)
    tr = run.trace
    rows = []
    next_row = 0.0
    max_tilt_diff = max_dev = max_dz = 0.0
    ts, rec_tilt, sim_tilt = [], [], []
    for t, ax, ay, _h, nodes, tilt, _d, ok in recs:
        k = int(round((t - t0) * rate))
        if k >= len(tr.t) or not ok:
            continue
        sa, sn = tr.agents[k], tr.nodes[k]
        dev = max(math.hypot(ax[i] - sa[2 * i], ay[i] - sa[2 * i + 1]) for i in range(N_AGENTS))
        dz = max(abs(nodes[j][2] - sn[3 * j + 2]) for j in range(3))
        row = {"t": t - t0, "tilt_rec_deg": tilt, "tilt_sim_deg": tr.tilt[k],
               "node_z_rec_m": [n[2] for n in nodes], "node_z_sim_m": [sn[3 * j + 2] for j in range(3)],
               "agent_dev_m": dev}
        ts.append(t - t0)
        rec_tilt.append(tilt)
        sim_tilt.append(tr.tilt[k])
        max_tilt_diff = max(max_tilt_diff, abs(tilt - tr.tilt[k]))
        max_dev = max(max_dev, dev)
        max_dz = max(max_dz, dz)
        if t - t0 >= next_row - 1e-9:
            rows.append(row)
            next_row += every_s
    if rows and rows[-1]["t"] != ts[-1]:
        rows.append(row)
    summary = {"recording": str(path), "through": "sim", "preset": cfg.preset,
               "controller": cfg.controller, "frames": len(ts), "duration_s": span,
               "mocap_hz": mocap_hz, "sim_rate_hz": rate, "start_fit_m": fit,
               "notes": start.notes, "start_tilt_deg": tilt0,
               "settle_rec_s": _settle(ts, rec_tilt, TILT_BOUND_DEG),
               "settle_sim_s": _settle(ts, sim_tilt, TILT_BOUND_DEG),
               "final_tilt_rec_deg": rec_tilt[-1], "final_tilt_sim_deg": sim_tilt[-1],
               "max_tilt_diff_deg": max_tilt_diff, "max_node_z_diff_m": max_dz,
               "max_agent_dev_m": max_dev, "sim": run.metrics.summary()}
    if "truncated" in info:
        summary["truncated"] = info["truncated"]
    return summary, rows


# ---- the command ----------------------------------------------------------------------------
def _fmt_s(v):
    return "never" if v is None else "%.2f s" % v


def _check_out_path(flag, path):
    """An output file's folder must exist (nothing is created outside what the user made)."""
    if path is None:
        return
    if pathlib.Path(path).is_dir():
        raise ReplayError("%s %s: is a folder; give a file name (%s/replay.json)" % (flag, path, path))
    parent = pathlib.Path(path).absolute().parent
    if not parent.is_dir():
        raise ReplayError("%s %s: no folder %s (make it first)" % (flag, path, parent))


def do_replay(args):
    from host.relay import packconfig  # noqa: PLC0415
    from host.args import PackError  # noqa: PLC0415
    from host.relay.recording import Recorder, RecordingError  # noqa: PLC0415
    if args.speed < 0 or not math.isfinite(args.speed):
        raise PackError("--speed must be >= 0 (0: as fast as possible), got %g" % args.speed)
    if not (args.every_s > 0 and math.isfinite(args.every_s)):
        raise PackError("--every-s must be a number > 0, got %g" % args.every_s)
    if args.through == "sim":
        relay_only = [f for f, on in (("--check", args.check), ("--send", args.send), ("--record", args.record),
                                      ("--live", getattr(args, "live", None) is not None)) if on]
        if relay_only:
            raise PackError("%s: only with --through relay (it compares the replayed packets with the recorded "
                            "ones; --through sim re-simulates and reports the differences)" % ", ".join(relay_only))
    if not pathlib.Path(args.file).is_file():
        raise PackError("no recording at %s" % args.file)
    try:
        _check_out_path("--json", args.json)
        _check_out_path("--record", args.record)
    except ReplayError as e:
        raise PackError(str(e)) from None
    cfg = None
    try:
        if args.config:
            cfg = packconfig.load(args.config)
            if args.through == "relay":
                key = cfg.key()
    except packconfig.PackConfigError as e:
        raise PackError(str(e)) from None
    if args.through == "sim":
        try:
            summary, rows = replay_through_sim(args.file, cfg, every_s=args.every_s)
        except (ReplayError, ValueError) as e:
            raise PackError(str(e).splitlines()[0]) from None
        print("%s through the simulator (%s, %s controller, %.0f Hz frames, sim at %g Hz, %d frames, %.2f s):"
              % (args.file, summary["preset"], summary["controller"], summary["mocap_hz"],
                 summary["sim_rate_hz"], summary["frames"], summary["duration_s"]))
        print("  " + summary["notes"][0])
        print("  %7s  %8s %8s  %-20s %-20s %9s" % ("t [s]", "tilt rec", "tilt sim", "node z rec [m]",
                                                  "node z sim [m]", "agent dev"))
        for r in rows:
            print("  %7.2f  %8.2f %8.2f  %-20s %-20s %7.1fmm" % (
                r["t"], r["tilt_rec_deg"], r["tilt_sim_deg"], " ".join("%.3f" % z for z in r["node_z_rec_m"]),
                " ".join("%.3f" % z for z in r["node_z_sim_m"]), 1000 * r["agent_dev_m"]))
        print("  below 2 deg for good after: recorded %s, simulated %s; largest differences: tilt %.2f deg, "
              "node height %.1f mm, agent position %.1f mm"
              % (_fmt_s(summary["settle_rec_s"]), _fmt_s(summary["settle_sim_s"]), summary["max_tilt_diff_deg"],
                 1000 * summary["max_node_z_diff_m"], 1000 * summary["max_agent_dev_m"]))
        if "truncated" in summary:
            print("  note: %s: compared the first %d frames" % (summary["truncated"], summary["frames"]))
        summary["rows"] = rows
    else:
        if cfg is None:
            raise PackError("--through relay needs --config PACK.toml (the pack key is never recorded)")
        from host.live.server import LiveError  # noqa: PLC0415
        sock = rec = live = None
        try:
            if args.record:
                rec = Recorder(args.record, config=cfg)
            if getattr(args, "live", None) is not None:  # the replayed relay's view, as `pack relay --live`
                from host.live.feeds import RelayFeed, start  # noqa: PLC0415
                live = start(args.live, "replay", print_fn=lambda line: print(line, flush=True))
                rec = RelayFeed(live, rec)
            if args.send:
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sock.bind((args.bind, 0))
                sock.setblocking(False)
            summary = replay_through_relay(args.file, cfg, key, speed=args.speed, sock=sock, recorder=rec,
                                           print_fn=None if args.quiet else print)
        except (ReplayError, MocapError, RecordingError, LiveError) as e:
            raise PackError(str(e).removeprefix("replay: ")) from None
        except OSError as e:
            raise PackError("cannot send to the robots: %s" % e) from None
        finally:
            if sock is not None:
                sock.close()
            if rec is not None:
                try:
                    rec.close()
                except RecordingError as e:
                    print("pack: replay: --record: %s" % e, file=sys.stderr)
            if live is not None:
                live.close()
        c = summary["compare"]
        print("%s through the relay (%s mode, speed %g%s): %d frames, %d packets (recorded %d): "
              "%d identical, %d different, %d missing, %d extra"
              % (args.file, summary["mode"], args.speed, ", sent to the robots" if args.send else ", not sent",
                 summary["frames"], summary["packets"], summary["recorded_packets"], c["identical"],
                 c["different"], c["missing"], c["extra"]))
        for e in c["examples"]:
            print("  " + e)
        if summary["mode_from_recording"]:
            print("  note: the recording was made in %s mode (pack relay%s): replayed %s, not as the config's %s"
                  % (summary["mode"], " --offboard" if summary["mode"] == "offboard" else "", summary["mode"],
                     cfg.mode))
        if summary["config_differs_in"]:
            print("  note: the config differs from the recorded one in: " + ", ".join(summary["config_differs_in"]))
        if "truncated" in summary:
            print("  note: %s: compared the first %d frames" % (summary["truncated"], summary["compared_frames"]))
    if args.json:
        p = pathlib.Path(args.json)
        try:
            p.write_text(json.dumps(summary, indent=2, default=float) + "\n")
        except OSError as e:
            raise PackError("--json %s: cannot write (%s)" % (p, e.strerror)) from None
        print("wrote %s" % p)
    if args.through == "relay" and args.check and not summary["compare"]["equal"]:
        return 2
    return 0


def add_replay(p):
    p.epilog = ("--through relay: the recorded frames through a fresh relay on the recording's clock "
                "(same rate limits and timeouts), each frame's packets compared with the recorded ones; "
                "nothing is sent unless --send. --through sim: re-simulated from the first fully tracked "
                "frame and compared (tilt, node heights, agent paths).")
    p.add_argument("file", help="a recording (pack relay --record FILE.mcap)")
    p.add_argument("--through", choices=("relay", "sim"), default="relay")
    p.add_argument("--config", help="the pack config (TOML); needed for --through relay (the key); "
                                    "--through sim defaults to the recorded one")
    p.add_argument("--speed", type=float, default=1.0,
                   help="1: the recorded pace (default), 2: twice as fast, 0: as fast as possible")
    p.add_argument("--send", action="store_true", help="--through relay: really send to the robots' addresses")
    p.add_argument("--bind", default="0.0.0.0", help="with --send: local address to send from")
    p.add_argument("--record", help="--through relay: record the replayed session to this MCAP file")
    from host.live.server import add_live_flag  # noqa: PLC0415
    add_live_flag(p)  # --through relay: the replayed relay's live view
    p.add_argument("--check", action="store_true", help="--through relay: exit 2 if any packet differs "
                   "(of a recording cut short: of the frames it holds)")
    p.add_argument("--every-s", type=float, default=1.0, help="--through sim: a table row every this many seconds")
    p.add_argument("--quiet", action="store_true", help="no status lines")
    p.add_argument("--json", help="also write the summary here")
