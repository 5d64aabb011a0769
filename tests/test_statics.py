"""Rod forces and robot margins at rest (sim_harness.worlds.statics), against values worked by hand.

Sign convention under test: a rod's axial force is positive in compression."""
import math
import tomllib

import numpy as np
import pytest

from kinematics_helpers import agents_of, nodes_of, random_start
from shared_algo.params import geometry
from sim_harness import runner, scenario
from sim_harness.worlds import bodies, cspace, statics

G = 9.81


def light(preset="lab", **over):
    """The preset's bodies with massless rods, g = 9.81, overrides applied."""
    return bodies.bodies(preset, dict(dict(rod_mass_kg=0.0, gravity_mps2=G), **over))


def level(preset="lab"):
    g = geometry(preset)
    return g, cspace.unpack(cspace.nominal_configuration(g))


# ---- the symmetric level posture ------------------------------------------------------------
# Level load, every agent at the same reach and +-spread off its node's radial line: by the
# 3-fold symmetry and the mirror symmetry at each node every rod carries the same force f. The
# horizontal parts cancel (at each node the two tangential parts cancel; the three radial sums
# point at the centre and cancel, and pass through the vertical axis: no moment); the vertical
# parts carry the weight: 6 f sin(e) = W, f = W / (6 sin e), sin e = (node_z - joint_z) / L.
# Lab: sin e = 0.33 / 0.35; W = 0.5 kg * 9.81 = 4.905 N -> f = 0.867045 N.

def test_symmetric_level_posture_every_rod_carries_w_over_6_sin_e():
    g, (a, n) = level("lab")
    st = statics.solve(a, n, g, light())
    sin_e = 0.33 / 0.35
    expected = 0.5 * G / (6.0 * sin_e)
    assert expected == pytest.approx(0.867045, abs=1e-6)
    assert not st.unbounded and st.reason is None
    np.testing.assert_allclose(st.forces_n, expected, rtol=1e-12)
    assert st.max_compression_n == pytest.approx(expected) and st.max_tension_n == 0.0


def test_symmetric_level_posture_with_heavy_rods_carries_half_of_each_rod():
    # each rod hangs half its weight on the load: W_total = (M + 6 m_r / 2) g
    g, (a, n) = level("paper-sim")
    st = statics.solve(a, n, g, light("paper-sim", rod_mass_kg=0.2, load_mass_kg=1.0))
    sin_e = g["node_z_m"] / 0.30  # joints on the floor
    np.testing.assert_allclose(st.forces_n, (1.0 + 3 * 0.2) * G / (6.0 * sin_e), rtol=1e-12)


def test_symmetric_level_posture_margins_by_hand():
    # lab, f = 0.867045 N, cos e = sqrt(0.0136) / 0.35 = 0.116619 / 0.35 = 0.333197
    # push H = f cos e = 0.288897 N; normal N = 1.0 * 9.81 + f sin e = 9.81 + 0.8175 = 10.6275 N
    # tip = N * 0.0225 - H * 0.11 = 0.239119 - 0.031779 = 0.207340 N m
    # slide = min(0.5 * 10.6275, 3.0) - H = 3.0 - 0.288897 = 2.711103 N
    g, (a, n) = level("lab")
    st = statics.solve(a, n, g, light())
    np.testing.assert_allclose(st.push_n, 0.288897, atol=1e-6)
    np.testing.assert_allclose(st.normal_n, 10.627500, atol=1e-6)
    np.testing.assert_allclose(st.tip_margin_nm, 0.207340, atol=1e-6)
    np.testing.assert_allclose(st.slide_margin_n, 2.711103, atol=1e-6)
    assert st.failures() == []


# ---- margins of a hand-worked robot ---------------------------------------------------------

HAND = dict(robot_mass_kg=1.0, rod_mass_kg=0.0, gravity_mps2=10.0, tip_arm_m=0.02, mu=0.5,
            drive_force_n=3.0)


