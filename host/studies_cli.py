"""The study commands, `pack compare`, `pack courses` and `pack figures`: their flags, their checks
of what the user gave, and what they print. The studies themselves are sim_harness's
(studies.compare, studies.courses, figures.paper); host/cli.py wires these handler pairs into
its COMMANDS table."""

import json
import pathlib

from host.args import (DURATION_S, SEED, TILT_DEG, TRIALS, WORKERS, PackError, add_param_flag, add_study_flags,
                       out_dir, out_file, study_run, write_error, write_json)
from sim_harness import runner
from sim_harness.failures import explain_all
from sim_harness.figures import paper
from sim_harness.route import ROUTES
from sim_harness.studies import courses


def _list(text, kind, what):
    out = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            out.append(kind(part))
        except ValueError:
            raise ValueError("%s: %r is not a %s" % (what, part, "number" if kind is float else "name")) from None
    if not out:
        raise ValueError("%s: empty list" % what)
    return out


def do_compare(args):
    from shared_algo.params import PRESETS
    from sim_harness.oracle import HOST_CONTROLLERS as HOST_ONLY
    from sim_harness.studies import compare
    from sim_harness.placement import PLACEMENTS
    try:
        controllers = _list(args.controllers, str, "--controllers")
        noise = _list(args.noise_mm, float, "--noise-mm")
        loss = _list(args.loss, float, "--loss")
        placements = _list(args.placement, str, "--placement")
    except ValueError as e:
        raise PackError(str(e)) from None
    known = runner.controller_names()
    for c in controllers:
        if c not in known:
            raise PackError("--controllers: unknown controller %r (known: %s)" % (c, ", ".join(known)))
        if controllers.count(c) > 1:
            raise PackError("--controllers: %r is given twice (its trials would be the same)" % c)
    for p in placements:
        if p not in PLACEMENTS:
            raise PackError("--placement: unknown placement %r (known: %s)" % (p, ", ".join(PLACEMENTS)))
    if args.preset not in PRESETS:
        raise PackError("--preset: unknown preset %r (known: %s)" % (args.preset, ", ".join(sorted(PRESETS))))
    if any(not 0.0 <= n <= 100.0 for n in noise):
        raise PackError("--noise-mm: each value must be in [0, 100]")
    if any(not 0.0 <= x < 1.0 for x in loss):
        raise PackError("--loss: each value must be in [0, 1)")
    base = None
    if args.scenario is not None:
        from sim_harness.scenario import ScenarioError, load
        try:
            base = load(args.scenario)
        except ScenarioError as e:
            raise PackError("--scenario: %s" % e) from None
        if args.tilt_deg is not None:
            raise PackError("--tilt-deg: not with --scenario (the start tilt is the scenario's start.tilt_deg)")
        if args.preset != "paper-sim" and args.preset != base.preset:
            raise PackError("--preset: not with --scenario (its preset is %s)" % base.preset)
        for c in controllers:
            if c in HOST_ONLY and base.goal is not None:
                raise PackError("--controllers: %r cannot run --scenario %s: it has a [goal] (the oracle "
                                "follows a [[trajectory]] or levels in place)" % (c, base.name))
    horizon = args.horizon_s if args.horizon_s is not None else (base.duration_s if base is not None else 15.0)
    if args.push_cm < 0.0 or (args.push_cm > 0.0 and not 0.0 < args.push_at_s < horizon):
        raise PackError("--push-cm must be >= 0 and --push-at-s inside the horizon")
    path = out_file(args.json)  # before the run: a bad path costs no time
    if args.trials_json:
        out_file(args.trials_json)
    plot = None if args.plot is None else out_file(args.plot or str(pathlib.Path(args.json).with_suffix(".png")))
    try:
        with study_run(args, path) as (engine, journal):
            rep = compare.run_compare(controllers, args.trials, noise_mm=noise, loss=loss,
                                      placements=placements, seed=args.seed, workers=args.workers or None,
                                      preset=base.preset if base is not None else args.preset,
                                      tilt_deg=10.0 if args.tilt_deg is None else args.tilt_deg,
                                      horizon_s=horizon,
                                      push_cm=args.push_cm, push_at_s=args.push_at_s,
                                      progress=not args.quiet, keep_trials=bool(args.trials_json),
                                      params=dict(args.param), engine=engine, journal=journal,
                                      world=args.world, scenario=base)
    except ValueError as e:
        raise PackError(str(e)) from None
    detail = rep.pop("trials_detail", None)
    try:
        path.write_text(json.dumps(rep, indent=2, default=float) + "\n")
        if detail is not None:
            pathlib.Path(args.trials_json).write_text(json.dumps(detail, default=float) + "\n")
    except OSError as e:
        raise write_error(e, path) from None
    print("%d trials per cell, seed %d, %s%s, %.0f deg tilt, %.0f s horizon, %s world; %.1f s wall on %d workers"
          % (rep["trials"], rep["seed"], rep["preset"], "" if base is None else ", scenario " + base.name,
             rep["tilt_deg"], rep["horizon_s"], rep["world"], rep["wall_s"], rep["workers"]))
    print(compare.table(rep, wide=args.wide))
    if plot is not None:
        from sim_harness.figures import plots
        try:
            plots.compare_figure(rep, plot)
        except OSError as e:
            raise write_error(e, plot) from None
    print("wrote %s%s%s" % (path, ", " + args.trials_json if detail is not None else "",
                            ", %s" % plot if plot is not None else ""))
    return 0


