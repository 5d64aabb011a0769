#!/usr/bin/env bash
# A new user's first minutes, checked: clone the repository into a fresh folder whose path has
# spaces (and another length than the usual checkout), with no ../shared beside it, and run the
# README's two quick-start commands exactly as the README writes them (taken from the ```sh
# block under "## Quick start"), in that clone, then `pip check` in the venv they made.
#
#   tools/fresh_clone_check.sh [--source REPO] [--rev REV] [--path DIR] [--keep]
#
#   --source REPO  what to clone (a path or URL; default: the repository this script is in).
#                  A clone holds commits only: uncommitted work is not checked.
#   --rev REV      check out this commit of the source (default: the source's HEAD)
#   --path DIR     clone into DIR, which must not exist yet and must have no `shared` beside it
#                  (default: <tmp>/fresh-XXXXXX/lab work/robotic pack)
#   --keep         keep the clone (and its venv) afterwards; it is removed otherwise
#
# Prints what it ran, where, and the outcome of each step; exits 0 only if every step passed.
# .ci/run runs it once after the suite.
set -uo pipefail

here=$(cd "$(dirname "$0")/.." && pwd)
source_repo=$here
rev=
dest=
keep=0
usage() { sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'; }
while [ $# -gt 0 ]; do
    case $1 in
        --source) source_repo=${2:?--source needs a value}; shift 2 ;;
        --rev) rev=${2:?--rev needs a value}; shift 2 ;;
        --path) dest=${2:?--path needs a value}; shift 2 ;;
        --keep) keep=1; shift ;;
        -h|--help) usage; exit 0 ;;
        *) echo "fresh-clone check: unknown argument '$1'" >&2; usage >&2; exit 2 ;;
    esac
done

say() { printf 'fresh-clone check: %s\n' "$*"; }
die() { say "FAILED: $*"; exit 1; }

made=  # what cleanup removes: the temporary root we made, or the clone folder we made
cleanup() {
    if [ -n "$made" ]; then
        if [ "$keep" = 1 ]; then
            say "kept '$dest'"
        else
            rm -rf -- "$made"
        fi
    fi
}
trap cleanup EXIT
trap 'exit 130' INT TERM

if [ -z "$dest" ]; then
    root=$(mktemp -d "${TMPDIR:-/tmp}/fresh-XXXXXX") || die "cannot make a temporary folder"
    made=$root
    dest="$root/lab work/robotic pack"
    mkdir -p -- "$(dirname "$dest")"
else
    case $dest in /*) ;; *) dest="$PWD/$dest" ;; esac
    [ -e "$dest" ] && die "'$dest' exists already; give a new folder"
    mkdir -p -- "$(dirname "$dest")" || die "cannot make '$(dirname "$dest")'"
fi
beside="$(dirname "$dest")/shared"
[ -e "$beside" ] && die "'$beside' exists: the check runs with nothing beside the clone"

start=$(date +%s)
logs=$(mktemp -d "${TMPDIR:-/tmp}/fresh-clone-logs-XXXXXX") || die "cannot make a log folder"
trap 'cleanup; rm -rf -- "$logs"' EXIT

say "cloning $source_repo${rev:+ at $rev}"
git clone -q -- "$source_repo" "$dest" || die "git clone of '$source_repo' failed"
[ -n "$made" ] || made=$dest
if [ -n "$rev" ]; then
    git -C "$dest" checkout -q --detach "$rev" || die "no commit '$rev' in '$source_repo'"
fi
commit=$(git -C "$dest" log -1 --format='%h %s' | cut -c1-90)
say "clone at '$dest' (${#dest} characters), commit $commit; nothing at '$beside'"

# the two commands of the ```sh block right after "## Quick start", as written
cmds=()
while IFS= read -r line; do
    cmds+=("$line")
done < <(awk '/^## Quick start[[:space:]]*$/ {q = 1; next}
              q && !b && /^```sh[[:space:]]*$/ {b = 1; next}
              q && !b && /^## / {exit}
              b && /^```/ {exit}
              b && NF {print}' "$dest/README.md")
[ ${#cmds[@]} -eq 2 ] || die "README.md's Quick start block holds ${#cmds[@]} command(s), not 2"

# a new user's shell: no test data override, no other venv or path of ours
clean_env=(env -u PACK_TESTDATA -u PYTHONPATH -u PYTHONHOME -u VIRTUAL_ENV -u MICROPYPATH
           -u PACK_HOME)
failed=0
step() {  # step N LABEL COMMAND: run COMMAND with sh in the clone, log it, report it
    local n=$1 label=$2 cmd=$3 log="$logs/step$1.log" t0 rc dt tail
    say "[$n/3] in the clone: $cmd"
    t0=$(date +%s)
    (cd "$dest" && "${clean_env[@]}" sh -c "$cmd") 2>&1 | tee "$log"
    rc=${PIPESTATUS[0]}
    dt=$(( $(date +%s) - t0 ))
    # the figures: pytest's last line and its seed, or pip check's verdict
    tail=$( (grep -E '(passed|failed|error).* in [0-9.]+s|^No broken requirements|has requirement' "$log" | tail -n 2
             grep -o -E -- '--randomly-seed=[0-9]+' "$log" | head -n 1) | tr '\n' ';' | sed 's/;$//; s/;/; /g')
    if [ "$rc" -eq 0 ]; then
        say "[$n/3] $label: ok in ${dt} s${tail:+ ($tail)}"
    else
        say "[$n/3] $label: FAILED (exit $rc) after ${dt} s${tail:+ ($tail)}"
        failed=1
    fi
    return "$rc"
}

step 1 "quick start 1 (install, pack sim)" "${cmds[0]}"
step 2 "quick start 2 (test install, the suite)" "${cmds[1]}"
if [ -x "$dest/.venv/bin/pip" ]; then
    step 3 "pip check in the clone's venv" ".venv/bin/pip check"
else
    say "[3/3] pip check: FAILED (the quick start made no .venv/bin/pip)"
    failed=1
fi

if [ -x "$dest/.venv/bin/python" ]; then  # what pip picked today for the project's requirements
    vers=$("$dest/.venv/bin/python" - <<'PY' 2>/dev/null
import re
from importlib.metadata import PackageNotFoundError, requires, version
names = sorted({re.split(r"[\s;<>=!~\[(]", r, maxsplit=1)[0] for r in requires("robotic-pack") or []})
out = []
for n in names:
    try:
        out.append("%s %s" % (n, version(n)))
    except PackageNotFoundError:
        pass
print(", ".join(out))
PY
)
    say "versions in the clone's venv: ${vers:-?}"
fi

total=$(( $(date +%s) - start ))
if [ "$failed" -eq 0 ]; then
    say "PASSED in ${total} s at '$dest'"
else
    say "FAILED after ${total} s at '$dest'"
fi
exit "$failed"
