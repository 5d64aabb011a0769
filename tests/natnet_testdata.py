"""Where the real NatNet bytes are: tests/data/natnet in this repository (see its README.md for
where each file came from), or $PACK_TESTDATA to test against another copy."""
import os
import pathlib

import pytest

VENDORED = pathlib.Path(__file__).resolve().parent / "data" / "natnet"


def natnet_testdata() -> pathlib.Path:
    """tests/data/natnet, or $PACK_TESTDATA (its natnet/ folder, or itself) when that is set."""
    env = os.environ.get("PACK_TESTDATA")
    if env:
        base = pathlib.Path(env)
        candidates = [base / "natnet", base]
    else:
        candidates = [VENDORED]
    for c in candidates:
        if (c / "motive-2.1-natnet-3.0").is_dir() and (c / "motive-1.x-natnet-2.x").is_dir():
            return c
    pytest.fail("NatNet test data not found (looked in %s): %s" % (
        ", ".join(map(str, candidates)),
        "PACK_TESTDATA must name a folder holding natnet/ (or motive-2.1-natnet-3.0/ and "
        "motive-1.x-natnet-2.x/)" if env else "tests/data/natnet is part of the repository; "
        "is the checkout complete?"))
