"""A broken controller ("mine") through every tool: the simulator ends the run with a failure
naming it, the firmware stops its motors or goes to the fault state and stays reachable, and
`pack hil` says why in its first line. The robot side runs a scratch board folder (or a scratch
copy of the repository) whose registry has `mine`; the repository's own registry is untouched."""
import json
import math
import pathlib
import re
import shutil
import subprocess
import sys

import pytest

from registry_names import register as register_in
from shared_algo import controller as registry
from shared_algo import wire
from shared_algo.controller import CONTROLLER_IDS, ToggleController
from sim_harness.studies import compare
from host.standin import hil
from sim_harness import record, runner, scenario

ROOT = pathlib.Path(__file__).resolve().parents[1]
from host.fleet import soak  # noqa: E402
needs_mp = pytest.mark.usefixtures("micropython")  # missing: fails (tests/needs.py)

GEOM = {"wheel_radius_m": 0.03, "base_radius_m": 0.1, "max_wheel_speed_rad_s": 10.0,
        "wheel_offset_rad": 0.3}
LOCKSTEP = dict(GEOM, id=3, clock="lockstep", preset="lab", controller="mine")

# the module of `mine`: the toggle, plus whatever breaks it ({extra_import}, {bad_step})
MINE = '''import math
{extra_import}
from shared_algo.controller import ToggleController


class MineController(ToggleController):
    name = "mine"

    def step(self, m):
        v = ToggleController.step(self, m)
        if m.t > 0.2:
            return {bad_step}
        return v
'''
VARIANTS = {  # name -> (extra import, what step returns after 0.2 s)
    "nan": ("", "float('nan'), v[1]"),
    "inf": ("", "v[0], float('inf')"),
    "raises": ("", "1 / 0"),  # a bug in step
    "syntax": ("", "v\n        match m.t:  # CPython's, not MicroPython's\n"
                   "            case 1:\n                pass"),
    "cpython": ("from dataclasses import dataclass", "v"),  # CPython-only module
    "attribute": ("X = math.no_such_function", "v"),  # AttributeError at import
}


def mine_source(variant):
    extra, bad = VARIANTS[variant]
    return MINE.format(extra_import=extra, bad_step=bad)


def register(folder):
    """Add `mine` to the registry of the shared_algo in `folder` (a board or a repo copy), with
    the next wire id (MINE_ID)."""
    register_in(folder, "mine", "shared_algo.mine:MineController")


MINE_ID = len(CONTROLLER_IDS)  # after the repository's own


def board(tmp_path, variant):
    """A board folder running the firmware from source, with `mine` of the given variant."""
    d = tmp_path / ("board-" + variant)
    (d / "shared_algo").mkdir(parents=True)
    for n in ("main.py", "app.py", "fwconfig.py", "hal_unix.py"):
        shutil.copyfile(ROOT / "firmware" / n, d / n)
    for p in (ROOT / "shared_algo").glob("*.py"):
        shutil.copyfile(p, d / "shared_algo" / p.name)
    register(d)
    (d / "shared_algo" / "mine.py").write_text(mine_source(variant))
    return d / "main.py"


# -- the simulator ------------------------------------------------------------------------------
class NanAfter(ToggleController):
    name = "mine"
    bad = (float("nan"), 0.0)

    def step(self, m):
        v = ToggleController.step(self, m)
        return self.bad if m.t > 0.2 else v


@pytest.fixture
def mine(monkeypatch):
    monkeypatch.setitem(registry.CONTROLLERS, "mine", NanAfter)
    return NanAfter


