"""The relay's stop paths (host/relay/relay.py), in-process on a captured socket and a clock of the
test's own: the load's tilt worked by hand on loads off the origin; no mocap frame for more than
frame_timeout_ms (100 ms by default) stops every robot, not a moment sooner; the pack's stop
latches (its first reason kept, no measurement sent after it, each later stop resent to every
robot); a robot whose body is lost gets one stop, and its measurements again when it is back;
a load body the mocap does not stream stops the pack, naming the config field; the relay's loop
stops every robot when it ends. Expected values: the pack config's documented defaults and
geometry worked out here (docs/MUTATION.md: these kill mutants tools/mutation.sh found alive)."""
import math

import pytest

from host.relay import relay as rl
from shared_algo import wire
from shared_algo.sensing import PackState

from test_relay import KEY, Capture, decoded, make_cfg, snapshot, start

PORTS = range(6000, 6006)


def tilt(nodes):
    st = PackState()
    for j, (x, y, z) in enumerate(nodes):
        st.nx[j], st.ny[j], st.nz[j] = x, y, z
    return rl._tilt_deg(st)


def test_the_tilt_of_a_load_off_the_origin_worked_by_hand():
    x, y, z = 1.0, 2.0, 0.4  # node 0, away from the origin on every axis
    assert tilt([(x, y, z), (x + 1.0, y, z), (x, y + 1.0, z)]) == pytest.approx(0.0, abs=1e-9)
    # node 1 raised by tan 30 deg over its 1 m edge along x: the normal (-tan 30, 0, 1), 30 deg
    t30 = math.tan(math.radians(30.0))
    assert tilt([(x, y, z), (x + 1.0, y, z + t30), (x, y + 1.0, z)]) == pytest.approx(30.0, abs=1e-9)
    # node 2 raised by 1 m over its 1 m edge along y: the normal (0, -1, 1), 45 deg
    assert tilt([(x, y, z), (x + 1.0, y, z), (x, y + 1.0, z + 1.0)]) == pytest.approx(45.0, abs=1e-9)
    # the same load with its nodes listed clockwise (the normal points down): the same tilt
    assert tilt([(x, y, z), (x, y + 1.0, z + 1.0), (x + 1.0, y, z)]) == pytest.approx(45.0, abs=1e-9)
    # edges of 0.5 m (along x) and 2 m (along y), node 0 the one raised by h = 0.25 m:
    # u = (0.5, 0, -h), v = (0, 2, -h), their cross product n = (2h, 0.5h, 1), so the tilt is
    # atan(h * sqrt(4 + 0.25)) = atan(0.5154) = 27.26 deg
    h = 0.25
    want = math.degrees(math.atan(h * math.sqrt(4.25)))
    assert tilt([(x, y, z + h), (x + 0.5, y, z), (x, y + 2.0, z)]) == pytest.approx(want, abs=1e-9)
    assert 27.2 < want < 27.3
    # on its edge (the three nodes in a vertical plane), or all at one point: 90 deg, a stop
    assert tilt([(x, y, z), (x + 1.0, y, z), (x + 0.5, y, z + 1.0)]) == pytest.approx(90.0, abs=1e-9)
    assert tilt([(x, y, z)] * 3) == 90.0


class Quiet(Capture):
    """The relay's socket: what it sends is kept; no robot answers."""

    def recv(self, n):
        raise BlockingIOError


def relay(tmp_path):
    cfg = make_cfg(tmp_path)
    clock = [100.0]
    cap = Quiet()
    r = rl.Relay(cfg, KEY, sock=cap, now=lambda: clock[0])
    return r, cap, clock


def sent(cap):
    """{port: [(kind, op or None)]} of what the relay sent, its pings left out."""
    out = {}
    for p in PORTS:
        out[p] = [(k, x[1] if k == wire.COMMAND else None) for k, x in decoded(cap, p)]
    return out


STOP = (wire.COMMAND, wire.STOP)
MEAS = (wire.MEASUREMENT, None)


def test_no_frame_for_more_than_100_ms_stops_every_robot_not_sooner(tmp_path):
    r, cap, clock = relay(tmp_path)
    assert r.cfg.frame_timeout_ms == 100.0  # the pack config's default
    r.on_silence()  # before the first frame: nothing to time out
    assert r.pack_stop is None and not cap.sent
    ax, ay, hd, nodes = start()
    r.on_snapshot(snapshot(ax, ay, hd, nodes))
    cap.sent.clear()
    clock[0] = 100.0 + 0.09995  # 99.95 ms
    r.on_silence()
    assert r.pack_stop is None and not cap.sent
    clock[0] = 100.0 + 0.10005  # 100.05 ms
    r.on_silence()
    assert r.pack_stop == "no mocap frame for 100 ms"
    assert sent(cap) == {p: [STOP] for p in PORTS}
    assert [link.stops for link in r.links] == [1] * 6
    cap.sent.clear()
    clock[0] += 1.0
    r.on_silence()  # stopped already: not again at every poll
    assert not cap.sent and r.pack_stop == "no mocap frame for 100 ms"


