"""The relay: pack config errors, each robot gets only its own measurement, safety stops."""
import math
import random
import time

import pytest

from host.relay import packconfig, relay as rl
from host.relay.mocap import RigidBody, Snapshot
from shared_algo import wire
from shared_algo.params import side_of
from sim_harness import scenario
from sim_harness.placement import start_configuration

KEY = bytes(range(1, 33))

CONFIG = """
[pack]
preset = "paper-sim"
mode = "{mode}"
key_file = "{key}"
rate_hz = 1000
goal = [2.0, 0.0]
tilt_stop_deg = 15
[mocap]
source = "natnet"
server_ip = "127.0.0.1"
[load]
corners = ["c0", "c1", "c2"]
{robots}
[[obstacles]]
body = "box"
radius_m = 0.1
"""


def make_cfg(tmp_path, mode="onboard"):
    key = tmp_path / "pack.key"
    key.write_text(KEY.hex())
    robots = "".join('[[robots]]\nid = %d\nbody = "robot%d"\naddress = "127.0.0.1"\nport = %d\n' % (i, i, 6000 + i)
                     for i in range(6))
    p = tmp_path / "pack.toml"
    p.write_text(CONFIG.format(mode=mode, key=key, robots=robots))
    return packconfig.load(p)


def quat_yaw(h):
    return (0.0, 0.0, math.sin(h / 2), math.cos(h / 2))


def snapshot(ax, ay, headings, nodes, extra=None, t=0.0, lost=()):
    bodies = {}
    for i in range(6):
        bodies["robot%d" % i] = RigidBody(i + 1, "robot%d" % i, (ax[i], ay[i], 0.05), quat_yaw(headings[i]),
                                          "robot%d" % i not in lost, 0.0)
    for j in range(3):
        bodies["c%d" % j] = RigidBody(10 + j, "c%d" % j, tuple(nodes[j]), (0, 0, 0, 1), "c%d" % j not in lost, 0.0)
    bodies["box"] = RigidBody(20, "box", (1.0, 0.0, 0.0), (0, 0, 0, 1), True, 0.0)
    bodies.update(extra or {})
    return Snapshot(t, 1, time.monotonic(), None, bodies)


class Capture:
    def __init__(self):
        self.sent = []

    def sendto(self, data, addr):
        self.sent.append((addr, bytes(data)))


def decoded(cap, port):
    """What the relay sent to the robot at port, decoded; not its pings, which only ask a robot
    for its boot nonce (none of these stand-in robots answers: every 0.5 s)."""
    rx = wire.Receiver(KEY, None)  # a logger: no replay checks
    out = []
    for addr, data in cap.sent:
        if addr[1] == port:
            kind, x = rx.decode(data)
            assert kind is not None, x
            if kind == wire.COMMAND and x[1] == wire.PING:
                continue
            if kind == wire.MEASUREMENT:
                x = tuple(round(v, 6) if isinstance(v, float) else v for v in
                          (x.heading, x.node_dx, x.node_dy, x.node_z, x.centre_dx, x.centre_dy, x.goal_dx,
                           x.goal_dy, x.n_obs) + tuple(x.obs_dx[:x.n_obs]) + tuple(x.obs_dy[:x.n_obs]))
            out.append((kind, x))
    return out


def start():
    sc = scenario.load("balance")
    st = start_configuration(sc)
    return st.ax[:], st.ay[:], st.headings, st.nodes


