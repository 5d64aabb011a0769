"""Host-in-the-loop: six unchanged firmware instances on the real MicroPython unix port, the
simulator as their world, in lockstep over UDP on loopback."""
import json

import pytest

from host.cli import main
from sim_harness import hil, runner, scenario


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
    assert hil.max_deviation_m(trace, ref.trace) < 1e-3  # same controller, same inputs
    assert summary["final_tilt_deg"] < 2.0


def test_cli_hil_writes_report(tmp_path, capsys):
    out = tmp_path / "hil.json"
    rc = main(["hil", "--scenario", "balance", "--duration-s", "3", "--compare", "--json", str(out)])
    assert rc == 0
    rep = json.loads(out.read_text())
    for k in ("success", "robots", "interpreter", "mode", "settle_s", "final_tilt_deg", "goal_error_m", "per_robot"):
        assert k in rep
    assert rep["max_deviation_from_sim_m"] < 1e-3
    assert "robot 5: sent 150, answered 150" in capsys.readouterr().out
