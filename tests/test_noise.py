"""The simulator's measurement noise is one noisy rod measurement (runner.add_noise): the height
error has the std asked for, the horizontal error is what the same rod direction error makes it,
the measured node stays at rod length from the joint, and no noise changes nothing.

First order, with L the rod, e its elevation, sigma = s / (L cos e) the std of both angle errors
(s = noise_height_m): the node moves L cos e de up (std s), -L sin e de radially (std s tan e, the
same draw: correlation -1 with the height error) and L cos e da tangentially (std s)."""
import math
import random
import statistics

import pytest

from shared_algo.params import geometry
from shared_algo.sensing import Measurement
from sim_harness.studies import montecarlo
from sim_harness import runner, scenario

N = 20000


def _meas(g, reach, rise, azimuth):
    m = Measurement()
    m.node_dx = reach * math.cos(azimuth)
    m.node_dy = reach * math.sin(azimuth)
    m.node_z = g["joint_z_m"] + rise
    m.centre_dx, m.centre_dy, m.goal_dx, m.goal_dy = 0.1, -0.2, 1.0, 2.0
    return m


def _draws(g, reach, rise, azimuth, sd, seed=1):
    rng = random.Random(seed)
    ux, uy = math.cos(azimuth), math.sin(azimuth)
    dz, rad, tan, rods = [], [], [], []
    for _ in range(N):
        m = _meas(g, reach, rise, azimuth)
        runner.add_noise(m, rng, sd, 0.0, g["rod_m"], g["joint_z_m"])
        ex = m.node_dx - reach * ux
        ey = m.node_dy - reach * uy
        dz.append(m.node_z - g["joint_z_m"] - rise)
        rad.append(ex * ux + ey * uy)
        tan.append(-ex * uy + ey * ux)
        rods.append(math.sqrt(m.node_dx ** 2 + m.node_dy ** 2 + (m.node_z - g["joint_z_m"]) ** 2))
    return dz, rad, tan, rods


def _corr(a, b):
    ma, mb = statistics.fmean(a), statistics.fmean(b)
    sab = sum((x - ma) * (y - mb) for x, y in zip(a, b))
    return sab / math.sqrt(sum((x - ma) ** 2 for x in a) * sum((y - mb) ** 2 for y in b))


# (preset, elevation of the rod [deg]): the level paper-sim rod (45.5 deg), a low and a steep
# rod, and the lab rig (lower joints 0.11 m above the floor)
CASES = [("paper-sim", None), ("paper-sim", 20.0), ("paper-sim", 70.0), ("lab", None)]


@pytest.mark.parametrize("preset,elev_deg", CASES)
def test_height_error_has_the_std_asked_for_and_the_horizontal_error_follows(preset, elev_deg):
    g = geometry(preset)
    L = g["rod_m"]
    if elev_deg is None:
        rise = g["node_z_m"] - g["joint_z_m"]
        reach = g["reach_m"]
    else:
        rise = L * math.sin(math.radians(elev_deg))
        reach = L * math.cos(math.radians(elev_deg))
    sd = 0.002
    dz, rad, tan, rods = _draws(g, reach, rise, 2.3, sd)
    tan_e = rise / reach
    assert statistics.pstdev(dz) == pytest.approx(sd, rel=0.03)
    assert abs(statistics.fmean(dz)) < 0.05 * sd
    # tangential: L cos e * sigma = sd; radial: L sin e * sigma = sd tan e, from the same draw
    assert statistics.pstdev(tan) == pytest.approx(sd, rel=0.03)
    assert statistics.pstdev(rad) == pytest.approx(sd * tan_e, rel=0.03)
    assert _corr(rad, dz) < -0.99
    assert abs(_corr(tan, dz)) < 0.03 and abs(_corr(tan, rad)) < 0.03
    # the measured node is still on the rod's sphere around the lower joint
    assert max(abs(r - L) for r in rods) < 1e-12


def test_no_noise_changes_nothing_and_draws_nothing():
    g = geometry("lab")
    m = _meas(g, 0.2, 0.25, 0.7)
    before = dict(vars(m))
    rng = random.Random(3)
    state = rng.getstate()
    runner.add_noise(m, rng, 0.0, 0.0, g["rod_m"], g["joint_z_m"])
    assert vars(m) == before and rng.getstate() == state


def test_two_draws_per_measurement_whatever_it_holds():
    # the oracle's draws go to an empty Measurement: the rng must advance the same way
    g = geometry("paper-sim")
    a, b, ref = random.Random(9), random.Random(9), random.Random(9)
    runner.add_noise(_meas(g, g["reach_m"], 0.2, 1.0), a, 0.002, 0.0, g["rod_m"], g["joint_z_m"])
    runner.add_noise(Measurement(), b, 0.002, 0.0, g["rod_m"], g["joint_z_m"])
    runner.add_noise(Measurement(), b, 0.002, 0.0, 0.35, 0.11)  # an upright rod: no error
    ref.gauss(0.0, 1.0), ref.gauss(0.0, 1.0)
    assert a.getstate() == ref.getstate()
    ref.gauss(0.0, 1.0), ref.gauss(0.0, 1.0)
    assert b.getstate() == ref.getstate()
    # position noise: four more, on the other fields too
    c = random.Random(9)
    m = _meas(g, g["reach_m"], 0.2, 1.0)
    runner.add_noise(m, c, 0.002, 0.001, g["rod_m"], g["joint_z_m"])
    ref = random.Random(9)
    for _ in range(6):
        ref.gauss(0.0, 1.0)
    assert c.getstate() == ref.getstate()
    assert m.centre_dx != 0.1 and m.goal_dx == 1.0


@pytest.mark.parametrize("name", ["lab-balance", "balance"])
def test_the_simulator_measures_one_noisy_rod(name):
    # every noisy measurement a controller gets lies on its rod's sphere, and its height is off
    sc = scenario.load(name)
    sc.noise_height_m = 0.002
    g = sc.geometry
    seen = []

    class Spy:
        name = "spy"

        def __init__(self, agent, params):
            pass

        def step(self, m):
            seen.append((m.node_dx, m.node_dy, m.node_z))
            return 0.0, 0.0

    from shared_algo import controller
    controller.CONTROLLERS["spy"] = Spy
    try:
        r = runner.run(sc, controller="spy", horizon_s=0.4)
    finally:
        del controller.CONTROLLERS["spy"]
    assert len(seen) == 6 * 20
    for dx, dy, z in seen:
        assert abs(math.sqrt(dx * dx + dy * dy + (z - g["joint_z_m"]) ** 2) - g["rod_m"]) < 1e-12
    true_z = r.trace.nodes[0][2::3]
    errs = [z - true_z[(k % 6) >> 1] for k, (_, _, z) in enumerate(seen)]
    assert 0.0015 < statistics.pstdev(errs) < 0.0026


def test_the_oracle_sees_the_same_loss_pattern():
    # the oracle's noise draws keep every controller's loss pattern on a seed
    sc = montecarlo.study_scenario(horizon_s=0.6, noise_height_m=0.002, loss=0.3)
    seed = montecarlo.trial_seed(4, 2)
    held = {}
    for name in ("toggle", "oracle"):
        rng_calls = []
        orig = runner.add_noise

        def spy(m, rng, *a, _calls=rng_calls, _orig=orig):
            _calls.append(hash(rng.getstate()))
            return _orig(m, rng, *a)
        runner.add_noise = spy
        try:
            runner.run(sc, controller=name, seed=seed, record=False)
        finally:
            runner.add_noise = orig
        held[name] = rng_calls
    assert held["toggle"] == held["oracle"] and len(held["toggle"]) > 0
