"""The relay and a desired pose trajectory (issue 16, part 3): the pack file's [[relay.trajectory]]
is checked as a scenario's (unreachable waypoints refused by name); once every robot runs, the
relay starts it: onboard each robot is sent it (set_trajectory, acknowledged, resent) and the
goal in every measurement is the trajectory's centre at that frame's time; offboard the relay's
own controllers follow it."""
import tomllib

import pytest

from host.relay import packconfig, relay as rl
from shared_algo import wire
from sim_harness import scenario
from test_relay import Capture, KEY, make_cfg, snapshot, start

TRAJ = """
[[trajectory]]
t_s = 1.0
xy = [0.0, 0.0]
yaw_deg = 0.0
[[trajectory]]
t_s = 4.0
xy = [0.1, 0.0]
height_m = 0.19334
tilt_deg = 8.0
tilt_dir_deg = 90.0
"""
RUNNING = wire.STATE_NAMES.index("running")


def traj_cfg(tmp_path, mode="onboard", text=TRAJ):
    cfg = make_cfg(tmp_path, mode)  # an old relay config (tests/test_relay.py), with a goal
    p = tmp_path / "pack.toml"
    p.write_text(p.read_text().replace("goal = [2.0, 0.0]\n", "") + text)
    return packconfig.load(p)


def pack_file(tmp_path, relay_text):
    robots = "".join('[[robot]]\nid = %d\naddress = "127.0.0.1"\nport = %d\n' % (i, 7000 + i) for i in range(6))
    p = tmp_path / "lab.toml"
    p.write_text('[pack]\npreset = "paper-sim"\n%s[relay]\nrate_hz = 50\n%s' % (robots, relay_text))
    return p


def test_the_pack_file_takes_a_trajectory_checked_as_a_scenarios_naming_the_waypoint(tmp_path):
    rel = TRAJ.replace("[[trajectory]]", "[[relay.trajectory]]")
    cfg = packconfig.load(pack_file(tmp_path, rel))
    assert [r[:4] for r in cfg.trajectory] == [(1.0, 0.0, 0.0, cfg.controller_params()["node_z"]),
                                               (4.0, 0.1, 0.0, 0.19334)]
    # the same waypoints as the scenario loader makes of them
    sc = scenario.parse(tomllib.loads('name = "x"\npreset = "paper-sim"\n[start]\ncentre = [0.0, 0.0]\n' + TRAJ),
                        "x.toml")
    assert [list(w) for w in cfg.trajectory] == [pytest.approx(list(w)) for w in sc.waypoints()]
    cases = [
        (rel.replace("height_m = 0.19334", "height_m = 0.28"),
         r"lab.toml: relay.trajectory\[1\]: cannot be reached: node 1 at 0.301 m is out of the rods' reach"),
        (rel.replace("t_s = 4.0", "t_s = 0.5"), r"lab.toml: relay.trajectory\[1\]: t 0.5 s is not after"),
        (rel.replace("t_s = 4.0", "t_s = 1.5"), r"lab.toml: relay.trajectory\[1\]: too fast: .* more than 80 % of v_max"),
        (rel.replace("xy = [0.0, 0.0]\n", ""), r"lab.toml: relay.trajectory\[0\].xy: missing: the relay does not know"),
        (rel.replace("tilt_deg = 8.0", "tilt_deg = \"8\""), r"lab.toml: relay.trajectory\[1\].tilt_deg"),
        (rel.replace("tilt_deg = 8.0", "tilt_deg = 50.0"), r"relay.trajectory\[1\]: tilt 50.0 deg is outside \[0, 45\]"),
        ("goal = [1.0, 0.0]\n" + rel, r"lab.toml: relay.trajectory: give a trajectory or pack.goal"),
        (rel + "[[relay.trajectory]]\nt_s = 5.0\n" + "".join(
            "[[relay.trajectory]]\nt_s = %d.0\n" % (6 + k) for k in range(15)),
         r"lab.toml: relay.trajectory: 18 waypoints, the robots take at most 16"),
    ]
    for text, match in cases:
        with pytest.raises(packconfig.PackConfigError, match=match):
            packconfig.load(pack_file(tmp_path, text))


def _telemetry(r, state=RUNNING, robots=range(6)):
    for i in robots:
        boot = wire.Sender(KEY, i, 1)
        tel = (state, 0, (0.0, 0.0, 0.0), 0, 1, 0, 0, 0, (0, 4, 0), 40000, 800, 0)
        r.on_datagram(bytes(boot.telemetry(wire.HOST, *tel, to=r.tx.nonce)))
        r._boots = getattr(r, "_boots", {})
        r._boots[i] = boot


