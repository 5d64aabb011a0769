"""CPython-only wire tests: the HMAC against the standard library, hypothesis fuzzing of the
decoder (random bytes, signed random payloads, bit flips, truncations), the replay window
against a reference model, and the source of the bad-packet corpus that tests/algo/test_wire_corpus.py
replays on both interpreters. `python tests/test_wire_fuzz.py --write` puts the corpus and the
example packets into docs/WIRE.md."""
import binascii
import hashlib
import hmac
import importlib.util
import os
import pathlib
import struct
import subprocess
import sys

import pytest
from hypothesis import given, settings, strategies as st

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "algo")]  # also when run as a script
import test_wire as tw  # noqa: E402  tests/algo/test_wire.py
from shared_algo import wire  # noqa: E402
KEY, R = tw.KEY, tw.R
OTHER_KEY = bytes(range(2, 34))
FUZZ = settings(max_examples=1000, deadline=None, derandomize=True)
NAN, INF = float("nan"), float("inf")


def forge(mtype, dest, seq, payload, key=KEY, sender=wire.HOST, version=wire.VERSION, to=tw.R_NONCE,
          frm=tw.H_NONCE):
    """A packet built by hand, not by Sender, signed with any key."""
    msg = struct.pack("<BBBBBB8s8sQH", 0x52, 0x50, version, mtype, sender, dest, to, frm, seq,
                      len(payload)) + payload
    return msg + hmac.new(key, msg, hashlib.sha256).digest()[:16]


def forge_v1(mtype, dest, seq, payload):
    """A packet of wire version 1 (12-byte header, 32-bit numbers), as older firmware sent."""
    msg = struct.pack("<BBBBBBIH", 0x52, 0x50, 1, mtype, wire.HOST, dest, seq, len(payload)) + payload
    return msg + hmac.new(KEY, msg, hashlib.sha256).digest()[:16]


def flip(pkt, i, bit=0):
    b = bytearray(pkt)
    b[i] ^= 1 << bit
    return bytes(b)


