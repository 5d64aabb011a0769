"""Start configurations: a load pose (centre, yaw, tilt) with the agents placed exactly on their
rod circles, so every start satisfies the 9 constraints. Random starts draw from a seeded
`random.Random` only."""

import math
import random

from shared_algo.params import N_AGENTS
from shared_algo.sensing import inside_polygon, nearest_on_polygon
from sim_harness.worlds.kinematics import Pack, all_branches

MIN_REACH_FRACTION = 0.25  # a start keeps every rod's horizontal reach above this * rod length
CLEARANCE_MARGIN = 0.02    # agents start at least this far apart, footprint to footprint [m]
MAX_DRAWS = 200

# Random-start placements of the Monte-Carlo studies: each agent's spread off its node's radial
# line (seen from the load centre) is drawn from base +- jitter [deg].
#   nominal  60 +- 15: the two agents of a node 90-150 deg apart around it, on its outer side
#   wide    110 +- 15: 190-250 deg apart, each near the tangent through its node or inside it;
#            neighbouring nodes' agents start 4-10 cm apart (footprint to footprint), and the
#            toggle's radial rule works against the coupling to the other nodes more often
PLACEMENTS = {"nominal": (60.0, 15.0), "wide": (110.0, 15.0)}


class PlacementError(ValueError):
    pass


def load_nodes(geometry, centre_xy, height, yaw, tilt, tilt_dir):
    """Node positions [(x, y, z)] of a load with its centre at (centre_xy, height) [m], yaw [rad],
    its normal tilted by `tilt` [rad] towards azimuth `tilt_dir` [rad]. Nodes are CCW from above."""
    R = geometry["circumradius_m"]
    # Rodrigues rotation taking z to n = (sin t cos d, sin t sin d, cos t): axis (-sin d, cos d, 0)
    kx, ky = -math.sin(tilt_dir), math.cos(tilt_dir)
    c, s = math.cos(tilt), math.sin(tilt)
    nodes = []
    for j in range(3):
        a = yaw + math.pi / 2 + 2 * math.pi * j / 3
        vx, vy = R * math.cos(a), R * math.sin(a)
        kv = kx * vx + ky * vy            # k . v
        cz = kx * vy - ky * vx            # (k x v)_z; (k x v)_xy = 0 since k, v are horizontal
        x = vx * c + kx * kv * (1 - c)
        y = vy * c + ky * kv * (1 - c)
        z = cz * s
        nodes.append((centre_xy[0] + x, centre_xy[1] + y, height + z))
    return nodes


def highest_start(geometry, tilt):
    """Highest load-centre height [m] at which a load tilted by `tilt` [rad] can be assembled
    with every rod's reach above MIN_REACH_FRACTION of its length."""
    L = geometry["rod_m"]
    rise = L * math.sqrt(1.0 - MIN_REACH_FRACTION ** 2)
    return geometry["joint_z_m"] + rise - geometry["circumradius_m"] * math.sin(tilt)


def place_agents(geometry, nodes, spreads_deg):
    """Agent centres on each node's rod circle: agent 2j at spread[2j] clockwise of the node's
    radial line (seen from the load centre), agent 2j+1 counter-clockwise."""
    cx = sum(n[0] for n in nodes) / 3.0
    cy = sum(n[1] for n in nodes) / 3.0
    L, z0 = geometry["rod_m"], geometry["joint_z_m"]
    ax, ay = [0.0] * N_AGENTS, [0.0] * N_AGENTS
    for j, (x, y, z) in enumerate(nodes):
        rise = z - z0
        if not 0.0 < rise < L:
            raise PlacementError("node %d at %.3f m cannot be reached by %.3f m rods" % (j, z, L))
        reach = math.sqrt(L * L - rise * rise)
        theta = math.atan2(y - cy, x - cx)
        for i, sign in ((2 * j, -1), (2 * j + 1, 1)):
            a = theta + sign * math.radians(spreads_deg[i])
            ax[i] = x + reach * math.cos(a)
            ay[i] = y + reach * math.sin(a)
    return ax, ay


def check_start(geometry, ax, ay, nodes):
    """The problem with a start, or None: footprints overlap, a rod nearly vertical."""
    r = geometry["agent_radius_m"]
    for i in range(N_AGENTS):
        for k in range(i + 1, N_AGENTS):
            d = math.hypot(ax[i] - ax[k], ay[i] - ay[k]) - 2 * r
            if d < CLEARANCE_MARGIN:
                return "agents %d and %d start %.3f m apart (footprint to footprint)" % (i, k, d)
    L = geometry["rod_m"]
    for i in range(N_AGENTS):
        x, y, _ = nodes[i >> 1]
        if math.hypot(x - ax[i], y - ay[i]) < MIN_REACH_FRACTION * L:
            return "agent %d's rod is nearly vertical" % i
    return None


def obstacle_problem(sc, ax, ay):
    """The worst overlap of an agent's footprint with one of sc's obstacles, or None."""
    r = sc.geometry["agent_radius_m"]
    worst = None
    for i in range(N_AGENTS):
        for k, (ox, oy, orad) in enumerate(sc.discs):
            c = math.hypot(ax[i] - ox, ay[i] - oy) - orad - r
            if c < 0.0 and (worst is None or c < worst[0]):
                worst = (c, i, sc.obstacle_label("disc", k))
        for k, poly in enumerate(sc.polygons):
            qx, qy = nearest_on_polygon(ax[i], ay[i], poly)
            d = math.hypot(ax[i] - qx, ay[i] - qy)
            c = -d - r if inside_polygon(ax[i], ay[i], poly) else d - r  # footprint to edge
            if c < 0.0 and (worst is None or c < worst[0]):
                worst = (c, i, sc.obstacle_label("polygon", k))
    if worst is None:
        return None
    return "agent %d starts inside %s (clearance %.3f m, footprint to edge)" % (worst[1], worst[2], worst[0])


