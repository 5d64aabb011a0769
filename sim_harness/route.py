"""A route for the load centre round the obstacles the pack cannot straddle, and the point
along it each robot is told to head for.

The paper's potential fields (Eq. 6) take the pack straight at the goal; an obstacle on that
line which is too wide to pass under the load, between the two agents of a node, is a local
minimum they cannot leave (the paper sets such cases aside, Sec. IV.A: "solutions are
available"). This is one: the host, which knows the obstacles (the simulator's world, the
relay's tracked bodies), plans a route for the load centre once, on a grid, round every
obstacle wider across the way than the straddle gap (and those in the way nearly as wide),
and each tick moves the goal the robots
are told of to a point `lookahead_m` further along it (pure pursuit). Nothing else changes:
every robot still hears only its own measurement, whose goal term is the same for all of them
(goal minus load centre), so the pack stays communication-free. Obstacles that fit under the
load are left to the robots' own fields, as are the exact clearances.

    cost of a cell = 1 + weight * max(0, 1 - clearance / (footprint + margin))^2
    cells closer than half the footprint to a routed obstacle: no way through
    A* over the 8-connected grid from the start's cell to the goal's

With no obstacle to route round the route is the straight line and the goal is the goal, so a
planned run then is exactly a straight one.
"""

import heapq
import math

import numpy as np

RESOLUTION_M = 0.05    # grid cell [m], coarser when the area would need more than ...
MAX_CELLS = 40000      # ... this many (a plan then takes at most about 0.15 s, even when it
                       # has to search every cell to find there is no way: the relay plans
                       # between frames, and a robot stops after 250 ms without a packet)
BORDER_M = 2.0         # the grid reaches this far beyond the start, goal and routed obstacles [m]
LOOKAHEAD_M = 0.6      # the robots are told a goal this far along the route [m]
MARGIN_M = 0.15        # soft clearance beyond the pack's footprint [m]
WEIGHT = 20.0          # cost of a cell at an obstacle's edge, in cells of free floor
SNUG_M = 0.05          # an obstacle in the way this close to the straddle gap: routed round too
SEARCH_AHEAD = 40      # path points searched past the last nearest one (2 m on a 5 cm grid)
ROUTES = ("straight", "planned")


class RouteError(ValueError):
    """No route: the start or goal is unusable, or the obstacles close every way."""


def level_footprint_radius(geometry, spread_deg=45.0):
    """Footprint radius [m] of the level pack with every spread at spread_deg (45: the widest
    the courses draw): the disc round the load centre holding every agent's footprint."""
    R, b, r = geometry["circumradius_m"], geometry["reach_m"], geometry["agent_radius_m"]
    return math.sqrt(R * R + b * b + 2 * R * b * math.cos(math.radians(spread_deg))) + r


def straddle_gap(geometry):
    """The widest gap [m] a node's two agents can open footprint to footprint (each on its
    rod's reach, on opposite sides of the node): an obstacle wider than this cannot pass
    under the load between the two agents of the node behind it, so the pack must go round."""
    return 2.0 * (geometry["reach_m"] - geometry["agent_radius_m"])


def width_across(points, ux, uy):
    """Extent [m] of the points across the unit direction (ux, uy)."""
    v = [y * ux - x * uy for x, y in points]
    return max(v) - min(v)


def must_go_round(start, goal, discs, polys, geometry):
    """The obstacles to route round, (discs, polys): those wider across the way start -> goal
    than the straddle gap, and those in the way (within half the footprint of the straight
    line) wider than the gap less SNUG_M: the pack could pass over them only with a node's two
    agents at full stretch, and then the load tilts (courses, seeds 1-6: the 3 of 30 `under`
    courses that failed were 0.26-0.29 m across; routed round, all pass)."""
    gap = straddle_gap(geometry)
    dx, dy = goal[0] - start[0], goal[1] - start[1]
    d = math.hypot(dx, dy)
    ux, uy = (dx / d, dy / d) if d > 0 else (1.0, 0.0)
    n = max(2, int(d / RESOLUTION_M) + 1)
    line = (np.linspace(start[0], goal[0], n), np.linspace(start[1], goal[1], n))
    near = 0.5 * level_footprint_radius(geometry)

    def round_it(width, disc=(), poly=()):
        if width > gap:
            return True
        return width > gap - SNUG_M and clearance(*line, list(disc), list(poly)).min() < near

    return ([c for c in discs if round_it(2.0 * c[2], disc=[c])],
            [p for p in polys if round_it(width_across(p, ux, uy), poly=[p])])