@pytest.mark.parametrize("mode", ["onboard", "offboard"])
def test_robot_i_hears_only_its_own_measurement(tmp_path, mode):
    cfg = make_cfg(tmp_path, mode)
    ax, ay, hd, nodes = start()
    rng = random.Random(7)
    for i in range(6):
        base = Capture()
        rl.Relay(cfg, KEY, sock=base).on_snapshot(snapshot(ax, ay, hd, nodes))
        moved = Capture()
        bx, by = ax[:], ay[:]
        for k in range(6):  # every other agent that robot i's sensor cannot see: moved anywhere unseen
            if k == i:
                continue
            if math.hypot(ax[k] - ax[i], ay[k] - ay[i]) - 0.06 > cfg.sensor_range_m:
                for _ in range(100):
                    x, y = ax[k] + rng.uniform(-0.3, 0.3), ay[k] + rng.uniform(-0.3, 0.3)
                    if math.hypot(x - ax[i], y - ay[i]) - 0.06 > cfg.sensor_range_m:
                        bx[k], by[k] = x, y
                        break
        assert (bx, by) != (ax, ay), "robot %d: no unseen agent was moved" % i
        other_hd = [h if k == i else h + 1.0 for k, h in enumerate(hd)]  # and every other heading
        rl.Relay(cfg, KEY, sock=moved).on_snapshot(snapshot(bx, by, other_hd, nodes))
        a, b = decoded(base, 6000 + i), decoded(moved, 6000 + i)
        assert len(a) == 1 and a == b, "robot %d's packet changed when unseen agents moved" % i
        # and it does change when its own state changes
        own = Capture()
        cx = ax[:]
        cx[i] += 0.01
        rl.Relay(cfg, KEY, sock=own).on_snapshot(snapshot(cx, ay, hd, nodes))
        assert decoded(own, 6000 + i) != a


def test_tracking_loss_and_tilt_stop(tmp_path):
    cfg = make_cfg(tmp_path)
    ax, ay, hd, nodes = start()
    cap = Capture()
    r = rl.Relay(cfg, KEY, sock=cap)
    r.on_snapshot(snapshot(ax, ay, hd, nodes, lost=("robot3",)))
    kinds = {port: [k for k, _ in decoded(cap, port)] for port in range(6000, 6006)}
    assert kinds[6003] == [wire.COMMAND] and all(kinds[p] == [wire.MEASUREMENT] for p in kinds if p != 6003)
    assert "robot 3 stopped" in r.warnings[0]
    cap.sent.clear()
    r.on_snapshot(snapshot(ax, ay, hd, nodes, lost=("c1",)))
    assert all(k == wire.COMMAND for p in range(6000, 6006) for k, _ in decoded(cap, p))
    assert r.pack_stop == "the load lost tracking"


def tilted(nodes, deg, axis_deg):
    """The load (an equilateral triangle: its three nodes) made level at its centroid, node 0
    where its floor projection points from there, then turned rigidly by `deg` about a horizontal
    axis through the centroid at `axis_deg` from +x: a load tilted by exactly `deg` (the angle
    between its normal and the vertical), its edges its own."""
    cx, cy, cz = (sum(n[k] for n in nodes) / 3.0 for k in range(3))
    edge = math.dist(nodes[0], nodes[1])
    ux, uy = math.cos(math.radians(axis_deg)), math.sin(math.radians(axis_deg))
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    (x0, y0, _), (x1, y1, _), (x2, y2, _) = nodes
    turn = 1.0 if (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0) > 0 else -1.0  # CCW or not
    out = []
    for j in range(3):
        a = math.atan2(y0 - cy, x0 - cx) + turn * j * 2.0 * math.pi / 3.0
        px, py = edge / math.sqrt(3.0) * math.cos(a), edge / math.sqrt(3.0) * math.sin(a)
        dot = ux * px + uy * py  # Rodrigues about (ux, uy, 0) of (px, py, 0)
        out.append((cx + px * c + ux * dot * (1 - c), cy + py * c + uy * dot * (1 - c),
                    cz + (ux * py - uy * px) * s))
    return out


@pytest.mark.parametrize("axis_deg", [0.0, 75.0, 200.0])
def test_tilt_stop_is_at_the_configured_limit(tmp_path, axis_deg):
    # tilt_stop_deg = 15 (CONFIG): 14.9 degrees the pack goes on (each robot its measurement),
    # 15.1 degrees it is stopped, whichever way the load tips
    cfg = make_cfg(tmp_path)
    assert cfg.tilt_stop_deg == 15.0
    ax, ay, hd, nodes = start()
    for deg, stops in ((14.9, False), (15.1, True)):
        tipped = tilted(nodes, deg, axis_deg)
        for j in range(3):  # rigid: the edges are the load's
            assert math.dist(tipped[j], tipped[(j + 1) % 3]) == pytest.approx(
                math.dist(nodes[j], nodes[(j + 1) % 3]), abs=1e-6)
        cap = Capture()
        r = rl.Relay(cfg, KEY, sock=cap)
        r.on_snapshot(snapshot(ax, ay, hd, tipped))
        kinds = [k for p in range(6000, 6006) for k, _ in decoded(cap, p)]
        if stops:
            assert r.pack_stop == "load tilt 15.1 deg is past the 15.0 deg limit", (deg, r.pack_stop)
            assert kinds == [wire.COMMAND] * 6 and all(
                x[1] == wire.STOP for p in range(6000, 6006) for _, x in decoded(cap, p))
        else:
            assert r.pack_stop is None, (deg, r.pack_stop)
            assert kinds == [wire.MEASUREMENT] * 6


