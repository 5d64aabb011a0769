"""docs/WIRE.md's layout tables, read as text, against the code: every field of every message at
the offset, of the size and type the page gives, both ways. What the encoder (shared_algo.wire)
writes is read back at the documented offsets with the documented types; a packet put together
from the tables alone (struct at those offsets, the tag by the page's HMAC recipe) is what the
decoder must take, field for field. Nothing here comes from the code's own layout constants, so
a field moved in the code, or in the page, fails here."""
import hashlib
import pathlib
import re
import struct

import pytest

from shared_algo import wire
from shared_algo.sensing import Measurement

DOC = pathlib.Path(__file__).resolve().parents[1] / "docs" / "WIRE.md"
KEY = bytes(range(1, 33))
ROBOT_NONCE = bytes(range(0xA1, 0xA9))
HOST_NONCE = bytes(range(0xB1, 0xB9))
TYPES = {"u8": "B", "i8": "b", "u16": "H", "u32": "I", "u64": "Q", "f32": "f", "f64": "d",
         "bytes8": "8s"}  # and "bytes": raw, as many as the size column says


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


# -- the page, read as text ----------------------------------------------------------------------
def section(title):
    """The text of the section whose heading starts with `title` (up to the next heading)."""
    text = DOC.read_text()
    m = re.search(r"^#+ %s[^\n]*\n(.*?)(?=^#+ )" % re.escape(title), text, re.S | re.M)
    assert m, "docs/WIRE.md has no section %r" % title
    return m.group(1)


def tables(text):
    """Every markdown table in text: [[{column: cell}, ...], ...]."""
    out, rows, head = [], None, None
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if head is None:
                head, rows = [c.lower() for c in cells], []
            elif not all(set(c) <= set("-: ") for c in cells):
                rows.append(dict(zip(head, cells)))
        elif head is not None:
            out.append(rows)
            head = None
    return out


def layout(title, op=None):
    """The offset/size/type/field table of a section (op: only the Arguments rows of that op)."""
    for rows in tables(section(title)):
        if rows and {"offset", "size", "type", "field"} <= set(rows[0]):
            if ("op" in rows[0]) == (op is not None):
                return [r for r in rows if op is None or r["op"] == op]
    raise AssertionError("docs/WIRE.md, %s: no layout table" % title)


def value(expr, **var):
    """An offset or a size as the page writes it: integers, + and -, a number before a name
    multiplying it ('8k', '5 count'); names: L, k, i, count."""
    e = re.sub(r"(\d)\s*([A-Za-z_])", r"\1*\2", expr)
    assert re.fullmatch(r"[0-9+\-* ]*(?:(?:L|k|i|count)[0-9+\-* ]*)*", e), "not an offset or size: %r" % expr
    return eval(e, {"__builtins__": {}}, var)  # noqa: S307  (checked above: digits, + - *, L k i count)


def fields(rows, **var):
    """[(offset, size, type, field text)] of a table, its repeated rows (k, i) unrolled for the
    counts given (n_obs=, count=; '[j]' in their field text), sorted by offset; every size
    checked against its type's."""
    out = []
    for r in rows:
        counter = "k" if re.search(r"\dk\b", r["offset"]) else "i" if re.search(r"\di\b", r["offset"]) else None
        for j in range(var.get({"k": "n_obs", "i": "count"}[counter], 0) if counter else 1):
            at = value(r["offset"], L=var.get("L", 0), k=j, i=j)
            size = value(r["size"], L=var.get("L", 0))
            if r["type"] in TYPES:
                assert struct.calcsize("<" + TYPES[r["type"]]) == size, r
            else:
                assert r["type"] in ("bytes", ""), "docs/WIRE.md: unknown type %r" % r["type"]
            text = re.sub(r"\[k\]|\bi\b", "[%d]" % j, r["field"]) if counter else r["field"]
            out.append((at, size, r["type"], text))
    out.sort()
    return out


def contiguous(flds, start, end):
    at = start
    for o, size, _t, name in flds:
        assert o == at, "docs/WIRE.md: %s at %d, expected %d (a gap or an overlap)" % (name, o, at)
        at += size
    assert at == end, (at, end)


