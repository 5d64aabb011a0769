"""The fast 6-PPSS solver `sim_harness.worlds.kinematics` as a user of the simulator relies on it:
constraints held after every tick of every built-in scenario, assembly branches (how many, and
that a step never changes branch), behaviour near singular postures, infeasible motions, and the
tilt / normal it reports."""

import collections
import math
import random

import numpy as np
import pytest

from shared_algo.params import geometry
from sim_harness.worlds import cspace as cs
from sim_harness.worlds import kinematics as K
from sim_harness import placement, runner, scenario
from kinematics_helpers import agents_of, nodes_of, random_start

PRESETS = ("lab", "paper-sim")
TOL = 1e-9  # worst constraint residual allowed after any step [m]


# ---- helpers ---------------------------------------------------------------------------------

def nodes_from_phi(g, ax, ay, phi):
    """Node positions for node angles phi, from the parametrisation in the kinematics module
    docstring: P_j = m_j + rho_j (cos(phi_j) u_j + sin(phi_j) z)."""
    out = []
    for j in range(3):
        a, b = 2 * j, 2 * j + 1
        ex, ey = ax[b] - ax[a], ay[b] - ay[a]
        d = math.hypot(ex, ey)
        ux, uy = -ey / d, ex / d
        rho = math.sqrt(g["rod_m"] ** 2 - d * d / 4.0)
        mx, my = 0.5 * (ax[a] + ax[b]), 0.5 * (ay[a] + ay[b])
        out.append((mx + rho * math.cos(phi[j]) * ux, my + rho * math.cos(phi[j]) * uy,
                    g["joint_z_m"] + rho * math.sin(phi[j])))
    return np.array(out)


def pack_at(g, agents, nodes):
    p = K.Pack(g)
    p.set_from_nodes(list(agents[:, 0]), list(agents[:, 1]), [tuple(n) for n in nodes])
    return p


def move(pack, agents):
    """pack.move_agents, checking what the docstring promises for any single call: a fraction
    in [0, 1]; all agents at start + fraction * (target - start); blocked_steps counted exactly
    when the fraction is below 1; everything finite; the 9 constraints held."""
    before = agents_of(pack)
    blocked = pack.blocked_steps
    f = pack.move_agents(list(agents[:, 0]), list(agents[:, 1]))
    assert 0.0 <= f <= 1.0
    assert np.max(np.abs(agents_of(pack) - (before + f * (agents - before)))) < 1e-12
    assert pack.blocked_steps == blocked + (1 if f < 1.0 else 0)
    res = pack.residuals()
    assert all(math.isfinite(r) for r in res) and np.all(np.isfinite(nodes_of(pack)))
    assert max(abs(r) for r in res) < TOL, res
    return f


# ---- 1. constraints after every tick of every built-in scenario ------------------------------

@pytest.mark.parametrize("name", scenario.names())
def test_every_tick_of_builtin_scenario_keeps_all_nine_constraints(name):
    sc = scenario.load(name)
    seen = {"ticks": 0, "worst": 0.0, "pack": None}

    def on_tick(t, pack):
        res = pack.residuals()
        assert len(res) == 9
        assert all(math.isfinite(r) for r in res), (t, res)
        worst = max(abs(r) for r in res)
        assert worst < TOL, "t=%.3f s: worst residual %.3g m %r" % (t, worst, res)
        assert math.isclose(pack.worst_residual(), worst, rel_tol=0, abs_tol=1e-15)
        seen["ticks"] += 1
        seen["worst"] = max(seen["worst"], worst)
        seen["pack"] = pack

    run = runner.run(sc, record=False, on_tick=on_tick)
    assert seen["ticks"] == int(round(sc.duration_s * sc.rate_hz))
    assert seen["pack"] is run.start.pack
    m = run.metrics
    assert m.max_residual_m < TOL and m.max_residual_m == pytest.approx(seen["worst"], abs=1e-15)
    assert m.node_jumps == 0