def test_frames_stop_every_robot_stops(tmp_path):
    cfg = make_cfg(tmp_path)
    ax, ay, hd, nodes = start()
    clock = [100.0]
    cap = Capture()
    r = rl.Relay(cfg, KEY, sock=cap, now=lambda: clock[0])
    r.on_snapshot(snapshot(ax, ay, hd, nodes))
    cap.sent.clear()
    clock[0] += 0.05
    r.on_silence()
    assert not cap.sent
    clock[0] += 0.06
    r.on_silence()
    assert r.pack_stop.startswith("no mocap frame") and len(cap.sent) == 6
    s = r.status()
    assert "STOPPED" in rl.status_line(s)


def test_status_warns_when_rates_fall(tmp_path):
    cfg = make_cfg(tmp_path)
    ax, ay, hd, nodes = start()
    clock = [0.0]
    r = rl.Relay(cfg, KEY, sock=Capture(), now=lambda: clock[0])
    for k in range(10):  # 10 frames in a second: far below 60 Hz
        clock[0] += 0.1
        r.on_snapshot(snapshot(ax, ay, hd, nodes, t=clock[0]))
    line = rl.status_line(r.status(1.0))
    assert "WARNING: mocap rate 10 Hz is below 60 Hz" in line
    assert "r0 10Hz" in line


@pytest.mark.parametrize("text, field", [
    ("[pack]\npreset = 'moon'", "pack.preset"),
    ("[pack]\nmode = 'sideways'", "pack.mode"),
    ("[pack]\nrate_hz = -1", "pack.rate_hz"),
    ("[pack]\ngoal = [1]", "pack.goal"),
    ("[load]\nbody = 'l'\ncorners = ['a', 'b', 'c']", "load"),
    ("[load]\ncorners = ['a']", "load.corners"),
    ("[load]\nbody = 'l'\n[[robots]]\nid = 9\nbody = 'r'", "robots"),
    ("[colour]\nx = 1", "colour"),
    ("[controller]\ntrim_tauu = 0.1", "controller.trim_tauu: unknown controller parameter (known: "),
])
def test_bad_pack_config_names_the_field(tmp_path, text, field):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(packconfig.PackConfigError) as e:
        packconfig.load(p)
    assert field in str(e.value) and str(p) in str(e.value) and "\n" not in str(e.value)


def test_robot_entries_are_checked(tmp_path):
    cfg_text = "[load]\nbody = 'l'\n" + "".join("[[robots]]\nid = %d\nbody = 'r%d'\n" % (i % 5, i) for i in range(6))
    p = tmp_path / "dup.toml"
    p.write_text(cfg_text)
    with pytest.raises(packconfig.PackConfigError, match=r"robots\[5\].id: robot 0 appears twice"):
        packconfig.load(p)


def test_load_as_one_body_gives_its_nodes(tmp_path):
    cfg = make_cfg(tmp_path)
    cfg.corner_bodies = None
    cfg.load_body = "load"
    cfg.node_offsets = packconfig.default_node_offsets("paper-sim")
    yaw = 0.3
    snap = snapshot([0.0] * 6, [0.0] * 6, [0.0] * 6, [(0, 0, 0)] * 3,
                    extra={"load": RigidBody(30, "load", (1.0, 2.0, 0.2), quat_yaw(yaw), True, 0.0)})
    r = rl.Relay(cfg, KEY, sock=Capture())
    r.estimate(snap)
    R = packconfig.default_node_offsets("paper-sim")[0]
    assert math.isclose(r.state.nx[0], 1.0 + R[0] * math.cos(yaw) - R[1] * math.sin(yaw), abs_tol=1e-12)
    assert math.isclose(r.state.nz[2], 0.2, abs_tol=1e-12) and r.tilt_deg < 1e-6


