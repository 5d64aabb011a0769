"""The paper's full configuration-space formulation of the 6-PPSS pack (Section III), with numpy.

Host only. Used for the singularity study (J1/J2 condition numbers, Fig. 3), for the Section III.B
example, and as an independent cross-check of the fast solver in `sim_harness.worlds.kinematics`.

Conventions (world frame: x, y on the floor, z up; lengths in m, angles in rad)
- Agent i (0..5) holds node j = i // 2 (`params.node_of`). Its rod's lower joint is at
  (x_i, y_i, joint_z_m), its upper joint is the node P_j. Paper agent "k" is our agent k - 1.
- Configuration (Eq. 3): c = (x_0, y_0, ..., x_5, y_5, P_0x, P_0y, P_0z, ..., P_2z), c in R^21.
- Constraints: g(c) = 0 with 3 edge residuals |P_j - P_k| - s for (j, k) = (0,1), (1,2), (2,0)
  and 6 rod residuals |P_node(i) - (x_i, y_i, joint_z)| - L, in that order (9 in all).
- Load frame: origin p at the centroid of the nodes; body x axis from p towards node 0; body
  z axis along (P_1 - P_0) x (P_2 - P_0) (up when the nodes run counter-clockwise seen from
  above, as in `nominal_configuration`); body y = z x x.
- Euler angles Z-Y-X: R = Rz(psi) Ry(theta) Rx(phi); psi = yaw, theta = pitch, phi = roll.
  The Euler-rate columns of J1 become singular themselves at theta = +-pi/2 (gimbal lock), a
  representation singularity that has nothing to do with the mechanism; all postures here are
  near level, far from it.
- Rod vector l_i = P_node(i) - (x_i, y_i, joint_z), joint to node (Fig. 2: x_i + l_i = p + R b_i).
  Agents only move in the plane, so J2 uses the planar part of l_i.
"""

import math

import numpy as np

from shared_algo.params import N_AGENTS, N_NODES, node_of, side_of

N_C = 2 * N_AGENTS + 3 * N_NODES  # 21, Eq. 3
N_G = 3 + N_AGENTS                # 9 constraints
EDGES = ((0, 1), (1, 2), (2, 0))
AGENT_SLICE = slice(0, 2 * N_AGENTS)
NODE_SLICE = slice(2 * N_AGENTS, N_C)

# Section III.B: agents 1..3 (ours 0..2) advance in x at speeds 1:2:3, all else still.
BETA1 = np.array([1.0, 0.0, 2.0, 0.0, 3.0, 0.0] + [0.0] * 6)


# --- configuration (Eq. 3) -------------------------------------------------------------------

def pack(agents_xy, nodes):
    """c (21,) from agents_xy (6, 2) [m] and nodes (3, 3) [m]. Eq. 3"""
    return np.concatenate([np.asarray(agents_xy, float).reshape(-1),
                           np.asarray(nodes, float).reshape(-1)])


def unpack(c):
    """(agents_xy (6, 2), nodes (3, 3)) views of c (21,)."""
    c = np.asarray(c, float)
    return c[AGENT_SLICE].reshape(N_AGENTS, 2), c[NODE_SLICE].reshape(N_NODES, 3)


def _joints(agents_xy, geometry):
    """Lower rod joints (6, 3): agents lifted to joint_z_m."""
    return np.column_stack([agents_xy, np.full(N_AGENTS, geometry["joint_z_m"])])


def _node_cols(j):
    return slice(2 * N_AGENTS + 3 * j, 2 * N_AGENTS + 3 * j + 3)


# --- constraints G and their gradient ------------------------------------------------------------

def constraints(c, geometry):
    """The 9 residuals g(c) - lengths: 3 edges, then 6 rods [m]. Zero on the manifold."""
    agents, nodes = unpack(c)
    s, L = geometry["edge_m"], geometry["rod_m"]
    edges = [np.linalg.norm(nodes[j] - nodes[k]) - s for j, k in EDGES]
    rods = np.linalg.norm(rod_vectors(c, geometry), axis=1) - L
    return np.concatenate([edges, rods])