def make_corpus():
    """(name, reason, packet) for robot R (nonce R_NONCE), in the order one Receiver decodes
    them (reason None: accepted). The last entries exercise the nonce and replay rules."""
    tx = wire.Sender(KEY, wire.HOST, 0, tw.H_NONCE)
    tx.bind(R, tw.R_NONCE)

    def vel(seq, dest=R):
        return bytes(tx.velocity(dest, 0.1, 0.2, 0.3, 0.4, seq=seq))

    def cmd_to(op, seq, to=tw.R_NONCE):
        return forge(wire.COMMAND, R, seq, struct.pack("<HB", 1, op), to=to)

    good = vel(100)
    pay = good[32:48]
    head = struct.pack("<d8fB", 0, 0, 0, 0, 0, 0, 0, 0, 0, 9)
    earlier = bytes.fromhex("c1c2c3c4c5c6c7c8")  # robot 3's nonce at an earlier boot

    def cmd(payload):
        return forge(wire.COMMAND, R, 101, payload)

    return [
        ("empty", "short", b""),
        ("3 bytes", "short", good[:3]),
        ("header only", "short", good[:32]),
        ("47 bytes", "short", good[:47]),
        ("truncated by one", "short", good[:-1]),
        ("trailing byte", "long", good + b"\x00"),
        ("length field one short", "long", good[:30] + b"\x0f\x00" + good[32:]),
        ("bytes XP instead of RP", "magic", b"XP" + good[2:]),
        ("version 1, the old format (a v1 velocity)", "version",
         forge_v1(wire.VELOCITY, R, 101, pay)),
        ("version 1 measurement", "version", forge_v1(wire.MEASUREMENT, R, 101, bytes(41))),
        ("version 2, the format before the config digest (a v2 velocity)", "version",
         forge(wire.VELOCITY, R, 101, pay, version=2)),
        ("version byte 4", "version", forge(wire.VELOCITY, R, 101, pay, version=4)),
        ("version byte 0", "version", forge(wire.VELOCITY, R, 101, pay, version=0)),
        ("message type 0", "type", forge(0, R, 101, b"")),
        ("message type 6", "type", forge(6, R, 101, b"abc")),
        ("message type 255", "type", forge(255, R, 101, b"abc")),
        ("wrong robot id", "not_for_me", vel(101, R + 1)),
        ("addressed to the host", "not_for_me", bytes(tx.ack(wire.HOST, 1, 0, seq=101))),
        ("from robot 4, not a host", "sender", forge(wire.VELOCITY, R, 101, pay, sender=4)),
        ("from id 239, not a host", "sender", forge(wire.VELOCITY, R, 101, pay, sender=239)),
        ("from id 255, not a host", "sender", forge(wire.VELOCITY, R, 101, pay, sender=255)),
        ("payload bit flip", "tag", flip(good, 33)),
        ("seq bit flip", "tag", flip(good, 22)),
        ("to_nonce bit flip", "tag", flip(good, 6)),
        ("bit flip in the tag", "tag", flip(good, 63, 7)),
        ("all-zero tag", "tag", good[:48] + bytes(16)),
        ("signed with the zero key", "tag", forge(wire.VELOCITY, R, 101, pay, key=bytes(32))),
        ("signed with another key", "tag", forge(wire.VELOCITY, R, 101, pay, key=OTHER_KEY)),
        ("bound to an earlier boot's nonce (a capture)", "nonce",
         forge(wire.VELOCITY, R, 101, pay, to=earlier)),
        ("to_nonce zeros (a host that does not know the nonce yet)", "nonce",
         forge(wire.VELOCITY, R, 101, pay, to=bytes(8))),
        ("arm bound to an earlier boot", "nonce", cmd_to(wire.ARM, 101, earlier)),
        ("velocity of 15 bytes", "length", forge(wire.VELOCITY, R, 101, pay[:15])),
        ("measurement shorter than n_obs says", "length",
         forge(wire.MEASUREMENT, R, 101, head + bytes(64))),
        ("arm with an argument", "length", cmd(b"\x01\x00\x01\x00")),
        ("set_goal short", "length", cmd(b"\x01\x00\x07" + bytes(7))),
        ("set_controller without its id", "length", cmd(b"\x01\x00\x09")),
        ("set_gains count 2, one pair", "length", cmd(b"\x01\x00\x08\x02" + bytes(5))),
        ("telemetry of 51 bytes", "length", forge(wire.TELEMETRY, R, 101, bytes(51))),
        ("ack of 2 bytes", "length", forge(wire.ACK, R, 101, b"\x01\x00")),
        ("n_obs 9", "value", forge(wire.MEASUREMENT, R, 101, head + bytes(72))),
        ("velocity nan", "value", forge(wire.VELOCITY, R, 101, struct.pack("<4f", NAN, 0, 0, 0))),
        ("velocity -inf", "value", forge(wire.VELOCITY, R, 101, struct.pack("<4f", 0, 0, 0, -INF))),
        ("measurement t inf", "value", forge(wire.MEASUREMENT, R, 101,
                                             struct.pack("<d8fB", INF, *[0] * 9))),
        ("obstacle nan", "value", forge(wire.MEASUREMENT, R, 101,
                                        struct.pack("<d8fB2f", *[0] * 9 + [1, 0, NAN]))),
        ("unknown op 11", "value", cmd(b"\x01\x00\x0b")),
        ("set_trajectory of 14 bytes", "length", cmd(b"\x01\x00\x0a" + bytes(11))),
        ("set_trajectory with no waypoint of 2", "value", cmd(b"\x01\x00\x0a" + struct.pack("<BBd", 0, 2, 0))),
        ("set_trajectory of 17 waypoints", "value",
         cmd(b"\x01\x00\x0a" + struct.pack("<BBd", 0, 17, 0) + bytes(28))),
        ("set_trajectory waypoints past its total", "value",
         cmd(b"\x01\x00\x0a" + struct.pack("<BBd", 1, 1, 0) + bytes(28))),
        ("set_trajectory t0 inf", "value", cmd(b"\x01\x00\x0a" + struct.pack("<BBd", 0, 1, INF) + bytes(28))),
        ("set_trajectory waypoint nan", "value",
         cmd(b"\x01\x00\x0a" + struct.pack("<BBd7f", 0, 1, 0, 0, 0, 0, NAN, 0, 0, 0))),
        ("op 0", "value", cmd(b"\x01\x00\x00")),
        ("goal nan", "value", cmd(b"\x01\x00\x07" + struct.pack("<2f", 0, NAN))),
        ("no gains", "value", cmd(b"\x01\x00\x08\x00")),
        ("gain id 6", "value", cmd(b"\x01\x00\x08\x01\x06" + bytes(4))),
        ("gain k1 twice", "value", cmd(b"\x01\x00\x08\x02" + bytes(10))),
        ("state 6", "value", forge(wire.TELEMETRY, R, 101, b"\x06" + bytes(51))),
        ("mode 2", "value", forge(wire.TELEMETRY, R, 101, b"\x00\x02" + bytes(50))),
        ("ack result 4", "value", forge(wire.ACK, R, 101, b"\x01\x00\x04")),
        ("first, opens the stream", None, vel(98)),
        ("one skipped", None, good),
        ("the same packet again", "replayed", good),
        ("the first packet again", "replayed", vel(98)),
        ("the skipped one, late", "out_of_order", vel(99)),
        ("32 behind the newest", "stale", vel(100 - wire.WINDOW)),
        ("numbered 0", "stale", vel(0)),
        ("a stop bound to an earlier boot, taken unchecked", None, cmd_to(wire.STOP, 7, earlier)),
        ("an e-stop replayed, taken unchecked", None, cmd_to(wire.ESTOP, 100)),
        ("a ping with to_nonce zeros, taken unchecked", None, cmd_to(wire.PING, 5, bytes(8))),
        ("a stop with to_nonce zeros, newer, taken unchecked (the stream moves to it)", None,
         cmd_to(wire.STOP, 101, bytes(8))),
        ("an arm replayed", "replayed", cmd_to(wire.ARM, 100)),
        ("an arm bound and newer, but behind the stop", "out_of_order", cmd_to(wire.ARM, 99)),
        ("2^31 ahead (v1 called that older), a restart of the sender", None,
         vel(100 + 0x80000000)),
        ("2^31 behind the newest now", "stale", vel(101)),
    ]


