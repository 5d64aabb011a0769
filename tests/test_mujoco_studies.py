"""The studies in the MuJoCo world (issue 15 part 2-3): `pack montecarlo`, `compare` and `courses`
with --world mujoco run the same seeded trials as in the kinematic world, and their per-trial
records differ only where the worlds do; and why obstacle-course is lost in MuJoCo (the drives'
lag against the toggle rule's one-tick test, docs/PHYSICS.md)."""
import importlib.util
import json
import pathlib

import pytest

from sim_harness import runner, scenario
from sim_harness.studies import compare, courses, montecarlo

import needs  # noqa: E402  (tests/needs.py: a test-extra module missing fails, not skips)

needs.module("mujoco")
from sim_harness.worlds import mujoco_model  # noqa: E402  (needs mujoco)

_spec = importlib.util.spec_from_file_location(
    "toggle_lag", pathlib.Path(__file__).resolve().parents[1] / "tools" / "toggle_lag.py")
_toggle_lag = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_toggle_lag)

# figures a trial's start fixes, whatever moves the pack afterwards
SAME_START = ("trial", "tilt_dir_deg")


def _both(fn):
    return fn("kinematic"), fn("mujoco")


def test_a_montecarlo_study_runs_the_same_trials_in_both_worlds():
    sc = montecarlo.study_scenario(seed=1)
    (rk, kin), (rm, phys) = _both(lambda w: montecarlo.run_study(sc, 4, 1, workers=1, progress=False, world=w))
    assert rk["world"] == "kinematic" and rm["world"] == "mujoco"
    assert len(kin) == len(phys) == 4
    for k, m in zip(kin, phys):
        # the same record, and MuJoCo's own figures of its robots' ground and rod forces
        assert set(k) < set(m) and {"physical_failures", "statics_physical_failures",
                                    "robot_max_tilt_deg", "mujoco_rod_max_compression_n"} <= set(m)
        for f in SAME_START:
            assert k[f] == m[f]
        # the same start posture: the same tilt and the same rod forces at t = 0 (the largest)
        assert m["max_tilt_deg"] == pytest.approx(k["max_tilt_deg"], abs=1e-6)
        assert m["rod_max_compression_n"] == pytest.approx(k["rod_max_compression_n"], abs=1e-6)
        # the same verdict, within two control ticks of each other
        assert m["success"] == k["success"] and m["failures"] == k["failures"] == []
        assert m["first_below_2deg_s"] == pytest.approx(k["first_below_2deg_s"], abs=0.041)
        # where the worlds differ: rigid rods against MuJoCo's soft constraints
        assert k["max_residual_m"] < 1e-9 < m["max_residual_m"] < mujoco_model.RESIDUAL_BOUND_M
    assert rk["success_rate"] == rm["success_rate"] == 1.0
    # the study's physics block: MuJoCo's own rod forces and verdicts beside the statics'
    pk, pm = rk["physics"], rm["physics"]
    assert "mujoco_rod_max_compression_n" not in pk
    assert pm["mujoco_rod_max_compression_n"] > 0.0 and pm["rod_force_gap_rms_n_median"] < 0.2
    assert pm["physical_failure_trials"] == pm["statics_physical_failure_trials"] == 0


def test_the_kinematic_study_is_unchanged_by_the_world_argument():
    sc = montecarlo.study_scenario(seed=3)
    _, before = montecarlo.run_study(sc, 2, 3, workers=1, progress=False)
    _, now = montecarlo.run_study(sc, 2, 3, workers=1, progress=False, world="kinematic")
    assert before == now


def test_an_unknown_world_is_refused_before_any_trial():
    sc = montecarlo.study_scenario()
    with pytest.raises(ValueError, match="world: 'moon'"):
        montecarlo.run_study(sc, 2, 1, workers=1, progress=False, world="moon")
    with pytest.raises(ValueError, match="world: 'moon'"):
        compare.run_compare(["toggle"], 1, workers=1, progress=False, world="moon")
    with pytest.raises(ValueError, match="world: 'moon'"):
        courses.run_benchmark(["toggle"], 1, workers=1, world="moon")


