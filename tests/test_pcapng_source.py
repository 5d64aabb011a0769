"""The "pcapng" mocap source: a capture of a Motive session played as if Motive were live.

Ground truth: the real Motive 2.1 session (traffic.pcapng) and what OptiTrack's SampleClient
printed for it; the error cases are synthetic pcapng files made of its datagrams.
"""
import time

import pytest

from host import natnet as nn
from host.relay import packconfig, relay as rl
from host.cli import main as pack_main
from host.relay.mocap import MocapError, make_source
from host.natnet.pcapng import read_udp
from natnet_testdata import natnet_testdata
from test_natnet import d2, make_pcapng, parse_sampleclient
from test_relay import CONFIG, KEY, Capture

FIRST = 162734  # the capture's first frame number; it holds 518 consecutive frames


@pytest.fixture(scope="module")
def capture():
    return natnet_testdata() / "motive-2.1-natnet-3.0" / "traffic.pcapng"


@pytest.fixture(scope="module")
def session(capture):
    return read_udp(capture)


def play(src, timeout_s=0.01, limit=10000):
    """Every snapshot until the source is finished (bounded)."""
    out = []
    for _ in range(limit):
        snap = src.poll(timeout_s)
        if snap is not None:
            out.append(snap)
        elif src.finished:
            return out
    raise AssertionError("the source never finished")


def write(tmp_path, datagrams, name="cap.pcapng"):
    p = tmp_path / name
    p.write_bytes(make_pcapng("<", [tuple(d) for d in datagrams]))
    return p


def is_frame(d):
    return nn.peek_message_id(d.payload) == nn.NAT_FRAMEOFDATA


# ---- the real capture -----------------------------------------------------------------------
def test_the_capture_plays_every_frame_with_sampleclients_poses(capture):
    src = make_source("pcapng", path=str(capture), speed=0, up_axis="z")  # z: Motive's values as sent
    src.open()
    # the capture's first model definitions come after frame 162738; a live client has them as
    # it connects, so the source names the body by them from the first frame on
    assert src.body_names() == frozenset({"RaceQuad"})
    snaps, names_seen, finished_seen = [], [], []
    for _ in range(2000):
        snap = src.poll(0.01)
        if snap is None:
            break
        snaps.append(snap)
        names_seen.append(src.body_names())
        finished_seen.append(src.finished)
    assert [s.frame_number for s in snaps] == list(range(FIRST, FIRST + 518))
    assert finished_seen == [False] * 517 + [True] and src.poll(0) is None
    assert all(list(s.bodies) == ["RaceQuad"] for s in snaps)
    assert set(names_seen) == {frozenset({"RaceQuad"})}
    # SampleClient printed the first frame's body as 0.17 1.45 -0.73 | -0.05 0.51 0.04 -0.86
    rb = snaps[0].bodies["RaceQuad"]
    assert (rb.id, rb.tracking_valid) == (2, True)
    assert tuple(map(d2, rb.position + rb.quaternion)) == ("0.17", "1.45", "-0.73", "-0.05", "0.51", "0.04", "-0.86")
    assert snaps[0].time_s == pytest.approx(1356.1167, abs=1e-3) and snaps[0].latency["system_s"] > 0
    # and every frame it printed (251) agrees to its 2 decimals
    printed = parse_sampleclient((capture.parent / "SampleClient_output.txt").read_text("latin-1"))
    by_number = {s.frame_number: s for s in snaps}
    for fid, want in printed.items():
        got = [(b.id, tuple(map(d2, b.position + b.quaternion))) for b in by_number[fid].bodies.values()]
        assert got == [(w["id"], w["pose"]) for w in want["rb"]], fid
    st = src.stats()
    assert (st["frames"], st["returned"], st["superseded"], st["malformed"]) == (518, 518, 0, 0)
    assert (st["server_ip"], st["data_port"], st["natnet_version"], st["unnamed_bodies"]) == \
        ("192.168.0.106", 1511, "3.0", 0)
    src.close()


def test_the_default_up_axis_y_turns_motives_y_up_into_the_packs_z_up(capture):
    raw = make_source("pcapng", path=str(capture), speed=0, up_axis="z").open().poll(0)
    pack = make_source("pcapng", path=str(capture), speed=0).open().poll(0)
    (x, y, z), (qx, qy, qz, qw) = raw.bodies["RaceQuad"].position, raw.bodies["RaceQuad"].quaternion
    assert pack.bodies["RaceQuad"].position == (x, -z, y) and pack.bodies["RaceQuad"].quaternion == (qx, -qz, qy, qw)


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t

    def sleep(self, dt):
        assert dt >= 0
        self.t += dt


