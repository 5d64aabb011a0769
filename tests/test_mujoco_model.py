"""The MuJoCo world's model (sim_harness.worlds.mujoco_model) against the statics at rest: the two
worlds compute rod forces independently (MuJoCo's constraint solver, a 6x6 balance)."""
import numpy as np
import pytest

from kinematics_helpers import agents_of, nodes_of, random_start
from shared_algo.params import geometry
from sim_harness.worlds import bodies, cspace, statics

import needs  # noqa: E402  (tests/needs.py: a test-extra module missing fails, not skips)

mujoco = needs.module("mujoco")
from sim_harness.worlds import mujoco_model  # noqa: E402  (needs mujoco)

REST_STEPS = 1000  # 1 s at 1 ms (settled to 1e-6 N in 0.5 s on the lab rig)


def settled(preset, agents, nodes, body):
    p = mujoco_model.MujocoPack(geometry(preset), body, agents, nodes)
    p.step(REST_STEPS)
    return p


def test_the_model_is_written_in_the_assembled_pose():
    g = geometry("lab")
    a, n = cspace.unpack(cspace.nominal_configuration(g))
    p = mujoco_model.MujocoPack(g, bodies.bodies("lab"), a, n)
    ma, mn = p.posture()
    np.testing.assert_allclose(ma, a, atol=1e-12)
    np.testing.assert_allclose(mn, n, atol=1e-12)
    assert p.anchor_error_m() < 1e-9
    assert p.model.opt.timestep == 0.001
    # per robot: its drive's pad on two slides and the robot free on it (7); a ball joint per
    # rod (4); the load free (7)
    assert p.model.nq == 6 * (2 + 7) + 6 * 4 + 7 and p.model.neq == 6
    # every robot stands on its three wheels, level
    mujoco.mj_forward(p.model, p.data)
    assert p.data.ncon == 18
    assert p.robot_tilts_deg().max() < 1e-9


def test_the_robots_stand_on_their_wheels_at_rest():
    g = geometry("lab")
    a, n = cspace.unpack(cspace.nominal_configuration(g))
    p = settled("lab", a, n, bodies.bodies("lab"))
    assert p.data.ncon == 18  # three wheels each on the floor
    lift = p.wheel_lifts_m()
    assert (lift < 0.0).all() and (lift > -1e-4).all()  # pressed in by micrometres, not lifted
    assert p.robot_tilts_deg().max() < 0.05
    assert np.abs(p.wheel_slips_m()).max() < 1e-5


@pytest.mark.parametrize("preset", ["lab", "paper-sim"])
def test_rod_forces_at_rest_agree_with_the_statics_within_1_percent(preset):
    # 10 random assembled postures per preset (20 in all), a 1.3 kg load off its centroid and
    # 0.2 kg rods (their weight in both worlds); drives strong enough to hold every robot (the
    # preset's 3 N would let paper-sim's robots slide: see the next test)
    # (and robots that stand: a floor that grips, mu 3, and 3 kg robots; with 0.5 paper-sim's
    # wheels would slip, and with 1 kg one lab robot's tipping margin is -0.07 N m)
    body = bodies.bodies(preset, dict(load_mass_kg=1.3, rod_mass_kg=0.2, drive_force_n=50.0,
                                      mu=3.0, robot_mass_kg=3.0, load_com_m=(0.02, -0.01, 0.01)))
    g = geometry(preset)
    for seed in range(10):
        pack = random_start(preset, seed).pack
        p = settled(preset, agents_of(pack), nodes_of(pack), body)
        assert np.abs(p.data.qvel).max() < 1e-3  # at rest
        assert p.anchor_error_m() < 1e-4
        a, n = p.posture()  # where MuJoCo's softness and servos let the pack settle
        want = statics.solve(a, n, g, body).forces_n
        got = p.rod_forces()
        scale = np.abs(want).max()
        assert np.abs(got - want).max() <= 0.01 * scale, (seed, got, want)
        # and the sign agrees rod by rod wherever the force is not small
        big = np.abs(want) > 0.05 * scale
        assert (np.sign(got[big]) == np.sign(want[big])).all()


def test_compression_is_positive_in_mujoco_too():
    # level lab posture, light rods: every rod pushes, 0.5 * 9.81 / (6 * 0.33 / 0.35) = 0.8670 N
    g = geometry("lab")
    a, n = cspace.unpack(cspace.nominal_configuration(g))
    body = bodies.bodies("lab", dict(rod_mass_kg=0.0))
    p = settled("lab", a, n, body)
    np.testing.assert_allclose(p.rod_forces(), 0.5 * 9.81 / (6 * 0.33 / 0.35), rtol=0.01)