def _sent(cap, port, op=None):
    log = wire.Receiver(KEY, None)
    out = []
    for addr, data in cap.sent:
        if addr[1] == port:
            kind, x = log.decode(data)
            if kind == wire.MEASUREMENT:
                out.append(("measurement", x.t, x.goal_dx, x.centre_dx))
            elif kind == wire.COMMAND and x[1] != wire.PING:
                out.append((wire.OP_NAMES[x[1]], x[0], x[2]))
    return out


def test_onboard_the_relay_sends_each_robot_the_trajectory_once_all_run_and_moves_the_goal(tmp_path):
    cfg = traj_cfg(tmp_path)
    ax, ay, hd, nodes = start()
    clock = [100.0]
    cap = Capture()
    r = rl.Relay(cfg, KEY, sock=cap, now=lambda: clock[0])
    cx = sum(n[0] for n in nodes) / 3.0
    r.on_snapshot(snapshot(ax, ay, hd, nodes, t=20.0))
    assert [m[2] for m in _sent(cap, 6000) if m[0] == "measurement"] == [pytest.approx(0.0 - cx, abs=1e-6)]
    _telemetry(r, RUNNING, range(5))  # five running: not yet
    assert r.traj_t0 is None and not [c for c in _sent(cap, 6000) if c[0] == "set_trajectory"]
    _telemetry(r, RUNNING, [5])
    assert r.traj_t0 == 20.0
    for i in range(6):
        sets = [c for c in _sent(cap, 6000 + i) if c[0] == "set_trajectory"]
        assert len(sets) == 1 and sets[0][2] == (0, 2, 20.0, [tuple(pytest.approx(v) for v in w)
                                                             for w in cfg.trajectory]), sets
    cap.sent.clear()
    r.links[0].next_due = None
    r.on_snapshot(snapshot(ax, ay, hd, nodes, t=22.5))  # 2.5 s in: half way from 1 s to 4 s
    (m,) = [x for x in _sent(cap, 6000) if x[0] == "measurement"]
    assert m[1] == 22.5 and m[2] == pytest.approx(0.05 - cx, abs=1e-6)  # the desired centre, 0.05 m
    # an ack ok takes the packet off; one unanswered is sent again (with the status)
    cmd = next(iter(r.links[1].traj_pending))
    r.on_datagram(bytes(r._boots[1].ack(wire.HOST, cmd, 0, to=r.tx.nonce)))
    assert not r.links[1].traj_pending
    cap.sent.clear()
    clock[0] += 1.0
    s = r.status()
    assert s["trajectory"] == {"t0": 20.0, "end_s": 4.0, "t_s": 2.5}
    assert "trajectory 2.5 of 4.0 s" in rl.status_line(s)
    from host.relay.status import Reporter
    short = Reporter(clock=lambda: 0.0).short_line(s)
    assert " | traj 2.5/4.0s | " in short and len(short) <= 120, short
    assert not [c for c in _sent(cap, 6001) if c[0] == "set_trajectory"]
    assert len([c for c in _sent(cap, 6002) if c[0] == "set_trajectory"]) == 1
    # a robot that answers invalid three times stops the pack, saying so
    for _ in range(3):
        cmd = next(iter(r.links[2].traj_pending))
        r.on_datagram(bytes(r._boots[2].ack(wire.HOST, cmd, 2, to=r.tx.nonce)))
    assert r.pack_stop == "robot 2 answered set_trajectory invalid 3 times (its console says why)"


def test_offboard_the_relays_controllers_follow_it_from_when_all_run(tmp_path):
    cfg = traj_cfg(tmp_path, "offboard")
    ax, ay, hd, nodes = start()
    cap = Capture()
    r = rl.Relay(cfg, KEY, sock=cap)
    r.on_snapshot(snapshot(ax, ay, hd, nodes, t=3.0))
    assert all(k.traj is None for k in r.controllers)
    _telemetry(r)
    assert r.traj_t0 == 3.0
    for k in r.controllers:
        assert [w[0] for w in k.traj.rows] == [4.0, 7.0]  # from the measurements' time 3 s on
    assert not [c for c in _sent(cap, 6000) if c[0] == "set_trajectory"]  # nothing to the robots
