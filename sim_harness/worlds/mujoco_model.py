"""The pack as a MuJoCo model: MJCF generated from the preset's geometry, its physical parameters
(sim_harness.worlds.bodies) and an assembled posture (a kinematic solve), never hand-written.

    floor (plane)
    robot_i    body at (x_i, y_i, 0) on two world-aligned slide joints (robot_i_x, robot_i_y),
               each driven by an `intvelocity` servo (its integrated target holds the robot
               where its velocity command leaves it) whose force is limited to drive_force_n
    rod_i      child of robot_i, origin at the lower joint (joint_z_m up), a ball joint there;
               a capsule along its z axis of length rod_m and mass rod_mass_kg
    load       a free body at the nodes' centroid, axes the load frame (x to node 0, z the
               normal), mass load_mass_kg at load_com_m, inertia of a thin equilateral plate
               (M s^2 / 24, M s^2 / 24, M s^2 / 12) about its centre of mass; sites node_j
    eq_i       an equality `connect` of rod_i's upper end (0, 0, rod_m) to the load. MuJoCo takes
               the matching point on the load from qpos0, so the model is written in the
               assembled pose.

Numerics (measured in the issue; checked in tests/test_mujoco_model.py): 1 ms step,
`implicitfast`, Newton, equality solref "0.002 1" and solimp "0.99 0.999 0.0001" (MuJoCo clamps
solref's time constant to at least twice the step). No contacts: the robots stand on their slide
joints (they cannot tip in this model; the statics says when they would).

A rod's axial force is efc_force of its connect's 3 rows (the force on the rod at its upper end,
world frame; the load gets minus that), less the half weight the rod hangs on the load,
projected on the rod's axis: positive = compression, as in sim_harness.worlds.statics.
MuJoCo's quaternions are (w, x, y, z). Ids are looked up once, in MujocoPack.__init__."""

import math

import mujoco
import numpy as np

from shared_algo.params import N_AGENTS
from sim_harness.worlds.kinematics import Pack
from sim_harness.worlds.statics import load_frame

SOLREF = "0.002 1"
SOLIMP = "0.99 0.999 0.0001"
TIMESTEP_S = 0.001
SERVO_KP = 2000.0  # intvelocity servo stiffness [N/m] ...
SERVO_KV = 100.0   # ... and damping [N s/m]: about critical for a 1 kg robot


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