def test_a_compare_grid_runs_the_same_trials_in_both_worlds():
    def grid(w):
        return compare.run_compare(["toggle", "trim", "oracle"], 2, noise_mm=(0.0, 1.0), loss=(0.1,),
                                   workers=1, progress=False, keep_trials=True, world=w)
    kin, phys = _both(grid)
    assert kin["world"] == "kinematic" and phys["world"] == "mujoco"
    for dk, dm in zip(kin["trials_detail"], phys["trials_detail"]):
        assert (dk["controller"], dk["noise_mm"]) == (dm["controller"], dm["noise_mm"])
        for k, m in zip(dk["trials"], dm["trials"]):
            assert k["trial"] == m["trial"] and k["success"]
            # the same start; the oracle and trim reach level the same way in both worlds
            assert m["rod_max_compression_n"] >= k["rod_max_compression_n"] - 1e-6
            if dk["controller"] != "toggle":
                assert m["success"]
                assert m["first_below_2deg_s"] == pytest.approx(k["first_below_2deg_s"], abs=0.1)
    cells = {(c["controller"], c["noise_mm"]): c for c in phys["cells"]}
    kcells = {(c["controller"], c["noise_mm"]): c for c in kin["cells"]}
    assert cells[("toggle", 0.0)]["success_rate"] == kcells[("toggle", 0.0)]["success_rate"] == 1.0
    # where they differ: 1 mm of height noise flips the toggle, and MuJoCo's lagging drives turn
    # the flips into a chatter that loses the load (docs/PHYSICS.md); kinematic: all level
    assert kcells[("toggle", 1.0)]["success_rate"] == 1.0
    assert cells[("toggle", 1.0)]["success_rate"] < 0.5
    assert cells[("toggle", 1.0)]["flips"] > 10 * kcells[("toggle", 1.0)]["flips"]


def test_courses_run_the_same_courses_in_both_worlds():
    kin, phys = _both(lambda w: courses.run_benchmark(["toggle"], 2, seed=1, workers=1, limit_s=8.0, world=w))
    assert kin["world"] == "kinematic" and phys["world"] == "mujoco"
    assert [r["course"] for r in kin["runs"]] == [r["course"] for r in phys["runs"]]
    assert [r["family"] for r in kin["runs"]] == [r["family"] for r in phys["runs"]]
    # tipping and sliding counted as failures in both worlds: the statics' in the kinematic
    # one, MuJoCo's contacts' in MuJoCo
    for rep in (kin, phys):
        p = rep["per_controller"]["toggle"]
        assert p["successes_counting_physical"] == sum(
            1 for r in rep["runs"] if r["success"] and not r["physical_failures"])
    assert "counted a failure (MuJoCo's contacts)" in courses.table(phys)
    assert "counted a failure (the statics)" in courses.table(kin)


@pytest.mark.parametrize("cmd,extra,key", [
    ("montecarlo", ["--trials", "2"], "success_rate"),
    ("compare", ["--trials", "1", "--controllers", "toggle", "--noise-mm", "0", "--loss", "0",
                 "--placement", "nominal"], "cells"),
    ("courses", ["--courses", "1", "--limit-s", "5"], "per_controller"),
])
def test_the_study_commands_take_world_mujoco_and_say_so(cmd, extra, key, tmp_path, capsys):
    from host.cli import main
    out = tmp_path / (cmd + ".json")
    rc = main([cmd, "--world", "mujoco", "--workers", "1", "--quiet", "--json", str(out)] + extra)
    rep = json.loads(out.read_text())
    assert rc == 0 and rep["world"] == "mujoco" and key in rep
    assert "mujoco world" in capsys.readouterr().out


def test_a_study_command_refuses_an_unknown_world(tmp_path, capsys):
    from host.cli import main
    rc = main(["montecarlo", "--world", "moon", "--json", str(tmp_path / "m.json")])
    assert rc != 0 and not (tmp_path / "m.json").exists()
    assert "--world: invalid choice: 'moon'" in capsys.readouterr().err


# ---- why obstacle-course is lost in MuJoCo (docs/PHYSICS.md) --------------------------------

def lagged_run(name, lag, controller=None, horizon_s=None):
    """A kinematic run with the drives lagging (tools/toggle_lag.py's lag model)."""
    sc = scenario.load(name)
    st = _toggle_lag.lagged_start(sc, lag)
    return runner.run(sc, start=st, controller=controller, record=False, horizon_s=horizon_s)


def test_the_toggle_rule_loses_obstacle_course_to_drive_lag_in_the_kinematic_world_too():
    # the MuJoCo world's servos complete a median 57% of a tick's commanded step within the tick
    # (unlimited force): lag 0.43. No mass, no forces, no MuJoCo: the toggle rule still loses
    # the level (over 15 degrees by 16.2 s; the whole run fails: load_could_not_follow)
    ok = lagged_run("obstacle-course", 0.0, horizon_s=20.0).metrics.summary()
    lag = lagged_run("obstacle-course", 0.43, horizon_s=20.0).metrics.summary()
    trim = lagged_run("obstacle-course", 0.43, controller="trim", horizon_s=20.0).metrics.summary()
    assert ok["max_tilt_deg"] < 10.5 and ok["toggle_flips"] < 50
    assert lag["max_tilt_deg"] > 15.0 and lag["toggle_flips"] > 4 * ok["toggle_flips"]
    assert trim["max_tilt_deg"] < 10.5


