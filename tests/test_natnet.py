"""NatNet parser / encoder against real Motive bytes (tests/data/natnet).

Ground truth: packets from Motive 2.1 (NatNet 3.0) and Motive 1.5 / 1.7 / 1.9
(NatNet 2.5 / 2.7 / 2.9), a whole recorded session (traffic.pcapng) and what
OptiTrack's own SampleClient printed for that session.
"""

import math
import re
import struct
from decimal import ROUND_HALF_UP, Decimal

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from host import natnet as nn
from host.natnet.pcapng import PcapngError, read_udp
from natnet_testdata import natnet_testdata


# --- test data -------------------------------------------------------------------


@pytest.fixture(scope="module")
def data_dir():
    return natnet_testdata()


def v3(data_dir, name) -> bytes:
    return (data_dir / "motive-2.1-natnet-3.0" / name).read_bytes()


def v2(data_dir, motive, k) -> bytes:
    return (data_dir / "motive-1.x-natnet-2.x" / ("frame-motive-%s-%03d.bin" % (motive, k))).read_bytes()


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def readme_value(actual: float, expected: str) -> bool:
    """actual is a float32 and, rounded to as many decimals as the README quotes, is it."""
    decimals = len(expected.split(".")[1]) if "." in expected else 0
    return f32(actual) == actual and round(actual, decimals) == float(expected)


def assert_vec(actual, expected):
    assert len(actual) == len(expected)
    for a, e in zip(actual, expected):
        assert readme_value(a, e), (actual, expected)


# --- (1) single real NatNet 3.0 packets ----------------------------------------------
def test_known_values_of_mocapframe_packet_v3(data_dir):
    f = nn.parse_packet(v3(data_dir, "mocapframe_packet_v3.bin"), (3, 0))
    assert isinstance(f, nn.Frame)
    assert f.frame_number == 162734
    assert len(f.unlabeled_markers) == 5
    assert_vec(f.unlabeled_markers[0], ("0.1272162", "1.5050275", "-0.8858284"))
    assert len(f.rigid_bodies) == 1
    rb = f.rigid_bodies[0]
    assert rb.id == 2
    assert_vec(rb.position, ("0.1744466", "1.4471314", "-0.7343040"))
    assert_vec(rb.orientation, ("-0.05459423", "0.5099482", "0.04370357", "-0.8573577"))
    assert readme_value(rb.mean_error, "0.0005152203")
    assert rb.tracking_valid is True
    assert rb.markers is None  # removed from frames in 3.0
    assert len(f.labeled_markers) == 6
    assert f.skeletons == [] and f.force_plates == [] and f.devices == [] and f.assets == []
    assert round(f.timestamp, 3) == 1356.117
    assert f.camera_mid_exposure_timestamp == 1416497730518
    assert f.camera_data_received_timestamp == 1416497745808
    assert f.transmit_timestamp == 1416497748722
    assert f.is_recording is False and f.tracked_models_changed is False
    assert f.latency is None and f.precision_timestamp_secs is None
    assert f.timecode == 0 and f.timecode_sub == 0
    assert nn.timecode_string(f.timecode, f.timecode_sub) == "00:00:00:00.0"
    assert f.eod == 0
    # the end-of-data tag is counted by the header's payload length
    raw = v3(data_dir, "mocapframe_packet_v3.bin")
    assert struct.unpack_from("<H", raw, 2)[0] == len(raw) - 4 and raw[-4:] == b"\0\0\0\0"
    lm = f.labeled_markers[0]
    assert (lm.model_id, lm.marker_id) == (2, 1)
    assert lm.position == f.unlabeled_markers[0]
    assert (lm.occluded, lm.point_cloud_solved, lm.model_solved) == (False, True, False)
    assert lm.has_model is True
    last = f.labeled_markers[-1]
    assert (last.model_id, last.marker_id, last.unlabeled) == (0, 50007, True)


def test_occluded_marker_frame(data_dir):
    f = nn.parse_packet(v3(data_dir, "mocapframe_packet_occluded_v3.bin"), (3, 0))
    assert f.frame_number == 269007
    assert [ms.name for ms in f.marker_sets] == ["FakeTree", "all"]
    assert [len(ms.markers) for ms in f.marker_sets] == [5, 5]
    assert f.unlabeled_markers == []
    assert [(rb.id, rb.tracking_valid) for rb in f.rigid_bodies] == [(7, True)]
    # 5 markers in the set, 4 labelled markers reported: marker 1 is missing,
    # marker 2 is flagged occluded (model-solved), the others point-cloud solved
    assert [m.marker_id for m in f.labeled_markers] == [2, 3, 4, 5]
    assert {m.model_id for m in f.labeled_markers} == {7}
    assert [m.occluded for m in f.labeled_markers] == [True, False, False, False]
    assert [m.point_cloud_solved for m in f.labeled_markers] == [True, True, True, True]
    assert f.timestamp > 0 and f.transmit_timestamp > f.camera_mid_exposure_timestamp


