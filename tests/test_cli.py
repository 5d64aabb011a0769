"""The `pack` command as a user runs it."""
import json
import subprocess
import sys

from host.cli import main


def test_help_on_every_command():
    for cmd in ("sim", "scenarios", "montecarlo", "compare", "courses", "figures", "bench"):
        r = subprocess.run([sys.executable, "-m", "host.cli", cmd, "--help"], capture_output=True, text=True)
        assert r.returncode == 0 and "usage: pack " + cmd in r.stdout


def test_sim_writes_figure_trajectory_summary(tmp_path, capsys):
    rc = main(["sim", "--scenario", "balance", "--out", str(tmp_path)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "SUCCESS" in out
    s = json.loads((tmp_path / "balance.json").read_text())
    assert s["success"] and s["first_below_2deg_s"] < 15
    assert 1.0 <= s["jacobian_condition"]["J1"]["start"] < 100.0  # a well-conditioned start
    assert "cond(J1)" in out
    assert (tmp_path / "balance.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "balance.csv").read_text().startswith("t_s,tilt_deg,agent0_x_m")


def test_bad_scenario_is_one_line_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[sim]\nrate_hz = -3\n")
    rc = main(["sim", "--scenario", str(bad), "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert rc == 1
    assert err.startswith("pack: sim: ") and "sim.rate_hz" in err and "\n" not in err


def test_unknown_preset_is_one_line_error(capsys):
    assert main(["montecarlo", "--preset", "moon", "--trials", "1"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("pack: montecarlo: --preset: unknown preset 'moon'")


def test_the_pack_command_starts_without_what_only_some_commands_need():
    """`import host.cli` (every pack command, pack estop too, pays for it) loads neither the sim
    mocap source (pack relay imports it for source = "sim") nor matplotlib (the route planner
    does); docs/TIMING.md has the times."""
    import os
    import pathlib
    root = pathlib.Path(__file__).resolve().parents[1]
    code = ("import sys, host.cli; print(' '.join(m for m in ('host.standin.sim_source', 'matplotlib', "
            "'host.natnet') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=60,
                       env=dict(os.environ, PYTHONPATH=str(root)))
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "", "imported by import host.cli: %s" % r.stdout
