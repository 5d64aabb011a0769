"""Scenario files (TOML): geometry preset, start pose and placement, obstacles, goal, sensing,
control rate, gains, noise and seed. `load(path_or_name)` validates every field and raises
ScenarioError("file: field: problem") on the first bad one."""

import dataclasses
import math
import pathlib
import re
import tomllib

from shared_algo import params as algo_params
from shared_algo.controller import parameter_defaults
from sim_harness.worlds.bodies import bodies as bodies_of, check_field as check_body_field

SCENARIO_DIR = pathlib.Path(__file__).resolve().parent / "scenarios"


class ScenarioError(ValueError):
    """A bad scenario file; the message names the file and the field."""


@dataclasses.dataclass
class Scenario:
    name: str = "default"
    preset: str = "paper-sim"
    seed: int = 1
    # start
    centre: tuple = (0.0, 0.0)        # load centre floor projection [m]
    height_m: float | None = None     # load centre height [m]; None: the desired node height
    yaw_deg: float = 0.0              # load yaw [deg]
    tilt_deg: float = 10.0            # angle of the load normal to z [deg]
    tilt_dir_deg: float = 0.0         # azimuth the normal leans towards [deg]
    spread_deg: tuple = ()            # per agent angle off its node's radial line [deg]; () nominal
    random_start: bool = False        # draw tilt direction, yaw and spreads from the seed
    spread_jitter_deg: float = 15.0   # with random_start: +- jitter of each spread [deg]
    heading_deg: tuple = ()           # agents' compass headings [deg]; () random from the seed
    agents: tuple = ()                # explicit agent start positions [(x, y)] x6 [m]; the load
                                      # is then solved from them (the most level upright branch)
    # goal
    goal: tuple | None = None         # goal of the load centre [m]; None: stay where it starts
    goal_tol_m: float = 0.05
    route: str = "straight"           # "planned": the robots head along a route round obstacles
                                      # too wide to pass under the load (sim_harness.route)
    # world
    discs: list = dataclasses.field(default_factory=list)   # [(x, y, r)] [m]
    polygons: list = dataclasses.field(default_factory=list)  # [[(x, y), ...]] [m]
    # obstacles overhead ([[obstacles]] with above_m; sim_harness.overhead): the robots pass
    # under them unseeing, the load must clear them: [("disc" | "polygon", shape, above_m)]
    overhead: list = dataclasses.field(default_factory=list)
    # simulation
    duration_s: float = 30.0
    rate_hz: float = 50.0
    sensor_range_m: float = 0.35
    noise_height_m: float = 0.0       # std of node-height measurement noise [m]
    noise_position_m: float = 0.0     # std of position measurement noise [m]
    loss: float = 0.0                 # probability a measurement is lost [0..1]
    # controller
    controller: str = "toggle"
    gains: dict = dataclasses.field(default_factory=dict)
    # physical parameters overriding the preset's (sim_harness.worlds.bodies.FIELDS, SI units)
    bodies: dict = dataclasses.field(default_factory=dict)
    # desired load pose over time ([[trajectory]], issue 16): waypoints as the file gives them,
    # {"t_s", "xy", "height_m", "tilt_deg", "tilt_dir_deg", "yaw_deg"}, all but t_s optional
    # (waypoints()); [] holds the load level at the desired node height, as before
    trajectory: list = dataclasses.field(default_factory=list)
    # set by load() and parse(), not fields (a scenario built in code has neither):
    source = None                     # the file it was read from, for error messages
    obstacle_order = None             # file index of each disc and polygon: ([n], [n])

    @property
    def geometry(self):
        return algo_params.geometry(self.preset)

    def obstacle_label(self, kind, i):
        """The file's name of disc or polygon i ("obstacles[n]"); built in code: discs first."""
        if self.obstacle_order is not None:
            return "obstacles[%d]" % self.obstacle_order[kind == "polygon"][i]
        return "obstacles[%d]" % (i if kind == "disc" else len(self.discs) + i)

    def body_params(self):
        """The preset's physical parameters (sim_harness.worlds.bodies) with [bodies] applied."""
        return bodies_of(self.preset, self.bodies)

    def waypoints(self):
        """The trajectory's waypoints in full, [(t, x, y, z, tilt, tilt_dir, yaw)] in s, m and
        rad: a field a waypoint leaves out keeps the waypoint before's value; the first's are the
        start centre, the desired node height (controller.node_z), level, and start.yaw_deg."""
        prev = {"xy": self.centre, "height_m": None, "tilt_deg": 0.0, "tilt_dir_deg": 0.0,
                "yaw_deg": self.yaw_deg}
        out = []
        for w in self.trajectory:
            prev = dict(prev)
            prev.update({k: v for k, v in w.items() if k != "t_s"})
            if prev["height_m"] is None:
                prev["height_m"] = self.controller_params()["node_z"]
            x, y = prev["xy"]
            out.append((float(w["t_s"]), float(x), float(y), float(prev["height_m"]),
                        math.radians(prev["tilt_deg"]), math.radians(prev["tilt_dir_deg"]),
                        math.radians(prev["yaw_deg"])))
        return out

    def trajectory_plan(self):
        """The shared_algo.trajectory.Trajectory every robot follows, or None without one."""
        if not self.trajectory:
            return None
        from shared_algo.trajectory import Trajectory
        return Trajectory(self.waypoints())

    def controller_params(self):
        p = algo_params.controller_params(self.preset, extra=parameter_defaults(), **self.gains)
        p["goal_tol"] = self.goal_tol_m
        return p


