"""The layers run one way (../shared/DESIGN.md "Layout and layers", README "Layout"): every import
of every module of firmware, shared_algo, sim_harness and host is read with ast, those inside
functions too, and each must point down the map below; no two packages may import each other,
even through others. A file loaded by path (importlib's spec_from_file_location, runpy) counts
as an import and must be listed in BY_PATH with where it points. A failure names the file, the
line and the import. And `import sim_harness` runs a study with nothing of the lab loaded."""
import ast
import os
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]

# each top-level package and what it may import (besides itself and the standard library)
MAY_IMPORT = {
    "shared_algo": set(),
    "firmware": {"shared_algo"},
    "sim_harness": {"shared_algo"},
    "host": {"sim_harness", "shared_algo", "firmware"},
}
# the parts of a package: each subpackage is one part, and each module at the package's top
# level is a part of its own (host.cli, host.args, sim_harness.runner ...)
PACKAGES = tuple(MAY_IMPORT)

# modules loaded by path or by a name made at run time, not by an import statement: {the
# loading module: the package of what it loads}. An import_module("pkg." + name) is read from
# its text and needs no entry.
BY_PATH = {
    "host.fleet.firmware": "firmware",  # the robot's files, read to deploy and check them
    "shared_algo.controller": "shared_algo",  # the registry's "module:Class" entries (its own)
}


def modules():
    """{dotted name: path} of every module of PACKAGES."""
    out = {}
    for pkg in PACKAGES:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            rel = p.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = p
    return out


MODULES = modules()


def is_package(name):
    return (ROOT / name.replace(".", "/") / "__init__.py").exists()


