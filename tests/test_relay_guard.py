"""host/relay/guard.py's checks at their documented bounds, in-process and without a network:
a tracked body is believed only inside room_m (25 m by default, each axis), with a quaternion of
norm 1 +- 5 %, and no farther from its last pose than max_speed_m_s (5 m/s) times the largest
step of the three clocks plus 5 cm, until it stays 3 frames at a place it jumped to; a warning
once a second per body and reason; a measurement or velocity with a field a float32 cannot hold
is never signed, the field named; a stall is more than 2 control periods without a measurement
sent while at least 2 frames arrived. Every expected value is the module docstring's figure,
worked by hand here (docs/MUTATION.md: these kill the mutants tools/mutation.sh found alive)."""
import math
import types

import pytest

from host.relay.mocap import RigidBody, Snapshot
from host.relay.guard import F32_MAX, RelayGuard
from shared_algo.sensing import Measurement

LEVEL = (0.0, 0.0, 0.0, 1.0)


class FakeRelay:
    """What the guard asks of host.relay.relay.Relay: its configured bodies, warn(), links, pack_stop."""

    def __init__(self, names=("robot0", "c0", "box")):
        self.names = names
        self.warned = []
        self.links = []
        self.pack_stop = None

    def configured_bodies(self):
        return [("field_of_%s" % n, n, "what") for n in self.names]

    def warn(self, text):
        self.warned.append(text)


def body(name, pos, quat=LEVEL, tracked=True):
    return RigidBody(1, name, pos, quat, tracked, 0.0)


def snap(t, *bodies, received=None):
    return Snapshot(t, 1, t if received is None else received, None, {b.name: b for b in bodies})


def believed(guard, relay, s, now=None):
    """{name: tracked?} of the bodies of s after the guard's check."""
    out = guard.check(s, s.time_s if now is None else now, relay)
    return {n: b.tracking_valid for n, b in out.bodies.items()}


def guard(**cfg):
    return RelayGuard(types.SimpleNamespace(**cfg))


# ---- mocap frames ------------------------------------------------------------------------------
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_a_body_is_believed_up_to_the_room_and_not_a_centimetre_past(axis):
    for coord, ok in ((25.0, True), (-25.0, True), (25.01, False), (-25.01, False),
                      (math.nan, False), (math.inf, False)):
        g, r = guard(), FakeRelay()
        p = [1.0, 1.0, 1.0]
        p[axis] = coord
        assert believed(g, r, snap(0.0, body("robot0", tuple(p)))) == {"robot0": ok}, (axis, coord)
        assert g.refused == ({} if ok else {"room": 1})
        if not ok:
            assert len(r.warned) == 1 and r.warned[0].startswith("field_of_robot0 'robot0': position ")
            assert "outside the room (room_m = 25)" in r.warned[0]


def test_room_m_from_the_pack_config():
    g, r = guard(room_m=3.0), FakeRelay()
    assert believed(g, r, snap(0.0, body("robot0", (2.9, -2.9, 0.1)), body("c0", (0.0, 3.1, 0.0)))) == {
        "robot0": True, "c0": False}


def test_a_body_without_a_position_is_lost_not_an_error():
    g, r = guard(), FakeRelay()
    assert believed(g, r, snap(0.0, body("robot0", (None, 0.0, 0.0)), body("c0", (0.0, "x", 0.0)))) == {
        "robot0": False, "c0": False}
    assert g.refused == {"room": 2}


def test_a_quaternion_is_believed_within_5_percent_of_unit_norm():
    for norm, ok in ((1.0, True), (1.04, True), (0.96, True), (1.06, False), (0.94, False)):
        g, r = guard(), FakeRelay()
        q = (0.0, 0.0, 0.6 * norm, 0.8 * norm)
        assert believed(g, r, snap(0.0, body("robot0", (0.0, 0.0, 0.0), q))) == {"robot0": ok}, norm
        if not ok:
            assert g.refused == {"quaternion": 1}
            assert "norm %.3g) is not a unit quaternion" % norm in r.warned[0], r.warned
    for q in ((0.0, 0.0, 0.0, math.nan), (0.0, 0.0, 1.2, 0.0), (None, 0.0, 0.0, 1.0)):
        g, r = guard(), FakeRelay()
        assert believed(g, r, snap(0.0, body("robot0", (0.0, 0.0, 0.0), q))) == {"robot0": False}, q
        assert g.refused == {"quaternion": 1}


