# `trim`: a communication-free balancer that learns online how its own node's height responds
# to its own motion and moves down the height error along that estimate. It sees only its own
# Measurement, like the toggle, and keeps the toggle's obstacle, goal, compression and speed
# terms (ToggleController._field).
#
# Only radial motion matters: with the other agents still, an agent moving around its node's
# floor projection at a fixed distance keeps its rod's length, so nothing moves; to first order
# an agent changes its node's height only by its motion along v_b. One number is learned:
#   g = dz / ds,  ds = own displacement towards the node's projection [m], dz = node rise [m].
# The partner usually moves with us, so g is the pair's ("team") gain, the one the approach
# law needs. With 2 mm of height noise one 50 Hz step (under 2 mm of motion) says little, so:
# - ds comes from the last command and the time between measurements (a lost packet: the robot
#   held that velocity, up to hold_s); the goal term is left out, being the same for every agent
#   (goal minus load centre) and so moving the pack rigidly;
# - scalar RLS with forgetting trim_forget on dz = g ds, a fixed prior g0 (Sec. IV.B: towards
#   the projection lifts) of weight trim_prior_w; differences of noisy heights telescope, so
#   the estimate's error falls like 1/N over a window, not 1/sqrt(N);
# - the direction belief leaves the prior only when g < -trim_flip with trim_evidence of
#   excitation, and returns as soon as g > -trim_back: partners who disagree see small gains of
#   opposite sign, and the one that left the prior goes back (no flip on one noisy step);
# - a height change own motion cannot explain (trim_jump: a push) restarts the estimate;
# - approach: inward speed u = (err / trim_tau) / |g|, at most trim_speed; stop band with
#   hysteresis (rest inside z_tol / 2, move again outside z_tol);
# - priority of the balancing term: it goes into the field weighted trim_weight, and the result
#   is then slowed (all but its goal term) until own motion along v_b is no faster than u. With
#   nothing else in the field this is exactly u along v_b. To first order only motion along v_b
#   moves the node, so a repulsion from nearby agents that is mostly across v_b used to take the
#   speed limit's share from the balancing term for nothing: on `wide` placements (neighbouring
#   nodes' agents 4-10 cm apart) the worst agent averaged under 0.082 m/s to the 2-degree line
#   in 1 trial in 20, and the median time to below 2 degrees was 0.52 s (0.42 s with weight 3;
#   tuning seed 1001, 2 mm noise, 10% loss). The repulsion still grows as 1 / clearance^2 and
#   wins near contact; the clearance at which it balances a full-speed balancing term falls from
#   6.3 to 3.7 cm.
# - the nudge (trim_nudge): an agent whose node comes level at the goal after an error over
#   3 z_tol moves towards the load centre (its Measurement's centre_dx/dy, not only the rod
#   angle) at trim_speed for trim_nudge seconds. The oracle gains by sliding the load towards
#   the corner still high, which comes down as its agents stay put; which way that is, a
#   corner's own height does not tell. But the corners that are level first push their corner
#   towards the centre, and of two of them the sideways parts cancel against the edge between
#   them: what is left slides the load towards the third, whichever it is. Tuning seed 1001
#   (400 trials, 2 mm noise, 10 % loss, `nominal`): median crossing of 2 degrees 0.468 -> 0.448 s;
#   held out, seeds 1-3, 1,000 trials: 1.39 -> 1.34 times the oracle's (docs/RESULTS.md).
#   Only at the goal (the field's stop band): while carrying, it cost courses (seeds 1-3: 171 of
#   180 against 173). Each parameter is an attribute of its own name (self.trim_speed ...):
#   fewer names, and trim still compiles from source within the 64 KB test heap.
# What is left to the oracle: trim's worst agent goes straight at full speed (its travel to the
# 2-degree line is v_max times the time, to 0.5%, in 99% of trials); the level pose it arrives
# at needs a larger worst move than the oracle's min-max pose (median 1.48x).
# Tried and left out (no gain on the tuning seed): a height filter (it lags a node that falls
# because the partner is held back by an obstacle, and the pack then failed the obstacle course),
# a dither (one step's dither displacement is far below the noise), a drift term for the others,
# a downhill slide (each pair moving the load along its own error times its node's radial line:
# slower, and failing trials from 3 /s on), and trim_tau 0.02-0.1, trim_forget 0.9,
# trim_prior 0.8, trim_rest 0.45 (each within the trial-to-trial noise).

import math

from shared_algo.controller import ToggleController