@pytest.mark.parametrize("f, push, normal, tip, slide", [
    # compression 10 N along u = (0.6, 0, 0.8): H = 6, N = 10 + 8 = 18,
    # tip = 18 * 0.02 - 6 * 0.11 = -0.30 (tips), slide = min(9, 3) - 6 = -3 (slides)
    (10.0, 6.0, 18.0, -0.30, -3.0),
    # tension 2 N: H = 1.2, N = 10 - 1.6 = 8.4, tip = 0.168 - 0.132 = 0.036,
    # slide = min(4.2, 3) - 1.2 = 1.8
    (-2.0, 1.2, 8.4, 0.036, 1.8),
    # tension 20 N lifts the robot: N = 10 - 16 = -6, no friction: slide = 0 - 12
    (-20.0, 12.0, -6.0, -6 * 0.02 - 12 * 0.11, -12.0),
    # light push, friction limits: f = 1: H = 0.6, N = 10.8, hold = min(5.4, 3) = 3
    (1.0, 0.6, 10.8, 10.8 * 0.02 - 0.6 * 0.11, 2.4),
])
def test_robot_margins_by_hand(f, push, normal, tip, slide):
    body = bodies.bodies("lab", HAND)
    g = dict(geometry("lab"), joint_z_m=0.11)
    u = np.array([[0.6, 0.0, 0.8]] * 6)
    got = statics.robot_margins([f] * 6, u, g, body)
    for v, want in zip(got, (push, normal, tip, slide)):
        np.testing.assert_allclose(v, want, atol=1e-12)


def test_friction_limits_when_the_drive_is_strong():
    body = bodies.bodies("lab", dict(HAND, drive_force_n=100.0))
    g = geometry("lab")
    # f = 10 along (0.6, 0, 0.8): N = 18, mu N = 9 < 100: slide = 9 - 6 = 3
    slide = statics.robot_margins([10.0] * 6, np.array([[0.6, 0.0, 0.8]] * 6), g, body)[3]
    np.testing.assert_allclose(slide, 3.0, atol=1e-12)


def test_joints_on_the_floor_never_tip_a_robot_it_still_stands_on():
    g = geometry("paper-sim")
    body = bodies.bodies("paper-sim", HAND)
    tip = statics.robot_margins([50.0] * 6, np.array([[0.6, 0.0, 0.8]] * 6), g, body)[2]
    np.testing.assert_allclose(tip, (10.0 + 40.0) * 0.02, atol=1e-12)


# ---- random assembled postures: the balance holds -------------------------------------------