@pytest.mark.parametrize("preset", PRESETS)
def test_random_start_closed_loop_runs_keep_constraints(preset):
    sc = scenario.load("balance")
    sc.preset = preset
    sc.random_start = True
    sc.duration_s = 4.0
    for seed in range(4):
        run = runner.run(sc, record=True, seed=seed)
        assert run.metrics.max_residual_m < TOL, (seed, run.metrics.max_residual_m)
        assert run.metrics.node_jumps == 0
        assert np.all(np.isfinite(np.array(run.trace.nodes)))


# ---- 3. assembly branches --------------------------------------------------------------------

def branch_counts(preset, n=50):
    counts = collections.Counter()
    for seed in range(n):
        p = random_start(preset, seed).pack
        br = K.all_branches(geometry(preset), p.ax, p.ay)
        # the pack's own assembly is one of them
        assert min(max(abs(a - b) for a, b in zip(f, p.phi)) for f in br) < 1e-6, (seed, br, p.phi)
        counts[len(br)] += 1
    return counts


@pytest.mark.parametrize("preset, fewest", [("lab", 2), ("paper-sim", 1)])
def test_typical_postures_upright_assembly_counts(preset, fewest):
    """The lab rig has 2 to 4 upright assemblies for typical agents (so a fresh solve can pick
    the wrong one); paper-sim, with its joints on the floor, has exactly 1 (the other real
    solutions put a node below its joints) - as the kinematics docstring says."""
    counts = branch_counts(preset)
    assert min(counts) >= fewest and max(counts) <= 4, "%s: upright assemblies over 50 random starts: %s" % (
        preset, dict(sorted(counts.items())))
    if preset == "paper-sim":
        assert set(counts) == {1}, dict(counts)


def enumerate_assemblies(g, ax, ay, n=10, iters=60):
    """Every real solution of the 9 constraints for fixed agents, by vectorised damped Newton
    from an n^3 grid over the whole torus of node angles; each one verified with
    cspace.constraints. Returns [(nodes (3, 3), upright)]: upright = every node above its joints
    and the nodes counter-clockwise seen from above."""
    s = g["edge_m"]
    m, u, rho = [], [], []
    for j in range(3):
        a, b = 2 * j, 2 * j + 1
        e = np.array([ax[b] - ax[a], ay[b] - ay[a]])
        d = np.linalg.norm(e)
        m.append([(ax[a] + ax[b]) / 2, (ay[a] + ay[b]) / 2])
        u.append([-e[1] / d, e[0] / d])
        rho.append(math.sqrt(g["rod_m"] ** 2 - d * d / 4))
    m, u, rho = np.array(m), np.array(u), np.array(rho)

    def pts(P):
        c, sn = np.cos(P), np.sin(P)
        return np.stack([m[:, 0] + rho * c * u[:, 0], m[:, 1] + rho * c * u[:, 1],
                         g["joint_z_m"] + rho * sn], -1)

    grid = np.linspace(-math.pi, math.pi, n, endpoint=False)
    P = np.array(np.meshgrid(grid, grid, grid, indexing="ij")).reshape(3, -1).T
    E = ((0, 1), (1, 2), (2, 0))
    for _ in range(iters):
        N = pts(P)
        F = np.stack([np.sum((N[:, j] - N[:, k]) ** 2, -1) - s * s for j, k in E], -1)
        T = np.stack([-rho * np.sin(P) * u[:, 0], -rho * np.sin(P) * u[:, 1], rho * np.cos(P)], -1)
        J = np.zeros((len(P), 3, 3))
        for r, (j, k) in enumerate(E):
            d = N[:, j] - N[:, k]
            J[:, r, j] = 2 * np.sum(d * T[:, j], -1)
            J[:, r, k] = -2 * np.sum(d * T[:, k], -1)
        ok = np.abs(np.linalg.det(J)) > 1e-30
        dp = np.zeros_like(P)
        dp[ok] = np.linalg.solve(J[ok], -F[ok][..., None])[..., 0]
        P = P + np.clip(dp, -0.3, 0.3)
    agents = np.column_stack([ax, ay])
    found = []
    for p in np.mod(P + math.pi, 2 * math.pi) - math.pi:
        N = pts(p)
        if np.max(np.abs(cs.constraints(cs.pack(agents, N), g))) > 1e-10:
            continue
        if all(np.max(np.abs(N - q)) > 1e-7 for q, _ in found):
            up = bool(np.all(N[:, 2] > g["joint_z_m"])
                      and np.cross(N[1] - N[0], N[2] - N[0])[2] > 0)
            found.append((N, up))
    return found