_SECTIONS = {
    "": {"name": str, "preset": str, "seed": int, "description": str},
    "start": {"centre": "xy", "height_m": float, "yaw_deg": float, "tilt_deg": float,
              "tilt_dir_deg": float, "spread_deg": "spread", "random": bool,
              "spread_jitter_deg": float, "heading_deg": "six", "agents": "agents"},
    "goal": {"xy": "xy", "tol_m": float, "route": str},
    "sim": {"duration_s": float, "rate_hz": float, "sensor_range_m": float,
            "noise_height_m": float, "noise_position_m": float, "loss": float},
    "controller": None,  # name plus any controller parameter
}
_RENAME = {("start", "random"): "random_start", ("goal", "xy"): "goal", ("goal", "tol_m"): "goal_tol_m"}
# controller parameters another field sets (Scenario.controller_params would override them)
_SET_ELSEWHERE = {"goal_tol": "goal.tol_m"}
# a name the output files are named after: no path separators, not hidden
_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]*")


def _number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check(where, kind, v):
    if kind is float:
        if not _number(v):
            raise ScenarioError("%s: expected a number, got %r" % (where, v))
        return float(v)
    if kind is int:
        if not isinstance(v, int) or isinstance(v, bool):
            raise ScenarioError("%s: expected an integer, got %r" % (where, v))
        return v
    if kind is bool:
        if not isinstance(v, bool):
            raise ScenarioError("%s: expected true or false, got %r" % (where, v))
        return v
    if kind is str:
        if not isinstance(v, str):
            raise ScenarioError("%s: expected a string, got %r" % (where, v))
        return v
    if kind == "xy":
        if not (isinstance(v, list) and len(v) == 2 and all(_number(c) for c in v)):
            raise ScenarioError("%s: expected [x, y] in metres, got %r" % (where, v))
        return (float(v[0]), float(v[1]))
    if kind == "six":
        if not (isinstance(v, list) and len(v) == 6 and all(_number(c) for c in v)):
            raise ScenarioError("%s: expected 6 numbers, got %r" % (where, v))
        return tuple(float(c) for c in v)
    if kind == "agents":
        if not (isinstance(v, list) and len(v) == 6):
            raise ScenarioError("%s: expected 6 [x, y] agent positions in metres" % where)
        return tuple(_check("%s[%d]" % (where, k), "xy", p) for k, p in enumerate(v))
    if kind == "spread":
        if _number(v):
            return (float(v),) * 6
        return _check(where, "six", v)
    raise AssertionError(kind)


