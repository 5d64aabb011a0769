"""`--param NAME=VALUE` on pack compare, montecarlo and courses: a controller's parameters
changed for a whole study, as a scenario's [controller] table changes them for one run."""
import json

import pytest

from host.cli import main
from sim_harness import scenario

FAST = ["--workers", "1", "--quiet"]


def test_compare_with_a_slower_trim_is_slower_and_says_so(tmp_path):
    runs = {}
    for tag, extra in (("default", []), ("slow", ["--param", "trim_speed=0.05"])):
        out = tmp_path / ("%s.json" % tag)
        assert main(["compare", "--controllers", "trim", "--trials", "6", "--noise-mm", "2", "--loss", "0.1",
                     "--placement", "nominal", "--json", str(out)] + FAST + extra) == 0
        runs[tag] = json.loads(out.read_text())
    assert runs["default"]["params"] == {} and runs["slow"]["params"] == {"trim_speed": 0.05}
    fast_t = runs["default"]["cells"][0]["below_2deg_s"]["median"]
    slow_t = runs["slow"]["cells"][0]["below_2deg_s"]["median"]
    assert slow_t > 1.5 * fast_t  # half the balancing speed: well over half again the time


def test_montecarlo_records_the_params(tmp_path):
    out = tmp_path / "m.json"
    assert main(["montecarlo", "--controller", "trim", "--trials", "4", "--param", "trim_tau=0.08",
                 "--param", "k3=0.06", "--json", str(out)] + FAST) == 0
    assert json.loads(out.read_text())["params"] == {"trim_tau": 0.08, "k3": 0.06}


def test_courses_export_the_params_so_pack_sim_reruns_the_same(tmp_path):
    out, exp = tmp_path / "c.json", tmp_path / "exp"
    assert main(["courses", "--controllers", "trim", "--courses", "1", "--param", "k3=0.08",
                 "--json", str(out), "--export", str(exp)] + FAST) == 0
    rep = json.loads(out.read_text())
    assert rep["params"] == {"k3": 0.08}
    sc = scenario.load(str(next(exp.glob("*.toml"))))
    assert sc.gains == {"k3": 0.08}
    assert sc.controller_params()["k3"] == 0.08


@pytest.mark.parametrize("value, needle", [
    ("kk=1", "argument --param: unknown controller parameter 'kk' (known: "),
    ("k1=-1", "argument --param: k1: must be >= 0, got -1"),
    ("trim_tau=0", "argument --param: trim_tau: must be > 0, got 0"),
    ("k1", "argument --param: expected NAME=VALUE, got 'k1'"),
    ("k1=fast", "argument --param: "),
])
def test_a_bad_param_is_one_line_naming_the_flag(capsys, value, needle):
    assert main(["compare", "--trials", "2", "--param", value]) == 1
    err = capsys.readouterr().err
    assert err.startswith("pack: compare: ") and err.count("\n") == 1 and needle in err, err
