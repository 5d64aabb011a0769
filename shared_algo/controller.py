# The per-agent controller of Section IV (Eq. 6): toggled balancing, obstacle repulsion,
# goal attraction, the compression rule of Fig. 10, a speed limit and a stop band.
# One instance per agent; it sees only that agent's Measurement (shared_algo.sensing).

import gc
import math

from shared_algo.params import controller_params, declare_limits, node_of, side_of


class ToggleController:
    """The paper's controller. step(m) -> (vx, vy) world-frame velocity [m/s].

    delta  the toggle of Sec. IV.B: +1 moves towards the node's floor projection, -1 away;
           it starts at +1 to lift (-1 to lower) and flips whenever the last balancing step
           moved the node the wrong way.
    """

    name = "toggle"
    DEFAULTS = {}  # own parameters beyond params.CONTROLLER_DEFAULTS (none: Eq. 6's are there)
    POSITIVE = ()  # own parameters that must be > 0 (Eq. 6's: params.POSITIVE)
    AT_MOST = {}   # own parameters with an upper bound: {name: largest value}

    # step() follows set_trajectory's trajectory: a subclass whose own step does not call
    # self.track(self, m) first sets this False (sim_harness refuses it a [[trajectory]])
    FOLLOWS_TRAJECTORY = True

    def __init__(self, agent, params):
        self.agent = agent
        self.side = side_of(agent)  # which side of the Fig. 10 line this agent belongs on
        self.traj = None  # a desired pose trajectory (set_trajectory), or None: hold node_z, level
        self.still = True  # no turn wanted (always, without a trajectory)
        self.tvx = self.tvy = 0.0  # the trajectory's share of the command [m/s] (trajectory.track)
        self.set_params(params)
        self.reset()

    def set_trajectory(self, traj):
        """Follow `traj` (a shared_algo.trajectory.Trajectory, the same for every agent), or
        None to hold node_z level as before. With one, each step first derives this agent's
        targets at the measurement's time from it and its own Measurement alone
        (shared_algo.trajectory.track)."""
        self.traj = traj
        self.still = True
        self.tvx = self.tvy = 0.0
        if traj is not None:
            from shared_algo import trajectory  # only robots that follow a trajectory load it
            self.track = trajectory.track
            self.pose = trajectory.Pose()
            self.node = node_of(self.agent)

    def set_params(self, p):
        self.k1 = p["k1"]
        self.k2 = p["k2"]
        self.k3 = p["k3"]
        self.v_max = p["v_max"]
        self.node_z = p["node_z"]
        self.z_tol = p["z_tol"]
        self.goal_tol = p["goal_tol"]
        self.goal_slow = p["goal_slow"]
        self.deadband = p["toggle_deadband"]
        self.radius = p["agent_radius"]
        self.min_clear = p["min_clearance"]
        self.margin = p["compression_margin"]

    def reset(self):
        self.lifts = 1      # belief: moving towards the projection lifts the node (+1) or not (-1)
        self.delta = 0      # last applied toggle value (lifts * wanted), 0 while in the stop band
        self.prev_z = 0.0
        self.prev_want = 0  # height change the last step was meant to make: +1 up, -1 down, 0 none
        self.flips = 0
        self.at_rest = False
        self.gvx = self.gvy = 0.0  # goal term of the last command [m/s]

    def step(self, m):
        if self.traj is not None:
            self.track(self, m)
        z = m.node_z
        err = self.node_z - z
        want = 0
        if err > self.z_tol:
            want = 1
        elif err < -self.z_tol:
            want = -1
        # toggle rule (Sec. IV.B): the last step moved the node against its intent -> flip
        if self.prev_want != 0:
            dz = z - self.prev_z
            if dz * self.prev_want < -self.deadband:
                self.lifts = -self.lifts
                self.flips += 1
        self.prev_z = z
        self.prev_want = want
        delta = self.lifts * want
        self.delta = delta
        # balancing term k1 * delta * v_b_hat; v_b points to the node's floor projection
        bvx = bvy = 0.0
        if delta != 0:
            bx = m.node_dx
            by = m.node_dy
            bd = math.sqrt(bx * bx + by * by)
            if bd > 1e-9:
                s = self.k1 * delta / bd
                bvx = s * bx
                bvy = s * by
        return self._field(m, want, bvx, bvy)

    def _field(self, m, want, bvx, bvy):
        """The rest of Eq. 6 around a balancing velocity (bvx, bvy) [m/s]: the goal term, the
        stop band (want == 0: in the band), obstacle repulsion, the compression rule of Fig. 10
        and the speed limit. Shared by every controller built on this one. Leaves the goal
        term's share of the result (with a trajectory's, trajectory.track) in self.gvx, self.gvy [m/s]."""
        # goal term k3 * v_goal_hat, slowed near the goal
        gx = m.goal_dx
        gy = m.goal_dy
        gd = math.sqrt(gx * gx + gy * gy)
        goal_reached = gd <= self.goal_tol
        if want == 0 and goal_reached and self.still:  # stop band: level enough and there
            self.at_rest = True
            self.gvx = self.gvy = 0.0
            return 0.0, 0.0
        self.at_rest = False
        vx = vy = 0.0
        if not goal_reached:
            s = self.k3 / gd
            if gd < self.goal_slow:
                s *= gd / self.goal_slow
            vx = s * gx
            vy = s * gy
        if self.traj is not None:  # the trajectory's rigid motion (trajectory.track), shared like the goal's
            vx += self.tvx
            vy += self.tvy
        self.gvx = vx
        self.gvy = vy
        vx += bvx
        vy += bvy

        ox, oy = self._obstacle_term(m, gx, gy, gd)
        vx, vy = self._compression_rule(m, vx + ox, vy + oy)

        # speed limit
        v = math.sqrt(vx * vx + vy * vy)
        if v > self.v_max:
            s = self.v_max / v
            vx *= s
            vy *= s
            self.gvx *= s
            self.gvy *= s
        return vx, vy

    def _obstacle_term(self, m, gx, gy, gd):
        """k2 * v_obs of Eq. 6 [m/s]: each return pushes away, inversely to clearance squared.
        (gx, gy) is the goal minus the load centre, gd its length [m] (unused here)."""
        vx = vy = 0.0
        for k in range(m.n_obs):
            ox = m.obs_dx[k]
            oy = m.obs_dy[k]
            s, c = self._push(ox, oy)
            vx -= s * ox
            vy -= s * oy
        return vx, vy

    def _push(self, ox, oy):
        """One obstacle return (ox, oy) [m] of Eq. 6: the factor s of its push -s (ox, oy)
        [m/s], k2 / clearance^2 in size, and the clearance c [m] (at least min_clearance)."""
        d = math.sqrt(ox * ox + oy * oy)
        if d <= 0.0:
            return 0.0, 0.0
        c = d - self.radius
        if c < self.min_clear:
            c = self.min_clear
        return self.k2 / (c * c * d), c

    def _fig10_line(self, m):
        """The Fig. 10 line through the node's and the load centre's floor projections:
        (nx, ny) its unit normal towards own side and dist own distance to it [m], + on own
        side; (0.0, 0.0, None) when the two projections coincide."""
        ux = m.node_dx - m.centre_dx  # centre -> node
        uy = m.node_dy - m.centre_dy
        ud = math.sqrt(ux * ux + uy * uy)
        if ud < 1e-9:
            return 0.0, 0.0, None
        nx = -self.side * (uy / ud)
        ny = self.side * (ux / ud)
        return nx, ny, -(m.centre_dx * nx + m.centre_dy * ny)

    def _compression_rule(self, m, vx, vy):
        # Fig. 10: stay on own side of the line through the node's and the load centre's
        # floor projections.
        nx, ny, dist = self._fig10_line(m)
        if dist is None:
            return vx, vy
        if dist < self.margin:
            # inside the margin the velocity across the line must point back out, the more so
            # the deeper in: a barrier, since the line itself moves with the load
            need = self.k1 * (1.0 - dist / self.margin)
            vn = vx * nx + vy * ny
            if vn < need:
                vx += (need - vn) * nx
                vy += (need - vn) * ny
        return vx, vy


