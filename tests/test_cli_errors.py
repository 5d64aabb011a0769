"""`pack` errors as a user meets them: one line `pack: <command>: <reason>` naming the flag or the
path, exit status 1 (2 is only a failed run), never a traceback."""
import json
import subprocess
import sys
import time

import pytest

from host.cli import main
from registry_names import UNKNOWN, robot_names, sim_names

FAST = ["--workers", "1", "--quiet"]


def one_line_error(capsys, argv, command, *needles):
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 1, err
    assert err.startswith("pack: %s: " % command) and err.count("\n") == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in err, err
    return err


@pytest.mark.parametrize("argv, needle", [
    (["sim", "--route", "plan"], "argument --route: invalid choice: 'plan'"),
    (["sim", "--controller", UNKNOWN],
     "argument --controller: unknown controller %r (known: %s)" % (UNKNOWN, sim_names())),
    (["sim", "--duration-s", "1e9"], "--duration-s"),
    (["sim", "--duration-s", "0"], "--duration-s"),
    (["sim", "--duration-s", "-5"], "--duration-s"),
    (["sim", "--duration-s", "nan"], "--duration-s"),
    (["sim", "--seed", "-3"], "--seed"),
    (["montecarlo", "--rate-hz", "0"], "--rate-hz"),
    (["montecarlo", "--rate-hz", "nan"], "--rate-hz"),
    (["montecarlo", "--rate-hz", "-5"], "--rate-hz"),
    (["montecarlo", "--tilt-deg", "80"], "--tilt-deg"),
    (["montecarlo", "--tilt-deg", "-10"], "--tilt-deg"),
    (["montecarlo", "--horizon-s", "0"], "--horizon-s"),
    (["montecarlo", "--horizon-s", "-2"], "--horizon-s"),
    (["montecarlo", "--seed", "-3"], "--seed"),
    (["montecarlo", "--controller", UNKNOWN],
     "argument --controller: unknown controller %r (known: %s)" % (UNKNOWN, sim_names())),
    (["bench", "--trials", "0"], "--trials"),
    (["bench", "--trials", "-5"], "--trials"),
    (["bench", "--workers", "-1"], "--workers"),
    (["compare", "--horizon-s", "nan"], "--horizon-s"),
    (["compare", "--tilt-deg", "80"], "--tilt-deg"),
    (["compare", "--seed", "-3"], "--seed"),
    (["compare", "--controllers", ","], "--controllers: empty list"),
    (["courses", "--controllers", ","], "--controllers: empty list"),
    (["compare", "--controllers", "oracle,trim,oracle"], "--controllers: 'oracle' is given twice"),
    (["courses", "--seed", "-3"], "--seed"),
    # the host-only oracles level the load where it stands: no goal, no obstacles
    (["courses", "--controllers", "trim,oracle"],
     "--controllers: 'oracle' only levels the load where it stands (no goal or obstacle terms): "
     "not for courses (courses run: %s)" % robot_names()),
    (["sim", "--controller", "oracle-together", "--duration-s", "1"],
     "obstacle-course: 'oracle-together' only levels the load where it stands"),
])
def test_bad_flag_is_one_line_naming_it(capsys, argv, needle):
    one_line_error(capsys, argv, argv[0], needle)


def test_unknown_command_is_one_line(capsys):
    rc = main(["simulate"])
    err = capsys.readouterr().err
    assert rc == 1 and err.startswith("pack: ") and "'simulate'" in err and err.count("\n") == 1


def test_help_still_exits_0_and_shows_defaults(capsys):
    for argv, default in ((["figures", "--help"], "(default: 200)"), (["montecarlo", "--help"], "(default: 1000)"),
                          (["bench", "--help"], "(default: 1000)")):
        assert main(argv) == 0
        assert default in " ".join(capsys.readouterr().out.split())  # unwrapped