def test_the_pack_stop_latches_its_first_reason_and_nothing_moves_after_it(tmp_path):
    r, cap, clock = relay(tmp_path)
    ax, ay, hd, nodes = start()
    r.stop_pack("first reason")
    r.stop_pack("second reason")
    assert r.pack_stop == "first reason"
    assert sent(cap) == {p: [STOP, STOP] for p in PORTS}  # each stop is sent to every robot
    assert [link.stops for link in r.links] == [2] * 6
    assert [w for w in r.warnings if w.startswith("pack stopped")] == ["pack stopped: first reason"]
    cap.sent.clear()
    for k in range(3):  # good frames after the stop: no measurement goes out
        clock[0] += 0.01
        r.on_snapshot(snapshot(ax, ay, hd, nodes, t=0.01 * k))
    assert sent(cap) == {p: [] for p in PORTS} and r.pack_stop == "first reason"
    assert "STOPPED" in rl.status_line(r.status())


def test_a_lost_robot_gets_one_stop_and_its_measurements_again_when_back(tmp_path):
    r, cap, clock = relay(tmp_path)
    ax, ay, hd, nodes = start()
    frames = [("robot2",), ("robot2",), ("robot2",), (), (), ("robot2", "robot4")]
    for k, lost in enumerate(frames):
        clock[0] += 0.01
        r.on_snapshot(snapshot(ax, ay, hd, nodes, t=0.01 * k, lost=lost))
    got = sent(cap)
    assert got[6002] == [STOP, MEAS, MEAS, STOP]
    assert got[6004] == [MEAS] * 5 + [STOP]
    assert all(got[p] == [MEAS] * 6 for p in (6000, 6001, 6003, 6005))
    assert r.links[2].stops == 2 and r.links[4].stops == 1 and r.links[0].stops == 0
    assert r.links[2].stopped_for == "its rigid body 'robot2' lost tracking"
    assert r.pack_stop is None
    assert [w for w in r.warnings if "stopped" in w] == [  # a repeat is counted, not listed
        "robot 2 stopped: its rigid body 'robot2' lost tracking",
        "robot 4 stopped: its rigid body 'robot4' lost tracking"]


def test_a_load_corner_the_mocap_does_not_stream_stops_the_pack_naming_the_field(tmp_path):
    r, cap, clock = relay(tmp_path)
    ax, ay, hd, nodes = start()
    s = snapshot(ax, ay, hd, nodes)
    bodies = dict(s.bodies)
    del bodies["c1"]
    r.on_snapshot(s._replace(bodies=bodies))
    assert r.pack_stop.startswith("load.corners[1] = 'c1' is not among the bodies the mocap streams"), r.pack_stop
    assert r.pack_stop.endswith("the pack is kept stopped")
    assert sent(cap) == {p: [STOP] for p in PORTS}


class Source:
    """A finite mocap source: the frames given (None: a poll with no frame, the clock moved on
    by 60 ms), then finished."""

    def __init__(self, polls, clock):
        self.polls = list(polls)
        self.clock = clock
        self.finished = False

    def poll(self, timeout_s):
        if not self.polls:
            self.finished = True
            return None
        p = self.polls.pop(0)
        self.clock[0] += 0.01 if p is not None else 0.06
        return p


def test_the_relays_loop_times_out_on_silence_and_stops_every_robot_when_it_ends(tmp_path):
    r, cap, clock = relay(tmp_path)
    ax, ay, hd, nodes = start()
    frames = [snapshot(ax, ay, hd, nodes, t=0.01 * k) for k in range(3)]
    lines = []
    rl.run(r, Source(frames + [None], clock), status_every_s=100.0, print_fn=lines.append)
    assert r.pack_stop == "relay ended"  # 60 ms of silence: no timeout yet
    assert sent(cap) == {p: [MEAS] * 3 + [STOP] for p in PORTS}
    r, cap, clock = relay(tmp_path)
    rl.run(r, Source(frames + [None, None], clock), status_every_s=100.0, print_fn=lines.append)
    assert r.pack_stop == "no mocap frame for 100 ms"  # 120 ms: stopped in the loop, then at its end
    assert sent(cap) == {p: [MEAS] * 3 + [STOP, STOP] for p in PORTS}


class Recorder:
    def __init__(self):
        self.flushes = self.statuses = 0
        self.frames = []

    def mocap(self, snap):
        self.frames.append(snap)

    def packet(self, *a, **kw):
        pass

    def flush(self):
        self.flushes += 1

    def status(self, s):
        self.statuses += 1


def test_the_loop_prints_a_status_line_each_period_passes_the_sources_news_and_flushes(tmp_path):
    r, cap, clock = relay(tmp_path)
    r.recorder = Recorder()
    ax, ay, hd, nodes = start()

    class Ticking(Source):  # frames 0.25 s apart (exact in binary): a status line a second
        def poll(self, timeout_s):
            if not self.polls:
                self.finished = True
                return None
            self.clock[0] += 0.25
            return self.polls.pop(0)

        def news(self):
            return ["the source dropped 3 frames"]

    frames = [snapshot(ax, ay, hd, nodes, t=0.25 * k) for k in range(8)]
    lines = []
    rl.run(r, Ticking(frames, clock), status_every_s=1.0, print_fn=lines.append)
    assert len(lines) == 2, lines  # at 1.0 s and 2.0 s
    assert r.recorder.statuses == 2 and r.recorder.flushes >= 8 and len(r.recorder.frames) == 8
    assert "the source dropped 3 frames" in r.warnings
