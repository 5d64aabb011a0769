"""Replay of recorded relay sessions: through a fresh relay the packets are the same; through the
simulator a recording of the simulator is reproduced; `replay` is a mocap source by name."""
import argparse
import json
import shutil
import time

import needs
import pytest

needs.module("mcap", "the install brings it")

from host.relay import mocap, packconfig, relay as rl, replay as rp  # noqa: E402
from host.relay.recording import Recorder  # noqa: E402
from shared_algo import wire  # noqa: E402
from sim_harness import runner, scenario  # noqa: E402
from test_relay import KEY, Capture, make_cfg, snapshot, start  # noqa: E402


def record_session(tmp_path, path, mode="onboard", rate_hz=50.0, frames=240, gap_at=200):
    """A relay session driven by synthetic snapshots at 120 Hz, on an injected clock the way
    host.relay.relay.run drives it (10 ms polls): agents drifting, robot 4 losing tracking for a
    while, a silence of 150 ms (the relay stops the pack), then the relay ends."""
    cfg = make_cfg(tmp_path, mode)
    cfg.rate_hz = rate_hz  # below the frame rate: the rate limit decides on the clock
    ax, ay, hd, nodes = start()
    clock = [50.0]
    rec = Recorder(path, config=cfg, relay_clock=lambda: clock[0])
    r = rl.Relay(cfg, KEY, sock=Capture(), now=lambda: clock[0], recorder=rec)
    robot = wire.Sender(KEY, 1)
    for k in range(frames):
        if k == gap_at:
            for _ in range(15):
                clock[0] += 0.01
                r.on_silence()
        clock[0] += 1 / 120
        bx = [x + 0.0005 * k * (i % 3 - 1) for i, x in enumerate(ax)]
        lost = ("robot4",) if 60 <= k < 80 else ()
        r.on_snapshot(snapshot(bx, ay, hd, nodes, t=clock[0], lost=lost)._replace(
            received_s=clock[0], frame_number=k + 1))
        if k % 30 == 0:
            r.on_datagram(bytes(robot.telemetry(wire.HOST, 2, 0, (0.0, 0.0, 0.0), 1, k, 0, 0, 0,
                                                (1, 0, 0), 40000, 800, 0, to=r.tx.nonce)))
        rec.flush()
    r.stop_pack("relay ended")
    rec.close()
    return cfg


@pytest.mark.parametrize("mode", ["onboard", "offboard"])
def test_replay_through_a_fresh_relay_sends_the_same_packets(tmp_path, mode):
    path = tmp_path / "s.mcap"
    cfg = record_session(tmp_path, path, mode)
    recorded = rp.read_packets(path)
    kinds = {p["type"] for g in recorded.values() for p in g}
    assert kinds == {"measurement" if mode == "onboard" else "velocity", "command"}
    out = rp.replay_through_relay(path, cfg, KEY, speed=0)
    c = out["compare"]
    assert c["equal"], c
    assert out["frames"] == 240 and c["identical"] == out["recorded_packets"] == out["packets"] > 240
    assert out["config_differs_in"] == []
    # the seq numbers are the new relay's own
    again = rp.PacketLog()
    r = rl.Relay(cfg, KEY, sock=None, resolve=lambda h: h, recorder=again)
    src = rp.ReplaySource(path, speed=0, timebase="recording")
    r.now = src.now
    src.open()
    rl.run(r, src, print_fn=lambda line: None)
    assert rp.compare_packets(recorded, again.groups)["equal"]


def test_a_changed_config_shows_in_the_comparison(tmp_path):
    path = tmp_path / "s.mcap"
    cfg = record_session(tmp_path, path)
    cfg.goal = (2.5, 0.0)
    out = rp.replay_through_relay(path, cfg, KEY, speed=0)
    c = out["compare"]
    assert not c["equal"] and c["different"] > 100 and "goal_dx" in c["examples"][0]
    assert out["config_differs_in"] == ["goal"]