def read(pkt, o, size, typ):
    if typ == "bytes":
        return bytes(pkt[o:o + size])
    return struct.unpack_from("<" + TYPES[typ], pkt, o)[0]


def write(buf, o, size, typ, v):
    if typ == "bytes":
        assert len(v) == size
        buf[o:o + size] = v
    else:
        struct.pack_into("<" + TYPES[typ], buf, o, v)


def name_of(field):
    """The field's name: the page's first word(s), wheel 0 -> wheel[0], obs_dx[1] as it is."""
    m = re.match(r"(wheel) (\d)|(firmware version), (\w+)|([a-z_]+(?:\[\d\])?)", field)
    if m.group(1):
        return "wheel[%s]" % m.group(2)
    if m.group(3):
        return "fw_" + m.group(4)
    return m.group(5)


# -- the header and the tag, from the page --------------------------------------------------------
def header_fields(L):
    rows = layout("Packet")
    flds = fields(rows, L=L)
    contiguous(flds, 0, 48 + L)  # "A packet is 48 + L bytes"
    return {name_of(f): (o, s, t) for o, s, t, f in flds}


HEADER_NAMES = {"magic": "magic", "version": "version", "message type": "type", "sender id": "sender",
                "destination id": "dest", "to_nonce": "to", "from_nonce": "from",
                "sequence number": "seq", "payload length": "L", "payload": "payload", "tag": "tag"}


def header_name(field):
    for words, name in HEADER_NAMES.items():
        if field.startswith(words):
            return name
    raise AssertionError("docs/WIRE.md Packet: a field this test does not know: %r" % field)


def tag_by_the_recipe(key, signed):
    """The Tag section's three lines, as written there."""
    k0 = key + bytes(64 - len(key))
    inner = hashlib.sha256(bytes(b ^ 0x36 for b in k0) + signed).digest()
    return hashlib.sha256(bytes(b ^ 0x5C for b in k0) + inner).digest()[:16]


def assemble(kind, sender, dest, to, frm, seq, payload):
    """A packet from the Packet table alone: each header field at its offset, the tag last."""
    L = len(payload)
    rows = fields(layout("Packet"), L=L)
    buf = bytearray(48 + L)
    vals = {"magic": b"RP", "version": 3, "type": kind, "sender": sender, "dest": dest, "to": to,
            "from": frm, "seq": seq, "L": L}
    for o, size, typ, f in rows:
        n = header_name(f)
        if n in vals:
            write(buf, o, size, typ, vals[n])
        elif n == "payload":
            buf[o:o + size] = payload
    (o, size, _t, _f), = [r for r in rows if header_name(r[3]) == "tag"]
    buf[o:o + size] = tag_by_the_recipe(KEY, bytes(buf[:o]))
    return bytes(buf)


def payload_from_table(rows, vals, **var):
    """A payload built from a layout table and {field name: value}; checks it covers 32 .. 32+L."""
    flds = fields(rows, **var)
    L = max(o + s for o, s, _t, _f in flds) - 32
    buf = bytearray(32 + L)
    for o, size, typ, f in flds:
        write(buf, o, size, typ, vals[name_of(f)])
    return flds, bytes(buf[32:])


def check_header(pkt, kind, sender, dest, to, frm, seq, L):
    h = {header_name(f): (o, s, t) for o, s, t, f in fields(layout("Packet"), L=L)}
    want = {"magic": b"RP", "version": 3, "type": kind, "sender": sender, "dest": dest, "to": to,
            "from": frm, "seq": seq, "L": L}
    assert len(pkt) == 48 + L
    for n, v in want.items():
        assert read(pkt, *h[n]) == v, (n, read(pkt, *h[n]), v)
    o, size, _t = h["tag"]
    assert pkt[o:o + size] == tag_by_the_recipe(KEY, bytes(pkt[:o]))


def lengths():
    """The Packet section's table of types: {name: (type number, payload length text)}."""
    for rows in tables(section("Packet")):
        if rows and "payload length l" in rows[0]:
            return {r["name"]: (int(r["type"]), r["payload length l"]) for r in rows}
    raise AssertionError("no table of message types")


