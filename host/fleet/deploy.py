"""`pack deploy`: the firmware, shared_algo and one robot's config + key onto a board, through
mpremote's transport; unchanged files (same SHA-256 on the board as here) are skipped; then a
self-test on the board (host/fleet/board_selftest.py).

    pack deploy --port /dev/ttyUSB0 --robot-id 0 [--port /dev/ttyUSB1 --robot-id 1 ...]
                [--mpy [--march xtensawin]] [--resume] [--timeout-s 10]

By default the board is soft-reset before (a clean heap, as mpremote does) and after (the app
starts). --resume does neither (as `mpremote resume`), e.g. for the unix port.
"""
import ast
import hashlib
import pathlib
import time

from host.fleet import firmware, home, mpy, packfile, provision
from host.fleet.board import Board
from host.fleet.errors import FleetError
from shared_algo.params import N_AGENTS

SELFTEST = pathlib.Path(__file__).with_name("board_selftest.py")


def robot_files(rid):
    """(config.json bytes, key.hex bytes, wifi password) of robot rid, from the pack home."""
    provisioned = home.home() / "pack.toml"
    if provisioned.exists():  # a robot not in the provisioned pack has no config of now
        pack = packfile.load(provisioned)
        if rid not in pack.ids():
            raise FleetError("no robot %d in the provisioned pack %s (robots %s)" % (
                rid, provisioned, " ".join(map(str, pack.ids()))),
                hint="add a [[robot]] with id = %d to the pack file and run `pack provision --pack "
                "pack.toml` again" % rid)
    d = provision.robot_dir(rid)
    cfg, key = d / "config.json", d / "key.hex"
    for p in (cfg, key):
        if not p.exists():
            raise FleetError("no %s for robot %d" % (p, rid),
                             hint="run `pack provision --pack pack.toml` with robot %d in it" % rid)
        home.check_private(p)
    if key.read_text().strip() != home.load_key().hex():
        raise FleetError("%s is not the pack key" % key, hint="run `pack provision` again")
    import json
    password = json.loads(cfg.read_text()).get("wifi_password") or None
    return cfg.read_bytes(), key.read_bytes(), password


def plan(platform, board_mpy, use_mpy, march, port):
    """[(board path, bytes, counterpart to remove)] in upload order."""
    items = []
    for bpath, src in firmware.board_files(platform):
        if use_mpy and bpath.rsplit("/", 1)[-1] not in firmware.NOT_COMPILED:
            target = bpath[:-3] + ".mpy"
            data = mpy.compile_file(src, bpath, march)
            mpy.check_version(data, board_mpy, port)
            items.append((target, data, bpath))
        else:
            items.append((bpath, src.read_bytes(), bpath[:-3] + ".mpy"))
    return items


def scrub(text, secret):
    return text.replace(secret, "***") if secret else text


def selftest(b, secret):
    out = b.exec(SELFTEST.read_text())
    for line in out.splitlines():
        if line.startswith("SELFTEST "):
            return ast.literal_eval(line[len("SELFTEST "):])
    raise FleetError("self-test on %s printed no result: %s" % (
        b.port, scrub(out.strip()[-200:], secret)))


def verify(r, rid, key, secret):
    """The self-test's findings -> [problems]."""
    bad = []
    if r["exception"]:
        hint = " (deploy with --mpy: compiling on the board takes heap)" \
            if r["exception"].startswith("MemoryError") else ""
        bad.append("self-test raised %s%s" % (scrub(r["exception"], secret), hint))
    bad += [scrub(e, secret) for e in r["errors"]]
    if r.get("id") is not None and r["id"] != rid:
        bad.append("config says robot %s, not %d" % (r["id"], rid))
    if r.get("key_id") and r["key_id"] != home.key_id(key):
        bad.append("key on the board (id %s) is not the pack key (id %s)" % (
            r["key_id"], home.key_id(key)))
    want = "%d.%d.%d" % firmware.version()
    if r.get("fw") and r["fw"] != want:
        bad.append("firmware on the board is %s, this toolkit's is %s" % (r["fw"], want))
    from shared_algo import wire
    if r.get("wire") is not None and r["wire"] != wire.VERSION:
        bad.append("wire format v%s on the board, v%d here" % (r["wire"], wire.VERSION))
    return bad