def block(tag, entries):
    """A ```tag block for docs/WIRE.md: "head: hex" lines, the hex wrapped at 96 columns."""
    lines = ["```" + tag]
    for head, p in entries:
        h = binascii.hexlify(p).decode()
        first = head + ": "
        lines.append((first + h[:96 - len(first)]).rstrip())
        h = h[96 - len(first):]
        while h:
            lines.append("    " + h[:92])
            h = h[92:]
    return "\n".join(lines + ["```"])


def corpus_entries():
    return [("%s %s" % (r or "ok", n), p) for n, r, p in make_corpus()]


def test_docs_corpus_is_generated_here():
    assert list(tw.doc_block("wire-corpus")) == corpus_entries(), \
        "regenerate: python tests/test_wire_fuzz.py --write"
    doc = (ROOT / "docs" / "WIRE.md").read_text()
    assert block("wire-corpus", corpus_entries()) in doc
    assert block("wire-examples", tw.examples()) in doc


_TYPES = {"d": ("f64", 8), "f": ("f32", 4), "B": ("u8", 1), "b": ("i8", 1), "H": ("u16", 2),
          "I": ("u32", 4), "Q": ("u64", 8)}


def doc_tables():
    """{heading: [(offset, size, type, field)]}: the byte tables (offset | size | type | field)
    of docs/WIRE.md, rows with a numeric offset and size."""
    out, head, inside = {}, None, False
    for line in (ROOT / "docs" / "WIRE.md").read_text().splitlines():
        if line.startswith("#"):
            head, inside = line.lstrip("# "), False
        elif line.startswith("| offset | size | type | field |"):
            inside = True
            out[head] = []
        elif inside and line.startswith("| ") and not line.startswith("|---"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if cells[0].isdigit() and cells[1].isdigit():
                out[head].append((int(cells[0]), int(cells[1]), cells[2], cells[3]))
        elif not line.startswith("|"):
            inside = False
    return out


def layout(fmt, start):
    """[(offset, size, type)] of a struct format's fields, from offset start."""
    out, o, n = [], start, ""
    for c in fmt.lstrip("<"):
        if c.isdigit():
            n += c
            continue
        for _ in range(int(n or 1)):
            name, size = _TYPES[c]
            out.append((o, size, name))
            o += size
        n = ""
    return out


def test_docs_byte_tables_are_the_code_layouts():
    from shared_algo import wire_fmt
    t = doc_tables()
    head = [(o, n, ty) for o, n, ty, _f in t["Packet"]]
    assert head == [(0, 2, "bytes"), (2, 1, "u8"), (3, 1, "u8"), (4, 1, "u8"), (5, 1, "u8"),
                    (wire.TO_AT, 8, "bytes8"), (wire.FROM_AT, 8, "bytes8"), (wire.SEQ_AT, 8, "u64"),
                    (wire.LEN_AT, 2, "u16")] and wire.LEN_AT + 2 == wire.HEADER
    for name, fmt in (("1 MEASUREMENT", "<d8fB"), ("2 VELOCITY", "<4f"), ("3 COMMAND", "<HB"),
                      ("4 TELEMETRY", "<BB3fbIIIH3BIIQI"), ("5 ACK", "<HB")):
        rows = next(v for k, v in t.items() if k.startswith(name))
        want = layout(fmt, wire.HEADER)
        assert [(o, n, ty) for o, n, ty, _f in rows] == want, name
        assert fmt == wire_fmt._FMT[wire_fmt.TYPE_NAMES.index(name.split()[1].lower())], name
        assert want[-1][0] + want[-1][1] - wire.HEADER == wire_fmt._LEN[
            wire_fmt.TYPE_NAMES.index(name.split()[1].lower())], name
    tel = next(v for k, v in t.items() if k.startswith("4 TELEMETRY"))
    assert len(tel) == len(wire.TELEMETRY_FIELDS) + 2 + 2  # wheels: 3 rows, fw: 3 rows


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.binary(max_size=100), st.binary(max_size=300))
def test_hmac_matches_the_standard_library(key, msg):
    assert wire.hmac_sha256(key, msg) == hmac.new(key, msg, hashlib.sha256).digest()
    if len(key) == 32 and any(key):
        tx = wire.Sender(key, 1, nonce=tw.R_NONCE)
        tag = bytes(tx.raw(7, 2, msg[:200], seq=5, to=tw.H_NONCE))[-16:]
        head = struct.pack("<BBBBBB8s8sQH", 0x52, 0x50, 2, 7, 1, 2, tw.H_NONCE, tw.R_NONCE, 5,
                           len(msg[:200]))
        assert tag == hmac.new(key, head + msg[:200], hashlib.sha256).digest()[:16]


