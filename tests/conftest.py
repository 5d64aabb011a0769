import os
import pathlib
import sys

import pytest

# dual-interpreter test modules import each other by bare name, as on MicroPython
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent / "algo"))


@pytest.fixture(scope="session", autouse=True)
def _pack_home_of_the_run(tmp_path_factory):
    """No test reads or writes the user's pack home (~/.config/robotic-pack, or $PACK_HOME):
    PACK_HOME is a temporary folder of this run, unless a test sets its own."""
    old = os.environ.get("PACK_HOME")
    os.environ["PACK_HOME"] = str(tmp_path_factory.mktemp("pack-home"))
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("PACK_HOME", None)
        else:
            os.environ["PACK_HOME"] = old


def _order(config):
    """How this run orders the tests: pytest-randomly's seed (the test extra installs it)."""
    if not config.pluginmanager.hasplugin("randomly"):
        return "test order: file order (pytest-randomly not active)"
    if not config.getoption("randomly_reorganize"):
        return "test order: file order (--randomly-dont-reorganize), --randomly-seed=%s" % (
            config.getoption("randomly_seed"),)
    return ("test order: random, --randomly-seed=%s (repeat it with that option; "
            "-p no:randomly for file order)" % config.getoption("randomly_seed"))


def pytest_collection_finish(session):
    # pytest-randomly prints its seed in the header, which -q (the README's command) hides
    tr = session.config.pluginmanager.get_plugin("terminalreporter")
    if tr is not None and session.config.getoption("verbose") < 0:
        tr.write_line(_order(session.config))


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    terminalreporter.write_line(_order(config))


@pytest.fixture(scope="session")
def micropython():
    """The micropython command; missing where the install brings it, the test fails (needs.py)."""
    import needs
    return needs.micropython()