def _failure(sc, problem):
    """A PlacementError for `problem`, naming the scenario file when sc was read from one."""
    return PlacementError(problem if sc.source is None else "%s: %s" % (sc.source, problem))


class Start:
    """A start configuration: agents ax, ay [m], headings [rad], nodes [(x, y, z)] [m], pack
    (a kinematics.Pack set to it), and notes (what was changed from the request, if anything)."""

    def __init__(self, ax, ay, headings, nodes, pack, tilt_dir, yaw, spreads, height, notes):
        self.ax, self.ay, self.headings, self.nodes, self.pack = ax, ay, headings, nodes, pack
        self.tilt_dir, self.yaw, self.spreads, self.height, self.notes = tilt_dir, yaw, spreads, height, notes


def start_from_agents(sc, rng):
    """A start from explicit agent positions: of the load's upright assemblies for them, the one
    closest to level."""
    g = sc.geometry
    ax = [p[0] for p in sc.agents]
    ay = [p[1] for p in sc.agents]
    best = None
    for phi in all_branches(g, ax, ay):
        pack = Pack(g)
        pack.ax[:] = ax
        pack.ay[:] = ay
        pack.phi[:] = phi
        pack._set_nodes(ax, ay, phi)
        if best is None or pack.tilt_deg() < best.tilt_deg():
            best = pack
    if best is None:
        raise _failure(sc, "start.agents: the load cannot be assembled on these agent positions")
    nodes = [(best.nx[j], best.ny[j], best.nz[j]) for j in range(3)]
    problem = check_start(g, ax, ay, nodes) or obstacle_problem(sc, ax, ay)
    if problem is not None:
        raise _failure(sc, "start.agents: %s" % problem)
    headings = ([math.radians(h) for h in sc.heading_deg] if sc.heading_deg
                else [rng.uniform(-math.pi, math.pi) for _ in range(N_AGENTS)])
    best.set_from_nodes(ax, ay, nodes)
    n = best.normal()
    return Start(ax, ay, headings, nodes, best, math.atan2(n[1], n[0]), 0.0, [], best.centre()[2],
                 ["load solved from the given agent positions: tilt %.2f deg" % best.tilt_deg()])


def start_configuration(sc, rng=None):
    """The start of scenario `sc`. With sc.random_start, tilt direction, yaw and spreads are drawn
    from `rng` (default: random.Random(sc.seed)), redrawing until the start is valid (no
    footprints overlapping each other or an obstacle; with a [[trajectory]] the yaw is drawn
    but the start keeps start.yaw_deg, where the trajectory begins); with sc.agents, the load is solved from
    the given agent positions. PlacementError names the scenario file (sc.source), if any."""
    g = sc.geometry
    rng = rng if rng is not None else random.Random(sc.seed)
    if sc.agents:
        return start_from_agents(sc, rng)
    tilt = math.radians(sc.tilt_deg)
    notes = []
    height = sc.height_m if sc.height_m is not None else g["node_z_m"]
    top = highest_start(g, tilt)
    if height > top:
        if sc.height_m is not None:
            raise _failure(sc, "start.height_m: %.3f m is too high for a %.1f deg tilt with %.3f m rods "
                               "(at most %.3f m)" % (height, sc.tilt_deg, g["rod_m"], top))
        notes.append("start lowered from %.3f m to %.3f m: a %.1f deg tilt cannot be assembled higher"
                     % (height, top, sc.tilt_deg))
        height = top
    base = list(sc.spread_deg) if sc.spread_deg else [g["spread_deg"]] * N_AGENTS
    problem = None
    for _ in range(MAX_DRAWS if sc.random_start else 1):
        if sc.random_start:
            tilt_dir = rng.uniform(0.0, 2 * math.pi)
            yaw = rng.uniform(0.0, 2 * math.pi)
            if getattr(sc, "trajectory", None):  # the trajectory starts at start.yaw_deg: the
                yaw = math.radians(sc.yaw_deg)   # yaw is drawn (the same stream) but not used
            spreads = [s + rng.uniform(-sc.spread_jitter_deg, sc.spread_jitter_deg) for s in base]
        else:
            tilt_dir, yaw, spreads = math.radians(sc.tilt_dir_deg), math.radians(sc.yaw_deg), base
        nodes = load_nodes(g, sc.centre, height, yaw, tilt, tilt_dir)
        try:
            ax, ay = place_agents(g, nodes, spreads)
        except PlacementError as e:
            problem = str(e)
            continue
        # a random start redraws until its footprints clear each other and the obstacles too
        problem = check_start(g, ax, ay, nodes) or obstacle_problem(sc, ax, ay)
        if problem is None:
            break
    if problem is not None:
        if sc.random_start:
            problem = "no valid random start in %d draws, the last: %s" % (MAX_DRAWS, problem)
        raise _failure(sc, "start: %s" % problem)
    if sc.heading_deg:
        headings = [math.radians(h) for h in sc.heading_deg]
    else:
        headings = [rng.uniform(-math.pi, math.pi) for _ in range(N_AGENTS)]
    pack = Pack(g)
    pack.set_from_nodes(ax, ay, nodes)
    return Start(ax, ay, headings, nodes, pack, tilt_dir, yaw, spreads, height, notes)
