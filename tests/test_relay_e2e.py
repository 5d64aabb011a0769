"""`pack relay` from a pack config against a fake Motive on loopback: real NatNet in, signed
packets out to each robot's address, each carrying only that robot's measurement."""
import math
import re
import socket
import struct

from host.cli import main
from shared_algo import wire
from host.standin import motive_world
from sim_harness import runner, scenario
from host.standin.fake_motive import FakeMotive

KEY = bytes(range(7, 39))


def received(sink, robot):
    """Every datagram waiting at a robot's stand-in socket, decoded as a logger does (the
    stand-in never answers, so the relay binds nothing to a boot nonce), but the pings that ask
    it for one: [(kind, x)], each addressed to that robot."""
    rx = wire.Receiver(KEY, None)
    out = []
    while True:
        try:
            data = sink.recv(512)
        except BlockingIOError:
            return out
        kind, x = rx.decode(data)
        if kind == wire.COMMAND and x[1] == wire.PING:
            continue
        assert kind is None or rx.dest == robot, (robot, rx.dest)
        out.append((kind, x))


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def own_measurement(bodies, i, goal, sensor_range, radius):
    """What robot i must be told of one frame, worked out here from the rigid bodies the fake
    Motive streamed (Motive's axes, Y up; float32 on the wire, as NatNet carries them): its
    heading, its node (robots 2j and 2j+1 hold corner j) and the load centre relative to itself,
    the goal relative to the centre, and the nearest point of each other robot's footprint
    within sensor range. -> dict of the Measurement's fields (obstacles sorted)."""
    pos, quat = {}, {}
    for _id, name, p, q in bodies:
        x, y_up, z = (f32(v) for v in p)
        pos[name] = (x, -z, y_up)  # floor frame: x, y on the floor, z up
        quat[name] = tuple(f32(v) for v in q)
    ax, ay, _ = pos["robot%d" % i]
    qx, qy, qz, qw = quat["robot%d" % i]
    assert qx == qz == 0.0  # a pure yaw: about Motive's Y, the floor frame's z
    node = pos["corner%d" % (i // 2)]
    cx = sum(pos["corner%d" % j][0] for j in range(3)) / 3.0
    cy = sum(pos["corner%d" % j][1] for j in range(3)) / 3.0
    obs = []
    for k in range(6):
        if k == i:
            continue
        dx, dy = pos["robot%d" % k][0] - ax, pos["robot%d" % k][1] - ay
        dc = math.hypot(dx, dy)
        d = dc - radius  # to the nearest point of its footprint
        if d <= sensor_range:
            f = max(d, 1e-4) / dc
            obs.append((dx * f, dy * f))
    return {"heading": 2.0 * math.atan2(qy, qw), "node_dx": node[0] - ax, "node_dy": node[1] - ay,
            "node_z": node[2], "centre_dx": cx - ax, "centre_dy": cy - ay,
            "goal_dx": goal[0] - cx, "goal_dy": goal[1] - cy, "obs": sorted(obs)}


def fields(m):
    return {"heading": m.heading, "node_dx": m.node_dx, "node_dy": m.node_dy, "node_z": m.node_z,
            "centre_dx": m.centre_dx, "centre_dy": m.centre_dy, "goal_dx": m.goal_dx,
            "goal_dy": m.goal_dy, "obs": sorted(zip(m.obs_dx[:m.n_obs], m.obs_dy[:m.n_obs]))}


def agree(got, want, tol=2e-6):
    """Field by field, to float32's precision on these sizes [m, rad]."""
    if len(got["obs"]) != len(want["obs"]):
        return False
    return all(abs(got[k] - want[k]) <= tol for k in want if k != "obs") and all(
        abs(a - b) <= tol for g, w in zip(got["obs"], want["obs"]) for a, b in zip(g, w))


def differences(got, want, tol=2e-6):
    """The fields that do not agree: got, expected."""
    out = {k: (got[k], want[k]) for k in want if k != "obs" and abs(got[k] - want[k]) > tol}
    if len(got["obs"]) != len(want["obs"]) or any(
            abs(a - b) > tol for g, w in zip(got["obs"], want["obs"]) for a, b in zip(g, w)):
        out["obs"] = (got["obs"], want["obs"])
    return out


def test_pack_relay_end_to_end(tmp_path, capsys):
    sc = scenario.load("balance")
    run = runner.run(sc, horizon_s=2.0)
    served = motive_world.trace_bodies_fn(run)
    sinks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(6)]
    try:
        for s in sinks:
            s.bind(("127.0.0.1", 0))
            s.settimeout(0.0)
        with FakeMotive(served, version=(4, 1), rate_hz=120, command_port=0,
                        data_port=0, multicast=False) as fake:
            (tmp_path / "pack.key").write_text(KEY.hex())
            robots = "".join('[[robots]]\nid = %d\nbody = "robot%d"\naddress = "127.0.0.1"\nport = %d\n'
                             % (i, i, s.getsockname()[1]) for i, s in enumerate(sinks))
            cfg = tmp_path / "pack.toml"
            cfg.write_text('[pack]\npreset = "paper-sim"\nkey_file = "%s"\nrate_hz = 50\n'
                           '[mocap]\nsource = "natnet"\nserver_ip = "127.0.0.1"\ncommand_port = %d\nmulticast = false\n'
                           '[load]\ncorners = ["corner0", "corner1", "corner2"]\n%s'
                           % (tmp_path / "pack.key", fake.command_port, robots))
            rc = main(["relay", "--config", str(cfg), "--duration-s", "1.5", "--bind", "127.0.0.1", "--verbose"])
        assert rc == 0
        out = capsys.readouterr().out
        lines = [ln for ln in out.splitlines() if ln.startswith("mocap") and "STOPPED" not in ln]
        assert lines, out  # one status line a second while running
        mocap_hz = int(re.search(r"mocap +(\d+) Hz", lines[0]).group(1))
        robot_hz = [int(x) for x in re.findall(r"r\d (\d+)Hz", lines[0])]
        assert 100 <= mocap_hz <= 140, out  # fake Motive serves 120 Hz
        assert len(robot_hz) == 6 and all(45 <= r <= 55 for r in robot_hz), out  # rate_hz = 50
        # the frame a measurement was made from: its time stamp is the frame's (NatNet: frame
        # number / rate); the bodies of that frame are served(k / rate), k counted from the first
        first = fake.first_frame_number

        def frame_of(m):
            k = round(m.t * 120) - first
            assert abs((first + k) / 120 - m.t) < 1e-9, m.t
            return k

        radius = sc.geometry["agent_radius_m"]  # the world's robots: their footprint
        sensor_range = 0.35  # docs: the relay's sensor_range_m when the pack config has none
        got = [received(s, i) for i, s in enumerate(sinks)]
        ms = [[x for kind, x in g if kind == wire.MEASUREMENT] for g in got]
        # no goal in the pack config: the goal is where the load centre was in the first frame
        # the relay took, and every measurement of every robot points to the same one
        goals = []
        for robot_ms in ms:
            for m in robot_ms:
                w = own_measurement(served(frame_of(m) / 120), 0, (0.0, 0.0), sensor_range, radius)
                goals.append((m.goal_dx - w["goal_dx"], m.goal_dy - w["goal_dy"]))
        goal = goals[0]
        assert max(math.dist(g, goal) for g in goals) < 2e-6, goals
        k0 = min(frame_of(m) for robot_ms in ms for m in robot_ms)
        centres = [own_measurement(served(k / 120), 0, (0.0, 0.0), sensor_range, radius) for k in range(k0 + 1)]
        assert min(math.hypot(goal[0] + c["goal_dx"], goal[1] + c["goal_dy"]) for c in centres) < 2e-5
        for i in range(6):
            assert all(kind is not None for kind, _ in got[i]), got[i]
            kinds = [kind for kind, _ in got[i]]
            assert 50 <= len(ms[i]) <= 90, (i, len(ms[i]))  # 50 Hz for 1.5 s
            assert kinds[-1] == wire.COMMAND and got[i][-1][1][1] == wire.STOP  # stopped as it ends
            seen = set()
            for m in ms[i]:  # each one robot i's own, of the frame it was made from
                k = frame_of(m)
                assert k not in seen, (i, k)  # a new frame each time
                seen.add(k)
                want = own_measurement(served(k / 120), i, goal, sensor_range, radius)
                assert agree(fields(m), want), (i, k, differences(fields(m), want))
                if i:  # and not its neighbour's
                    assert not agree(fields(m), own_measurement(served(k / 120), i - 1, goal, sensor_range, radius))
    finally:
        for s in sinks:
            s.close()


def test_kill_ends_the_relay_between_frames_and_stops_every_robot(tmp_path):
    """`kill PID` (SIGTERM) ends `pack relay` as Ctrl-C does: between frames, every robot sent a
    stop, the recording whole (it replays to the same packets)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from host.relay import packconfig, replay
    sinks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(6)]
    proc = None
    try:
        for s in sinks:
            s.bind(("127.0.0.1", 0))
            s.settimeout(0.0)
        (tmp_path / "pack.key").write_text(KEY.hex())
        os.chmod(tmp_path / "pack.key", 0o600)
        robots = "".join('[[robots]]\nid = %d\nbody = "robot%d"\naddress = "127.0.0.1"\nport = %d\n'
                         % (i, i, s.getsockname()[1]) for i, s in enumerate(sinks))
        cfg = tmp_path / "pack.toml"
        cfg.write_text('[pack]\npreset = "paper-sim"\nkey_file = "%s"\nrate_hz = 50\n'
                       '[mocap]\nsource = "sim"\nscenario = "balance"\n'
                       '[load]\ncorners = ["corner0", "corner1", "corner2"]\n%s' % (tmp_path / "pack.key", robots))
        rec = tmp_path / "s.mcap"
        proc = subprocess.Popen([sys.executable, "-m", "host.cli", "relay", "--config", str(cfg), "--bind",
                                 "127.0.0.1", "--no-advertise", "--record", str(rec)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        t_end = time.monotonic() + 20.0
        got = [0] * 6
        while min(got) < 20 and time.monotonic() < t_end and proc.poll() is None:  # it runs
            for i, s in enumerate(sinks):
                try:
                    s.recv(512)
                    got[i] += 1
                except BlockingIOError:
                    pass
            time.sleep(0.005)
        assert min(got) >= 20, (got, proc.poll())
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 130, err
        assert err.strip().endswith("pack: relay: ended by SIGTERM; every robot was sent a stop"), err
        assert "recorded to" in out
        for i, s in enumerate(sinks):
            got = [p for p in received(s, i) if p[0] is not None]
            last = got[-1] if got else None
            assert last is not None and last[0] == wire.COMMAND and last[1][1] == wire.STOP, (i, last)
        c = replay.replay_through_relay(rec, packconfig.load(cfg), KEY, speed=0)["compare"]
        assert c["equal"], c
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(5)
        for s in sinks:
            s.close()
