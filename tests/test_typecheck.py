"""What runs on the robot (firmware/, shared_algo/) type-checks against the MicroPython ESP32
stubs (tools/typecheck.sh: mypy with tools/mypy-micropython.ini), every registered controller's
module included, and the check does catch CPython-only API. mypy is in the test extra: without
it these fail, they do not skip."""
import configparser
import importlib.util
import os
import pathlib
import shutil
import subprocess
import sys

import pytest

from shared_algo.controller import CONTROLLERS, controller_class

ROOT = pathlib.Path(__file__).resolve().parents[1]


def checked_files(root=ROOT):
    """The files tools/mypy-micropython.ini has mypy check (its `files`, folders expanded)."""
    ini = configparser.ConfigParser()
    ini.read(pathlib.Path(root) / "tools" / "mypy-micropython.ini")
    out = set()
    for item in ini["mypy"]["files"].split(","):
        p = pathlib.Path(root) / item.strip()
        out |= set(p.rglob("*.py")) if p.is_dir() else {p}
    return out


def typecheck(*args, root=ROOT):
    """tools/typecheck.sh of the tree at `root`, run by this interpreter (the venv's mypy)."""
    if importlib.util.find_spec("mypy") is None:
        pytest.fail("mypy is not installed for %s: it is in the test extra (pip install -e '.[test]')"
                    % sys.executable)
    r = subprocess.run(["bash", str(pathlib.Path(root) / "tools" / "typecheck.sh"), *args], cwd=root,
                       env=dict(os.environ, PYTHON=sys.executable),
                       capture_output=True, text=True, timeout=300)
    if r.returncode != 0 and not (pathlib.Path(root) / "build/micropython-stubs/machine.pyi").exists():
        pytest.skip("could not install micropython-esp32-stubs: " + r.stderr[-300:])
    return r


def test_the_robot_code_passes():
    r = typecheck()
    assert r.returncode == 0, r.stdout + r.stderr
    n = len(checked_files())
    assert r.stdout.startswith("Success: no issues found in %d source files" % n), (n, r.stdout)


def test_every_registered_controller_is_checked():
    # a controller's module lives in shared_algo/, which the check takes whole
    files = checked_files()
    assert ROOT / "shared_algo" / "controller.py" in files
    for name in CONTROLLERS:
        path = pathlib.Path(sys.modules[controller_class(name).__module__].__file__).resolve()
        assert path in files, (name, path)


def test_the_script_runs_mypy_with_the_python_it_is_given(tmp_path):
    # PYTHON picks the interpreter (the tests give theirs); one without mypy is named, not run
    fake = tmp_path / "python"
    fake.write_text("#!/bin/sh\necho \"fake python $*\" >&2\nexit 1\n")
    fake.chmod(0o755)
    r = subprocess.run(["bash", str(ROOT / "tools" / "typecheck.sh")], cwd=ROOT,
                       env=dict(os.environ, PYTHON=str(fake)), capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert r.stderr.strip() == ("typecheck: %s has no mypy (pip install -e '.[test]' in the venv, "
                                "or set PYTHON to the venv's python)" % fake), r.stderr


def test_cpython_only_api_is_caught(tmp_path):
    probe = tmp_path / "probe_robot.py"
    probe.write_text(
        "import time\nimport dataclasses\nimport hashlib\nimport json\nimport machine\n\n\n"
        "def f(b):\n"
        "    t = time.perf_counter()\n"
        "    h = hashlib.sha256(b).copy()\n"
        "    j = json.dumps({}, indent=2)\n"
        "    machine.Pin(3, machine.Pin.OUT).value(1)\n"
        "    return time.ticks_ms(), t, h, j\n")
    ini = tmp_path / "mypy.ini"
    shutil.copy(ROOT / "tools" / "mypy-micropython.ini", ini)
    with open(ini, "a") as f:
        f.write("\n[mypy-probe_robot]\nignore_errors = False\n")
    r = typecheck("--config-file", str(ini), str(probe))
    assert r.returncode == 1
    out = r.stdout
    assert 'module named "dataclasses"' in out
    assert 'Module has no attribute "perf_counter"' in out
    assert '"sha256" has no attribute "copy"' in out
    assert 'Unexpected keyword argument "indent"' in out
    assert "probe_robot.py:13" not in out  # ticks_ms and machine.Pin are MicroPython's


def test_every_trim_parameter_is_declared_for_the_checker():
    # trim sets each parameter by name (setattr, to save the robot's heap names); the class
    # declares them so mypy still checks every use of self.trim_* against a real attribute
    from shared_algo.adaptive import DEFAULTS, TrimController
    assert set(TrimController.__annotations__) == set(DEFAULTS)
