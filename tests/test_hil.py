"""Host-in-the-loop: six unchanged firmware instances on the real MicroPython unix port, the
simulator as their world, in lockstep over UDP on loopback. The agreement with the pure
simulation is checked at what the README claims: 1e-8 m on `balance` (4e-9 m measured), within
5 mm over trim's obstacle course (4.9 mm: float32 on the wire)."""
import json
import re

import pytest

# README: lockstep "matches the pure simulation to 1e-8 m on `balance`"; the toggle's obstacle
# course, not claimed there, measured 4.0e-7 m (onboard) and 1.6e-7 m (offboard)
AGREES_M = {"balance": 1e-8, "obstacle-course": 1e-6}

from host.cli import main
from registry_names import robot_names
from host.standin import hil
from sim_harness import runner, scenario


@pytest.mark.parametrize("mode", ["onboard", "offboard"])
@pytest.mark.parametrize("name", ["balance", "obstacle-course"])
def test_scenario_succeeds_and_matches_pure_simulation(name, mode):
    sc = scenario.load(name)
    summary, trace = hil.run_hil(sc, mode=mode)
    assert summary["success"], summary["failures"]
    assert summary["robots"] == 6 and summary["mode"] == mode
    assert "micropython" in summary["interpreter"]
    ticks = int(round(sc.duration_s * sc.rate_hz))
    for r in summary["per_robot"]:
        assert r["sent"] == r["answered"] == ticks
        assert r["rejected"] == 0 and r["missed"] == 0
    ref = runner.run(sc)
    assert hil.max_deviation_m(trace, ref.trace) < AGREES_M[name]  # same controller, same inputs
    assert summary["final_tilt_deg"] < 2.0


def test_trim_on_the_obstacle_course_stays_within_5_mm_of_the_simulation():
    # README: "within 5 mm over trim's obstacle course: float32 on the wire" (4.9 mm measured)
    sc = scenario.load("obstacle-course")
    sc.controller = "trim"
    summary, trace = hil.run_hil(sc, mpy=True)
    assert summary["success"], summary["failures"]
    assert hil.max_deviation_m(trace, runner.run(sc).trace) < 5e-3


def test_cli_hil_runs_trim_on_the_robots_as_deployed(tmp_path, capsys):
    # the robots run trim from .mpy bytecode (`pack deploy --mpy`), the simulator the same code
    out = tmp_path / "hil.json"
    rc = main(["hil", "--scenario", "balance", "--controller", "trim", "--mpy", "--compare",
               "--json", str(out)])
    assert rc == 0
    rep = json.loads(out.read_text())
    assert rep["success"] and rep["first_below_s"] < 1.0
    assert rep["max_deviation_from_sim_m"] < AGREES_M["balance"]  # 7.4e-9 m measured
    assert all(r["rejected"] == 0 and r["missed"] == 0 for r in rep["per_robot"])
    assert "robot 5: sent 750, answered 750" in capsys.readouterr().out
    rc = main(["hil", "--controller", "oracle", "--json", str(out)])
    assert rc != 0
    assert "--controller: 'oracle' is not one a robot can run (known: %s)" % robot_names() \
        in capsys.readouterr().err


def test_cli_hil_writes_report(tmp_path, capsys):
    out = tmp_path / "hil.json"
    rc = main(["hil", "--scenario", "balance", "--duration-s", "3", "--compare", "--json", str(out)])
    assert rc == 0
    rep = json.loads(out.read_text())
    for k in ("success", "robots", "interpreter", "mode", "first_below_s", "settle_s", "final_tilt_deg", "goal_error_m", "per_robot"):
        assert k in rep
    assert rep["max_deviation_from_sim_m"] < AGREES_M["balance"]
    out = capsys.readouterr().out
    assert "robot 5: sent 150, answered 150" in out
    assert "largest deviation from the pure simulation: %.2e m" % rep["max_deviation_from_sim_m"] in out


@pytest.mark.parametrize("mode", ["onboard", "offboard"])
def test_world_through_fake_motive_and_relay_agrees_with_direct(mode):
    # sim -> fake Motive over real NatNet -> NatNet client -> relay -> UDP -> six robots
    sc = scenario.load("obstacle-course")
    sc.duration_s = 6.0
    sc.polygons = []  # mocap streams rigid bodies: the disc obstacles
    direct, tr_direct = hil.run_hil(sc, mode=mode)
    motive, tr_motive = hil.run_hil(sc, mode=mode, world="motive")
    assert motive["world"] == "motive"
    assert motive["failures"] == direct["failures"] == ["goal_not_reached"]  # 6 s: still on its way
    assert motive["first_below_s"] == direct["first_below_s"] < 2.0
    assert motive["settle_s"] == motive["stays_below_s"] == direct["settle_s"]
    assert hil.max_deviation_m(tr_direct, tr_motive) < 1e-4  # float32 poses on the wire, no more
    for r in motive["per_robot"]:
        assert r["sent"] == r["answered"] == 300 and r["rejected"] == 0 and r["missed"] == 0, r


def test_world_motive_refuses_polygons():
    with pytest.raises(hil.HilError, match="polygon obstacles"):
        hil.run_hil(scenario.load("narrow-passage"), world="motive", horizon_s=0.1)


def test_onboard_robots_take_the_controllers_own_parameters_from_their_config():
    # set_gains carries Eq. 6's six gains; trim_* reach the robots through config.json's params
    sc = scenario.load("balance")
    sc.controller = "trim"
    sc.gains["trim_tau"] = 0.2
    sc.gains["trim_speed"] = 0.05
    s, trace = hil.run_hil(sc, horizon_s=3.0, mpy=True)
    assert s["success"] or s["failures"] == ["goal_not_reached"], s["failures"]
    ref = runner.run(sc, horizon_s=3.0)
    assert hil.max_deviation_m(trace, ref.trace) < AGREES_M["balance"]  # they ran with these values
    default = scenario.load("balance")
    default.controller = "trim"
    assert hil.max_deviation_m(trace, runner.run(default, horizon_s=3.0).trace) > 1e-3


def test_onboard_refuses_a_parameter_the_robots_controller_does_not_take():
    sc = scenario.load("balance")  # the toggle
    sc.gains["trim_tau"] = 0.2
    with pytest.raises(hil.HilError, match=r"balance: controller: unknown controller parameter "
                                           r"'trim_tau' .*a robot running toggle"):
        hil.run_hil(sc, horizon_s=0.1)


def test_a_robot_that_dies_at_start_is_named_with_its_error():
    # trim compiled from source does not fit a 60 KB heap: the robot's MemoryError, in one line
    sc = scenario.load("balance")
    sc.controller = "trim"
    with pytest.raises(hil.HilError) as e:
        hil.run_hil(sc, heap="60K", horizon_s=0.2)
    first = str(e.value).splitlines()[0]
    assert re.match(r"robot 0: its process ended \(exit 1\): (\S+ line \d+: )?MemoryError: ", first), first
    assert "--mpy" in first


def test_out_of_heap_with_mpy_names_the_heap_not_mpy():
    # as bytecode the firmware needs less, but not this little: the hint says so, not "--mpy"
    sc = scenario.load("balance")
    sc.controller = "trim"
    with pytest.raises(hil.HilError) as e:
        hil.run_hil(sc, heap="30K", horizon_s=0.2, mpy=True)
    first = str(e.value).splitlines()[0]
    assert first.startswith("robot 0: ") and "MemoryError" in first, first
    assert "a 30K heap is too small for this controller" in first and "--mpy" not in first, first
