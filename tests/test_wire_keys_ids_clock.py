"""CPython-only checks of the wire format against independent references: the HMAC against the
standard library at every key length around SHA-256's 64-byte block, the host ids against
docs/WIRE.md's Ids table read as text, and a host tool's first sequence number against the
wall clock. Each kills mutants that tools/mutation.sh --scope wire found alive
(docs/MUTATION.md)."""
import hashlib
import hmac
import pathlib
import re
import time

from shared_algo import wire

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_hmac_is_rfc_2104_at_every_key_length_around_the_block():
    # a key longer than the 64-byte block is hashed first, one of 64 bytes or less is not
    for n in list(range(0, 70)) + [127, 128, 129, 131]:
        key = bytes((7 * i + n) & 255 for i in range(n))
        for msg in (b"", b"RP", bytes(range(200))):
            assert wire.hmac_sha256(key, msg) == hmac.new(key, msg, hashlib.sha256).digest(), (n, msg[:4])


def test_host_ids_are_the_ones_docs_wire_md_gives_each_tool():
    text = (ROOT / "docs" / "WIRE.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("| `240`..`254` |"))
    named = {}
    for m in re.finditer(r"\(`wire\.(\w+)`\)", row):  # each name, with the id written before it
        named[m.group(1)] = int(re.findall(r"`(\d+)`", row[:m.start()])[-1])
    named["HOST_LAST"] = int(re.search(r"`wire\.HOST_LAST` = (\d+)", row).group(1))
    assert named == {"HOST": 240, "HOST_CLI": 241, "HOST_TEST": 242, "HOST_LAST": 254}, row
    for name, i in named.items():
        assert getattr(wire, name) == i, name
    # one id per tool: two tools on one id would make the robot drop the one numbering behind
    assert len({wire.HOST, wire.HOST_CLI, wire.HOST_TEST}) == 3


def test_a_host_tool_numbers_from_the_wall_clock_in_microseconds():
    before = time.time()
    us = wire.clock_us()
    first = wire.Sender(bytes(range(1, 33)), wire.HOST_CLI).ack(3, 0, 0)
    after = time.time()
    # within 5 s: a wall clock stepped meanwhile (NTP) does not fail it; a clock in another
    # unit, or microseconds off by a thousandth (20 days), does
    assert before * 1e6 - 5e6 <= us <= after * 1e6 + 5e6, (before, us, after)
    seq = int.from_bytes(bytes(first[22:30]), "little")
    assert before * 1e6 - 5e6 <= seq <= after * 1e6 + 5e6, (before, seq, after)