def crossed_across(path, polys, geometry):
    """The polygons the path comes within half the footprint of where they are wider across
    its direction there than the straddle gap (a wall the straight line runs along, but a
    planned detour crosses)."""
    gap = straddle_gap(geometry)
    near = 0.5 * level_footprint_radius(geometry)
    out = []
    for (x0, y0), (x1, y1) in zip(path, path[1:]):
        d = math.hypot(x1 - x0, y1 - y0)
        if d <= 0.0:
            continue
        n = max(2, int(d / RESOLUTION_M) + 1)
        seg = (np.linspace(x0, x1, n), np.linspace(y0, y1, n))
        for p in polys:
            if p not in out and width_across(p, (x1 - x0) / d, (y1 - y0) / d) > gap \
                    and clearance(*seg, [], [p]).min() < near:
                out.append(p)
    return out


def clearance(X, Y, discs, polys):
    """Distance [m] from each grid point to the nearest obstacle's edge (negative inside)."""
    from matplotlib.path import Path  # here: importing matplotlib costs every `pack` command ~0.1 s
    c = np.full(X.shape, np.inf)
    for ox, oy, r in discs:
        c = np.minimum(c, np.hypot(X - ox, Y - oy) - r)
    pts = np.column_stack([X.ravel(), Y.ravel()])
    for poly in polys:
        d = np.full(X.shape, np.inf)
        n = len(poly)
        for k in range(n):
            (x0, y0), (x1, y1) = poly[k], poly[(k + 1) % n]
            ex, ey = x1 - x0, y1 - y0
            ee = ex * ex + ey * ey
            s = np.clip(((X - x0) * ex + (Y - y0) * ey) / ee, 0.0, 1.0) if ee > 0 else 0.0
            d = np.minimum(d, np.hypot(X - (x0 + s * ex), Y - (y0 + s * ey)))
        inside = Path(poly).contains_points(pts).reshape(X.shape)
        c = np.minimum(c, np.where(inside, -d, d))
    return c


def astar(cost, s, g):
    """Cheapest 8-connected path of grid cells from s to g (each step: its length times the
    mean cost of its two cells), or None when g cannot be reached. cost: rows of floats
    (inf: no way through), cost[i][j] for cell (i, j)."""
    nx, ny = len(cost), len(cost[0])
    inf = math.inf
    best = {s: 0.0}
    prev = {}
    steps = [(a, b, math.hypot(a, b)) for a in (-1, 0, 1) for b in (-1, 0, 1) if a or b]
    heap = [(math.hypot(s[0] - g[0], s[1] - g[1]), 0.0, s)]
    while heap:
        _, d, u = heapq.heappop(heap)
        if u == g:
            path = [g]
            while path[-1] != s:
                path.append(prev[path[-1]])
            return path[::-1]
        if d > best.get(u, inf):
            continue
        cu = cost[u[0]][u[1]]
        for a, b, step in steps:
            v = (u[0] + a, u[1] + b)
            if not (0 <= v[0] < nx and 0 <= v[1] < ny):
                continue
            cv = cost[v[0]][v[1]]
            if cv == inf:
                continue
            nd = d + step * 0.5 * (cu + cv)
            if nd < best.get(v, inf):
                best[v] = nd
                prev[v] = u
                heapq.heappush(heap, (nd + math.hypot(v[0] - g[0], v[1] - g[1]), nd, v))
    return None


def obstacle_name(discs, polys, o):
    """An obstacle of a scenario by kind, number (its place among the scenario's discs, or its
    polygons, from 0) and where it is, for a message."""
    for k, d in enumerate(discs):
        if d is o or tuple(d) == tuple(o):
            return "disc %d at (%.2f, %.2f), r %.2f m" % (k, d[0], d[1], d[2])
    for k, p in enumerate(polys):
        if p is o or [tuple(q) for q in p] == [tuple(q) for q in o]:
            cx = sum(q[0] for q in p) / len(p)
            cy = sum(q[1] for q in p) / len(p)
            return "polygon %d round (%.2f, %.2f), %d corners" % (k, cx, cy, len(p))
    return "an obstacle"