@pytest.mark.parametrize("speed", [1.0, 2.5])
def test_speed_paces_frames_by_the_capture_timestamps(capture, session, speed):
    clock = FakeClock()
    src = make_source("pcapng", path=str(capture), speed=speed, clock=clock, sleep=clock.sleep).open()
    stamp = {nn.parse_packet(d.payload, (3, 0)).frame_number: d.timestamp for d in session if is_frame(d)}
    t0 = stamp[FIRST]
    snaps = play(src, timeout_s=0.005)
    assert len(snaps) == 518 and src.stats()["superseded"] == 0
    w0 = snaps[0].received_s
    for s in snaps:  # each frame comes when it falls due (within a poll's timeout), never before
        late = (s.received_s - w0) - (stamp[s.frame_number] - t0) / speed
        assert -1e-9 <= late <= 0.005 + 1e-9, (s.frame_number, late)
    assert snaps[-1].received_s - w0 == pytest.approx((stamp[FIRST + 517] - t0) / speed, abs=0.006)


def test_a_slow_reader_gets_the_newest_frame_and_the_others_are_superseded(capture):
    clock = FakeClock()
    src = make_source("pcapng", path=str(capture), clock=clock, sleep=clock.sleep).open()
    snaps = []
    while not src.finished:
        snap = src.poll(0)
        if snap is not None:
            snaps.append(snap)
        clock.t += 0.05  # the reader comes back every 50 ms: ~6 frames fell due meanwhile
    st = src.stats()
    assert 60 < len(snaps) < 120 and snaps[-1].frame_number == FIRST + 517
    assert st["returned"] == len(snaps) and st["frames"] == 518 == st["returned"] + st["superseded"]


def test_speed_1_takes_about_the_captures_own_time(capture, session):
    """Loose, on the real clock: the first 60 frames (half a second at 120 fps)."""
    stamps = [d.timestamp for d in session if is_frame(d)]
    want = stamps[60] - stamps[0]
    src = make_source("pcapng", path=str(capture), speed=1).open()
    start = time.monotonic()
    for _ in range(100000):
        snap = src.poll(0.01)
        if snap is not None and snap.frame_number >= FIRST + 60:
            break
    took = time.monotonic() - start
    assert want * 0.9 - 0.02 <= took < want + 3.0, (took, want)
    src.close()


# ---- the relay against it ---------------------------------------------------------------------
ROBOTS = "".join('[[robots]]\nid = %d\nbody = "%s"\naddress = "127.0.0.1"\nport = %d\n'
                 % (i, "RaceQuad" if i == 0 else "robot%d" % i, 6000 + i) for i in range(6))


class Sock(Capture):
    """What the relay sends, kept; no telemetry comes back."""

    def recv(self, n):
        raise BlockingIOError


def relay_config(tmp_path, capture, options='speed = 0'):
    key = tmp_path / "pack.key"
    key.write_text(KEY.hex())
    key.chmod(0o600)
    text = CONFIG.format(mode="onboard", key=key, robots=ROBOTS).replace(
        'source = "natnet"\nserver_ip = "127.0.0.1"', 'source = "pcapng"\npath = "%s"\n%s' % (capture, options))
    p = tmp_path / "pack.toml"
    p.write_text(text)
    return p


def test_the_relay_runs_on_the_capture_names_the_bodies_it_lacks_and_ends_with_it(tmp_path, capture):
    cfg = packconfig.load(relay_config(tmp_path, capture, 'speed = 4\nup_axis = "y"\ndata_port = 1511'))
    assert cfg.source == "pcapng"
    src = make_source(cfg.source, **cfg.source_options).open()
    r = rl.Relay(cfg, KEY, sock=Sock())
    lines = []
    start = time.monotonic()
    rl.run(r, src, duration_s=20.0, status_every_s=0.25, print_fn=lines.append)
    took = time.monotonic() - start
    assert src.finished and took < 10.0, took  # ended by itself: the capture spans 4.3 s, at speed 4
    assert r.frames == src.stats()["returned"] > 100
    line = rl.status_line(r.status())
    for i in range(1, 6):
        assert ("WARNING: robots[%d].body = 'robot%d' is not among the bodies the mocap streams (RaceQuad): "
                "robot %d is kept stopped" % (i, i, i)) in line, line
    assert "robots[0]" not in line  # RaceQuad is streamed
    assert "load.corners[0] = 'c0' is not among the bodies the mocap streams" in r.pack_stop
    assert lines and any("(RaceQuad)" in ln for ln in lines)


