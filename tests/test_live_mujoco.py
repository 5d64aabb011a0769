"""The live view in the MuJoCo world: `pack sim --world mujoco --live` and `pack hil --world mujoco
--live` publish MuJoCo's poses (headless: a Foxglove SDK v1 client of tests/live_client.py reads
them, the `pack` process is tests/test_live.py's helper)."""
import pytest

import needs  # noqa: E402  (tests/needs.py: a test-extra module missing fails, not skips)

needs.module("mujoco")
needs.module("foxglove")
needs.module("websockets")
from live_client import Client  # noqa: E402
from sim_harness import runner  # noqa: E402
from sim_harness.scenario import load  # noqa: E402
from test_live import Pack, by_tick  # noqa: E402  (the live-view tests' process helper)

pytestmark = pytest.mark.filterwarnings("ignore:connect\\(\\) must be used as a context manager")


def frames_by_tick(client):
    ticks = by_tick(client)
    return [(ticks[t], {f["child_frame_id"]: f["translation"] for f in m["transforms"]})
            for t, m in client.json("/tf")]


def watch(pack, *topics):
    client = None
    try:
        client = Client(pack.port(120))
        client.subscribe(*topics)
        assert pack.wait(300) == 0, pack.err
    finally:
        if client is not None:
            client.close()
        pack.close()
    return client


def test_pack_sim_live_in_mujoco_shows_mujocos_poses(tmp_path):
    sc = load("balance")
    phys = runner.run(sc, horizon_s=1.0, world="mujoco")
    kin = runner.run(sc, horizon_s=1.0)
    pack = Pack("sim", "--scenario", "balance", "--world", "mujoco", "--duration-s", "1", "--out", str(tmp_path),
                "--live", "0", "--live-speed", "0", "--live-wait-s", "60")
    client = watch(pack, "/tf", "/pack/tilt", "/pack/log")
    got = frames_by_tick(client)
    assert len(got) >= 0.8 * len(phys.trace.t), (len(got), pack.lines)
    worst_mujoco = worst_kinematic = 0.0
    for k, frames in got:
        for j in range(3):
            p = frames["node%d" % j]
            for c, axis in enumerate("xyz"):
                worst_mujoco = max(worst_mujoco, abs(p[axis] - phys.trace.nodes[k][3 * j + c]))
                worst_kinematic = max(worst_kinematic, abs(p[axis] - kin.trace.nodes[k][3 * j + c]))
        for i in range(6):
            p = frames["robot%d" % i]
            worst_mujoco = max(worst_mujoco, abs(p["x"] - phys.trace.agents[k][2 * i]),
                               abs(p["y"] - phys.trace.agents[k][2 * i + 1]))
    assert worst_mujoco < 1e-9  # MuJoCo's own poses (the same run in another process)
    assert worst_kinematic > 1e-4  # not the kinematic world's
    assert any("mujoco world" in m["message"] for _, m in client.json("/pack/log"))


def test_pack_hil_live_in_mujoco_shows_mujocos_poses(tmp_path):
    phys = runner.run(load("balance"), horizon_s=2.0, world="mujoco")
    pack = Pack("hil", "--scenario", "balance", "--world", "mujoco", "--duration-s", "2",
                "--json", str(tmp_path / "hil.json"), "--live", "0")
    client = watch(pack, "/tf", "/pack/tilt", "/pack/robots")
    got = frames_by_tick(client)
    assert got, (pack.lines, pack.err)
    worst = max(abs(frames["robot%d" % i][a] - phys.trace.agents[k][2 * i + c])
                for k, frames in got for i in range(6) for c, a in enumerate("xy"))
    assert worst < 1e-8  # the robots' own run in MuJoCo, float32 on the wire
    last = client.json("/pack/robots")[-1][1]["robots"]
    assert [r["state"] for r in last] == ["running"] * 6