# The registry of the robots' controllers, selectable by name everywhere (sim, Monte Carlo,
# host-in-the-loop, relay, firmware). A value is a class, or "module:Class", imported on first
# use, so a robot compiles only the controller it runs (and a controller module may import this
# one). Every class takes (agent, params) and has step(m) -> (vx, vy), reset(), set_params(p),
# and the attributes name, delta (int, in telemetry), flips, DEFAULTS, POSITIVE and AT_MOST
# (docs/CONTROLLERS.md).
CONTROLLERS = {
    "toggle": ToggleController,                          # the paper, Eq. 6
    "trim": "shared_algo.adaptive:TrimController",       # RLS estimate of own height response
}
# The wire id of a controller (set_controller, firmware/app.py) is its index here. Append new
# names; never reorder or remove one: robots in the field use these numbers.
CONTROLLER_IDS = ("toggle", "trim")


def controller_class(name):
    """The class registered under `name` (importing its module on first use; CONTROLLERS keeps
    the "module:Class" text, which the deploy reads to know what goes on a board)."""
    if name not in CONTROLLERS:
        raise ValueError("unknown controller %r (known: %s)" % (name, ", ".join(sorted(CONTROLLERS))))
    c = CONTROLLERS[name]
    if isinstance(c, str):
        if c in _LOADED:
            return _LOADED[c]
        text = c
        mod, cls = text.split(":")
        gc.collect()  # a robot compiling the module from source needs its heap in one piece
        c = getattr(__import__(mod, None, None, (cls,)), cls)
        _LOADED[text] = c
    # its own parameter limits (POSITIVE, AT_MOST) join params.check_param's, which params_for,
    # the scenario's and pack files' checks and the robot's set_gains all use
    declare_limits(getattr(c, "POSITIVE", ()), getattr(c, "AT_MOST", None))
    return c


_LOADED = {}  # "module:Class" -> the class, once imported


def parameter_defaults():
    """The parameters every registered controller reads beyond params.CONTROLLER_DEFAULTS,
    with their defaults (each class's DEFAULTS, if it has one). Imports every controller: for
    the host, which checks scenario and pack files against them; a robot needs only its own."""
    out = {}
    for name in sorted(CONTROLLERS):
        out.update(getattr(controller_class(name), "DEFAULTS", {}))
    return out


def params_for(name, preset, overrides):
    """The parameters of a robot running controller `name`: the preset's, the controller's own
    defaults (its DEFAULTS), then `overrides` (a robot's config `params`). A name the controller
    does not take raises ValueError naming it."""
    return controller_params(preset, getattr(controller_class(name), "DEFAULTS", None), **overrides)


def make_controller(name, agent, params):
    """A new controller instance by registry name."""
    return controller_class(name)(agent, params)