# -- the messages ---------------------------------------------------------------------------------
def host_to_robot():
    tx = wire.Sender(KEY, wire.HOST, 5000, HOST_NONCE)
    tx.bind(3, ROBOT_NONCE)
    return tx, wire.Receiver(KEY, 3, ROBOT_NONCE)


def robot_to_host():
    return wire.Sender(KEY, 3, 7, ROBOT_NONCE), wire.Receiver(KEY, wire.HOST, HOST_NONCE)


def measurement_values(n_obs):
    v = {"t": 1234.5678901234, "heading": f32(-2.25), "node_dx": f32(-0.15), "node_dy": f32(0.26),
         "node_z": f32(0.4125), "centre_dx": f32(-0.35), "centre_dy": f32(0.0625),
         "goal_dx": f32(1.2), "goal_dy": f32(-0.4), "n_obs": n_obs}
    for k in range(n_obs):
        v["obs_dx[%d]" % k] = f32(0.1 + 0.01 * k)
        v["obs_dy[%d]" % k] = f32(-0.2 - 0.03 * k)
    return v


@pytest.mark.parametrize("n_obs", [0, 1, 8])
def test_measurement_field_by_field(n_obs):
    kind, length = lengths()["MEASUREMENT"]
    assert length.startswith("41 + 8 n_obs")
    L = 41 + 8 * n_obs
    vals = measurement_values(n_obs)
    flds, payload = payload_from_table(layout("1 MEASUREMENT"), vals, n_obs=n_obs)
    contiguous(flds, 32, 32 + L)
    header_fields(L)
    # the encoder's bytes, read at the page's offsets
    tx, rx = host_to_robot()
    m = Measurement()
    for name, v in vals.items():
        if "[" in name:
            getattr(m, name[:6])[int(name[7])] = v
        else:
            setattr(m, name, v)
    pkt = bytes(tx.measurement(3, m, seq=5001))
    check_header(pkt, kind, wire.HOST, 3, ROBOT_NONCE, HOST_NONCE, 5001, L)
    for o, size, typ, f in flds:
        assert read(pkt, o, size, typ) == vals[name_of(f)], (f, o)
    # a packet from the page alone, taken by the decoder as those values
    got = rx.decode(assemble(kind, wire.HOST, 3, ROBOT_NONCE, HOST_NONCE, 5002, payload))
    assert got[0] == wire.MEASUREMENT, got
    d = got[1]
    for name, v in vals.items():
        have = getattr(d, name[:6])[int(name[7])] if "[" in name else getattr(d, name)
        assert have == v, (name, have, v)


def test_velocity_field_by_field():
    kind, length = lengths()["VELOCITY"]
    assert length == "16"
    vals = {"vx": f32(0.05), "vy": f32(-0.025), "wz": f32(0.375), "heading": f32(1.5)}
    flds, payload = payload_from_table(layout("2 VELOCITY"), vals)
    contiguous(flds, 32, 48)
    tx, rx = host_to_robot()
    pkt = bytes(tx.velocity(3, vals["vx"], vals["vy"], vals["wz"], vals["heading"], seq=6000))
    check_header(pkt, kind, wire.HOST, 3, ROBOT_NONCE, HOST_NONCE, 6000, 16)
    for o, size, typ, f in flds:
        assert read(pkt, o, size, typ) == vals[name_of(f)], f
    got = rx.decode(assemble(kind, wire.HOST, 3, ROBOT_NONCE, HOST_NONCE, 6001, payload))
    assert got == (wire.VELOCITY, (vals["vx"], vals["vy"], vals["wz"], vals["heading"])), got


def op_numbers():
    """The op table: {name: (op number, L text)}."""
    for rows in tables(section("3 COMMAND")):
        if rows and set(rows[0]) == {"op", "name", "argument", "l"}:
            return {r["name"]: (int(r["op"]), r["l"]) for r in rows}
    raise AssertionError("no op table")


def gain_ids():
    """'Gain ids: 0 `k1`, 1 `k2`, ...' -> {name: id}."""
    text = section("3 COMMAND")
    return {name: int(n) for n, name in re.findall(r"(\d) `(\w+)`", text.split("Gain ids:")[1].split(".")[0])}


