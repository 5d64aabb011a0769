"""Mutation testing of the safety-critical code with cosmic-ray (docs/MUTATION.md).

    tools/mutation.sh --scope NAME [--jobs N] [--timeout S] [--keep] [--sample N] [--seed S]
    tools/mutation.sh --list                     the scopes: what each mutates, what it runs

For a scope: copy the working tree as it is (committed or not) into a temporary folder, and do
everything there, so the user's checkout is never mutated; `cosmic-ray init` the scope's
modules; mark as skipped (through cosmic_ray's work_db API) every mutant that is outside the
scope's functions, made by an operator outside OPERATORS, only changes a message's text, or is
on a line marked `# pragma: no mutate`; `cosmic-ray baseline` (the scope's tests pass
unmutated); `cosmic-ray exec` with a timeout per mutant (--jobs N: N copies, each executes a
share); then a report per module: mutants, killed (a test failed), timeouts (counted as
killed), survived, equivalent (tools/mutation_equivalent.txt) and the score, killed /
(mutants - equivalent), and every survivor with file:line and its diff. Printed, and written to
out/mutation/<scope>.txt and .json in the checkout.

Each scope's tests are the ones that test its modules, fast and deterministic: pytest with
`-p no:randomly -x -q` (file order, first failure ends the run) and, where they are cheap, the
tests/algo modules under the real MicroPython (tools/micropython_tests.py, at 64 KB and at
54 KB). A mutant there is on disk, so MicroPython, mpy-cross and every subprocess see it.

Needs cosmic-ray: pip install -e '.[mutation]'.
"""

import argparse
import ast
import fnmatch
import glob
import json
import os
import pathlib
import random
import shlex
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "mutation"
EQUIVALENT = ROOT / "tools" / "mutation_equivalent.txt"

# -- scopes -------------------------------------------------------------------------------------
# mutate: {module: None (all of it) or the names in it that are mutated: a function or class by
#   qualified name ("Robot._do", "Robot" = all its methods), a module-level assignment by its
#   target ("FIELDS")}. pytest: test files (globs, from the repository root) or single tests
#   (node ids, "tests/test_x.py::test_y": a scope whose files also hold slow tests of other
#   code runs only those of its own). micropython:
#   tests/algo modules (globs) run by tools/micropython_tests.py.
SCOPES = {
    "wire": {
        "about": "the wire format: framing, signing, numbering, layout, checks",
        "mutate": {"shared_algo/wire.py": None, "shared_algo/wire_fmt.py": None,
                   "shared_algo/wire_rx.py": None},
        "pytest": ["tests/algo/test_wire*.py", "tests/test_wire*.py"],
        "micropython": ["test_wire*"],
    },
    "controller": {
        "about": "the paper's per-agent controller (Eq. 6, the toggle, Fig. 10) and its registry",
        "mutate": {"shared_algo/controller.py": None},
        "pytest": ["tests/algo/test_controller*.py", "tests/algo/test_compression_rule.py",
                   "tests/algo/test_every_controller*.py", "tests/test_controller*.py"],
        "micropython": ["test_controller*", "test_compression_rule", "test_every_controller*"],
    },
    "adaptive": {
        "about": "the trim controller (RLS estimate of the node's height response)",
        "mutate": {"shared_algo/adaptive.py": None},
        "pytest": ["tests/algo/test_adaptive*.py", "tests/algo/test_every_controller*.py",
                   "tests/test_adaptive*.py"],
        "micropython": ["test_adaptive*", "test_every_controller*"],
    },
    "sensing": {
        "about": "one agent's measurement from the pack state (the information limit)",
        "mutate": {"shared_algo/sensing.py": None},
        "pytest": ["tests/algo/test_sensing*.py", "tests/algo/test_information_limit.py",
                   "tests/test_sensing*.py"],
        "micropython": ["test_sensing*", "test_information_limit"],
    },
    "omni": {
        "about": "3-omniwheel inverse kinematics and the wheel limit",
        "mutate": {"shared_algo/omni.py": None},
        "pytest": ["tests/algo/test_omni*.py", "tests/test_omni*.py"],
        "micropython": ["test_omni*"],
    },
    "firmware": {
        "about": "the robot app's safety paths: motor timeout, e-stop, arm/start/stop, config checks",
        "mutate": {
            "firmware/app.py": ["Robot.__init__", "Robot.halt", "Robot.act", "Robot.handle",
                                "Robot.command", "Robot._do", "Robot._tune", "Robot.run",
                                "Robot._run_lockstep"],
            "firmware/fwconfig.py": ["_num", "number_gt0", "number", "int_in", "number_in",
                                     "one_of", "text", "pins", "three_bools", "numbers_by_name",
                                     "FIELDS", "_read_key", "check", "load"],
        },
        "pytest": ["tests/test_firmware*.py"],
        "micropython": [],
    },
    "firmware-safety": {
        "about": "the firmware's safety paths alone, run in full: motor timeout, e-stop, "
                 "arm/start/stop, the fault state, and the config checks they rest on",
        "mutate": {
            # not Robot.__init__: its counters and first values are the firmware scope's
            "firmware/app.py": ["Robot.halt", "Robot.act", "Robot.handle", "Robot._do", "Robot.run",
                                "Robot._run_lockstep"],
            "firmware/fwconfig.py": ["int_in", "check"],
        },
        "pytest": ["tests/test_firmware_config.py", "tests/test_firmware_safety.py",
                   "tests/test_firmware_overdue.py", "tests/test_firmware_drain.py",
                   "tests/test_firmware.py::test_the_default_timeout_stops_the_motors_250_ms_after_the_last_setpoint",
                   "tests/test_firmware.py::test_no_packet_for_longer_than_timeout_stops_the_wheels",
                   "tests/test_firmware.py::test_in_lockstep_datagrams_that_are_no_setpoint_do_not_hold_off_the_timeout",
                   "tests/test_firmware.py::test_estop_latches_until_clear_estop",
                   "tests/test_firmware.py::test_forged_and_replayed_packets_are_rejected_counted_and_do_not_move_it",
                   "tests/test_firmware.py::test_bad_config_refuses_to_move_and_names_the_field",
                   "tests/test_firmware.py::test_bad_json_and_missing_id_are_reported",
                   "tests/test_firmware.py::test_bad_key_file_is_reported",
                   "tests/test_firmware.py::test_commands_gains_controller_goal_stop",
                   "tests/test_firmware.py::test_onboard_measurement_gives_the_shared_algo_wheel_speeds",
                   "tests/test_firmware.py::test_offboard_velocity_gives_the_wheel_speeds_worked_out_by_hand",
                   "tests/test_firmware.py::test_forged_packets_get_no_answer_in_lockstep",
                   "tests/test_firmware.py::test_robot_packets_sent_to_a_robot_are_not_answered",
                   "tests/test_firmware.py::test_telemetry_rate_and_newest_setpoint_wins",
                   "tests/test_firmware_sessions.py::test_an_old_version_packet_is_refused_with_its_reason",
                   "tests/test_bad_controller.py::test_a_robot_whose_controller_returns_nan_or_raises_stops_says_so_once_and_keeps_running"],
        "micropython": [],
    },
    "relay": {
        "about": "the relay's safety checks: input guard, and the stop / tilt / timeout paths",
        "mutate": {
            "host/relay/guard.py": None,
            "host/relay/relay.py": ["Relay.on_snapshot", "Relay.on_silence", "Relay.stop_robot",
                              "Relay.stop_pack", "_tilt_deg", "run"],
        },
        # in-process, on a captured socket (the end-to-end tests of tests/test_relay_hardening.py,
        # the real `pack relay` over loopback, take 20 s: too slow for 500 mutants)
        "pytest": ["tests/test_relay_guard*.py", "tests/test_relay_stops.py", "tests/test_relay.py",
                   "tests/test_relay_schedule.py"],
        "micropython": [],
    },
}
ALL_ORDER = ("wire", "controller", "adaptive", "sensing", "omni", "firmware", "firmware-safety",
             "relay")

