#!/usr/bin/env bash
# Mutation testing of the safety-critical code (docs/MUTATION.md): each scope's modules are
# mutated one change at a time, in a temporary copy of this working tree, and the scope's tests
# are run against each mutant. The user's checkout is never changed.
#
#   tools/mutation.sh --scope wire|controller|adaptive|sensing|omni|firmware|relay|all
#                     [--jobs N] [--timeout S] [--keep] [--sample N [--seed S]] [--dry-run]
#   tools/mutation.sh --list
#
# Report: printed, and out/mutation/<scope>.txt and .json (cosmic-ray's log: <scope>.log).
# Needs cosmic-ray: pip install -e '.[mutation]'. Not part of CI's run: a scope takes minutes.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
py=${PYTHON:-}
if [ -z "$py" ]; then
    if [ -x "$here/.venv/bin/python" ]; then py=$here/.venv/bin/python; else py=$(command -v python3); fi
fi
exec "$py" "$here/tools/mutation.py" "$@"