def arg_name(field):
    """An Arguments field's name: its first word, and the pair it belongs to ('gain[1]')."""
    k = re.search(r"\[(\d)\]", field)
    w = re.match(r"\w+", field).group(0)
    return "%s[%s]" % (w, k.group(1)) if k else w


COMMANDS = [  # (op name, the argument as the Sender takes it, its fields by the Arguments table)
    ("arm", None, {}),
    ("estop", None, {}),
    ("ping", None, {}),
    ("set_goal", (1.25, -0.5), {"x": 1.25, "y": -0.5}),
    ("set_controller", 1, {"controller": 1}),
    ("set_gains", {"k1": 0.125, "v_max": 0.0625, "z_tol": 0.015625},
     {"count": 3, "gain[0]": "k1", "value[0]": 0.125, "gain[1]": "v_max", "value[1]": 0.0625,
      "gain[2]": "z_tol", "value[2]": 0.015625}),
    ("set_trajectory", (1, 3, 2.5, [(0.5, 1.0, 2.0, 0.25, 0.125, 1.5, -0.5), (1.5, 1.25, 2.0, 0.1875, 0.0, 0.0, 0.25)]),
     {"_count": 2, "first": 1, "total": 3, "t0": 2.5,
      "t[0]": 0.5, "x[0]": 1.0, "y[0]": 2.0, "z[0]": 0.25, "tilt[0]": 0.125, "tilt_dir[0]": 1.5, "yaw[0]": -0.5,
      "t[1]": 1.5, "x[1]": 1.25, "y[1]": 2.0, "z[1]": 0.1875, "tilt[1]": 0.0, "tilt_dir[1]": 0.0, "yaw[1]": 0.25}),
]


@pytest.mark.parametrize("op, arg, args", COMMANDS, ids=[c[0] for c in COMMANDS])
def test_command_field_by_field(op, arg, args):
    kind, _ = lengths()["COMMAND"]
    number, length = op_numbers()[op]
    gid = gain_ids()
    assert gid == {"k1": 0, "k2": 1, "k3": 2, "v_max": 3, "node_z": 4, "z_tol": 5}
    count = args.get("count", args.get("_count", 0))  # _count: a count no field holds (L says it)
    args = {k: v for k, v in args.items() if not k.startswith("_")}
    L = value(length, count=count)
    # cmd_id and op, then the argument's fields (the Arguments table): every byte of the payload
    head = [f for f in fields(layout("3 COMMAND"), L=L) if f[2]]
    argf = fields(layout("3 COMMAND", op), count=count) if args else []
    contiguous(sorted(head + argf), 32, 32 + L)
    assert sorted(arg_name(f) for _o, _s, _t, f in argf) == sorted(args)
    want = {"cmd_id": 4660, "op": number}
    for _o, _s, _t, f in argf:
        a = args[arg_name(f)]
        want[arg_name(f)] = gid[a] if arg_name(f).startswith("gain[") else a
    tx, rx = host_to_robot()
    pkt = bytes(tx.command(3, 4660, getattr(wire, op.upper()), arg, seq=7000))
    check_header(pkt, kind, wire.HOST, 3, ROBOT_NONCE, HOST_NONCE, 7000, L)
    buf = bytearray(32 + L)
    for o, size, typ, f in head:
        assert read(pkt, o, size, typ) == want[name_of(f)], f
        write(buf, o, size, typ, want[name_of(f)])
    for o, size, typ, f in argf:
        assert read(pkt, o, size, typ) == want[arg_name(f)], (f, read(pkt, o, size, typ))
        write(buf, o, size, typ, want[arg_name(f)])
    got = rx.decode(assemble(kind, wire.HOST, 3, ROBOT_NONCE, HOST_NONCE, 7001, bytes(buf[32:])))
    if isinstance(arg, dict):
        arg = {k: f32(v) for k, v in arg.items()}
    assert got == (wire.COMMAND, (4660, number, arg)), got


