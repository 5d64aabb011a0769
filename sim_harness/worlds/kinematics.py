"""The 6-PPSS platform propagated in configuration space (Section III.B), reduced to 3 unknowns.

Agents 2j and 2j+1 hold node j. With the agents' planar positions fixed, each node lies on the
circle where its two rod spheres meet: centre m_j (midpoint of the two lower joints), radius
rho_j = sqrt(L^2 - d_j^2 / 4), in the vertical plane normal to the agents' baseline:

    P_j(phi_j) = m_j + rho_j (cos(phi_j) u_j + sin(phi_j) z)

so the 6 rod constraints hold by construction and the load has 3 unknowns phi, tied by the
3 edge constraints |P_j - P_k| = s. For the same agents there are usually 2 to 4 upright
assemblies on the lab rig; with paper-sim's joints on the floor usually just 1 (the others put
a node below its joints). A step (Eq. 4-5) moves the agents as prescribed; the
predictor is the linearised constraint solve (the projection of the desired motion onto the
null space of the constraint gradients within the subspace where agents follow their command,
the paper's K_G ∩ A), and the corrector is Newton on the 3 edge residuals until they vanish.

Near a singular posture (Fig. 3) the 3x3 edge Jacobian loses rank: the predictor would ask for
a large node motion. A step is accepted only if Newton converges, every node stays above its
joints, the triangle keeps its orientation (normal up) and no node angle moves more than
MAX_DPHI; otherwise the agents' motion is split into halves, and at the deepest split the agents
advance only as far as the load can follow (the move is blocked there, and counted). A fresh
solve can land on another assembly branch; a step never does: near a singular posture (kappa,
the normalised determinant of the 3x3 edge Jacobian, small) a substep may move no agent more
than KAPPA_STEP * kappa, so the solve always starts inside the right basin. Where two
assemblies cross exactly (a double root), the pack stops there, blocked, rather than guess.

Pure Python floats: this is the simulator's hot path.
"""

import math

MAX_DPHI = 0.2  # largest node-angle change accepted in one (sub)step [rad]
RESIDUAL_TOL = 1e-11  # corrector stops when every edge residual is below this [m]
MAX_NEWTON = 12
MAX_SPLIT = 5  # a failing step is split into at most 2**MAX_SPLIT parts before it is blocked
MAX_SPLIT_SINGULAR = 12  # ... and into at most 2**12 near a singular posture
KAPPA_STEP = 0.02  # near a singular posture a substep moves no agent more than this * kappa [m]
KAPPA_NEAR = 0.05  # kappa below this counts as near singular