def test_replay_source_paces_the_frames(tmp_path):
    path = tmp_path / "s.mcap"
    record_session(tmp_path, path, frames=60, gap_at=None)  # 0.5 s of frames at 120 Hz
    src = rp.ReplaySource(path, speed=2.0)
    src.open()
    got = []
    t0 = time.monotonic()
    for _ in range(2000):
        s = src.poll(0.05)
        if s is not None:
            got.append(s)
        if src.finished:
            break
    wall = time.monotonic() - t0
    st = src.stats()
    assert st["returned"] + st["superseded"] == 60 and st["returned"] >= 30
    assert 0.2 <= wall < 1.5  # 59 frame intervals at 120 Hz, twice as fast: 0.25 s
    assert all(abs(s.received_s - time.monotonic()) < 2 for s in got)  # live timebase
    assert [s.frame_number for s in got] == sorted(s.frame_number for s in got)
    # a slow consumer: due frames are superseded, the newest wins
    src = rp.ReplaySource(path, speed=1.0)
    src.open()
    assert src.poll(0.1).frame_number == 1
    time.sleep(0.2)
    s = src.poll(0.0)
    assert s.frame_number >= 20 and src.stats()["superseded"] >= 15
    src.close()


def test_virtual_clock_reproduces_silence(tmp_path):
    path = tmp_path / "s.mcap"
    record_session(tmp_path, path, frames=10, gap_at=5)
    src = rp.ReplaySource(path, speed=0, timebase="recording")
    src.open()
    t_first = src.now()
    seq = [src.poll(0.01) is not None for _ in range(40)]
    assert seq[:5] == [True] * 5 and seq.count(False) >= 15 and src.finished
    assert src.now() - t_first > 0.15 + 9 / 120 - 1e-6


def test_replay_is_a_mocap_source_by_name(tmp_path):
    path = tmp_path / "s.mcap"
    cfg = record_session(tmp_path, path, frames=30, gap_at=None)
    text = (tmp_path / "pack.toml").read_text().replace(
        'source = "natnet"\nserver_ip = "127.0.0.1"', 'source = "replay"\npath = "%s"\nspeed = 0' % path)
    p = tmp_path / "replay-pack.toml"
    p.write_text(text)
    cfg = packconfig.load(p)
    src = mocap.make_source(cfg.source, **cfg.source_options)
    assert isinstance(src, rp.ReplaySource) and isinstance(src, mocap.MocapSource)
    cap = Capture()
    cap.recv = lambda n: (_ for _ in ()).throw(BlockingIOError())  # no telemetry: Relay.drain returns
    r = rl.Relay(cfg, KEY, sock=cap)
    with src:
        t0 = time.monotonic()
        rl.run(r, src, duration_s=10.0, print_fn=lambda line: None)
    assert time.monotonic() - t0 < 5.0  # the loop ends with the recording
    assert r.frames == 30 and r.pack_stop == "relay ended" and len(cap.sent) >= 6
    with pytest.raises(mocap.MocapError, match="speed"):
        mocap.make_source("replay", path=str(path), speed=-1)
    with pytest.raises(mocap.MocapError, match="no recording"):
        mocap.make_source("replay", path=str(tmp_path / "none.mcap"))


