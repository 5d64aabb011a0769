"""The scenario file the README shows is a scenario a new user can copy and run: it loads and
the pack reaches its goal, with the paper's controller and with trim."""
import pathlib
import re

import pytest

from sim_harness import runner, scenario

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def readme_scenario():
    text = README.read_text()
    part = text[text.index("## Scenario files"):]
    m = re.search(r"```toml\n(.*?)```", part, re.S)
    assert m, "README: no TOML block under 'Scenario files'"
    return m.group(1)


@pytest.mark.parametrize("controller", ["toggle", "trim"])
def test_the_readme_scenario_runs_as_written(tmp_path, controller):
    p = tmp_path / "my.toml"
    p.write_text(readme_scenario())
    sc = scenario.load(str(p))
    assert sc.name == "my-course" and sc.goal == (3.0, 0.0) and len(sc.discs) == 1 and len(sc.polygons) == 1
    s = runner.run(sc, controller=controller, record=False).metrics.summary()
    assert s["success"], s["failures"]
    assert s["goal_error_m"] <= sc.goal_tol_m