# -- the operator set ---------------------------------------------------------------------------
# cosmic-ray's core has 213 operators, most of them every binary operator into every other (a + b
# into a << b ...). Kept: the slips a person makes (docs/MUTATION.md says why each).
OPERATORS = {
    # arithmetic: a sign, a scale turned upside down, integer for true division, a square
    "core/ReplaceBinaryOperator_Add_Sub": "+ written -",
    "core/ReplaceBinaryOperator_Sub_Add": "- written +",
    "core/ReplaceBinaryOperator_Mul_Div": "* written /",
    "core/ReplaceBinaryOperator_Div_Mul": "/ written *",
    "core/ReplaceBinaryOperator_Div_FloorDiv": "/ written //",
    "core/ReplaceBinaryOperator_FloorDiv_Div": "// written /",
    "core/ReplaceBinaryOperator_Pow_Mul": "** written *",
    # bits: a shift the wrong way, a mask with the wrong operator
    "core/ReplaceBinaryOperator_LShift_RShift": "<< written >>",
    "core/ReplaceBinaryOperator_RShift_LShift": ">> written <<",
    "core/ReplaceBinaryOperator_BitAnd_BitOr": "& written |",
    "core/ReplaceBinaryOperator_BitOr_BitAnd": "| written &",
    "core/ReplaceBinaryOperator_BitXor_BitOr": "^ written |",
    "core/ReplaceBinaryOperator_BitOr_BitXor": "| written ^",
    # comparisons: off by one at a bound, a bound the wrong way, a test negated
    "core/ReplaceComparisonOperator_Lt_LtE": "< written <=",
    "core/ReplaceComparisonOperator_LtE_Lt": "<= written <",
    "core/ReplaceComparisonOperator_Gt_GtE": "> written >=",
    "core/ReplaceComparisonOperator_GtE_Gt": ">= written >",
    "core/ReplaceComparisonOperator_Lt_Gt": "< written >",
    "core/ReplaceComparisonOperator_Gt_Lt": "> written <",
    "core/ReplaceComparisonOperator_LtE_GtE": "<= written >=",
    "core/ReplaceComparisonOperator_GtE_LtE": ">= written <=",
    "core/ReplaceComparisonOperator_Eq_NotEq": "== written !=",
    "core/ReplaceComparisonOperator_NotEq_Eq": "!= written ==",
    "core/ReplaceComparisonOperator_Is_IsNot": "is written is not",
    "core/ReplaceComparisonOperator_IsNot_Is": "is not written is",
    # a minus or a not left out
    "core/ReplaceUnaryOperator_Delete_USub": "a minus sign left out",
    "core/ReplaceUnaryOperator_Delete_Not": "a not left out",
    # logic: a condition inverted, and/or swapped, a flag the wrong way
    "core/AddNot": "a condition inverted",
    "core/ReplaceAndWithOr": "and written or",
    "core/ReplaceOrWithAnd": "or written and",
    "core/ReplaceTrueWithFalse": "True written False",
    "core/ReplaceFalseWithTrue": "False written True",
    # control flow: a loop that never runs, break/continue swapped, a handler that never catches
    "core/ZeroIterationForLoop": "a loop's body never runs",
    "core/ReplaceBreakWithContinue": "break written continue",
    "core/ReplaceContinueWithBreak": "continue written break",
    "core/ExceptionReplacer": "an except clause that catches nothing",
    # constants: each number literal one up and one down (offsets, sizes, limits, defaults)
    "core/NumberReplacer": "a number one off",
    # augmented assignments, which core does not mutate (this file adds them, see PackOperators)
    "pack/AugAdd_Sub": "+= written -=",
    "pack/AugSub_Add": "-= written +=",
    "pack/AugMul_Div": "*= written /=",
    "pack/AugDiv_Mul": "/= written *=",
    "pack/AugOr_And": "|= written &=",
    "pack/AugAnd_Or": "&= written |=",
}