def test_a_robot_the_statics_says_slides_loses_its_ground_in_mujoco():
    # paper-sim, random start 0, 1.3 kg load, 0.2 kg rods, the preset's 3 N drive: the statics
    # puts a rod's horizontal push above the drive's 3 N (a negative sliding margin); MuJoCo's
    # force-limited servos cannot hold that robot, and it is pushed off its place
    preset = "paper-sim"
    body = bodies.bodies(preset, dict(load_mass_kg=1.3, rod_mass_kg=0.2,
                                      load_com_m=(0.02, -0.01, 0.01)))
    pack = random_start(preset, 0).pack
    a, n = agents_of(pack), nodes_of(pack)
    st = statics.solve(a, n, geometry(preset), body)
    assert "slid" in st.failures() and st.push_n.max() > body["drive_force_n"]
    p = settled(preset, a, n, body)
    moved = np.linalg.norm(p.posture()[0] - a, axis=1)
    assert moved.max() > 0.01  # more than a centimetre
    # with the same robots holding (a lighter load: every margin positive) they stay put
    light = dict(body, load_mass_kg=0.2, rod_mass_kg=0.02)
    assert statics.solve(a, n, geometry(preset), light).failures() == []
    p = settled(preset, a, n, light)
    assert np.linalg.norm(p.posture()[0] - a, axis=1).max() < 1e-3


def _heavy_start():
    import random
    from sim_harness import scenario
    from sim_harness.placement import start_configuration
    sc = scenario.load("lab-heavy-load")
    st = start_configuration(sc, random.Random(sc.seed))
    return sc, agents_of(st.pack), nodes_of(st.pack), st.headings


@pytest.mark.parametrize("load_kg,mu,drive_n,predicted,tips,slips,yields", [
    (2.5, 0.5, 3.0, ["tipped", "slid"], True, None, True),   # the scenario: the drive gives way
    (2.5, 3.0, 100.0, ["tipped"], True, None, False),       # a strong drive on a gripping floor
    (1.2, 0.15, 100.0, ["slid"], False, True, False),       # a strong drive on a slippery floor
    (1.5, 0.5, 3.0, [], False, False, False),               # every margin safe
])
def test_mujoco_shows_the_robot_tip_or_slip_the_statics_predicts(load_kg, mu, drive_n, predicted,
                                                                 tips, slips, yields):
    # lab-heavy-load's lowered, tilted start, held for 0.5 s by the robots: the statics' verdict
    # on that posture, and what MuJoCo's contacts do with it: a robot tilting past 5 deg (a
    # wheel centimetres up), its wheels slipping on the floor (friction beaten), its drive's
    # pad pushed back (the drive beaten). (A robot that falls over moves its centre over its
    # pad by its fall, centimetres: no slip figure for it, slips None.)
    sc, a, n, headings = _heavy_start()
    body = dict(sc.body_params(), load_mass_kg=load_kg, mu=mu, drive_force_n=drive_n)
    assert statics.solve(a, n, sc.geometry, body).failures() == predicted
    p = mujoco_model.MujocoPack(sc.geometry, body, a, n, headings)
    p.wheel_slips_m()  # from here
    tilt = 0.0
    for _ in range(10):
        p.step(50)
        tilt = max(tilt, p.robot_tilts_deg().max())
    slip = np.hypot(*p.wheel_slips_m().T).max()
    pushed = max(np.hypot(*(p.data.xpos[b][:2] - a[i])) for i, b in enumerate(p.pad_ids))
    assert (tilt > mujoco_model.TIP_TILT_DEG) == tips, tilt
    assert (p.wheel_lifts_m().max() > 0.01) == tips
    assert slips is None or (slip > 0.01) == slips, slip
    assert (pushed > 0.01) == yields, pushed
    if not (tips or slips or yields):
        assert tilt < 0.5 and slip < 1e-3 and pushed < 3e-3


# ---- the MuJoCo world in the closed loop (runner.run(world="mujoco")) ------------------------

def _trace_gap(a, b):
    n = min(len(a.trace.t), len(b.trace.t))
    return max(np.abs(np.array(a.trace.nodes[k]) - np.array(b.trace.nodes[k])).max() for k in range(n))