def constraint_gradient(c, geometry):
    """Gradient of the 9 constraints, (9, 21): row r is grad g_r(c) (analytic, unit vectors)."""
    agents, nodes = unpack(c)
    G = np.zeros((N_G, N_C))
    for r, (j, k) in enumerate(EDGES):
        u = nodes[j] - nodes[k]
        u = u / np.linalg.norm(u)
        G[r, _node_cols(j)] = u
        G[r, _node_cols(k)] = -u
    l = rod_vectors(c, geometry)
    for i in range(N_AGENTS):
        u = l[i] / np.linalg.norm(l[i])
        G[3 + i, _node_cols(node_of(i))] = u
        G[3 + i, 2 * i:2 * i + 2] = -u[:2]  # the joint moves with the agent in x, y only
    return G


# --- null space, Eq. 4 projection, Eq. 5 step, corrector ----------------------------------------

def null_space(M, rtol=1e-9):
    """Orthonormal basis (n, k) of the null space of M (SVD); singular values below
    rtol * largest count as zero."""
    M = np.atleast_2d(np.asarray(M, float))
    _, sv, vt = np.linalg.svd(M)
    rank = int(np.sum(sv > rtol * (sv[0] if sv.size else 0.0)))
    return vt[rank:].T.copy()


def tangent_basis(c, geometry, rtol=1e-9):
    """Basis K_G of the joint null space of all constraint gradients at c (12 columns
    generically: 21 - 9)."""
    return null_space(constraint_gradient(c, geometry), rtol)


def project(v_d, basis):
    """v = sum_i (K_i^T v_d) K_i over an orthonormal basis. Eq. 4"""
    basis = np.asarray(basis, float)
    return basis @ (basis.T @ np.asarray(v_d, float))


def step(c, v, eps):
    """c(k+1) = c(k) + eps v. Eq. 5"""
    return np.asarray(c, float) + eps * np.asarray(v, float)


def correct(c, geometry, move="nodes", tol=1e-12, max_iter=50):
    """Bring c back onto the manifold g(c) = 0 by minimum-norm Gauss-Newton steps.

    move="nodes": agents stay where they are (prescribed), only the 9 node coordinates move
    (a square Newton step away from singular postures; lstsq keeps it minimum-norm near them).
    move="all": all 21 coordinates move, dc = -pinv(grad g) g (the nearest-point correction).
    Raises RuntimeError if max |g| is not below tol after max_iter steps."""
    if move not in ("nodes", "all"):
        raise ValueError("move must be 'nodes' or 'all', not %r" % (move,))
    c = np.array(c, float)
    cols = NODE_SLICE if move == "nodes" else slice(0, N_C)
    for _ in range(max_iter):
        g = constraints(c, geometry)
        if np.max(np.abs(g)) < tol:
            return c
        G = constraint_gradient(c, geometry)[:, cols]
        c[cols] -= np.linalg.lstsq(G, g, rcond=None)[0]
    g = constraints(c, geometry)
    if np.max(np.abs(g)) < tol:
        return c
    raise RuntimeError("corrector did not converge: max |g| = %.3e after %d steps"
                       % (np.max(np.abs(g)), max_iter))


def propagate(c, v_d, eps, geometry, basis=None, move="nodes", tol=1e-12):
    """One time step in C: project v_d (Eq. 4) onto `basis` (K_G at c if None), step (Eq. 5),
    correct the drift back onto the manifold. Returns the new configuration."""
    if basis is None:
        basis = tangent_basis(c, geometry)
    return correct(step(c, project(v_d, basis), eps), geometry, move=move, tol=tol)


