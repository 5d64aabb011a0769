"""Configuration-space formulation (paper Section III): constraints, Eq. 4-5, Section III.B,
Jacobians of Eq. 1-2 and the singular posture of Fig. 3."""

import math

import numpy as np
import pytest

from shared_algo.params import geometry, node_of, side_of
from sim_harness.worlds import cspace as cs

PRESETS = ("lab", "paper-sim")


def generic_configuration(g, seed=0, scale=0.01):
    """A non-symmetric configuration on the manifold: nominal agents jittered, nodes solved."""
    rng = np.random.default_rng(seed)
    c = cs.nominal_configuration(g)
    c[cs.AGENT_SLICE] += scale * rng.standard_normal(12)
    return cs.correct(c, g, move="nodes")


@pytest.mark.parametrize("name", PRESETS)
def test_nominal_configuration_is_level_and_exact(name):
    g = geometry(name)
    c = cs.nominal_configuration(g, centre_xy=(0.4, -0.2), yaw=0.3)
    assert np.max(np.abs(cs.constraints(c, g))) < 1e-12
    agents, nodes = cs.unpack(c)
    assert np.allclose(nodes[:, 2], g["node_z_m"])
    centre = np.array([0.4, -0.2])
    for i in range(6):
        foot = nodes[node_of(i), :2]
        d = agents[i] - foot
        assert math.isclose(np.linalg.norm(d), g["reach_m"], rel_tol=1e-12)
        radial = foot - centre
        ang = math.atan2(radial[0] * d[1] - radial[1] * d[0], radial @ d)
        assert math.isclose(ang, side_of(i) * math.radians(g["spread_deg"]), abs_tol=1e-12)
    p, R, (psi, theta, phi) = cs.load_pose(c)
    assert np.allclose(p, [0.4, -0.2, g["node_z_m"]])
    assert math.isclose(psi, 0.3, abs_tol=1e-12) and abs(theta) < 1e-12 and abs(phi) < 1e-12


def test_pack_unpack_round_trip():
    rng = np.random.default_rng(1)
    agents, nodes = rng.standard_normal((6, 2)), rng.standard_normal((3, 3))
    c = cs.pack(agents, nodes)
    assert c.shape == (21,)
    a2, n2 = cs.unpack(c)
    assert np.array_equal(a2, agents) and np.array_equal(n2, nodes)


def test_gradient_matches_finite_differences():
    g = geometry("lab")
    rng = np.random.default_rng(2)
    c = cs.nominal_configuration(g) + 0.02 * rng.standard_normal(21)  # off the manifold too
    G = cs.constraint_gradient(c, g)
    h = 1e-6
    fd = np.column_stack([(cs.constraints(c + h * e, g) - cs.constraints(c - h * e, g)) / (2 * h)
                          for e in np.eye(21)])
    assert G.shape == (9, 21)
    assert np.max(np.abs(G - fd)) < 1e-8


def test_rotation_derivatives_and_euler_round_trip():
    e = (0.4, -0.2, 0.15)
    R = cs.euler_to_rotation(*e)
    assert np.allclose(R @ R.T, np.eye(3)) and math.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(cs.rotation_to_euler(R), e)
    h = 1e-6
    for k, d in enumerate(cs.rotation_derivatives(*e)):
        ep, em = list(e), list(e)
        ep[k] += h
        em[k] -= h
        fd = (cs.euler_to_rotation(*ep) - cs.euler_to_rotation(*em)) / (2 * h)
        assert np.max(np.abs(d - fd)) < 1e-9


@pytest.mark.parametrize("name", PRESETS)
def test_null_space_is_12_dimensional_at_generic_configuration(name):
    g = geometry(name)
    c = generic_configuration(g)
    K = cs.tangent_basis(c, g)
    assert K.shape == (21, 12)
    assert np.allclose(K.T @ K, np.eye(12), atol=1e-12)
    assert np.max(np.abs(cs.constraint_gradient(c, g) @ K)) < 1e-12


def test_eq4_step_drifts_second_order_and_corrector_returns_to_manifold():
    g = geometry("lab")
    c = generic_configuration(g, seed=3)
    rng = np.random.default_rng(4)
    v = cs.project(rng.standard_normal(21), cs.tangent_basis(c, g))  # Eq. 4
    v /= np.linalg.norm(v)
    drift = []
    for eps in (1e-3, 5e-4):
        c1 = cs.step(c, v, eps)  # Eq. 5
        drift.append(np.max(np.abs(cs.constraints(c1, g))))
        assert drift[-1] < 10 * eps * eps
    assert 3.0 < drift[0] / drift[1] < 5.0  # halving eps quarters the drift: second order
    c1 = cs.step(c, v, 1e-2)
    for move in ("nodes", "all"):
        c2 = cs.correct(c1, g, move=move)
        assert np.max(np.abs(cs.constraints(c2, g))) < 1e-12
        assert np.linalg.norm(c2 - c1) < 1e-3
    c2 = cs.correct(c1, g, move="nodes")
    assert np.array_equal(c2[cs.AGENT_SLICE], c1[cs.AGENT_SLICE])  # agents prescribed
    c3 = cs.propagate(c, rng.standard_normal(21), 1e-2, g)
    assert np.max(np.abs(cs.constraints(c3, g))) < 1e-12


