"""Host-in-the-loop in the MuJoCo world (`pack hil --world mujoco`): six unchanged firmware
instances on the real MicroPython unix port, their wheel speeds (through the forward omniwheel
kinematics) the velocity set-points of MuJoCo's drive servos, their measurements from the one
sensing function reading MuJoCo's state. In lockstep the run is the pure MuJoCo simulation's, to
float32 on the wire: 4.6e-9 m (agents) and 1.4e-9 m (nodes) on `balance`, measured (offboard
4.0e-9 m; lab-balance 5.1e-9 m)."""
import json

import pytest

import needs  # noqa: E402  (tests/needs.py: a test-extra module missing fails, not skips)

needs.module("mujoco")
from host.cli import main  # noqa: E402
from host.standin import hil  # noqa: E402
from sim_harness import runner, scenario  # noqa: E402

AGREES_M = 1e-8  # lockstep against runner.run(world="mujoco"), as the kinematic world's claim
TICKS_PER_S = 50  # balance's control rate
STEPS_PER_TICK = 20  # 1 ms physics under a 20 ms control tick


def node_gap(a, b):
    return max(abs(x - y) for ta, tb in zip(a.nodes, b.nodes) for x, y in zip(ta, tb))


@pytest.mark.parametrize("mode", ["onboard", "offboard"])
def test_lockstep_balance_in_mujoco_succeeds_and_is_the_pure_mujoco_simulation(mode):
    # onboard: the robots run the controller; offboard: the host does and sends velocities
    sc = scenario.load("balance")
    s, trace = hil.run_hil(sc, world="mujoco", mode=mode)
    assert s["mode"] == mode
    assert s["success"], s["failures"]
    assert s["world"] == "mujoco" and "micropython" in s["interpreter"]
    ticks = int(round(sc.duration_s * sc.rate_hz))
    assert s["physics_steps"] == ticks * STEPS_PER_TICK
    assert all(r["sent"] == r["answered"] == ticks and r["rejected"] == 0 for r in s["per_robot"])
    ref = runner.run(sc, world="mujoco")
    assert s["first_below_s"] == ref.metrics.first_below_s
    assert hil.max_deviation_m(trace, ref.trace) < AGREES_M
    assert node_gap(trace, ref.trace) < AGREES_M
    # and it is MuJoCo's world, not the kinematic one: the servos' lag moves the robots
    # millimetres away from where the kinematic world's robots go (2.3 mm measured)
    kin = runner.run(sc)
    assert hil.max_deviation_m(trace, kin.trace) > 1e-3
    assert 0.0 < s["ground_lost_m"] < 0.005 and s["physical_failures"] == []
    assert s["max_residual_m"] > 1e-9  # soft rods: micrometres, not the kinematic world's 1e-12


def test_realtime_balance_in_mujoco_comes_level():
    # the robots on their own clock, the simulator against the wall clock; which tick a robot
    # acts on follows the machine's scheduling, so only the verdict and a loose bound are checked
    sc = scenario.load("balance")
    s, trace = hil.run_hil(sc, world="mujoco", clock="realtime", horizon_s=4.0)
    print("\nrealtime, MuJoCo world, 4 s of balance: below 2 deg after %s s, %d late ticks, worst "
          "lag %.1f ms" % (s["first_below_s"], s["late_ticks"], s["max_tick_lag_ms"]))
    assert s["world"] == "mujoco" and s["clock"] == "realtime"
    assert s["physics_steps"] == 4 * TICKS_PER_S * STEPS_PER_TICK
    assert s["first_below_s"] is not None and s["final_tilt_deg"] < 2.0, s
    ref = runner.run(sc, world="mujoco", horizon_s=4.0)
    assert hil.max_deviation_m(trace, ref.trace) < 0.03  # 2.7 mm measured on a quiet machine


def test_pack_hil_world_mujoco_compares_with_the_mujoco_simulation(tmp_path, capsys):
    out = tmp_path / "hil.json"
    rc = main(["hil", "--scenario", "balance", "--world", "mujoco", "--duration-s", "3", "--compare",
               "--json", str(out)])
    assert rc == 0
    rep = json.loads(out.read_text())
    assert rep["world"] == "mujoco" and rep["success"]
    assert rep["max_deviation_from_sim_m"] < AGREES_M  # --compare runs the MuJoCo simulation
    text = capsys.readouterr().out
    assert "world: MuJoCo's physics): SUCCESS" in text
    assert "largest deviation from the pure simulation: %.2e m" % rep["max_deviation_from_sim_m"] in text


def test_an_unknown_hil_world_is_refused_by_name():
    with pytest.raises(hil.HilError, match="world must be direct, motive, mujoco, not 'moon'"):
        hil.run_hil(scenario.load("balance"), world="moon", horizon_s=0.1)
    assert main(["hil", "--world", "moon"]) == 1
