"""The closed loop of Section IV: each tick, the one sensing function builds every agent's
measurement from the full state, six independent shared_algo controllers act, the agents move
(speed and wheel limits), and the 6-PPSS kinematics carry the load with them.

    for each tick:  state -> sense() x6 -> controller.step() x6 -> wheels -> Pack.move_agents()
"""

import math
import random

from shared_algo import omni
from shared_algo.controller import CONTROLLERS, make_controller
from shared_algo.params import N_AGENTS
from shared_algo.sensing import Measurement, PackState, sense
from sim_harness.metrics import STATICS_HZ, Metrics
from sim_harness.placement import start_configuration


class Trace:
    """Per-tick record of a run. t [s]; tilt [deg]; agents [(x0, y0, ..., x5, y5)] [m];
    nodes [(x0, y0, z0, ..., z2)] [m]; rods [(t, (f0, ..., f5))] [s, N]: the world's own axial
    rod forces (+ compression), every `rod_every`-th tick, from a world that computes them
    (pack.rod_forces(): MuJoCo's constraint forces); empty for the kinematic world, whose forces
    are the statics of its postures (sim_harness.record.rod_force_series)."""

    def __init__(self, rod_every=5):
        self.t = []
        self.tilt = []
        self.agents = []
        self.nodes = []
        self.rods = []
        self.rod_every = max(1, int(rod_every))

    def add(self, t, tilt, pack):
        if len(self.t) % self.rod_every == 0:
            forces = getattr(pack, "rod_forces", None)
            if forces is not None:
                self.rods.append((t, tuple(float(f) for f in forces())))
        self.t.append(t)
        self.tilt.append(tilt)
        self.agents.append(tuple(v for i in range(N_AGENTS) for v in (pack.ax[i], pack.ay[i])))
        self.nodes.append(tuple(v for j in range(3) for v in (pack.nx[j], pack.ny[j], pack.nz[j])))


class Run:
    """One simulated run of a scenario: `start`, `metrics` (sim_harness.metrics.Metrics), `trace`
    (a Trace, or None when not recorded), the controllers used and the route (sim_harness.route.Route,
    or None when the robots were told the goal itself)."""

    def __init__(self, scenario, start, metrics, trace, controllers, route=None):
        self.scenario, self.start, self.metrics, self.trace, self.controllers = (
            scenario, start, metrics, trace, controllers)
        self.route = route


def sync_state(state, pack, t):
    """Copy the pack's agents and nodes, and the time, into a shared_algo PackState."""
    state.t = t
    state.ax[:] = pack.ax
    state.ay[:] = pack.ay
    state.nx[:] = pack.nx
    state.ny[:] = pack.ny
    state.nz[:] = pack.nz


def world_state(sc, pack, headings, state=None):
    """A shared_algo PackState of the simulator's pack, obstacles and goal (full information)."""
    state = state if state is not None else PackState()
    sync_state(state, pack, 0.0)
    state.heading[:] = headings
    state.discs = sc.discs
    state.polys = sc.polygons
    if sc.goal is not None:
        state.goal_x, state.goal_y = sc.goal
    return state


def plan_route(sc, pack):
    """The scenario's route for the load centre from where the pack starts (sim_harness.route.Route),
    or None when it tells the robots the goal itself (route "straight", or no goal)."""
    if sc.route != "planned" or sc.goal is None:
        return None
    from sim_harness.route import Route
    c = pack.centre()
    return Route((c[0], c[1]), sc.goal, sc.discs, sc.polygons, sc.geometry)


