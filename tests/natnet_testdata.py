"""Where the real NatNet bytes are: <repo>/../shared/testdata/natnet, or $PACK_TESTDATA."""
import os
import pathlib

import pytest


def natnet_testdata() -> pathlib.Path:
    """<repo>/../shared/testdata/natnet, or $PACK_TESTDATA (its natnet/ folder, or itself)."""
    env = os.environ.get("PACK_TESTDATA")
    if env:
        base = pathlib.Path(env)
        candidates = [base / "natnet", base]
    else:
        candidates = [pathlib.Path(__file__).resolve().parents[2] / "shared" / "testdata" / "natnet"]
    for c in candidates:
        if (c / "motive-2.1-natnet-3.0").is_dir() and (c / "motive-1.x-natnet-2.x").is_dir():
            return c
    pytest.fail("NatNet test data not found (looked in %s); put a copy of shared/ beside the "
                "repository or set PACK_TESTDATA to shared/testdata" % ", ".join(map(str, candidates)))
