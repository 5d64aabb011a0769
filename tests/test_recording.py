"""Recording a relay session to MCAP: JSON-schema channels Foxglove opens, every packet and frame,
never the key; and a short run of tools/bench_relay.py (real UDP on loopback) that keeps up."""
import importlib.util
import json
import math
import pathlib

import needs
import pytest

needs.module("mcap", "the install brings it")
from mcap.reader import make_reader  # noqa: E402

from host.relay import relay as rl  # noqa: E402
from host.relay.mocap import RigidBody  # noqa: E402
from host.relay.recording import Recorder, RecordingError, TOPICS, packet_record, snapshot_record  # noqa: E402
from shared_algo import wire  # noqa: E402
from test_relay import KEY, Capture, make_cfg, snapshot, start  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parent.parent


def clock_ns(start=1_700_000_000_000_000_000, step=1000):
    t = [start]

    def now():
        t[0] += step
        return t[0]
    return now


def session(tmp_path, path, mode="onboard", compression="zstd", frames=20):
    """A relay session driven by synthetic snapshots (as tests/test_relay.py), recorded."""
    cfg = make_cfg(tmp_path, mode)
    ax, ay, hd, nodes = start()
    clock = [100.0]
    cap = Capture()
    rec = Recorder(path, config=cfg, compression=compression, clock_ns=clock_ns(), relay_clock=lambda: clock[0])
    r = rl.Relay(cfg, KEY, sock=cap, now=lambda: clock[0], recorder=rec)
    robot = wire.Sender(KEY, 2)
    for k in range(frames):
        clock[0] += 1 / 120
        bx = [x + 0.001 * k for x in ax]
        lost = ("robot4",) if k == 7 else ()
        r.on_snapshot(snapshot(bx, ay, hd, nodes, t=clock[0], lost=lost)._replace(
            received_s=clock[0], frame_number=1000 + k))
        if k % 5 == 0:
            r.on_datagram(bytes(robot.telemetry(wire.HOST, 2, 0, (0.1, -0.2, 0.3), 1, 10 + k, 0, 0, 3,
                                                (1, 2, 3), 50000, 900, 0, to=r.tx.nonce)))
            rec.flush()
    rec.status(r.status())
    r.stop_pack("relay ended")
    rec.close()
    return cfg, cap, r


