"""tools/mutation.sh's configuration against the tree, without cosmic-ray (which only the
`mutation` extra installs) and without running a mutant (docs/MUTATION.md): every scope's
modules, named functions and test files exist; every entry of tools/mutation_equivalent.txt
still names a line of its module (else it silently stops matching); the copy it mutates is
the working tree as it is; and the filter that keeps mutants to a scope's functions."""
import importlib.util
import pathlib
import subprocess

ROOT = pathlib.Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("mutation_tool", ROOT / "tools" / "mutation.py")
mt = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(mt)


def test_every_scope_names_what_exists():
    assert set(mt.ALL_ORDER) == set(mt.SCOPES)
    for name, sc in mt.SCOPES.items():
        for module, names in sc["mutate"].items():
            src = (ROOT / module).read_text()
            known = set(q for _, _, q in mt.names_by_line(src))
            missing = [n for n in names or () if n not in known]
            assert not missing, "scope %s: %s has no %s" % (name, module, ", ".join(missing))
        command, files, mods = mt.test_command(name, ROOT, "python")
        assert files, name
        assert all((ROOT / "tests" / "algo" / (m + ".py")).exists() for m in mods), name
        assert "-p no:randomly" in command and " -x " in command


def test_every_equivalent_entry_names_a_line_of_its_module():
    entries = mt.read_equivalents()
    assert entries
    scoped = set(m for sc in mt.SCOPES.values() for m in sc["mutate"])
    for e in entries:
        assert e["module"] in scoped, e
        assert e["operator"] in mt.OPERATORS, e
        assert e["before"] != e["after"], e
        lines = [mt._norm(x) for x in (ROOT / e["module"]).read_text().splitlines()]
        assert e["before"] in lines, "tools/mutation_equivalent.txt:%d: no line %r in %s" % (
            e["line"], e["before"], e["module"])
        assert e["reason"] and e["kind"] in ("equivalent", "harmless"), e


def test_the_copy_is_the_working_tree_with_uncommitted_files(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    git = ["git", "-C", str(src), "-c", "user.email=t@example.invalid", "-c", "user.name=t"]
    subprocess.run(git[:3] + ["init", "-q"], check=True)
    (src / ".gitignore").write_text("out/\n")
    (src / "kept.py").write_text("committed = 1\n")
    (src / "gone.py").write_text("deleted = 1\n")
    subprocess.run(git + ["add", "."], check=True)
    subprocess.run(git + ["commit", "-q", "-m", "x"], check=True)
    (src / "kept.py").write_text("committed = 2  # changed, not committed\n")
    (src / "new.py").write_text("untracked = 1\n")
    (src / "gone.py").unlink()
    (src / "out").mkdir()
    (src / "out" / "ignored.txt").write_text("x")
    dest = tmp_path / "dest"
    mt.copy_tree(src, dest)
    assert (dest / "kept.py").read_text() == "committed = 2  # changed, not committed\n"
    assert (dest / "new.py").exists() and not (dest / "gone.py").exists()
    assert not (dest / "out").exists()


def test_mutants_are_kept_to_the_named_functions():
    src = ("LIMIT = 250\n"
           "def check(x):\n"
           "    if x > LIMIT:\n"
           "        return 1\n"
           "    return x - 1\n"
           "class Robot:\n"
           "    def halt(self):\n"
           "        def inner():\n"
           "            return 2\n"
           "        return 0\n")
    table = mt.names_by_line(src)
    assert [mt.where(table, n) for n in range(1, 11)] == [
        "LIMIT", "check", "check", "check", "check", "Robot", "Robot.halt", "Robot.halt.inner",
        "Robot.halt.inner", "Robot.halt"]
    assert mt.in_scope("Robot.halt.inner", ["Robot.halt"]) and mt.in_scope("Robot.halt", ["Robot"])
    assert not mt.in_scope("check", ["Robot.halt"]) and not mt.in_scope("Robot.halt", ["Robot.hal"])
    assert mt.in_scope(None, None) and not mt.in_scope(None, ["LIMIT"])  # module level: by name