def test_pack_relay_on_a_capture(tmp_path, capture, capsys):
    """The user's view: `pack relay --config` with [mocap] source = "pcapng", no Motive."""
    p = relay_config(tmp_path, capture)
    rc = pack_main(["relay", "--config", str(p), "--bind", "127.0.0.1", "--no-advertise"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "mocap pcapng" in out
    assert "WARNING: robots[3].body = 'robot3' is not among the bodies the mocap streams (RaceQuad)" in out


# ---- bad input: one line naming the file ------------------------------------------------------
def opened(path, **options):
    with pytest.raises(MocapError) as e:
        make_source("pcapng", path=str(path), **options).open()
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg, msg
    return msg


def test_missing_unreadable_and_not_pcapng_files(tmp_path):
    assert "cannot read" in opened(tmp_path / "nope.pcapng") and "No such file" in opened(tmp_path / "nope.pcapng")
    assert "cannot read" in opened(tmp_path)  # a directory
    junk = tmp_path / "junk.pcapng"
    junk.write_bytes(b"hello, not a capture" * 10)
    assert "is not a pcapng capture" in opened(junk)
    empty = tmp_path / "empty.pcapng"
    empty.write_bytes(b"")
    assert "is not a pcapng capture" in opened(empty)
    pcap = tmp_path / "tcpdump.pcapng"  # tcpdump -w writes classic pcap whatever the name
    pcap.write_bytes(bytes.fromhex("d4c3b2a1") + b"\0" * 20)
    assert "classic pcap" in opened(pcap) and "editcap -F pcapng" in opened(pcap)


def test_a_capture_without_natnet_frames(tmp_path, session):
    no_frames = write(tmp_path, [d for d in session if not is_frame(d)])
    assert "holds no NatNet frames (message id 7)" in opened(no_frames)
    other = write(tmp_path, [d._replace(payload=b"\x07\x00\xff\xff") for d in session[:5]], "other.pcapng")
    assert "holds no NatNet frames" in opened(other)  # id 7 but no NatNet header: not a frame


def test_a_truncated_capture_plays_what_is_there_and_says_so_once(tmp_path, capture):
    data = capture.read_bytes()
    cut = tmp_path / "cut.pcapng"
    cut.write_bytes(data[:len(data) // 2 + 7])
    said = []
    src = make_source("pcapng", path=str(cut), speed=0, warn=said.append).open()
    snaps = play(src)
    assert 200 < len(snaps) < 300 and [s.frame_number for s in snaps] == list(range(FIRST, FIRST + len(snaps)))
    assert len(said) == 1 and str(cut) in said[0] and "ends early" in said[0] and "\n" not in said[0]
    assert src.stats()["truncated"] == said[0] and src.finished
    early = tmp_path / "early.pcapng"  # cut before the first frame
    early.write_bytes(data[:1500])
    msg = opened(early)
    assert "holds no NatNet frames" in msg and "ends early" in msg


def test_the_default_warning_goes_to_stderr(tmp_path, capture, capsys):
    cut = tmp_path / "cut.pcapng"
    cut.write_bytes(capture.read_bytes()[:50000])
    make_source("pcapng", path=str(cut), speed=0).open()
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pack: mocap: %s ends early" % cut in err


def test_malformed_packets_are_skipped_and_counted(tmp_path, session):
    frames = [k for k, d in enumerate(session) if is_frame(d)]
    bad = list(session)
    k = frames[10]
    p = bad[k].payload
    bad[k] = bad[k]._replace(payload=p[:2] + (len(p)).to_bytes(2, "little") + p[4:] + b"JUNK")  # 4 bytes too many
    bad.insert(frames[20], session[frames[20]]._replace(payload=b"\x07\x00"))  # a bare header
    bad.insert(frames[30], session[frames[30]]._replace(payload=b"\xee\xee\x00\x00"))  # an unknown id
    path = write(tmp_path, bad)
    src = make_source("pcapng", path=str(path), speed=0).open()
    snaps = play(src)
    assert len(snaps) == 517 and FIRST + 10 not in {s.frame_number for s in snaps}
    st = src.stats()
    assert st["malformed"] == 3 and st["frames"] == 517 and src.finished
    number = next(n for n, d in enumerate(bad, 1) if d.payload == b"\xee\xee\x00\x00")  # from 1, as Wireshark
    assert st["last_error"] == "packet %d: packet: unknown message id 61166 at offset 0" % number


def test_the_version_comes_from_the_capture_or_mocap_natnet(tmp_path, session):
    no_info = write(tmp_path, [d for d in session if nn.peek_message_id(d.payload) != nn.NAT_SERVERINFO])
    msg = opened(no_info)
    assert "no NAT_SERVERINFO" in msg and "mocap.natnet" in msg
    src = make_source("pcapng", path=str(no_info), speed=0, natnet="3.0").open()
    assert len(play(src)) == 518
    msg = opened(no_info, natnet="4.1")
    assert "no frame parses as NatNet 4.1 (packet " in msg and "is mocap.natnet right?" in msg
    with pytest.raises(MocapError, match="mocap.natnet"):
        make_source("pcapng", path=str(no_info), natnet="1.0")
    with pytest.raises(MocapError, match="speed"):
        make_source("pcapng", path=str(no_info), speed=-1)


def test_server_ip_picks_one_of_several_servers_and_data_port_is_checked(tmp_path, session):
    other = [d._replace(src_ip="192.168.0.107") for d in session if is_frame(d)][:50]
    path = write(tmp_path, list(session) + other)
    msg = opened(path)
    assert "several servers (192.168.0.106, 192.168.0.107): set mocap.server_ip" in msg
    assert len(play(make_source("pcapng", path=str(path), speed=0, server_ip="192.168.0.107", natnet="3.0").open())) == 50
    assert len(play(make_source("pcapng", path=str(path), speed=0, server_ip="192.168.0.106").open())) == 518
    assert "from mocap.server_ip = 10.0.0.1" in opened(path, server_ip="10.0.0.1")
    assert "to mocap.data_port = 1512 (192.168.0.106 sends them to port 1511)" in opened(
        path, server_ip="192.168.0.106", data_port=1512)


def test_a_unicast_capture(tmp_path, session):
    """Unicast: frames go to the client's own port, where the command replies go too."""
    uni = [d._replace(dst_ip="192.168.0.100", dst_port=49467) if is_frame(d) else d for d in session]
    src = make_source("pcapng", path=str(write(tmp_path, uni)), speed=0).open()
    assert len(play(src)) == 518
    st = src.stats()
    assert st["data_port"] == 49467 and st["malformed"] == 0 and st["other_messages"] > 0
    assert src.body_names() == frozenset({"RaceQuad"})


@pytest.mark.parametrize("option, message", [
    ("", "mocap.path: missing (source 'pcapng' needs it)"),
    ('path = "x.pcapng"\nnatnet = "3"', "mocap.natnet: must be '2.5' or"),
    ('path = "x.pcapng"\nspeed = -1', "mocap.speed: must be a number in 0..1000"),
    ('path = "x.pcapng"\nserver_ip = "motive"', "mocap.server_ip: must be an IPv4 address"),
    ('path = "x.pcapng"\nport = 1511', "mocap.port: unknown option for source 'pcapng'"),
])
def test_its_options_are_checked_in_the_pack_config(tmp_path, option, message):
    p = tmp_path / "pack.toml"
    p.write_text(CONFIG.format(mode="onboard", key="k", robots=ROBOTS).replace(
        'source = "natnet"\nserver_ip = "127.0.0.1"', 'source = "pcapng"\n' + option))
    with pytest.raises(packconfig.PackConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        packconfig.load(p)


def test_a_damaged_capture_is_played_or_refused_in_one_line_never_a_crash(tmp_path, capture):
    import random
    data, rng = capture.read_bytes(), random.Random(5)
    path = tmp_path / "damaged.pcapng"
    for _ in range(40):
        b = bytearray(data)
        for _ in range(rng.choice([1, 10, 100])):
            b[rng.randrange(len(b))] = rng.randrange(256)
        path.write_bytes(bytes(b[:rng.randrange(len(b))] if rng.random() < 0.3 else b))
        src = make_source("pcapng", path=str(path), speed=0, warn=lambda line: None)
        try:
            src.open()
        except MocapError as e:
            assert "\n" not in str(e) and str(path) in str(e)
            continue
        snaps = play(src, timeout_s=0)
        assert src.finished and len(snaps) + src.stats()["superseded"] == src.stats()["frames"]