@pytest.mark.parametrize("preset", PRESETS)
def test_all_branches_finds_exactly_the_upright_assemblies(preset):
    g = geometry(preset)
    for seed in range(8):
        p = random_start(preset, seed).pack
        every = enumerate_assemblies(g, p.ax, p.ay)
        upright = [N for N, up in every if up]
        listed = [nodes_from_phi(g, p.ax, p.ay, phi) for phi in K.all_branches(g, p.ax, p.ay)]
        assert len(listed) == len(upright), (seed, len(listed), len(upright), len(every))
        for N in listed:
            assert min(np.max(np.abs(N - q)) for q in upright) < 1e-8


def test_fresh_solve_can_land_on_another_branch_lab():
    """With agents fixed, the assembly a fresh solve lands on depends on where it starts."""
    g = geometry("lab")
    st = random_start("lab", 0)
    p = st.pack
    agents, here = agents_of(p), nodes_of(p)
    branches = K.all_branches(g, p.ax, p.ay)
    others = [phi for phi in branches if max(abs(a - b) for a, b in zip(phi, p.phi)) > 1e-6]
    assert len(others) >= 1, branches
    for phi in others:
        there = nodes_from_phi(g, p.ax, p.ay, phi)
        assert np.max(np.linalg.norm(there - here, axis=1)) > 0.01  # physically another posture
        # the numpy corrector, started near the other branch, lands on it
        got = cs.solve_nodes_from_agents(agents, there + 1e-3, g)
        assert np.max(np.abs(got - there)) < 1e-9
        # so does the fast solver's fresh solve in set_from_nodes
        q = pack_at(g, agents, there + 1e-4 * np.array([[1, -1, 1], [0, 1, -1], [-1, 0, 1]]))
        assert max(abs(a - b) for a, b in zip(q.phi, phi)) < 1e-9
        assert np.max(np.abs(nodes_of(q) - there)) < 1e-9


def check_branch_kept(g, pack, prev_nodes, prev_agents, stats):
    """After a step: the pack is on the assembly nearest (in node positions) to where it was,
    and its nodes moved no more than a small multiple of the agents' motion."""
    here = nodes_of(pack)
    cands = [nodes_from_phi(g, pack.ax, pack.ay, phi) for phi in K.all_branches(g, pack.ax, pack.ay)]
    assert cands, "no upright assembly listed at a generic posture"
    dist = [np.max(np.linalg.norm(c - prev_nodes, axis=1)) for c in cands]
    k = int(np.argmin(dist))
    assert np.max(np.abs(here - cands[k])) < 1e-8, ("pack left the nearest assembly", dist)
    da = np.max(np.linalg.norm(agents_of(pack) - prev_agents, axis=1))
    dn = np.max(np.linalg.norm(here - prev_nodes, axis=1))
    stats["ratio"] = max(stats["ratio"], dn / da if da > 0 else 0.0)
    stats["branches"][len(cands)] += 1
    assert dn <= 5.0 * da + 1e-9, (dn, da)


@pytest.mark.parametrize("preset", PRESETS)
def test_random_walk_never_changes_branch(preset):
    g = geometry(preset)
    stats = {"ratio": 0.0, "branches": collections.Counter()}
    for seed in (11, 12):
        st = random_start(preset, seed)
        p = st.pack
        rng = random.Random(seed)
        for _ in range(100):
            prev_n, prev_a = nodes_of(p), agents_of(p)
            target = prev_a + np.array([[rng.uniform(-0.004, 0.004) for _ in range(2)]
                                        for _ in range(6)])
            assert move(p, target) == 1.0
            check_branch_kept(g, p, prev_n, prev_a, stats)
    assert stats["ratio"] > 0.0


