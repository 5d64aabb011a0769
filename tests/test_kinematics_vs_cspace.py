"""Cross-checks of the fast solver `sim_harness.worlds.kinematics` (3 node angles, pure Python) against
the paper's full configuration-space formulation `sim_harness.worlds.cspace` (numpy, c in R^21):
same constraints, same forward kinematics step by step, same landing as one Eq. 4-5 step, and
the J1 / J2 conditioning of Section III.A."""

import random

import numpy as np
import pytest

from shared_algo.params import geometry
from sim_harness.worlds import cspace as cs
from sim_harness.worlds import kinematics as K
from kinematics_helpers import agents_of, nodes_of, random_start

PRESETS = ("lab", "paper-sim")
SEEDS = (0, 1, 2)


def config_of(pack):
    return cs.pack(agents_of(pack), nodes_of(pack))


@pytest.mark.parametrize("preset", PRESETS)
def test_residuals_normal_and_centre_agree_with_cspace(preset):
    g = geometry(preset)
    for seed in SEEDS:
        p = random_start(preset, seed).pack
        c = config_of(p)
        assert np.max(np.abs(np.array(p.residuals()) - cs.constraints(c, g))) < 1e-15
        # and off the manifold too (same 9 residuals in the same order)
        p.nz[1] += 1e-3
        p.ax[4] -= 2e-3
        assert np.max(np.abs(np.array(p.residuals()) - cs.constraints(config_of(p), g))) < 1e-15
        assert p.worst_residual() == pytest.approx(np.max(np.abs(cs.constraints(config_of(p), g))),
                                                   abs=1e-15)
        p.nz[1] -= 1e-3
        p.ax[4] += 2e-3
        centre, R, _ = cs.load_pose(c)
        assert np.max(np.abs(np.array(p.normal()) - R[:, 2])) < 1e-14
        assert np.max(np.abs(np.array(p.centre()) - centre)) < 1e-15


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("seed", SEEDS)
def test_random_walk_matches_cspace_forward_kinematics(preset, seed):
    """~100 random agent steps of a few mm: after each, the fast solver's nodes are those the
    numpy corrector finds for the same agents from the previous nodes."""
    g = geometry(preset)
    st = random_start(preset, seed)
    p = st.pack
    assert np.max(np.abs(nodes_of(p) - np.array(st.nodes))) < 1e-9
    rng = random.Random(1000 + seed)
    worst = 0.0
    for step in range(100):
        prev = nodes_of(p)
        target = agents_of(p) + np.array([[rng.uniform(-0.003, 0.003) for _ in range(2)]
                                          for _ in range(6)])
        assert p.move_agents(list(target[:, 0]), list(target[:, 1])) == 1.0
        assert np.max(np.abs(agents_of(p) - target)) == 0.0
        ref = cs.solve_nodes_from_agents(agents_of(p), prev, g)
        err = np.max(np.abs(nodes_of(p) - ref))
        worst = max(worst, err)
        assert err < 1e-9, "step %d: fast and cspace nodes differ by %.3g m" % (step, err)
        assert np.max(np.abs(cs.constraints(config_of(p), g))) < 1e-9


def eq45_step(c, dx, geometry_):
    """One Eq. 4-5 step for desired agent motion dx (12,): project v_d = (dx, 0) onto
    K_G ∩ A with A = span{(dx, 0)} + node space (agents follow their command, nodes free),
    scale eps so the agents move exactly dx, step and correct with agents held."""
    A = cs.section_3b_subspace(dx / np.linalg.norm(dx))
    Q = cs.subspace_intersection(cs.tangent_basis(c, geometry_), A)
    assert Q.shape[1] == 1  # 12 + 10 - 21
    v_d = np.concatenate([dx, np.zeros(9)])
    v = cs.project(v_d, Q)
    eps = (dx @ dx) / (v[:12] @ dx)
    predicted = cs.step(c, v, eps)
    return predicted, cs.propagate(c, v_d, eps, geometry_, basis=Q)


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("seed", SEEDS)
def test_eq45_step_lands_where_the_fast_solver_does(preset, seed):
    g = geometry(preset)
    p = random_start(preset, seed).pack
    rng = np.random.default_rng(seed)
    for _ in range(10):
        c = config_of(p)
        dx = rng.uniform(-1.0, 1.0, 12)
        dx *= 0.004 / np.max(np.abs(dx))  # agents move up to 4 mm per coordinate
        predicted, c1 = eq45_step(c, dx, g)
        a1, n1 = cs.unpack(c1)
        # the agents moved exactly as desired (within A), the predictor drifted only 2nd order
        assert np.max(np.abs(a1.reshape(-1) - (c[:12] + dx))) < 1e-15
        assert np.max(np.abs(predicted[:12] - c1[:12])) < 1e-15
        drift = np.max(np.abs(predicted - c1))
        assert 0.0 < drift < 1e-3
        assert np.max(np.abs(cs.constraints(c1, g))) < 1e-12
        # the fast solver, given the same agent motion, lands on the same nodes
        assert p.move_agents(list(a1[:, 0]), list(a1[:, 1])) == 1.0
        assert np.max(np.abs(nodes_of(p) - n1)) < 1e-9


