"""Rod forces of the 6-PPSS pack at rest, and how close each robot is to tipping or sliding.

Each rod has a spherical joint at both ends, so apart from its own weight it carries force only
along its axis. The load's force and moment balance under its weight is 6 linear equations in
the 6 axial forces:

    sum_i f_i u_i                 = (M + 3 m_r) g z
    sum_i f_i (r_i x u_i)         = (m_r g / 2) sum_i (r_i x z)

u_i        unit vector along rod i, from its lower joint (on robot i) to its node
r_i        node of rod i relative to the load's centre of mass
f_i        axial force of rod i [N]; SIGN: positive = COMPRESSION (the rod pushes the load
           up along u_i and pushes its robot down and away along -u_i), negative = tension
M, m_r     load mass, one rod's mass [kg] (sim_harness.worlds.bodies); a uniform rod between two
           ball joints hangs half its weight on each joint, so the force on the load from rod i
           is f_i u_i - (m_r g / 2) z, and on robot i it is -f_i u_i - (m_r g / 2) z.

The matrix A = [u_i; r_i x u_i] (columns: the rods' Plücker lines) is singular exactly where the
paper's J1 is (Fig. 3): the rod lines become linearly dependent, the load can move with every
robot held and the forces that hold it grow without bound. The condition number reported is that
of A with its moment rows divided by the load's circumradius (so both halves are in newtons);
above COND_UNBOUNDED the posture is reported as one whose rod forces are physically unbounded
(Statics.unbounded, with a reason), not solved.

Robot i, at rest under its rod's push (joint at the robot's centre, joint_z_m above the floor):

    H   = |f_i| |u_i,xy|                         horizontal push [N]
    N   = m_R g + f_i u_i,z + m_r g / 2          floor normal force [N] (< 0: the rod lifts it)
    tip = N a - H h                              tipping margin [N m], about the support edge
                                                 at a = tip_arm_m in the push's direction, h =
                                                 joint_z_m: restoring moment of weight and the
                                                 rod's vertical push, less the overturning one
    slide = min(mu max(N, 0), F_drive) - H       sliding margin [N]: the wheels hold the push
                                                 only as far as both friction and the drive do

A negative margin is a failure: "tipped" or "slid". numpy; host only."""

import math

import numpy as np

from shared_algo.params import N_AGENTS

COND_UNBOUNDED = 1e8  # scaled condition number above which the forces count as unbounded

_NODE = np.array([i >> 1 for i in range(N_AGENTS)])
_Z = np.array([0.0, 0.0, 1.0])



def ground_failures(first_tip_s, first_slide_s):
    """The failure kinds of a run whose robots first tipped / slid at these times (None: never):
    "tipped" and/or "slid", in that order (the statics' and MuJoCo's verdicts alike)."""
    return [kind for kind, t in (("tipped", first_tip_s), ("slid", first_slide_s)) if t is not None]

class Statics:
    """The statics of one posture.

    forces_n         (6,) axial rod forces [N], + compression, - tension; None when unbounded
    cond             scaled condition number of the balance matrix [-] (inf when singular)
    unbounded        True when the posture is (near) singular: no finite forces hold the load
    reason           why, in words, when unbounded; else None
    push_n           (6,) horizontal push of each rod on its robot [N]
    normal_n         (6,) floor normal force on each robot [N]
    tip_margin_nm    (6,) tipping margin [N m]
    slide_margin_n   (6,) sliding margin [N]
    """

    def __init__(self, forces, cond, reason=None):
        self.forces_n = forces
        self.cond = cond
        self.unbounded = forces is None
        self.reason = reason
        self.push_n = self.normal_n = self.tip_margin_nm = self.slide_margin_n = None

    @property
    def max_compression_n(self):
        return None if self.unbounded else float(max(0.0, self.forces_n.max()))

    @property
    def max_tension_n(self):
        """The largest tension, as a positive number [N] (0 when every rod is in compression)."""
        return None if self.unbounded else float(max(0.0, -self.forces_n.min()))

    def failures(self):
        """["tipped"] and/or ["slid"] when a margin is negative; [] otherwise or when unbounded."""
        if self.unbounded:
            return []
        out = []
        if self.tip_margin_nm.min() < 0.0:
            out.append("tipped")
        if self.slide_margin_n.min() < 0.0:
            out.append("slid")
        return out