def test_serverinfo_packet(data_dir):
    info = nn.parse_packet(v3(data_dir, "serverinfo_packet_v3.bin"), None)
    assert isinstance(info, nn.ServerInfo)
    assert info.app_name == "Motive"
    assert info.app_version == (2, 1, 0, 0)
    assert info.natnet_version == (3, 0, 0, 0)
    assert info.version == (3, 0)
    assert info.high_res_clock_frequency == 3312787
    assert info.data_port == 1511
    assert info.is_multicast is True
    assert info.multicast_address == "239.255.42.99"


def test_connect_discovery_echo_and_request_packets(data_dir):
    for name, cls in (("connect_packet_v3.bin", nn.ConnectRequest),
                      ("discovery_packet_v3.bin", nn.DiscoveryRequest)):
        m = nn.parse_packet(v3(data_dir, name), None)
        assert type(m) is cls
        assert m.name == "NatNetLib"
        assert m.app_version == (3, 0, 0, 0) and m.natnet_version == (3, 0, 0, 0)
        assert m.subscribed_data_only is None and m.bitstream_version is None and m.tail == b""
    req = nn.parse_packet(v3(data_dir, "echorequest_packet_v3.bin"), None)
    resp = nn.parse_packet(v3(data_dir, "echoresponse_packet_v3.bin"), None)
    assert isinstance(req, nn.EchoRequest) and isinstance(resp, nn.EchoResponse)
    assert resp.request_timestamp == req.timestamp == 278554190
    assert resp.server_timestamp == 1416498545924
    assert nn.parse_packet(v3(data_dir, "requestmodeldef_packet_v3.bin"), None) == nn.RequestModelDef()


def test_modeldef_packet(data_dir):
    defs = nn.parse_packet(v3(data_dir, "modeldef_packet_v3.bin"), (3, 0))
    assert isinstance(defs, nn.ModelDefs)
    assert len(defs.descriptions) == 3
    assert defs.rigid_body_names() == {2: "RaceQuad"}
    rb = defs.rigid_bodies[0]
    assert (rb.name, rb.id, rb.parent_id, rb.offset) == ("RaceQuad", 2, -1, (0.0, 0.0, 0.0))
    assert rb.orientation is None
    assert len(rb.markers) == 5 and all(m.active_label == 0 and m.name is None for m in rb.markers)
    # SampleClient printed these marker offsets for the same model
    assert [tuple("%.2f" % c for c in m.offset) for m in rb.markers] == [
        ("0.16", "0.04", "-0.03"), ("-0.03", "0.04", "-0.02"), ("0.19", "-0.03", "0.15"),
        ("-0.07", "0.00", "0.03"), ("-0.06", "-0.03", "-0.14")]
    assert [(ms.name, ms.marker_names) for ms in defs.marker_sets] == [
        ("RaceQuad", ["Marker1", "Marker2", "Marker3", "Marker4", "Marker5"]),
        ("all", ["RaceQuad_%d" % i for i in range(1, 6)])]


def test_version_is_explicit_and_checked(data_dir):
    raw = v3(data_dir, "mocapframe_packet_v3.bin")
    with pytest.raises(nn.NatNetError, match="version"):
        nn.parse_packet(raw, None)
    with pytest.raises(nn.NatNetError, match="not supported"):
        nn.parse_packet(raw, (5, 0))
    assert nn.natnet_version("3.0.0.0") == (3, 0) == nn.natnet_version([3, 0, 0, 0])
    # the wrong layout for these bytes is an error, not a silently wrong frame
    for wrong in ((2, 9), (4, 1)):
        with pytest.raises(nn.NatNetError):
            nn.parse_packet(raw, wrong)


def test_errors_are_one_line_and_name_message_and_offset(data_dir):
    raw = v3(data_dir, "mocapframe_packet_v3.bin")
    bad = raw[:4] + raw[4:200]
    bad = bad[:2] + struct.pack("<H", len(bad) - 4) + bad[4:]
    with pytest.raises(nn.NatNetError) as ei:
        nn.parse_packet(bad, (3, 0))
    msg = str(ei.value)
    assert "\n" not in msg and "NAT_FRAMEOFDATA" in msg and "offset" in msg
    m, err = nn.try_parse_packet(bad, (3, 0))
    assert m is None and isinstance(err, nn.NatNetError)
    m, err = nn.try_parse_packet(raw, (3, 0))
    assert err is None and m.frame_number == 162734
    with pytest.raises(nn.NatNetError, match="unknown message id 77"):
        nn.parse_packet(struct.pack("<HH", 77, 0), None)