def messages(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        out = [(ch.topic, m.log_time, json.loads(m.data)) for _s, ch, m in reader.iter_messages()]
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    return summary, out, meta


def test_session_is_recorded_with_json_schema_channels(tmp_path):
    path = tmp_path / "s.mcap"
    cfg, cap, r = session(tmp_path, path)
    summary, msgs, meta = messages(path)
    # Foxglove's conventions: JSON messages with JSON Schema, one channel per topic, ns log times
    chans = {c.topic: c for c in summary.channels.values()}
    assert set(chans) == set(TOPICS)
    for topic, c in chans.items():
        s = summary.schemas[c.schema_id]
        assert c.message_encoding == "json" and s.encoding == "jsonschema"
        assert json.loads(s.data)["title"] == s.name == TOPICS[topic]["title"]
    assert summary.schemas[chans["/tf"].schema_id].name == "foxglove.FrameTransforms"
    times = [t for _topic, t, _m in msgs]
    assert times == sorted(times) and times[0] > 1_600_000_000 * 10 ** 9
    by = {}
    for topic, _t, m in msgs:
        by.setdefault(topic, []).append(m)
    assert [f["seq"] for f in by["/mocap/frame"]] == list(range(1, 21))
    assert by["/mocap/frame"][3]["frame_number"] == 1003
    f3 = by["/mocap/frame"][3]
    assert f3["handled_s"] == f3["received_s"] == pytest.approx(100.0 + 4 / 120)
    assert len(by["/tf"]) == 20 and len(by["/tf"][7]["transforms"]) == len(by["/mocap/frame"][7]["bodies"]) - 1
    # every packet sent, in order, raw bytes and decoded fields; but the pings that ask each
    # robot for its boot nonce (they decide nothing: not recorded)
    pk = by["/relay/packet"]
    rx = wire.Receiver(KEY, None)  # a logger: no replay checks
    pings = [d for _a, d in cap.sent if rx.decode(d)[0] == wire.COMMAND and rx.decode(d)[1][1] == wire.PING]
    sent = [(a, d) for a, d in cap.sent if d not in pings]
    assert len(pings) == 6 and not [p for p in pk if p["fields"] and p["fields"].get("op") == "ping"]
    assert [bytes.fromhex(p["raw"]) for p in pk] == [d for _a, d in sent]
    assert [p["robot_id"] for p in pk] == [a[1] - 6000 for a, _d in sent]
    for p, (_a, d) in zip(pk, sent):
        kind, x = rx.decode(d)
        assert p["type_id"] == kind and p["sender"] == wire.HOST and p["seq"] == int.from_bytes(d[22:30], "little")
        # bound to robot 2's boot nonce once its telemetry told it; the others never answered
        assert p["from_nonce"] == r.tx.nonce.hex()
        assert p["to_nonce"] in ("00" * 8, r.tx.bound(2).hex() if p["robot_id"] == 2 else "00" * 8)
        if kind == wire.MEASUREMENT:
            assert p["fields"]["node_z"] == x.node_z and p["fields"]["n_obs"] == x.n_obs
            assert p["fields"]["obs_dx"] == list(x.obs_dx[:x.n_obs])
        elif kind == wire.COMMAND:
            assert p["fields"]["op"] == "stop" and p["fields"]["cmd_id"] == x[0]
    assert r.tx.bound(2).hex() in [p["to_nonce"] for p in pk if p["robot_id"] == 2]
    assert pk[0]["mocap_seq"] == 1 and pk[-1]["mocap_seq"] == 20
    stops8 = [p for p in pk if p["mocap_seq"] == 8 and p["type"] == "command"]
    assert [p["robot_id"] for p in stops8] == [4]
    tel = by["/robot/telemetry"]
    assert len(tel) == 4 and tel[0]["robot_id"] == 2 and tel[0]["state"] == "running"
    assert tel[0]["fw"] == "1.2.3" and tel[0]["wheels"] == pytest.approx([0.1, -0.2, 0.3])
    st = by["/relay/status"]
    assert len(st) == 1 and st[0]["frames"] == 20 and len(st[0]["robots"]) == 6
    rec_cfg = json.loads(meta["pack"]["config"])
    assert rec_cfg["preset"] == "paper-sim" and len(rec_cfg["robots"]) == 6 and "key_file" not in rec_cfg


def test_the_key_is_never_written(tmp_path):
    path = tmp_path / "plain.mcap"
    session(tmp_path, path, compression="none")
    raw = path.read_bytes()
    _summary, msgs, meta = messages(path)
    assert KEY not in raw and KEY.hex().encode() not in raw and KEY.hex().upper().encode() not in raw
    assert str(tmp_path / "pack.key").encode() not in raw  # nor where it lives
    assert "key_file" not in json.dumps(meta) and b"key_file" not in raw
    assert len(msgs) > 100


def test_frame_json_matches_the_records_and_nan_becomes_null(tmp_path):
    cfg = make_cfg(tmp_path)
    ax, ay, hd, nodes = start()
    snap = snapshot(ax, ay, hd, nodes, extra={"ghost": RigidBody(None, "ghost", (math.nan, 0.0, math.inf),
                                                                (0, 0, 0, 1), False, None)})
    path = tmp_path / "n.mcap"
    with Recorder(path, config=cfg, clock_ns=clock_ns()) as rec:
        rec.mocap(snap)
        rec.status({"mocap_hz": math.nan, "frames": 1})
    _summary, msgs, _meta = messages(path)
    frame = [m for t, _l, m in msgs if t == "/mocap/frame"][0]
    want = snapshot_record(snap, 1, frame["handled_s"])
    ghost = [b for b in frame["bodies"] if b["name"] == "ghost"][0]
    assert ghost["position"] == {"x": None, "y": 0.0, "z": None}
    want["bodies"] = [b for b in want["bodies"] if b["name"] != "ghost"]
    frame["bodies"] = [b for b in frame["bodies"] if b["name"] != "ghost"]
    assert frame == json.loads(json.dumps(want))
    assert [m for t, _l, m in msgs if t == "/relay/status"][0]["mocap_hz"] is None


def test_packet_record_never_raises():
    assert packet_record(1, b"junk")["error"] == "not a wire packet"
    good = bytes(wire.Sender(KEY, wire.HOST).velocity(3, 0.1, 0.2, 0.0, 1.0))
    p = packet_record(3, good, 5)
    assert p["type"] == "velocity" and p["fields"]["vx"] == pytest.approx(0.1) and p["mocap_seq"] == 5
    assert packet_record(3, good[:-1])["error"] == "bad type or length"


def test_recording_errors_are_one_line(tmp_path):
    with pytest.raises(RecordingError, match="cannot write"):
        Recorder(tmp_path / "no" / "such" / "dir.mcap")
    if pathlib.Path("/dev/full").exists():  # disk full: the relay goes on, close() says so
        rec = Recorder("/dev/full", chunk_size=1024, compression="none")
        for k in range(50):
            rec.status({"frames": k, "pad": "x" * 200})
        rec.flush()
        assert rec.error and "/dev/full" in rec.error
        with pytest.raises(RecordingError):
            rec.close()


def test_run_records_status_and_flushes(tmp_path):
    """host.relay.relay.run gives the recorder each status and flushes after each frame."""
    cfg = make_cfg(tmp_path)
    ax, ay, hd, nodes = start()
    clock = [0.0]
    frames = [snapshot(ax, ay, hd, nodes, t=k / 100)._replace(received_s=k / 100) for k in range(300)]

    class Src:
        finished = False

        def poll(self, timeout_s):
            clock[0] += 0.01
            if not frames:
                self.finished = True
                return None
            return frames.pop(0)

    path = tmp_path / "run.mcap"
    rec = Recorder(path, config=cfg, max_pending=10 ** 9)
    flushes = []
    real = rec.flush
    rec.flush = lambda: (flushes.append(len(rec._pending)), real())[1]
    r = rl.Relay(cfg, KEY, sock=None, now=lambda: clock[0], recorder=rec)
    rl.run(r, Src(), print_fn=lambda line: None)
    rec.close()
    assert max(flushes) <= 1 + 6 + 6  # never more than one frame's worth (and the status) queued
    _summary, msgs, _meta = messages(path)
    topics = [t for t, _l, _m in msgs]
    assert topics.count("/mocap/frame") == 300 and topics.count("/relay/status") >= 2


def _bench():
    spec = importlib.util.spec_from_file_location("bench_relay", ROOT / "tools" / "bench_relay.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_bench_relay_keeps_up_at_360_hz():
    """2 s of FakeMotive -> NatNet -> Relay -> UDP sinks at 360 Hz, three processes on loopback.
    On a loaded machine frames are superseded (newest wins), never queued: what must hold is the
    bookkeeping, no queue (end-to-end latency stays within a frame period), every packet arriving
    and a relay that needs well under half a core."""
    b = _bench().run_case(packs=1, rate_hz=360.0, duration_s=2.0, warmup_s=0.5)
    served, handled = b["frames_served"], b["frames_handled"]
    assert served >= 0.8 * 2.0 * 360
    assert abs(served - (handled + b["superseded"] + b["missing"] + b["out_of_order"])) <= 2, b
    assert handled >= 0.5 * served, b
    assert b["relay_cpu_fraction"] < 0.5, b
    assert b["e2e_ms_p50"] is None or b["e2e_ms_p50"] < 1000.0 / 360, b
    assert b["packets_received"] == b["packets_sent"] > 6 * handled * 0.9, b


def test_every_message_fits_its_schema(tmp_path):
    """What Foxglove gets: each message valid against its channel's JSON Schema, CRCs intact."""
    jsonschema = needs.module("jsonschema")
    path = tmp_path / "s.mcap"
    session(tmp_path, path, mode="offboard")
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        n = 0
        for schema, channel, m in reader.iter_messages():
            jsonschema.validate(json.loads(m.data), json.loads(schema.data))
            n += 1
    assert n > 100
