"""Issue 16's built-in manipulation scenarios (pick-and-place, door), the load-time speed check
of a trajectory (sim_harness.pace) and obstacles overhead (sim_harness.overhead). Expected
values are worked out by hand from the rods (length L, joint at 0) and the triangle."""

import dataclasses
import math

import pytest

from sim_harness import runner, scenario
from sim_harness.overhead import load_clearance
from sim_harness.pace import SPEED_SHARE, agent_speed
from sim_harness.scenario import ScenarioError

H = math.sqrt(0.30 ** 2 - 0.21 ** 2)  # paper-sim node height [m]
R = 0.30
L = 0.30


def _parse(trajectory, **extra):
    doc = {"preset": "paper-sim", "start": {"tilt_deg": 0.0}, "trajectory": trajectory}
    doc.update(extra)
    return scenario.parse(doc, "t.toml")


def test_the_speed_a_carry_needs_is_smoothsteps_peak():
    # a carry of D in T: the centre's speed peaks mid-way at 1.5 D / T, and every agent moves with it
    sc = _parse([{"t_s": 1.0}, {"t_s": 41.0, "xy": [2.0, 0.0]}])
    s, rigid, radial, w = agent_speed(sc.trajectory_plan(), 21.0, R, 0.0, L)
    assert rigid == pytest.approx(1.5 * 2.0 / 40.0) and radial == pytest.approx(0.0, abs=1e-9)
    # a lift of dz in T: the node rises at up to 1.5 dz / T, the agent moves radially at that
    # times rise / reach (h^2 + z^2 = L^2); mid-lift from H to H + 0.06 m the node is at H + 0.03
    sc = _parse([{"t_s": 1.0}, {"t_s": 5.0, "height_m": H + 0.06}])
    s, rigid, radial, w = agent_speed(sc.trajectory_plan(), 3.0, R, 0.0, L)
    z = H + 0.03
    assert radial == pytest.approx(1.5 * 0.06 / 4.0 * z / math.sqrt(L * L - z * z), rel=1e-4)
    # a turn by a in T: w peaks at 1.5 a / T; the farthest agent is R + reach from the centre
    sc = _parse([{"t_s": 1.0}, {"t_s": 21.0, "yaw_deg": 90.0}])
    s, rigid, radial, w = agent_speed(sc.trajectory_plan(), 11.0, R, 0.0, L)
    assert w == pytest.approx(1.5 * math.pi / 2 / 20.0)
    assert rigid == pytest.approx(w * (R + 0.21), rel=1e-6)


@pytest.mark.parametrize("waypoint, words", [
    ({"t_s": 21.0, "xy": [2.0, 0.0]}, ["trajectory[1]: too fast", "0.150 m/s", "v_max"]),  # 1.5 * 2 / 20
    ({"t_s": 2.0, "height_m": H + 0.06}, ["trajectory[1]: too fast", "node's height"]),
    ({"t_s": 6.0, "yaw_deg": 90.0}, ["trajectory[1]: too fast", "rad/s"]),  # 0.47 rad/s > 0.2
])
def test_a_waypoint_too_fast_to_follow_is_refused_by_name(waypoint, words):
    with pytest.raises(ScenarioError) as e:
        _parse([{"t_s": 1.0}, waypoint])
    for w in words:
        assert w in str(e.value), str(e.value)


def test_a_waypoint_just_within_the_speed_share_is_taken():
    # 2 m with a peak of 1.5 * 2 / T = 0.98 * SPEED_SHARE * v_max (0.1 m/s)
    T = 1.5 * 2.0 / (0.98 * SPEED_SHARE * 0.1)
    _parse([{"t_s": 1.0}, {"t_s": 1.0 + T, "xy": [2.0, 0.0]}])
    with pytest.raises(ScenarioError, match="too fast"):
        _parse([{"t_s": 1.0}, {"t_s": 1.0 + T * 0.96, "xy": [2.0, 0.0]}])