# --- (2) the whole recorded session against SampleClient's output -------------------------
_NUM = r"(-?\d+(?:\.\d+)?)"
_RE = {
    "frame": re.compile(r"^FrameID : (\d+)$"),
    "timestamp": re.compile(r"^Timestamp : " + _NUM + "$"),
    "software": re.compile(r"^Software latency : " + _NUM + " milliseconds$"),
    "system": re.compile(r"^System latency : " + _NUM + " milliseconds$"),
    "timecode": re.compile(r"^Timecode : (\d\d:\d\d:\d\d:\d\d\.\d+)$"),
    "n_other": re.compile(r"^Other Markers \[Count=(\d+)\]$"),
    "other": re.compile(r"^Other Marker (\d+) : %s\t%s\t%s$" % (_NUM, _NUM, _NUM)),
    "n_rb": re.compile(r"^Rigid Bodies \[Count=(\d+)\]$"),
    "rb": re.compile(r"^Rigid Body \[ID=(-?\d+)  Error=%s  Valid=(\d)\]$" % _NUM),
    "rb_pose": re.compile(r"^\t" + r"\t".join([_NUM] * 7) + "$"),
    "n_skel": re.compile(r"^Skeletons \[Count=(\d+)\]$"),
    "n_lab": re.compile(r"^Labeled Markers \[Count=(\d+)\]$"),
    "lab": re.compile(r"^Labeled Marker \[ModelID=(\d+), MarkerID=(\d+), Occluded=(\d), "
                      r"PCSolved=(\d), ModelSolved=(\d)\] \[size=%s\] \[pos=%s,%s,%s\]$"
                      % (_NUM, _NUM, _NUM, _NUM)),
    "n_fp": re.compile(r"^Force Plate \[Count=(\d+)\]$"),
    "n_dev": re.compile(r"^Device \[Count=(\d+)\]$"),
}


def parse_sampleclient(text: str) -> dict:
    """{frame id: what SampleClient printed for it}, numbers kept as printed.

    SampleClient prints from two threads, so lines of the command thread (data
    descriptions, test requests ...) turn up between a frame's lines; anything
    that is not a frame line is skipped, and every frame's counts are checked
    against the lines found for it.
    """
    frames, cur = {}, None
    for line in text.splitlines():
        line = line.rstrip("\r")
        for key, rx in _RE.items():
            m = rx.match(line)
            if m:
                break
        else:
            continue
        g = m.groups()
        if key == "frame":
            cur = frames.setdefault(int(g[0]), {"other": [], "rb": [], "lab": []})
        elif cur is None:
            continue
        elif key == "other":
            cur["other"].append(g[1:])
        elif key == "rb":
            cur["rb"].append({"id": int(g[0]), "error": g[1], "valid": int(g[2]), "pose": None})
        elif key == "rb_pose":
            cur["rb"][-1]["pose"] = g
        elif key == "lab":
            cur["lab"].append(g)
        else:
            cur[key] = g[0]
    for fid, fr in frames.items():
        assert int(fr["n_other"]) == len(fr["other"]), fid
        assert int(fr["n_rb"]) == len(fr["rb"]) and all(rb["pose"] for rb in fr["rb"]), fid
        assert int(fr["n_lab"]) == len(fr["lab"]), fid
        for key in ("timestamp", "software", "system", "timecode", "n_skel", "n_fp", "n_dev"):
            assert key in fr, (fid, key)
    return frames


def d2(x) -> str:
    """printf("%.2f") as SampleClient's C runtime (MSVC, 2017) did it: the value is
    first cut to 17 significant digits, then rounded half away from zero. So
    1356.125 prints 1356.13 and the double nearest 1356.175 (1356.17499999...)
    prints 1356.18, where glibc and Python print 1356.12 and 1356.17."""
    return str(Decimal("%.17g" % x).quantize(Decimal("0.01"), rounding=ROUND_HALF_UP))


@pytest.fixture(scope="module")
def session(data_dir):
    return read_udp(data_dir / "motive-2.1-natnet-3.0" / "traffic.pcapng")


def test_pcapng_reader_sees_the_session(session):
    assert len(session) == 550
    frames = [p for p in session if nn.peek_message_id(p.payload) == nn.NAT_FRAMEOFDATA]
    assert len(frames) == 518
    assert {(p.src_ip, p.src_port, p.dst_ip, p.dst_port) for p in frames} == {
        ("192.168.0.106", 1511, "239.255.42.99", 1511)}
    ts = [p.timestamp for p in session]
    assert ts == sorted(ts) and 1509244022 < ts[0] < ts[-1] < 1509244030  # 2017-10-29


