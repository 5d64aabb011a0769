"""The real NatNet captures in tests/data/natnet are what their README says they are: every
file's sha256 is the one recorded there (copied byte for byte from upstream), each source's
licence sits beside its files, and the tests find the copy in the repository by default."""
import hashlib
import pathlib
import re

from natnet_testdata import VENDORED, natnet_testdata


def test_every_capture_is_byte_for_byte_the_recorded_one():
    listed = dict((name, digest) for digest, name in re.findall(
        r"^([0-9a-f]{64})  (\S+)$", (VENDORED / "README.md").read_text(encoding="utf-8"), re.M))
    present = {p.relative_to(VENDORED).as_posix() for p in VENDORED.rglob("*") if p.is_file()
               and p.name not in ("README.md", "LICENSE", ".gitattributes")}
    assert present == set(listed) and len(listed) == 20
    for name, digest in listed.items():
        assert hashlib.sha256((VENDORED / name).read_bytes()).hexdigest() == digest, name


def test_each_source_keeps_its_licence_beside_its_files():
    bsd = (VENDORED / "motive-2.1-natnet-3.0" / "LICENSE").read_text(encoding="utf-8")
    mit = (VENDORED / "motive-1.x-natnet-2.x" / "LICENSE").read_text(encoding="utf-8")
    assert bsd.startswith("BSD 3-Clause License") and "Copyright (c) 2017, Matthew Edwards" in bsd
    assert mit.startswith("MIT License") and "Copyright (c) 2016 Jørgen Nordmoen" in mit


def test_the_copy_in_the_repository_is_used_by_default(monkeypatch):
    monkeypatch.delenv("PACK_TESTDATA", raising=False)
    root = pathlib.Path(__file__).resolve().parents[1]
    assert natnet_testdata() == VENDORED == root / "tests" / "data" / "natnet"


def test_pack_testdata_still_overrides(monkeypatch, tmp_path):
    for d in ("motive-2.1-natnet-3.0", "motive-1.x-natnet-2.x"):
        (tmp_path / "natnet" / d).mkdir(parents=True)
    monkeypatch.setenv("PACK_TESTDATA", str(tmp_path))
    assert natnet_testdata() == tmp_path / "natnet"
    monkeypatch.setenv("PACK_TESTDATA", str(tmp_path / "natnet"))
    assert natnet_testdata() == tmp_path / "natnet"