@pytest.mark.parametrize("preset", ["lab", "paper-sim"])
def test_force_and_moment_balance_hold_on_random_assembled_postures(preset):
    body = bodies.bodies(preset, dict(rod_mass_kg=0.07, load_mass_kg=1.3,
                                      load_com_m=(0.02, -0.01, 0.015)))
    g = geometry(preset)
    for seed in range(10):
        pack = random_start(preset, seed).pack
        a, n = agents_of(pack), nodes_of(pack)
        st = statics.solve(a, n, g, body)
        assert not st.unbounded
        joints = np.column_stack([a, np.full(6, g["joint_z_m"])])
        top = n[[i // 2 for i in range(6)]]
        u = (top - joints) / np.linalg.norm(top - joints, axis=1)[:, None]
        on_load = st.forces_n[:, None] * u - np.array([0, 0, 0.5 * 0.07 * G])
        weight = np.array([0.0, 0.0, -1.3 * G])
        com = statics.centre_of_mass(n, body)
        # sum of forces, and moments about the world origin (not the point solve() used)
        total = on_load.sum(axis=0) + weight
        moment = np.cross(top, on_load).sum(axis=0) + np.cross(com, weight)
        assert np.abs(total).max() < 1e-9
        assert np.abs(moment).max() < 1e-9
        # the per-tick path gives the same forces
        fast = statics.fast_forces(pack.ax, pack.ay, pack.nx, pack.ny, pack.nz, g, body)
        np.testing.assert_allclose(fast, st.forces_n, atol=1e-10)


def test_the_centre_of_mass_offset_is_in_the_load_frame():
    # level load, yaw 0: load x points to node 0 at angle 0, so a COM at +x moves towards node 0;
    # node 0's rods then carry more than the others
    g = geometry("lab")
    a, n = cspace.unpack(cspace.nominal_configuration(g))
    st = statics.solve(a, n, g, light(load_com_m=(0.05, 0.0, 0.0)))
    assert st.forces_n[0] > st.forces_n[2] and st.forces_n[1] > st.forces_n[4]
    np.testing.assert_allclose(statics.centre_of_mass(n, light(load_com_m=(0.05, 0.0, 0.0))),
                               [0.05, 0.0, g["node_z_m"]], atol=1e-12)


def test_a_heavier_load_scales_the_forces_linearly():
    g = geometry("lab")
    pack = random_start("lab", 3).pack
    a, n = agents_of(pack), nodes_of(pack)
    f1 = statics.solve(a, n, g, light(load_mass_kg=0.5)).forces_n
    f3 = statics.solve(a, n, g, light(load_mass_kg=1.5)).forces_n
    np.testing.assert_allclose(f3, 3.0 * f1, rtol=1e-12)


# ---- approaching a singular posture ---------------------------------------------------------

def test_forces_grow_without_bound_towards_the_singular_posture():
    # cspace.singular_posture(alpha=30): the null twist is a yaw with climb, along which the
    # weight does work, so the balance needs forces ~ 1 / distance: x10 per decade of t -> 1
    g = geometry("lab")
    peaks = []
    for k in range(1, 6):
        a, n = cspace.unpack(cspace.singular_family(g, 1.0 - 10.0 ** -k, 30.0))
        st = statics.solve(a, n, g, light())
        assert not st.unbounded
        peaks.append(np.abs(st.forces_n).max())
    ratios = [b / a for a, b in zip(peaks, peaks[1:])]
    assert all(7.0 < r < 13.0 for r in ratios), ratios
    assert peaks[-1] > 1e3 * 0.5 * G  # 1e-5 from singular: over 1000 times the weight


def test_the_singular_posture_is_reported_as_unbounded_not_a_numpy_error():
    g = geometry("lab")
    for alpha in (0.0, 30.0):
        a, n = cspace.unpack(cspace.singular_posture(g, alpha))
        st = statics.solve(a, n, g, light())
        assert st.unbounded and st.forces_n is None
        assert st.cond > statics.COND_UNBOUNDED
        assert "singular posture" in st.reason and "unbounded" in st.reason
        assert st.max_compression_n is None and st.failures() == []
        p = cspace.unpack(cspace.singular_posture(g, alpha))
        assert statics.fast_forces(p[0][:, 0], p[0][:, 1], p[1][:, 0], p[1][:, 1], p[1][:, 2],
                                   g, light()) is None


# ---- per run, through the runner -------------------------------------------------------------

def _lab_balance(**body):
    text = (scenario.SCENARIO_DIR / "lab-balance.toml").read_text()
    doc = tomllib.loads(text)
    doc["bodies"] = body
    return scenario.parse(doc, "lab-balance+bodies")


def test_a_run_reports_rod_forces_and_margins_and_a_heavier_load_scales_them():
    # the kinematic world's motion does not depend on the masses, so with massless rods the
    # largest compression of a run is exactly proportional to the load's mass
    s1 = runner.run(_lab_balance(rod_mass_kg=0.0, load_mass_kg=0.5), record=False).metrics.summary()
    s4 = runner.run(_lab_balance(rod_mass_kg=0.0, load_mass_kg=2.0), record=False).metrics.summary()
    assert s1["rod_max_compression_n"] > 0.5 * G / 6  # at least the level share
    assert s4["rod_max_compression_n"] == pytest.approx(4.0 * s1["rod_max_compression_n"], rel=1e-9)
    assert s1["physical_failures"] == [] and s1["min_tip_margin_nm"] > 0.0
    assert s4["min_tip_margin_nm"] < s1["min_tip_margin_nm"]
    for k in ("first_below_2deg_s", "settle_s", "max_tilt_deg", "success"):
        assert s1[k] == s4[k]


def test_a_load_too_heavy_for_the_rig_tips_and_slides_but_keeps_its_kinematic_verdict():
    plain = runner.run(_lab_balance(), record=False).metrics.summary()
    heavy = runner.run(_lab_balance(load_mass_kg=60.0), record=False).metrics.summary()
    # 60 kg: each rod ~ 60 * 9.81 / (6 * 0.94) ~ 104 N, push ~ 35 N > 3 N drive: slides;
    # tip = (9.8 + 98) * 0.0225 - 35 * 0.11 < 0: tips
    assert heavy["physical_failures"] == ["tipped", "slid"]
    assert heavy["first_tip_s"] == 0.0 and heavy["min_slide_margin_n"] < -30.0
    assert heavy["success"] == plain["success"] and heavy["failures"] == plain["failures"]


def test_bodies_table_errors_name_the_field():
    with pytest.raises(scenario.ScenarioError, match="bodies.robot_mas_kg: unknown physical"):
        _lab_balance(robot_mas_kg=1.0)
    with pytest.raises(scenario.ScenarioError, match="bodies.mu: must be >= 0"):
        _lab_balance(mu=-0.1)
    with pytest.raises(scenario.ScenarioError, match="bodies.load_com_m: expected"):
        _lab_balance(load_com_m=[0.0, 0.0])
    with pytest.raises(scenario.ScenarioError, match="bodies.drive_tau_s: must be > 0, got 0"):
        _lab_balance(drive_tau_s=0.0)
    # the drive's bandwidth is a stated assumption with its unit, and a scenario may set it
    assert bodies.bodies("lab")["drive_tau_s"] == 0.01
    assert _lab_balance(drive_tau_s=0.03).body_params()["drive_tau_s"] == 0.03


def test_study_reports_count_the_trials_that_tipped_slid_or_had_a_rod_in_tension():
    from sim_harness.metrics import physics_report
    runs = [runner.run(_lab_balance(load_mass_kg=m), record=False).metrics.summary()
            for m in (0.5, 60.0)]
    rep = physics_report(runs)
    assert rep["tipped_trials"] == 1 and rep["slid_trials"] == 1
    assert rep["physical_failure_trials"] == 1
    assert rep["rod_max_compression_n"] == runs[1]["rod_max_compression_n"]
    assert rep["min_tip_margin_nm"] == runs[1]["min_tip_margin_nm"] < 0.0
    assert rep["rod_tension_trials"] == sum(1 for s in runs if s["rod_tension_s"] > 0.0)
    assert physics_report([])["rod_max_compression_n"] is None


def test_pack_sim_json_and_text_carry_the_rod_figures(tmp_path, capsys):
    import json
    from host.cli import main
    toml = tmp_path / "heavy.toml"
    toml.write_text((scenario.SCENARIO_DIR / "lab-balance.toml").read_text().replace(
        'name = "lab-balance"', 'name = "heavy"') + "\n[bodies]\nload_mass_kg = 60.0\n")
    rc = main(["sim", "--scenario", str(toml), "--out", str(tmp_path)])
    out = capsys.readouterr().out
    s = json.loads((tmp_path / "heavy.json").read_text())
    assert s["physical_failures"] == ["tipped", "slid"] and s["min_tip_margin_nm"] < 0.0
    assert s["rod_max_compression_n"] > 100.0  # ~ 60 * 9.81 / (6 * 0.94) = 104 N level
    assert "a robot tipped and slid" in out and "rods: compression up to" in out
    assert rc == (0 if s["success"] else 2)  # the kinematic verdict decides the exit code