def add_noise(m, rng, height_sd, position_sd, rod_m, joint_z_m):
    """Measurement noise of the simulator's sensor model (seeded rng), in place.

    Height noise is one noisy rod measurement. A robot measures one rod direction (elevation
    from its angle sensor, azimuth from it and the compass) and derives all three of node_dx,
    node_dy, node_z from it, so they share its error. The rod runs from the agent's lower joint
    (its centre, joint_z_m above the floor) to the node, length L = rod_m:

        h = sqrt(node_dx^2 + node_dy^2)        horizontal reach [m]
        e = atan2(node_z - joint_z_m, h)       elevation of the rod [rad]
        a = atan2(node_dy, node_dx)            azimuth of the rod (world frame) [rad]
        sigma = height_sd / (L cos e)          angle error std [rad], the same for both
        e' = e + sigma n1,  a' = a + sigma n2, n1, n2 ~ N(0, 1), drawn in that order
        node_dx' = L cos e' cos a'
        node_dy' = L cos e' sin a'
        node_z'  = joint_z_m + L sin e'

    To first order the node moves by L cos e de = height_sd n1 up, by -L sin e de = -tan(e)
    height_sd n1 along the rod's floor direction (radially; the same draw, so it is exactly
    anti-correlated with the height error) and by L cos e da = height_sd n2 across it
    (tangentially): height std height_sd (so the parameter keeps its meaning and unit), radial
    std height_sd tan e, tangential std height_sd. The measured node stays exactly at L from the
    joint. A rod (almost) upright, L cos e < 1e-9 m, is measured with sigma = height_sd / 1e-9.

    Position noise (position_sd, the mocap's) then adds independent N(0, position_sd) to
    node_dx, node_dy, centre_dx and centre_dy, in that order.

    Exactly two gaussians per measurement for the height noise (when height_sd > 0) and four for
    the position noise (when position_sd > 0), whatever the measurement holds, so the rng is
    drawn identically for every controller (the oracle's draws go to a Measurement nothing
    reads)."""
    if height_sd > 0.0:
        n1 = rng.gauss(0.0, 1.0)
        n2 = rng.gauss(0.0, 1.0)
        dx = m.node_dx
        dy = m.node_dy
        h = math.sqrt(dx * dx + dy * dy)
        e = math.atan2(m.node_z - joint_z_m, h)
        a = math.atan2(dy, dx)
        lc = rod_m * math.cos(e)
        sigma = height_sd / (lc if lc > 1e-9 else 1e-9)
        e += sigma * n1
        a += sigma * n2
        c = rod_m * math.cos(e)
        m.node_dx = c * math.cos(a)
        m.node_dy = c * math.sin(a)
        m.node_z = joint_z_m + rod_m * math.sin(e)
    if position_sd > 0.0:
        m.node_dx += rng.gauss(0.0, position_sd)
        m.node_dy += rng.gauss(0.0, position_sd)
        m.centre_dx += rng.gauss(0.0, position_sd)
        m.centre_dy += rng.gauss(0.0, position_sd)


WORLDS = ("kinematic", "mujoco")  # run(world=...): the kinematic 6-PPSS world, MuJoCo's physics


def controller_names():
    """Every controller the simulator can run: the robots' (shared_algo) and the host-only
    full-information ones (sim_harness.oracle)."""
    from sim_harness.oracle import HOST_CONTROLLERS
    return sorted(set(CONTROLLERS) | set(HOST_CONTROLLERS))


def not_finite(ctrl, agent, t, vx, vy):
    """The note of a controller command that is not a finite velocity."""
    return "%s, agent %d, t %.2f s: returned (%s, %s)" % (
        getattr(ctrl, "name", type(ctrl).__name__), agent, t, vx, vy)


