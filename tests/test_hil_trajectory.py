"""A desired pose trajectory on the wire and on the robots (issue 16, part 3): six unchanged
firmware instances on the real MicroPython unix port are sent the built-in `tip` scenario's
trajectory (set_trajectory, docs/WIRE.md) and follow it on board, in lockstep, within 1 mm of
the pure simulation (5.4e-9 m measured onboard, 6.0e-9 m offboard: docs/RESULTS.md)."""
import copy

import pytest

from host.standin import hil
from sim_harness import runner, scenario

pytestmark = pytest.mark.usefixtures("micropython")  # missing: fails (tests/needs.py)
WITHIN_M = 1e-3  # issue 16: "within 1 mm of the pure simulation"


@pytest.mark.parametrize("mode,mpy", [("onboard", True), ("offboard", True), ("offboard", False)])
def test_six_robots_follow_the_tip_trajectory_in_lockstep_within_1_mm_of_the_simulation(mode, mpy):
    sc = scenario.load("tip")
    summary, trace = hil.run_hil(sc, mode=mode, mpy=mpy)
    assert summary["success"], summary["failures"]
    ref = runner.run(sc)
    assert hil.max_deviation_m(trace, ref.trace) < WITHIN_M
    # the load really tipped: 8 degrees held from 4 s to 9 s, level again at the end
    held = [a for t, a in zip(trace.t, trace.tilt) if 5.0 <= t <= 9.0]
    assert min(held) > 7.0 and max(held) < 9.0, (min(held), max(held))
    assert summary["final_tilt_deg"] < 1.0
    # and the tracking figures are the simulation's
    want = ref.metrics.summary()
    for k in ("trajectory_rms_orientation_error_deg", "trajectory_max_orientation_error_deg",
              "trajectory_rms_height_error_m"):
        assert summary[k] == pytest.approx(want[k], abs=1e-6), k
    assert summary["trajectory_rms_orientation_error_deg"] < 1.0
    for r in summary["per_robot"]:
        assert r["rejected"] == 0 and r["state"] == "running"


def test_from_source_the_robots_run_out_of_heap_loading_the_trajectory_and_say_deploy_with_mpy():
    # compiled on the board, shared_algo/trajectory.py does not fit beside the firmware in the
    # robot's 110 KB (docs/HEAP.md): the robot keeps running without it and answers error
    sc = scenario.load("tip")
    with pytest.raises(hil.HilError, match=r"robot 0: set_trajectory was answered 'error': pack-0: "
                                           r"set_trajectory: out of heap \(deploy with --mpy\)"):
        hil.run_hil(sc, mode="onboard", mpy=False, horizon_s=0.1)


@pytest.mark.parametrize("mode", ["onboard", "offboard"])
def test_through_fake_motive_the_relay_starts_the_trajectory_and_the_robots_follow_it(mode):
    # world motive: NatNet -> the relay, which starts the trajectory at the first frame after
    # which it sees every robot running (relay.start_trajectory: frame 1) and sends it to the
    # robots (onboard; offboard its controllers follow it): the run is the simulation of the same
    # trajectory one tick later (2.7e-8 m measured), 1.7 mm from the one started at 0
    sc = scenario.load("tip")
    later = copy.deepcopy(sc)
    later.trajectory = [dict(w, t_s=w["t_s"] + 1.0 / sc.rate_hz) for w in sc.trajectory]
    summary, trace = hil.run_hil(sc, mode=mode, mpy=True, world="motive")
    assert summary["success"], summary["failures"]
    assert hil.max_deviation_m(trace, runner.run(later).trace) < 1e-6
    held = [a for t, a in zip(trace.t, trace.tilt) if 5.0 <= t <= 9.0]
    assert min(held) > 7.0, min(held)  # the robots really tipped it
