"""Malformed input never escapes as anything but NatNetError.

Random bytes, random payloads behind a valid header, every truncation of every
real packet, and bit flips / byte overwrites of real packets, parsed under
every supported NatNet version: parse_packet returns a message or raises
NatNetError; try_parse_packet never raises.
"""

import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from host import natnet as nn
from natnet_testdata import natnet_testdata


def _load():
    base = natnet_testdata()
    out = []
    for p in sorted((base / "motive-2.1-natnet-3.0").glob("*.bin")):
        out.append((p.name, p.read_bytes(), (3, 0)))
    versions = {"1.5.0": (2, 5), "1.7.2": (2, 7), "1.9.0": (2, 9)}
    for p in sorted((base / "motive-1.x-natnet-2.x").glob("*.bin")):
        out.append((p.name, p.read_bytes(), versions[p.name.split("-")[2]]))
    return out


_CACHE = []


def real_packets():
    if not _CACHE:
        _CACHE.extend(_load())
    return _CACHE


VERSIONS = list(nn.SUPPORTED_VERSIONS)
IDS = sorted(nn.MESSAGE_NAMES)
FUZZ = dict(derandomize=True, deadline=None, database=None,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def parse_only_natnet_error(data, version):
    """parse_packet must return or raise NatNetError (anything else fails the test)."""
    try:
        msg = nn.parse_packet(data, version)
    except nn.NatNetError as exc:
        text = str(exc)
        assert text and "\n" not in text and "offset" in text, text
        # the parser's own bounds checks caught it, not the last-resort conversion
        # of a stray Python exception (which would mean a missing check)
        assert "malformed (" not in text, text
        m, err = nn.try_parse_packet(data, version)
        assert m is None and isinstance(err, nn.NatNetError)
        return None
    m, err = nn.try_parse_packet(data, version)
    assert err is None
    return msg


def test_real_packets_loaded():
    assert len(real_packets()) == 18


@settings(max_examples=1000, **FUZZ)
@given(st.binary(max_size=600), st.sampled_from(VERSIONS + [None]))
def test_random_bytes(data, version):
    parse_only_natnet_error(data, version)


@settings(max_examples=2000, **FUZZ)
@given(st.sampled_from(IDS), st.binary(max_size=600), st.sampled_from(VERSIONS))
def test_random_payload_behind_a_valid_header(mid, payload, version):
    parse_only_natnet_error(struct.pack("<HH", mid, len(payload)) + payload, version)


def test_every_truncation_of_every_real_packet():
    """Cut at every offset: as received (header longer than the data), and with the
    header's length patched to the cut so the parser walks into the short payload."""
    n = 0
    for name, raw, version in real_packets():
        for cut in range(len(raw)):
            short = raw[:cut]
            with pytest.raises(nn.NatNetError):
                nn.parse_packet(short, version)
            if cut >= 4:
                patched = short[:2] + struct.pack("<H", cut - 4) + short[4:]
                parse_only_natnet_error(patched, version)
            n += 1
    assert n == sum(len(raw) for _, raw, _ in real_packets())


def test_real_packets_under_every_version():
    for name, raw, _ in real_packets():
        for version in VERSIONS:
            parse_only_natnet_error(raw, version)


@st.composite
def mutated(draw):
    name, raw, version = draw(st.sampled_from(real_packets()))
    data = bytearray(raw)
    for _ in range(draw(st.integers(1, 4))):
        pos = draw(st.integers(0, len(data) - 1))
        if draw(st.booleans()):
            data[pos] ^= 1 << draw(st.integers(0, 7))
        else:
            data[pos] = draw(st.sampled_from([0x00, 0xFF, 0x7F, 0x80, draw(st.integers(0, 255))]))
    return bytes(data), draw(st.sampled_from([version, version, *VERSIONS]))


@settings(max_examples=4000, **FUZZ)
@given(mutated())
def test_bit_flips_and_overwrites_of_real_packets(case):
    data, version = case
    parse_only_natnet_error(data, version)


@settings(max_examples=1000, **FUZZ)
@given(st.sampled_from(range(18)), st.integers(0, 2000), st.binary(min_size=1, max_size=40))
def test_real_packets_with_inserted_bytes(index, where, junk):
    name, raw, version = real_packets()[index]
    pos = 4 + where % max(1, len(raw) - 4)
    data = raw[:pos] + junk + raw[pos:]
    data = data[:2] + struct.pack("<H", min(0xFFFF, len(data) - 4)) + data[4:]
    parse_only_natnet_error(data, version)


def test_non_bytes_and_bad_versions():
    for bad in (None, 12, "text", [1, 2, 3]):
        with pytest.raises(nn.NatNetError):
            nn.parse_packet(bad, (3, 0))
    frame = next(raw for name, raw, _ in real_packets() if name == "mocapframe_packet_v3.bin")
    for bad in ((1, 0), (9, 9), "x.y", (3,), (3, 0, 0, 0, 0), object(), (True, False)):
        with pytest.raises(nn.NatNetError):
            nn.parse_packet(frame, bad)