def make_pcapng(endian, datagrams, tsresol=6, fragment=0) -> bytes:
    """A pcapng file (SHB, IDB, one EPB per Ethernet/IPv4 packet) in either byte order;
    with `fragment`, UDP datagrams are split into IPv4 fragments of that many bytes."""
    def block(btype, body):
        body += b"\0" * (-len(body) % 4)
        return struct.pack(endian + "II", btype, 12 + len(body)) + body + struct.pack(endian + "I", 12 + len(body))

    out = block(0x0A0D0D0A, struct.pack(endian + "IHHq", 0x1A2B3C4D, 1, 0, -1))
    opts = struct.pack(endian + "HH", 9, 1) + bytes([tsresol, 0, 0, 0]) + struct.pack(endian + "HH", 0, 0)
    out += block(1, struct.pack(endian + "HHI", 1, 0, 65535) + opts)
    for ident, (ts, src, sport, dst, dport, payload) in enumerate(datagrams):
        udp = struct.pack("!HHHH", sport, dport, 8 + len(payload), 0) + payload
        step = fragment or len(udp)
        for off in range(0, len(udp), step):
            chunk = udp[off:off + step]
            more = 0x2000 if off + step < len(udp) else 0
            ip = struct.pack("!BBHHHBBH4s4s", 0x45, 0, 20 + len(chunk), ident, more | (off // 8),
                             64, 17, 0, bytes(map(int, src.split("."))), bytes(map(int, dst.split("."))))
            frame = b"\x01\x00\x5e\x7f\x2a\x63" + b"\x02" * 6 + b"\x08\x00" + ip + chunk
            ticks = round(ts * 10 ** tsresol)
            out += block(6, struct.pack(endian + "IIIII", 0, ticks >> 32, ticks & 0xFFFFFFFF,
                                        len(frame), len(frame)) + frame)
    return out


@pytest.mark.parametrize("endian", ["<", ">"])
def test_pcapng_reader_both_byte_orders_and_fragments(tmp_path, session, endian):
    sample = session[:40]
    for fragment in (0, 64):
        path = tmp_path / ("cap%s%d.pcapng" % ("le" if endian == "<" else "be", fragment))
        path.write_bytes(make_pcapng(endian, sample, tsresol=9, fragment=fragment))
        back = read_udp(path)
        assert [b[1:] for b in back] == [p[1:] for p in sample]
        assert all(abs(b.timestamp - p.timestamp) < 1e-6 for b, p in zip(back, sample))
    bad = tmp_path / "not.pcapng"
    bad.write_bytes(b"\xd4\xc3\xb2\xa1" + b"\0" * 20)  # a classic pcap header
    with pytest.raises(PcapngError):
        read_udp(bad)


def test_every_datagram_of_the_session_decodes(session):
    info = None
    kinds = {}
    for p in session:
        if nn.peek_message_id(p.payload) == nn.NAT_SERVERINFO:
            info = nn.parse_packet(p.payload, None)
            break
    assert info is not None and info.version == (3, 0)
    for p in session:
        m = nn.parse_packet(p.payload, info.version)
        kinds[type(m).__name__] = kinds.get(type(m).__name__, 0) + 1
    assert kinds == {"DiscoveryRequest": 1, "ServerInfo": 2, "ConnectRequest": 1, "Request": 4,
                     "Response": 3, "EchoRequest": 9, "EchoResponse": 9, "Frame": 518,
                     "UnrecognizedRequest": 1, "RequestModelDef": 1, "ModelDefs": 1}
    requests = [nn.parse_packet(p.payload, None) for p in session
                if nn.peek_message_id(p.payload) == nn.NAT_REQUEST]
    assert [r.command for r in requests][1:] == ["FrameRate", "AnalogSamplesPerMocapFrame", "TestRequest"]
    responses = [nn.parse_packet(p.payload, None) for p in session
                 if nn.peek_message_id(p.payload) == nn.NAT_RESPONSE]
    # SampleClient printed "Mocap Framerate : 120.00" and "Analog Samples Per Mocap Frame : 0"
    assert responses[1].as_float == 120.0 and responses[2].as_int == 0
    numbers = [nn.parse_packet(p.payload, (3, 0)).frame_number for p in session
               if nn.peek_message_id(p.payload) == nn.NAT_FRAMEOFDATA]
    assert numbers == list(range(162734, 162734 + 518))


def test_session_agrees_with_sampleclient(data_dir, session):
    printed = parse_sampleclient(
        (data_dir / "motive-2.1-natnet-3.0" / "SampleClient_output.txt").read_text("latin-1"))
    # SampleClient printed 251 consecutive frames; the capture holds 518 (it ran longer)
    assert sorted(printed) == list(range(162734, 162985))
    info = next(nn.parse_packet(p.payload, None) for p in session
                if nn.peek_message_id(p.payload) == nn.NAT_SERVERINFO)
    freq = info.high_res_clock_frequency
    decoded = {}
    for p in session:
        if nn.peek_message_id(p.payload) == nn.NAT_FRAMEOFDATA:
            f = nn.parse_packet(p.payload, info.version)
            decoded[f.frame_number] = f
    matched = 0
    for fid, want in sorted(printed.items()):
        f = decoded[fid]
        assert d2(f.timestamp) == want["timestamp"], fid
        # SampleClient: software latency = transmit - data received, system latency =
        # transmit - mid-exposure, in ms of the server's high-resolution clock
        sw = (f.transmit_timestamp - f.camera_data_received_timestamp) * 1000.0 / freq
        sy = (f.transmit_timestamp - f.camera_mid_exposure_timestamp) * 1000.0 / freq
        assert d2(sw) == want["software"] and d2(sy) == want["system"], fid
        assert nn.timecode_string(f.timecode, f.timecode_sub) == want["timecode"], fid
        assert [tuple(map(d2, m)) for m in f.unlabeled_markers] == want["other"], fid
        assert [(rb.id, d2(rb.mean_error), int(rb.tracking_valid),
                 tuple(map(d2, rb.position + rb.orientation))) for rb in f.rigid_bodies] == \
            [(rb["id"], rb["error"], rb["valid"], rb["pose"]) for rb in want["rb"]], fid
        assert len(f.skeletons) == int(want["n_skel"]), fid
        assert [(str(m.model_id), str(m.marker_id), str(int(m.occluded)),
                 str(int(m.point_cloud_solved)), str(int(m.model_solved)), d2(m.size))
                + tuple(map(d2, m.position)) for m in f.labeled_markers] == want["lab"], fid
        assert len(f.force_plates) == int(want["n_fp"]) and len(f.devices) == int(want["n_dev"])
        matched += 1
    assert matched == 251


def test_session_modeldef_matches_sampleclient(session):
    defs = next(nn.parse_packet(p.payload, (3, 0)) for p in session
                if nn.peek_message_id(p.payload) == nn.NAT_MODELDEF)
    # "Received 3 Data Descriptions": RigidBody RaceQuad (ID 2, parent -1), then the
    # marker sets RaceQuad (Marker1..5) and all (RaceQuad_1..5)
    assert [type(d).__name__ for d in defs.descriptions] == [
        "RigidBodyDescription", "MarkerSetDescription", "MarkerSetDescription"]
    assert defs.rigid_body_names() == {2: "RaceQuad"}


# --- (3) NatNet 2.5 / 2.7 / 2.9 from Motive 1.x ---------------------------------------------
MOTIVE_1X = {"1.5.0": (2, 5), "1.7.2": (2, 7), "1.9.0": (2, 9)}


@pytest.mark.parametrize("motive", sorted(MOTIVE_1X))
def test_motive_1x_ping_reply(data_dir, motive):
    info = nn.parse_packet(v2(data_dir, motive, 0), None)
    assert isinstance(info, nn.ServerInfo)
    assert info.app_name == "NatNetLib"
    assert info.natnet_version == MOTIVE_1X[motive] + (0, 0)
    assert info.high_res_clock_frequency is None and info.multicast_address is None


@pytest.mark.parametrize("motive", sorted(MOTIVE_1X))
@pytest.mark.parametrize("k", [1, 2])
def test_motive_1x_frames(data_dir, motive, k):
    version = nn.parse_packet(v2(data_dir, motive, 0), None).version
    assert version == MOTIVE_1X[motive]
    f = nn.parse_packet(v2(data_dir, motive, k), version)
    assert len(f.rigid_bodies) == 1 and f.skeletons == [] and len(f.labeled_markers) == 3
    rb = f.rigid_bodies[0]
    assert len(rb.markers) == 3 and [m.id for m in rb.markers] == [1, 2, 3]  # 2.x: markers in the body
    assert rb.mean_error >= 0
    if motive == "1.9.0":
        assert [ms.name for ms in f.marker_sets] == ["Triangle", "all"]
        assert f.unlabeled_markers == []
    else:
        assert [ms.name for ms in f.marker_sets] == ["Rigid Body 1", "all"]
        assert len(f.unlabeled_markers) == 2
    assert all(len(ms.markers) == 3 for ms in f.marker_sets)
    assert f.latency is not None and f.camera_mid_exposure_timestamp is None
    if version >= (2, 7):
        assert f.timestamp is not None and f.timestamp > 0
        assert f.is_recording is False and f.tracked_models_changed is False
        assert rb.tracking_valid is True
        assert all(m.params is not None for m in f.labeled_markers)
    else:
        assert f.timestamp is None and f.params is None and f.is_recording is None
        assert rb.tracking_valid is None and all(m.params is None for m in f.labeled_markers)
    assert all(m.residual is None for m in f.labeled_markers)
    nxt = nn.parse_packet(v2(data_dir, motive, 2), version)
    assert nxt.frame_number == nn.parse_packet(v2(data_dir, motive, 1), version).frame_number + 1
    if version >= (2, 7):
        assert 0.008 < nxt.timestamp - nn.parse_packet(v2(data_dir, motive, 1), version).timestamp < 0.009
    # the force-plate count is really there in 2.9 only (its layout would not fit 2.8)
    raw = v2(data_dir, motive, k)
    with pytest.raises(nn.NatNetError):
        nn.parse_packet(raw, (2, 8) if version == (2, 9) else (2, 9))
    assert nn.encode_frame(f, version) == raw


def test_motive_1_9_frame_values(data_dir):
    f = nn.parse_packet(v2(data_dir, "1.9.0", 1), (2, 9))
    assert f.frame_number == 11823217
    assert f.force_plates == []
    rb = f.rigid_bodies[0]
    assert rb.id == 2
    assert [(m.model_id, m.marker_id) for m in f.labeled_markers] == [(2, 1), (2, 2), (2, 3)]
    # the labelled markers are the rigid body's markers
    assert [m.position for m in f.labeled_markers] == [m.position for m in rb.markers]


# --- (4) round trips for the versions the fake Motive serves ------------------------------------
STREAM_VERSIONS = [(3, 0), (3, 1), (4, 0), (4, 1), (4, 2)]
ALL_VERSIONS = list(nn.SUPPORTED_VERSIONS)


def sample_frame(v, n_bodies=6, seed=1) -> nn.Frame:
    """A frame using every section the version carries, float32-exact values."""
    def q(x):
        return f32(x)

    def rb(i):
        return nn.RigidBody(
            id=i + 1, position=(q(0.1 * i), q(-0.2 * i), q(0.44)),
            orientation=(q(0.0), q(0.0), q(math.sin(0.1 * i)), q(math.cos(0.1 * i))),
            mean_error=q(0.0001 * i), params=(1 if i % 3 else 0) if v >= (2, 6) else None,
            markers=[nn.RigidBodyMarker((q(0.5), q(0.25), q(i)), k + 1, q(0.02)) for k in range(2)]
            if v < (3, 0) else None)

    f = nn.Frame(
        frame_number=1000 + seed,
        marker_sets=[nn.MarkerSet("robot1", [(q(1.5), q(2.5), q(0.125))]), nn.MarkerSet("all", [])],
        unlabeled_markers=[(q(0.3), q(0.2), q(0.1))],
        rigid_bodies=[rb(i) for i in range(n_bodies)],
        skeletons=[nn.Skeleton(9, [rb(20), rb(21)])] if v >= (2, 1) else [],
        labeled_markers=[nn.LabeledMarker((3 << 16) | k, (q(k), q(0.5), q(-k)), q(0.014),
                                          0x0A if v >= (2, 6) else None,
                                          q(0.0003) if v >= (3, 0) else None) for k in range(3)],
        force_plates=[nn.ForcePlate(1, [[q(1.0), q(2.0)], [q(3.0)]])] if v >= (2, 9) else [],
        devices=[nn.Device(4, [[q(0.5)] * 3])] if v >= (2, 11) else [],
        latency=q(5.5) if v < (3, 0) else None,
        timecode=0x01020304, timecode_sub=7,
        timestamp=(1356.1166666666666 if v >= (2, 7) else q(12.5)) if v >= (2, 6) else None,
        params=0x03 if v >= (2, 6) else None,
    )
    if v >= (3, 0):
        f.camera_mid_exposure_timestamp = 1416497730518 + seed
        f.camera_data_received_timestamp = 1416497745808
        f.transmit_timestamp = 2 ** 64 - 1
    if v >= (4, 1):
        f.assets = [nn.Asset(5, [nn.AssetRigidBody(51, (q(1), q(2), q(3)), (q(0), q(0), q(0), q(1)),
                                                   q(0.001), 1)],
                             [nn.AssetMarker(52, (q(0.1), q(0.2), q(0.3)), q(0.02), 0x22, q(0.0005))])]
        f.precision_timestamp_secs = 1700000000
        f.precision_timestamp_frac_secs = 2 ** 31
    return f


def sample_modeldefs(v) -> nn.ModelDefs:
    def rbd(i, name):
        return nn.RigidBodyDescription(
            name, i, -1 if i < 3 else 1, (f32(0.1), 0.0, f32(0.33)),
            (0.0, 0.0, 0.0, 1.0) if v >= (4, 2) else None,
            [nn.RigidBodyMarkerDescription((f32(0.175), 0.0, f32(-0.1)), k,
                                           "%s_%d" % (name, k) if v >= (4, 0) else None)
             for k in range(3)] if v >= (3, 0) else None)

    descs = [nn.MarkerSetDescription("all", ["r1_1", "r1_2"]),
             rbd(1, "robot1"), rbd(2, "robot2"), rbd(3, "load"),
             nn.SkeletonDescription("skel", 9, [rbd(10, "hip"), rbd(11, "knee")])]
    if v >= (3, 0):
        descs += [
            nn.ForcePlateDescription(1, "FP-1", f32(0.6), f32(0.4), (0.0, 0.0, 0.0),
                                     tuple(tuple(float(r == c) for c in range(12)) for r in range(12)),
                                     ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 1.0, 0.0), (0.0, 1.0, 0.0)),
                                     1, 1, ["Fx", "Fy", "Fz"]),
            nn.DeviceDescription(4, "NIDAQ", "SN4", 2, 1, ["ai0", "ai1"]),
            nn.CameraDescription("Prime 13 #1", (f32(1.5), f32(2.5), 0.0), (0.0, 0.0, 0.0, 1.0)),
        ]
    if v >= (4, 1):
        descs += [nn.AssetDescription("tree", 1, 12, [rbd(13, "trunk")],
                                      [nn.AssetMarkerDescription("leaf", 1, (0.0, f32(0.1), 0.0), f32(0.02), 0)]),
                  nn.UnknownDescription(42, b"\x01\x02\x03")]
    return nn.ModelDefs(descs)