def test_sim_ends_a_run_whose_controller_returns_nan_with_a_failure_naming_it(mine):
    sc = scenario.load("balance")
    r = runner.run(sc, controller="mine", horizon_s=2.0)
    s = r.metrics.summary()
    assert s["failures"] == ["controller_not_finite"], s["failures"]
    assert not s["success"]
    (note,) = s["failure_notes"]
    assert re.fullmatch(r"mine, agent 0, t 0\.2\d s: returned \(nan, 0\.0\)", note), note
    assert r.metrics.t_end < 0.3  # ended there, the pack where the last valid commands left it
    assert all(math.isfinite(v) for v in r.trace.agents[-1])
    assert math.isfinite(s["final_tilt_deg"]) and math.isfinite(s["goal_error_m"])
    text = record.summary_text(r)
    assert "FAILED: controller_not_finite" in text.splitlines()[0], text
    json.dumps(s, allow_nan=False)  # pack sim's JSON stays valid


def test_sim_flags_inf_from_any_agent(mine, monkeypatch):
    monkeypatch.setattr(NanAfter, "bad", (0.0, -math.inf))
    r = runner.run(scenario.load("balance"), controller="mine", horizon_s=1.0)
    assert r.metrics.failures() == ["controller_not_finite"]
    assert "returned (0.0, -inf)" in r.metrics.summary()["failure_notes"][0]


def test_a_good_controller_has_no_failure_notes():
    s = runner.run(scenario.load("balance"), horizon_s=1.0).metrics.summary()
    assert s["failure_notes"] == [] and "controller_not_finite" not in s["failures"]


def test_compare_counts_the_failure_and_goes_on(mine):
    sc = scenario.load("balance")
    sc.duration_s = 1.0
    results = [compare.trial(("c", "mine", sc, 1, k, 0.0, 0.0))[3] for k in range(2)]
    fig = compare.cell_figures(results)
    assert fig["success_rate"] == 0.0
    assert fig["failures"] == {"controller_not_finite": 2}
    json.dumps(fig, allow_nan=False)


# -- the firmware on the unix port ----------------------------------------------------------------
def firmware(monkeypatch, tmp_path, variant, **kw):
    monkeypatch.setattr(soak, "MAIN", board(tmp_path, variant))
    return soak.FirmwareProcess(LOCKSTEP, **kw)


@needs_mp
@pytest.mark.parametrize("variant, said", [
    ("nan", "pack-3: controller mine returned a non-finite velocity: motors stopped"),
    ("raises", "pack-3: controller mine raised ZeroDivisionError("),
])
def test_a_robot_whose_controller_returns_nan_or_raises_stops_says_so_once_and_keeps_running(
        monkeypatch, tmp_path, variant, said):
    with firmware(monkeypatch, tmp_path, variant) as fw:
        assert fw.command(wire.ARM) == "ok" and fw.command(wire.START) == "ok"
        assert any(fw.measurement(soak.example_measurement(t=0.1))["wheels"])
        for t in (0.3, 0.32, 0.34):
            tel = fw.measurement(soak.example_measurement(t=t))
            assert tel is not None, fw.console()  # answered: no crash, no NaN on the wire
            assert not any(tel["wheels"]) and tel["state"] == wire.STATE_NAMES.index("running")
            assert fw.console().count(said) == 1, (t, fw.console())  # said at the first
        out = fw.console()
        assert out.count(said) == 1, out
        assert variant == "nan" or "): motors stopped" in out
        assert "Traceback" not in out
        assert any(fw.measurement(soak.example_measurement(t=0.12))["wheels"])  # tries again
        assert fw.command(wire.PING) == "ok" and fw.proc.poll() is None