def load_frame(nodes):
    """(centroid (3,), R (3, 3)) of the load: x towards node 0, z along (P1-P0) x (P2-P0)."""
    p = nodes.mean(axis=0)
    ex = nodes[0] - p
    ex = ex / np.linalg.norm(ex)
    ez = np.cross(nodes[1] - nodes[0], nodes[2] - nodes[0])
    ez = ez / np.linalg.norm(ez)
    return p, np.column_stack([ex, np.cross(ez, ex), ez])


def centre_of_mass(nodes, body):
    """The load's centre of mass in the world [m] (body["load_com_m"] is in the load frame)."""
    p, R = load_frame(nodes)
    return p + R @ np.asarray(body["load_com_m"], float)


def balance(agents_xy, nodes, geometry, body):
    """(A (6, 6), b (6,), u (6, 3)) of the balance A f = b, moments about the centre of mass."""
    agents_xy = np.asarray(agents_xy, float).reshape(N_AGENTS, 2)
    nodes = np.asarray(nodes, float).reshape(3, 3)
    joints = np.column_stack([agents_xy, np.full(N_AGENTS, geometry["joint_z_m"])])
    top = nodes[_NODE]
    u = top - joints
    u /= np.linalg.norm(u, axis=1)[:, None]
    r = top - centre_of_mass(nodes, body)
    A = np.vstack([u.T, np.cross(r, u).T])
    g = body["gravity_mps2"]
    half_rod = 0.5 * body["rod_mass_kg"] * g
    b = np.zeros(6)
    b[2] = (body["load_mass_kg"] + 3.0 * body["rod_mass_kg"]) * g
    b[3:] = half_rod * np.cross(r, _Z).sum(axis=0)
    return A, b, u


def robot_margins(forces, u, geometry, body):
    """(push_n, normal_n, tip_margin_nm, slide_margin_n), each (6,), for axial forces `forces`
    (+ compression) along rod unit vectors u (6, 3) (joint to node). See the module's text."""
    forces = np.asarray(forces, float)
    u = np.asarray(u, float).reshape(-1, 3)
    g = body["gravity_mps2"]
    push = np.abs(forces) * np.hypot(u[:, 0], u[:, 1])
    normal = body["robot_mass_kg"] * g + forces * u[:, 2] + 0.5 * body["rod_mass_kg"] * g
    tip = normal * body["tip_arm_m"] - push * geometry["joint_z_m"]
    hold = np.minimum(body["mu"] * np.maximum(normal, 0.0), body["drive_force_n"])
    return push, normal, tip, hold - push