# Parameters of this controller (read from the params dict when present, else these).
DEFAULTS = {
    "trim_speed": 0.10,     # balancing speed [m/s]
    "trim_weight": 3.0,     # weight of the balancing term in the field (then capped at u)
    "trim_tau": 0.05,       # time constant of the approach to the desired height [s]
    "trim_forget": 0.95,    # RLS forgetting factor per measurement
    "trim_prior": 0.5,      # prior team gain g0 [m/m]
    "trim_prior_w": 1e-5,   # weight of the prior [m^2] (~2.5 steps of 2 mm)
    "trim_gmin": 0.2,       # |g| floor of the approach law [m/m]
    "trim_flip": 0.3,       # believe "towards lowers" once g < -trim_flip [m/m] ...
    "trim_back": 0.15,      # ... and return to "towards lifts" once g > -trim_back [m/m]
    "trim_evidence": 2e-5,  # ... leaving the prior only with this much sum of ds^2 [m^2]
    "trim_jump": 0.02,      # a height change this far from the prediction is not own doing [m]
    "trim_rest": 0.5,       # rest once |err| < trim_rest * z_tol ...
    "trim_wake": 1.0,       # ... and move again once |err| > trim_wake * z_tol
    "trim_nudge": 0.2,      # level at the goal after an error over 3 z_tol: this long [s] at
                            # trim_speed towards the load centre (0: never; see step)
    "hold_s": 0.25,         # a robot holds its last velocity this long without a packet [s]
    "trim_sideways": 1.0,   # share of an obstacle's push against the goal turned sideways
    "trim_contact": 0.02,   # ... except within this clearance [m], where Eq. 6's push holds
    "trim_turn_clear": 0.03,  # a push turned round own node towards its obstacle only beyond
                              # this clearance [m] (fading to none at min_clearance)
    "trim_null_band": 0.3,  # within this of its Fig. 10 line [m] (fully within the margin) an
                            # obstacle's push away from own node turns round the node instead
    "trim_spread_band": 0.15,  # a null-motion pull round own node, while carrying always,
                               # at the goal only closer than this to its Fig. 10 line [m] ...
    "trim_spread_deg": 90.0,   # ... towards this spread off the node's radial line [deg] ...
    "trim_spread_gain": 0.5,   # ... this fast per radian of spread error [m/s/rad] ...
    "trim_spread_speed": 0.05,  # ... at most this fast [m/s]
}


