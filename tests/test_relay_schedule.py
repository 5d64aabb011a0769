"""What the relay sends when, on a captured socket (in the relay's mutation scope,
tools/mutation.py): each robot's measurements at the configured rate whatever the mocap's frame
rate, and every stop command numbered anew, so that a robot, which takes each command id once,
acts on each stop."""

from host.relay import packconfig, relay as rl
from shared_algo import wire
from test_relay import CONFIG, KEY, Capture, decoded, snapshot, start


def relay_at(tmp_path, rate_hz):
    key = tmp_path / "pack.key"
    key.write_text(KEY.hex())
    robots = "".join('[[robots]]\nid = %d\nbody = "robot%d"\naddress = "127.0.0.1"\nport = %d\n' % (i, i, 6000 + i)
                     for i in range(6))
    p = tmp_path / "pack.toml"
    p.write_text(CONFIG.format(mode="onboard", key=key, robots=robots).replace("rate_hz = 1000", "rate_hz = %g" % rate_hz))
    cfg = packconfig.load(p)
    assert cfg.rate_hz == rate_hz
    clock = [100.0]
    cap = Capture()
    return rl.Relay(cfg, KEY, sock=cap, now=lambda: clock[0]), cap, clock


def test_each_robot_gets_its_measurements_at_the_configured_rate_not_the_frame_rate(tmp_path):
    r, cap, clock = relay_at(tmp_path, 50.0)
    ax, ay, hd, nodes = start()
    frame_hz, seconds = 360.0, 2.0
    for k in range(int(frame_hz * seconds)):
        clock[0] = 100.0 + k / frame_hz
        r.on_snapshot(snapshot(ax, ay, hd, nodes, t=k / frame_hz))
    for port in range(6000, 6006):
        kinds = [kind for kind, _ in decoded(cap, port)]
        assert set(kinds) == {wire.MEASUREMENT}, kinds[:5]
        assert abs(len(kinds) - 50.0 * seconds) <= 1, len(kinds)  # 100 at 50 Hz, not the 720 frames


def stop_ids(cap, port):
    rx = wire.Receiver(KEY, None)  # a logger: no replay checks
    out = []
    for addr, data in cap.sent:
        if addr[1] == port:
            kind, x = rx.decode(data)
            if kind == wire.COMMAND and x[1] == wire.STOP:
                out.append(x[0])
    return out


def test_every_stop_a_robot_is_sent_has_a_command_id_of_its_own(tmp_path):
    r, cap, clock = relay_at(tmp_path, 50.0)
    ax, ay, hd, nodes = start()
    r.on_snapshot(snapshot(ax, ay, hd, nodes, lost=("robot3",)))  # robot 3 stopped alone
    clock[0] += 0.1
    r.on_snapshot(snapshot(ax, ay, hd, nodes))  # back: it gets measurements again
    clock[0] += 0.1
    r.on_snapshot(snapshot(ax, ay, hd, nodes, lost=("robot3",)))  # stopped again
    clock[0] += 0.1
    r.on_snapshot(snapshot(ax, ay, hd, nodes, lost=("c1",)))  # the load lost: every robot stopped
    ids = stop_ids(cap, 6003)
    assert len(ids) == 3 and ids == sorted(set(ids)), ids
    every = [i for port in range(6000, 6006) for i in stop_ids(cap, port)]
    assert len(every) == len(set(every)) == 3 + 5, every  # no two stops share an id, across robots
