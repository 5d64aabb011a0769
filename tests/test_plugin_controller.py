"""docs/CONTROLLERS.md's promise: once registered, a controller is covered without a test of its
own. A throwaway one, `throwaway_pd` (a PD balancer, the toggle's other terms), is registered as
the doc says, in a scratch copy of the repository; every tool and test run from that copy picks
it up from the registry alone: the `pack` commands' choices, parameters and runs (sim,
montecarlo, compare, courses, hil), host-in-the-loop on the unchanged firmware under the
MicroPython unix port (from source and as .mpy), the deploy's file list and the board's
self-test, `pack bench` on MicroPython, the robot code's type check, and the tests every
controller gets (tests/algo, under CPython here). A list of names typed into any of them fails
here. The source tree is never written to: an interrupted or parallel run leaves nothing in it."""
import json
import os
import pathlib
import re
import shutil
import subprocess
import sys

import pytest

from registry_names import UNKNOWN, WORD, register
from shared_algo.controller import CONTROLLER_IDS, CONTROLLERS
from sim_harness.oracle import HOST_CONTROLLERS
from sim_harness.runner import controller_names
from test_typecheck import checked_files, typecheck

ROOT = pathlib.Path(__file__).resolve().parents[1]
NAME = "throwaway_pd"  # registry name, module shared_algo/throwaway_pd.py, parameters throwaway_pd_*
TARGET = "shared_algo.throwaway_pd:ThrowawayPD"
MODULE = pathlib.Path("shared_algo", "throwaway_pd.py")
needs_mp = pytest.mark.usefixtures("micropython")  # missing: fails (tests/needs.py)

SOURCE = '''# `throwaway_pd`: proportional-derivative balancing, the toggle's other terms. Registered only
# in scratch copies of the repository, by tests/test_plugin_controller.py.
import math

from shared_algo.controller import ToggleController

DEFAULTS = {
    "throwaway_pd_kp": 2.0,      # inward speed per metre of height error [1/s]
    "throwaway_pd_kd": 0.05,     # ... and per metre per second of its change [1]
    "throwaway_pd_speed": 0.08,  # at most this fast [m/s]
}


class ThrowawayPD(ToggleController):
    name = "throwaway_pd"
    FOLLOWS_TRAJECTORY = False  # its own step() does not call self.track (docs/CONTROLLERS.md)
    DEFAULTS = DEFAULTS
    POSITIVE = ("throwaway_pd_kp",)
    AT_MOST = {"throwaway_pd_speed": 0.5}

    def set_params(self, p):
        ToggleController.set_params(self, p)
        self.kp = p.get("throwaway_pd_kp", DEFAULTS["throwaway_pd_kp"])
        self.kd = p.get("throwaway_pd_kd", DEFAULTS["throwaway_pd_kd"])
        self.speed = p.get("throwaway_pd_speed", DEFAULTS["throwaway_pd_speed"])

    def reset(self):
        ToggleController.reset(self)
        self.last_err = 0.0
        self.last_t = -1.0  # no step yet

    def step(self, m):
        err = self.node_z - m.node_z
        rate = 0.0
        if self.last_t >= 0.0 and m.t > self.last_t:
            rate = (err - self.last_err) / (m.t - self.last_t)
        self.last_err = err
        self.last_t = m.t
        want = 0
        if err > self.z_tol:
            want = 1
        elif err < -self.z_tol:
            want = -1
        self.delta = want
        bvx = bvy = 0.0
        bx = m.node_dx
        by = m.node_dy
        bd = math.sqrt(bx * bx + by * by)
        if want != 0 and bd > 1e-9:
            u = self.kp * err + self.kd * rate
            if u > self.speed:
                u = self.speed
            elif u < -self.speed:
                u = -self.speed
            bvx = u * bx / bd
            bvy = u * by / bd
        return self._field(m, want, bvx, bvy)
'''
VARIANTS = {  # what a broken one changes: (text in SOURCE, its replacement)
    "good": ("", ""),
    # MicroPython lacks math.hypot: the type check must flag it in this module
    "hypot": ("bd = math.sqrt(bx * bx + by * by)", "bd = math.hypot(bx, by)"),
    # over v_max: the tests every controller gets must fail it
    "fast": ("        return self._field(m, want, bvx, bvy)\n",
             "        vx, vy = self._field(m, want, bvx, bvy)\n        return 3.0 * vx, 3.0 * vy\n"),
}
IGNORE = shutil.ignore_patterns(".git", ".venv", "venv", "out", "build", "__pycache__", "*.egg-info",
                                ".pytest_cache", ".hypothesis", ".mypy_cache")