def solve_nodes_from_agents(agents_xy, initial_nodes, geometry, tol=1e-12, max_iter=50):
    """Forward kinematics by the corrector: nodes (3, 3) for prescribed agents_xy (6, 2),
    starting from initial_nodes (3, 3) (which selects the assembly branch)."""
    c = correct(pack(agents_xy, initial_nodes), geometry, move="nodes", tol=tol,
                max_iter=max_iter)
    return unpack(c)[1].copy()


# --- Section III.B: projection onto K_G ∩ A ----------------------------------------------------

def subspace_intersection(U, W, rtol=1e-9):
    """Orthonormal basis of span(U) ∩ span(W): null space of [U, -W] gives U a = W b."""
    U, W = np.asarray(U, float), np.asarray(W, float)
    ab = null_space(np.hstack([U, -W]), rtol)
    if ab.shape[1] == 0:
        return np.zeros((U.shape[0], 0))
    vecs = U @ ab[:U.shape[1]]
    q, sv, _ = np.linalg.svd(vecs, full_matrices=False)
    return q[:, sv > rtol * max(sv[0], 1e-300)]


def section_3b_subspace(beta1=BETA1):
    """A = [beta1^T 0; 0 I_9] (21 x 10): agents move along beta1 (scaled), nodes free."""
    A = np.zeros((N_C, 1 + 3 * N_NODES))
    A[AGENT_SLICE, 0] = beta1
    A[NODE_SLICE, 1:] = np.eye(3 * N_NODES)
    return A


def section_3b_velocity(c, geometry, beta1=BETA1):
    """Configuration velocity v for v_d = (beta1, beta2 = 0) projected onto K_G ∩ A
    (Section III.B): the agents' part is proportional to beta1, the nodes follow."""
    v_d = np.concatenate([beta1, np.zeros(3 * N_NODES)])
    Q = subspace_intersection(tangent_basis(c, geometry), section_3b_subspace(beta1))
    return project(v_d, Q)  # Eq. 4 over the basis of K_G ∩ A


# --- load pose, Euler angles (Z-Y-X) ----------------------------------------------------------

def _rz(a):
    ca, sa = math.cos(a), math.sin(a)
    return np.array([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]])


def _ry(a):
    ca, sa = math.cos(a), math.sin(a)
    return np.array([[ca, 0.0, sa], [0.0, 1.0, 0.0], [-sa, 0.0, ca]])


def _rx(a):
    ca, sa = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])


_DZ = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # d/da Rz(a) = DZ Rz(a)
_DY = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
_DX = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def euler_to_rotation(psi, theta, phi):
    """R = Rz(psi) Ry(theta) Rx(phi)."""
    return _rz(psi) @ _ry(theta) @ _rx(phi)


def rotation_to_euler(R):
    """(psi, theta, phi), Z-Y-X, of a rotation matrix (theta in [-pi/2, pi/2])."""
    theta = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    return math.atan2(R[1, 0], R[0, 0]), theta, math.atan2(R[2, 1], R[2, 2])


def rotation_derivatives(psi, theta, phi):
    """(dR/dpsi, dR/dtheta, dR/dphi) for R = Rz(psi) Ry(theta) Rx(phi)."""
    z, y, x = _rz(psi), _ry(theta), _rx(phi)
    return _DZ @ z @ y @ x, z @ _DY @ y @ x, z @ y @ _DX @ x


def load_pose(c):
    """(p (3,), R (3, 3), (psi, theta, phi)) of the load, from its three nodes."""
    _, nodes = unpack(c)
    p = nodes.mean(axis=0)
    ex = nodes[0] - p
    ex = ex / np.linalg.norm(ex)
    ez = np.cross(nodes[1] - nodes[0], nodes[2] - nodes[0])
    ez = ez / np.linalg.norm(ez)
    R = np.column_stack([ex, np.cross(ez, ex), ez])
    return p, R, rotation_to_euler(R)


def body_coordinates(c):
    """b_i (6, 3): agent i's node in the load frame, P_node(i) = p + R b_i (Fig. 2)."""
    _, nodes = unpack(c)
    p, R, _ = load_pose(c)
    return np.array([R.T @ (nodes[node_of(i)] - p) for i in range(N_AGENTS)])