def test_a_move_is_believed_up_to_max_speed_times_the_time_plus_5_cm():
    # 0.1 s after the last pose: 5 m/s x 0.1 s + 0.05 m = 0.55 m allowed, in any direction
    for d, ok in ((0.54, True), (0.56, False)):
        for unit in ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, 1.0), (0.6, 0.0, -0.8)):
            g, r = guard(), FakeRelay()
            assert believed(g, r, snap(10.0, body("robot0", (1.0, 2.0, 0.5)))) == {"robot0": True}
            p = (1.0 + d * unit[0], 2.0 + d * unit[1], 0.5 + d * unit[2])
            assert believed(g, r, snap(10.1, body("robot0", p))) == {"robot0": ok}, (d, unit)
            assert g.refused == ({} if ok else {"jump": 1})
    g, r = guard(max_speed_m_s=1.0), FakeRelay()  # the pack config's max_speed_m_s: 0.15 m
    believed(g, r, snap(10.0, body("robot0", (0.0, 0.0, 0.0))))
    assert believed(g, r, snap(10.1, body("robot0", (0.14, 0.0, 0.0)))) == {"robot0": True}
    assert believed(g, r, snap(10.2, body("robot0", (0.30, 0.0, 0.0)))) == {"robot0": False}
    assert "moved 0.16 m in 0.1 s (more than max_speed_m_s = 1 allows)" in r.warned[0], r.warned


def test_the_time_of_a_move_is_the_largest_step_of_the_three_clocks():
    # the mocap's clock stalled, the arrival time and the relay's own 0.1 s on: 0.55 m allowed
    g, r = guard(), FakeRelay()
    g.check(Snapshot(5.0, 1, 100.0, None, {"robot0": body("robot0", (0.0, 0.0, 0.0))}), 50.0, r)
    s = Snapshot(5.0, 2, 100.1, None, {"robot0": body("robot0", (0.54, 0.0, 0.0))})
    assert g.check(s, 50.0, r).bodies["robot0"].tracking_valid  # the arrival time's step
    s = Snapshot(5.0, 3, 100.1, None, {"robot0": body("robot0", (1.08, 0.0, 0.0))})
    assert g.check(s, 50.1, r).bodies["robot0"].tracking_valid  # the relay's own clock's step
    # a clock gone backwards (or not a number) gives no time: only the other two count
    s = Snapshot(4.0, 4, None, None, {"robot0": body("robot0", (1.20, 0.0, 0.0))})
    assert not g.check(s, 50.1, r).bodies["robot0"].tracking_valid  # 0.12 m in no time
    s = Snapshot(4.0, 5, None, None, {"robot0": body("robot0", (1.12, 0.0, 0.0))})
    assert g.check(s, 50.1, r).bodies["robot0"].tracking_valid  # 4 cm: within the 5 cm slack


def test_a_body_that_stays_where_it_jumped_is_taken_there_at_the_third_frame():
    g, r = guard(), FakeRelay()
    t = [10.0]

    def frame(x):
        t[0] += 0.01
        return believed(g, r, snap(t[0], body("robot0", (x, 0.0, 0.0))))["robot0"]

    assert frame(0.0)
    assert [frame(2.0), frame(2.0), frame(2.0), frame(2.01)] == [False, False, True, True]
    assert g.refused == {"jump": 2}
    # a jump and back: the jump is forgotten, and a new one needs 3 frames again
    assert [frame(4.0), frame(2.0), frame(4.0), frame(4.0), frame(4.0)] == [False, True, False, False, True]
    # a body that jumps on and on (each frame somewhere new) is never taken
    assert [frame(6.0), frame(8.0), frame(10.0), frame(12.0)] == [False] * 4


def test_only_the_configured_tracked_bodies_are_checked_and_the_rest_kept_as_they_are():
    g, r = guard(), FakeRelay(names=("robot0", "c0"))
    good = body("robot0", (1.0, 1.0, 0.0))
    s = snap(0.0, good, body("other", (1e9, 0.0, 0.0)), body("c0", (1e9, 0.0, 0.0), tracked=False))
    assert g.check(s, 0.0, r) is s  # nothing to refuse: the same frame back
    s = snap(0.1, good, body("c0", (30.0, 0.0, 0.0)), body("other", (1e9, 0.0, 0.0)))
    out = g.check(s, 0.1, r)
    assert out.bodies["c0"] == s.bodies["c0"]._replace(tracking_valid=False)
    assert out.bodies["robot0"] is good and out.bodies["other"] is s.bodies["other"]
    assert s.bodies["c0"].tracking_valid  # the source's frame is not changed
    assert (out.time_s, out.frame_number, out.received_s) == (s.time_s, s.frame_number, s.received_s)


