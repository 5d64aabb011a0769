"""The live view (`--live`, host/live/) as a Foxglove client sees it: a WebSocket client on
loopback speaks the SDK's subprotocol, subscribes, decodes the binary data frames (opcode 1,
u32 subscription id, u64 log time, payload) and the JSON and protobuf messages in them, and
checks them against the simulator's and the relay's own numbers; a client that joins mid-run
gets only what is logged after it subscribed; a client that reads nothing, or vanishes, does not
slow the run. Every process is ended by its pid, every wait bounded."""
import json
import os
import re
import subprocess
import sys
import threading
import time

import pytest

import waiting
from sim_harness import runner
from sim_harness.scenario import load

import needs  # noqa: E402  (tests/needs.py: a test-extra module missing fails, not skips)

websockets = needs.module("websockets")
needs.module("foxglove")
from websockets.sync.client import connect  # noqa: E402
from live_client import SUB, Client, SilentClient, cylinder, scene_entities  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore:connect\\(\\) must be used as a context manager")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LIVE_LINE = re.compile(r"live: Foxglove WebSocket on ws://([\d.]+):(\d+)")


# ---- the `pack` process ------------------------------------------------------------------------
class Pack:
    """`pack ARGS` as a subprocess, its stdout read line by line; ended by its pid."""

    def __init__(self, *args):
        self.proc = subprocess.Popen([sys.executable, "-m", "host.cli", *args], cwd=ROOT, text=True, bufsize=1,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"))
        self.lines, self.err, self.readers = [], [], []
        for stream, into in ((self.proc.stdout, self.lines), (self.proc.stderr, self.err)):
            t = threading.Thread(target=lambda s=stream, o=into: [o.append(x.rstrip("\n")) for x in s], daemon=True)
            t.start()
            self.readers.append(t)

    def port(self, timeout_s=60):
        def found():
            for line in list(self.lines):
                m = LIVE_LINE.search(line)
                if m:
                    return int(m.group(2))
            assert self.proc.poll() is None, (self.lines, self.err)
            return None
        return waiting.wait_until(found, timeout_s, "the live view's address")

    def wait(self, timeout_s=120):
        rc = self.proc.wait(timeout_s)
        for t in self.readers:
            t.join(10)
        return rc

    def line(self, prefix):
        return next((x for x in self.lines if x.startswith(prefix)), None)

    def close(self):
        waiting.end_process(self.proc)


def by_tick(client):
    """{log time: tick} from /pack/tilt; every live message of one tick has its log time."""
    return {t: m["tick"] for t, m in client.json("/pack/tilt")}


# ---- the tests -------------------------------------------------------------------------------------
def test_the_sim_live_view_speaks_foxglove_sdk_v1_and_shows_the_simulators_poses(tmp_path):
    out = tmp_path
    sc = load("balance")
    ref = runner.run(sc, horizon_s=1.0)
    pack = Pack("sim", "--scenario", "balance", "--duration-s", "1", "--out", str(out),
                "--live", "0", "--live-speed", "0", "--live-wait-s", "60")
    client = None
    try:
        port = pack.port()
        # the Foxglove SDK 0.30 answers the old subprotocol with HTTP 400, no connection
        with pytest.raises(websockets.exceptions.InvalidStatus) as no:
            connect("ws://127.0.0.1:%d" % port, subprotocols=["foxglove.websocket.v1"], open_timeout=10)
        assert no.value.response.status_code == 400
        client = Client(port)
        assert client.ws.subprotocol == SUB
        topics = ("/tf", "/scene", "/pack/tilt", "/pack/nodes", "/pack/robots", "/pack/log")
        waiting.wait_until(lambda: all(t in client.channels for t in topics), 10, "the channels")
        c = client.channels
        assert (c["/tf"]["encoding"], c["/tf"]["schemaName"]) == ("json", "foxglove.FrameTransforms")
        assert (c["/scene"]["encoding"], c["/scene"]["schemaName"]) == ("protobuf", "foxglove.SceneUpdate")
        assert c["/pack/log"]["schemaName"] == "foxglove.Log"
        client.subscribe(*topics)
        assert pack.wait(120) == 0, pack.err
        waiting.wait_until(lambda: client.closed, 10, "the server to close")
    finally:
        if client is not None:
            client.close()
        pack.close()
    ticks = by_tick(client)
    n = len(ref.trace.t)
    assert len(ticks) >= 0.8 * n, (len(ticks), n)  # a reading client gets (nearly) every tick
    checked = 0
    for log_time, msg in client.json("/tf"):
        k = ticks[log_time]
        frames = {f["child_frame_id"]: f for f in msg["transforms"]}
        assert all(f["parent_frame_id"] == "world" for f in frames.values())
        for i in range(6):
            p = frames["robot%d" % i]["translation"]
            assert (p["x"], p["y"]) == (ref.trace.agents[k][2 * i], ref.trace.agents[k][2 * i + 1]), (k, i)
        for j in range(3):
            p = frames["node%d" % j]["translation"]
            assert (p["x"], p["y"], p["z"]) == tuple(ref.trace.nodes[k][3 * j:3 * j + 3]), (k, j)
        load_c = frames["load"]["translation"]
        assert abs(load_c["z"] - sum(ref.trace.nodes[k][3 * j + 2] for j in range(3)) / 3) < 1e-12
        checked += 1
    assert checked >= 0.8 * n
    for log_time, m in client.json("/pack/tilt"):
        assert m["tilt_deg"] == ref.trace.tilt[m["tick"]]
        assert m["below_2deg"] == (m["tilt_deg"] < 2.0)
    nodes = client.json("/pack/nodes")
    assert nodes and all(len(m["z_m"]) == 3 for _, m in nodes)
    scenes = [p for top, _t, p in client.data if top == "/scene"]
    assert scenes
    ents = {}
    for payload in scenes:  # the moving entities at 10 Hz, the obstacles, goal and route every 2 s
        ents.update(scene_entities(payload))
    assert "obstacles" in scene_entities(scenes[0])  # the first scene has them all
    assert {"robot%d" % i for i in range(6)} | {"load", "rods", "obstacles"} <= set(ents)  # balance: no goal
    x, y, colour = cylinder(ents["robot0"])
    assert colour[1] > colour[0] and colour[1] > colour[2]  # running: green
    robots = client.json("/pack/robots")
    assert robots and [r["state"] for r in robots[-1][1]["robots"]] == ["running"] * 6
    assert any("sim: goal reached" in m["message"] for _, m in client.json("/pack/log"))


def test_a_client_joining_mid_run_gets_only_what_is_logged_after_it_subscribed(tmp_path):
    out = tmp_path
    pack = Pack("sim", "--scenario", "balance", "--duration-s", "4", "--out", str(out),
                "--live", "127.0.0.1:0", "--live-speed", "1", "--live-wait-s", "60")
    first = late = None
    try:
        port = pack.port()
        first = Client(port)
        first.subscribe("/pack/tilt", "/tf")
        waiting.wait_until(lambda: max(by_tick(first).values(), default=-1) >= 50, 30, "tick 50 (1 s into the run)")
        late = Client(port)
        waiting.wait_until(lambda: "/pack/tilt" in late.channels, 10, "the late client's channels")
        seen = max(by_tick(first).values())  # logged before the late client subscribed
        subscribed_ns = time.time_ns()
        late.subscribe("/pack/tilt", "/tf")
        assert pack.wait(60) == 0, pack.err
        waiting.wait_until(lambda: late.closed and first.closed, 10, "the server to close")
    finally:
        for c in (first, late):
            if c is not None:
                c.close()
        pack.close()
    got = by_tick(late)
    assert got, "the late client got nothing"
    assert min(got.values()) > seen  # nothing logged before it subscribed
    assert min(got) >= subscribed_ns - 5_000_000  # log times: the same host's clock (5 ms slack)
    # from where it joined, it got what the first client got, tick for tick, same bytes
    early = {t: p for top, t, p in first.data if top == "/tf" and t in got}
    assert early and {t: p for top, t, p in late.data if top == "/tf" and t in early} == early
    assert sorted(got.values()) == list(range(min(got.values()), max(got.values()) + 1))


def _sim_wall(out, clients):
    """Run 60 s of the obstacle course unpaced with --live, with `clients(port)` attached first;
    the wall time of the run the process reports."""
    args = ["sim", "--scenario", "obstacle-course", "--duration-s", "60", "--out", str(out),
            "--live", "0", "--live-speed", "0"]
    pack = Pack(*args, *(["--live-wait-s", "60"] if clients else []))
    attached = []
    try:
        port = pack.port()
        if clients:
            attached = clients(port)
        assert pack.wait(300) in (0, 2), pack.err  # 2: the course is not done in 60 s
    finally:
        for c in attached:
            c.close()
        pack.close()
    line = pack.line("live: 3001 ticks in")
    assert line, pack.lines
    return float(line.split(" in ")[1].split()[0])


def test_a_client_that_reads_nothing_or_vanishes_does_not_slow_the_run(tmp_path):
    def reading(port):
        c = Client(port)
        c.subscribe(*sorted(c.channels or waiting.wait_until(lambda: c.channels, 10, "channels")))
        return [c]

    def silent(port):
        quiet, gone = SilentClient(port), SilentClient(port)
        gone.vanish()
        return [quiet]

    alone = _sim_wall(tmp_path, None)
    read = _sim_wall(tmp_path, reading)
    stuck = _sim_wall(tmp_path, silent)
    print("obstacle course, 3001 ticks unpaced with --live: %.2f s alone, %.2f s with a reading client, "
          "%.2f s with one reading nothing (and one vanished)" % (alone, read, stuck))
    assert stuck <= 1.5 * read + 0.5, (alone, read, stuck)


def test_the_relays_live_view_shows_what_the_relay_sees_and_the_recording_still_holds_it(tmp_path, monkeypatch):
    """`pack relay --live 0 --record`: the fake Motive's still pack (the balance start) comes out
    on /tf as the relay tracks it, the stand-in robots that never answer are warned of on
    /pack/log and stay `unknown` on /pack/robots, an operator's e-stop is logged there too, and
    the recording is whole."""
    from host.fleet import oplog
    from relay_rig import RelayRig
    from sim_harness.placement import start_configuration
    st = start_configuration(load("balance"))
    rec = tmp_path / "session.mcap"
    monkeypatch.setenv("PACK_HOME", str(tmp_path / "home"))
    with RelayRig(tmp_path, record=rec, extra_args=["--live", "0"]) as rig:
        port = waiting.wait_until(lambda: next((int(m.group(2)) for m in (LIVE_LINE.search(x) for _, x in list(rig.lines))
                                                if m), None), 10, "the live view's address")
        client = Client(port)
        try:
            client.subscribe("/tf", "/pack/tilt", "/pack/robots", "/pack/log", "/scene")
            waiting.wait_until(lambda: len(client.json("/tf")) >= 5, 20, "poses")
            assert oplog.append(oplog.entry("estop", {}, range(6), True, "pack estop", True))  # as `pack estop` logs it
            waiting.wait_until(lambda: len(client.json("/tf")) >= 20 and client.json("/pack/robots")
                               and any("no telemetry" in m["message"] for _, m in client.json("/pack/log"))
                               and any(m["message"].startswith("operator: estop from pack estop to robots 0 1 2 3 4 5")
                                       and m["name"] == "operator" for _, m in client.json("/pack/log")),
                               20, "poses, robots, a warning from the relay and the operator's e-stop")
            assert rig.end() == 130
        finally:
            client.close()
    for _t, msg in client.json("/tf"):
        frames = {f["child_frame_id"]: f["translation"] for f in msg["transforms"]}
        for i in range(6):
            p = frames["robot%d" % i]
            assert abs(p["x"] - st.ax[i]) < 1e-6 and abs(p["y"] - st.ay[i]) < 1e-6, (i, p)
        for j in range(3):
            p = frames["node%d" % j]
            assert max(abs(p[k] - st.nodes[j][n]) for n, k in enumerate("xyz")) < 1e-6, (j, p)
    tilts = client.json("/pack/tilt")
    assert tilts and all(abs(m["tilt_deg"] - tilts[0][1]["tilt_deg"]) < 1e-6 for _, m in tilts)
    assert [r["state"] for r in client.json("/pack/robots")[-1][1]["robots"]] == ["unknown"] * 6
    ticks = [m["tick"] for _, m in tilts]
    assert ticks == sorted(ticks) and len(set(ticks)) == len(ticks)
    from mcap.reader import make_reader
    with open(rec, "rb") as f:
        counts = make_reader(f).get_summary().statistics.channel_message_counts
        topics = {c.id: c.topic for c in make_reader(open(rec, "rb")).get_summary().channels.values()}
    got = {topics[k]: n for k, n in counts.items()}
    assert got["/mocap/frame"] >= 20 and got["/tf"] == got["/mocap/frame"] and got["/relay/packet"] > 0
    assert got["/pack/operator"] == 1  # passed on to the recording


def test_pack_replay_live_shows_the_recorded_session_again(tmp_path):
    """`pack replay --through relay --live`: the recorded frames through a fresh relay, shown as
    `pack relay --live` shows them (the still balance start)."""
    from relay_rig import RelayRig
    from sim_harness.placement import start_configuration
    st = start_configuration(load("balance"))
    rec = tmp_path / "session.mcap"
    with RelayRig(tmp_path, record=rec) as rig:
        rig.wait(lambda: rig.count(0) >= 100, 20)
        assert rig.end() == 130
    pack = Pack("replay", str(rec), "--config", str(rig.config), "--speed", "1", "--quiet", "--live", "0")
    client = None
    try:
        client = Client(pack.port())
        client.subscribe("/tf", "/pack/tilt")
        assert pack.wait(60) == 0, pack.err
    finally:
        if client is not None:
            client.close()
        pack.close()
    got = client.json("/tf")
    assert got, pack.lines
    for _t, msg in got:
        frames = {f["child_frame_id"]: f["translation"] for f in msg["transforms"]}
        assert all(abs(frames["robot%d" % i]["x"] - st.ax[i]) < 1e-6 for i in range(6))


def test_pack_hil_live_shows_the_robots_own_telemetry(tmp_path):
    """`pack hil --live`: six firmware robots on MicroPython; /pack/robots says what their
    telemetry says (running, nothing missed, every setpoint answered)."""
    pack = Pack("hil", "--scenario", "balance", "--duration-s", "4", "--json", str(tmp_path / "hil.json"),
                "--live", "0")
    client = None
    try:
        client = Client(pack.port(120))
        client.subscribe("/tf", "/pack/robots")
        assert pack.wait(300) == 0, pack.err
    finally:
        if client is not None:
            client.close()
        pack.close()
    robots = client.json("/pack/robots")
    assert robots and client.json("/tf"), (pack.lines, pack.err)
    last = robots[-1][1]["robots"]
    assert [r["state"] for r in last] == ["running"] * 6
    assert all(r["missed"] == 0 and r["link"] == 1.0 and len(r["wheels"]) == 3 for r in last)


def test_the_shipped_layout_shows_the_live_channels():
    """docs/foxglove/pack.json: a 3-D panel on /scene and /tf, the tilt plot with 2 degrees in
    its title, the robot table and the log, every topic one the live view serves, every panel
    placed."""
    from host.live.channels import CHANNELS
    doc = json.loads(open(os.path.join(ROOT, "docs", "foxglove", "pack.json")).read())
    panels = doc["configById"]
    kinds = {k.split("!")[0]: v for k, v in panels.items()}
    assert set(kinds) == {"3D", "Plot", "Table", "RosOut"}
    assert set(kinds["3D"]["topics"]) == {"/scene", "/tf"} and kinds["3D"]["followTf"] == "load"
    assert [s["value"].split(".")[0] for s in kinds["Plot"]["paths"]][0] == "/pack/tilt" and "2" in kinds["Plot"]["title"]
    assert kinds["Table"]["topicPath"].startswith("/pack/robots") and kinds["RosOut"]["topicToRender"] == "/pack/log"
    used = {s["value"].split(".")[0] for s in kinds["Plot"]["paths"]} | set(kinds["3D"]["topics"]) | {
        kinds["Table"]["topicPath"].split(".")[0], kinds["RosOut"]["topicToRender"]}
    assert used <= set(CHANNELS)

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])
    assert sorted(leaves(doc["layout"])) == sorted(panels)