def parse(doc, source="<scenario>"):
    """A Scenario from a parsed TOML document; errors name `source` and the field."""
    sc = Scenario()
    if not isinstance(doc, dict):
        raise ScenarioError("%s: not a table" % source)
    for key, value in doc.items():
        if key in _SECTIONS and key and _SECTIONS[key] is not None:
            if not isinstance(value, dict):
                raise ScenarioError("%s: [%s]: expected a table" % (source, key))
            for k, v in value.items():
                kinds = _SECTIONS[key]
                if k not in kinds:
                    raise ScenarioError("%s: %s.%s: unknown field (known: %s)"
                                        % (source, key, k, ", ".join(sorted(kinds))))
                setattr(sc, _RENAME.get((key, k), k), _check("%s: %s.%s" % (source, key, k), kinds[k], v))
        elif key == "controller":
            if not isinstance(value, dict):
                raise ScenarioError("%s: [controller]: expected a table" % source)
            for k, v in value.items():
                if k == "name":
                    sc.controller = _check("%s: controller.name" % source, str, v)
                elif k in _SET_ELSEWHERE:
                    raise ScenarioError("%s: controller.%s: set it with %s (that one would override it)"
                                        % (source, k, _SET_ELSEWHERE[k]))
                elif k in algo_params.CONTROLLER_DEFAULTS or k in parameter_defaults():
                    sc.gains[k] = _check("%s: controller.%s" % (source, k), float, v)
                else:
                    known = sorted(set(algo_params.CONTROLLER_DEFAULTS) | set(parameter_defaults()))
                    raise ScenarioError("%s: controller.%s: unknown controller parameter (known: name, %s)"
                                        % (source, k, ", ".join(known)))
        elif key == "obstacles":
            sc.discs, sc.polygons, sc.obstacle_order, sc.overhead = _obstacles(source, value)
        elif key == "trajectory":
            sc.trajectory = _trajectory(source, value)
        elif key == "bodies":
            if not isinstance(value, dict):
                raise ScenarioError("%s: [bodies]: expected a table" % source)
            for k, v in value.items():
                try:
                    sc.bodies[k] = check_body_field(k, v)
                except ValueError as e:
                    raise ScenarioError("%s: bodies.%s" % (source, e)) from None
        elif key in _SECTIONS[""]:
            v = _check("%s: %s" % (source, key), _SECTIONS[""][key], value)
            if key != "description":  # checked, not kept
                setattr(sc, key, v)
        else:
            raise ScenarioError("%s: %s: unknown field (known: %s)" % (
                source, key, ", ".join(sorted(set(_SECTIONS) - {""} | set(_SECTIONS[""]) | {"obstacles", "bodies", "trajectory"}))))
    _validate(sc, source)
    return sc


_WAYPOINT = {"t_s": float, "xy": "xy", "height_m": float, "tilt_deg": float, "tilt_dir_deg": float,
             "yaw_deg": float}


def _trajectory(source, value):
    """[[trajectory]] tables -> waypoint dicts (types checked here; reach in _validate)."""
    if not isinstance(value, list) or not value:
        raise ScenarioError("%s: trajectory: expected [[trajectory]] tables (at least one)" % source)
    out = []
    for n, w in enumerate(value):
        where = "%s: trajectory[%d]" % (source, n)
        if not isinstance(w, dict):
            raise ScenarioError("%s: expected a table" % where)
        if "t_s" not in w:
            raise ScenarioError("%s.t_s: missing (the waypoint's time [s])" % where)
        row = {}
        for k, v in w.items():
            if k not in _WAYPOINT:
                raise ScenarioError("%s.%s: unknown field (known: %s)" % (where, k, ", ".join(sorted(_WAYPOINT))))
            row[k] = _check("%s.%s" % (where, k), _WAYPOINT[k], v)
        out.append(row)
    return out


def _trajectory_problem(sc):
    """What is wrong with sc's trajectory, naming the waypoint, or None: times not increasing,
    a tilt outside [0, 45] degrees, or a pose the rig cannot take (shared_algo.trajectory.
    pose_problem: node heights outside the rods' reach, or a tilt needing more than the rods
    give), at a waypoint or on the way between two (sampled 20 times per segment); or a waypoint
    the robots cannot follow in time (sim_harness.pace: their speed limit and the rods')."""
    from shared_algo.trajectory import Pose, Trajectory, pose_problem
    rows = sc.waypoints()
    g = sc.geometry
    R, z0, L = g["circumradius_m"], g["joint_z_m"], g["rod_m"]
    for n, w in enumerate(rows):
        if w[0] < 0.0:
            return "trajectory[%d].t_s: %g s is before the start" % (n, w[0])
        if n and not w[0] > rows[n - 1][0]:
            return "trajectory[%d].t_s: %g s is not after trajectory[%d]'s %g s" % (n, w[0], n - 1, rows[n - 1][0])
        tilt = math.degrees(w[4])
        if not 0.0 <= tilt <= 45.0:
            return "trajectory[%d].tilt_deg: %g is outside [0, 45] (lean the other way with tilt_dir_deg)" % (n, tilt)
        problem = pose_problem(Pose(*w[1:]), R, z0, L)
        if problem is not None:
            return "trajectory[%d]: cannot be reached: %s" % (n, problem)
    traj = Trajectory(rows)
    p = Pose()
    for n in range(1, len(rows)):
        for k in range(1, 20):
            t = rows[n - 1][0] + (rows[n][0] - rows[n - 1][0]) * k / 20.0
            problem = pose_problem(traj.pose_at(t, p), R, z0, L)
            if problem is not None:
                return "trajectory[%d] -> trajectory[%d], at %.2f s: cannot be reached: %s" % (
                    n - 1, n, t, problem)
    from sim_harness.pace import pace_problem
    return pace_problem(traj, R, z0, L, sc.controller_params()["v_max"], traj.yaw_rate_max)


