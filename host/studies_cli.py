"""`pack compare`: the handler pair host/cli.py wires into its COMMANDS table:

    "compare": (do_compare, add_compare, "identical seeded trials for several controllers: one table"),
"""

import json
import pathlib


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
    from host.cli import PackError, out_file, write_error
    from shared_algo.params import PRESETS
    from sim_harness import compare, runner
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
    if args.push_cm < 0.0 or (args.push_cm > 0.0 and not 0.0 < args.push_at_s < args.horizon_s):
        raise PackError("--push-cm must be >= 0 and --push-at-s inside the horizon")
    path = out_file(args.json)  # before the run: a bad path costs no time
    if args.trials_json:
        out_file(args.trials_json)
    try:
        rep = compare.run_compare(controllers, args.trials, noise_mm=noise, loss=loss,
                                  placements=placements, seed=args.seed, workers=args.workers or None,
                                  preset=args.preset, tilt_deg=args.tilt_deg, horizon_s=args.horizon_s,
                                  push_cm=args.push_cm, push_at_s=args.push_at_s,
                                  progress=not args.quiet, keep_trials=bool(args.trials_json),
                                  params=dict(args.param))
    except ValueError as e:
        raise PackError(str(e)) from None
    detail = rep.pop("trials_detail", None)
    try:
        path.write_text(json.dumps(rep, indent=2, default=float) + "\n")
        if detail is not None:
            pathlib.Path(args.trials_json).write_text(json.dumps(detail, default=float) + "\n")
    except OSError as e:
        raise write_error(e, path) from None
    print("%d trials per cell, seed %d, %s, %.0f deg tilt, %.0f s horizon; %.1f s wall on %d workers"
          % (rep["trials"], rep["seed"], rep["preset"], rep["tilt_deg"], rep["horizon_s"], rep["wall_s"],
             rep["workers"]))
    print(compare.table(rep))
    print("wrote %s%s" % (path, ", " + args.trials_json if detail is not None else ""))
    return 0


def add_compare(p):
    from host.cli import DURATION_S, SEED, TILT_DEG, TRIALS, WORKERS, add_param_flag
    p.add_argument("--controllers", default="toggle,trim,oracle",
                   help="comma-separated controller names (default: toggle,trim,oracle)")
    p.add_argument("--trials", type=TRIALS, default=1000, help="trials per cell (default 1000)")
    p.add_argument("--noise-mm", default="0,1,2", help="height noise std values [mm] (default 0,1,2)")
    p.add_argument("--loss", default="0,0.1,0.3", help="packet loss probabilities (default 0,0.1,0.3)")
    p.add_argument("--placement", default="nominal,wide", help="start placements (default nominal,wide)")
    p.add_argument("--seed", type=SEED, default=1, help="seed of the trials (default 1)")
    p.add_argument("--workers", type=WORKERS, default=0, help="processes (default: one per core)")
    p.add_argument("--preset", default="paper-sim", help="parameter preset (default paper-sim)")
    p.add_argument("--tilt-deg", type=TILT_DEG, default=10.0, help="start tilt [deg], in [0, 45] (default 10)")
    p.add_argument("--horizon-s", type=DURATION_S, default=15.0,
                   help="time per trial [s], in [0.001, 3600] (default 15)")
    p.add_argument("--push-cm", type=float, default=0.0,
                   help="disturbance: push two agents this far mid-run (0: none; the lab test: 5)")
    p.add_argument("--push-at-s", type=float, default=5.0, help="when the push comes [s]")
    add_param_flag(p)
    p.add_argument("--json", default="out/compare.json")
    p.add_argument("--trials-json", help="also write every trial's summary here")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
