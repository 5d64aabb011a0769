"""What runs on the robot (firmware/, shared_algo/) type-checks against the MicroPython ESP32
stubs (tools/typecheck.sh: mypy with tools/mypy-micropython.ini), and the check does catch
CPython-only API."""
import pathlib
import shutil
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
pytest.importorskip("mypy", reason="mypy not installed (pip install mypy)")


def typecheck(*args):
    r = subprocess.run(["bash", str(ROOT / "tools" / "typecheck.sh"), *args], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    if r.returncode != 0 and not (ROOT / "build/micropython-stubs/machine.pyi").exists():
        pytest.skip("could not install micropython-esp32-stubs: " + r.stderr[-300:])
    return r


def test_the_robot_code_passes():
    r = typecheck()
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.startswith("Success: no issues found in 14 source files")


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