# calls whose arguments are only text for a person: a mutant there changes a message, not what
# the robot or the relay does
MESSAGE_CALLS = ("print", "say", "warn")
SKIP_OPERATOR = "operator not in the set"
SKIP_OUTSIDE = "outside the scope's functions"
SKIP_MESSAGE = "only a message's text"
SKIP_PRAGMA = "pragma: no mutate"
SKIP_WORKER = "another worker's"


def _pack_operators():
    """The augmented-assignment operators (x += y into x -= y ...), as a cosmic-ray operator
    provider: core mutates a + b but never a += b."""
    from cosmic_ray.operators.operator import Example, Operator

    def make(name, frm, to):
        class Aug(Operator):
            def mutation_positions(self, node):
                if node.type == "operator" and node.value == frm and node.parent.type == "expr_stmt":
                    yield node.start_pos, node.end_pos

            def mutate(self, node, index):
                node.value = to
                return node

            @classmethod
            def examples(cls):
                return (Example("x %s y" % frm, "x %s y" % to),)
        Aug.__name__ = name
        return Aug

    ops = {n: make(n, f, t) for n, f, t in (
        ("AugAdd_Sub", "+=", "-="), ("AugSub_Add", "-=", "+="), ("AugMul_Div", "*=", "/="),
        ("AugDiv_Mul", "/=", "*="), ("AugOr_And", "|=", "&="), ("AugAnd_Or", "&=", "|="))}

    class PackOperators:
        def __iter__(self):
            return iter(ops)

        def __getitem__(self, name):
            return ops[name]
    return PackOperators()


def run_cosmic_ray(argv):
    """cosmic-ray's command line with the pack/ operators registered (this process only)."""
    from cosmic_ray import cli, plugins
    plugins.OPERATOR_PROVIDERS.setdefault("pack", _pack_operators())
    return cli.main(argv)


# -- the copy -----------------------------------------------------------------------------------
def copy_tree(src, dest):
    """The working tree of src as it is (tracked and untracked files, not ignored ones, deleted
    ones left out) into dest; a tree that is no git checkout is copied less .venv, .git, out,
    build and caches. dest/.venv links to src's venv (scripts call .venv/bin/python)."""
    try:
        names = subprocess.run(["git", "-C", str(src), "ls-files", "-z", "--cached", "--others",
                                "--exclude-standard"], check=True, capture_output=True).stdout
        files = [n for n in names.decode().split("\0") if n]
    except (OSError, subprocess.CalledProcessError):
        files = None
    if files is None:
        shutil.copytree(src, dest, symlinks=True, ignore=shutil.ignore_patterns(
            ".git", ".venv", "venv", "out", "build", "__pycache__", "*.egg-info", ".pytest_cache",
            ".hypothesis", "*.pyc", "*.mpy"))
    else:
        dest.mkdir(parents=True, exist_ok=True)
        for n in files:
            s = src / n
            if not os.path.lexists(s) or s.is_dir():
                continue  # deleted in the working tree, or a submodule
            d = dest / n
            d.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(s, d, follow_symlinks=False)
    venv = src / ".venv"
    if venv.is_dir() and not (dest / ".venv").exists():
        (dest / ".venv").symlink_to(venv.resolve())


# -- what each mutant is --------------------------------------------------------------------------
def names_by_line(source):
    """[(first line, last line, qualified name)] of every function and class, and of every
    module-level assignment (by target), in source."""
    out = []

    def walk(body, prefix):
        for node in body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                q = prefix + node.name
                first = min([node.lineno] + [d.lineno for d in node.decorator_list])
                out.append((first, node.end_lineno, q))
                walk(node.body, q + ".")
            elif not prefix and isinstance(node, (ast.Assign, ast.AnnAssign)):
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                for t in targets:
                    for n in ast.walk(t):
                        if isinstance(n, ast.Name):
                            out.append((node.lineno, node.end_lineno, n.id))
    walk(ast.parse(source).body, "")
    return out


def where(table, line):
    """The innermost name of names_by_line's table holding line (None: module level)."""
    best = None
    for first, last, q in table:
        if first <= line <= last and (best is None or first >= best[0]):
            best = (first, q)
    return None if best is None else best[1]


def in_scope(qualname, names):
    if names is None:
        return True
    if qualname is None:
        return False
    return any(qualname == n or qualname.startswith(n + ".") for n in names)


