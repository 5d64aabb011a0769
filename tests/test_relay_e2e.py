"""`pack relay` from a pack config against a fake Motive on loopback: real NatNet in, signed
packets out to each robot's address, each carrying only that robot's measurement."""
import re
import socket

from host.cli import main
from shared_algo import wire
from sim_harness import motive_world, runner, scenario
from sim_harness.fake_motive import FakeMotive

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


def test_pack_relay_end_to_end(tmp_path, capsys):
    sc = scenario.load("balance")
    run = runner.run(sc, horizon_s=2.0)
    sinks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(6)]
    try:
        for s in sinks:
            s.bind(("127.0.0.1", 0))
            s.settimeout(0.0)
        with FakeMotive(motive_world.trace_bodies_fn(run), version=(4, 1), rate_hz=120, command_port=0,
                        data_port=0, multicast=False) as fake:
            (tmp_path / "pack.key").write_text(KEY.hex())
            robots = "".join('[[robots]]\nid = %d\nbody = "robot%d"\naddress = "127.0.0.1"\nport = %d\n'
                             % (i, i, s.getsockname()[1]) for i, s in enumerate(sinks))
            cfg = tmp_path / "pack.toml"
            cfg.write_text('[pack]\npreset = "paper-sim"\nkey_file = "%s"\nrate_hz = 50\n'
                           '[mocap]\nsource = "natnet"\nserver_ip = "127.0.0.1"\ncommand_port = %d\nmulticast = false\n'
                           '[load]\ncorners = ["corner0", "corner1", "corner2"]\n%s'
                           % (tmp_path / "pack.key", fake.command_port, robots))
            rc = main(["relay", "--config", str(cfg), "--duration-s", "1.5", "--bind", "127.0.0.1"])
        assert rc == 0
        out = capsys.readouterr().out
        lines = [ln for ln in out.splitlines() if ln.startswith("mocap") and "STOPPED" not in ln]
        assert lines, out  # one status line a second while running
        mocap_hz = int(re.search(r"mocap +(\d+) Hz", lines[0]).group(1))
        robot_hz = [int(x) for x in re.findall(r"r\d (\d+)Hz", lines[0])]
        assert 100 <= mocap_hz <= 140, out  # fake Motive serves 120 Hz
        assert len(robot_hz) == 6 and all(45 <= r <= 55 for r in robot_hz), out  # rate_hz = 50
        for i, s in enumerate(sinks):
            got = received(s, i)
            assert all(kind is not None for kind, _ in got), got
            kinds = [kind for kind, _ in got]
            n = kinds.count(wire.MEASUREMENT)
            assert 50 <= n <= 90, (i, n)  # 50 Hz for 1.5 s, each only to its own robot
            assert kinds[-1] == wire.COMMAND  # the relay stops every robot when it ends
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

    from host import packconfig, replay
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
