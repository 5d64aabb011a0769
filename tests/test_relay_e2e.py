"""`pack relay` from a pack config against a fake Motive on loopback: real NatNet in, signed
packets out to each robot's address, each carrying only that robot's measurement."""
import re
import socket

from host.cli import main
from shared_algo import wire
from sim_harness import motive_world, runner, scenario
from sim_harness.fake_motive import FakeMotive

KEY = bytes(range(7, 39))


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
            rx = wire.Receiver(KEY, i)
            kinds = []
            while True:
                try:
                    data = s.recv(512)
                except BlockingIOError:
                    break
                kind, x = rx.decode(data)
                assert kind is not None, x
                kinds.append(kind)
            n = kinds.count(wire.MEASUREMENT)
            assert 50 <= n <= 90, (i, n)  # 50 Hz for 1.5 s, each only to its own robot
            assert kinds[-1] == wire.COMMAND  # the relay stops every robot when it ends
    finally:
        for s in sinks:
            s.close()
