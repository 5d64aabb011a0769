"""Kinematics against MuJoCo, open loop (issue 15 part 3, sim_harness/worlds/open_loop.py): MuJoCo's
robots driven along the agent paths a kinematic run recorded, no controllers. Set exactly on
those paths, MuJoCo's load follows the kinematic world's within 1 mm (0.008 mm on balance, 0.032
mm on obstacle-course, measured): the soft constraints and the load's inertia are that small.
Driven by their servos, the lag and the 3 N force limit come on top, and on obstacle-course the
replay departs where the statics says a rod's push beats a robot's drive."""
import functools
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import needs  # noqa: E402  (tests/needs.py: a test-extra module missing fails, not skips)

needs.module("mujoco")
from sim_harness import runner, scenario  # noqa: E402
from sim_harness.worlds import mujoco_model, open_loop  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]


@functools.lru_cache(maxsize=None)
def kinematic_run(name):
    return runner.run(scenario.load(name))


@pytest.mark.parametrize("name", ["balance", "obstacle-course"])
def test_mujoco_carries_the_load_within_1_mm_of_the_kinematic_world_along_its_paths(name):
    run = kinematic_run(name)
    rep = open_loop.replay(run, "exact")
    assert len(rep.t) == len(run.trace.t) - 1 and rep.t[-1] == run.trace.t[-1]
    assert rep.agent_gap_m.max() < 1e-9  # the robots are where the kinematic robots were
    assert rep.node_gap_m.max() < 1e-3, rep.summary()  # the 1 mm
    assert rep.node_gap_m.max() > 1e-7  # MuJoCo's, not a copy: soft rods, a load with mass
    assert rep.anchor_m.max() < mujoco_model.RESIDUAL_BOUND_M


def test_on_balance_the_servos_lag_is_a_start_transient_of_millimetres():
    run = kinematic_run("balance")
    exact = open_loop.replay(run, "exact")
    servo = open_loop.replay(run, "servo")
    r = servo.summary()
    # the robots start from rest behind 3 N servos, their wheels on their drive pads: 2.5 mm at
    # 0.38 s, measured (the model with robots on slides: 2.2 mm at 0.06 s); then they hold
    assert 1e-3 < r["max_node_gap_m"] < 5e-3 and r["at_s"] < 0.6, r
    assert servo.node_gap_m[servo.t > 1.0].max() < 1e-3  # 0.31 mm measured (after 1.5 s: 0.003 mm)
    assert r["max_node_gap_m"] > 20 * exact.node_gap_m.max()


def test_on_obstacle_course_the_servo_replay_departs_where_the_statics_says_a_robot_slides():
    run = kinematic_run("obstacle-course")
    slide = run.metrics.summary()["first_slide_s"]
    assert slide is not None  # the kinematic world's posture: a push beats the 3 N drive (28.9 s)
    rep = open_loop.replay(run, "servo", until_s=slide + 3.0)
    assert rep.t[-1] == pytest.approx(slide + 3.0, abs=0.03)
    over = rep.t[rep.node_gap_m > 0.01]
    assert len(over) and abs(over[0] - slide) < 1.0, (over[:1], slide)  # 28.32 s measured
    assert rep.agent_gap_m.max() > 0.05  # the robot's ground is lost, and the replay with it
    assert rep.node_gap_m[rep.t < slide - 1.0].max() < 0.01


def test_an_unknown_drive_or_a_run_without_a_trace_is_refused():
    with pytest.raises(ValueError, match="drive: 'mocap'"):
        open_loop.replay(kinematic_run("balance"), "mocap")
    bare = runner.run(scenario.load("balance"), record=False, horizon_s=0.1)
    with pytest.raises(ValueError, match="no recorded trace"):
        open_loop.replay(bare, "exact")


def test_the_tool_prints_each_drives_row():
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "open_loop_replay.py"), "--scenario", "balance"],
                         capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    rows = [ln for ln in out.stdout.splitlines() if ln.startswith("  | ")]
    assert len(rows) == 1 + len(open_loop_rows())
    exact = next(ln for ln in rows if ln.startswith("  | robots exact"))
    assert "| never / never |" in exact
    gap_mm = float(exact.split("|")[2].split()[0])
    assert 0.0 < gap_mm < 1.0
    bad = subprocess.run([sys.executable, str(ROOT / "tools" / "open_loop_replay.py"), "--scenario", "nope"],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert bad.returncode == 1 and bad.stderr.startswith("open_loop_replay: --scenario: nope: no such scenario")
    assert len(bad.stderr.splitlines()) == 1


def open_loop_rows():
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import open_loop_replay
    finally:
        sys.path.pop(0)
    return open_loop_replay.ROWS