TELEMETRY = {"state": 2, "mode": 1, "wheel[0]": f32(1.5), "wheel[1]": f32(-2.25), "wheel[2]": f32(3.0),
             "toggle": -1, "packets received": 100001, "packets rejected": 7, "packets missed": 3,
             "last": 4660, "fw_major": 0, "fw_minor": 3, "fw_patch": 9, "free": 54321,
             "loop": 1234, "seen": (1 << 40) + 12345, "digest": 0xC0FFEE42}
TELEMETRY_NAMES = {"state": "state", "mode": "mode", "toggle": "toggle", "packets received": "rx",
                   "packets rejected": "rejected", "packets missed": "missed", "last": "last_ack",
                   "free": "free_heap", "loop": "loop_us", "seen": "seen", "digest": "digest"}


def telemetry_key(field):
    for words in TELEMETRY:
        if field.startswith(words.replace("[", " ").replace("]", "")) or field.startswith(words) or (
                words.startswith("fw_") and field == "firmware version, " + words[3:]):
            return words
    raise AssertionError("docs/WIRE.md TELEMETRY: a field this test does not know: %r" % field)


def test_telemetry_field_by_field():
    kind, length = lengths()["TELEMETRY"]
    assert length == "52"
    rows = layout("4 TELEMETRY")
    flds = fields(rows)
    contiguous(flds, 32, 84)
    keys = [telemetry_key(f) for _o, _s, _t, f in flds]
    assert sorted(keys) == sorted(TELEMETRY), keys  # every field, once
    tx, rx = robot_to_host()
    v = TELEMETRY
    pkt = bytes(tx.telemetry(wire.HOST, v["state"], v["mode"], (v["wheel[0]"], v["wheel[1]"], v["wheel[2]"]),
                             v["toggle"], v["packets received"], v["packets rejected"], v["packets missed"],
                             v["last"], (v["fw_major"], v["fw_minor"], v["fw_patch"]), v["free"], v["loop"],
                             v["seen"], v["digest"], seq=12, to=HOST_NONCE))
    check_header(pkt, kind, 3, wire.HOST, HOST_NONCE, ROBOT_NONCE, 12, 52)
    buf = bytearray(84)
    for (o, size, typ, f), key in zip(flds, keys):
        assert read(pkt, o, size, typ) == v[key], (f, o, read(pkt, o, size, typ), v[key])
        write(buf, o, size, typ, v[key])
    got = rx.decode(assemble(kind, 3, wire.HOST, HOST_NONCE, ROBOT_NONCE, 13, bytes(buf[32:])))
    assert got[0] == wire.TELEMETRY, got
    d = got[1]
    assert tuple(d["wheels"]) == (v["wheel[0]"], v["wheel[1]"], v["wheel[2]"])
    assert tuple(d["fw"]) == (v["fw_major"], v["fw_minor"], v["fw_patch"])
    for words, name in TELEMETRY_NAMES.items():
        assert d[name] == v[words], (name, d[name], v[words])


def test_ack_field_by_field():
    kind, length = lengths()["ACK"]
    assert length == "3"
    flds = fields(layout("5 ACK"))
    contiguous(flds, 32, 35)
    vals = {"cmd_id": 4660, "result": 1}
    tx, rx = robot_to_host()
    pkt = bytes(tx.ack(wire.HOST, 4660, 1, seq=20, to=HOST_NONCE))
    check_header(pkt, kind, 3, wire.HOST, HOST_NONCE, ROBOT_NONCE, 20, 3)
    buf = bytearray(35)
    for o, size, typ, f in flds:
        assert read(pkt, o, size, typ) == vals[name_of(f)], f
        write(buf, o, size, typ, vals[name_of(f)])
    assert rx.decode(assemble(kind, 3, wire.HOST, HOST_NONCE, ROBOT_NONCE, 21, bytes(buf[32:]))) == \
        (wire.ACK, (4660, 1))


def test_the_page_gives_every_message_type_its_number():
    # the type numbers of the Packet section, against the names the API gives them
    for name, (number, _L) in lengths().items():
        assert wire.TYPE_NAMES[number] == name.lower(), (name, number, wire.TYPE_NAMES)
