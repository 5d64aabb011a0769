#!/usr/bin/env bash
# Type-check what runs on the robot (firmware/, shared_algo/) against the MicroPython ESP32 stubs:
#   tools/typecheck.sh            (config: tools/mypy-micropython.ini; extra args go to mypy)
# The stubs are installed once into build/micropython-stubs (pip --target, as the stubs' docs
# advise), apart from the venv, because they replace the standard library's stubs.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
[ -x "$PY" ] || PY=python3
STUBS=build/micropython-stubs
if [ ! -f "$STUBS/machine.pyi" ] || [ ! -f "$STUBS/stdlib/VERSIONS" ]; then
    "$PY" -m pip install -q --disable-pip-version-check --target "$STUBS" \
        "micropython-esp32-stubs==1.29.*"
fi
exec "$PY" -m mypy --config-file tools/mypy-micropython.ini "$@"