def check(rx, data):
    kind, x = rx.decode(data)
    if kind is None:
        assert x in wire.REASONS
    else:
        assert wire.MEASUREMENT <= kind <= wire.ACK
    return kind, x


@FUZZ
@given(st.binary(max_size=400))
def test_random_bytes_are_rejected(data):
    for rx in (wire.Receiver(KEY, None), wire.Receiver(KEY, R, tw.R_NONCE)):
        assert check(rx, data)[0] is None
        assert rx.rx_bad == 1 and sum(rx.counts().values()) == 1


f32s = st.floats(width=32, allow_nan=False, allow_infinity=False)
any_f32 = st.one_of(f32s, st.sampled_from([NAN, INF, -INF]))


@st.composite
def payloads(draw, floats=any_f32):
    """(type, payload): mostly well-formed, with any floats, counts and enums."""
    t = draw(st.integers(1, 5))
    if t == wire.MEASUREMENT:
        k = draw(st.integers(0, 12))
        fl = draw(st.lists(floats, min_size=8 + 2 * k, max_size=8 + 2 * k))
        p = struct.pack("<d8fB%df" % (2 * k), draw(st.floats()), *fl[:8], k, *fl[8:])
    elif t == wire.VELOCITY:
        p = struct.pack("<4f", *draw(st.lists(floats, min_size=4, max_size=4)))
    elif t == wire.COMMAND:
        op = draw(st.integers(0, 11))
        p = struct.pack("<HB", draw(st.integers(0, 65535)), op)
        if op == wire.SET_GOAL:
            p += struct.pack("<2f", draw(floats), draw(floats))
        elif op == wire.SET_CONTROLLER:
            p += bytes([draw(st.integers(0, 255))])
        elif op == wire.SET_GAINS:
            ids = draw(st.lists(st.integers(0, 7), max_size=8))
            p += bytes([len(ids)]) + b"".join(struct.pack("<Bf", i, draw(floats)) for i in ids)
    elif t == wire.TELEMETRY:
        p = struct.pack("<BB3fbIIIH3BIIQ", draw(st.integers(0, 7)), draw(st.integers(0, 2)),
                        draw(floats), draw(floats), draw(floats), draw(st.integers(-128, 127)),
                        *draw(st.lists(st.integers(0, 2**32 - 1), min_size=3, max_size=3)),
                        draw(st.integers(0, 65535)), 1, 2, 3, draw(st.integers(0, 2**32 - 1)),
                        draw(st.integers(0, 2**32 - 1)), draw(st.integers(0, 2**64 - 1)))
    else:
        p = struct.pack("<HB", draw(st.integers(0, 65535)), draw(st.integers(0, 5)))
    if draw(st.integers(0, 9)) == 0:  # now and then a bad size
        p = p[:draw(st.integers(0, len(p)))] + draw(st.binary(max_size=8))
    return t, p[:wire.MAX_PACKET - 48]