def is_message(tree, pos):
    """Whether the node at pos is only part of a message: the arguments of a % format whose
    text has a blank (a sentence), of a raise, of print() or of a MESSAGE_CALLS method."""
    leaf = tree.get_leaf_for_position(tuple(pos), include_prefixes=True)
    node = leaf
    while node is not None:
        t = node.type
        if t == "raise_stmt":
            return True
        if t == "term" and len(node.children) > 2 and node.children[0].type in ("string", "strings") \
                and getattr(node.children[1], "value", None) == "%" and " " in node.children[0].get_code():
            return True  # a sentence's % format (one without a blank is data: "<%df", "%02x")
        if t == "trailer" and node.children[0].type == "operator" and node.children[0].value == "(":
            prev = node.get_previous_sibling()
            if prev is not None:
                name = prev.children[-1] if prev.type == "trailer" else prev
                if getattr(name, "value", None) in MESSAGE_CALLS:
                    return True
        node = node.parent
    return False


class Sources:
    """Each module's text, parso tree and name table, read once."""

    def __init__(self, base):
        self.base = base
        self._c = {}

    def get(self, module):
        if module not in self._c:
            import parso
            text = (self.base / module).read_text(encoding="utf-8")
            self._c[module] = (text, text.splitlines(), parso.parse(text), names_by_line(text))
        return self._c[module]


def mutated_line(src, mutation):
    """(line before, line after) of a mutation, stripped; after is None if it does not apply."""
    from cosmic_ray import plugins
    from cosmic_ray.mutating import mutate_code
    plugins.OPERATOR_PROVIDERS.setdefault("pack", _pack_operators())
    text, lines, _, _ = src.get(str(mutation.module_path))
    row = mutation.start_pos[0]
    op = plugins.get_operator(mutation.operator_name)(**(mutation.operator_args or {}))
    code = mutate_code(text, op, mutation.occurrence)
    if code is None:
        return lines[row - 1].strip(), None
    new = code.splitlines()
    return lines[row - 1].strip(), new[row - 1].strip() if row - 1 < len(new) else ""


def diff_of(src, mutation):
    import difflib
    from cosmic_ray import plugins
    from cosmic_ray.mutating import mutate_code
    text = src.get(str(mutation.module_path))[0]
    op = plugins.get_operator(mutation.operator_name)(**(mutation.operator_args or {}))
    code = mutate_code(text, op, mutation.occurrence)
    if code is None:
        return ""
    m = str(mutation.module_path)
    return "".join(difflib.unified_diff(text.splitlines(True), code.splitlines(True),
                                        "a/" + m, "b/" + m, n=1))


# -- the equivalent mutants ---------------------------------------------------------------------
def _norm(code):
    return " ".join(code.split())


def read_equivalents(path=EQUIVALENT):
    """The entries of the equivalents file: [{module, operator, before, after, kind, reason,
    line}]. An entry is a block:

        shared_algo/wire_rx.py core/ReplaceBinaryOperator_BitOr_BitXor
          - plen = data[30] | data[31] << 8
          + plen = data[30] ^ data[31] << 8
          equivalent: the operands share no bit, so | and ^ give the same number
            (a reason may go on over indented lines)

    The first line may name the function too (`module operator Class.method`), for a line whose
    text is also elsewhere in the module.

    kind `equivalent`: no input tells the mutant from the code, so no test can kill it; it
    leaves the score's denominator. kind `harmless`: a test could tell, but no user would care
    (the reason says why); it still counts as survived, listed apart."""
    out = []
    if not path.exists():
        return out
    cur = None
    for i, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        if not raw[0].isspace():
            parts = s.split()
            if len(parts) not in (2, 3):
                raise SystemExit("%s:%d: expected `module operator [function]`, got %r" % (path, i, raw))
            cur = {"module": parts[0], "operator": parts[1], "before": None, "after": None,
                   "function": parts[2] if len(parts) == 3 else None,
                   "kind": None, "reason": "", "line": i}
            out.append(cur)
        elif cur is None:
            raise SystemExit("%s:%d: an indented line before any `module operator` line" % (path, i))
        elif s.startswith("- ") and cur["before"] is None:
            cur["before"] = _norm(s[2:])
        elif s.startswith("+ ") and cur["after"] is None:
            cur["after"] = _norm(s[2:])
        elif s.split(":")[0] in ("equivalent", "harmless") and cur["kind"] is None:
            cur["kind"], cur["reason"] = s.split(":")[0], s.split(":", 1)[1].strip()
        elif cur["kind"] is not None:
            cur["reason"] += " " + s
        else:
            raise SystemExit("%s:%d: expected `- before`, `+ after`, then `equivalent: why` or "
                             "`harmless: why`, got %r" % (path, i, raw))
    for e in out:
        if e["before"] is None or e["after"] is None or e["kind"] is None:
            raise SystemExit("%s:%d: entry without its `- `, `+ ` or reason line" % (path, e["line"]))
    return out


def equivalent_for(eqs, module, operator, before, after, function):
    for e in eqs:
        if e["module"] == module and e["operator"] == operator and e["before"] == _norm(before) \
                and e["after"] == _norm(after or "") and e["function"] in (None, function):
            return e
    return None