@pytest.mark.parametrize("seed", (1, 2))
def test_closed_loop_lab_run_never_changes_branch(seed):
    """lab geometry (2 to 4 upright assemblies): every tick of a closed-loop run (balance, then
    carry towards a goal, so the agents move every tick) stays on the assembly nearest to the
    previous one."""
    sc = scenario.load("lab-balance")
    sc.random_start, sc.seed, sc.duration_s, sc.goal = True, seed, 8.0, (0.6, 0.2)
    g = sc.geometry
    st = placement.start_configuration(sc, random.Random(sc.seed))
    assert len(K.all_branches(g, st.pack.ax, st.pack.ay)) >= 2
    prev = {"n": nodes_of(st.pack), "a": agents_of(st.pack)}
    stats = {"ratio": 0.0, "branches": collections.Counter()}

    def on_tick(t, pack):
        if np.max(np.abs(agents_of(pack) - prev["a"])) > 0:
            check_branch_kept(g, pack, prev["n"], prev["a"], stats)
        prev["n"], prev["a"] = nodes_of(pack), agents_of(pack)

    run = runner.run(sc, record=False, start=st, on_tick=on_tick)
    assert run.metrics.node_jumps == 0
    assert sum(stats["branches"].values()) >= 300, stats


# ---- 4. near singular postures ---------------------------------------------------------------

def drive(g, targets, pack):
    """Move `pack` through the agent positions `targets` (list of (6, 2)); check the promises of
    every call; return per-call records."""
    rec = []
    for a in targets:
        n0, a0, phi0, splits = nodes_of(pack), agents_of(pack), pack.phi[:], pack.split_steps
        f = move(pack, a)
        dn = np.max(np.linalg.norm(nodes_of(pack) - n0, axis=1))
        da = np.max(np.linalg.norm(agents_of(pack) - a0, axis=1))
        if f == 1.0:  # the project's own jump criterion (metrics.node_jumps)
            assert dn <= 20.0 * da + 1e-3, (dn, da)
        else:         # blocked at a fold the load swings as far as it can follow; bounded
            assert dn < 0.02, (dn, da)
        if pack.split_steps == splits and f == 1.0:  # one unsplit solve: MAX_DPHI holds
            assert max(abs(a - b) for a, b in zip(pack.phi, phi0)) <= K.MAX_DPHI + 1e-12
        rec.append((f, dn, da, nodes_of(pack)))
    return rec


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("alpha", (0.0, 30.0))
def test_symmetric_path_through_singular_posture(preset, alpha):
    """Along cspace.singular_family (level load, nodes fixed; J1 singular at t = 1) in steps of
    1/200: the pack follows the level assembly exactly up to the singular posture. At alpha = 30
    it passes through, never blocked. At alpha = 0 two assemblies cross at t = 1 (a double root
    where the load can spin freely): the pack does not guess a side; it stops there, blocked and
    counted, the configuration still exact."""
    g = geometry(preset)
    fam = [cs.unpack(cs.singular_family(g, t, alpha)) for t in np.arange(0, 241) / 200.0]
    pack = pack_at(g, *fam[0])
    rec = drive(g, [a for a, _ in fam[1:]], pack)
    errs = [np.max(np.abs(r[3] - n)) for r, (_, n) in zip(rec, fam[1:])]
    assert max(errs[:199]) < 1e-8            # before the singular posture: the level branch
    assert all(np.isfinite(r[3]).all() for r in rec) and pack.worst_residual() < 1e-9
    if alpha:
        assert [r[0] for r in rec] == [1.0] * 240 and pack.blocked_steps == 0
        assert max(errs[200:]) < 1e-8
    else:
        assert [r[0] for r in rec[:199]] == [1.0] * 199
        assert min(r[0] for r in rec[199:]) < 1.0 and pack.blocked_steps > 0
        assert errs[-1] < 2e-3                # held at the crossing, not on another branch
    cond = np.linalg.cond(cs.jacobians(cs.singular_family(g, 1.0, alpha), g)[0])
    assert cond > 1e8


def perturbed_family(g, alpha, eps, seed, n=400, t_end=1.2):
    """singular_family agents plus an offset growing to eps along a fixed random direction:
    breaks the symmetry so the crossing of assemblies at t = 1 becomes a fold (or a pass)."""
    d = np.random.default_rng(seed).standard_normal((6, 2))
    d /= np.linalg.norm(d)
    out = []
    for k in range(n + 1):
        t = t_end * k / n
        out.append(cs.unpack(cs.singular_family(g, t, alpha))[0] + eps * min(t, 1.0) * d)
    return out