@needs_mp
@pytest.mark.parametrize("variant, why", [
    ("syntax", "mine.py line 13: SyntaxError: invalid syntax"),
    ("cpython", "mine.py line 2: ImportError: no module named 'dataclasses'"),
    ("attribute", "mine.py line 2: AttributeError: "),
])
def test_a_robot_whose_controller_does_not_import_is_a_config_fault_and_stays_reachable(
        monkeypatch, tmp_path, variant, why):
    with firmware(monkeypatch, tmp_path, variant) as fw:
        out = fw.wait_console("refusing to move", 5.0)
        line = [ln for ln in out.splitlines() if ": controller: mine: " in ln]
        assert len(line) == 1 and line[0].startswith(fw.config_path + ": controller: mine: " + why), out
        assert "Traceback" not in out and "crashed" not in out
        assert fw.command(wire.PING) == "ok"
        assert fw.command(wire.ARM) == "refused"
        assert fw.command(wire.START) == "refused"
        tel = fw.measurement(soak.example_measurement())
        assert tel["state"] == wire.STATE_NAMES.index("fault") and not any(tel["wheels"])
        assert why in fw.console().splitlines()[-1]  # the refusal says why


@needs_mp
def test_set_controller_to_a_module_that_does_not_compile_is_an_error_not_a_crash(monkeypatch, tmp_path):
    cfg = dict(LOCKSTEP, controller="toggle")
    monkeypatch.setattr(soak, "MAIN", board(tmp_path, "syntax"))
    with soak.FirmwareProcess(cfg) as fw:
        assert fw.command(wire.SET_CONTROLLER, MINE_ID) == "error"  # mine (this board's id table)
        assert "set_controller mine: SyntaxError" in fw.console()
        assert fw.command(wire.ARM) == "ok" and fw.command(wire.START) == "ok"
        assert any(fw.measurement(soak.example_measurement())["wheels"])  # still the toggle


@needs_mp
def test_a_controller_that_does_not_fit_the_heap_at_boot_is_a_config_fault():
    # trim compiled from source does not fit next to the app at 90 KB (the toggle does, at 85 KB:
    # docs/HEAP.md)
    with soak.FirmwareProcess(dict(LOCKSTEP, controller="trim"), heap="90K") as fw:
        out = fw.wait_console("refusing to move", 5.0)
        assert re.search(r"config\.json: controller: trim: \S+ line \d+: MemoryError: ", out), out
        assert fw.command(wire.PING) == "ok" and fw.command(wire.ARM) == "refused"


# -- pack hil's messages ------------------------------------------------------------------------------
def test_cause_picks_the_useful_line():
    tb = ('pack: crashed, motors stopped\nTraceback (most recent call last):\n  File "main.py", line 60, in <module>\n'
          '  File "/x/shared_algo/mine.py", line 24, in step\nMemoryError: memory allocation failed\n')
    assert hil.cause(tb) == "mine.py line 24: MemoryError: memory allocation failed"
    assert hil.cause(tb, name=False) == "line 24: MemoryError: memory allocation failed"
    fault = ("config.json: controller: mine: mine.py line 24: SyntaxError: invalid syntax\n"
             "pack-0: fault: bad config, motors off, refusing to move (udp 127.0.0.1:1)\n"
             "pack-0: fault: refusing set_gains: controller: mine: mine.py line 24: SyntaxError: invalid syntax\n")
    assert hil.cause(fault) == "controller: mine: mine.py line 24: SyntaxError: invalid syntax"
    assert hil.cause("pack-0: idle; onboard toggle/lab\n") == "pack-0: idle; onboard toggle/lab"
    assert hil.cause("") == "no console output"


def test_the_heap_hint_names_mpy_only_without_it():
    assert "--mpy" in hil.heap_hint("MemoryError: x", "100K", False)
    h = hil.heap_hint("MemoryError: x", "60K", True)
    assert "--mpy" not in h and "60K heap is too small for this controller" in h
    assert hil.heap_hint("SyntaxError: x", "60K", True) == ""


def test_an_mpy_cross_error_is_one_line_with_its_line_number(monkeypatch):
    def broken(cfg, heap, key, mpy, nonce=None, started=None):
        raise RuntimeError('mpy-cross shared_algo/mine.py: Traceback (most recent call last):\n'
                           '  File "/src/shared_algo/mine.py", line 24\nSyntaxError: invalid syntax')
    monkeypatch.setattr(hil, "FirmwareProcess", broken)
    ses = hil.Session("lockstep", bytes(range(1, 33)), [{"loss": 0, "delay_ms": 0, "jitter_ms": 0}] * 6, False, 1, 2.0)
    with pytest.raises(hil.HilError) as e:
        ses.start({"id": 0}, "100K", True)
    assert str(e.value).splitlines()[0] == \
        "robot 0: mpy-cross shared_algo/mine.py: line 24: SyntaxError: invalid syntax"