def deploy_one(port, rid, use_mpy=False, march=None, resume=False, timeout_s=10.0, out=print):
    cfg, keyhex, secret = robot_files(rid)
    key = home.load_key()
    t0 = time.monotonic()
    with Board(port, soft_reset=not resume, timeout_s=timeout_s) as b:
        b.exec("import sys, gc\ngc.collect()")
        platform, board_mpy, free = b.eval(
            "(sys.platform, getattr(sys.implementation, '_mpy', 0), gc.mem_free())")
        b.fit_chunk(free)
        arch = march or mpy.board_arch(board_mpy) if use_mpy else None
        items = plan(platform, board_mpy, use_mpy, arch, port)
        items.append(("config.json", cfg, None))
        items.append(("key.hex", keyhex, None))
        items.sort(key=lambda it: it[0] == firmware.ENTRY)  # main.py last
        paths = [p for p, _, _ in items] + [c for _, _, c in items if c]
        on_board = b.hashes(paths)
        copied, same = [], 0
        if any(p.startswith("shared_algo/") and on_board[p] != hashlib.sha256(d).hexdigest()
               for p, d, _ in items):
            b.mkdir("shared_algo")
        for p, data, _ in items:
            if on_board[p] == hashlib.sha256(data).hexdigest():
                same += 1
                continue
            b.write(p, data)
            copied.append(p)
        removed = [c for _, _, c in items if c and on_board.get(c)]
        for c in removed:
            b.remove(c)
        out("%s -> robot %d: %s, %d files: %d copied%s, %d up to date%s%s (%.1f s)" % (
            port, rid, platform, len(items), len(copied),
            " (%s)" % " ".join(copied) if 0 < len(copied) <= 3 else "", same,
            ", %d stale removed" % len(removed) if removed else "",
            "; modules as .mpy (mpy-cross%s)" % (" -march=" + arch if arch else "")
            if use_mpy else "", time.monotonic() - t0))
        r = selftest(b, secret)
        bad = verify(r, rid, key, secret)
        params = r.get("params") or {}
        out("  self-test: %s, MicroPython %s, firmware %s, wire v%s; config %s (id %s, udp port "
            "%s, %s %s/%s%s, wifi %r); key id %s; motors %s; free heap %s bytes" % (
                r["platform"], r["micropython"], r.get("fw", "?"), r.get("wire", "?"),
                "BAD" if r["errors"] else "ok", r.get("id"), r.get("port"), r.get("mode"),
                r.get("controller"), r.get("preset"),
                "".join(" %s=%g" % (k, params[k]) for k in sorted(params)),
                r.get("wifi_ssid"), r.get("key_id", "?"), r.get("motors", "?"), r["free"]))
        if r.get("nomain"):
            out("  note: /nomain is on the board: the app will not start (mpremote rm :nomain)")
        if bad:
            raise FleetError("%s: self-test failed: %s" % (port, "; ".join(bad)))
        if not resume:
            b.soft_reset()
            seen = b.read_for(3.0, until="pack-%d: " % rid)
            for line in seen.splitlines():
                if line.startswith("pack"):
                    out("  board: " + scrub(line.strip(), secret))
            out("  soft reset: the app runs; watch it with `pack monitor --port %s`" % port)
    return r


def add_deploy(p):
    p.add_argument("--port", action="append", required=True,
                   help="serial port or pyserial URL (socket://host:port); repeat for more boards")
    p.add_argument("--robot-id", action="append", type=robot_id, required=True,
                   help="robot id (0..5) for the --port at the same position; repeat")
    p.add_argument("--mpy", action="store_true",
                   help="compile the modules with mpy-cross (less heap on the board)")
    p.add_argument("--march", help="mpy-cross -march (default: the board's own, e.g. xtensawin)")
    p.add_argument("--resume", action="store_true",
                   help="no soft reset before or after (as `mpremote resume`); the app is not "
                   "restarted")
    p.add_argument("--timeout-s", type=float, default=10.0,
                   help="how long to try to get into the raw REPL (default 10)")


def robot_id(text):
    """A robot id of the pack, 0..5 (argparse type)."""
    import argparse
    try:
        v = int(text)
    except ValueError:
        v = None
    if v is None or not 0 <= v < N_AGENTS:
        raise argparse.ArgumentTypeError("a robot id is 0..%d, got %r" % (N_AGENTS - 1, text))
    return v


def do_deploy(args):
    if len(args.port) != len(args.robot_id):
        raise FleetError("give one --robot-id per --port (got %d ports, %d ids)" % (
            len(args.port), len(args.robot_id)))
    for what, xs in (("--port", args.port), ("--robot-id", args.robot_id)):
        if len(set(xs)) != len(xs):
            raise FleetError("%s: each may be given once" % what)
    failed = []
    for port, rid in zip(args.port, args.robot_id):
        try:
            deploy_one(port, rid, args.mpy, args.march, args.resume, args.timeout_s)
        except FleetError as e:
            if len(args.port) == 1:
                raise
            failed.append("%s (robot %d): %s" % (port, rid, e.lines[-1]))
    if failed:
        raise FleetError(failed + ["%d of %d boards failed" % (len(failed), len(args.port))])
    return 0
