"""Failures explained (issue 18, part 4): every failure kind the code can report has a one-line
meaning and a hint (sim_harness/failures.py), docs/FAILURES.md is that table, a failed `pack
sim` prints the explanation of each of its kinds, and a planned route names the obstacles it
goes round."""
import ast
import pathlib
import re

from host.cli import main
from sim_harness import failures, route
from sim_harness.metrics import TILT_BOUND_DEG
from sim_harness.studies import courses

ROOT = pathlib.Path(__file__).resolve().parents[1]
# where failure kinds are made: metrics.failures(), the statics' tipped/slid, courses.judge(),
# and every metrics.end_early("kind", ...) of the runner and host-in-the-loop
SOURCES = ["sim_harness/metrics.py", "sim_harness/worlds/statics.py", "sim_harness/studies/courses.py",
           "sim_harness/runner.py", "host/standin/hil.py"]


def kinds_in_code():
    """Every string literal given to out.append(...) in a failures()/judge() function, and the
    first argument of every end_early(...) call, in SOURCES."""
    found = set()
    for f in SOURCES:
        tree = ast.parse((ROOT / f).read_text())
        for fn in ast.walk(tree):
            if isinstance(fn, ast.FunctionDef) and fn.name in ("failures", "judge"):
                for call in ast.walk(fn):
                    if isinstance(call, ast.Call) and getattr(call.func, "attr", None) == "append":
                        for c in ast.walk(call):
                            if isinstance(c, ast.Constant) and isinstance(c.value, str):
                                found.add(c.value % TILT_BOUND_DEG if "%" in c.value else c.value)
            if isinstance(fn, ast.Call) and getattr(fn.func, "attr", None) == "end_early":
                arg = fn.args[0]
                assert isinstance(arg, ast.Constant), "%s: end_early with a kind that is not a literal" % f
                found.add(arg.value)
    return found


def test_every_kind_the_code_reports_is_explained():
    kinds = kinds_in_code()
    assert {"stalled", "load_could_not_follow", "never_below_2deg", "tipped", "slid", "timeout",
            "controller_not_finite"} <= kinds  # the reader finds them (else the check is empty)
    missing = sorted(kinds - set(failures.EXPLAIN))
    assert not missing, "failure kinds without an explanation in sim_harness/failures.py: %s" % missing
    for k, (what, hint) in failures.EXPLAIN.items():
        assert len(what) > 20 and len(hint) > 20, k
        assert "\n" not in what + hint, k


def test_the_docs_table_is_the_module():
    assert (ROOT / "docs" / "FAILURES.md").read_text() == failures.markdown(), \
        "docs/FAILURES.md is stale: python -m sim_harness.failures > docs/FAILURES.md"


def test_the_stall_explanation_says_the_detector_numbers():
    line = failures.explain("stalled")
    assert line.startswith("stalled: ") and "less than 5 cm in 10 s" in line and "try: " in line
    assert failures.explain_all(["stalled", "collision", "stalled"]) == [
        failures.explain("stalled"), failures.explain("collision")]
    assert "no explanation recorded" in failures.explain("made_up_kind")


def course_file(tmp_path, route_kind):
    """Course 2 of seed 1: the goal behind a 0.54 m wall the pack cannot straddle."""
    c = courses.make_course(2, seed=1)
    assert c.family == "behind" and not c.params["fits_under"]
    c.scenario.route = route_kind
    p = tmp_path / ("behind-%s.toml" % route_kind)
    p.write_text(courses.to_toml(c))
    return p, c


def test_a_stalled_sim_says_why_and_what_to_try(tmp_path, capsys):
    p, _ = course_file(tmp_path, "straight")
    rc = main(["sim", "--scenario", str(p), "--controller", "trim",
               "--out", str(tmp_path / "out")])
    out = capsys.readouterr().out
    assert rc == 2, out
    head = out.splitlines()[0]
    assert "FAILED: " in head and "stalled" in head, out
    why = [line.strip() for line in out.splitlines() if line.strip().startswith("why: ")]
    kinds = head.split("FAILED: ")[1].split(", ")
    assert [w.split(":")[1].strip() for w in why][:len(kinds)] == kinds, out  # one line per kind, in order
    assert any("improved by less than 5 cm in 10 s" in w and "route = \"planned\"" in w for w in why), why


def test_the_planned_route_names_the_obstacle_it_goes_round(tmp_path, capsys):
    p, c = course_file(tmp_path, "planned")
    rc = main(["sim", "--scenario", str(p), "--controller", "trim", "--duration-s", "1",
               "--out", str(tmp_path / "out")])
    out = capsys.readouterr().out
    assert rc in (0, 2), out
    line = [x for x in out.splitlines() if "route: planned" in x]
    assert len(line) == 1, out
    polys = c.scenario.polygons
    named = re.findall(r"polygon (\d+) round \((-?[\d.]+), (-?[\d.]+)\), (\d+) corners", line[0])
    assert named, line[0]
    for k, x, y, n in named:
        p = polys[int(k)]
        assert int(n) == len(p)
        assert abs(float(x) - sum(q[0] for q in p) / len(p)) < 0.006
        assert abs(float(y) - sum(q[1] for q in p) / len(p)) < 0.006


def test_a_closed_way_names_the_obstacles():
    # a ring of four walls, each too wide to straddle, round the goal: no way in
    from shared_algo.params import geometry
    geo = geometry("paper-sim")
    walls = [[(1.4, -1.6), (2.0, -1.6), (2.0, 1.6), (1.4, 1.6)],
             [(4.0, -1.6), (4.6, -1.6), (4.6, 1.6), (4.0, 1.6)],
             [(1.4, 1.0), (4.6, 1.0), (4.6, 1.6), (1.4, 1.6)],
             [(1.4, -1.6), (4.6, -1.6), (4.6, -1.0), (1.4, -1.0)]]
    try:
        route.Route((0.0, 0.0), (3.0, 0.0), [], walls, geo)
    except route.RouteError as e:
        text = str(e)
    else:
        raise AssertionError("a goal walled in on four sides was reached")
    assert "\n" not in text and text.startswith("route: no way from (0.00, 0.00) to the goal (3.00, 0.00)")
    assert "polygon 0 round (1.70, 0.00), 4 corners" in text, text