@pytest.mark.parametrize("name", PRESETS)
def test_section_3b_subspace_a_keeps_agents_ratio(name):
    g = geometry(name)
    c = generic_configuration(g, seed=5)
    v_d = np.concatenate([cs.BETA1, np.zeros(9)])
    v = cs.section_3b_velocity(c, g)
    agents_part = v[cs.AGENT_SLICE]
    k = agents_part @ cs.BETA1 / (cs.BETA1 @ cs.BETA1)
    assert k > 1e-3
    assert np.max(np.abs(agents_part - k * cs.BETA1)) < 1e-12 * max(1.0, k)  # 1:2:3, rest 0
    assert np.max(np.abs(cs.constraint_gradient(c, g) @ v)) < 1e-12  # dg/dt = 0
    # K_G ∩ A is one-dimensional: prescribing the agents' velocity fixes the nodes'
    Q = cs.subspace_intersection(cs.tangent_basis(c, g), cs.section_3b_subspace())
    assert Q.shape == (21, 1)
    # plain Eq. 4 (without A) complies with the constraints but not with 1:2:3 (the paper's point)
    vp = cs.project(v_d, cs.tangent_basis(c, g))
    ap = vp[cs.AGENT_SLICE]
    kp = ap @ cs.BETA1 / (cs.BETA1 @ cs.BETA1)
    off = np.linalg.norm(ap - kp * cs.BETA1) / np.linalg.norm(ap)
    assert off > 0.05, "plain projection kept the ratio (off-ratio part %.3g)" % off
    assert np.max(np.abs(cs.constraint_gradient(c, g) @ vp)) < 1e-12


def test_section_3b_propagation_moves_agents_1_2_3():
    g = geometry("lab")
    c0 = generic_configuration(g, seed=6)
    c = c0.copy()
    for _ in range(20):
        v = cs.section_3b_velocity(c, g)
        c = cs.correct(cs.step(c, v / np.linalg.norm(v), 1e-3), g, move="nodes")
    d = (c - c0)[cs.AGENT_SLICE]
    assert np.max(np.abs(cs.constraints(c, g))) < 1e-12
    assert np.allclose(d, d[0] * cs.BETA1, atol=1e-14) and d[0] > 0


@pytest.mark.parametrize("name", PRESETS)
def test_jacobians_relate_load_and_agent_velocities(name):
    g = geometry(name)
    c0 = generic_configuration(g, seed=7, scale=0.02)
    agents0, nodes0 = cs.unpack(c0)
    p0, R0, _ = cs.load_pose(c0)
    b = cs.body_coordinates(c0)
    for i in range(6):  # x_i + l_i = p + R b_i (Fig. 2)
        joint = np.array([agents0[i, 0], agents0[i, 1], g["joint_z_m"]])
        assert np.allclose(joint + cs.rod_vectors(c0, g)[i], p0 + R0 @ b[i], atol=1e-14)
    rng = np.random.default_rng(8)
    x_dot = rng.standard_normal(12)
    h = 1e-5

    def pose(sign):
        nodes = cs.solve_nodes_from_agents(agents0 + sign * h * x_dot.reshape(6, 2), nodes0, g)
        p, _, e = cs.load_pose(cs.pack(agents0, nodes))
        return np.concatenate([p, e])

    rate = (pose(+1) - pose(-1)) / (2 * h)  # (p_dot; psi_dot, theta_dot, phi_dot)
    J1, J2 = cs.jacobians(c0, g)
    assert J1.shape == (6, 6) and J2.shape == (6, 12)
    lhs, rhs = J1 @ rate, J2 @ x_dot  # Eq. 1
    assert np.max(np.abs(lhs - rhs)) < 1e-7 * np.max(np.abs(rhs)), (lhs, rhs)


