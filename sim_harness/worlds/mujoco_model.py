"""The pack as a MuJoCo model: MJCF generated from the preset's geometry, its physical parameters
(sim_harness.worlds.bodies) and an assembled posture (a kinematic solve), never hand-written.

    floor (plane)
    pad_i      robot i's drive: a thin plate under its wheels (only they touch it) on two
               world-aligned slide joints (robot_i_x, robot_i_y), each driven by an
               `intvelocity` servo (its integrated target holds the pad where its velocity
               command leaves it), force limited to drive_force_n, gains from drive_tau_s
               (servo_gains). The pad is what the wheels' rims do: the floor moving under a
               robot whose driven wheels grip it. Its mass, PAD_MASS_KG, is the drive's
               moving part (rims, rotors through the gears)
    robot_i    a free body (mass robot_mass_kg, its centre at half the chassis' height) standing
               on three contact spheres at wheel_base_m from its centre, 120 degrees apart from
               its heading (shared_algo.omni's wheel 0), friction mu, condim 3: it can slip on
               its wheels (the push beats friction), be pushed back with its pad (the push beats
               the drive) and tip over about two wheels (the push's moment beats its weight's)
    rod_i      child of robot_i, origin at the lower joint (joint_z_m up), a ball joint there;
               a capsule along its z axis of length rod_m and mass rod_mass_kg
    load       a free body at the nodes' centroid, axes the load frame (x to node 0, z the
               normal), mass load_mass_kg at load_com_m, inertia of a thin equilateral plate
               (M s^2 / 24, M s^2 / 24, M s^2 / 12) about its centre of mass; sites node_j
    eq_i       an equality `connect` of rod_i's upper end (0, 0, rod_m) to the load. MuJoCo takes
               the matching point on the load from qpos0, so the model is written in the
               assembled pose.

Numerics (measured in the issue; checked in tests/test_mujoco_model.py): 1 ms step,
`implicitfast`, Newton, dense Jacobians, equality solref "0.002 1" and solimp "0.99 0.999
0.0001" (MuJoCo clamps solref's time constant to at least twice the step). Contacts: only the 18
wheel-pad pairs, named in <contact> (no broad phase), elliptic friction cones, solref "0.002 1",
solimp "0.99 0.999 0.001" (a wheel presses in about 2e-5 m).

A rod's axial force is efc_force of its connect's 3 rows (the force on the rod at its upper end,
world frame; the load gets minus that), less the half weight the rod hangs on the load,
projected on the rod's axis: positive = compression, as in sim_harness.worlds.statics. The
equality rows come first in efc_*, in the equalities' order (checked on every read; a slow
search otherwise). MuJoCo's quaternions are (w, x, y, z). Ids are looked up once, in
MujocoPack.__init__."""

import collections
import math

import mujoco
import numpy as np

from shared_algo.params import N_AGENTS
from sim_harness.worlds.kinematics import Pack
from sim_harness.worlds.statics import ground_failures, load_frame

SOLREF = "0.002 1"
SOLIMP = "0.99 0.999 0.0001"
TIMESTEP_S = 0.001
# the wheels' contacts: stiff (penetration ~1e-6 m under a robot's weight) and with a hard
# elliptic friction cone (impratio), so that a wheel under mu N of push creeps < 1 mm in 20 s
CONTACT_SOLREF = "0.002 1"
CONTACT_SOLIMP = "0.99 0.999 0.001"
IMPRATIO = 10.0
WHEEL_RADIUS_M = 0.01   # the contact spheres' radius [m] (their centres wheel_base_m out)
PAD_MASS_KG = 0.1       # the drive's moving part: wheel rims and the motors' rotors as the floor
                        # sees them through the gears [kg] (lighter: the wheels spin more, 0.02 kg
                        # slipped 2 cm in 20 s of narrow-passage, 0.1 kg 4 mm)
HOLD_DAMPING = 1.118    # damping ratio of the servo's position hold: kp = m / (5 tau^2)


def servo_gains(body):
    """(kp [N/m], kv [N s/m]) of a robot's drive servo from the stated assumptions: its velocity
    loop's time constant drive_tau_s = m / kv (m the robot's and its drive's mass) and a position
    hold with damping ratio HOLD_DAMPING, kp = kv^2 / (4 m HOLD_DAMPING^2) = m / (5 tau^2).
    The lab default (1 kg, 10 ms): about 2000 N/m and 100 N s/m."""
    m = body["robot_mass_kg"] + PAD_MASS_KG
    tau = body["drive_tau_s"]
    kv = m / tau
    return kv * kv / (4.0 * m * HOLD_DAMPING * HOLD_DAMPING), kv