# -- the run ------------------------------------------------------------------------------------
def test_command(scope, base, py):
    """The scope's test command (a shell line, run in the copy), and the test files it found."""
    sc = SCOPES[scope]
    files = []
    for g in sc["pytest"]:
        if "::" in g:  # one test (a node id): kept as it is if its file exists
            if (base / g.split("::")[0]).is_file() and g not in files:
                files.append(g)
            continue
        for f in sorted(glob.glob(str(base / g))):
            r = os.path.relpath(f, base)
            if r not in files:
                files.append(r)
    algo = sorted(p.stem for p in (base / "tests" / "algo").glob("test_*.py"))
    mods = []
    for g in sc["micropython"]:
        for m in algo:
            if fnmatch.fnmatch(m, g) and m not in mods:
                mods.append(m)
    if not files:
        raise SystemExit("mutation: scope %s: no test file matches %s" % (scope, " ".join(sc["pytest"])))
    # MicroPython first: it starts in a fraction of pytest's time, and kills many mutants.
    # .hypothesis: no example saved from an earlier mutant decides this one.
    steps = []
    if mods:
        steps.append("%s tools/micropython_tests.py %s" % (shlex.quote(py), " ".join(mods)))
    steps += ["rm -rf .hypothesis",
              "%s -m pytest -p no:randomly -p no:cacheprovider -x -q %s" % (
                  shlex.quote(py), " ".join(shlex.quote(f) for f in files))]
    return " && ".join(steps), files, mods


def write_config(path, modules, command, timeout):
    import toml
    cfg = {"cosmic-ray": {"module-path": list(modules), "timeout": float(timeout),
                          "excluded-modules": [], "test-command": "sh -c %s" % shlex.quote(command),
                          "distributor": {"name": "local"}}}
    path.write_text(toml.dumps(cfg))


def cr(args, cwd, log, env):
    """Run cosmic-ray (with the pack operators) in cwd; -> exit code."""
    cmd = [sys.executable, str(pathlib.Path(__file__).resolve()), "--cosmic-ray"] + args
    with open(log, "a") as f:
        f.write("$ (cd %s && cosmic-ray %s)\n" % (cwd, " ".join(args)))
        f.flush()
        return subprocess.run(cmd, cwd=str(cwd), stdout=f, stderr=subprocess.STDOUT, env=env).returncode


def classify(db, sc, src, sample, rng):
    """Mark every work item that is not a mutant of this scope as SKIPPED, with the reason as
    its output. sample: keep only that many of the rest (chosen with rng). -> {reason: count}"""
    from cosmic_ray.work_item import WorkResult, WorkerOutcome
    skipped = {}
    keep = []
    for item in db.work_items:
        m = item.mutations[0]
        module = str(m.module_path)
        text, lines, tree, table = src.get(module)
        row = m.start_pos[0]
        why = None
        if m.operator_name not in OPERATORS:
            why = SKIP_OPERATOR
        elif not in_scope(where(table, row), sc["mutate"][module]):
            why = SKIP_OUTSIDE
        elif "pragma: no mutate" in lines[row - 1]:
            why = SKIP_PRAGMA
        elif is_message(tree, m.start_pos):
            why = SKIP_MESSAGE
        if why is None:
            keep.append(item)
            continue
        skipped[why] = skipped.get(why, 0) + 1
        db.set_result(item.job_id, WorkResult(output=why, worker_outcome=WorkerOutcome.SKIPPED))
    if sample is not None and sample < len(keep):
        keep.sort(key=lambda it: (str(it.mutations[0].module_path), it.mutations[0].start_pos,
                                  it.mutations[0].operator_name, it.mutations[0].occurrence))
        chosen = set(it.job_id for it in rng.sample(keep, sample))
        drop = [it for it in keep if it.job_id not in chosen]
        why = "not in the sample"
        db.set_multiple_results([it.job_id for it in drop],
                                WorkResult(output=why, worker_outcome=WorkerOutcome.SKIPPED))
        skipped[why] = len(drop)
    return skipped


def run_scope(scope, args, log):
    """One scope, start to end, in a copy of its own; -> the report dict (None: --dry-run)."""
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="mutation-%s-" % scope))
    try:
        return _run_scope(scope, args, log, tmp)
    finally:
        if args.keep:
            print("kept: %s (the copy: tree/, the session: session.sqlite)" % tmp, flush=True)
        else:
            shutil.rmtree(tmp, ignore_errors=True)


