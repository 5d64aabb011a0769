"""Issue 16 in the simulator: [[trajectory]] scenario tables, their reach checks, the runs that
follow them and their tracking metrics. Expected values are worked out by hand from the
triangle (circumradius R, an edge R / 2 from the centre, a node 1.5 R from the edge opposite)."""

import dataclasses
import math

import pytest

from sim_harness import runner, scenario
from sim_harness.scenario import ScenarioError

H = math.sqrt(0.30 ** 2 - 0.21 ** 2)  # paper-sim node height [m]
R = 0.30


def _parse(trajectory, **extra):
    doc = {"preset": "paper-sim", "start": {"tilt_deg": 0.0}, "trajectory": trajectory}
    doc.update(extra)
    return scenario.parse(doc, "t.toml")


def test_waypoints_default_to_the_one_before_and_the_first_to_the_start():
    sc = _parse([{"t_s": 1.0}, {"t_s": 12.0, "height_m": 0.25, "yaw_deg": 30.0}, {"t_s": 60.0, "xy": [1.0, 2.0]}])
    w = sc.waypoints()
    assert w[0] == pytest.approx((1.0, 0.0, 0.0, H, 0.0, 0.0, 0.0))
    assert w[1] == pytest.approx((12.0, 0.0, 0.0, 0.25, 0.0, 0.0, math.radians(30.0)))
    assert w[2] == pytest.approx((60.0, 1.0, 2.0, 0.25, 0.0, 0.0, math.radians(30.0)))


@pytest.mark.parametrize("waypoint, words", [
    ({"t_s": 2.0, "height_m": 0.31}, ["trajectory[1]", "node 0", "reach"]),
    ({"t_s": 2.0, "height_m": 0.15, "tilt_deg": 45.0}, ["trajectory[1]", "tilt 45.0 deg"]),
    ({"t_s": 2.0, "tilt_deg": 50.0}, ["trajectory[1].tilt_deg"]),
    ({"t_s": 0.5}, ["trajectory[1].t_s", "not after"]),
    ({"t_s": 2.0, "pitch": 3.0}, ["trajectory[1].pitch", "unknown field"]),
    ({"height_m": 0.2}, ["trajectory[1].t_s", "missing"]),
])
def test_a_waypoint_the_rig_cannot_take_is_refused_by_name(waypoint, words):
    with pytest.raises(ScenarioError) as e:
        _parse([{"t_s": 1.0}, waypoint])
    for w in words:
        assert w in str(e.value)


def test_an_edge_node_beyond_reach_is_named():
    # tilted 8 deg towards node 0 with the centre at 0.29 m: nodes 1 and 2 at
    # 0.29 + 0.5 R sin 8 deg = 0.311 m > the 0.30 m rods
    with pytest.raises(ScenarioError, match=r"trajectory\[0\]: cannot be reached: node 1 at 0.311"):
        _parse([{"t_s": 1.0, "height_m": 0.29, "tilt_deg": 8.0, "tilt_dir_deg": 90.0}])


def test_a_trajectory_excludes_a_goal_but_not_the_oracle():
    with pytest.raises(ScenarioError, match="goal.xy"):
        _parse([{"t_s": 1.0}], goal={"xy": [1.0, 0.0]})
    assert _parse([{"t_s": 1.0}], controller={"name": "oracle"}).controller == "oracle"


def test_tip_holds_8_degrees_about_the_edge_and_returns_level():
    sc = scenario.load("tip")
    assert [w[0] for w in sc.waypoints()] == [1.0, 4.0, 9.0, 12.0]
    for ctrl in ("toggle", "trim"):
        seen = {}

        def look(t, pack, seen=seen):
            for mark in (0.5, 7.0, 15.0):
                if abs(t - mark) < 1e-6:
                    seen[mark] = (tuple(pack.nz), pack.tilt_deg())
        run = runner.run(sc, controller=ctrl, record=False, on_tick=look)
        s = run.metrics.summary()
        assert s["success"], (ctrl, s["failures"])
        tol = sc.controller_params()["z_tol"] + 1e-3  # the controllers' stop band
        (z0, z1, z2), tilt = seen[0.5]  # level: every node at the centre height
        assert max(abs(z - H) for z in (z0, z1, z2)) < tol and tilt < 2.0
        (z0, z1, z2), tilt = seen[7.0]  # tipped: the edge at H, node 0 1.5 R sin 8 below it
        assert abs(z1 - H) < tol and abs(z2 - H) < tol
        assert abs(z0 - (H - 1.5 * R * math.sin(math.radians(8.0)))) < tol
        assert abs(tilt - 8.0) < 1.0
        (z0, z1, z2), tilt = seen[15.0]
        assert tilt < 2.0
        assert s["trajectory_rms_orientation_error_deg"] < 1.0, (ctrl, s)
        assert s["trajectory_rms_height_error_m"] < 0.01
        assert s["trajectory_max_orientation_error_deg"] < 2.5
        assert all(r is not None for r in s["trajectory_waypoint_reached_s"]), s


def test_a_turn_of_90_degrees_is_followed():
    sc = dataclasses.replace(scenario.load("tip"), duration_s=16.0, noise_height_m=0.002, loss=0.1,
                             trajectory=[{"t_s": 1.0}, {"t_s": 12.0, "yaw_deg": 90.0}])
    for ctrl in ("toggle", "trim"):
        run = runner.run(sc, controller=ctrl, record=False)
        s = run.metrics.summary()
        assert s["success"], (ctrl, s["failures"])
        assert s["trajectory_rms_yaw_error_deg"] < 3.0, (ctrl, s)
        assert s["trajectory_waypoint_reached_s"][1] is not None, (ctrl, s)


def test_a_scenario_without_a_trajectory_reports_no_tracking():
    run = runner.run(scenario.load("balance"), controller="toggle", record=False, horizon_s=1.0)
    assert not any(k.startswith("trajectory_") for k in run.metrics.summary())