# what the copy's own registry and deploy list say, from inside it
PROBE = '''
import json, sys
import host.cli
from host.fleet import firmware
from shared_algo import controller
print(json.dumps({
    "imported_from": [controller.__file__, host.cli.__file__, firmware.__file__],
    "controllers": sorted(controller.CONTROLLERS),
    "ids": list(controller.CONTROLLER_IDS),
    "module": sys.modules[controller.controller_class(%r).__module__].__file__,
    "deploy": {p: [b for b, _ in firmware.board_files(p)] for p in ("esp32", "linux")},
}))
''' % NAME


def test_the_throwaway_name_is_free_and_no_registry_may_hold_the_unknown_one():
    # so the copies below add a controller, and UNKNOWN can never become a known one
    assert NAME not in CONTROLLERS and NAME not in HOST_CONTROLLERS and NAME not in CONTROLLER_IDS
    assert not (ROOT / MODULE).exists()
    for name in list(CONTROLLERS) + list(HOST_CONTROLLERS) + [NAME]:
        assert WORD.match(name), "%r: a controller name is one word of a-z, 0-9, '_', '-'" % name
    assert not WORD.match(UNKNOWN) and UNKNOWN not in controller_names()


def env_for(tmp):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PACK_HOME")}
    env["PACK_HOME"] = str(tmp / "pack-home")  # provision and deploy: nothing in the user's home
    return env