def test_the_load_clearance_to_an_overhead_shape():
    tri = [(0.0, 0.3), (-0.26, -0.15), (0.26, -0.15)]
    assert load_clearance(tri, ("polygon", [(-1, 0.35), (1, 0.35), (1, 1), (-1, 1)])) == pytest.approx(0.05)
    assert load_clearance(tri, ("polygon", [(-1, 0.2), (1, 0.2), (1, 1), (-1, 1)])) < 0.0
    assert load_clearance(tri, ("disc", (0.0, -0.25, 0.04))) == pytest.approx(0.06)
    assert load_clearance(tri, ("disc", (0.0, 0.0, 0.01))) < 0.0  # under the middle of the load


def test_overhead_obstacles_are_not_the_robots_and_must_be_above_0():
    sc = scenario.load("door")
    assert len(sc.overhead) == 2 and not sc.polygons and not sc.discs
    with pytest.raises(ScenarioError, match=r"obstacles\[0\].above_m: must be > 0"):
        _parse([{"t_s": 1.0}], obstacles=[{"disc": [1.0, 0.0, 0.1], "above_m": 0.0}])


def _summary(sc, ctrl, **kw):
    return runner.run(sc, controller=ctrl, record=False, **kw).metrics.summary()


@pytest.mark.parametrize("ctrl", ["toggle", "trim"])
def test_pick_and_place_lifts_carries_turns_and_lowers(ctrl):
    sc = scenario.load("pick-and-place")
    w = sc.waypoints()
    assert [round(r[3] - H, 4) for r in w] == [0.0, 0.06, 0.06, 0.06, 0.0]  # lifted by 6 cm
    assert (w[2][1], w[2][2]) == (2.0, 0.0) and math.degrees(w[3][6]) == pytest.approx(90.0)
    seen = {}

    def look(t, pack):
        for mark in (30.0, 70.0):
            if abs(t - mark) < 1e-6:
                seen[mark] = (sum(pack.nz) / 3.0, pack.centre())
    s = _summary(sc, ctrl, on_tick=look)
    assert s["success"], s["failures"]
    assert s["min_obstacle_clearance_m"] > 0.0  # the agents went past the posts
    assert abs(seen[30.0][0] - (H + 0.06)) < 0.01  # carried lifted
    assert abs(seen[70.0][0] - H) < 0.01 and math.hypot(seen[70.0][1][0] - 2.0, seen[70.0][1][1]) < 0.05
    assert s["trajectory_rms_orientation_error_deg"] < 1.0 and s["trajectory_rms_yaw_error_deg"] < 3.0
    assert s["trajectory_rms_height_error_m"] < 0.01
    assert all(r is not None for r in s["trajectory_waypoint_reached_s"])


def test_the_door_is_passed_turned_and_not_otherwise():
    sc = scenario.load("door")
    s = _summary(sc, "trim")
    assert s["success"], s["failures"]
    assert 0.0 < s["min_load_overhead_clearance_m"] < 0.05
    straight = [{k: v for k, v in w.items() if k != "yaw_deg"} for w in sc.trajectory]
    s = _summary(dataclasses.replace(sc, trajectory=straight), "trim")
    assert "collision" in s["failures"] and s["min_load_overhead_clearance_m"] < 0.0
    assert s["min_obstacle_clearance_m"] is None  # no robot ever had an obstacle to hit


def test_a_random_start_keeps_the_trajectorys_yaw_and_draws_the_rest_as_before():
    import random
    from sim_harness.placement import start_configuration
    base = dataclasses.replace(scenario.load("pick-and-place"), random_start=True)
    free = dataclasses.replace(base, trajectory=[])
    a = start_configuration(base, random.Random(42))
    b = start_configuration(free, random.Random(42))
    assert a.yaw == 0.0 and b.yaw != 0.0  # the trajectory starts at start.yaw_deg = 0
    assert (a.tilt_dir, a.spreads, a.headings) == (b.tilt_dir, b.spreads, b.headings)
