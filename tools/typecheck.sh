#!/usr/bin/env bash
# Type-check what runs on the robot (firmware/, shared_algo/) against the MicroPython ESP32 stubs:
#   tools/typecheck.sh            (config: tools/mypy-micropython.ini; extra args go to mypy)
#   PYTHON=.venv/bin/python tools/typecheck.sh
# mypy runs under $PYTHON if set (the tests give their own interpreter), else under the first
# python on PATH (an activated venv's); it is in the test extra: pip install -e '.[test]'.
# The stubs are installed once into build/micropython-stubs (pip --target, as the stubs' docs
# advise), apart from the venv, because they replace the standard library's stubs.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-$(command -v python || command -v python3 || true)}
if [ -z "$PY" ]; then
    echo "typecheck: no python on PATH (activate the venv, or set PYTHON)" >&2
    exit 2
fi
if ! "$PY" -c "import mypy" >/dev/null 2>&1; then
    echo "typecheck: $PY has no mypy (pip install -e '.[test]' in the venv, or set PYTHON to the venv's python)" >&2
    exit 2
fi
STUBS=build/micropython-stubs
if [ ! -f "$STUBS/machine.pyi" ] || [ ! -f "$STUBS/stdlib/VERSIONS" ]; then
    "$PY" -m pip install -q --disable-pip-version-check --target "$STUBS" \
        "micropython-esp32-stubs==1.29.*"
fi
exec "$PY" -m mypy --config-file tools/mypy-micropython.ini "$@"