def make_copy(dest, variant):
    """A copy of the repository at `dest` with `throwaway_pd` (of `variant`) registered."""
    shutil.copytree(ROOT, dest, ignore=IGNORE)
    stubs = ROOT / "build" / "micropython-stubs"
    if (stubs / "machine.pyi").exists():  # the type check's stubs (else it fetches them)
        shutil.copytree(stubs, dest / "build" / "micropython-stubs")
    old, new = VARIANTS[variant]
    assert old in SOURCE
    (dest / MODULE).write_text(SOURCE.replace(old, new, 1))
    register(dest, NAME, TARGET)
    r = subprocess.run([sys.executable, "-c", PROBE], cwd=dest, env=env_for(dest.parent),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    probe = json.loads(r.stdout)
    for f in probe["imported_from"]:  # the copy's code, not the source tree's
        assert pathlib.Path(f).resolve().is_relative_to(dest.resolve()), (f, dest)
    return dest, probe


@pytest.fixture(scope="module")
def copies(tmp_path_factory):
    """copies(variant) -> (folder, probe): a scratch copy of the repository with `throwaway_pd`
    registered (one per variant and test module; pytest removes old ones)."""
    made = {}

    def get(variant="good"):
        if variant not in made:
            made[variant] = make_copy(tmp_path_factory.mktemp("plugin-" + variant) / "repo", variant)
        return made[variant]
    return get


@pytest.fixture
def tree(copies):
    return copies("good")


def run(tree, *argv, timeout=300):
    folder, _ = tree
    return subprocess.run([sys.executable, *argv], cwd=folder, env=env_for(folder.parent),
                          capture_output=True, text=True, timeout=timeout)


def pack(tree, *argv, timeout=300):
    return run(tree, "-m", "host.cli", *argv, timeout=timeout)


def one_line_error(r, command, text):
    assert r.returncode == 1, r.stdout + r.stderr
    assert r.stderr.startswith("pack: %s: " % command) and r.stderr.count("\n") == 1, r.stderr
    assert text in r.stderr, r.stderr


def listed(names):
    return ", ".join(sorted(names))


SIM = set(CONTROLLERS) | set(HOST_CONTROLLERS) | {NAME}  # what the copy's simulator runs
ROBOT = set(CONTROLLERS) | {NAME}  # what the copy's robots run


# -- the registry of the copy ----------------------------------------------------------------------
def test_the_copy_has_it_with_the_next_wire_id_and_the_source_tree_does_not(tree):
    folder, probe = tree
    assert probe["controllers"] == sorted(ROBOT)
    assert probe["ids"] == list(CONTROLLER_IDS) + [NAME]  # appended: the others keep theirs
    assert pathlib.Path(probe["module"]).resolve() == (folder / MODULE).resolve()
    assert NAME not in CONTROLLERS and not (ROOT / MODULE).exists()


# -- the pack commands -------------------------------------------------------------------------
REFUSALS = [  # (argv, what the one-line error says)
    (["sim", "--controller", UNKNOWN],
     "argument --controller: unknown controller %r (known: %s)" % (UNKNOWN, listed(SIM))),
    (["montecarlo", "--controller", UNKNOWN],
     "argument --controller: unknown controller %r (known: %s)" % (UNKNOWN, listed(SIM))),
    (["compare", "--controllers", "toggle," + UNKNOWN],
     "--controllers: unknown controller %r (known: %s)" % (UNKNOWN, listed(SIM))),
    (["courses", "--controllers", UNKNOWN],
     "--controllers: unknown controller %r (known: %s)" % (UNKNOWN, listed(ROBOT))),
    (["courses", "--controllers", "oracle"], "not for courses (courses run: %s)" % listed(ROBOT)),
    (["hil", "--controller", UNKNOWN],
     "--controller: %r is not one a robot can run (known: %s)" % (UNKNOWN, listed(ROBOT))),
    (["hil", "--controller", "oracle"],
     "--controller: 'oracle' is not one a robot can run (known: %s)" % listed(ROBOT)),
    # its own parameters, with its own limits (POSITIVE, AT_MOST)
    (["montecarlo", "--param", "throwaway_pd_kp=0"], "argument --param: throwaway_pd_kp: must be > 0, got 0"),
    (["compare", "--param", "throwaway_pd_speed=0.6"],
     "argument --param: throwaway_pd_speed: must be at most 0.5, got 0.6"),
    (["courses", "--param", "throwaway_pd_kp=0"], "argument --param: throwaway_pd_kp: must be > 0, got 0"),
]


@pytest.mark.parametrize("argv, text", REFUSALS, ids=[" ".join(a) for a, _ in REFUSALS])
def test_the_commands_offer_it_and_its_parameters(tree, argv, text):
    one_line_error(pack(tree, *argv, timeout=60), argv[0], text)


def test_pack_sim_runs_it_and_it_is_not_the_toggle(tree, tmp_path):
    out = {}
    for name in (NAME, "toggle"):
        r = pack(tree, "sim", "--scenario", "balance", "--controller", name, "--duration-s", "3",
                 "--out", str(tmp_path / name), "--json", str(tmp_path / (name + ".json")))
        assert r.returncode == 0, r.stdout + r.stderr
        assert r.stdout.startswith("balance (paper-sim, %s controller, seed 1, 3 s): SUCCESS" % name), r.stdout
        out[name] = json.loads((tmp_path / (name + ".json")).read_text())
    assert out[NAME]["controller"] == NAME
    # its own balancing: a different run from the same start (so the tools below ran it, not the toggle)
    assert abs(out[NAME]["settle_s"] - out["toggle"]["settle_s"]) >= 0.1, (out[NAME], out["toggle"])


def test_pack_montecarlo_runs_it_with_its_parameter(tree, tmp_path):
    r = pack(tree, "montecarlo", "--controller", NAME, "--trials", "2", "--seed", "1", "--workers", "1",
             "--horizon-s", "5", "--param", "throwaway_pd_kp=3", "--quiet", "--json", str(tmp_path / "mc.json"))
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.startswith("2 trials, %s, paper-sim, 10 deg tilt, 5 s horizon, kinematic world: success 100.0%%" % NAME), r.stdout
    rep = json.loads((tmp_path / "mc.json").read_text())
    assert rep["controller"] == NAME and rep["trials"] == 2 and rep["params"] == {"throwaway_pd_kp": 3.0}


def test_pack_compare_runs_it_beside_the_others(tree, tmp_path):
    r = pack(tree, "compare", "--controllers", "toggle,%s,oracle" % NAME, "--trials", "2", "--seed", "1",
             "--noise-mm", "0", "--loss", "0", "--placement", "nominal", "--workers", "1", "--horizon-s", "5",
             "--quiet", "--json", str(tmp_path / "compare.json"))
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads((tmp_path / "compare.json").read_text())
    assert rep["controllers"] == ["toggle", NAME, "oracle"]
    cells = {c["controller"]: c for c in rep["cells"]}
    assert sorted(cells) == sorted(rep["controllers"]) and cells[NAME]["trials"] == 2
    assert cells[NAME]["success_rate"] == 1.0
    assert cells[NAME]["below_2deg_s"]["median"] != cells["toggle"]["below_2deg_s"]["median"]


def test_pack_courses_runs_it(tree, tmp_path):
    r = pack(tree, "courses", "--controllers", "toggle," + NAME, "--courses", "1", "--seed", "1",
             "--workers", "1", "--limit-s", "5", "--quiet", "--json", str(tmp_path / "courses.json"))
    assert r.returncode in (0, 2), r.stdout + r.stderr  # 2: below the 95 % target in 5 s
    assert "\n%s, route planned: " % NAME in "\n" + r.stdout, r.stdout
    rep = json.loads((tmp_path / "courses.json").read_text())
    assert rep["controllers"] == ["toggle", NAME] and rep["per_controller"][NAME]["courses"] == 1


# -- the robots: host-in-the-loop, deploy, bench ----------------------------------------------------
@needs_mp
@pytest.mark.parametrize("mpy", [False, True], ids=["source", "mpy"])
def test_pack_hil_runs_it_on_the_unchanged_firmware(tree, tmp_path, mpy):
    # six robots on the MicroPython unix port load shared_algo/throwaway_pd.py (as .mpy: the
    # deploy's file list) by the registry; they track the simulator running it to float rounding,
    # which the toggle, a different run (test_pack_sim_runs_it_and_it_is_not_the_toggle), could not
    r = pack(tree, "hil", "--scenario", "balance", "--controller", NAME, "--duration-s", "2", "--compare",
             *(["--mpy"] if mpy else []), "--json", str(tmp_path / "hil.json"))
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads((tmp_path / "hil.json").read_text())
    assert rep["success"] and rep["robots"] == 6
    assert rep["max_deviation_from_sim_m"] < 1e-6, rep["max_deviation_from_sim_m"]
    assert all(p["sent"] == p["answered"] == 100 and p["rejected"] == 0 for p in rep["per_robot"]), rep["per_robot"]


def test_the_deploy_lists_its_module_for_every_board(tree):
    _, probe = tree
    for platform, files in probe["deploy"].items():
        assert files.count(MODULE.as_posix()) == 1, (platform, files)


@needs_mp
def test_pack_deploy_puts_it_on_a_board_whose_self_test_makes_it(tree, tmp_path):
    from host.fleet.unixboard import UnixBoard
    folder, _ = tree
    env = dict(env_for(tmp_path), PACK_WIFI_PASSWORD="w1fi-secret-plugin")
    pack_toml = tmp_path / "pack.toml"
    for kp, rc in (("0", 1), ("3.0", 0)):
        pack_toml.write_text('[pack]\nwifi_ssid = "lab"\nmotor_pins = [[25, 26], [27, 14], [32, 33]]\n'
                             '[[robot]]\nid = 0\ncontroller = "%s"\nparams = {throwaway_pd_kp = %s}\n' % (NAME, kp))
        r = subprocess.run([sys.executable, "-m", "host.cli", "provision", "--pack", str(pack_toml)],
                           cwd=folder, env=env, capture_output=True, text=True, timeout=60)
        assert r.returncode == rc, r.stdout + r.stderr
    assert "onboard %s/lab throwaway_pd_kp=3," % NAME in r.stdout, r.stdout
    board = tmp_path / "board"
    board.mkdir()
    with UnixBoard(board, heap="100K") as b:
        r = subprocess.run([sys.executable, "-m", "host.cli", "deploy", "--port", b.url, "--robot-id", "0",
                            "--resume", "--mpy"], cwd=folder, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert re.search(r"self-test: .*config ok \(id 0, .*onboard %s/lab throwaway_pd_kp=3," % NAME, r.stdout), r.stdout
    assert (board / MODULE.with_suffix(".mpy")).is_file()


@needs_mp
def test_pack_bench_times_it_on_micropython(tree):
    r = pack(tree, "bench", "--trials", "2", "--workers", "1")
    assert r.returncode == 0, r.stdout + r.stderr
    for interpreter in ("micropython", "cpython"):
        row = r"(?m)^%s .*\s%s\s+[\d.]+\s+(\d+|-)$" % (interpreter, NAME)
        assert re.search(row, r.stdout), r.stdout


# -- the tests every controller gets -----------------------------------------------------------------
def test_the_robot_type_check_covers_its_module(copies):
    # MicroPython has no math.hypot (docs/CONTROLLERS.md): the check must say so, in its file
    tree = copies("hypot")
    folder, _ = tree
    line = next(i for i, t in enumerate((folder / MODULE).read_text().splitlines(), 1) if "hypot" in t)
    r = typecheck(root=folder)  # the copy's tools/typecheck.sh, on the copy
    assert r.returncode == 1, r.stdout + r.stderr
    assert '%s:%d: error: Module has no attribute "hypot"' % (MODULE.as_posix(), line) in r.stdout, r.stdout
    n = len(checked_files(folder))
    assert n == len(checked_files()) + 1
    assert re.search(r"\(checked %d source files\)$" % n, r.stdout.strip()), r.stdout


def every_controller_tests(tree):
    """tests/algo's tests of every registered controller (docs/CONTROLLERS.md), under CPython."""
    return run(tree, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/algo", "-k", "every_controller")


def test_the_tests_every_controller_gets_pass_it(tree):
    r = every_controller_tests(tree)
    assert r.returncode == 0, r.stdout + r.stderr  # 5 if none was found


def test_the_tests_every_controller_gets_fail_it_over_v_max(copies):
    r = every_controller_tests(copies("fast"))
    assert r.returncode == 1, r.stdout + r.stderr
    assert re.search(r"(?m)^FAILED tests/algo/\S*every_controller\S*::\S*v_max", r.stdout), r.stdout
    assert "'%s'" % NAME in r.stdout, r.stdout  # names it


@needs_mp
def test_the_micropython_loop_checks_it_in_interpreters_of_its_own(tree):
    # CI's MicroPython command (tools/micropython_tests.py, every tests/algo module): each module
    # that runs once per controller runs for it too
    r = run(tree, "tools/micropython_tests.py")
    mine = re.findall(r"(?m)^(\S+)\s+(test_\w+)\[%s\]$" % NAME, r.stdout)
    assert mine and all(status == "ok" for status, _ in mine), r.stdout + r.stderr
    every = {m for _, m in re.findall(r"(?m)^(\S+)\s+(test_\w+)\[toggle\]$", r.stdout)}
    assert {m for _, m in mine} == every, r.stdout  # every per-controller module, as the toggle's


@needs_mp
def test_the_micropython_loop_fails_it_over_v_max(copies):
    r = run(copies("fast"), "tools/micropython_tests.py", "--controller", NAME)
    assert r.returncode == 1, r.stdout + r.stderr
    assert re.search(r"(?m)^FAILED\s+test_every_controller\w*\[%s\]$" % NAME, r.stdout), r.stdout