def solve(agents_xy, nodes, geometry, body):
    """The Statics of a posture: agents_xy (6, 2) and nodes (3, 3) [m] that satisfy the rod and
    edge constraints (a Pack's, or cspace.unpack of a configuration)."""
    A, b, u = balance(agents_xy, nodes, geometry, body)
    S = A.copy()
    S[3:] /= geometry["circumradius_m"]
    sv = np.linalg.svd(S, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0.0 else math.inf
    if not cond < COND_UNBOUNDED:
        return Statics(None, cond, "singular posture (condition number %.3g): the rod lines are "
                       "linearly dependent, the load can move with every robot held, and the rod "
                       "forces that would hold it are unbounded" % cond)
    st = Statics(np.linalg.solve(A, b), cond)
    st.push_n, st.normal_n, st.tip_margin_nm, st.slide_margin_n = robot_margins(
        st.forces_n, u, geometry, body)
    return st


def of_pack(pack, geometry, body):
    """The Statics of a sim_harness.worlds.kinematics.Pack's current posture."""
    agents = np.column_stack([pack.ax, pack.ay])
    nodes = np.column_stack([pack.nx, pack.ny, pack.nz])
    return solve(agents, nodes, geometry, body)


# ---- the per-tick path: pure Python floats (the simulator's hot path) -----------------------

PIVOT_CHECK = 1e-4  # a scaled pivot below this (x the largest) sends the posture to solve()


def fast_forces(ax, ay, nx, ny, nz, geometry, body):
    """The axial rod forces [N] (list of 6, + compression) of a posture given as a Pack's lists,
    by Gaussian elimination with partial pivoting on the scaled balance; or None when a pivot is
    small (near singular: call solve() for the condition number and the verdict). Agrees with
    solve() to rounding (tests/test_statics.py). About 5 times cheaper than solve()."""
    jz = geometry["joint_z_m"]
    rc = geometry["circumradius_m"]
    g = body["gravity_mps2"]
    cx = (nx[0] + nx[1] + nx[2]) / 3.0
    cy = (ny[0] + ny[1] + ny[2]) / 3.0
    cz = (nz[0] + nz[1] + nz[2]) / 3.0
    ox, oy, oz = body["load_com_m"]
    if ox or oy or oz:  # the load frame (load_frame), in floats
        ex = nx[0] - cx; ey = ny[0] - cy; ez = nz[0] - cz
        k = 1.0 / math.sqrt(ex * ex + ey * ey + ez * ez)
        ex *= k; ey *= k; ez *= k
        ux = nx[1] - nx[0]; uy = ny[1] - ny[0]; uz = nz[1] - nz[0]
        vx = nx[2] - nx[0]; vy = ny[2] - ny[0]; vz = nz[2] - nz[0]
        zx = uy * vz - uz * vy; zy = uz * vx - ux * vz; zz = ux * vy - uy * vx
        k = 1.0 / math.sqrt(zx * zx + zy * zy + zz * zz)
        zx *= k; zy *= k; zz *= k
        yx = zy * ez - zz * ey; yy = zz * ex - zx * ez; yz = zx * ey - zy * ex
        cx += ex * ox + yx * oy + zx * oz
        cy += ey * ox + yy * oy + zy * oz
        cz += ez * ox + yz * oy + zz * oz
    hr = 0.5 * body["rod_mass_kg"] * g
    rows = [[0.0] * 7 for _ in range(6)]
    mx = my = 0.0  # sum of r_i x z (its z part is 0)
    for i in range(6):
        j = i >> 1
        dx = nx[j] - ax[i]
        dy = ny[j] - ay[i]
        dz = nz[j] - jz
        k = 1.0 / math.sqrt(dx * dx + dy * dy + dz * dz)
        dx *= k
        dy *= k
        dz *= k
        rx = (nx[j] - cx) / rc
        ry = (ny[j] - cy) / rc
        rz = (nz[j] - cz) / rc
        rows[0][i] = dx
        rows[1][i] = dy
        rows[2][i] = dz
        rows[3][i] = ry * dz - rz * dy
        rows[4][i] = rz * dx - rx * dz
        rows[5][i] = rx * dy - ry * dx
        mx += ry
        my -= rx
    rows[2][6] = (body["load_mass_kg"] + 3.0 * body["rod_mass_kg"]) * g
    rows[3][6] = hr * mx
    rows[4][6] = hr * my
    big = 0.0
    for c in range(6):
        p = c
        a = abs(rows[c][c])
        for r in range(c + 1, 6):
            v = abs(rows[r][c])
            if v > a:
                a = v
                p = r
        if p != c:
            rows[c], rows[p] = rows[p], rows[c]
        piv = rows[c][c]
        if a > big:
            big = a
        if a < PIVOT_CHECK * big:
            return None
        inv = 1.0 / piv
        rc_ = rows[c]
        for r in range(c + 1, 6):
            row = rows[r]
            m = row[c] * inv
            if m:
                for k in range(c + 1, 7):
                    row[k] -= m * rc_[k]
    f = [0.0] * 6
    for c in range(5, -1, -1):
        row = rows[c]
        s = row[6]
        for k in range(c + 1, 6):
            s -= row[k] * f[k]
        f[c] = s / row[c]
    return f


class RodWatch:
    """Rod forces and robot margins over a run, for sim_harness.metrics: observe(pack) each tick
    (or every `stride` ticks), then summary() and failures().

    The posture of every observed tick is solved (fast_forces; solve() when near singular). Per
    run: the largest compression and tension of any rod [N], the time with a rod in tension [s]
    (observed ticks x stride x dt), the smallest tipping [N m] and sliding [N] margins, the time
    a posture was singular enough that the forces are unbounded [s], the first time a margin
    went negative [s], and failures "tipped" / "slid" when one did."""

    def __init__(self, geometry, body, stride=1, dt=0.02):
        self.dt = dt
        self.geometry = geometry
        self.body = body
        self.stride = max(1, int(stride))
        self._n = 0
        self.observed = 0
        self.max_compression_n = 0.0
        self.max_tension_n = 0.0
        self.tension_ticks = 0
        self.unbounded_ticks = 0
        self.min_tip_margin_nm = math.inf
        self.min_slide_margin_n = math.inf
        self.first_tip_s = None
        self.first_slide_s = None
        g = body["gravity_mps2"]
        self._weight = body["robot_mass_kg"] * g + 0.5 * body["rod_mass_kg"] * g
        self._arm = body["tip_arm_m"]
        self._mu = body["mu"]
        self._drive = body["drive_force_n"]
        self._jz = geometry["joint_z_m"]
        self._rod = geometry["rod_m"]
        # a world with rod forces of its own (MuJoCo: pack.rod_forces()), read at the same
        # samples: its largest compression and tension, and how far they are from the statics'
        self.world_samples = 0
        self.world_max_compression_n = 0.0
        self.world_max_tension_n = 0.0
        self.world_gap_max_n = 0.0
        self._world_gap_sq = 0.0

    def observe(self, t, pack):
        n = self._n
        self._n = n + 1
        if n % self.stride:
            return
        self.observed += 1
        ax, ay, nx, ny, nz = pack.ax, pack.ay, pack.nx, pack.ny, pack.nz
        f = fast_forces(ax, ay, nx, ny, nz, self.geometry, self.body)
        if f is None:
            st = of_pack(pack, self.geometry, self.body)
            if st.unbounded:
                self.unbounded_ticks += 1
                return
            f = [float(v) for v in st.forces_n]
        jz = self._jz
        tension = False
        for i in range(6):
            fi = f[i]
            if fi > self.max_compression_n:
                self.max_compression_n = fi
            if fi < 0.0:
                tension = True
                if -fi > self.max_tension_n:
                    self.max_tension_n = -fi
            j = i >> 1
            dx = nx[j] - ax[i]
            dy = ny[j] - ay[i]
            dz = nz[j] - jz
            k = abs(fi) / math.sqrt(dx * dx + dy * dy + dz * dz)
            push = k * math.sqrt(dx * dx + dy * dy)
            normal = self._weight + fi * dz / self._rod
            tip = normal * self._arm - push * jz
            hold = self._mu * normal if normal > 0.0 else 0.0
            if hold > self._drive:
                hold = self._drive
            slide = hold - push
            if tip < self.min_tip_margin_nm:
                self.min_tip_margin_nm = tip
            if slide < self.min_slide_margin_n:
                self.min_slide_margin_n = slide
            if tip < 0.0 and self.first_tip_s is None:
                self.first_tip_s = t
            if slide < 0.0 and self.first_slide_s is None:
                self.first_slide_s = t
        if tension:
            self.tension_ticks += 1
        world = getattr(pack, "rod_forces", None)
        if world is not None:
            self._observe_world(world(), f)

    def _observe_world(self, wf, f):
        """The world's own axial rod forces wf (+ compression) against the statics' f [N]."""
        self.world_samples += 1
        for i in range(6):
            w = float(wf[i])
            if w > self.world_max_compression_n:
                self.world_max_compression_n = w
            if -w > self.world_max_tension_n:
                self.world_max_tension_n = -w
            gap = abs(w - f[i])
            if gap > self.world_gap_max_n:
                self.world_gap_max_n = gap
            self._world_gap_sq += gap * gap

    def failures(self):
        return ground_failures(self.first_tip_s, self.first_slide_s)

    def summary(self):
        """JSON-ready figures of the run (None where nothing was observed)."""
        seen = self.observed > self.unbounded_ticks
        return {
            "rod_max_compression_n": self.max_compression_n if seen else None,
            "rod_max_tension_n": self.max_tension_n if seen else None,
            "rod_tension_s": self.tension_ticks * self.stride * self.dt,
            "rod_unbounded_s": self.unbounded_ticks * self.stride * self.dt,
            "min_tip_margin_nm": self.min_tip_margin_nm if seen else None,
            "min_slide_margin_n": self.min_slide_margin_n if seen else None,
            "first_tip_s": self.first_tip_s,
            "first_slide_s": self.first_slide_s,
            "statics_stride": self.stride,
            **(self.world_summary() if self.world_samples else {}),
        }

    def world_summary(self):
        """The world's own rod forces (MuJoCo's) beside the statics': largest compression and
        tension [N], and their difference from the statics' at the same samples and postures,
        largest and RMS over rods and samples [N]."""
        n = 6 * self.world_samples
        return {
            "mujoco_rod_max_compression_n": self.world_max_compression_n,
            "mujoco_rod_max_tension_n": self.world_max_tension_n,
            "rod_force_gap_max_n": self.world_gap_max_n,
            "rod_force_gap_rms_n": math.sqrt(self._world_gap_sq / n),
        }