@pytest.mark.parametrize("preset", PRESETS)
def test_section_3b_velocity_then_correct_matches_fast_solver(preset):
    """The paper's own example (agents 1..3 advance in x at 1:2:3): one projected step plus
    the corrector, against the fast solver for the same agent positions."""
    g = geometry(preset)
    c = cs.nominal_configuration(g)
    p = K.Pack(g)
    a, n = cs.unpack(c)
    p.set_from_nodes(list(a[:, 0]), list(a[:, 1]), [tuple(x) for x in n])
    for _ in range(5):
        v = cs.section_3b_velocity(c, g)
        c = cs.correct(cs.step(c, v, 0.002 / np.max(np.abs(v[:12]))), g, move="nodes")
        a, n = cs.unpack(c)
        assert p.move_agents(list(a[:, 0]), list(a[:, 1])) == 1.0
        assert np.max(np.abs(nodes_of(p) - n)) < 1e-9


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("alpha", (0.0, 30.0))
def test_fast_solver_follows_singular_family_like_cspace(preset, alpha):
    """Up to 0.98 of the way to the singular posture (cond(J1) in the hundreds) the two agree."""
    g = geometry(preset)
    a, n = cs.unpack(cs.singular_family(g, 0.0, alpha))
    p = K.Pack(g)
    p.set_from_nodes(list(a[:, 0]), list(a[:, 1]), [tuple(x) for x in n])
    nodes = n
    for t in np.linspace(0.0, 0.98, 99)[1:]:
        a, n = cs.unpack(cs.singular_family(g, t, alpha))
        nodes = cs.solve_nodes_from_agents(a, nodes, g)
        assert p.move_agents(list(a[:, 0]), list(a[:, 1])) == 1.0
        assert np.max(np.abs(nodes_of(p) - nodes)) < 1e-9
        assert np.max(np.abs(nodes - n)) < 1e-9


# ---- 7. J1 / J2 conditioning (Section III.A, Fig. 3) ----------------------------------------

@pytest.mark.parametrize("preset", PRESETS)
def test_condition_numbers_nominal_moderate_singular_huge(preset):
    g = geometry(preset)
    for centre, yaw in (((0.0, 0.0), 0.0), ((1.0, -2.0), 0.7)):
        nom = cs.condition_numbers(cs.nominal_configuration(g, centre, yaw), g)
        assert nom["J1"] < 100 and nom["J2"] < 100, nom
        assert nom["G"] < 100 and nom["G_nodes"] < 100, nom
        for alpha in (0.0, 30.0):
            sing = cs.condition_numbers(cs.singular_posture(g, alpha, centre, yaw), g)
            assert sing["J1"] > 1e8, (alpha, sing)
            assert sing["G_nodes"] > 1e8, (alpha, sing)   # agents held: the load can move
            # the full 9 x 21 gradient keeps rank 9 (why the paper works in C), and J2 stays
            # well conditioned: no rod is vertical
            assert sing["G"] < 100 and sing["J2"] < 100, (alpha, sing)


@pytest.mark.parametrize("preset", PRESETS)
def test_condition_of_j1_grows_towards_singular_posture(preset):
    ts, cond = cs.condition_along_path(geometry(preset))
    assert cond[0] < 100 and cond[-1] > 1e8
    assert np.all(np.diff(cond[len(cond) // 2:]) > 0)  # rises steadily over the last half


def test_condition_numbers_of_random_starts_are_moderate():
    for preset in PRESETS:
        g = geometry(preset)
        for seed in SEEDS:
            cn = cs.condition_numbers(config_of(random_start(preset, seed).pack), g)
            assert cn["J1"] < 100 and cn["J2"] < 100, (preset, seed, cn)