def test_sim_source_drives_the_relay(tmp_path):
    # the simulator as a mocap source: its frames make the relay send each robot its measurement
    from host.relay.mocap import make_source
    from host.standin import sim_source  # noqa: F401  (registers `sim`)
    cfg = make_cfg(tmp_path)
    cfg.corner_bodies = ["corner0", "corner1", "corner2"]
    cfg.obstacle_bodies = []
    src = make_source("sim", scenario="balance", speed=0)
    src.open()
    cap = Capture()
    clock = [0.0]
    r = rl.Relay(cfg, KEY, sock=cap, now=lambda: clock[0])  # on the simulation's clock
    n = 0
    while n < 100:
        snap = src.poll(0.0)
        if snap is None:
            break
        clock[0] = snap.time_s
        r.on_snapshot(snap._replace(received_s=snap.time_s))
        n += 1
    src.close()
    assert n == 100 and r.pack_stop is None
    for i in range(6):
        got = decoded(cap, 6000 + i)
        assert len(got) == 100 and all(k == wire.MEASUREMENT for k, _ in got)
    assert r.tilt_deg < 10.0 + 1e-6


def test_the_relay_learns_each_robots_boot_nonce_and_a_new_one_after_a_restart(tmp_path):
    # docs/WIRE.md, Sessions and replay: the relay pings a robot whose nonce it does not know, or
    # whose telemetry has gone silent (a restarted robot refuses the packets bound to its old
    # nonce), at most every PING_EVERY_S, and binds its packets to the nonce the answer carries
    cfg = make_cfg(tmp_path)
    ax, ay, hd, nodes = start()
    clock = [0.0]
    cap = Capture()
    r = rl.Relay(cfg, KEY, sock=cap, now=lambda: clock[0])
    log = wire.Receiver(KEY, None)

    def sent_to(port):
        out = []
        for addr, data in cap.sent:
            if addr[1] == port:
                kind, x = log.decode(data)
                out.append(("ping" if kind == wire.COMMAND and x[1] == wire.PING else
                            wire.TYPE_NAMES[kind], bytes(data[wire.TO_AT:wire.TO_AT + 8])))
        cap.sent.clear()
        return out

    def telemetry(boot):
        tel = (0, 0, (0.0, 0.0, 0.0), 0, 1, 0, 0, 0, (0, 3, 0), 40000, 800, 0)
        r.on_datagram(bytes(boot.telemetry(wire.HOST, *tel, to=r.tx.nonce)))

    def frames(seconds):
        for _ in range(int(round(seconds * 100))):
            clock[0] += 0.01
            r.on_snapshot(snapshot(ax, ay, hd, nodes, t=clock[0]))

    boot1, boot2 = wire.Sender(KEY, 2, 1), wire.Sender(KEY, 2, 1)  # robot 2, two boots
    zeros = bytes(8)
    frames(0.02)
    assert sent_to(6002)[:2] == [("ping", zeros), ("measurement", zeros)]  # not known yet
    telemetry(boot1)
    frames(0.3)
    got = sent_to(6002)
    assert got and all(x == ("measurement", boot1.nonce) for x in got), got[:3]
    frames(0.6)  # then silent (it restarted): pinged again, bound to the old nonce still
    got = sent_to(6002)
    assert ("ping", boot1.nonce) in got and got.count(("ping", boot1.nonce)) <= 2, got
    telemetry(boot2)  # the answer of its new boot
    frames(0.1)
    assert set(sent_to(6002)) == {("measurement", boot2.nonce)}
    old = r.rx.counts()["nonce"]
    telemetry(boot1)  # the earlier boot's telemetry, replayed: refused, nothing rebound
    frames(0.05)
    assert r.rx.counts()["nonce"] == old + 1 and set(sent_to(6002)) == {("measurement", boot2.nonce)}
    # robot 0 never answered: pinged every 0.5 s (at 0.01, 0.51 and 1.01 s), and never more
    assert r.links[2].pings == 2 and r.links[0].pings == 3