def add_compare(p):
    p.add_argument("--controllers", default="toggle,trim,oracle",
                   help="comma-separated controller names (default: toggle,trim,oracle)")
    p.add_argument("--trials", type=TRIALS, default=1000,
                   help="trials PER CELL, a cell being one controller x noise x loss x placement (default "
                   "1000; the defaults' 54 cells at 1000 trials run 54,000 trials)")
    p.add_argument("--noise-mm", default="0,1,2", help="height noise std values [mm] (default 0,1,2)")
    p.add_argument("--loss", default="0,0.1,0.3", help="packet loss probabilities (default 0,0.1,0.3)")
    p.add_argument("--placement", default="nominal,wide", help="start placements (default nominal,wide)")
    p.add_argument("--seed", type=SEED, default=1, help="seed of the trials (default 1)")
    p.add_argument("--workers", type=WORKERS, default=0, help="processes (default: one per core)")
    p.add_argument("--preset", default="paper-sim", help="parameter preset (default paper-sim)")
    p.add_argument("--scenario", metavar="NAME|FILE",
                   help="the trials of this scenario (built-in name or TOML file) instead of the balance "
                   "study: its obstacles, [[trajectory]] (then tracking errors and each waypoint's time "
                   "over the oracle's in the table and JSON), start tilt and duration, from random starts "
                   "(tilt direction and spreads per --placement)")
    p.add_argument("--tilt-deg", type=TILT_DEG, default=None, help="start tilt [deg], in [0, 45] (default 10)")
    p.add_argument("--horizon-s", type=DURATION_S, default=None,
                   help="time per trial [s], in [0.001, 3600] (default 15; with --scenario its duration)")
    p.add_argument("--push-cm", type=float, default=0.0,
                   help="disturbance: push two agents this far mid-run (0: none; the lab test: 5)")
    p.add_argument("--push-at-s", type=float, default=5.0, help="when the push comes [s]")
    add_param_flag(p)
    p.add_argument("--json", default="out/compare.json",
                   help="the report, every cell's figures (default: out/compare.json)")
    p.add_argument("--trials-json", help="also write every trial's summary here")
    p.add_argument("--wide", action="store_true",
                   help="print every column (also the stays-below ratio, collisions, Fig. 10 violations, "
                   "node error, travel); default: the times and the ratios to the oracle")
    p.add_argument("--plot", nargs="?", const="", metavar="PNG",
                   help="also draw the grid: median time against noise and loss per controller, the "
                   "oracle's line in black (default PNG: next to --json)")
    add_world_flag(p)
    add_study_flags(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def add_world_flag(p):
    """--world for the studies (pack montecarlo, compare, courses): runner.run's world."""
    p.add_argument("--world", choices=runner.WORLDS, default="kinematic",
                   help="kinematic (default): the 6-PPSS kinematics; mujoco: MuJoCo's physics of the pack "
                   "(masses, force-limited drives; needs the physics extra), the same seeds")


# ---- pack courses ---------------------------------------------------------------------------
def add_courses(p):
    p.add_argument("--controllers", default="toggle",
                   help="comma-separated controller names (default: toggle; known: %s)"
                   % ", ".join(courses.controller_names()))
    p.add_argument("--courses", type=TRIALS, default=20, help="number of courses (default: 20)")
    p.add_argument("--seed", type=SEED, default=1)
    p.add_argument("--workers", type=WORKERS, default=0, help="processes (default: one per core)")
    p.add_argument("--json", default="out/courses.json", help="the report (default: out/courses.json)")
    p.add_argument("--export", metavar="DIR", help="also write every course as a scenario TOML here "
                   "(for pack sim --scenario DIR/course-NN-family.toml)")
    p.add_argument("--limit-s", type=float, help="cap every course's time limit [s] (a quick look; "
                   "runs that need longer fail on time)")
    p.add_argument("--route", default="planned", choices=ROUTES,
                   help="planned (default): the robots head along a route round the obstacles too wide to "
                   "pass under the load; straight: at the goal itself (the paper's fields alone)")
    add_param_flag(p)
    add_world_flag(p)
    add_study_flags(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def do_courses(args):
    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    if not names:
        raise PackError("--controllers: empty list")
    known = courses.controller_names()
    bad = [c for c in names if c not in known]
    if bad and bad[0] in runner.controller_names():  # a host-only oracle
        from sim_harness.oracle import LEVELS_ONLY
        raise PackError("--controllers: %r %s: not for courses (courses run: %s)"
                        % (bad[0], LEVELS_ONLY, ", ".join(known)))
    if bad:
        raise PackError("--controllers: unknown controller %r (known: %s)" % (bad[0], ", ".join(known)))
    if args.limit_s is not None and not args.limit_s > 0:
        raise PackError("--limit-s must be positive")
    out_file(args.json)  # the output paths before the run: a bad one costs no time
    d = out_dir(args.export) if args.export else None
    params = dict(args.param)
    with study_run(args, args.json) as (engine, journal):
        rep = courses.run_benchmark(names, args.courses, args.seed, workers=args.workers or None,
                                    progress=not args.quiet, limit_s=args.limit_s, route=args.route,
                                    params=params, engine=engine, journal=journal, world=args.world)
    write_json(args.json, rep)
    print("%s world" % rep["world"])
    print(courses.table(rep))
    for line in explain_all(f for r in rep["runs"] for f in r["reasons"]):
        print("  why: " + line)
    wrote = [args.json]
    if d is not None:
        try:
            for c in courses.generate(args.courses, args.seed, gains=params):
                c.scenario.route = args.route
                (d / (c.name + ".toml")).write_text(courses.to_toml(c))
        except OSError as e:
            raise write_error(e, d) from None
        wrote.append(str(d))
    print("wrote %s" % ", ".join(wrote))
    return 0


# ---- pack figures ---------------------------------------------------------------------------
def add_figures(p):
    p.add_argument("--out", default="out/figures", help="folder for the PNGs and figures.json")
    p.add_argument("--trials", type=int, default=200, help="Monte-Carlo trials per controller (Fig. 9)")
    p.add_argument("--seed", type=int, default=1, help="seed of the Fig. 9 studies")
    p.add_argument("--workers", type=int, default=0, help="processes for Fig. 9 (default: one per core)")
    p.add_argument("--only", action="append", choices=paper.FIGURES, help="just this figure (repeatable)")
    add_study_flags(p)
    p.add_argument("--quiet", action="store_true", help="no progress output")


def do_figures(args):
    if args.trials < 1 or args.workers < 0:
        raise PackError("--trials must be at least 1 and --workers at least 0")
    log = None if args.quiet else print
    try:
        out_dir(args.out)
        with study_run(args, pathlib.Path(args.out) / "fig9.json") as (engine, journal):
            n = paper.generate(args.out, trials=args.trials, seed=args.seed, workers=args.workers or None,
                               only=args.only, progress=not args.quiet, log=log, engine=engine, journal=journal)
    except OSError as e:
        raise PackError("%s: cannot write (%s)" % (e.filename or args.out, e.strerror or e)) from None
    if log:
        for line in paper.headline(n):
            print(line)
        print("wrote %s" % (pathlib.Path(args.out) / "figures.json"))
    return 0
