"""Issue 16: the oracle following a desired pose (sim_harness.oracle.pose_targets), the time to
each waypoint (metrics.TrajectoryMetrics' time_s) it is the yardstick of, and both in
`pack compare --scenario`. Expected values are worked out by hand."""

import math
import subprocess
import sys

import pytest

from shared_algo.trajectory import Pose, node_offset
from sim_harness import runner, scenario
from sim_harness.oracle import pose_targets
from sim_harness.studies import compare

H = math.sqrt(0.30 ** 2 - 0.21 ** 2)
R = 0.30
L = 0.30


def test_pose_targets_are_one_assembly_of_the_rig_in_the_pose():
    sc = scenario.load("pick-and-place")
    run = runner.run(sc, controller="oracle", record=False, horizon_s=0.02)
    pack = run.start.pack
    pose = Pose(0.4, -0.2, H + 0.04, math.radians(6.0), math.radians(30.0), math.radians(50.0))
    T = pose_targets(sc.geometry, pose, pack)
    for i, (x, y) in enumerate(T):
        dx, dy, dz = node_offset(pose, i >> 1, R)
        node = (pose.x + dx, pose.y + dy, pose.z + dz)
        assert math.dist((x, y, 0.0), node) == pytest.approx(L)  # every rod at its length
    # the angle off the node's radial line is kept: turned by 50 deg, the agents turned with it
    cx, cy = sum(pack.nx) / 3, sum(pack.ny) / 3
    for i in range(6):
        j = i >> 1
        now = math.atan2(pack.ay[i] - pack.ny[j], pack.ax[i] - pack.nx[j]) - math.atan2(pack.ny[j] - cy, pack.nx[j] - cx)
        dx, dy, _ = node_offset(pose, j, R)
        then = math.atan2(T[i][1] - pose.y - dy, T[i][0] - pose.x - dx) - math.atan2(dy, dx)
        assert math.cos(now - then) == pytest.approx(1.0)


def test_the_oracle_follows_tip_and_takes_smoothsteps_time_to_each_waypoint():
    s = runner.run(scenario.load("tip"), controller="oracle", record=False).metrics.summary()
    assert s["success"], s["failures"]
    assert s["trajectory_rms_orientation_error_deg"] < 0.05 and s["trajectory_rms_height_error_m"] < 5e-4
    times = s["trajectory_waypoint_time_s"]
    # waypoint 1 (8 deg, the centre 2.09 cm lower) from 1 s over 3 s: tracked exactly, its pose
    # is within 2 deg once the smoothstep s(u) = 3u^2 - 2u^3 passes 0.75 (1 cm: past 0.52), u = 0.6736
    lo, hi = 0.0, 1.0  # 3u^2 - 2u^3 = 0.75 in [0, 1], by bisection (it rises monotonically)
    for _ in range(60):
        u = 0.5 * (lo + hi)
        lo, hi = (u, hi) if 3 * u * u - 2 * u ** 3 < 0.75 else (lo, u)
    assert u == pytest.approx(0.6737, abs=1e-4)
    assert times[1] == pytest.approx(3.0 * u, abs=0.03)
    assert times[0] == 0.0 and times[2] == 0.0  # level from the start; the hold is the pose before
    assert times[3] == pytest.approx(3.0 * u, abs=0.03)  # back level, the same way


def test_compare_with_a_scenario_reports_tracking_and_the_ratio_to_the_oracle():
    rep = compare.run_compare(["trim", "oracle"], 2, noise_mm=(2.0,), loss=(0.1,), seed=5, workers=1,
                              progress=False, scenario=scenario.load("tip"))
    assert rep["scenario"] == "tip" and rep["horizon_s"] == 16.0 and rep["tilt_deg"] == 0.0
    trim, oracle = rep["cells"]
    assert trim["success_rate"] == 1.0
    t = trim["trajectory"]
    assert 0.0 < t["rms_orientation_error_deg"]["max"] < 1.0 and len(t["waypoint_time_s"]) == 4
    r = trim["ratio_waypoint_time_to_oracle"]
    assert r[0] is None and r[2] is None  # the oracle took 0 s: no ratio
    assert r[1] == pytest.approx(t["waypoint_time_s"][1]["median"] / oracle["trajectory"]["waypoint_time_s"][1]["median"])
    assert 1.0 <= r[1] < 1.5
    assert compare.worst_waypoint_ratio(trim) == max(r[1], r[3])
    text = compare.table(rep)
    assert "tracking" in text and "waypoint time / oracle's" in text


def test_compare_without_a_scenario_has_no_tracking_columns():
    rep = compare.run_compare(["toggle"], 1, noise_mm=(0.0,), loss=(0.0,), workers=1, progress=False, horizon_s=1.0)
    assert rep["scenario"] is None and rep["cells"][0]["trajectory"] is None
    assert "tracking" not in compare.table(rep)


def test_pack_compare_scenario_refuses_a_tilt_of_its_own(tmp_path):
    p = subprocess.run([sys.executable, "-m", "host.cli", "compare", "--scenario", "tip", "--tilt-deg", "5",
                        "--trials", "1", "--json", str(tmp_path / "c.json")], capture_output=True, text=True)
    assert p.returncode != 0 and "--tilt-deg: not with --scenario" in p.stderr
    p = subprocess.run([sys.executable, "-m", "host.cli", "compare", "--scenario", "no-such", "--trials", "1",
                        "--json", str(tmp_path / "c.json")], capture_output=True, text=True)
    assert p.returncode != 0 and "--scenario: no-such: no such scenario file" in p.stderr
    assert not (tmp_path / "c.json").exists()


def test_pack_montecarlo_scenario_reports_the_tracking(tmp_path):
    import json
    out = tmp_path / "mc.json"
    p = subprocess.run([sys.executable, "-m", "host.cli", "montecarlo", "--scenario", "tip", "--controller", "trim",
                        "--trials", "2", "--workers", "1", "--quiet", "--json", str(out)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    rep = json.loads(out.read_text())
    assert rep["tilt_deg"] == 0.0 and rep["horizon_s"] == 16.0 and rep["trials"] == 2
    t = rep["trajectory"]
    assert 0.0 < t["rms_orientation_error_deg"]["max"] < 1.0 and len(t["waypoint_time_s"]) == 4
    assert "tracking, RMS over the trajectory" in p.stdout
    p = subprocess.run([sys.executable, "-m", "host.cli", "montecarlo", "--scenario", "tip", "--horizon-s", "3",
                        "--json", str(tmp_path / "x.json")], capture_output=True, text=True)
    assert p.returncode != 0 and "--horizon-s: not with --scenario" in p.stderr