@pytest.mark.parametrize("alpha", (0.0, 30.0))
@pytest.mark.parametrize("name", PRESETS)
def test_singular_posture_vs_nominal(name, alpha):
    g = geometry(name)
    c_nom, c_sing = cs.nominal_configuration(g), cs.singular_posture(g, alpha)
    k_nom, k_sing = cs.condition_numbers(c_nom, g), cs.condition_numbers(c_sing, g)
    msg = "%s, alpha %g: cond(J1) nominal %.4g, singular %.4g" % (
        name, alpha, k_nom["J1"], k_sing["J1"])
    assert np.max(np.abs(cs.constraints(c_sing, g))) < 1e-12, msg
    assert k_sing["J1"] > 1e8, msg
    assert k_nom["J1"] < 100.0, msg
    # the load moves along the null twist with the agents held: J1 t = 0, and a small finite
    # motion along it breaks the rods only to second order (first order at the nominal posture)
    twist = cs.singular_twist(g, alpha)
    J1, _ = cs.jacobians(c_sing, g)
    assert np.max(np.abs(J1 @ twist)) < 1e-14, msg
    if alpha == 0.0:
        assert np.max(np.abs(J1[:, 3])) < 1e-14, msg  # pure yaw: the yaw column vanishes
    for c, order in ((c_sing, 2), (c_nom, 1)):
        p, _, _ = cs.load_pose(c)
        agents, nodes = cs.unpack(c)
        res = []
        for d in (1e-3, 5e-4):
            moved = p + (nodes - p) @ cs.euler_to_rotation(d * twist[3], 0.0, 0.0).T
            moved[:, 2] += d * twist[2]
            res.append(np.max(np.abs(cs.constraints(cs.pack(agents, moved), g))))
        assert math.isclose(res[0] / res[1], 2.0 ** order, rel_tol=0.05), (msg, order, res)
    # in C nothing degenerates: the full gradient keeps rank 9, K_G stays 12-dimensional
    assert k_sing["G"] < 100.0, msg
    assert cs.tangent_basis(c_sing, g).shape == (21, 12)


def test_screw_singular_posture_keeps_agents_apart_and_off_the_fig10_line():
    g = geometry("lab")
    for t in np.linspace(0.0, 1.0, 21):
        agents, nodes = cs.unpack(cs.singular_family(g, t, alpha_deg=30.0))
        centre = nodes[:, :2].mean(axis=0)
        for j in range(3):
            a, b = agents[2 * j], agents[2 * j + 1]
            assert np.linalg.norm(a - b) > 2 * g["agent_radius_m"]
            for q in (a, b):  # signed side of the node -> centre line, away from the segment
                foot = nodes[j, :2]
                u = (centre - foot) / np.linalg.norm(centre - foot)
                along, across = (q - foot) @ u, abs(u[0] * (q - foot)[1] - u[1] * (q - foot)[0])
                assert along < 0.0 or across > 0.02


@pytest.mark.parametrize("alpha", (0.0, 30.0))
@pytest.mark.parametrize("name", PRESETS)
def test_condition_along_path_grows_towards_singularity(name, alpha):
    g = geometry(name)
    ts, k = cs.condition_along_path(g, [0.0, 0.9, 0.99, 0.999, 1.0], alpha_deg=alpha)
    assert math.isclose(k[0], cs.condition_numbers(cs.nominal_configuration(g), g)["J1"])
    assert np.all(np.diff(k[1:]) > 0) and k[-1] > 1e8
    assert 5.0 < k[3] / k[2] < 20.0  # cond ~ 1 / (1 - t) near the singularity
    for t in ts:
        assert np.max(np.abs(cs.constraints(cs.singular_family(g, t, alpha), g))) < 1e-12


@pytest.mark.parametrize("name", PRESETS)
def test_solve_nodes_from_agents_recovers_branch(name):
    g = geometry(name)
    c = generic_configuration(g, seed=9, scale=0.02)
    agents, nodes = cs.unpack(c)
    rng = np.random.default_rng(10)
    guess = nodes + 0.01 * rng.standard_normal((3, 3))
    solved = cs.solve_nodes_from_agents(agents, guess, g)
    assert np.max(np.abs(solved - nodes)) < 1e-10
    assert np.max(np.abs(cs.constraints(cs.pack(agents, solved), g))) < 1e-12
    # agents held at the singular posture: the corrector still lands on the manifold
    cs_ = cs.singular_posture(g)
    a_s, n_s = cs.unpack(cs_)
    solved = cs.solve_nodes_from_agents(a_s, n_s + 0.005 * rng.standard_normal((3, 3)), g,
                                        max_iter=200)
    assert np.max(np.abs(cs.constraints(cs.pack(a_s, solved), g))) < 1e-12


def test_corrector_rejects_bad_mode_and_reports_failure():
    g = geometry("lab")
    c = cs.nominal_configuration(g)
    with pytest.raises(ValueError):
        cs.correct(c, g, move="agents")
    far = c.copy()
    far[0] += 5.0  # agent 0 5 m from agent 1, which holds the same node: no solution
    with pytest.raises(RuntimeError, match="did not converge"):
        cs.correct(far, g, move="nodes", max_iter=5)