def _run_scope(scope, args, log, tmp):
    from cosmic_ray.work_db import use_db
    sc = SCOPES[scope]
    t_start = time.time()
    base = tmp / "tree"

    def say(line):
        print(line, flush=True)
        with open(log, "a") as f:
            f.write(line + "\n")

    say("mutation %s: copying %s into %s" % (scope, ROOT, base))
    copy_tree(ROOT, base)
    py = sys.executable
    env = dict(os.environ, PYTHONPATH=str(base), PYTHONDONTWRITEBYTECODE="1")
    # the copy's code, not an editable install's: checked before anything is trusted
    got = subprocess.run([py, "-c", "import shared_algo, firmware, host; print(shared_algo.__file__)"],
                         cwd=str(base), env=env, capture_output=True, text=True)
    if got.returncode != 0 and "firmware" in got.stderr:
        got = subprocess.run([py, "-c", "import shared_algo; print(shared_algo.__file__)"],
                             cwd=str(base), env=env, capture_output=True, text=True)
    if not got.stdout.strip().startswith(str(base)):
        raise SystemExit("mutation: the copy imports shared_algo from %r, not from %s" % (
            got.stdout.strip() or got.stderr.strip(), base))
    command, files, mods = test_command(scope, base, py)
    say("tests: %s" % command)
    modules = list(sc["mutate"])
    cfg = tmp / "cosmic-ray.toml"
    session = tmp / "session.sqlite"
    # the baseline: the scope's tests pass unmutated (cosmic-ray baseline), and how long they take
    write_config(cfg, modules, command, args.timeout or 1800)
    if args.dry_run:
        return dry_run(scope, cfg, session, base, log, env, sc, args, say, tmp)
    t0 = time.time()
    if cr(["baseline", str(cfg)], base, log, env) != 0:
        raise SystemExit("mutation %s: the tests fail without any mutant (cosmic-ray baseline: %s); "
                         "fix them first" % (scope, log))
    base_s = time.time() - t0
    timeout = args.timeout if args.timeout else max(30.0, 3 * base_s + 10)
    say("baseline: the tests pass unmutated in %.1f s; timeout per mutant %.0f s" % (base_s, timeout))
    write_config(cfg, modules, command, timeout)
    if cr(["init", str(cfg), str(session)], base, log, env) != 0:
        raise SystemExit("mutation %s: cosmic-ray init failed (%s)" % (scope, log))
    src = Sources(base)
    with use_db(str(session)) as db:
        skipped = classify(db, sc, src, args.sample, random.Random(args.seed))
        todo = [it.job_id for it in db.pending_work_items]
    say("%d mutants to run (%s)" % (len(todo), ", ".join(
        "%d skipped: %s" % (n, k) for k, n in sorted(skipped.items()))))
    jobs = max(1, min(args.jobs, len(todo) or 1))
    t_exec = time.time()
    execute(jobs, todo, tmp, base, cfg, session, log, env, say)
    exec_s = time.time() - t_exec
    report = build_report(scope, session, src, files, mods, command, timeout, base_s, exec_s,
                          time.time() - t_start, skipped, args)
    return report


def dry_run(scope, cfg, session, base, log, env, sc, args, say, tmp):
    """--dry-run: the mutants a run would make, by module and operator; no test runs."""
    from cosmic_ray.work_db import use_db
    from cosmic_ray.work_item import WorkerOutcome
    if cr(["init", str(cfg), str(session)], base, log, env) != 0:
        raise SystemExit("mutation %s: cosmic-ray init failed (%s)" % (scope, log))
    src = Sources(base)
    with use_db(str(session)) as db:
        skipped = classify(db, sc, src, args.sample, random.Random(args.seed))
        done = set(j for j, r in db.results if r.worker_outcome == WorkerOutcome.SKIPPED)
        items = [it for it in db.work_items if it.job_id not in done]
    count = {}
    for it in items:
        m = it.mutations[0]
        k = (str(m.module_path), m.operator_name)
        count[k] = count.get(k, 0) + 1
    for module in sc["mutate"]:
        n = sum(v for (mm, _), v in count.items() if mm == module)
        say("%s: %d mutants" % (module, n))
        for (mm, op), v in sorted(count.items()):
            if mm == module:
                say("    %4d %s" % (v, op))
    say("not run: " + ", ".join("%d %s" % (n, k) for k, n in sorted(skipped.items())))
    return None


def execute(jobs, todo, tmp, base, cfg, session, log, env, say):
    """cosmic-ray exec of the pending items: in base, or with jobs > 1 in that many copies, each
    with a session of its own holding its share (the others' marked SKIPPED), merged after."""
    from cosmic_ray.work_db import use_db
    from cosmic_ray.work_item import WorkResult, WorkerOutcome
    workers = []
    for w in range(jobs):
        tree = base if w == 0 else tmp / ("tree%d" % w)
        if w:
            shutil.copytree(base, tree, symlinks=True)
        s = session if jobs == 1 else tmp / ("worker%d.sqlite" % w)
        if jobs > 1:
            shutil.copy2(session, s)
            mine = set(todo[w::jobs])
            with use_db(str(s)) as db:
                db.set_multiple_results([j for j in todo if j not in mine],
                                        WorkResult(output=SKIP_WORKER, worker_outcome=WorkerOutcome.SKIPPED))
        wenv = dict(env, PYTHONPATH=str(tree))
        cmd = [sys.executable, str(pathlib.Path(__file__).resolve()), "--cosmic-ray", "exec", str(cfg), str(s)]
        f = open(log, "a")
        workers.append((subprocess.Popen(cmd, cwd=str(tree), stdout=f, stderr=subprocess.STDOUT, env=wenv), f, s))
    total = len(todo)
    last = time.time()
    while any(p.poll() is None for p, _, _ in workers):
        time.sleep(1)
        if time.time() - last >= 60:
            last = time.time()
            done = 0
            for _, _, s in workers:
                try:
                    with use_db(str(s)) as db:
                        done += sum(1 for _, r in db.results if r.worker_outcome != WorkerOutcome.SKIPPED)
                except Exception:  # noqa: BLE001  (a write in progress): next time
                    pass
            say("  %d of %d mutants run" % (done, total))
    for p, f, s in workers:
        f.close()
        if p.returncode != 0:
            raise SystemExit("mutation: cosmic-ray exec failed (exit %d): see %s" % (p.returncode, log))
    if jobs > 1:
        with use_db(str(session)) as main:
            for _, _, s in workers:
                with use_db(str(s)) as db:
                    for job, r in db.results:
                        if r.worker_outcome != WorkerOutcome.SKIPPED:
                            main.set_result(job, r)