@pytest.mark.parametrize("v", ALL_VERSIONS, ids=lambda v: "%d.%d" % v)
def test_frame_round_trip(v):
    f = sample_frame(v)
    data = nn.encode_frame(f, v)
    assert struct.unpack_from("<HH", data) == (nn.NAT_FRAMEOFDATA, len(data) - 4)
    back = nn.parse_packet(data, v)
    assert back == f
    assert len(back.rigid_bodies) == 6
    assert nn.encode_frame(back, v) == data


@pytest.mark.parametrize("v", ALL_VERSIONS, ids=lambda v: "%d.%d" % v)
def test_modeldef_round_trip(v):
    d = sample_modeldefs(v)
    data = nn.encode_modeldef(d, v)
    assert nn.parse_packet(data, v) == d
    assert nn.parse_packet(data, v).rigid_body_names() == {1: "robot1", 2: "robot2", 3: "load"}


def test_command_messages_round_trip():
    msgs = [
        nn.ServerInfo("Motive", (3, 1, 0, 0), (4, 1, 0, 0), 10_000_000, 1511, True, "239.255.42.99"),
        nn.ServerInfo("NatNetLib", (2, 9, 0, 0), (2, 9, 0, 0)),
        nn.ConnectRequest("Ping", (0, 0, 0, 0), (0, 0, 0, 0), False, (4, 1, 0, 0), b"\0\0"),
        nn.ConnectRequest("NatNetLib", (4, 1, 0, 0), (4, 1, 0, 0)),
        nn.DiscoveryRequest("NatNetLib", (4, 2, 0, 0), (4, 2, 0, 0)),
        nn.Request("Bitstream,4.1"), nn.Response.of_int(0), nn.Response.of_float(120.0),
        nn.Response.of_text("Bitstream,4.1"), nn.Response.of_text("abc"),
        nn.MessageString("hello"), nn.EchoRequest(278554190), nn.EchoResponse(278554190, 2 ** 63),
        nn.RequestModelDef(), nn.RequestFrameOfData(), nn.KeepAlive(), nn.Disconnect(),
        nn.DisconnectByTimeout(), nn.UnrecognizedRequest(b"x"),
    ]
    for m in msgs:
        data = nn.encode_packet(m)
        assert nn.parse_packet(data, None) == m, m
    assert nn.Response.of_text("abc").text == "abc" and nn.Response.of_text("abc").as_int is None
    assert nn.Response.of_float(120.0).as_float == 120.0
    # the SDK's Python client sends a NUL past the declared payload length: tolerated
    assert nn.parse_packet(struct.pack("<HH", nn.NAT_KEEPALIVE, 0) + b"\0", None) == nn.KeepAlive()
    with pytest.raises(nn.NatNetError):
        nn.encode_frame(nn.Frame(1, rigid_bodies=[nn.RigidBody(1, (0, 0), (0, 0, 0, 1))]), (3, 0))
    for bad in (nn.Frame(1, marker_sets=[nn.MarkerSet(5, [])]), nn.Frame(2 ** 40), nn.Frame("x")):
        with pytest.raises(nn.NatNetError):
            nn.encode_frame(bad, (4, 1))
    with pytest.raises(nn.NatNetError):
        nn.encode_packet(object())
    with pytest.raises(nn.NatNetError, match="limit"):
        nn.encode_frame(nn.Frame(1, unlabeled_markers=[(0.0, 0.0, 0.0)] * 6000), (3, 0))


