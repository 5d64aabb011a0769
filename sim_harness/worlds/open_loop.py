"""The kinematic world checked by MuJoCo, open loop: MuJoCo's robots are driven along the agent
paths a kinematic run recorded (no controllers), and the load's nodes are compared, tick by tick,
with the nodes the kinematic world put there (issue 15, part 3).

Two drives, to tell apart what each part of the MuJoCo world contributes:

    exact   each robot's x and y (its free joint's, and its drive pad's slide joints) are set,
            every 1 ms physics step, to the recorded path (linear within the control tick, the
            path's velocity as the joints' velocity; its height and attitude left free): the
            robots go exactly where the kinematic robots went, as mocap bodies would, and what
            is left is MuJoCo's: soft rod constraints (solref/solimp) and the load's mass and
            inertia (the kinematic world is quasi-static)
    servo   each robot's drive servo is commanded the velocity that takes it to the recorded
            position in one tick (MujocoWorld.move_agents, as in the closed loop): the servos'
            lag and force limit come on top

Positions are read after mj_kinematics at the end of each tick (mj_step leaves xpos one
physics step behind qpos). numpy and mujoco; host only."""

import mujoco
import numpy as np

from shared_algo.params import N_AGENTS
from sim_harness.worlds.kinematics import Pack
from sim_harness.worlds.mujoco_model import MujocoWorld

DRIVES = ("exact", "servo")


class Replay:
    """The outcome of one replay.

    drive           "exact" or "servo"
    node_gap_m      (ticks,) largest distance of a node from the kinematic run's [m], per tick
    agent_gap_m     (ticks,) largest distance of a robot from its recorded path [m], per tick
    anchor_m        (ticks,) largest rod-end-to-node distance: the constraints' softness [m]
    t               (ticks,) time [s]
    """

    def __init__(self, drive, t, node_gap, agent_gap, anchor):
        self.drive = drive
        self.t = np.asarray(t)
        self.node_gap_m = np.asarray(node_gap)
        self.agent_gap_m = np.asarray(agent_gap)
        self.anchor_m = np.asarray(anchor)

    def summary(self):
        k = int(np.argmax(self.node_gap_m))
        return {"drive": self.drive, "max_node_gap_m": float(self.node_gap_m[k]),
                "at_s": float(self.t[k]), "median_node_gap_m": float(np.median(self.node_gap_m)),
                "max_agent_gap_m": float(self.agent_gap_m.max()), "max_anchor_m": float(self.anchor_m.max())}


def start_pack(run):
    """The kinematic Pack at the recorded run's first tick (run.start.pack has moved on)."""
    tr, g = run.trace, run.scenario.geometry
    a, n = tr.agents[0], tr.nodes[0]
    pack = Pack(g)
    pack.set_from_nodes(list(a[0::2]), list(a[1::2]), [n[3 * j:3 * j + 3] for j in range(3)])
    return pack


def _joints(world):
    """Per robot and axis (x, y): the qpos and qvel addresses of its pad's slide joint and of its
    own free joint's translation (a robot is a free body standing on its pad)."""
    m = world.sim.model
    pads, free = [], []
    for i in range(N_AGENTS):
        for ax in "xy":
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "robot_%d_%s" % (i, ax))
            if j < 0:
                raise ValueError("the MuJoCo model has no slide joint robot_%d_%s to drive exactly" % (i, ax))
            pads.append((int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])))
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "robot_%d_free" % i)
        if j < 0:
            raise ValueError("the MuJoCo model has no free joint robot_%d_free to drive exactly" % i)
        free += [(int(m.jnt_qposadr[j]) + c, int(m.jnt_dofadr[j]) + c) for c in (0, 1)]
    return pads, free


def replay(run, drive="servo", body=None, until_s=None):
    """Drive MuJoCo's robots along `run`'s recorded agent paths (a kinematic runner.run with its
    trace), by `drive` ("exact" or "servo"); body: the physical parameters (default: the
    scenario's); until_s: stop after this recorded time (default: the whole run). Returns a
    Replay."""
    if drive not in DRIVES:
        raise ValueError("drive: %r (known: %s)" % (drive, ", ".join(DRIVES)))
    sc, tr = run.scenario, run.trace
    if tr is None or len(tr.t) < 2:
        raise ValueError("replay: the run has no recorded trace (runner.run(record=True))")
    dt = 1.0 / sc.rate_hz
    world = MujocoWorld(sc.geometry, body if body is not None else sc.body_params(), start_pack(run), dt,
                        headings=run.start.headings)  # each robot's wheels turned as it is
    model, data = world.sim.model, world.sim.data
    n_sub = world.steps_per_tick
    if drive == "exact":
        pads, free = _joints(world)
        qadr = np.array([q for q, _ in pads])
        vadr = np.array([v for _, v in pads])
        fq = np.array([q for q, _ in free])
        fv = np.array([v for _, v in free])
        origin = np.asarray(tr.agents[0])
        # no servo forces: they would act on the robots within a step, and through the rods on
        # the load, before the joints are set again (the joints alone say where the robots are)
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_ACTUATION
    t_out, node_gap, agent_gap, anchor = [], [], [], []
    for k in range(1, len(tr.t)):
        if until_s is not None and tr.t[k] > until_s:
            break
        a0, a1 = tr.agents[k - 1], tr.agents[k]
        if drive == "servo":
            world.move_agents(list(a1[0::2]), list(a1[1::2]))
        else:  # joint coordinate = displacement from the model's start (its qpos0 is 0)
            q0 = np.asarray(a0) - origin
            step = np.asarray(a1) - np.asarray(a0)
            for s in range(n_sub):  # the pad and the robot on it, both where the path says
                data.qpos[qadr] = q0 + (s / n_sub) * step
                data.qpos[fq] = q0 + origin + (s / n_sub) * step
                data.qvel[vadr] = data.qvel[fv] = step / dt
                mujoco.mj_step(model, data)
            data.qpos[qadr] = np.asarray(a1) - origin
            data.qpos[fq] = np.asarray(a1)
        mujoco.mj_kinematics(model, data)
        agents, nodes = world.sim.posture()
        want_n = np.reshape(tr.nodes[k], (3, 3))
        want_a = np.reshape(a1, (N_AGENTS, 2))
        t_out.append(tr.t[k])
        node_gap.append(float(np.linalg.norm(nodes - want_n, axis=1).max()))
        agent_gap.append(float(np.linalg.norm(agents - want_a, axis=1).max()))
        anchor.append(world.sim.anchor_error_m())
    return Replay(drive, t_out, node_gap, agent_gap, anchor)


def check(run, body=None):
    """Both drives on one recorded run: {"exact": Replay.summary(), "servo": ...}."""
    return {d: replay(run, d, body).summary() for d in DRIVES}