def build_report(scope, session, src, files, mods, command, timeout, base_s, exec_s, total_s,
                 skipped, args):
    from cosmic_ray.work_db import use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome
    eqs = read_equivalents()
    sc = SCOPES[scope]
    per = {m: {"mutants": 0, "killed": 0, "timeouts": 0, "survived": 0, "equivalent": 0,
               "harmless": 0, "errors": 0} for m in sc["mutate"]}
    survivors, equivalents, harmless, stale, errors = [], [], [], [], []
    used = set()
    with use_db(str(session)) as db:
        done = db.completed_work_items
    for item, res in sorted(done, key=lambda x: (str(x[0].mutations[0].module_path),
                                                  x[0].mutations[0].start_pos,
                                                  x[0].mutations[0].operator_name,
                                                  x[0].mutations[0].occurrence)):
        if res.worker_outcome == WorkerOutcome.SKIPPED:
            continue
        m = item.mutations[0]
        module = str(m.module_path)
        p = per[module]
        before, after = mutated_line(src, m)
        row = m.start_pos[0]
        entry = {"module": module, "line": row, "col": m.start_pos[1], "operator": m.operator_name,
                 "function": where(src.get(module)[3], row), "before": before, "after": after}
        if res.worker_outcome == WorkerOutcome.NO_TEST or after is None:
            continue  # cosmic-ray found nothing to change there
        p["mutants"] += 1
        eq = equivalent_for(eqs, module, m.operator_name, before, after, entry["function"])
        if eq is not None:
            used.add(eq["line"])
        if res.test_outcome == TestOutcome.INCOMPETENT or res.worker_outcome == WorkerOutcome.EXCEPTION:
            p["errors"] += 1
            errors.append(dict(entry, output=(res.output or "")[-2000:]))
        elif res.test_outcome == TestOutcome.KILLED:
            p["killed"] += 1
            if (res.output or "").strip() == "timeout":
                p["timeouts"] += 1
            if eq is not None:
                stale.append(dict(entry, reason="listed as equivalent (line %d) but killed" % eq["line"]))
        elif eq is not None and eq["kind"] == "equivalent":
            p["equivalent"] += 1
            equivalents.append(dict(entry, reason=eq["reason"]))
        elif eq is not None:
            p["survived"] += 1
            p["harmless"] += 1
            harmless.append(dict(entry, reason=eq["reason"]))
        else:
            p["survived"] += 1
            survivors.append(dict(entry, diff=res.diff or diff_of(src, m)))
    for e in eqs:
        if e["module"] in per and e["line"] not in used:
            stale.append({"module": e["module"], "line": None, "operator": e["operator"],
                          "before": e["before"], "after": e["after"],
                          "reason": "listed as equivalent (line %d) but no such mutant" % e["line"]})
    for p in per.values():
        real = p["mutants"] - p["equivalent"] - p["errors"]
        p["score"] = None if real <= 0 else round(100.0 * p["killed"] / real, 1)
    return {"scope": scope, "about": sc["about"], "command": command, "test_files": files,
            "micropython_modules": mods, "timeout_s": timeout, "baseline_s": round(base_s, 1),
            "exec_s": round(exec_s, 1), "total_s": round(total_s, 1), "jobs": args.jobs,
            "sample": args.sample, "seed": args.seed if args.sample else None,
            "skipped": skipped, "modules": per, "survivors": survivors,
            "equivalent": equivalents, "harmless": harmless, "stale_equivalents": stale, "errors": errors,
            "when": time.strftime("%Y-%m-%d %H:%M:%S")}


def render(rep):
    L = []
    L.append("mutation testing, scope %s: %s" % (rep["scope"], rep["about"]))
    L.append("tests: %s" % rep["command"])
    L.append("baseline %.1f s, timeout per mutant %.0f s, %d job(s); mutants run in %.0f s (%.1f min), "
             "all in %.1f min; %s" % (rep["baseline_s"], rep["timeout_s"], rep["jobs"], rep["exec_s"],
                                     rep["exec_s"] / 60, rep["total_s"] / 60, rep["when"]))
    if rep["sample"]:
        L.append("a SAMPLE of %d mutants (--sample %d --seed %d): the scores are estimates" % (
            rep["sample"], rep["sample"], rep["seed"]))
    L.append("")
    L.append("%-26s %7s %7s %8s %8s %10s %6s %7s" % ("module", "mutants", "killed", "timeouts",
                                                    "survived", "equivalent", "errors", "score"))
    tot = dict.fromkeys(("mutants", "killed", "timeouts", "survived", "equivalent", "errors"), 0)
    for m, p in rep["modules"].items():
        for k in tot:
            tot[k] += p[k]
        L.append("%-26s %7d %7d %8d %8d %10d %6d %7s" % (
            m, p["mutants"], p["killed"], p["timeouts"], p["survived"], p["equivalent"], p["errors"],
            "-" if p["score"] is None else "%.1f%%" % p["score"]))
    real = tot["mutants"] - tot["equivalent"] - tot["errors"]
    L.append("%-26s %7d %7d %8d %8d %10d %6d %7s" % (
        "all", tot["mutants"], tot["killed"], tot["timeouts"], tot["survived"], tot["equivalent"],
        tot["errors"], "-" if real <= 0 else "%.1f%%" % (100.0 * tot["killed"] / real)))
    L.append("score = killed / (mutants - equivalent - errors); a timeout counts as killed")
    L.append("not run: " + (", ".join("%d %s" % (n, k) for k, n in sorted(rep["skipped"].items())) or "none"))
    if rep["survivors"]:
        L.append("")
        L.append("SURVIVED (%d): no test failed with this change" % len(rep["survivors"]))
        for s in rep["survivors"]:
            L.append("")
            L.append("%s:%d  %s  in %s" % (s["module"], s["line"], s["operator"], s["function"] or "module level"))
            L.append("  as an entry of tools/mutation_equivalent.txt, if no test can tell it from the code:")
            L.append("    %s %s %s" % (s["module"], s["operator"], s["function"] or ""))
            L.append("      - %s" % s["before"])
            L.append("      + %s" % s["after"])
            L.append("      equivalent: <why no input tells them apart>")
            L.append("  the change:")
            for d in s["diff"].splitlines():
                if not d.startswith(("---", "+++")):
                    L.append("    " + d)
    if rep["harmless"]:
        L.append("")
        L.append("SURVIVED, HARMLESS (%d): a test could kill these, tools/mutation_equivalent.txt says why "
                 "none is worth it (counted as survived)" % len(rep["harmless"]))
        for e in rep["harmless"]:
            L.append("%s:%d  %s  %s => %s: %s" % (e["module"], e["line"], e["operator"], e["before"],
                                                   e["after"], e["reason"]))
    if rep["equivalent"]:
        L.append("")
        L.append("EQUIVALENT (%d): survived, and tools/mutation_equivalent.txt says why no test can kill it"
                 % len(rep["equivalent"]))
        for e in rep["equivalent"]:
            L.append("%s:%d  %s  %s => %s: %s" % (e["module"], e["line"], e["operator"], e["before"],
                                                   e["after"], e["reason"]))
    if rep["stale_equivalents"]:
        L.append("")
        L.append("STALE ENTRIES of tools/mutation_equivalent.txt (fix or remove them):")
        for e in rep["stale_equivalents"]:
            L.append("%s:%s  %s  %s => %s: %s" % (e["module"], e["line"] or "?", e["operator"], e["before"],
                                                   e["after"], e["reason"]))
    if rep["errors"]:
        L.append("")
        L.append("ERRORS (%d): cosmic-ray could not run these" % len(rep["errors"]))
        for e in rep["errors"]:
            last = e["output"].strip().splitlines()
            L.append("%s:%d  %s: %s" % (e["module"], e["line"], e["operator"], last[-1] if last else "?"))
    return "\n".join(L) + "\n"