def _f(v):
    return " ".join("%.12g" % float(x) for x in v)


def _quat_z_to(u):
    """(w, x, y, z) rotating the z axis onto unit vector u."""
    u = np.asarray(u, float)
    c = float(np.clip(u[2], -1.0, 1.0))
    axis = np.array([-u[1], u[0], 0.0])  # z x u
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0]) if c > 0 else np.array([0.0, 1.0, 0.0, 0.0])
    half = 0.5 * math.atan2(s, c)
    return np.concatenate([[math.cos(half)], math.sin(half) * axis / s])


def _quat_of(R):
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(R, float).reshape(-1))
    return q


def _rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def mjcf(geometry, body, agents_xy, nodes, headings=None):
    """The MJCF text of the pack at an assembled posture: agents_xy (6, 2), nodes (3, 3) [m];
    headings (6,) [rad] turn each robot's wheel triangle (shared_algo.omni: wheel 0 on the
    body's x axis), default 0."""
    agents_xy = np.asarray(agents_xy, float).reshape(N_AGENTS, 2)
    nodes = np.asarray(nodes, float).reshape(3, 3)
    headings = np.zeros(N_AGENTS) if headings is None else np.asarray(headings, float).reshape(N_AGENTS)
    L = geometry["rod_m"]
    jz = geometry["joint_z_m"]
    s = geometry["edge_m"]
    radius = geometry["agent_radius_m"]
    g = body["gravity_mps2"]
    M = body["load_mass_kg"]
    m_rod = body["rod_mass_kg"]
    m_robot = body["robot_mass_kg"]
    drive = body["drive_force_n"]
    mu = body["mu"]
    wb = body["wheel_base_m"]
    kp, kv = servo_gains(body)
    rw = WHEEL_RADIUS_M
    h = max(jz, 0.02)  # the chassis' height [m] (its mass centred at half of it)
    i_xx = m_robot * (3 * radius * radius + h * h) / 12.0
    i_zz = m_robot * radius * radius / 2.0
    p, R = load_frame(nodes)
    out = ['<mujoco model="pack">',
           '  <compiler angle="radian" autolimits="true"/>',
           '  <option timestep="%g" integrator="implicitfast" solver="Newton" gravity="0 0 %.12g"'
            ' iterations="50" tolerance="1e-12" cone="elliptic" impratio="%g" jacobian="dense"/>'
           % (TIMESTEP_S, -g, IMPRATIO),
           '  <default><geom contype="0" conaffinity="0"/>'
           '<equality solref="%s" solimp="%s"/></default>' % (SOLREF, SOLIMP),
           '  <worldbody>',
           '    <geom name="floor" type="plane" size="5 5 0.1"/>']
    for i in range(N_AGENTS):
        x, y = agents_xy[i]
        top = nodes[i >> 1]
        u = top - np.array([x, y, jz])
        u = u / np.linalg.norm(u)
        Rh = _rot_z(headings[i])
        # the drive: a pad under robot i's wheels (only they touch it), on two world slides
        out += ['    <body name="pad_%d" pos="%s">' % (i, _f((x, y, 0.0))),
                '      <joint name="robot_%d_x" type="slide" axis="1 0 0"/>' % i,
                '      <joint name="robot_%d_y" type="slide" axis="0 1 0"/>' % i,
                '      <geom name="pad_%d" type="box" size="5 5 0.005" pos="0 0 -0.005" mass="%.12g"/>'
                % (i, PAD_MASS_KG),
                '    </body>']
        # the robot: a free body standing on its three wheels
        out += ['    <body name="robot_%d" pos="%s" quat="%s">' % (i, _f((x, y, 0.0)), _f(_quat_of(Rh))),
                '      <freejoint name="robot_%d_free"/>' % i,
                '      <inertial pos="0 0 %.12g" mass="%.12g" diaginertia="%.12g %.12g %.12g"/>'
                % (h / 2, m_robot, i_xx, i_xx, i_zz),
                '      <geom type="cylinder" size="%.12g %.12g" pos="0 0 %.12g" mass="0"/>'
                % (radius, h / 2, h / 2)]
        for k in range(3):
            a = 2.0 * math.pi * k / 3.0
            out.append('      <geom name="wheel_%d_%d" type="sphere" size="%.12g" pos="%s" mass="0"/>'
                       % (i, k, rw, _f((wb * math.cos(a), wb * math.sin(a), rw))))
        out += ['      <body name="rod_%d" pos="0 0 %.12g" quat="%s">'
                % (i, jz, _f(_quat_of(Rh.T @ _rot_of_z_to(u)))),
                '        <joint name="rod_%d_ball" type="ball" damping="0.001" armature="1e-4"/>' % i]
        if m_rod > 0.0:
            out.append('        <geom type="capsule" fromto="0 0 0 0 0 %.12g" size="0.005" mass="%.12g"/>'
                       % (L, m_rod))
        else:  # a light rod: a tiny mass at mid-length keeps the body valid
            out.append('        <inertial pos="0 0 %.12g" mass="1e-6" diaginertia="1e-9 1e-9 1e-9"/>'
                       % (L / 2))
        out += ['      </body>', '    </body>']
    com = np.asarray(body["load_com_m"], float)
    izz = M * s * s / 12.0
    ixx = 0.5 * izz * 1.001  # a plate with a little thickness: A + B >= C strictly
    out += ['    <body name="load" pos="%s" quat="%s">' % (_f(p), _f(_quat_of(R))),
            '      <freejoint name="load_free"/>',
            '      <inertial pos="%s" mass="%.12g" diaginertia="%.12g %.12g %.12g"/>'
            % (_f(com), M, ixx, ixx, izz)]
    for j in range(3):
        local = R.T @ (nodes[j] - p)
        out.append('      <site name="node_%d" pos="%s" size="0.01"/>' % (j, _f(local)))
    for j, k in ((0, 1), (1, 2), (2, 0)):
        a = R.T @ (nodes[j] - p)
        b = R.T @ (nodes[k] - p)
        out.append('      <geom type="capsule" fromto="%s %s" size="0.008" mass="0"/>' % (_f(a), _f(b)))
    out += ['    </body>', '  </worldbody>', '  <contact>']
    # every contact is named here, so MuJoCo's broad phase has nothing to search: each wheel
    # of robot i on its pad, friction mu, condim 3 (two sliding directions)
    for i in range(N_AGENTS):
        for k in range(3):
            out.append('    <pair geom1="wheel_%d_%d" geom2="pad_%d" condim="3" friction="%.12g %.12g 0 0 0" '
                       'solref="%s" solimp="%s"/>' % (i, k, i, mu, mu, CONTACT_SOLREF, CONTACT_SOLIMP))
    out += ['  </contact>', '  <equality>']
    for i in range(N_AGENTS):
        out.append('    <connect name="eq_%d" body1="rod_%d" body2="load" anchor="0 0 %.12g"/>'
                   % (i, i, L))
    out += ['  </equality>', '  <actuator>']
    for i in range(N_AGENTS):
        for ax in "xy":
            out.append('    <intvelocity name="drive_%d_%s" joint="robot_%d_%s" kp="%.12g" kv="%.12g" '
                       'actrange="-10 10" forcerange="%.12g %.12g"/>'
                       % (i, ax, i, ax, kp, kv, -drive, drive))
    out += ['  </actuator>', '</mujoco>']
    return "\n".join(out) + "\n"