def _obstacles(source, value):
    if not isinstance(value, list):
        raise ScenarioError("%s: obstacles: expected [[obstacles]] tables" % source)
    discs, polys, order, overhead = [], [], ([], []), []
    for n, ob in enumerate(value):
        where = "%s: obstacles[%d]" % (source, n)
        above = None
        if isinstance(ob, dict) and "above_m" in ob:  # overhead: only the load can hit it
            ob = dict(ob)
            above = _check("%s.above_m" % where, float, ob.pop("above_m"))
            if above <= 0.0:
                raise ScenarioError("%s.above_m: must be > 0 (the robots pass under it), got %g" % (where, above))
        if not isinstance(ob, dict) or len(ob) != 1 or not ({"disc", "polygon"} & set(ob)):
            raise ScenarioError("%s: expected exactly one of disc = [x, y, r] or polygon = [[x, y], ...] "
                                "(and optionally above_m)" % where)
        if "disc" in ob:
            d = ob["disc"]
            if not (isinstance(d, list) and len(d) == 3 and all(_number(c) for c in d) and d[2] > 0):
                raise ScenarioError("%s.disc: expected [x, y, r] with r > 0 in metres, got %r" % (where, d))
            if above is not None:
                overhead.append(("disc", tuple(float(c) for c in d), above))
                continue
            discs.append(tuple(float(c) for c in d))
            order[0].append(n)
        else:
            p = ob["polygon"]
            if not (isinstance(p, list) and len(p) >= 3):
                raise ScenarioError("%s.polygon: expected at least 3 [x, y] vertices" % where)
            poly = [_check("%s.polygon[%d]" % (where, k), "xy", v) for k, v in enumerate(p)]
            problem = _polygon_problem(poly)
            if problem is not None:
                raise ScenarioError("%s.polygon: %s" % (where, problem))
            if above is not None:
                overhead.append(("polygon", poly, above))
                continue
            polys.append(poly)
            order[1].append(n)
    return discs, polys, order, overhead