class Route:
    """The load centre's route from `start` to `goal` [m] round the obstacles it must go round
    (discs [(x, y, r)], polygons [[(x, y), ...]]) of a pack of `geometry` (a params preset).

    path       [(x, y)] from start to goal; [start, goal] when nothing is in the way
    routed     how many obstacles the route goes round
    routed_names  each of them by kind, number and place ("disc 1 at (1.20, 0.40), r 0.15 m")
    length_m   the path's length [m]
    resolution_m  the grid's cell [m] (RESOLUTION_M, coarser over a large area)

    carrot(cx, cy) -> the goal to tell the robots while the load centre is at (cx, cy).
    Raises RouteError when the obstacles close every way from start to goal."""

    def __init__(self, start, goal, discs, polys, geometry, lookahead_m=LOOKAHEAD_M):
        self.goal = (float(goal[0]), float(goal[1]))
        self.lookahead_m = lookahead_m
        start = (float(start[0]), float(start[1]))
        self.all_discs, self.all_polys = list(discs), list(polys)  # to name an obstacle by its number
        rd, rp = must_go_round(start, goal, discs, polys, geometry)
        self.resolution_m = None  # the grid's cell [m], when planned
        self.path = [start, self.goal]
        while rd or rp:  # plan; a detour that crosses another wall goes round that one too
            self.path = self._plan(start, rd, rp, geometry)
            more = crossed_across(self.path, [p for p in polys if p not in rp], geometry)
            if not more:
                break
            rp = rp + more
        self.routed = len(rd) + len(rp)
        self.routed_names = [obstacle_name(discs, polys, o) for o in rd + rp]
        self.s = [0.0]
        for (x0, y0), (x1, y1) in zip(self.path, self.path[1:]):
            self.s.append(self.s[-1] + math.hypot(x1 - x0, y1 - y0))
        self.length_m = self.s[-1]
        self.k = 0  # index of the path point nearest the load centre so far (never goes back)

    def _plan(self, start, discs, polys, geometry):
        # the grid: start, goal and every obstacle routed round, and BORDER_M beyond them
        xs = [start[0], self.goal[0]] + [c[0] + e for c in discs for e in (-c[2], c[2])] \
            + [q[0] for p in polys for q in p]
        ys = [start[1], self.goal[1]] + [c[1] + e for c in discs for e in (-c[2], c[2])] \
            + [q[1] for p in polys for q in p]
        x0 = min(xs) - BORDER_M
        y0 = min(ys) - BORDER_M
        w = max(xs) + BORDER_M - x0
        h = max(ys) + BORDER_M - y0
        res = self.resolution_m = max(RESOLUTION_M, math.sqrt(w * h / MAX_CELLS))
        nx = int(math.ceil(w / res)) + 1
        ny = int(math.ceil(h / res)) + 1
        X, Y = np.meshgrid(x0 + res * np.arange(nx), y0 + res * np.arange(ny), indexing="ij")
        fp = level_footprint_radius(geometry)
        clr = clearance(X, Y, discs, polys)
        cost = 1.0 + WEIGHT * np.clip(1.0 - clr / (fp + MARGIN_M), 0.0, None) ** 2
        cost[clr < 0.5 * fp] = np.inf

        def cell(p):
            return (int(round((p[0] - x0) / res)), int(round((p[1] - y0) / res)))

        s, g = cell(start), cell(self.goal)
        if cost[g] == np.inf:
            raise RouteError("route: the goal (%.2f, %.2f) is within %.2f m of an obstacle the pack "
                             "must go round: the load centre cannot get there" % (self.goal + (0.5 * fp,)))
        # a pack already that close (pushed there, or an obstacle moved up to it) may still leave
        near = np.hypot(X - start[0], Y - start[1]) < 0.5 * fp
        cost[near & (cost == np.inf)] = 1.0 + WEIGHT
        cells = astar(cost.tolist(), s, g)
        if cells is None:
            raise RouteError("route: no way from (%.2f, %.2f) to the goal (%.2f, %.2f) round the %d obstacle(s) "
                             "the pack cannot straddle: %s" % (start + self.goal + (len(discs) + len(polys), "; ".join(
                                 obstacle_name(self.all_discs, self.all_polys, o) for o in discs + polys))))
        return [start] + [(x0 + res * i, y0 + res * j) for i, j in cells[1:-1]] + [self.goal]

    def carrot(self, cx, cy):
        """The point lookahead_m along the route past the point of it nearest (cx, cy) (searched
        forward from the last one, segment by segment, so the carrot moves continuously with
        the load), the goal itself near the end."""
        P, S = self.path, self.s
        if len(P) == 2:
            return self.goal
        best, bd, at = self.k, math.inf, S[self.k]
        for i in range(self.k, min(len(P) - 1, self.k + SEARCH_AHEAD)):
            (x0, y0), (x1, y1) = P[i], P[i + 1]
            ex, ey = x1 - x0, y1 - y0
            ee = ex * ex + ey * ey
            f = min(1.0, max(0.0, ((cx - x0) * ex + (cy - y0) * ey) / ee)) if ee > 0 else 0.0
            d = (x0 + f * ex - cx) ** 2 + (y0 + f * ey - cy) ** 2
            if d < bd:
                best, bd, at = i, d, S[i] + f * (S[i + 1] - S[i])
        self.k = best
        target = at + self.lookahead_m
        for i in range(best, len(P) - 1):
            if S[i + 1] >= target:
                f = (target - S[i]) / (S[i + 1] - S[i])
                return (P[i][0] + f * (P[i + 1][0] - P[i][0]), P[i][1] + f * (P[i + 1][1] - P[i][1]))
        return self.goal

    def aim(self, state):
        """Set a shared_algo PackState's goal to the carrot for its load centre."""
        cx = (state.nx[0] + state.nx[1] + state.nx[2]) / 3.0
        cy = (state.ny[0] + state.ny[1] + state.ny[2]) / 3.0
        state.goal_x, state.goal_y = self.carrot(cx, cy)