def test_natnet_4_1_layout_built_by_hand():
    """A 4.1 frame packed field by field from the SDK's description (independent of the
    encoder): every section's count is followed by its byte size; assets come after
    skeletons; the precision timestamp sits between the transmit timestamp and params."""
    rb = struct.pack("<i7ffH", 3, 1, 2, 3, 0, 0, 0, 1, 0.5, 1)
    lab = struct.pack("<i4fHf", (3 << 16) | 1, 1, 2, 3, 0.25, 2, 0.125)
    asset = struct.pack("<ii", 7, 1) + struct.pack("<i7ffH", 8, 0, 0, 0, 0, 0, 0, 1, 0, 1) + \
        struct.pack("<i", 1) + struct.pack("<i4fHf", 9, 1, 1, 1, 0.5, 4, 0.25)
    body = (struct.pack("<i", 42)
            + struct.pack("<ii", 0, 0)  # marker sets
            + struct.pack("<ii", 1, 12) + struct.pack("<3f", 0.5, 0.5, 0.5)  # other markers
            + struct.pack("<ii", 1, len(rb)) + rb  # rigid bodies
            + struct.pack("<ii", 0, 0)  # skeletons
            + struct.pack("<ii", 1, len(asset)) + asset  # assets
            + struct.pack("<ii", 1, len(lab)) + lab  # labelled markers
            + struct.pack("<ii", 0, 0) + struct.pack("<ii", 0, 0)  # force plates, devices
            + struct.pack("<IIdQQQII", 5, 6, 1.25, 100, 110, 120, 123, 456)
            + struct.pack("<HI", 2, 0))
    data = struct.pack("<HH", 7, len(body)) + body
    f = nn.parse_packet(data, (4, 1))
    assert f.frame_number == 42 and f.unlabeled_markers == [(0.5, 0.5, 0.5)]
    assert f.rigid_bodies == [nn.RigidBody(3, (1, 2, 3), (0, 0, 0, 1), 0.5, 1)]
    assert f.assets == [nn.Asset(7, [nn.AssetRigidBody(8, (0, 0, 0), (0, 0, 0, 1), 0.0, 1)],
                                 [nn.AssetMarker(9, (1, 1, 1), 0.5, 4, 0.25)])]
    assert f.labeled_markers == [nn.LabeledMarker((3 << 16) | 1, (1, 2, 3), 0.25, 2, 0.125)]
    assert (f.timecode, f.timecode_sub, f.timestamp) == (5, 6, 1.25)
    assert (f.camera_mid_exposure_timestamp, f.camera_data_received_timestamp,
            f.transmit_timestamp) == (100, 110, 120)
    assert (f.precision_timestamp_secs, f.precision_timestamp_frac_secs) == (123, 456)
    assert f.tracked_models_changed is True and f.is_recording is False
    assert nn.encode_frame(f, (4, 1)) == data
    assert nn.encode_frame(f, (4, 2)) == data  # 4.2 frames are laid out like 4.1
    # a wrong section size is caught
    bad = bytearray(data)
    struct.pack_into("<i", bad, 4 + 4 + 8 + 4, 13)
    with pytest.raises(nn.NatNetError, match="size prefix"):
        nn.parse_packet(bytes(bad), (4, 1))