@pytest.mark.parametrize("preset,alpha,seed", [("lab", 0.0, 0), ("lab", 30.0, 1),
                                                ("paper-sim", 0.0, 1), ("paper-sim", 30.0, 0)])
def test_asymmetric_approach_to_singular_posture_blocks_or_passes(preset, alpha, seed):
    g = geometry(preset)
    for eps, expect_block in ((0.005, True), (-0.005, False)):
        path = perturbed_family(g, alpha, eps, seed)
        pack = pack_at(g, path[0], cs.solve_nodes_from_agents(
            path[0], cs.unpack(cs.singular_family(g, 0.0, alpha))[1], g))
        rec = drive(g, path[1:], pack)
        fr = [r[0] for r in rec]
        if expect_block:   # a fold: the load cannot follow, the move is blocked and counted
            assert min(fr) < 1.0 and pack.blocked_steps == sum(f < 1.0 for f in fr) > 0
        else:              # the other side: it passes with every step complete
            assert fr == [1.0] * len(fr) and pack.blocked_steps == 0


SINGLE_STEPS = [(0.72, 0.96), (0.98, 0.998)]


def continuous_motion(g, a0, n0, a1, n=200):
    """Reference: the agents' straight path a0 -> a1 in n sub-steps, nodes by the numpy corrector
    (cspace.solve_nodes_from_agents) started each time from the previous nodes."""
    nodes = n0
    for s in np.linspace(0.0, 1.0, n + 1)[1:]:
        nodes = cs.solve_nodes_from_agents(a0 + s * (a1 - a0), nodes, g)
    return nodes


@pytest.mark.parametrize("ta,tb", SINGLE_STEPS)
def test_small_steps_near_singular_posture_follow_continuous_motion(ta, tb):
    """Along singular_family (nodes fixed) the level assembly is the continuous one; the fast
    solver in 200 sub-steps and the numpy corrector both stay on it."""
    g = geometry("lab")
    a0, n0 = cs.unpack(cs.singular_family(g, ta, 0.0))
    a1, n1 = cs.unpack(cs.singular_family(g, tb, 0.0))
    ref = continuous_motion(g, a0, n0, a1)
    assert np.max(np.abs(ref - n1)) < 1e-8
    fine = pack_at(g, a0, n0)
    for s in np.linspace(0.0, 1.0, 201)[1:]:
        assert move(fine, a0 + s * (a1 - a0)) == 1.0
    assert np.max(np.abs(nodes_of(fine) - ref)) < 1e-8


@pytest.mark.parametrize("ta,tb", SINGLE_STEPS)
def test_one_step_near_singular_posture_ends_where_continuous_motion_does(ta, tb):
    """One long call near a singular posture (cond(J1) 33 -> 223) must end on the assembly that
    continuous motion reaches, not on a neighbouring (yawed) one: the step adapts its length to
    the conditioning."""
    g = geometry("lab")
    a0, n0 = cs.unpack(cs.singular_family(g, ta, 0.0))
    a1, n1 = cs.unpack(cs.singular_family(g, tb, 0.0))
    one = pack_at(g, a0, n0)
    assert move(one, a1) == 1.0
    assert np.max(np.linalg.norm(nodes_of(one) - n1, axis=1)) < 1e-8


@pytest.mark.xfail(strict=True, reason=(
    "all_branches(lab, agents of cspace.singular_posture(alpha=30)) returns [] although the "
    "pack is assembled there (phi = 1.3959 x 3, residual 1e-16): the fresh Newton solves "
    "cannot converge on the double root (grid 7, 11 and 15 alike)."))
def test_all_branches_lists_the_assembly_at_a_singular_posture():
    g = geometry("lab")
    a, n = cs.unpack(cs.singular_posture(g, 30.0))
    p = pack_at(g, a, n)
    br = K.all_branches(g, p.ax, p.ay)
    assert br and min(max(abs(x - y) for x, y in zip(b, p.phi)) for b in br) < 1e-6