@pytest.fixture(scope="module")
def repo_copy(tmp_path_factory):
    """A scratch copy of the repository whose registry has `mine`."""
    d = tmp_path_factory.mktemp("repo") / "main"
    shutil.copytree(ROOT, d, ignore=shutil.ignore_patterns(
        ".git", ".venv", "out", "build", "__pycache__", "*.egg-info", ".pytest_cache"))
    register(d)
    return d


def pack_hil(repo, variant, *args):
    (repo / "shared_algo" / "mine.py").write_text(mine_source(variant))
    return subprocess.run([sys.executable, "-m", "host.cli", "hil", "--scenario", "balance",
                           "--controller", "mine", "--duration-s", "1", "--json",
                           str(repo / ("hil-%s.json" % variant))] + list(args),
                          cwd=repo, capture_output=True, text=True, timeout=120)


@needs_mp
def test_pack_hil_names_the_robots_syntax_error_in_one_line(repo_copy):
    r = pack_hil(repo_copy, "syntax")
    assert r.returncode == 1
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert "robot 0: set_gains was answered 'refused': controller: mine: mine.py line 13: " \
           "SyntaxError: invalid syntax" in err, err
    r = pack_hil(repo_copy, "syntax", "--mpy")  # mpy-cross refuses it on the host
    assert r.returncode == 1
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert "robot 0: mpy-cross shared_algo/mine.py: line 13: SyntaxError: invalid syntax" in err, err


@needs_mp
def test_pack_hil_with_a_nan_controller_runs_to_the_end_and_fails_for_it(repo_copy):
    r = pack_hil(repo_copy, "nan")
    assert r.returncode == 2, r.stderr
    assert "FAILED: controller_not_finite" in r.stdout, r.stdout
    rep = json.loads((repo_copy / "hil-nan.json").read_text())
    assert rep["failures"] == ["controller_not_finite"]
    assert "robot 0: controller mine returned a non-finite velocity: motors stopped" in rep["failure_notes"][0]
    assert all(p["answered"] == p["sent"] == 50 for p in rep["per_robot"])


@needs_mp
def test_pack_deploy_names_the_file_and_line_of_a_controller_that_does_not_compile(repo_copy, tmp_path):
    # a robot configured for `mine`, whose module has a syntax error: the deploy's self-test
    # (on the board, as the app would make the controller) says where, in one line
    from host.fleet.unixboard import UnixBoard
    (repo_copy / "shared_algo" / "mine.py").write_text(mine_source("syntax"))
    pack_toml = tmp_path / "pack.toml"
    pack_toml.write_text('[pack]\nwifi_ssid = "lab"\nmotor_pins = [[25, 26], [27, 14], [32, 33]]\n'
                         '[[robot]]\nid = 0\ncontroller = "mine"\n')
    env = dict(__import__("os").environ, PACK_HOME=str(tmp_path / "home"), PACK_WIFI_PASSWORD="w1fi-secret-x")
    r = subprocess.run([sys.executable, "-m", "host.cli", "provision", "--pack", str(pack_toml)],
                       cwd=repo_copy, env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    (tmp_path / "board").mkdir()
    with UnixBoard(tmp_path / "board", heap="100K") as b:
        r = subprocess.run([sys.executable, "-m", "host.cli", "deploy", "--port", b.url, "--robot-id", "0",
                            "--resume"], cwd=repo_copy, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert 'self-test raised SyntaxError: invalid syntax (File "shared_algo/mine.py", line 13)' in err, err