def test_a_warning_is_given_at_most_once_a_second_per_body_and_reason():
    g, r = guard(), FakeRelay()
    far = body("robot0", (30.0, 0.0, 0.0))
    for now in (0.0, 0.5, 0.99):
        g.check(snap(now, far, body("c0", (0.0, 40.0, 0.0))), now, r)
    assert len(r.warned) == 2 and g.refused == {"room": 6}  # one per body, each frame counted
    g.check(snap(1.0, far, body("c0", (0.0, 0.0, 0.0), (0, 0, 0, 2.0))), 1.0, r)
    assert len(r.warned) == 4  # a second on for robot0's; c0's, a new reason, at once
    assert "field_of_c0 'c0': quaternion" in r.warned[3]


# ---- packets -----------------------------------------------------------------------------------
def measurement(n_obs=2):
    m = Measurement()
    m.t, m.heading, m.node_dx, m.node_dy, m.node_z = 1.0, 0.5, 0.1, -0.2, 0.4
    m.centre_dx, m.centre_dy, m.goal_dx, m.goal_dy = 0.3, 0.2, 1.0, -1.0
    m.n_obs = n_obs
    m.obs_dx[:2] = [0.25, -F32_MAX]
    m.obs_dy[:2] = [F32_MAX, 0.0]
    return m


FIELDS = ("t", "heading", "node_dx", "node_dy", "node_z", "centre_dx", "centre_dy", "goal_dx", "goal_dy")


def test_a_measurement_that_a_float32_holds_passes():
    g = guard()
    g.check_measurement(measurement())  # +-F32_MAX itself is a float32
    for f in FIELDS:
        m = measurement()
        setattr(m, f, -F32_MAX)
        g.check_measurement(m)


@pytest.mark.parametrize("field", FIELDS)
def test_a_measurement_field_no_float32_holds_is_named(field):
    g = guard()
    for bad in (math.nan, math.inf, -math.inf, 3.5e38, -3.5e38, None):
        m = measurement()
        setattr(m, field, bad)
        with pytest.raises(ValueError) as e:
            g.check_measurement(m)
        assert str(e.value) == "%s = %r" % (field, bad)


def test_an_obstacle_return_no_float32_holds_is_named_and_unused_slots_are_not_read():
    g = guard()
    for k in (0, 1):
        for axis in ("obs_dx", "obs_dy"):
            m = measurement()
            getattr(m, axis)[k] = math.nan
            with pytest.raises(ValueError) as e:
                g.check_measurement(m)
            assert str(e.value).startswith("obs[%d] = (" % k), e.value
    m = measurement(n_obs=1)
    m.obs_dx[1] = math.nan  # beyond n_obs: not sent, not checked
    g.check_measurement(m)


def test_a_velocity_field_no_float32_holds_is_named():
    g = guard()
    g.check_velocity(F32_MAX, -F32_MAX, 0.0, 1.0)
    for k, name in enumerate(("vx", "vy", "wz", "heading")):
        for bad in (math.nan, 3.5e38, -math.inf, None):
            v = [0.1, -0.1, 0.0, 1.0]
            v[k] = bad
            with pytest.raises(ValueError) as e:
                g.check_velocity(*v)
            assert str(e.value) == "%s = %r" % (name, bad)


def test_a_packet_skipped_is_counted_and_warned_of_once_a_second_per_robot_and_field():
    g, r = guard(), FakeRelay()
    for now in (0.0, 0.3, 0.9):
        g.skip(2, ValueError("node_z = nan"), now, r.warn)
    g.skip(2, ValueError("heading = inf"), 0.9, r.warn)
    g.skip(3, ValueError("node_z = nan"), 0.9, r.warn)
    g.skip(2, ValueError("node_z = nan"), 1.0, r.warn)
    assert g.skipped == 6 and len(r.warned) == 4
    assert r.warned[0] == ("robot 2: packet not sent: node_z = nan (ValueError): a value out of range "
                           "is never signed")


# ---- stalls ------------------------------------------------------------------------------------
class Link:
    def __init__(self):
        self.sent = 0
        self.stopped_for = None


def stall_rig(rate_hz=50.0):
    g, r = guard(rate_hz=rate_hz), FakeRelay()
    r.links = [Link(), Link()]
    received = [0]
    g.frames_received = lambda: received[0]

    def frame(now, frames=1, sent=True):
        received[0] += frames
        if sent:
            r.links[1].sent += 1
        g.after_frame(r, now)
    return g, r, frame


def test_a_stall_is_more_than_two_control_periods_while_frames_kept_arriving():
    g, r, frame = stall_rig()  # 50 Hz: 2 periods are 40 ms
    frame(10.0)
    frame(10.039, frames=5)  # 39 ms: none
    assert g.stalls == 0
    frame(10.080, frames=2)  # 41 ms, and 2 frames came: a stall
    assert g.stalls == 1
    frame(11.080, frames=1)  # 1 s, but only the one frame that ended it: the mocap was silent
    assert g.stalls == 1
    frame(11.090, frames=9, sent=False)  # frames, nothing sent: not yet a stall ...
    frame(11.200, frames=1)  # ... the gap is counted when a measurement goes out again
    assert g.stalls == 2
    out = {"warnings": []}
    g.status(out)
    assert out["stalls"] == 2 and out["warnings"] == [
        "relay stalled 2 time(s): up to 120 ms without a measurement sent while mocap frames arrived "
        "(more than 2 control periods, 40 ms: the relay's computer is overloaded, or it is flooded)"]
    out = {"warnings": []}
    g.status(out)  # the next period: the count stays, the warning was for the last period only
    assert out == {"warnings": [], "stalls": 2}