def test_the_relay_keeps_its_rate_with_a_client_that_reads_nothing_and_one_that_vanishes(tmp_path):
    """`pack relay --live`: two clients subscribe to every channel; one never reads, the other
    drops its connection mid-run. Every robot still gets its 50 packets a second, without a gap
    longer than a few periods, and the relay ends normally."""
    from relay_rig import RelayRig
    with RelayRig(tmp_path, extra_args=["--live", "0"]) as rig:
        port = waiting.wait_until(lambda: next((int(m.group(2)) for m in (LIVE_LINE.search(x) for _, x in list(rig.lines))
                                                if m), None), 10, "the live view's address")
        quiet, gone = SilentClient(port), SilentClient(port)
        try:
            t0 = time.monotonic()
            waiting.wait_until(lambda: time.monotonic() - t0 >= 1.0 and rig.count(0, t0) >= 50, 10, "a second of packets")
            gone.vanish()
            t1 = time.monotonic()
            waiting.wait_until(lambda: rig.count(0, t1) >= 100, 10, "two more seconds of packets")
            t2 = time.monotonic()
            assert rig.end() == 130
        finally:
            quiet.close()
    for i in range(6):
        ts = [t for t, _v, _m in rig.measurements(i) if t0 <= t <= t2]
        rate = len(ts) / (t2 - t0)
        gap = max(b - a for a, b in zip([t0] + ts, ts + [t2]))
        assert rate >= 40 and gap < 0.2, (i, rate, gap)