def _cross(a, b, c):
    """z of (b - a) x (c - a): > 0 when c is left of a -> b, 0 when collinear."""
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def _on(a, b, p):
    """Whether p, collinear with a and b, lies on the segment a-b."""
    return min(a[0], b[0]) <= p[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= p[1] <= max(a[1], b[1])


def _touch(a, b, c, d):
    """Whether the segments a-b and c-d share a point."""
    o1, o2, o3, o4 = _cross(a, b, c), _cross(a, b, d), _cross(c, d, a), _cross(c, d, b)
    if o1 * o2 < 0 and o3 * o4 < 0:
        return True
    return ((o1 == 0 and _on(a, b, c)) or (o2 == 0 and _on(a, b, d))
            or (o3 == 0 and _on(c, d, a)) or (o4 == 0 and _on(c, d, b)))


def _polygon_problem(poly):
    """What is wrong with a polygon [(x, y), ...], or None: zero area (collinear vertices) or
    two edges crossing or touching (self-intersecting; a spike back along an edge included)."""
    # a repeated vertex (a closed ring's last = first, say) is harmless: check without it
    v = [p for k, p in enumerate(poly) if p != poly[k - 1]] or poly[:1]
    n = len(v)
    far = max(v, key=lambda p: (p[0] - v[0][0]) ** 2 + (p[1] - v[0][1]) ** 2)
    size2 = (far[0] - v[0][0]) ** 2 + (far[1] - v[0][1]) ** 2
    if n < 3 or all(abs(_cross(v[0], far, p)) <= 1e-9 * size2 for p in v):
        return "has zero area (its vertices are collinear)"
    edges = [(v[k], v[(k + 1) % n]) for k in range(n)]
    for i in range(n):  # every two edges that are not neighbours (sharing a vertex) stay apart
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue
            if _touch(*edges[i], *edges[j]):
                return "self-intersecting: edges %d and %d cross" % (i, j)
    return None


def _validate(sc, source):
    if sc.preset not in algo_params.PRESETS:
        raise ScenarioError("%s: preset: unknown preset %r (known: %s)"
                            % (source, sc.preset, ", ".join(sorted(algo_params.PRESETS))))
    from sim_harness.runner import controller_names
    if sc.controller not in controller_names():
        raise ScenarioError("%s: controller.name: unknown controller %r (known: %s)"
                            % (source, sc.controller, ", ".join(controller_names())))
    from sim_harness.oracle import HOST_CONTROLLERS, LEVELS_ONLY
    if sc.controller in HOST_CONTROLLERS and sc.goal is not None:
        raise ScenarioError("%s: controller.name: %r %s, and this scenario has a [goal]"
                            % (source, sc.controller, LEVELS_ONLY))
    from sim_harness.route import ROUTES
    if sc.route not in ROUTES:
        raise ScenarioError("%s: goal.route: unknown route %r (known: %s)" % (source, sc.route, ", ".join(ROUTES)))
    if not sc.name:
        raise ScenarioError("%s: name: must not be empty (the output files are named after it)" % source)
    if not _NAME.fullmatch(sc.name):
        raise ScenarioError("%s: name: %r is not usable as a file name (letters, digits, '-', '_', '.'; "
                            "not starting with '.')" % (source, sc.name))
    bounds = [("start.tilt_deg", sc.tilt_deg, 0.0, 45.0), ("sim.duration_s", sc.duration_s, 1e-3, 3600.0),
              ("sim.rate_hz", sc.rate_hz, 1.0, 1000.0), ("sim.sensor_range_m", sc.sensor_range_m, 0.0, 10.0),
              ("sim.noise_height_m", sc.noise_height_m, 0.0, 0.1), ("sim.noise_position_m", sc.noise_position_m, 0.0, 0.1),
              ("goal.tol_m", sc.goal_tol_m, 1e-4, 10.0),
              ("start.spread_jitter_deg", sc.spread_jitter_deg, 0.0, 40.0)]
    for field, v, lo, hi in bounds:
        if not lo <= v <= hi:
            raise ScenarioError("%s: %s: %g is outside [%g, %g]" % (source, field, v, lo, hi))
    if not 0.0 <= sc.loss < 1.0:  # at 1 no packet ever arrives (as pack compare --loss)
        raise ScenarioError("%s: sim.loss: must be in [0, 1), got %g" % (source, sc.loss))
    if sc.spread_deg and not all(5.0 <= s <= 120.0 for s in sc.spread_deg):
        raise ScenarioError("%s: start.spread_deg: each spread must be in [5, 120] degrees" % source)
    try:
        p = sc.controller_params()
    except ValueError as e:
        raise ScenarioError("%s: controller: %s" % (source, e)) from None
    # the rods reach node heights strictly between their lower joints and a rod above them
    g = sc.geometry
    lo, hi = g["joint_z_m"], g["joint_z_m"] + g["rod_m"]
    if not lo < p["node_z"] < hi:
        raise ScenarioError("%s: controller.node_z: %g m is out of reach: preset %s's rods reach "
                            "(%g, %g) m" % (source, p["node_z"], sc.preset, lo, hi))
    if sc.trajectory:
        if sc.goal is not None:
            raise ScenarioError("%s: goal.xy: the [[trajectory]] sets where the load goes; leave "
                                "goal.xy out" % source)
        if sc.route != "straight":
            raise ScenarioError("%s: goal.route: %r with a [[trajectory]] is not supported yet "
                                "(the waypoints are the route)" % (source, sc.route))
        problem = _trajectory_problem(sc)
        if problem is not None:
            raise ScenarioError("%s: %s" % (source, problem))


def load(name_or_path):
    """A Scenario from a TOML file path, or the name of a built-in one (see `names()`)."""
    path = pathlib.Path(name_or_path)
    if not path.suffix and not path.exists():
        path = SCENARIO_DIR / (str(name_or_path) + ".toml")
    if not path.is_file():
        raise ScenarioError("%s: no such scenario file (built-in: %s)" % (name_or_path, ", ".join(names())))
    data = path.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ScenarioError("%s: not valid UTF-8 (byte %d, line %d)"
                            % (path, e.start, data.count(b"\n", 0, e.start) + 1)) from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError("%s: not valid TOML: %s" % (path, e)) from None
    sc = parse(doc, str(path))
    sc.source = str(path)
    if sc.name == "default":
        sc.name = path.stem
    return sc


def names():
    """Names of the built-in scenarios."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))