def test_no_stall_is_counted_across_a_stop():
    g, r, frame = stall_rig(rate_hz=100.0)  # 20 ms
    frame(0.0)
    r.pack_stop = "the load lost tracking"
    frame(0.5, frames=30)
    r.pack_stop = None
    frame(0.6, frames=5)  # the first measurement after the stop: no gap to measure
    frame(0.61, frames=5)
    assert g.stalls == 0
    for link in r.links:  # every robot stopped: nothing is due
        link.stopped_for = "lost"
    frame(1.0, frames=20)
    r.links[0].stopped_for = None  # one robot back
    frame(1.5, frames=2)
    frame(1.515, frames=2)
    assert g.stalls == 0
    frame(1.54, frames=2)  # 25 ms with one robot sending: a stall
    assert g.stalls == 1


def test_without_a_frame_count_there_is_no_stall_watch():
    g, r, frame = stall_rig()
    g.frames_received = None
    for k in range(5):
        frame(float(k), frames=10)
    assert g.stalls == 0


# ---- found alive by the sampled run (docs/MUTATION.md) --------------------------------------------
def test_a_jump_is_measured_from_the_last_position_not_from_anything_else():
    # the last pose's clocks were (10, 10, 10): a body that jumps there from (1, 0, 0) is refused
    g, r = guard(), FakeRelay()
    g.check(Snapshot(10.0, 1, 10.0, None, {"robot0": body("robot0", (1.0, 0.0, 0.0))}), 10.0, r)
    s = Snapshot(10.01, 2, 10.01, None, {"robot0": body("robot0", (10.0, 10.0, 10.0))})
    assert not g.check(s, 10.01, r).bodies["robot0"].tracking_valid


def test_a_unit_quaternion_with_every_component_in_use_is_believed_after_a_move():
    # a move beyond the 5 cm slack goes through the full check, norm included: these are unit
    # quaternions (0.49 + 0.01 + 0.49 + 0.01 = 1), and 0.3 m in 0.1 s is within 5 m/s
    for q in ((0.7, 0.1, 0.7, 0.1), (0.1, 0.7, 0.1, 0.7)):
        g, r = guard(), FakeRelay()
        believed(g, r, snap(10.0, body("robot0", (0.0, 0.0, 0.0), q)))
        assert believed(g, r, snap(10.1, body("robot0", (0.3, 0.0, 0.0), q))) == {"robot0": True}, q
        assert g.refused == {}


def test_the_largest_float32_passes_on_either_side_of_every_field():
    g = guard()
    for f in FIELDS:
        for v in (F32_MAX, -F32_MAX):
            m = measurement()
            setattr(m, f, v)
            g.check_measurement(m)
    for k in (0, 1):
        for v in (F32_MAX, -F32_MAX):
            m = measurement()
            m.obs_dx[k] = m.obs_dy[k] = v
            g.check_measurement(m)
    for k in range(4):
        for v in (F32_MAX, -F32_MAX):
            vel = [0.1, -0.1, 0.0, 1.0]
            vel[k] = v
            g.check_velocity(*vel)


def test_a_skipped_packets_warning_is_keyed_by_its_field_not_its_value():
    g, r = guard(), FakeRelay()
    g.skip(2, ValueError("node_z = nan"), 0.0, r.warn)
    g.skip(2, ValueError("node_z = inf"), 0.5, r.warn)  # the same field within a second
    assert len(r.warned) == 1 and g.skipped == 2


def test_a_frame_count_not_known_yet_is_no_stall_and_no_error():
    g, r, frame = stall_rig()
    counts = iter([None, 5, 20])
    g.frames_received = lambda: next(counts)
    frame(10.0)  # the source does not know its count yet
    frame(10.5)
    frame(11.0)  # 500 ms and 15 frames since the last: counted
    assert g.stalls == 1


def test_each_status_period_reports_its_own_longest_stall():
    g, r, frame = stall_rig()
    frame(10.0)
    frame(10.12, frames=3)
    g.status({"warnings": []})
    frame(10.17, frames=3)  # 50 ms, the only stall of the next period
    out = {"warnings": []}
    g.status(out)
    assert "up to 50 ms without a measurement" in out["warnings"][0], out