def test_unwritable_outputs_fail_before_the_run(tmp_path, capsys):
    a_file = tmp_path / "afile"
    a_file.write_text("")
    a_dir = tmp_path / "adir"
    a_dir.mkdir()
    many = ["--trials", "100000"]  # would take minutes if the check came after the run
    t0 = time.perf_counter()
    for argv, command, path in (
            (["sim", "--out", str(a_file)], "sim", str(a_file)),
            (["sim", "--out", str(a_file / "sub")], "sim", str(a_file)),
            (["sim", "--out", str(tmp_path), "--json", str(a_dir)], "sim", str(a_dir)),
            (["montecarlo", "--json", str(a_dir)] + many + FAST, "montecarlo", str(a_dir)),
            (["montecarlo", "--json", str(tmp_path / "m.json"), "--trials-json", str(a_dir)] + many + FAST,
             "montecarlo", str(a_dir)),
            (["compare", "--json", str(a_dir)] + many + FAST, "compare", str(a_dir)),
            (["compare", "--trials-json", str(a_dir), "--json", str(tmp_path / "c.json")] + many + FAST,
             "compare", str(a_dir)),
            (["courses", "--json", str(a_dir), "--courses", "1000"] + FAST, "courses", str(a_dir)),
            (["courses", "--export", str(a_file), "--json", str(tmp_path / "c.json"), "--courses", "1000"] + FAST,
             "courses", str(a_file))):
        one_line_error(capsys, argv, command, path)
    assert time.perf_counter() - t0 < 30
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir", "afile"]  # no empty files left


def test_montecarlo_impossible_start_is_one_line(tmp_path, capsys):
    one_line_error(capsys, ["montecarlo", "--tilt-deg", "45", "--trials", "1", "--json", str(tmp_path / "m.json")]
                   + FAST, "montecarlo", "start:")


def test_sim_json_is_written_besides_the_summary(tmp_path, capsys):
    extra = tmp_path / "more" / "s.json"
    rc = main(["sim", "--scenario", "balance", "--duration-s", "1", "--out", str(tmp_path), "--json", str(extra)])
    out = capsys.readouterr().out
    assert rc == 0, out  # balance is below 2 degrees after 0.68 s: a success within the second
    summary = json.loads((tmp_path / "balance.json").read_text())
    assert summary == json.loads(extra.read_text()) and summary["success"] is True
    assert str(tmp_path / "balance.json") in out and str(extra) in out


def test_sim_error_names_the_scenario_file(tmp_path, capsys):
    sc = tmp_path / "gip_planned.toml"
    sc.write_text('name = "goal-in-poly"\n[goal]\nxy = [2.0, 0.0]\nroute = "planned"\n'
                  "[[obstacles]]\npolygon = [[1.5,-0.5],[2.5,-0.5],[2.5,0.5],[1.5,0.5]]\n")
    err = one_line_error(capsys, ["sim", "--scenario", str(sc), "--out", str(tmp_path)], "sim")
    assert err.startswith("pack: sim: %s: " % sc)


def test_montecarlo_wrote_line_lists_trials_json(tmp_path, capsys):
    tj = tmp_path / "t.json"
    assert main(["montecarlo", "--trials", "1", "--horizon-s", "1", "--json", str(tmp_path / "m.json"),
                 "--trials-json", str(tj)] + FAST) == 0
    assert str(tj) in capsys.readouterr().out.splitlines()[-1] and tj.exists()


def test_closed_pipe_is_quiet():
    p = subprocess.Popen([sys.executable, "-m", "host.cli", "scenarios"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    p.stdout.close()  # as `pack scenarios | head -0` does
    err = p.stderr.read().decode()
    assert p.wait() == 141 and err == ""


def test_python_m_errors_are_one_line_too(tmp_path):
    # `python -m host.cli`: errors raised in other modules (sim_harness.figures.paper) are caught as well
    a_file = tmp_path / "afile"
    a_file.write_text("")
    r = subprocess.run([sys.executable, "-m", "host.cli", "figures", "--out", str(a_file), "--only", "fig3",
                        "--quiet"], capture_output=True, text=True)
    assert r.returncode == 1 and r.stderr.startswith("pack: figures: %s" % a_file)
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
