"""Scenario files (TOML): geometry preset, start pose and placement, obstacles, goal, sensing,
control rate, gains, noise and seed. `load(path_or_name)` validates every field and raises
ScenarioError("file: field: problem") on the first bad one."""

import dataclasses
import math
import pathlib
import tomllib

from shared_algo import params as algo_params
from shared_algo.controller import parameter_defaults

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
                                      # too wide to pass under the load (host.route)
    # world
    discs: list = dataclasses.field(default_factory=list)   # [(x, y, r)] [m]
    polygons: list = dataclasses.field(default_factory=list)  # [[(x, y), ...]] [m]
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

    @property
    def geometry(self):
        return algo_params.geometry(self.preset)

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
                elif k in algo_params.CONTROLLER_DEFAULTS or k in parameter_defaults():
                    sc.gains[k] = _check("%s: controller.%s" % (source, k), float, v)
                else:
                    known = sorted(set(algo_params.CONTROLLER_DEFAULTS) | set(parameter_defaults()))
                    raise ScenarioError("%s: controller.%s: unknown controller parameter (known: name, %s)"
                                        % (source, k, ", ".join(known)))
        elif key == "obstacles":
            sc.discs, sc.polygons = _obstacles(source, value)
        elif key in _SECTIONS[""]:
            if key != "description":
                setattr(sc, key, _check("%s: %s" % (source, key), _SECTIONS[""][key], value))
        else:
            raise ScenarioError("%s: %s: unknown field (known: %s)" % (
                source, key, ", ".join(sorted(set(_SECTIONS) - {""} | set(_SECTIONS[""]) | {"obstacles"}))))
    _validate(sc, source)
    return sc


def _obstacles(source, value):
    if not isinstance(value, list):
        raise ScenarioError("%s: obstacles: expected [[obstacles]] tables" % source)
    discs, polys = [], []
    for n, ob in enumerate(value):
        where = "%s: obstacles[%d]" % (source, n)
        if not isinstance(ob, dict) or len(ob) != 1 or not ({"disc", "polygon"} & set(ob)):
            raise ScenarioError("%s: expected exactly one of disc = [x, y, r] or polygon = [[x, y], ...]" % where)
        if "disc" in ob:
            d = ob["disc"]
            if not (isinstance(d, list) and len(d) == 3 and all(_number(c) for c in d) and d[2] > 0):
                raise ScenarioError("%s.disc: expected [x, y, r] with r > 0 in metres, got %r" % (where, d))
            discs.append(tuple(float(c) for c in d))
        else:
            p = ob["polygon"]
            if not (isinstance(p, list) and len(p) >= 3):
                raise ScenarioError("%s.polygon: expected at least 3 [x, y] vertices" % where)
            polys.append([_check("%s.polygon[%d]" % (where, k), "xy", v) for k, v in enumerate(p)])
    return discs, polys


def _validate(sc, source):
    if sc.preset not in algo_params.PRESETS:
        raise ScenarioError("%s: preset: unknown preset %r (known: %s)"
                            % (source, sc.preset, ", ".join(sorted(algo_params.PRESETS))))
    from sim_harness.runner import controller_names
    if sc.controller not in controller_names():
        raise ScenarioError("%s: controller.name: unknown controller %r (known: %s)"
                            % (source, sc.controller, ", ".join(controller_names())))
    from host.route import ROUTES
    if sc.route not in ROUTES:
        raise ScenarioError("%s: goal.route: unknown route %r (known: %s)" % (source, sc.route, ", ".join(ROUTES)))
    bounds = [("start.tilt_deg", sc.tilt_deg, 0.0, 45.0), ("sim.duration_s", sc.duration_s, 1e-3, 3600.0),
              ("sim.rate_hz", sc.rate_hz, 1.0, 1000.0), ("sim.sensor_range_m", sc.sensor_range_m, 0.0, 10.0),
              ("sim.noise_height_m", sc.noise_height_m, 0.0, 0.1), ("sim.noise_position_m", sc.noise_position_m, 0.0, 0.1),
              ("sim.loss", sc.loss, 0.0, 1.0), ("goal.tol_m", sc.goal_tol_m, 1e-4, 10.0),
              ("start.spread_jitter_deg", sc.spread_jitter_deg, 0.0, 40.0)]
    for field, v, lo, hi in bounds:
        if not lo <= v <= hi:
            raise ScenarioError("%s: %s: %g is outside [%g, %g]" % (source, field, v, lo, hi))
    if sc.spread_deg and not all(5.0 <= s <= 120.0 for s in sc.spread_deg):
        raise ScenarioError("%s: start.spread_deg: each spread must be in [5, 120] degrees" % source)
    try:
        sc.controller_params()
    except ValueError as e:
        raise ScenarioError("%s: controller: %s" % (source, e)) from None


def load(name_or_path):
    """A Scenario from a TOML file path, or the name of a built-in one (see `names()`)."""
    path = pathlib.Path(name_or_path)
    if not path.suffix and not path.exists():
        path = SCENARIO_DIR / (str(name_or_path) + ".toml")
    if not path.is_file():
        raise ScenarioError("%s: no such scenario file (built-in: %s)" % (name_or_path, ", ".join(names())))
    try:
        doc = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError("%s: not valid TOML: %s" % (path, e)) from None
    sc = parse(doc, str(path))
    if sc.name == "default":
        sc.name = path.stem
    return sc


def names():
    """Names of the built-in scenarios."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))