def reencode(tx, kind, x):
    if kind == wire.MEASUREMENT:
        return tx.measurement(R, x, seq=0)
    if kind == wire.VELOCITY:
        return tx.velocity(R, *x, seq=0)
    if kind == wire.COMMAND:
        return tx.command(R, *x, seq=0)
    if kind == wire.TELEMETRY:
        return tx.telemetry(R, *[x[f] for f in wire.TELEMETRY_FIELDS], seq=0)
    return tx.ack(R, *x, seq=0)


@FUZZ
@given(payloads())
def test_signed_payloads_never_raise_and_round_trip(tp):
    # what a key holder (or a buggy relay) could send: the tag is good, the payload anything
    t, p = tp
    tx = wire.Sender(KEY, wire.HOST, nonce=tw.H_NONCE)
    tx.bind(R, tw.R_NONCE)
    pkt = bytes(tx.raw(t, R, p, seq=0))
    kind, x = check(wire.Receiver(KEY, R, tw.R_NONCE), pkt)
    if kind is None:
        assert x in ("length", "value")
        return
    again = bytes(reencode(tx, kind, x))
    if not (kind == wire.COMMAND and x[1] == wire.SET_GAINS):  # gains are re-sent in id order
        assert again == pkt
    assert wire.Receiver(KEY, R, tw.R_NONCE).decode(again)[1] == x or kind == wire.MEASUREMENT


@FUZZ
@given(payloads(floats=f32s), st.data())
def test_any_bit_flip_or_truncation_is_rejected(tp, data):
    t, p = tp
    pkt = bytes(wire.Sender(KEY, wire.HOST).raw(t, R, p, seq=7, to=tw.R_NONCE))
    i = data.draw(st.integers(0, len(pkt) - 1))
    flipped = flip(pkt, i, data.draw(st.integers(0, 7)))
    kind, x = check(wire.Receiver(KEY, R, tw.R_NONCE), flipped)
    assert kind is None and x != "value" and x != "length", (i, x)
    cut = data.draw(st.integers(0, len(pkt) - 1))
    assert wire.Receiver(KEY, R, tw.R_NONCE).decode(pkt[:cut]) == (None, "short")
    extra = data.draw(st.binary(min_size=1, max_size=300))
    assert wire.Receiver(KEY, R, tw.R_NONCE).decode(pkt + extra) == (None, "long")


def model(seen, floor, seq):
    """Reference replay rule: `seen` is the set of accepted numbers of one stream, `floor` the
    number it was last opened at (None: not yet). Returns (reason or None, new floor)."""
    if not seen:
        return None, seq
    newest = max(seen)
    if seq in seen or seq < floor:
        return ("replayed" if seq > newest - wire.WINDOW else "stale"), floor
    if seq > newest:
        return None, (seq if seq - newest >= wire.WINDOW else floor)  # far ahead: opens afresh
    if seq <= newest - wire.WINDOW:
        return "stale", floor
    return "out_of_order", floor