def test_bad_and_cut_short_recordings(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(mocap.MocapError, match="not an MCAP file") as e:
        rp.ReplaySource(junk).open()
    assert "\n" not in str(e.value)
    empty = tmp_path / "empty.mcap"
    Recorder(empty).close()
    with pytest.raises(mocap.MocapError, match="no /mocap/frame"):
        rp.ReplaySource(empty).open()
    # a session whose relay was killed: what was written replays
    path = tmp_path / "s.mcap"
    cfg = make_cfg(tmp_path)
    ax, ay, hd, nodes = start()
    rec = Recorder(path, config=cfg, chunk_size=4096)
    for k in range(400):
        rec.mocap(snapshot(ax, ay, hd, nodes, t=k / 100)._replace(received_s=k / 100))
    rec.flush()
    cut = tmp_path / "cut.mcap"
    rec._file.flush()
    shutil.copyfile(path, cut)  # before close: no summary, the last chunk partly written
    n = cut.stat().st_size
    with open(cut, "r+b") as f:
        f.truncate(n - 100)
    rec.close()
    src = rp.ReplaySource(cut, speed=0)
    src.open()
    frames = 0
    for _ in range(1000):
        if src.poll(0) is not None:
            frames += 1
        if src.finished:
            break
    assert 100 < frames < 400 and "truncated" in src.stats()


def test_replay_through_the_simulator_reproduces_a_simulated_session(tmp_path):
    """Record what the simulator did (balance, 10 deg) as mocap frames through a relay, then
    re-simulate from the recording's first frame: the trajectories agree."""
    sc = scenario.load("balance")
    sc.duration_s = 6.0
    run = runner.run(sc)
    cfg = make_cfg(tmp_path)
    cfg.goal = None
    cfg.obstacle_bodies = []
    cfg.rate_hz = sc.rate_hz
    cfg.sensor_range_m = sc.sensor_range_m
    path = tmp_path / "sim.mcap"
    rec = Recorder(path, config=cfg)
    r = rl.Relay(cfg, KEY, sock=Capture(), now=lambda: t[0], recorder=rec)
    hd = run.start.headings
    t = [0.0]
    for k, tk in enumerate(run.trace.t):
        a, n = run.trace.agents[k], run.trace.nodes[k]
        t[0] = 10.0 + tk
        snap = snapshot(a[0::2], a[1::2], hd, [n[3 * j:3 * j + 3] for j in range(3)], t=tk)
        r.on_snapshot(snap._replace(received_s=t[0], frame_number=k + 1))
        rec.flush()
    rec.close()
    summary, rows = rp.replay_through_sim(path)  # the recorded config
    assert summary["frames"] == len(run.trace.t) and summary["sim_rate_hz"] == pytest.approx(50.0)
    assert summary["start_fit_m"] < 1e-9 and summary["max_agent_dev_m"] < 1e-6
    assert summary["max_tilt_diff_deg"] < 1e-4
    assert summary["settle_rec_s"] == pytest.approx(summary["settle_sim_s"])
    assert summary["start_tilt_deg"] == pytest.approx(10.0, abs=0.01)
    assert rows[0]["t"] == 0.0 and len(rows) >= 6
    # the command: a table, the summary as JSON
    p = argparse.ArgumentParser()
    rp.add_replay(p)
    out = tmp_path / "r.json"
    assert rp.do_replay(p.parse_args([str(path), "--through", "sim", "--json", str(out)])) == 0
    assert json.loads(out.read_text())["max_agent_dev_m"] < 1e-6


def test_the_replay_command(tmp_path, capsys):
    path = tmp_path / "s.mcap"
    record_session(tmp_path, path, frames=100, gap_at=None, rate_hz=1000.0)  # as in the file
    p = argparse.ArgumentParser()
    rp.add_replay(p)
    conf = str(tmp_path / "pack.toml")
    again = tmp_path / "again.mcap"
    assert rp.do_replay(p.parse_args([str(path), "--config", conf, "--speed", "0", "--quiet", "--check",
                                      "--record", str(again)])) == 0
    line = capsys.readouterr().out
    assert "100 frames" in line and "0 different, 0 missing, 0 extra" in line and "not sent" in line
    assert rp.compare_packets(rp.read_packets(path), rp.read_packets(again))["equal"]
    from host.cli import PackError
    with pytest.raises(PackError, match="needs --config"):
        rp.do_replay(p.parse_args([str(path)]))
    with pytest.raises(PackError, match="no recording"):
        rp.do_replay(p.parse_args([str(tmp_path / "nope.mcap"), "--config", conf]))
    with pytest.raises(PackError, match="speed"):
        rp.do_replay(p.parse_args([str(path), "--config", conf, "--speed", "-1"]))
    # --send: the packets really go out, to the config's addresses (127.0.0.1, a port of this
    # test's for each robot: the recording's config has 6000..6005, which may be taken here)
    import socket
    sinks = []
    try:
        text = (tmp_path / "pack.toml").read_text()
        for i in range(6):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sinks.append(s)
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
            assert text.count("port = %d\n" % (6000 + i)) == 1
            text = text.replace("port = %d\n" % (6000 + i), "port = %d\n" % s.getsockname()[1])
        sent_conf = tmp_path / "send.toml"
        sent_conf.write_text(text)
        assert rp.do_replay(p.parse_args([str(path), "--config", str(sent_conf), "--speed", "0", "--quiet",
                                          "--send", "--bind", "127.0.0.1"])) == 0
        got = 0
        for s in sinks:
            for _ in range(10000):
                try:
                    data = s.recv(512)
                except BlockingIOError:
                    break
                kind, x = wire.Receiver(KEY, None).decode(data)
                assert kind is not None, x
                got += not (kind == wire.COMMAND and x[1] == wire.PING)  # asks for its nonce: not recorded
        assert got == sum(len(g) for g in rp.read_packets(path).values())
    finally:
        for s in sinks:
            s.close()


def test_a_live_natnet_session_replays_to_the_same_packets(tmp_path):
    """FakeMotive -> NatNet -> host.relay.relay.run with a Recorder (real UDP on loopback, 120 Hz frames,
    rate_hz 50: the rate limit decides on the clock), then the file through a fresh relay."""
    from host.standin import motive_world
    from host.standin.fake_motive import FakeMotive
    sc = scenario.load("balance")
    run = runner.run(sc, horizon_s=2.0)
    (tmp_path / "pack.key").write_text(KEY.hex())
    with FakeMotive(motive_world.trace_bodies_fn(run), version=(4, 1), rate_hz=120, command_port=0,
                    data_port=0, multicast=False) as fake:
        robots = "".join('[[robots]]\nid = %d\nbody = "robot%d"\naddress = "127.0.0.1"\nport = %d\n'
                         % (i, i, 6000 + i) for i in range(6))  # sock=None below: nothing is sent
        conf = tmp_path / "pack.toml"
        conf.write_text('[pack]\npreset = "paper-sim"\nkey_file = "%s"\nrate_hz = 50\n'
                        '[mocap]\nsource = "natnet"\nserver_ip = "127.0.0.1"\ncommand_port = %d\nmulticast = false\n'
                        '[load]\ncorners = ["corner0", "corner1", "corner2"]\n%s'
                        % (tmp_path / "pack.key", fake.command_port, robots))
        cfg = packconfig.load(conf)
        src = mocap.make_source(cfg.source, **cfg.source_options)
        path = tmp_path / "live.mcap"
        rec = Recorder(path, config=cfg)
        r = rl.Relay(cfg, KEY, sock=None, recorder=rec)
        rec.attach(r)
        with src:
            rl.run(r, src, duration_s=1.5, print_fn=lambda line: None)
        rec.close()
    recorded = rp.read_packets(path)
    n_frames = max(recorded)
    assert n_frames > 100 and rec.counts["/relay/status"] >= 1
    lines = []
    out = rp.replay_through_relay(path, cfg, KEY, speed=0, print_fn=lines.append)
    c = out["compare"]
    assert out["frames"] == n_frames and c["equal"], c
    # nothing is sent (no sock), so no robot answers: not a silent robot to warn of
    assert lines and not [ln for ln in lines if "no telemetry" in ln], lines
    # at the recorded pace (and faster) too: the relay decides on the recording's clock, and
    # every frame is handed over, however the wall clock jitters
    for speed in (1.0, 3.0):
        out = rp.replay_through_relay(path, cfg, KEY, speed=speed)
        assert out["frames"] == n_frames and out["superseded"] == 0 and out["compare"]["equal"], \
            (speed, out["compare"])
        assert out["wall_s"] > 0.8 * 1.5 / speed
    kinds = [p["type"] for g in recorded.values() for p in g]
    assert 6 * 30 <= kinds.count("measurement") <= 6 * 90 and kinds[-6:] == ["command"] * 6