def imports_of(name, path):
    """[(line, imported dotted name, the import as written)] of one module: every import
    statement wherever it is (module level, functions, classes, try blocks), relative ones
    resolved, `from a import b` as a.b where b is a module; and the files it loads by path."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    here = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                out.append((node.lineno, a.name, "import " + a.name))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            text = "from %s%s import %s" % ("." * node.level, node.module or "",
                                            ", ".join(a.name for a in node.names))
            for a in node.names:
                full = mod + "." + a.name
                out.append((node.lineno, full if full in MODULES else mod, text))
        elif isinstance(node, ast.Call):
            f = node.func
            fname = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if fname in ("spec_from_file_location", "run_path", "import_module", "__import__"):
                arg = node.args[0] if node.args else None
                if isinstance(arg, ast.BinOp) and isinstance(arg.left, ast.Constant):
                    arg = arg.left  # "host.fleet." + name
                if fname == "import_module" and isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                    out.append((node.lineno, arg.value.rstrip("."), "import_module(%r...)" % arg.value))
                    continue
                target = BY_PATH.get(name)
                if target is None:
                    out.append((node.lineno, "?by-path", "%s(...): a file loaded by path, not in "
                                "tests/test_layers.py BY_PATH" % fname))
                else:
                    out.append((node.lineno, target, "%s(...) [BY_PATH]" % fname))
    return out


def package_of(dotted):
    top = dotted.split(".")[0]
    return top if top in MAY_IMPORT else None


def part_of(dotted):
    """The part a module belongs to: pkg.sub for a module in a subpackage, else the module."""
    parts = dotted.split(".")
    if len(parts) >= 2 and is_package(".".join(parts[:2])):
        return ".".join(parts[:2])
    return dotted


def arrows():
    """[(from module, line, to module, text)] between our own modules."""
    out = []
    for name, path in MODULES.items():
        for line, target, text in imports_of(name, path):
            if target == "?by-path" or package_of(target):
                out.append((name, line, target, text))
    return out


ARROWS = arrows()


def where(name, line):
    return "%s:%d" % (MODULES[name].relative_to(ROOT), line)


def test_every_import_points_down_the_layers():
    bad = []
    for src, line, target, text in ARROWS:
        if target == "?by-path":
            bad.append("%s: %s" % (where(src, line), text))
            continue
        a, b = package_of(src), package_of(target)
        if a != b and b not in MAY_IMPORT[a]:
            bad.append("%s: `%s`: %s may not import %s (it may import: %s)" % (
                where(src, line), text, a, b, ", ".join(sorted(MAY_IMPORT[a])) or "nothing"))
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


def part_graph():
    g = {}
    for src, line, target, text in ARROWS:
        if target == "?by-path":
            continue
        a, b = part_of(src), part_of(target)
        if a != b:
            g.setdefault(a, {}).setdefault(b, (src, line, text))
    return g


def test_no_circle_between_parts():
    """No package (or top-level module) reaches itself through others: host.relay -> host.natnet
    is fine, host.relay -> host.standin -> host.relay is not."""
    g = part_graph()
    circles = []
    state = {}

    def visit(n, stack):
        state[n] = 1
        stack.append(n)
        for m in sorted(g.get(n, {})):
            if state.get(m) == 1:
                loop = stack[stack.index(m):] + [m]
                circles.append(" -> ".join(loop) + "\n    " + "\n    ".join(
                    "%s: `%s`" % (where(g[x][y][0], g[x][y][1]), g[x][y][2])
                    for x, y in zip(loop, loop[1:])))
            elif m not in state:
                visit(m, stack)
        stack.pop()
        state[n] = 2
    for n in sorted(g):
        if n not in state:
            visit(n, [])
    assert not circles, "circles between packages:\n" + "\n".join(circles)


def test_every_package_says_what_it_holds_and_may_import():
    quiet = []
    for pkg in sorted(n for n in MODULES if is_package(n)):
        doc = ast.get_docstring(ast.parse(MODULES[pkg].read_text(encoding="utf-8"))) or ""
        if "import" not in doc.lower() or len(doc.split()) < 8:
            quiet.append("%s: its docstring must say what it holds and what it may import" % (
                MODULES[pkg].relative_to(ROOT)))
    assert not quiet, "\n".join(quiet)


def test_the_checker_sees_imports_inside_functions_and_relative_ones(tmp_path):
    """The reader itself: a hidden import in a function, a relative import and a file loaded by
    path are all found (else the tests above could pass on a tangle)."""
    p = tmp_path / "m.py"
    p.write_text("def f():\n    from host.relay import relay\n"
                 "from .. import runner\n"
                 "import importlib.util\n"
                 "s = importlib.util.spec_from_file_location('x', 'tools/x.py')\n"
                 "m = importlib.import_module('host.fleet.' + 'x')\n")
    found = imports_of("sim_harness.studies.m", p)
    assert (2, "host.relay.relay", "from host.relay import relay") in found
    assert (3, "sim_harness.runner", "from .. import runner") in found
    assert any(t == "?by-path" and line == 5 for line, t, _ in found)
    assert any(t == "host.fleet" and line == 6 for line, t, _ in found)


def counts_between_packages():
    """{(from package, to package): import statements}, for the note and README (a statement
    importing three names of one package counts once)."""
    seen = set()
    for src, line, target, _ in ARROWS:
        a, b = package_of(src), package_of(target)
        if b and a != b:
            seen.add((a, b, src, line))
    c = {}
    for a, b, _, _ in seen:
        c[(a, b)] = c.get((a, b), 0) + 1
    return c


def test_a_study_runs_with_nothing_of_the_lab_loaded(tmp_path):
    """`import sim_harness` and a small Monte Carlo study: no module of host, firmware or tools
    is loaded, by import or by path."""
    code = (
        "import sys\n"
        "from sim_harness.studies import montecarlo\n"
        "sc = montecarlo.study_scenario()\n"
        "rep, rows = montecarlo.run_study(sc, 2, seed=5, workers=0, progress=False)\n"
        "assert len(rows) == 2, rows\n"
        "root = %r\n"
        "lab = sorted(n for n, m in list(sys.modules.items())\n"
        "             if (getattr(m, '__file__', None) or '').startswith(tuple(\n"
        "                 root + '/' + d + '/' for d in ('host', 'firmware', 'tools'))))\n"
        "print('LAB', lab)\n" % str(ROOT))
    r = subprocess.run([sys.executable, "-c", code], cwd=str(tmp_path), capture_output=True,
                       text=True, timeout=300, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 0, r.stderr[-2000:]
    assert "LAB []" in r.stdout, r.stdout




def test_every_package_is_in_the_install_list():
    """pyproject.toml lists the packages by name: one left out is missing from a wheel (and from
    a non-editable install), though every test passes in the checkout."""
    import tomllib
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    on_disk = {n for n in MODULES if is_package(n)}
    assert on_disk - listed == set(), "pyproject.toml [tool.setuptools] packages lacks these"


if __name__ == "__main__":  # python tests/test_layers.py: the imports between packages
    for (a, b), n in sorted(counts_between_packages().items()):
        print("%-12s -> %-12s %3d" % (a, b, n))