@FUZZ
@given(st.lists(st.integers(0, 80), min_size=1, max_size=40),
       st.one_of(st.integers(0, 2**33), st.integers(2**64 - 2**33, 2**64 - 81)))
def test_replay_window_matches_the_model(steps, base):
    # seqs near each other, shifted by `base`: near 0, across 2^31 and 2^32 (where the 32-bit
    # numbers of wire v1 wrapped), and at the top of the 64-bit space
    tx = wire.Sender(KEY, wire.HOST, nonce=tw.H_NONCE)
    tx.bind(R, tw.R_NONCE)
    rx = wire.Receiver(KEY, R, tw.R_NONCE)
    seen, floor, opened = set(), None, []
    for s in steps:
        want, new_floor = model(seen, floor, s)
        got = rx.decode(tx.telemetry(R, *tw.TELE, seq=base + s))
        assert got[1] == want if want else got[0] == wire.TELEMETRY, (s, sorted(seen), got)
        if want is None:
            seen.add(s)
            if new_floor != floor:
                opened.append(new_floor)
            floor = new_floor
    # the gaps inside each stretch between openings; the jumps between stretches are restarts
    bounds = opened + [max(seen) + 1]
    gaps = 0
    for lo, hi in zip(bounds, bounds[1:]):
        inside = [x for x in seen if lo <= x < hi]
        gaps += max(inside) - lo + 1 - len(inside)
    assert rx.missed == gaps and rx.rx_ok == len(seen) and rx.restarts == len(opened) - 1
    assert rx.newest(wire.HOST) == base + max(seen)


def raises(fn, *args):
    try:
        fn(*args)
    except ValueError:
        return True
    return False


def test_bad_keys_and_arguments_raise():
    for k in (bytes(32), KEY[:31], KEY + b"x"):  # zero key: not configured
        assert raises(wire.Sender, k, 0) and raises(wire.Receiver, k, 0, tw.R_NONCE)
    for n in (None, bytes(8), tw.R_NONCE[:7], tw.R_NONCE + b"x"):  # an id needs its nonce
        assert raises(wire.Receiver, KEY, R, n)
        assert n is None or raises(wire.Sender, KEY, R, 1, n)
    tx = wire.Sender(KEY, wire.HOST)
    assert raises(tx.bind, R, b"short") and raises(tx.velocity, R, 0, 0, 0, 0, None, b"short")
    assert raises(tx.ack, R, 1, 0, -1) and raises(tx.ack, R, 1, 0, 2**64)
    m = tw.meas(2)
    m.n_obs = 9
    assert raises(tx.measurement, R, m)
    assert raises(tx.command, R, 1, wire.SET_GAINS, {"kp": 1.0})
    assert raises(tx.command, R, 1, wire.SET_GAINS, {})
    assert raises(tx.command, R, 1, 0) and raises(tx.command, R, 1, 11)
    w = (0.0,) * 7
    assert raises(tx.command, R, 1, wire.SET_TRAJECTORY, (0, 7, 0.0, [w] * 7))  # 6 a packet
    assert raises(tx.command, R, 1, wire.SET_TRAJECTORY, (0, 17, 0.0, [w]))  # 16 in all
    assert raises(tx.command, R, 1, wire.SET_TRAJECTORY, (1, 1, 0.0, [w]))  # past its total
    assert raises(tx.raw, 1, R, bytes(209))


def test_header_and_sizes():
    tx = wire.Sender(KEY, wire.HOST, nonce=tw.H_NONCE)
    tx.bind(R, tw.R_NONCE)
    p = bytes(tx.velocity(R, 1.0, 2.0, 3.0, 4.0, seq=0x0102030405060708))
    assert p[:32] == (b"RP\x03\x02\xf0\x03" + tw.R_NONCE + tw.H_NONCE +
                      b"\x08\x07\x06\x05\x04\x03\x02\x01\x10\x00") and len(p) == 64
    assert (wire.TO_AT, wire.FROM_AT, wire.SEQ_AT, wire.LEN_AT, wire.HEADER) == (6, 14, 22, 30, 32)
    assert p[48:] == wire.hmac_sha256(KEY, p[:48])[:16]
    for k in range(9):
        assert len(tx.measurement(R, tw.meas(k))) == 89 + 8 * k
    for op in range(1, 7):
        assert len(tx.command(R, 1, op)) == 51
    assert len(tx.command(R, 1, wire.SET_GOAL, (0.0, 0.0))) == 59
    assert len(tx.command(R, 1, wire.SET_CONTROLLER, 1)) == 52
    assert len(tx.command(R, 1, wire.SET_GAINS, dict.fromkeys(wire.GAIN_NAMES, 1.0))) == 82
    assert len(tx.telemetry(0, *tw.TELE)) == 100 and len(tx.ack(0, 1, 0)) == 51
    assert len(tx.raw(1, R, bytes(208))) == wire.MAX_PACKET