f32s = st.floats(width=32, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(f32s, f32s, f32s)
quat = st.tuples(f32s, f32s, f32s, f32s)
i32 = st.integers(-2 ** 31, 2 ** 31 - 1)
u16 = st.integers(0, 0xFFFF)
names = st.text(st.characters(blacklist_characters="\0", blacklist_categories=("Cs",)), max_size=12)


@st.composite
def random_frames(draw):
    v = draw(st.sampled_from(STREAM_VERSIONS))
    rbs = draw(st.lists(st.builds(nn.RigidBody, i32, vec3, quat, f32s, u16), min_size=1, max_size=8))
    f = nn.Frame(
        frame_number=draw(i32),
        marker_sets=draw(st.lists(st.builds(nn.MarkerSet, names, st.lists(vec3, max_size=4)), max_size=3)),
        unlabeled_markers=draw(st.lists(vec3, max_size=4)),
        rigid_bodies=rbs,
        skeletons=draw(st.lists(st.builds(nn.Skeleton, i32, st.lists(
            st.builds(nn.RigidBody, i32, vec3, quat, f32s, u16), max_size=3)), max_size=2)),
        labeled_markers=draw(st.lists(st.builds(nn.LabeledMarker, i32, vec3, f32s, u16, f32s), max_size=5)),
        force_plates=draw(st.lists(st.builds(nn.ForcePlate, i32, st.lists(st.lists(f32s, max_size=3),
                                                                          max_size=2)), max_size=2)),
        devices=draw(st.lists(st.builds(nn.Device, i32, st.lists(st.lists(f32s, max_size=3),
                                                                 max_size=2)), max_size=2)),
        timecode=draw(st.integers(0, 2 ** 32 - 1)), timecode_sub=draw(st.integers(0, 2 ** 32 - 1)),
        timestamp=draw(st.floats(allow_nan=False)),
        camera_mid_exposure_timestamp=draw(st.integers(0, 2 ** 64 - 1)),
        camera_data_received_timestamp=draw(st.integers(0, 2 ** 64 - 1)),
        transmit_timestamp=draw(st.integers(0, 2 ** 64 - 1)),
        params=draw(u16),
    )
    if v >= (4, 1):
        f.assets = draw(st.lists(st.builds(
            nn.Asset, i32, st.lists(st.builds(nn.AssetRigidBody, i32, vec3, quat, f32s, u16), max_size=2),
            st.lists(st.builds(nn.AssetMarker, i32, vec3, f32s, u16, f32s), max_size=2)), max_size=2))
        f.precision_timestamp_secs = draw(st.integers(0, 2 ** 32 - 1))
        f.precision_timestamp_frac_secs = draw(st.integers(0, 2 ** 32 - 1))
    return v, f


@settings(max_examples=150, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(random_frames())
def test_random_frames_round_trip(vf):
    v, f = vf
    assert nn.parse_packet(nn.encode_frame(f, v), v) == f


# --- (5) byte-exact re-encoding of real packets ---------------------------------------------------
V3_FILES = ["connect_packet_v3.bin", "discovery_packet_v3.bin", "echorequest_packet_v3.bin",
            "echoresponse_packet_v3.bin", "mocapframe_packet_occluded_v3.bin",
            "mocapframe_packet_v3.bin", "modeldef_packet_v3.bin", "requestmodeldef_packet_v3.bin",
            "serverinfo_packet_v3.bin"]


def zero_name_padding(data: bytes) -> bytes:
    """Motive leaves stack garbage after the NUL of the 256-byte name in a
    serverinfo; it carries nothing, and the encoder writes zeros there."""
    name = data[4:260]
    nul = name.index(b"\0")
    return data[:4] + name[:nul].ljust(256, b"\0") + data[260:]


@pytest.mark.parametrize("name", V3_FILES)
def test_real_v3_packets_reencode_byte_exact(data_dir, name):
    raw = v3(data_dir, name)
    msg = nn.parse_packet(raw, (3, 0))
    out = nn.encode_packet(msg, (3, 0))
    if isinstance(msg, nn.ServerInfo):
        assert out != raw  # the real one has garbage in the name padding ...
        assert out == zero_name_padding(raw)  # ... everything else is exact
    else:
        assert out == raw


def test_every_session_datagram_reencodes_byte_exact(session):
    n = 0
    for p in session:
        msg = nn.parse_packet(p.payload, (3, 0))
        out = nn.encode_packet(msg, (3, 0))
        want = zero_name_padding(p.payload) if isinstance(msg, nn.ServerInfo) else p.payload
        assert out == want
        n += 1
    assert n == 550