def mjcf(geometry, body, agents_xy, nodes):
    """The MJCF text of the pack at an assembled posture: agents_xy (6, 2), nodes (3, 3) [m]."""
    agents_xy = np.asarray(agents_xy, float).reshape(N_AGENTS, 2)
    nodes = np.asarray(nodes, float).reshape(3, 3)
    L = geometry["rod_m"]
    jz = geometry["joint_z_m"]
    s = geometry["edge_m"]
    radius = geometry["agent_radius_m"]
    g = body["gravity_mps2"]
    M = body["load_mass_kg"]
    m_rod = body["rod_mass_kg"]
    m_robot = body["robot_mass_kg"]
    drive = body["drive_force_n"]
    p, R = load_frame(nodes)
    out = ['<mujoco model="pack">',
           '  <compiler angle="radian" autolimits="true"/>',
           '  <option timestep="%g" integrator="implicitfast" solver="Newton" gravity="0 0 %.12g"'
           ' iterations="50" tolerance="1e-12"/>' % (TIMESTEP_S, -g),
           '  <default><geom contype="0" conaffinity="0"/>'
           '<equality solref="%s" solimp="%s"/></default>' % (SOLREF, SOLIMP),
           '  <worldbody>',
           '    <geom name="floor" type="plane" size="5 5 0.1"/>']
    for i in range(N_AGENTS):
        x, y = agents_xy[i]
        top = nodes[i >> 1]
        u = top - np.array([x, y, jz])
        u = u / np.linalg.norm(u)
        out += ['    <body name="robot_%d" pos="%s">' % (i, _f((x, y, 0.0))),
                '      <joint name="robot_%d_x" type="slide" axis="1 0 0"/>' % i,
                '      <joint name="robot_%d_y" type="slide" axis="0 1 0"/>' % i,
                '      <geom type="cylinder" size="%.12g %.12g" pos="0 0 %.12g" mass="%.12g"/>'
                % (radius, max(jz, 0.01) / 2, max(jz, 0.01) / 2, m_robot),
                '      <body name="rod_%d" pos="0 0 %.12g" quat="%s">' % (i, jz, _f(_quat_z_to(u))),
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
    out += ['    </body>', '  </worldbody>', '  <equality>']
    for i in range(N_AGENTS):
        out.append('    <connect name="eq_%d" body1="rod_%d" body2="load" anchor="0 0 %.12g"/>'
                   % (i, i, L))
    out += ['  </equality>', '  <actuator>']
    for i in range(N_AGENTS):
        for ax in "xy":
            out.append('    <intvelocity name="drive_%d_%s" joint="robot_%d_%s" kp="%g" kv="%g" '
                       'actrange="-10 10" forcerange="%.12g %.12g"/>'
                       % (i, ax, i, ax, SERVO_KP, SERVO_KV, -drive, drive))
    out += ['  </actuator>', '</mujoco>']
    return "\n".join(out) + "\n"


class MujocoPack:
    """A MuJoCo model and data of the pack, built at an assembled posture, with its ids looked up
    once. geometry: a shared_algo preset; body: sim_harness.worlds.bodies."""

    def __init__(self, geometry, body, agents_xy, nodes):
        self.geometry = geometry
        self.body = body
        self.xml = mjcf(geometry, body, agents_xy, nodes)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        name = mujoco.mjtObj
        self.robot_ids = [mujoco.mj_name2id(m, name.mjOBJ_BODY, "robot_%d" % i) for i in range(N_AGENTS)]
        self.rod_ids = [mujoco.mj_name2id(m, name.mjOBJ_BODY, "rod_%d" % i) for i in range(N_AGENTS)]
        self.node_sites = [mujoco.mj_name2id(m, name.mjOBJ_SITE, "node_%d" % j) for j in range(3)]
        self.eq_ids = [mujoco.mj_name2id(m, name.mjOBJ_EQUALITY, "eq_%d" % i) for i in range(N_AGENTS)]
        self.load_id = mujoco.mj_name2id(m, name.mjOBJ_BODY, "load")
        mujoco.mj_forward(self.model, self.data)

    def step(self, n=1):
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)

    def posture(self):
        """(agents_xy (6, 2), nodes (3, 3)) [m] of MuJoCo's current state."""
        d = self.data
        agents = np.array([d.xpos[b][:2] for b in self.robot_ids])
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
        out = np.zeros((N_AGENTS, 3))
        rows = np.nonzero(d.efc_type[:d.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY)[0]
        for r in rows:
            i = self.eq_ids.index(int(d.efc_id[r]))
            out[i, len([q for q in rows if q < r and d.efc_id[q] == d.efc_id[r]])] = -d.efc_force[r]
        return out

    def rod_forces(self):
        """(6,) axial rod forces [N], + compression: the force on the load from each rod plus
        the half of the rod's weight it carries, projected on the rod's axis."""
        half = np.array([0.0, 0.0, 0.5 * self.body["rod_mass_kg"] * self.body["gravity_mps2"]])
        f = self.load_forces() + half
        return np.einsum("ij,ij->i", f, self.rod_vectors())


# ---- the MuJoCo world behind the kinematic world's interface -------------------------------

RESIDUAL_BOUND_M = 1e-4  # the soft constraints' worst allowed residual in this world [m]


class MujocoWorld(Pack):
    """The pack in MuJoCo, with the kinematic Pack's interface (ax, ay, nx, ny, nz, centre(),
    tilt_deg(), worst_residual(), move_agents()), so sim_harness.runner runs it unchanged:
    move_agents(ax, ay) commands each robot's servo at the velocity that would take it there in
    one control tick and steps the physics (1 ms) for that tick; the robots go where their
    force-limited servos and the rods let them. Built from an assembled kinematic Pack."""

    residual_bound_m = RESIDUAL_BOUND_M

    def __init__(self, geometry, body, pack, dt):
        Pack.__init__(self, geometry)
        agents = np.column_stack([pack.ax, pack.ay])
        nodes = np.column_stack([pack.nx, pack.ny, pack.nz])
        self.sim = MujocoPack(geometry, body, agents, nodes)
        self.steps_per_tick = max(1, int(round(dt / self.sim.model.opt.timestep)))
        self.dt = self.steps_per_tick * self.sim.model.opt.timestep
        m = self.sim.model
        # per robot and axis: (actuator id, its act address, the slide joint's qpos address)
        self._servo = []
        for i in range(N_AGENTS):
            for ax in "xy":
                a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "drive_%d_%s" % (i, ax))
                j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "robot_%d_%s" % (i, ax))
                self._servo.append((a, int(m.actuator_actadr[a]), int(m.jnt_qposadr[j])))
        self._target = [0.0] * (2 * N_AGENTS)  # each servo's position target [m, joint coordinate]
        self._lead = body["drive_force_n"] / SERVO_KP  # the most a target may lead its robot [m]
        self.physics_steps = 0
        # per robot: where it is less where its commands alone would have put it [m] (x, y), and
        # the largest such distance of any robot so far: the ground a push took from it (a lag
        # of the servo adds at most a tick's step or so, a few millimetres)
        self.ground_lost = [[0.0, 0.0] for _ in range(N_AGENTS)]
        self.ground_lost_m = 0.0
        self._read()

    def _read(self):
        d = self.sim.data
        for i, b in enumerate(self.sim.robot_ids):
            self.ax[i] = float(d.xpos[b][0])
            self.ay[i] = float(d.xpos[b][1])
        for j, s in enumerate(self.sim.node_sites):
            self.nx[j], self.ny[j], self.nz[j] = (float(v) for v in d.site_xpos[s])

    def move_agents(self, ax, ay):
        # The drive is a velocity servo with position hold: force = kp (target - q) +
        # kv (v - q_dot), limited to drive_force_n. MuJoCo's intvelocity gives kp (act - q) -
        # kv q_dot with act integrating v; writing act = target + kv v / kp at the start of the
        # tick adds the kv v term. The target may lead its robot by at most drive_force_n / kp
        # (a saturated drive does not wind up a lead it would later catch up with a surge).
        d = self.sim.data
        ctrl, act, qpos = d.ctrl, d.act, d.qpos
        ff = SERVO_KV / SERVO_KP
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
        self._read()
        worst = self.ground_lost_m
        for i in range(N_AGENTS):  # this tick's miss: where it is less where it was sent
            g = self.ground_lost[i]
            g[0] += self.ax[i] - ax[i]
            g[1] += self.ay[i] - ay[i]
            d = math.hypot(g[0], g[1])
            if d > worst:
                worst = d
        self.ground_lost_m = worst
        return 1.0

    def rod_forces(self):
        """(6,) MuJoCo's axial rod forces [N], + compression."""
        return self.sim.rod_forces()