def _rot_of_z_to(u):
    """The rotation matrix taking the z axis onto unit vector u."""
    q = _quat_z_to(u)
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, q)
    return m.reshape(3, 3)


class MujocoPack:
    """A MuJoCo model and data of the pack, built at an assembled posture, with its ids looked up
    once. geometry: a shared_algo preset; body: sim_harness.worlds.bodies; headings (6,) [rad]:
    each robot's heading (its wheel triangle), default 0."""

    def __init__(self, geometry, body, agents_xy, nodes, headings=None):
        self.geometry = geometry
        self.body = body
        self.xml = mjcf(geometry, body, agents_xy, nodes, headings)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        name = mujoco.mjtObj
        self.robot_ids = [mujoco.mj_name2id(m, name.mjOBJ_BODY, "robot_%d" % i) for i in range(N_AGENTS)]
        self.pad_ids = [mujoco.mj_name2id(m, name.mjOBJ_BODY, "pad_%d" % i) for i in range(N_AGENTS)]
        self.rod_ids = [mujoco.mj_name2id(m, name.mjOBJ_BODY, "rod_%d" % i) for i in range(N_AGENTS)]
        self.wheel_ids = np.array([[mujoco.mj_name2id(m, name.mjOBJ_GEOM, "wheel_%d_%d" % (i, k))
                                    for k in range(3)] for i in range(N_AGENTS)])
        self.node_sites = [mujoco.mj_name2id(m, name.mjOBJ_SITE, "node_%d" % j) for j in range(3)]
        self.eq_ids = [mujoco.mj_name2id(m, name.mjOBJ_EQUALITY, "eq_%d" % i) for i in range(N_AGENTS)]
        self.load_id = mujoco.mj_name2id(m, name.mjOBJ_BODY, "load")
        # MuJoCo puts the equality rows first in efc_*, each connect's 3 rows in a row, in the
        # order of the equalities: rows 3 i .. 3 i + 2 are eq_i's (checked on every read)
        self._eq_rows = np.repeat(np.array(self.eq_ids), 3)
        mujoco.mj_forward(self.model, self.data)

    def step(self, n=1):
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)

    def posture(self):
        """(agents_xy (6, 2), nodes (3, 3)) [m] of MuJoCo's current state; a robot's position is
        its rod's lower joint's (the robot's centre, joint_z_m up while it stands)."""
        d = self.data
        agents = np.array([d.xpos[b][:2] for b in self.rod_ids])
        nodes = np.array([d.site_xpos[s] for s in self.node_sites])
        return agents, nodes

    def rod_vectors(self):
        """(6, 3) unit vectors along each rod, lower joint to upper end, from MuJoCo's state."""
        d = self.data
        return np.array([d.xmat[b].reshape(3, 3)[:, 2] for b in self.rod_ids])

    def anchor_error_m(self):
        """The largest distance [m] between a rod's upper end and its node on the load."""
        d = self.data
        L = self.geometry["rod_m"]
        ends = np.array([d.xpos[b] + L * d.xmat[b].reshape(3, 3)[:, 2] for b in self.rod_ids])
        nodes = np.array([d.site_xpos[s] for s in self.node_sites])
        return float(np.abs(np.linalg.norm(ends - nodes[[i >> 1 for i in range(N_AGENTS)]], axis=1)).max())

    def load_forces(self):
        """(6, 3): the force on the load from each rod [N], world frame (minus the efc_force of
        the rod's connect rows, which act on the rod)."""
        d = self.data
        n = 3 * N_AGENTS
        if (d.nefc >= n and (d.efc_type[:n] == mujoco.mjtConstraint.mjCNSTR_EQUALITY).all()
                and (d.efc_id[:n] == self._eq_rows).all()):
            return -d.efc_force[:n].reshape(N_AGENTS, 3)
        out = np.zeros((N_AGENTS, 3))  # not in the usual order: find each row (slow path)
        rows = np.nonzero(d.efc_type[:d.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY)[0]
        seen = {}
        for r in rows:
            i = self.eq_ids.index(int(d.efc_id[r]))
            k = seen.get(i, 0)
            seen[i] = k + 1
            out[i, k] = -d.efc_force[r]
        return out

    def rod_forces(self):
        """(6,) axial rod forces [N], + compression: the force on the load from each rod plus
        the half of the rod's weight it carries, projected on the rod's axis."""
        half = np.array([0.0, 0.0, 0.5 * self.body["rod_mass_kg"] * self.body["gravity_mps2"]])
        f = self.load_forces() + half
        return np.einsum("ij,ij->i", f, self.rod_vectors())

    def robot_tilts_deg(self):
        """(6,) each robot's tilt [deg]: the angle of its chassis' axis from the vertical."""
        d = self.data
        zz = np.clip(d.xmat[self.robot_ids, 8], -1.0, 1.0)
        return np.degrees(np.arccos(zz))

    def wheel_lifts_m(self):
        """(6,) the highest wheel of each robot above its floor [m] (its sphere's lowest point; the
        contacts' softness leaves a few micrometres below 0 while the wheel stands)."""
        d = self.data
        return (d.geom_xpos[self.wheel_ids, 2] - WHEEL_RADIUS_M).max(axis=1)

    def wheel_slips_m(self):
        """(6, 2) how far each robot's wheels have slipped on its drive's pad since the model was
        built [m] (robot origin less pad, less that at the start)."""
        d = self.data
        r = d.xpos[self.robot_ids, :2]
        p = d.xpos[self.pad_ids, :2]
        if not hasattr(self, "_slip0"):
            self._slip0 = r - p
        return r - p - self._slip0


# ---- the MuJoCo world behind the kinematic world's interface -------------------------------

RESIDUAL_BOUND_M = 1e-4  # the soft constraints' worst allowed residual in this world [m]
TIP_TILT_DEG = 5.0  # a robot tilted this far has tipped [deg] (a wheel 6 mm up: past rocking) ...
SLIDE_M = 0.025     # ... and one pushed this far off its commands within SLIDE_WINDOW_S has slid [m]:
                    # about twice the servo's lag alone at its worst (13.7 mm: trim's corrections
                    # at full speed in 400 trials of the Sec. VI.A study; 7.6 mm carrying on the
                    # courses; 3 mm balance, lab-balance)
SLIDE_WINDOW_S = 1.0


class MujocoWorld(Pack):
    """The pack in MuJoCo, with the kinematic Pack's interface (ax, ay, nx, ny, nz, centre(),
    tilt_deg(), worst_residual(), move_agents()), so sim_harness.runner runs it unchanged:
    move_agents(ax, ay) commands each robot's servo at the velocity that would take it there in
    one control tick and steps the physics (1 ms) for that tick; the robots go where their
    force-limited servos, their wheels' friction and the rods let them. Built from an assembled
    kinematic Pack; headings (6,) [rad] turn the robots' wheel triangles (default 0).

    Each tick it watches the robots lose their ground, by MuJoCo's state, not the statics:
    tipped   a robot tilted more than TIP_TILT_DEG (it turns about its other wheels, one
             wheel 6 mm off the floor); robot_max_tilt_deg, first_tip_s. wheel_lift_max_m
             shows the rocking short of that: a 1.5 kg load dropping into its rods at the
             start of lab-heavy-load lifts a wheel 1.4 mm (1.2 deg) for a moment, and it
             comes back
    slid     a robot pushed more than SLIDE_M (2.5 cm) off where its commands put it within
             SLIDE_WINDOW_S (each tick's miss, summed over the window): its wheels slipped on
             the floor (the push beat friction; wheel_slip_max_m, net, says how far) or its
             drive gave way (the push beat drive_force_n); first_slide_s,
             ground_lost_window_max_m. (A window, because the servo's lag leaves misses
             too, up to 13.7 mm within a second at full speed, and over a 90 s run their
             sum, ground_lost_m, reaches centimetres with every margin safe.)
    physical_failures() names them as the statics does (sim_harness.worlds.statics)."""

    residual_bound_m = RESIDUAL_BOUND_M

    def __init__(self, geometry, body, pack, dt, headings=None):
        Pack.__init__(self, geometry)
        agents = np.column_stack([pack.ax, pack.ay])
        nodes = np.column_stack([pack.nx, pack.ny, pack.nz])
        self.sim = MujocoPack(geometry, body, agents, nodes, headings)
        self.steps_per_tick = max(1, int(round(dt / self.sim.model.opt.timestep)))
        self.dt = self.steps_per_tick * self.sim.model.opt.timestep
        m = self.sim.model
        kp, kv = servo_gains(body)
        self._ff = kv / kp
        # per robot and axis: (actuator id, its act address, the pad's slide joint qpos address)
        self._servo = []
        for i in range(N_AGENTS):
            for ax in "xy":
                a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "drive_%d_%s" % (i, ax))
                j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "robot_%d_%s" % (i, ax))
                self._servo.append((a, int(m.actuator_actadr[a]), int(m.jnt_qposadr[j])))
        self._target = [0.0] * (2 * N_AGENTS)  # each servo's position target [m, joint coordinate]
        self._lead = body["drive_force_n"] / kp  # the most a target may lead its pad [m]
        self.physics_steps = 0
        self.t = 0.0
        # per robot: where it is less where its commands alone would have put it [m] (x, y), and
        # the largest such distance of any robot so far: the ground a push took from it (a lag
        # of the servo adds at most a tick's step or so, a few millimetres)
        self.ground_lost = [[0.0, 0.0] for _ in range(N_AGENTS)]
        self.ground_lost_m = 0.0
        self.robot_max_tilt_deg = 0.0
        self.wheel_lift_max_m = 0.0
        self.wheel_slip_max_m = 0.0
        self.ground_lost_window_max_m = 0.0
        self.first_tip_s = None
        self.first_slide_s = None
        self.sim.wheel_slips_m()  # their zero
        self._window = collections.deque(maxlen=max(1, int(round(SLIDE_WINDOW_S / self.dt))) + 1)
        self._window.append(np.zeros((N_AGENTS, 2)))
        self._read()

    def _read(self):
        d = self.sim.data
        for i, b in enumerate(self.sim.rod_ids):
            self.ax[i] = float(d.xpos[b][0])
            self.ay[i] = float(d.xpos[b][1])
        for j, s in enumerate(self.sim.node_sites):
            self.nx[j], self.ny[j], self.nz[j] = (float(v) for v in d.site_xpos[s])

    def worst_residual(self):
        """The worst constraint residual [m]: a rod's upper end off its node (MuJoCo's connect),
        or a load edge off its length (0: the load is one rigid body)."""
        return self.sim.anchor_error_m()

    def move_agents(self, ax, ay):
        # The drive is a velocity servo with position hold: force = kp (target - q) +
        # kv (v - q_dot), limited to drive_force_n. MuJoCo's intvelocity gives kp (act - q) -
        # kv q_dot with act integrating v; writing act = target + kv v / kp at the start of the
        # tick adds the kv v term. The target may lead its pad by at most drive_force_n / kp
        # (a saturated drive does not wind up a lead it would later catch up with a surge).
        d = self.sim.data
        ctrl, act, qpos = d.ctrl, d.act, d.qpos
        ff = self._ff
        lead = self._lead
        target = self._target
        for k, (a, actadr, qadr) in enumerate(self._servo):
            i = k >> 1
            v = ((ax[i] - self.ax[i]) if k & 1 == 0 else (ay[i] - self.ay[i])) / self.dt
            q = qpos[qadr]
            t = target[k]
            if t - q > lead:
                t = q + lead
            elif q - t > lead:
                t = q - lead
            act[actadr] = t + ff * v
            ctrl[a] = v
            target[k] = t + v * self.dt
        self.sim.step(self.steps_per_tick)
        self.physics_steps += self.steps_per_tick
        self.t += self.dt
        self._read()
        worst = self.ground_lost_m
        for i in range(N_AGENTS):  # this tick's miss: where it is less where it was sent
            g = self.ground_lost[i]
            g[0] += self.ax[i] - ax[i]
            g[1] += self.ay[i] - ay[i]
            dist = math.hypot(g[0], g[1])
            if dist > worst:
                worst = dist
        self.ground_lost_m = worst
        self._watch_ground()
        return 1.0

    def _watch_ground(self):
        sim = self.sim
        tilt = float(sim.robot_tilts_deg().max())
        lift = float(sim.wheel_lifts_m().max())
        slip = float(np.hypot(*sim.wheel_slips_m().T).max())
        g = np.array(self.ground_lost)
        w = self._window
        w.append(g)
        lost = float(np.hypot(*(g - w[0]).T).max())
        if lost > self.ground_lost_window_max_m:
            self.ground_lost_window_max_m = lost
        if self.first_slide_s is None and lost > SLIDE_M:
            self.first_slide_s = self.t
        if tilt > self.robot_max_tilt_deg:
            self.robot_max_tilt_deg = tilt
        if lift > self.wheel_lift_max_m:
            self.wheel_lift_max_m = lift
        if slip > self.wheel_slip_max_m:
            self.wheel_slip_max_m = slip
        if self.first_tip_s is None and tilt > TIP_TILT_DEG:
            self.first_tip_s = self.t

    def physical_failures(self):
        """"tipped" and/or "slid" as MuJoCo showed them (the class's text)."""
        return ground_failures(self.first_tip_s, self.first_slide_s)

    def ground_summary(self):
        """JSON-ready figures of the robots' ground in this run (the class's text)."""
        return {
            "robot_max_tilt_deg": self.robot_max_tilt_deg,
            "wheel_lift_max_m": self.wheel_lift_max_m,
            "wheel_slip_max_m": self.wheel_slip_max_m,
            "ground_lost_window_max_m": self.ground_lost_window_max_m,
            "ground_lost_m": self.ground_lost_m,
            "mujoco_first_tip_s": self.first_tip_s,
            "mujoco_first_slide_s": self.first_slide_s,
        }

    def rod_forces(self):
        """(6,) MuJoCo's axial rod forces [N], + compression."""
        return self.sim.rod_forces()