def run(sc, controller=None, record=True, horizon_s=None, seed=None, start=None, on_tick=None,
        stop=None, world="kinematic"):
    """Simulate scenario `sc`. `controller` overrides sc.controller; `seed` overrides sc.seed for
    the start draw, headings, noise and loss (each from its own seeded generator);
    `on_tick(t, pack)` is called after each tick (disturbances, visualisers); `stop(metrics)`,
    when given, after each tick's metrics: True ends the run there (a run that can no longer
    succeed, say).

    A host-only controller (sim_harness.oracle.HOST_CONTROLLERS, e.g. `oracle`) gets the full
    pack once per tick (step_full) instead of six measurements; its commands go through the
    same packet loss and wheel limits, and the noise generator is drawn from identically, so
    every controller sees the same loss pattern on the same seed.

    A command that is not a finite velocity (nan, inf) ends the run at that tick, before the
    pack moves: metrics.failures() is ["controller_not_finite"] (plus whatever the run had
    already done wrong), and its summary's failure_notes names the controller, agent and time.

    world: "kinematic" (sim_harness.worlds.kinematics, the default) or "mujoco" (the same start,
    controllers, sensing, noise and loss; the pack moved by MuJoCo's physics at 1 ms,
    sim_harness.worlds.mujoco_model.MujocoWorld; needs the `physics` extra)."""
    seed = sc.seed if seed is None else seed
    start = start if start is not None else start_configuration(sc, random.Random(seed))
    pack = start.pack
    if world == "mujoco":
        from sim_harness.worlds.mujoco_model import MujocoWorld
        pack = MujocoWorld(sc.geometry, sc.body_params(), pack, 1.0 / sc.rate_hz,
                           headings=start.headings)
    elif world != "kinematic":
        raise ValueError("world: %r (known: %s)" % (world, ", ".join(WORLDS)))
    headings = start.headings
    rng = random.Random(seed * 7919 + 1)  # noise and loss
    g = sc.geometry
    params = sc.controller_params()
    name = controller or sc.controller
    oracle = None
    if name not in CONTROLLERS:
        from sim_harness.oracle import HOST_CONTROLLERS, LEVELS_ONLY, make_host_controller
        if name in HOST_CONTROLLERS:
            if sc.goal is not None:
                raise ValueError("%r %s: for scenarios without a goal, such as the balance studies "
                                 "of pack compare and pack montecarlo" % (name, LEVELS_ONLY))
            oracle = make_host_controller(name, sc)
    # a desired pose trajectory ([[trajectory]]): every robot gets the same one, and the load
    # centre's desired position at t is the goal the sensing reports (goal minus load centre)
    traj = sc.trajectory_plan() if getattr(sc, "trajectory", None) else None
    if oracle is None:
        controllers = [make_controller(name, i, params) for i in range(N_AGENTS)]
        if traj is not None:
            if not getattr(controllers[0], "FOLLOWS_TRAJECTORY", False):
                raise ValueError("%r does not follow a [[trajectory]] (FOLLOWS_TRAJECTORY is False)" % name)
            for k in controllers:
                k.set_trajectory(traj)
    else:
        oracle.set_trajectory(traj)
        controllers = [oracle] * N_AGENTS
        full = None
    meas = [Measurement() for _ in range(N_AGENTS)]
    wheels = omni.Omni()
    wheel_out = [0.0, 0.0, 0.0]
    dt = 1.0 / sc.rate_hz
    n_steps = int(round((horizon_s if horizon_s is not None else sc.duration_s) * sc.rate_hz))
    if traj is not None:
        goal = (traj.rows[-1][1], traj.rows[-1][2])  # where the trajectory ends, for the metrics
        desired = traj.pose_at(0.0)
    elif sc.goal is None:
        c = pack.centre()
        goal = (c[0], c[1])
    else:
        goal = sc.goal
    state = world_state(sc, pack, headings)
    state.goal_x, state.goal_y = goal
    route = plan_route(sc, pack)
    radius = g["agent_radius_m"]
    rod_m = g["rod_m"]
    joint_z = g["joint_z_m"]
    metrics = Metrics(sc, g, goal)
    # the world's own rod forces at the statics' rate (sim_harness.metrics.STATICS_HZ)
    trace = Trace(rod_every=max(1, int(round(sc.rate_hz / STATICS_HZ)))) if record else None
    vel = [0.0] * (2 * N_AGENTS)
    stale = [0] * N_AGENTS
    timeout_ticks = max(1, int(round(0.25 * sc.rate_hz)))  # firmware stops after 250 ms of silence
    tilt = pack.tilt_deg()
    metrics.observe(0.0, tilt, pack, 1.0)
    if trace is not None:
        trace.add(0.0, tilt, pack)
    noisy = sc.noise_height_m > 0.0 or sc.noise_position_m > 0.0
    cos_h = [math.cos(h) for h in headings]
    sin_h = [math.sin(h) for h in headings]
    new_ax = [0.0] * N_AGENTS
    new_ay = [0.0] * N_AGENTS
    for step in range(1, n_steps + 1):
        t = step * dt
        sync_state(state, pack, t)
        if traj is not None:
            traj.pose_at(t, desired)
            state.goal_x = desired.x
            state.goal_y = desired.y
        if route is not None:
            route.aim(state)
        if oracle is not None:
            full = oracle.step_full(pack, t)
        for i in range(N_AGENTS):
            if sc.loss > 0.0 and rng.random() < sc.loss:
                stale[i] += 1
                if stale[i] >= timeout_ticks:
                    vel[2 * i] = vel[2 * i + 1] = 0.0
            else:
                stale[i] = 0
                if oracle is None:
                    m = sense(state, i, sc.sensor_range_m, radius, meas[i])
                    if noisy:
                        add_noise(m, rng, sc.noise_height_m, sc.noise_position_m, rod_m, joint_z)
                    vx, vy = controllers[i].step(m)
                else:
                    if noisy:  # same draws as the others: the same loss pattern per seed
                        add_noise(meas[i], rng, sc.noise_height_m, sc.noise_position_m,
                                  rod_m, joint_z)
                    vx = full[2 * i]
                    vy = full[2 * i + 1]
                if vx - vx or vy - vy:  # nan or inf (x - x is 0.0 for every finite x)
                    metrics.end_early("controller_not_finite", not_finite(controllers[i], i, t, vx, vy))
                    break
                # the robot's wheels: world velocity -> body frame -> wheel speeds, clamped
                # omni.world_to_body with the heading's cos and sin computed once (headings
                # do not change in the simulator): the same floats, fewer calls per tick
                c = cos_h[i]
                sn = sin_h[i]
                bx = c * vx + sn * vy
                by = c * vy - sn * vx
                wheels.inverse(bx, by, 0.0, wheel_out)
                s = wheels.limit(wheel_out)
                vel[2 * i] = vx * s
                vel[2 * i + 1] = vy * s
            new_ax[i] = pack.ax[i] + vel[2 * i] * dt
            new_ay[i] = pack.ay[i] + vel[2 * i + 1] * dt
        if metrics.fault is not None:
            break  # the pack stays where the last valid commands left it
        frac = pack.move_agents(new_ax, new_ay)
        tilt = pack.tilt_deg()
        metrics.observe(t, tilt, pack, frac)
        if trace is not None:
            trace.add(t, tilt, pack)
        if on_tick is not None:
            on_tick(t, pack)
        if stop is not None and stop(metrics):
            break
    metrics.finish(pack, controllers)
    return Run(sc, start, metrics, trace, controllers, route)