def rod_vectors(c, geometry):
    """l_i (6, 3): from agent i's lower joint to its node (x_i + l_i = p + R b_i)."""
    agents, nodes = unpack(c)
    return nodes[[node_of(i) for i in range(N_AGENTS)]] - _joints(agents, geometry)


# --- Jacobians of Eq. 1-2 ---------------------------------------------------------------------

def jacobians(c, geometry):
    """(J1 (6, 6), J2 (6, 12)) with J1 (p_dot; psi_dot, theta_dot, phi_dot) = J2 x_dot. Eq. 1

    J1 row i = [l_i^T, l_i^T dR/dpsi b_i, l_i^T dR/dtheta b_i, l_i^T dR/dphi b_i]  (Eq. 2)
    J2 = diag(l_1^T, ..., l_6^T), planar part of each l_i (agents move in x, y only)."""
    l = rod_vectors(c, geometry)
    b = body_coordinates(c)
    _, _, euler = load_pose(c)
    dR = rotation_derivatives(*euler)
    J1 = np.array([np.concatenate([l[i], [l[i] @ d @ b[i] for d in dR]])
                   for i in range(N_AGENTS)])  # Eq. 2
    J2 = np.zeros((N_AGENTS, 2 * N_AGENTS))
    for i in range(N_AGENTS):
        J2[i, 2 * i:2 * i + 2] = l[i, :2]
    return J1, J2


def condition_numbers(c, geometry):
    """2-norm condition numbers at c: J1, J2 (its 6 nonzero singular values), the full
    constraint gradient (9 x 21) and its node block (9 x 9, agents held). Note J1 mixes
    metres and radians, so its number depends on the units (SI here)."""
    J1, J2 = jacobians(c, geometry)
    G = constraint_gradient(c, geometry)
    return {"J1": float(np.linalg.cond(J1)), "J2": float(np.linalg.cond(J2)),
            "G": float(np.linalg.cond(G)), "G_nodes": float(np.linalg.cond(G[:, NODE_SLICE]))}


# --- postures ------------------------------------------------------------------------------

def _level_configuration(geometry, offsets, centre_xy=(0.0, 0.0), yaw=0.0):
    """Level load, nodes at node_z_m on the circumcircle at angles yaw + 2 pi j / 3 (counter-
    clockwise), agent i at reach_m from its node's floor projection at angle offsets[i] off the
    node's outward radial line. Exact: all residuals vanish up to rounding."""
    cx, cy = centre_xy
    rc, reach = geometry["circumradius_m"], geometry["reach_m"]
    nodes = np.zeros((N_NODES, 3))
    agents = np.zeros((N_AGENTS, 2))
    for j in range(N_NODES):
        a = yaw + 2.0 * math.pi * j / 3.0
        nodes[j] = (cx + rc * math.cos(a), cy + rc * math.sin(a), geometry["node_z_m"])
    for i in range(N_AGENTS):
        a = yaw + 2.0 * math.pi * node_of(i) / 3.0 + offsets[i]
        agents[i] = nodes[node_of(i), :2] + reach * np.array([math.cos(a), math.sin(a)])
    return pack(agents, nodes)


def nominal_configuration(geometry, centre_xy=(0.0, 0.0), yaw=0.0, spread_deg=None):
    """The level nominal posture: agent i at side_of(i) * spread_deg off its node's outward
    radial line (spread_deg defaults to the preset's)."""
    spread = math.radians(geometry["spread_deg"] if spread_deg is None else spread_deg)
    return _level_configuration(geometry, [side_of(i) * spread for i in range(N_AGENTS)],
                                centre_xy, yaw)