def test_obstacle_course_in_mujoco_with_stiff_strong_drives_follows_the_kinematic_run():
    # the soft rods, the load's inertia and the 1 ms physics are not what loses the load: with a
    # 2 ms servo, 100 N drives, a floor that grips them (mu 20) and a wheel base wide enough
    # that such a drive's accelerations (50 m/s^2) do not tip the robots (1 m) the MuJoCo run
    # reaches the goal as the kinematic one does
    sc = scenario.load("obstacle-course")
    sc.bodies = dict(sc.bodies or {}, drive_force_n=100.0, drive_tau_s=0.002, mu=20.0, wheel_base_m=1.0)
    k = runner.run(sc, record=False).metrics.summary()
    m = runner.run(sc, record=False, world="mujoco").metrics.summary()
    assert k["success"] and m["success"]
    assert m["time_to_goal_s"] == pytest.approx(k["time_to_goal_s"], abs=0.2)
    assert m["max_tilt_deg"] < 10.5


# ---- pack bench: the MuJoCo world's speed --------------------------------------------------

def test_bench_reports_the_mujoco_worlds_steps_per_second_and_real_time_factor():
    from sim_harness.studies import bench
    mj = bench.mujoco_speed(trials=1, physics_steps=500)
    assert mj["timestep_s"] == 0.001 and mj["simulated_s"] == 15.0
    assert mj["physics_steps_per_s"] > 1000 and mj["physics_real_time_factor"] > 1.0
    assert mj["physics_us_per_step"] == pytest.approx(1e6 / mj["physics_steps_per_s"])
    # a closed-loop run: 50 control ticks and 1000 physics steps per simulated second
    assert mj["control_ticks_per_s"] == pytest.approx(50.0 * mj["real_time_factor"])
    assert mj["closed_loop_physics_steps_per_s"] == pytest.approx(1000.0 * mj["real_time_factor"])
    assert mj["real_time_factor"] > 1.0  # about 30x on one free core; shared CI cores: just faster


def test_pack_bench_prints_the_mujoco_world(capsys, monkeypatch):
    from host.cli import main
    from sim_harness.studies import bench
    monkeypatch.setattr(bench, "steps_per_second", lambda trials=20, seed=1: 1000.0)
    real = bench.mujoco_speed
    monkeypatch.setattr(bench, "mujoco_speed", lambda: real(trials=1, physics_steps=200))
    assert main(["bench", "--trials", "1", "--workers", "1", "--no-micropython"]) == 0
    out = capsys.readouterr().out
    assert "MuJoCo world, one process: physics" in out and "x real time" in out
    assert main(["bench", "--trials", "1", "--workers", "1", "--no-micropython", "--no-mujoco"]) == 0
    assert "MuJoCo" not in capsys.readouterr().out


# ---- issue 15 part 4: a rod's push tips and slides a robot (sim_harness/scenarios/lab-heavy-load.toml) --

def _heavy(mass_kg=None):
    sc = scenario.load("lab-heavy-load")
    if mass_kg is not None:
        sc.bodies = dict(sc.bodies, load_mass_kg=mass_kg)
    kin = runner.run(sc, record=False).metrics.summary()
    phys = runner.run(sc, record=False, world="mujoco").metrics.summary()
    return kin, phys


def test_the_statics_predicts_the_tip_and_slide_and_mujoco_shows_the_robot_losing_its_ground():
    kin, phys = _heavy()
    assert scenario.load("lab-heavy-load").body_params()["load_mass_kg"] == 2.5
    # the kinematic world levels the load, and its statics says a rod's push beats a drive
    assert kin["success"] and kin["physical_failures"] == ["tipped", "slid"]
    assert kin["first_slide_s"] == kin["first_tip_s"] == 0.0 and kin["min_slide_margin_n"] < -0.9
    # MuJoCo, by its contacts: a robot turns over on its wheels (tilt past 5 deg, a wheel
    # centimetres up) and is pushed off its place within the first 0.2 s; the load falls
    assert phys["physical_failures"] == ["tipped", "slid"]
    assert phys["mujoco_first_tip_s"] < 0.2 and phys["mujoco_first_slide_s"] < 0.2
    assert phys["robot_max_tilt_deg"] > 45.0 and phys["wheel_lift_max_m"] > 0.02
    assert phys["ground_lost_m"] > 0.1
    assert not phys["success"] and "load_would_fall" in phys["failures"]
    # and the statics, asked about MuJoCo's postures, agrees
    assert phys["statics_physical_failures"] == ["tipped", "slid"]


def test_a_lighter_load_keeps_every_margin_and_every_robot_on_its_ground():
    kin, phys = _heavy(1.5)
    assert kin["success"] and kin["physical_failures"] == [] and kin["min_slide_margin_n"] > 0.0
    assert kin["min_tip_margin_nm"] > 0.0
    assert phys["success"] and phys["physical_failures"] == [] and phys["statics_physical_failures"] == []
    assert phys["min_slide_margin_n"] > 0.0 and phys["min_tip_margin_nm"] > 0.0
    assert phys["robot_max_tilt_deg"] < mujoco_model.TIP_TILT_DEG
    assert phys["ground_lost_window_max_m"] < mujoco_model.SLIDE_M