def list_scopes():
    for name in ALL_ORDER:
        sc = SCOPES[name]
        print("%-11s %s" % (name, sc["about"]))
        for m, names in sc["mutate"].items():
            print("    mutates %s%s" % (m, "" if names is None else ": " + ", ".join(names)))
        print("    tests   %s%s" % (" ".join(sc["pytest"]), "; micropython " + " ".join(sc["micropython"])
                                   if sc["micropython"] else ""))
    print("%-11s every scope above, one after the other" % "all")


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--cosmic-ray"]:
        return run_cosmic_ray(argv[1:])
    ap = argparse.ArgumentParser(prog="tools/mutation.sh", description=__doc__.split("\n")[0])
    ap.add_argument("--scope", choices=list(ALL_ORDER) + ["all"], help="what to mutate (--list)")
    ap.add_argument("--jobs", type=int, default=1,
                    help="mutants run at once, each in a copy of its own (default 1: the machine "
                         "has 2 cores)")
    ap.add_argument("--timeout", type=float, default=None,
                    help="seconds per mutant before it counts as killed by a timeout (default: "
                         "3 x the baseline + 10, at least 30)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary copy and session")
    ap.add_argument("--sample", type=int, default=None,
                    help="run only N mutants of the scope, drawn at random (--seed): a quick look")
    ap.add_argument("--seed", type=int, default=1, help="seed of --sample (default 1)")
    ap.add_argument("--list", action="store_true", help="list the scopes and exit")
    ap.add_argument("--dry-run", action="store_true",
                    help="count the scope's mutants by module and operator; run no test")
    args = ap.parse_args(argv)
    if args.list:
        list_scopes()
        return 0
    if not args.scope:
        ap.error("--scope is required (or --list)")
    if args.jobs < 1:
        ap.error("--jobs must be at least 1")
    try:
        import cosmic_ray  # noqa: F401
    except ImportError:
        print("mutation: cosmic-ray is not installed in %s: pip install -e '.[mutation]'" % sys.executable,
              file=sys.stderr)
        return 2
    OUT.mkdir(parents=True, exist_ok=True)
    scopes = list(ALL_ORDER) if args.scope == "all" else [args.scope]
    reports = []
    for s in scopes:
        log = OUT / ("%s.log" % s)
        log.write_text("")
        rep = run_scope(s, args, log)
        if rep is None:
            continue
        text = render(rep)
        (OUT / ("%s.txt" % s)).write_text(text)
        (OUT / ("%s.json" % s)).write_text(json.dumps(rep, indent=1) + "\n")
        print(text, flush=True)
        print("written: %s, %s (cosmic-ray's output: %s)" % (OUT / ("%s.txt" % s), OUT / ("%s.json" % s), log))
        reports.append(rep)
    if len(reports) > 1:
        lines = ["%-11s %-26s %7s %7s %8s %10s %7s" % ("scope", "module", "mutants", "killed", "survived",
                                                       "equivalent", "score")]
        for rep in reports:
            for m, p in rep["modules"].items():
                lines.append("%-11s %-26s %7d %7d %8d %10d %7s" % (
                    rep["scope"], m, p["mutants"], p["killed"], p["survived"], p["equivalent"],
                    "-" if p["score"] is None else "%.1f%%" % p["score"]))
        text = "\n".join(lines) + "\n"
        (OUT / "all.txt").write_text(text)
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