# ---- 5. infeasible motion --------------------------------------------------------------------

def _start(name):
    sc = scenario.load(name)
    return sc.geometry, placement.start_configuration(sc).pack


def _node0_agents_apart(g, p, factor):
    a = agents_of(p)
    mid, e = (a[0] + a[1]) / 2, a[1] - a[0]
    e = e / np.linalg.norm(e)
    a[0], a[1] = mid - e * factor * g["rod_m"] / 2, mid + e * factor * g["rod_m"] / 2
    return a


def _node0_outwards(g, p, dist):
    a = agents_of(p)
    c = np.array(p.centre()[:2])
    r = nodes_of(p)[0, :2] - c
    a[0:2] += dist * r / np.linalg.norm(r)
    return a


def _nodes_pulled_apart(g, p, dist):
    a = agents_of(p)
    a[0:2, 0] += dist
    a[2:4, 0] -= dist
    return a


@pytest.mark.parametrize("name", ("lab-balance", "balance"))
@pytest.mark.parametrize("target", [lambda g, p: _node0_agents_apart(g, p, 2.5),
                                    lambda g, p: _node0_outwards(g, p, 0.5),
                                    lambda g, p: _nodes_pulled_apart(g, p, 0.4)],
                         ids=["agents-2.5-rods-apart", "node-agents-0.5m-out", "nodes-0.8m-apart"])
def test_infeasible_motion_is_blocked_and_leaves_a_valid_configuration(name, target):
    g, p = _start(name)
    a = target(g, p)
    for attempt in range(2):  # and again from where it stopped
        f = move(p, a)
        assert f < 1.0, attempt
        assert p.blocked_steps == attempt + 1
        for j in range(3):
            d = math.hypot(p.ax[2 * j + 1] - p.ax[2 * j], p.ay[2 * j + 1] - p.ay[2 * j])
            assert d < 2.0 * g["rod_m"]
        N = nodes_of(p)
        for j, k in ((0, 1), (1, 2), (2, 0)):
            assert abs(np.linalg.norm(N[j] - N[k]) - g["edge_m"]) < TOL
        assert np.all(N[:, 2] > g["joint_z_m"])
        assert p.normal()[2] > 0


# ---- 6. tilt and normal ----------------------------------------------------------------------

@pytest.mark.parametrize("preset", PRESETS)
def test_tilt_and_normal_of_a_placed_load(preset):
    g = geometry(preset)
    for tilt_deg in (0.0, 2.0, 10.0):
        t = math.radians(tilt_deg)
        height = min(placement.highest_start(g, t), g["node_z_m"])
        for d_deg in (0.0, 30.0, 90.0, 137.0, 200.0, 300.0):
            for yaw_deg in (0.0, 15.0, 100.0, 250.0):
                d = math.radians(d_deg)
                nodes = placement.load_nodes(g, (0.3, -0.2), height, math.radians(yaw_deg), t, d)
                ax, ay = placement.place_agents(g, nodes, [g["spread_deg"]] * 6)
                p = K.Pack(g)
                p.set_from_nodes(ax, ay, nodes)
                where = (tilt_deg, d_deg, yaw_deg)
                assert abs(p.tilt_deg() - tilt_deg) < 1e-9, (where, p.tilt_deg())
                want = (math.sin(t) * math.cos(d), math.sin(t) * math.sin(d), math.cos(t))
                assert max(abs(x - y) for x, y in zip(p.normal(), want)) < 1e-12, where
                assert math.isclose(math.fsum(x * x for x in p.normal()), 1.0, abs_tol=1e-14)
                c = p.centre()
                assert max(abs(c[0] - 0.3), abs(c[1] + 0.2), abs(c[2] - height)) < 1e-12
                assert p.worst_residual() < 1e-12


def test_tilt_of_a_load_leaning_over_is_its_angle_to_vertical():
    g = geometry("lab")
    p = K.Pack(g)
    nodes = placement.load_nodes(g, (0.0, 0.0), 0.3, 0.2, math.radians(25.0), 1.0)
    p.set_from_nodes(*placement.place_agents(g, nodes, [60.0] * 6), nodes)
    assert abs(p.tilt_deg() - 25.0) < 1e-9
