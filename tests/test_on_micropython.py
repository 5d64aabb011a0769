"""Every dual-interpreter test module of tests/algo under the real MicroPython unix port, as
tools/micropython_tests.py runs them (the command docs/CONTROLLERS.md and docs/HEAP.md give):
shared_algo compiled by mpy-cross as `pack deploy --mpy` puts it on a robot, each module in an
interpreter of its own (a per-controller module once per registered controller), at the 64 KB
test heap (-X heapsize=64K) and again at 85 % of it, so that each keeps 15 % to spare."""
import importlib.util
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("micropython_tests", ROOT / "tools" / "micropython_tests.py")
mpt = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(mpt)


@pytest.fixture(scope="module")
def exe(micropython):
    return micropython  # missing: fails (tests/needs.py)


@pytest.fixture(scope="module")
def mpy_dir(tmp_path_factory):
    return mpt.compile_shared_algo(tmp_path_factory.mktemp("mpy tests"))


@pytest.mark.parametrize("module, controller", mpt.runs(), ids=[mpt.what(m, c) for m, c in mpt.runs()])
def test_module_under_micropython(module, controller, exe, mpy_dir):
    why = mpt.check(module, controller, mpy_dir, exe)
    assert why is None, why


def test_the_test_heap_is_what_the_margin_check_reads():
    # the check before a session stops reads the heap from this file: -X heapsize=64K
    assert "heapsize=%dK" % mpt.TEST_HEAP_KB in (ROOT / "tests" / "test_on_micropython.py").read_text()