def singular_family(geometry, t, alpha_deg=0.0, centre_xy=(0.0, 0.0), yaw=0.0):
    """Level postures from nominal (t = 0) to `singular_posture(geometry, alpha_deg)` (t = 1):
    at each node the clockwise agent's offset off the outward radial line goes linearly from
    -spread to alpha, the counter-clockwise agent's from +spread to 180 deg - alpha. The two
    agents never pass each other and (for 0 < alpha < 90) neither reaches the inward radial
    line. Every posture is exactly on the manifold."""
    spread, alpha = math.radians(geometry["spread_deg"]), math.radians(alpha_deg)
    lo = -spread + (alpha + spread) * t
    hi = spread + (math.pi - alpha - spread) * t
    return _level_configuration(geometry, [hi if side_of(i) > 0 else lo
                                           for i in range(N_AGENTS)], centre_xy, yaw)


def singular_posture(geometry, alpha_deg=0.0, centre_xy=(0.0, 0.0), yaw=0.0):
    """A parallel (J1-) singular posture of the kind in Fig. 3; cond(J1) ~ 1e16 (exact up to
    rounding).

    Level load; at every node the two agents sit at offsets alpha and 180 deg - alpha off the
    node's outward radial line, i.e. mirror images of each other across the node's tangent
    line. Then both rods of a node have the same tangential component reach*sin(alpha), and
    the load twist "yaw rate w about the vertical axis through its centre plus climb rate
    v_z = w * circumradius * reach * sin(alpha) / (node_z - joint_z)" is orthogonal to all six
    rods: J1 t = 0 = J2 * 0. All six rod lines belong to one linear line complex (the screw's).

    alpha_deg = 0 (default): one agent outside the node on its radial line, one inside between
    node and centre; all six rod lines meet the vertical axis through the load centre, the yaw
    column of J1 is zero, the null twist is a pure yaw. (The inner agent stands on the
    Fig. 10 line, so the pack's compression rule would not let it get there.)
    alpha_deg = 30: both agents on the counter-clockwise side at +30 and +150 deg; reachable from
    the nominal posture without the agents passing each other or crossing the Fig. 10 line;
    the null twist is a screw (yaw with climb).

    With our definitions (J1 multiplies the load's velocity, J2 the agents'), J1 singular
    means: the load can move infinitesimally along the null twist with every agent held still
    (a direction the agents neither command nor resist to first order), and agent velocities
    with J2 x_dot outside range(J1) are inadmissible to first order (the left null vector of
    J1 is a self-stress of the rods). The paper's Section III.A words these two cases the other
    way round; with Eq. 1 as written, "platform moves with no actuation" is J1 singular, and
    J2 loses rank (agents move, platform does not) only when a rod is vertical.
    The full 9 x 21 constraint gradient keeps rank 9 here (K_G stays 12-dimensional), which is
    the paper's reason to propagate in C rather than through Eq. 1; only its 9 x 9 node block
    (agents held) loses rank."""
    return singular_family(geometry, 1.0, alpha_deg, centre_xy, yaw)


def singular_twist(geometry, alpha_deg=0.0):
    """The unit null twist (p_dot; psi_dot, theta_dot, phi_dot) of J1 at
    `singular_posture(geometry, alpha_deg)`, from the closed form in its docstring."""
    rise = geometry["node_z_m"] - geometry["joint_z_m"]
    arm = geometry["circumradius_m"] * geometry["reach_m"] * math.sin(math.radians(alpha_deg))
    vz = arm / rise
    t = np.array([0.0, 0.0, vz, 1.0, 0.0, 0.0])
    return t / np.linalg.norm(t)


def condition_along_path(geometry, ts=None, alpha_deg=0.0):
    """(ts, cond(J1) at each) along `singular_family`, t from 0 (nominal) towards 1 (singular)."""
    ts = np.linspace(0.0, 1.0, 41) if ts is None else np.asarray(ts, float)
    return ts, np.array([np.linalg.cond(jacobians(singular_family(geometry, t, alpha_deg),
                                                  geometry)[0]) for t in ts])
