"""`pack sim`'s figure has a panel of each rod's axial force against time (compression positive,
as sim_harness/worlds/statics.py): in the kinematic world the statics at its postures, in the
MuJoCo world MuJoCo's own constraint forces (with the statics at MuJoCo's posture beside them).
The PNG names its panels in its "Description" text chunk, which is what is read back here."""
import json

import numpy as np
from PIL import Image

from host.cli import main
from shared_algo.params import N_AGENTS
from sim_harness import record, runner, scenario
from sim_harness.figures import plots
from sim_harness.worlds import statics

import needs  # noqa: E402  (tests/needs.py: a test-extra module missing fails, not skips)

KINEMATIC_TITLE = "rod forces: statics at the kinematic posture"
MUJOCO_TITLE = "rod forces: MuJoCo's constraint forces"


def panels(png):
    with Image.open(png) as im:
        return im.text.get("Description", "")


def test_the_kinematic_runs_panel_is_the_statics_at_every_recorded_posture(tmp_path):
    sc = scenario.load("balance")
    run = runner.run(sc, horizon_s=2.0)
    assert run.trace.rods == []  # the kinematic world computes no forces of its own
    s = record.rod_force_series(run)
    assert s["source"] == "statics" and s["t"] == run.trace.t and s["statics"] == []
    for k in (0, len(run.trace.t) // 2, len(run.trace.t) - 1):  # the statics, solved independently
        a, n = run.trace.agents[k], run.trace.nodes[k]
        want = statics.solve(np.reshape(a, (N_AGENTS, 2)), np.reshape(n, (3, 3)), sc.geometry,
                             sc.body_params()).forces_n
        np.testing.assert_allclose(s["forces"][k], want, rtol=1e-9, atol=1e-9)
    assert min(s["forces"][-1]) > 0.0  # the level pack: every rod pushes (compression positive)
    png = plots.run_figure(run, tmp_path / "balance.png")
    text = panels(png)
    assert text.startswith("panels: ") and KINEMATIC_TITLE in text and "tilt (toggle controller)" in text
    assert "top view" in text


def test_the_mujoco_runs_panel_is_mujocos_own_constraint_forces(tmp_path):
    needs.module("mujoco")
    sc = scenario.load("balance")
    run = runner.run(sc, horizon_s=2.0, world="mujoco")
    s = record.rod_force_series(run)
    assert s["source"] == "mujoco" and "efc_force" in s["label"]
    assert len(s["t"]) == 21 and s["t"][:2] == [0.0, 0.1]  # every 5th tick: 10 Hz at 50 Hz
    assert s["statics_t"] == s["t"]
    got, want = np.array(s["forces"]), np.array(s["statics"])
    # moving, MuJoCo's forces carry the load's inertia (0.32 N off the statics at the start);
    # at rest, levelled, they are the statics at MuJoCo's posture (3e-7 of the largest, measured)
    assert np.abs(got[0] - want[0]).max() > 0.05
    assert np.abs(got[-1] - want[-1]).max() < 1e-3 * np.abs(want[-1]).max()
    assert (got[-1] > 0).all()
    text = panels(plots.run_figure(run, tmp_path / "balance.png"))
    assert MUJOCO_TITLE in text and KINEMATIC_TITLE not in text


def test_pack_sims_png_has_the_rod_force_panel(tmp_path):
    assert main(["sim", "--scenario", "balance", "--duration-s", "1", "--out", str(tmp_path)]) == 0
    assert KINEMATIC_TITLE in panels(tmp_path / "balance.png")
    assert json.loads((tmp_path / "balance.json").read_text())["world"] == "kinematic"
