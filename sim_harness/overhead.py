"""Obstacles overhead (issue 16's `door`): an [[obstacles]] entry with `above_m` fills the space
above that height only, like a shelf or a door's jambs above a sill the robots pass under. The
robots do not see it (their sensors look along the floor; it is not in sensing's obstacles) and
cannot hit it; the load can, wherever a node is above above_m. So it is the desired pose
trajectory's job to steer the load past it (turned, lowered), and metrics.Metrics checks the
load's triangle (its floor projection) against it: a negative clearance is a collision."""

import math

from shared_algo.sensing import inside_polygon, nearest_on_polygon


def _segment_distance(px, py, ax, ay, bx, by):
    ex, ey = bx - ax, by - ay
    ee = ex * ex + ey * ey
    s = ((px - ax) * ex + (py - ay) * ey) / ee if ee > 0.0 else 0.0
    s = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)
    return math.hypot(px - ax - s * ex, py - ay - s * ey)


def _crosses(a, b, c, d):
    def cross(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
    return cross(a, b, c) * cross(a, b, d) < 0.0 and cross(c, d, a) * cross(c, d, b) < 0.0


def load_clearance(tri, shape):
    """Floor distance [m] between the load's triangle tri [(x, y)] x3 and an obstacle shape,
    ("disc", (x, y, r)) or ("polygon", [(x, y), ...]); negative (minus the smallest of those
    distances) when they overlap."""
    kind, s = shape
    if kind == "disc":
        x, y, r = s
        d = min(_segment_distance(x, y, *tri[k], *tri[(k + 1) % 3]) for k in range(3))
        return -d - r if inside_polygon(x, y, tri) else d - r
    d = math.inf
    for px, py in tri:
        qx, qy = nearest_on_polygon(px, py, s)
        d = min(d, math.hypot(px - qx, py - qy))
    for px, py in s:
        d = min(d, min(_segment_distance(px, py, *tri[k], *tri[(k + 1) % 3]) for k in range(3)))
    overlap = (any(inside_polygon(px, py, s) for px, py in tri)
               or any(inside_polygon(px, py, tri) for px, py in s)
               or any(_crosses(tri[k], tri[(k + 1) % 3], s[i], s[(i + 1) % len(s)])
                      for k in range(3) for i in range(len(s))))
    return -d if overlap else d


class OverheadWatch:
    """The smallest clearance between the load and the overhead obstacles over a run [m]."""

    def __init__(self, overhead):
        self.overhead = overhead  # [(kind, shape, above_m)]
        self.min_clearance_m = math.inf

    def observe(self, pack):
        tri = [(pack.nx[j], pack.ny[j]) for j in range(3)]
        top = max(pack.nz)
        for kind, shape, above in self.overhead:
            if top <= above:
                continue  # the load passes under it
            c = load_clearance(tri, (kind, shape))
            if c < self.min_clearance_m:
                self.min_clearance_m = c