@pytest.mark.parametrize("name", ["balance", "lab-balance"])
def test_the_same_controllers_balance_the_load_in_mujoco_as_in_the_kinematic_world(name):
    from sim_harness import runner, scenario
    sc = scenario.load(name)
    kin = runner.run(sc)
    phys = runner.run(sc, world="mujoco")
    k, m = kin.metrics.summary(), phys.metrics.summary()
    assert m["success"] and m["failures"] == [] and m["physical_failures"] == []
    assert m["first_below_2deg_s"] == pytest.approx(k["first_below_2deg_s"], abs=0.1)
    assert m["final_tilt_deg"] < 2.0
    # closed loop, so the worlds may drift apart; they stay within a few millimetres
    assert _trace_gap(kin, phys) < 0.005
    # MuJoCo's rods are soft: residuals of micrometres, allowed up to 0.1 mm in that world
    assert 1e-9 < m["max_residual_m"] < mujoco_model.RESIDUAL_BOUND_M
    # MuJoCo's robots keep their ground by its contacts, not only by the statics' say
    assert m["statics_physical_failures"] == [] and m["robot_max_tilt_deg"] < 0.5
    assert m["wheel_slip_max_m"] < 0.001 and m["ground_lost_window_max_m"] < mujoco_model.SLIDE_M / 2
    # MuJoCo's own rod forces beside the statics' (same samples, same postures): the same
    # forces within what the pack's accelerations add (a few newtons at the start's drop)
    assert m["mujoco_rod_max_compression_n"] == pytest.approx(m["rod_max_compression_n"], rel=0.5)
    assert m["rod_force_gap_rms_n"] < 0.15 and m["rod_force_gap_max_n"] < 2.5


def test_mujoco_s_own_rod_forces_in_a_run_agree_with_the_statics_where_the_pack_rests():
    # a MuJoCo world held still (every robot sent where it is) on the lab rig's level posture:
    # the run's own rod forces (efc_force of the connects) beside the statics' of the same
    # postures, sampled as a run samples them (sim_harness.worlds.statics.RodWatch)
    g = geometry("lab")
    body = bodies.bodies("lab")
    pack = random_start("lab", 3).pack
    w = mujoco_model.MujocoWorld(g, body, pack, 0.02)
    for _ in range(50):  # 1 s to settle
        w.move_agents(w.ax[:], w.ay[:])
    watch = statics.RodWatch(g, body, stride=1)
    for k in range(25):
        w.move_agents(w.ax[:], w.ay[:])
        watch.observe(0.02 * k, w)
    s = watch.summary()
    assert watch.world_samples == 25
    assert s["mujoco_rod_max_compression_n"] == pytest.approx(s["rod_max_compression_n"], rel=0.01)
    assert s["rod_force_gap_max_n"] < 0.01 * s["rod_max_compression_n"]
    assert s["rod_force_gap_rms_n"] <= s["rod_force_gap_max_n"]
    # the kinematic world has no rod forces of its own: no such figures
    kin = statics.RodWatch(g, body, stride=1)
    kin.observe(0.0, random_start("lab", 3).pack)
    assert "rod_force_gap_max_n" not in kin.summary()


def test_the_drive_bandwidth_sets_the_servo_and_a_slower_drive_lags_more():
    # [bodies] drive_tau_s: the velocity loop's time constant, m / kv (m: robot and pad)
    body = bodies.bodies("lab")
    kp, kv = mujoco_model.servo_gains(body)
    m = body["robot_mass_kg"] + mujoco_model.PAD_MASS_KG
    assert kv == pytest.approx(m / 0.01) and kp == pytest.approx(m / (5 * 0.01 ** 2), rel=1e-3)
    # one robot sent 1 mm in x in one 20 ms tick, from rest: the share done within the tick
    # (drives strong enough, on a floor gripping enough, that the force limit does not decide)
    g = geometry("lab")

    def done(tau):
        strong = dict(body, drive_tau_s=tau, drive_force_n=100.0, mu=20.0)
        w = mujoco_model.MujocoWorld(g, strong, random_start("lab", 3).pack, 0.02)
        for _ in range(25):
            w.move_agents(w.ax[:], w.ay[:])
        x0 = w.ax[0]
        w.move_agents([w.ax[0] + 0.001] + w.ax[1:], w.ay[:])
        return (w.ax[0] - x0) / 0.001
    fast, slow, slower = done(0.002), done(0.01), done(0.03)
    # measured: 0.74, 0.59, 0.25 of the step
    assert fast > slow > slower and slower < 0.4 < slow < 0.8


def test_an_unknown_world_is_refused_by_name():
    from sim_harness import runner, scenario
    with pytest.raises(ValueError, match="world: 'moon'"):
        runner.run(scenario.load("balance"), world="moon")


def test_pack_sim_runs_in_the_mujoco_world(tmp_path, capsys):
    import json
    from host.cli import main
    rc = main(["sim", "--scenario", "balance", "--world", "mujoco", "--out", str(tmp_path)])
    s = json.loads((tmp_path / "balance.json").read_text())
    assert rc == 0 and s["world"] == "mujoco" and s["success"]
    assert s["mujoco_rod_max_compression_n"] > 0.0 and s["rod_force_gap_rms_n"] < 0.15
    assert s["physical_failures"] == [] and s["robot_max_tilt_deg"] < 0.5
    out = capsys.readouterr().out
    assert "SUCCESS" in out
    assert "MuJoCo's rods: compression up to" in out and "MuJoCo's robots: tilt up to" in out