class TrimController(ToggleController):
    """step(m) -> (vx, vy) world-frame velocity [m/s].
    g      estimated team gain: node rise per metre of own motion towards the node projection
    lifts  direction belief (+1: towards the projection lifts); flips counts its changes
    delta  +1 / -1 moving towards / away from the projection, 0 at rest
    """

    name = "trim"
    DEFAULTS = DEFAULTS
    # set_params sets one attribute per DEFAULTS key, by name; for the type checker:
    trim_speed: float
    trim_weight: float
    trim_tau: float
    trim_forget: float
    trim_prior: float
    trim_prior_w: float
    trim_gmin: float
    trim_flip: float
    trim_back: float
    trim_evidence: float
    trim_jump: float
    trim_rest: float
    trim_wake: float
    trim_nudge: float
    hold_s: float
    trim_sideways: float
    trim_contact: float
    trim_turn_clear: float
    trim_null_band: float
    trim_spread_band: float
    trim_spread_deg: float
    trim_spread_gain: float
    trim_spread_speed: float
    POSITIVE = ("trim_tau", "trim_gmin", "trim_forget")  # a zero divides by zero or never learns
    AT_MOST = {"trim_forget": 1.0}  # beyond 1 its sums grow without end

    def set_params(self, p):
        ToggleController.set_params(self, p)
        for k in DEFAULTS:  # self.trim_speed ... : each parameter under its own name
            setattr(self, k, p.get(k, DEFAULTS[k]))
        self.spread_rad = math.radians(self.trim_spread_deg)
        self.rest_tol = self.trim_rest * self.z_tol
        self.wake_tol = self.trim_wake * self.z_tol

    def reset(self):
        ToggleController.reset(self)
        self.g = self.trim_prior
        self.sxx = 0.0  # forgetting sums of ds^2 and ds * dz
        self.sxy = 0.0
        self.t_prev = 0.0
        self.started = False
        self.resting = False
        self.vx = self.vy = 0.0  # last command less its goal term [m/s]
        self.ux = self.uy = 0.0  # unit vector to the node projection at the last command
        self.jumps = 0
        self.armed = False  # an error over 3 z_tol was seen: the next arrival at rest nudges
        self.nudge_t = -1.0  # nudging towards the load centre until this time [s]

    def _learn(self, z, t):
        gap = t - self.t_prev
        if gap > self.hold_s:
            gap = self.hold_s
        elif gap < 0.0:
            gap = 0.0
        ds = (self.vx * self.ux + self.vy * self.uy) * gap
        dz = z - self.prev_z
        if abs(dz - self.g * ds) > self.trim_jump:  # pushed, or the load moved on its own
            self.sxx = self.sxy = 0.0
            self.jumps += 1
            return
        lam = self.trim_forget
        self.sxx = lam * self.sxx + ds * ds
        self.sxy = lam * self.sxy + ds * dz
        self.g = (self.sxy + self.trim_prior_w * self.trim_prior) / (self.sxx + self.trim_prior_w)

    def step(self, m):
        if self.traj is not None:  # a trajectory: own targets at m.t (shared_algo.trajectory.track)
            self.track(self, m)
        z = m.node_z
        if self.started:
            self._learn(z, m.t)
        self.started = True
        self.prev_z = z
        self.t_prev = m.t
        g = self.g
        if self.lifts > 0:
            if g < -self.trim_flip and self.sxx > self.trim_evidence:
                self.lifts = -1
                self.flips += 1
        elif g > -self.trim_back:
            self.lifts = 1
            self.flips += 1
        err = self.node_z - z
        aerr = abs(err)
        if aerr > 3.0 * self.z_tol:
            self.armed = True
        if self.resting:
            if aerr > self.wake_tol:
                self.resting = False
        elif aerr < self.rest_tol:
            self.resting = True
            if self.armed:
                self.armed = False
                self.nudge_t = m.t + self.trim_nudge
        bx = m.node_dx
        by = m.node_dy
        bd = math.sqrt(bx * bx + by * by)
        if bd > 1e-9:
            bx /= bd
            by /= bd
        else:
            bx = by = 0.0
        want = 0
        bvx = bvy = 0.0
        u = 0.0
        self.delta = 0
        if not self.resting:
            want = 1 if err > 0.0 else -1
            ga = g * self.lifts
            if ga < self.trim_gmin:
                ga = self.trim_gmin
            u = err / (ga * self.trim_tau)  # own inward speed for a rise of err / tau [m/s]
            sp = self.trim_speed
            if u > sp:
                u = sp
            elif u < -sp:
                u = -sp
            u *= self.lifts
            self.delta = 1 if u > 0.0 else -1
            w = self.trim_weight * u
            bvx = w * bx
            bvy = w * by
        sx, sy = self._spread(m)
        vx, vy = self._field(m, want, bvx + sx, bvy + sy)
        if u != 0.0:
            # own motion along v_b at most u: slow all but the goal term
            r = ((vx - self.gvx) * bx + (vy - self.gvy) * by) / u
            if r > 1.0:
                vx = self.gvx + (vx - self.gvx) / r
                vy = self.gvy + (vy - self.gvy) / r
        if self.at_rest and m.t < self.nudge_t:  # level at the goal, just arrived: nudge
            cx = m.centre_dx - m.node_dx  # own node -> load centre
            cy = m.centre_dy - m.node_dy
            d = math.sqrt(cx * cx + cy * cy)
            if d > 1e-9:
                d = min(self.trim_speed, self.v_max) / d
                vx, vy = self._compression_rule(m, d * cx, d * cy)
        self.vx = vx - self.gvx
        self.vy = vy - self.gvy
        self.ux = bx
        self.uy = by
        return vx, vy

    def _spread(self, m):
        """A null motion [m/s] round own node's floor projection (tangentially, so the node's
        height does not change to first order) towards the spread trim_spread_deg off the
        node's radial line on own side: within trim_spread_band of own Fig. 10 line always,
        farther only while the pack carries the load to a goal (ramped down within goal_slow of
        it with the goal term, none at the goal). Nothing else brings back an agent an
        obstacle has pushed round its node: pulled only once within 0.15 m of its line (spread
        under about 45 degrees), agents in clutter were already wedged between a disc and the
        line, then slid out along it and dragged their node down (courses, seeds 1-3: 11 of
        the 13 clutter failures); pulled all the way, clutter passes 38 of 45, not 32.
        Balancing in place it is left near-line only: there it only took speed from the
        balancing term (wide placements: median 0.42 -> 0.44 s)."""
        ux = m.node_dx - m.centre_dx  # centre -> node
        uy = m.node_dy - m.centre_dy
        rx = -m.node_dx  # node projection -> agent
        ry = -m.node_dy
        rd = math.sqrt(rx * rx + ry * ry)
        if rd < 1e-9 or ux * ux + uy * uy < 1e-12:
            return 0.0, 0.0
        phi = math.atan2(ux * ry - uy * rx, ux * rx + uy * ry)  # own angle off the radial line
        w = 1.0
        if rd * self.side * math.sin(phi) >= self.trim_spread_band:  # far from own line: only while
            gd = math.sqrt(m.goal_dx * m.goal_dx + m.goal_dy * m.goal_dy)  # carrying, and
            if gd <= self.goal_tol:  # ramped down near the goal with the goal term
                return 0.0, 0.0
            if gd < self.goal_slow:
                w = gd / self.goal_slow
        e = self.side * self.spread_rad - phi
        if e > math.pi:
            e -= 2.0 * math.pi
        elif e < -math.pi:
            e += 2.0 * math.pi
        v = self.trim_spread_gain * e
        if v > self.trim_spread_speed:
            v = self.trim_spread_speed
        elif v < -self.trim_spread_speed:
            v = -self.trim_spread_speed
        v *= w
        return -v * ry / rd, v * rx / rd

    # Near own Fig. 10 line (within trim_null_band, all of it within the compression margin,
    # fading out linearly beyond) the share of a push pointing away from own node's floor
    # projection is turned, keeping its size, round the node (tangentially) away from the line.
    # Moving out radially there lowers the node and pulls it, and with it the line through it,
    # towards the agent: the agent chased its own barrier until it crossed it or was pinned
    # against an obstacle; round the node the height stays and the distance to the line grows.
    # A push is not turned round the node towards its own obstacle once within trim_turn_clear
    # of it (fading to not at all at min_clearance): that drove agents into walls at full speed
    # (courses, seeds 1-3: 24 of 180 runs with a collision, agents up to 14 cm inside; none now).
    def _obstacle_term(self, m, gx, gy, gd):
        """Eq. 6's repulsion, each push turned by _turned_push and, near own Fig. 10 line,
        round own node (see above) [m/s]."""
        nx, ny, dist = self._fig10_line(m)
        bd = math.sqrt(m.node_dx * m.node_dx + m.node_dy * m.node_dy)
        band = self.trim_null_band
        w = 0.0
        if dist is not None and bd > 1e-9 and dist < band:
            w = 1.0 if dist <= self.margin or band <= self.margin else (band - dist) / (band - self.margin)
            rx = -m.node_dx / bd  # own node projection -> agent
            ry = -m.node_dy / bd
            tx = -ry  # round the node, away from the line
            ty = rx
            if tx * nx + ty * ny < 0.0:
                tx = -tx
                ty = -ty
        vx = vy = 0.0
        for k in range(m.n_obs):
            ox = m.obs_dx[k]
            oy = m.obs_dy[k]
            px, py, c = self._turned_push(ox, oy, gx, gy, gd, nx, ny)
            if w > 0.0:
                pr = px * rx + py * ry
                if pr > 0.0:
                    wk = w
                    if tx * ox + ty * oy > 0.0 and c < self.trim_turn_clear:  # towards it, near
                        lo = self.min_clear
                        wk *= 0.0 if c <= lo else (c - lo) / (self.trim_turn_clear - lo)
                    px += wk * pr * (tx - rx)
                    py += wk * pr * (ty - ry)
            vx += px
            vy += py
        return vx, vy

    # The share of a push pointing back against the goal direction (a trim_sideways fraction
    # of it) is turned sideways, keeping its size: an obstacle in the way makes the agent step
    # round it instead of holding it back while the other five go on and drag its corner down.
    # Within trim_contact of the obstacle, and with no goal, the push is Eq. 6's. Head on
    # (sideways share under 0.3 of the backward one) the agent steps to its own side of its
    # Fig. 10 line, (nx, ny) its normal.
    def _turned_push(self, ox, oy, gx, gy, gd, nx, ny):
        """Eq. 6's push of one return (ox, oy) [m], turned (see above): (px, py) [m/s] and
        the clearance c [m]."""
        s, c = self._push(ox, oy)
        px = -s * ox
        py = -s * oy
        if gd <= self.goal_tol or self.trim_sideways <= 0.0 or c <= self.trim_contact:
            return px, py, c
        ux = gx / gd  # goal direction, and lx, ly: to its left
        uy = gy / gd
        lx = -uy
        ly = ux
        pg = px * ux + py * uy  # along the goal direction (< 0: holds the agent back)
        if pg < 0.0:
            f = self.trim_sideways
            pl = px * lx + py * ly
            if abs(pl) < 0.3 * -pg:  # head on: own side of own line
                sg = 1.0 if nx * lx + ny * ly > 0.0 else -1.0
            else:
                sg = 1.0 if pl > 0.0 else -1.0
            pl = sg * math.sqrt(pl * pl + f * pg * pg)
            pg *= 1.0 - f
            px = pg * ux + pl * lx
            py = pg * uy + pl * ly
        return px, py, c