def test_rejects_leave_the_window_alone():
    tx = wire.Sender(KEY, wire.HOST)
    tx.bind(R, tw.R_NONCE)
    rx = wire.Receiver(KEY, R, tw.R_NONCE)
    assert rx.decode(tx.velocity(R, 0, 0, 0, 0, seq=10))[0] == wire.VELOCITY
    bad = bytearray(tx.velocity(R, 0, 0, 0, 0, seq=500))
    bad[40] ^= 1
    assert rx.decode(bad) == (None, "tag")
    assert rx.decode(tx.velocity(R, float("nan"), 0, 0, 0, seq=40)) == (None, "value")
    assert rx.decode(tx.velocity(R, 0, 0, 0, 0, seq=41, to=bytes(8))) == (None, "nonce")
    # taken unchecked (no nonce), but behind the newest: it moves nothing either
    assert rx.decode(tx.command(R, 1, wire.STOP, seq=5, to=bytes(8)))[0] == wire.COMMAND
    assert rx.decode(tx.velocity(R, 0, 0, 0, 0, seq=11))[0] == wire.VELOCITY
    assert rx.missed == 0 and rx.seq == 11


@pytest.mark.parametrize("form", ["mpy", "source"])
def test_imports_and_decodes_under_micropython_with_15_percent_to_spare(form, tmp_path, micropython):
    # as `pack deploy --mpy` leaves a robot, at 85 % of the 64 KB test heap; compiled from source
    # on the robot (a toggle robot deployed without --mpy), at 85 % of the robot's 110 KB
    from host.fleet.firmware import ROBOT_HEAP
    exe = micropython
    code = ("from shared_algo import wire\nfrom shared_algo.sensing import Measurement\n"
            "k = bytes(range(1, 33))\nm = Measurement()\n"
            "n = wire.new_nonce()\ntx = wire.Sender(k, wire.HOST)\ntx.bind(3, n)\n"
            "p = tx.measurement(3, m)\n"
            "assert wire.Receiver(k, 3, n).decode(p, m) == (wire.MEASUREMENT, m)\nprint('ok')")
    if form == "mpy":
        spec = importlib.util.spec_from_file_location("mpt", ROOT / "tools" / "micropython_tests.py")
        mpt = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mpt)
        path, heap_kb = mpt.compile_shared_algo(tmp_path), int(mpt.TEST_HEAP_KB * mpt.MARGIN)
    else:
        path, heap_kb = ROOT, int(int(ROBOT_HEAP.rstrip("K")) * 0.85)
    r = subprocess.run([exe, "-X", "heapsize=%dK" % heap_kb, "-c", code], cwd=str(path),
                       capture_output=True, text=True, timeout=60,
                       env=dict(os.environ, MICROPYPATH=str(path)))
    assert r.stdout.strip() == "ok", (form, heap_kb, r.stdout + r.stderr)


def write_docs():
    """Rewrite the two blocks of docs/WIRE.md from the code."""
    path = ROOT / "docs" / "WIRE.md"
    doc = path.read_text()
    for tag, entries in (("wire-examples", tw.examples()), ("wire-corpus", corpus_entries())):
        a = doc.index("```" + tag + "\n")
        b = doc.index("```\n", a + 3) + 3
        doc = doc[:a] + block(tag, entries) + doc[b:]
    path.write_text(doc)


if __name__ == "__main__":  # prints the blocks; --write puts them into docs/WIRE.md
    if "--write" in sys.argv:
        write_docs()
    else:
        print(block("wire-examples", tw.examples()))
        print()
        print(block("wire-corpus", corpus_entries()))