class Pack:
    """Agents (planar), node angles phi and node positions of one 6-PPSS platform.

    ax, ay      agent centres [m; world frame], 6 each
    phi         node angles on their rod circles [rad], 3
    nx, ny, nz  node positions [m; world frame], 3 each
    """

    def __init__(self, geometry):
        self.edge = geometry["edge_m"]
        self.rod = geometry["rod_m"]
        self.joint_z = geometry["joint_z_m"]
        self.ax = [0.0] * 6
        self.ay = [0.0] * 6
        self.phi = [0.0] * 3
        self.nx = [0.0] * 3
        self.ny = [0.0] * 3
        self.nz = [0.0] * 3
        self.blocked_steps = 0
        self.split_steps = 0
        self.last_iterations = 0
        self.last_kappa = 1.0  # conditioning of the last accepted solve, 0 (singular) .. 1

    # ---- construction -------------------------------------------------------------------
    def set_from_nodes(self, ax, ay, nodes):
        """Set agents and nodes [(x, y, z)] that already satisfy all 9 constraints; phi is
        derived. Raises ValueError if they do not (worst residual above 1e-9 m)."""
        self.ax[:] = ax
        self.ay[:] = ay
        for j in range(3):
            circ = self._circle(j, self.ax, self.ay)
            if circ is None:
                raise ValueError("node %d: its agents are more than two rods apart" % j)
            mx, my, ux, uy, rho = circ
            x, y, z = nodes[j]
            self.phi[j] = math.atan2(z - self.joint_z, (x - mx) * ux + (y - my) * uy)
        ok = self._solve(self.ax, self.ay, self.phi, self.phi[:])
        if ok is None:
            raise ValueError("the configuration cannot be assembled")
        self.phi[:] = ok
        self._set_nodes(self.ax, self.ay, self.phi)
        worst = max(abs(r) for r in self.residuals())
        if worst > 1e-9:
            raise ValueError("the nodes do not satisfy the constraints (worst residual %.3g m)" % worst)

    # ---- geometry of one node's circle ------------------------------------------------
    def _circle(self, j, ax, ay):
        a = 2 * j
        b = a + 1
        ex = ax[b] - ax[a]
        ey = ay[b] - ay[a]
        d2 = ex * ex + ey * ey
        rr = self.rod * self.rod - 0.25 * d2
        if rr <= 0.0 or d2 <= 0.0:
            return None
        d = math.sqrt(d2)
        # u: horizontal normal to the baseline a -> b, to its left (towards the load centre)
        return 0.5 * (ax[a] + ax[b]), 0.5 * (ay[a] + ay[b]), -ey / d, ex / d, math.sqrt(rr)

    def _set_nodes(self, ax, ay, phi):
        for j in range(3):
            mx, my, ux, uy, rho = self._circle(j, ax, ay)
            c = rho * math.cos(phi[j])
            self.nx[j] = mx + c * ux
            self.ny[j] = my + c * uy
            self.nz[j] = self.joint_z + rho * math.sin(phi[j])

    # ---- Eq. 4-5: predictor and corrector on the 3 edge constraints -------------------
    def _solve(self, ax, ay, phi0, phi, max_dphi=MAX_DPHI, max_iter=MAX_NEWTON):
        """Newton on the edge residuals from phi (modified in place). Returns phi, or None if
        it does not converge, or lands more than max_dphi from phi0, below the joints or on
        the flipped (normal down) assembly."""
        circles = []
        for j in range(3):
            c = self._circle(j, ax, ay)
            if c is None:
                return None
            circles.append(c)
        (m0x, m0y, u0x, u0y, r0), (m1x, m1y, u1x, u1y, r1), (m2x, m2y, u2x, u2y, r2) = circles
        zj = self.joint_z
        s2 = self.edge * self.edge
        tol = RESIDUAL_TOL * 2.0 * self.edge  # |P|^2 - s^2 ~ 2 s (|P| - s)
        p0, p1, p2 = phi
        for it in range(max_iter):
            c0, s0 = math.cos(p0), math.sin(p0)
            c1, s1 = math.cos(p1), math.sin(p1)
            c2, s2_ = math.cos(p2), math.sin(p2)
            x0 = m0x + r0 * c0 * u0x; y0 = m0y + r0 * c0 * u0y; z0 = zj + r0 * s0
            x1 = m1x + r1 * c1 * u1x; y1 = m1y + r1 * c1 * u1y; z1 = zj + r1 * s1
            x2 = m2x + r2 * c2 * u2x; y2 = m2y + r2 * c2 * u2y; z2 = zj + r2 * s2_
            d01x = x0 - x1; d01y = y0 - y1; d01z = z0 - z1
            d12x = x1 - x2; d12y = y1 - y2; d12z = z1 - z2
            d20x = x2 - x0; d20y = y2 - y0; d20z = z2 - z0
            f0 = d01x * d01x + d01y * d01y + d01z * d01z - s2
            f1 = d12x * d12x + d12y * d12y + d12z * d12z - s2
            f2 = d20x * d20x + d20y * d20y + d20z * d20z - s2
            # tangents dP_j/dphi_j
            t0x = -r0 * s0 * u0x; t0y = -r0 * s0 * u0y; t0z = r0 * c0
            t1x = -r1 * s1 * u1x; t1y = -r1 * s1 * u1y; t1z = r1 * c1
            t2x = -r2 * s2_ * u2x; t2y = -r2 * s2_ * u2y; t2z = r2 * c2
            # Jacobian of (f0, f1, f2) in (p0, p1, p2), halved:
            # [[a00 a01 0] [0 a11 a12] [a20 0 a22]] dp = -f/2, solved by Cramer's rule
            a00 = d01x * t0x + d01y * t0y + d01z * t0z
            a01 = -(d01x * t1x + d01y * t1y + d01z * t1z)
            a11 = d12x * t1x + d12y * t1y + d12z * t1z
            a12 = -(d12x * t2x + d12y * t2y + d12z * t2z)
            a22 = d20x * t2x + d20y * t2y + d20z * t2z
            a20 = -(d20x * t0x + d20y * t0y + d20z * t0z)
            det = a00 * a11 * a22 + a01 * a12 * a20
            # kappa: |det| against its two terms' sizes; 0 at a singular posture, ~1 far from one
            scale = abs(a00 * a11 * a22) + abs(a01 * a12 * a20)
            kappa = abs(det) / scale if scale > 0.0 else 0.0
            if abs(f0) < tol and abs(f1) < tol and abs(f2) < tol:
                self.last_iterations = it
                self.last_kappa = kappa
                if (abs(p0 - phi0[0]) > max_dphi or abs(p1 - phi0[1]) > max_dphi
                        or abs(p2 - phi0[2]) > max_dphi):
                    return None  # jumped: another branch or a near-singular swing
                if s0 <= 0.0 or s1 <= 0.0 or s2_ <= 0.0:
                    return None  # a node at or below its joints
                # triangle normal must point up (same assembly orientation)
                if (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0) <= 0.0:
                    return None
                phi[0] = p0; phi[1] = p1; phi[2] = p2
                return phi
            if abs(det) < 1e-14:
                return None  # singular posture: the load may move with the agents fixed
            g0 = -0.5 * f0; g1 = -0.5 * f1; g2 = -0.5 * f2
            dp0 = (g0 * a11 * a22 - a01 * (g1 * a22 - a12 * g2)) / det
            dp1 = (a00 * (g1 * a22 - a12 * g2) - g0 * (-a12 * a20)) / det
            dp2 = (a00 * (a11 * g2) - a01 * (-g1 * a20) + g0 * (-a11 * a20)) / det
            if abs(dp0) > 1.0 or abs(dp1) > 1.0 or abs(dp2) > 1.0:
                return None
            p0 += dp0; p1 += dp1; p2 += dp2
        return None

    def move_agents(self, ax, ay):
        """Move the agents to (ax, ay) and the load with them (Eq. 5). Returns the fraction of
        the move achieved (1.0 normally; less when the load could not follow: blocked)."""
        ox = self.ax[:]
        oy = self.ay[:]
        if self._try(ox, oy, ax, ay, 0):
            return 1.0
        # blocked: advance by bisection as far as the load can follow
        lo, hi = 0.0, 1.0
        for _ in range(12):
            mid = 0.5 * (lo + hi)
            tx = [o + mid * (n - o) for o, n in zip(ox, ax)]
            ty = [o + mid * (n - o) for o, n in zip(oy, ay)]
            save = self.phi[:], self.ax[:], self.ay[:]
            if self._try(self.ax[:], self.ay[:], tx, ty, MAX_SPLIT):
                lo = mid
            else:
                self.phi[:], self.ax[:], self.ay[:] = save
                hi = mid
        self.blocked_steps += 1
        self._set_nodes(self.ax, self.ay, self.phi)
        return lo

    def _try(self, ox, oy, ax, ay, depth):
        # Reach (ax, ay) from (ox, oy); on failure, or where the posture is near singular and
        # the move long for it (longer than KAPPA_STEP * kappa), go in two halves.
        phi = self.phi[:]
        kappa_old = self.last_kappa
        ok = self._solve(ax, ay, self.phi, phi) is not None
        if ok and depth < MAX_SPLIT_SINGULAR:
            move = 0.0
            for o, n in zip(ox, ax):
                move = max(move, abs(n - o))
            for o, n in zip(oy, ay):
                move = max(move, abs(n - o))
            if move > KAPPA_STEP * min(kappa_old, self.last_kappa):
                ok = False
                self.last_kappa = kappa_old
        elif not ok:
            self.last_kappa = kappa_old
        if ok:
            self.phi[:] = phi
            self.ax[:] = ax
            self.ay[:] = ay
            self._set_nodes(ax, ay, phi)
            return True
        if depth >= MAX_SPLIT_SINGULAR or (depth >= MAX_SPLIT and self.last_kappa >= KAPPA_NEAR):
            return False
        self.split_steps += 1
        mx = [0.5 * (o + n) for o, n in zip(ox, ax)]
        my = [0.5 * (o + n) for o, n in zip(oy, ay)]
        save = self.phi[:], self.ax[:], self.ay[:]
        if self._try(ox, oy, mx, my, depth + 1) and self._try(mx, my, ax, ay, depth + 1):
            return True
        self.phi[:], self.ax[:], self.ay[:] = save
        self._set_nodes(self.ax, self.ay, self.phi)
        return False

    # ---- reporting ----------------------------------------------------------------------
    def residuals(self):
        """The 9 constraint residuals [m]: 3 edges |P_j - P_k| - s, then 6 rods |P - joint| - L."""
        out = []
        for j, k in ((0, 1), (1, 2), (2, 0)):
            out.append(math.sqrt((self.nx[j] - self.nx[k]) ** 2 + (self.ny[j] - self.ny[k]) ** 2
                                 + (self.nz[j] - self.nz[k]) ** 2) - self.edge)
        for i in range(6):
            j = i >> 1
            out.append(math.sqrt((self.nx[j] - self.ax[i]) ** 2 + (self.ny[j] - self.ay[i]) ** 2
                                 + (self.nz[j] - self.joint_z) ** 2) - self.rod)
        return out

    def worst_residual(self):
        """Worst |residual| [m] of the 9 constraints; cheap enough for every step."""
        nx, ny, nz = self.nx, self.ny, self.nz
        w = 0.0
        for j, k in ((0, 1), (1, 2), (2, 0)):
            dx = nx[j] - nx[k]
            dy = ny[j] - ny[k]
            dz = nz[j] - nz[k]
            r = abs(math.sqrt(dx * dx + dy * dy + dz * dz) - self.edge)
            if r > w:
                w = r
        zj = self.joint_z
        for i in range(6):
            j = i >> 1
            dx = nx[j] - self.ax[i]
            dy = ny[j] - self.ay[i]
            dz = nz[j] - zj
            r = abs(math.sqrt(dx * dx + dy * dy + dz * dz) - self.rod)
            if r > w:
                w = r
        return w

    def normal(self):
        """Unit normal of the load (nodes 0, 1, 2 counter-clockwise seen from above)."""
        ux = self.nx[1] - self.nx[0]; uy = self.ny[1] - self.ny[0]; uz = self.nz[1] - self.nz[0]
        vx = self.nx[2] - self.nx[0]; vy = self.ny[2] - self.ny[0]; vz = self.nz[2] - self.nz[0]
        n = (uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx)
        k = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
        return n[0] / k, n[1] / k, n[2] / k

    def tilt_deg(self):
        """Angle between the load normal and the z axis [deg]."""
        nz = self.normal()[2]
        return math.degrees(math.acos(max(-1.0, min(1.0, nz))))

    def centre(self):
        return (sum(self.nx) / 3.0, sum(self.ny) / 3.0, sum(self.nz) / 3.0)


def all_branches(geometry, ax, ay, grid=7):
    """Every upright assembly (phi triple) of the load for these agent positions, found by a
    fresh Newton solve from a grid of starts; sorted. For tests and the branch study."""
    pack = Pack(geometry)
    found = []
    for a in range(grid):
        for b in range(grid):
            for c in range(grid):
                phi = [math.pi * (k + 0.5) / grid for k in (a, b, c)]
                # many iterations: at a double root (singular posture) Newton is only linear
                if pack._solve(ax, ay, phi[:], phi, max_dphi=1e9, max_iter=200) is None:
                    continue
                if all(max(abs(p - q) for p, q in zip(phi, f)) > 1e-6 for f in found):
                    found.append(phi)
    return sorted(found)
