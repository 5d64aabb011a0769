"""The Monte-Carlo study of Section VI.A: N seeded random trials (random tilt direction, yaw and
agent placement) of re-balancing a tilted load, in parallel processes. Trial k's seed depends
only on (seed, k), so the same seed gives the same trials on any number of workers."""

import hashlib
import math
import os
import statistics
import time

from sim_harness.studies import parallel
from sim_harness import runner
from sim_harness.metrics import physics_report, trajectory_report
from sim_harness.placement import PLACEMENTS
from sim_harness.scenario import Scenario


def trial_seed(seed, k):
    """The seed of trial k of a study seeded with `seed`."""
    return int.from_bytes(hashlib.sha256(b"%d:%d" % (seed, k)).digest()[:8], "little")


def study_scenario(preset="paper-sim", tilt_deg=10.0, horizon_s=15.0, controller="toggle",
                   rate_hz=50.0, spread_jitter_deg=15.0, spread_deg=(), noise_height_m=0.0,
                   loss=0.0, seed=1, placement=None):
    """The scenario every trial of a study shares (start drawn per trial). `placement` (a name
    in placement.PLACEMENTS: nominal, wide) sets the spread and its jitter; "nominal" draws
    exactly what the defaults draw."""
    if placement is not None:
        if placement not in PLACEMENTS:
            raise ValueError("unknown placement %r (known: %s)" % (placement, ", ".join(PLACEMENTS)))
        base, spread_jitter_deg = PLACEMENTS[placement]
        spread_deg = (base,) * 6
    sc = Scenario(name="montecarlo", preset=preset, seed=seed, tilt_deg=tilt_deg,
                    duration_s=horizon_s, rate_hz=rate_hz, random_start=True,
                    spread_jitter_deg=spread_jitter_deg, spread_deg=tuple(spread_deg),
                    noise_height_m=noise_height_m, loss=loss, controller=controller)
    sc.placement = placement or ("custom" if spread_deg else "nominal")
    return sc


def run_trial(args):
    """One trial: (k, scenario, seed[, world]) -> (k, summary dict). world: runner.run's
    ("kinematic" when absent)."""
    k, sc, seed = args[:3]
    world = args[3] if len(args) > 3 else "kinematic"
    r = runner.run(sc, record=False, seed=trial_seed(seed, k), world=world)
    s = r.metrics.summary()
    s["trial"] = k
    s["tilt_dir_deg"] = math.degrees(r.start.tilt_dir)
    return k, s


def stats(values):
    """Median, p95, max and count of the values that are not None."""
    v = sorted(x for x in values if x is not None)
    if not v:
        return {"median": None, "p95": None, "max": None, "n": 0}
    p95 = v[min(len(v) - 1, int(math.ceil(0.95 * len(v))) - 1)]
    return {"median": statistics.median(v), "p95": p95, "max": v[-1], "n": len(v)}


def study_tag(name, *what):
    """The name of a study in a results file: `name` and a hash of what defines its trials."""
    return "%s:%s" % (name, hashlib.sha256(repr(what).encode()).hexdigest()[:16])


def run_study(sc, trials, seed, workers=None, progress=True, engine=None, journal=None, world="kinematic"):
    """Run `trials` trials of scenario `sc`; returns (report dict, per-trial summaries).
    engine: a cluster engine instead of the built-in pool; journal: a parallel.Journal (every
    trial appended to it as it finishes, those already there not run again). world: runner.run's
    ("kinematic" or "mujoco"); the same seeds, starts, noise and loss in either."""
    if world not in runner.WORLDS:
        raise ValueError("world: %r (known: %s)" % (world, ", ".join(runner.WORLDS)))
    workers = engine.workers if engine is not None else (workers or os.cpu_count() or 1)
    jobs = [(k, sc, seed) if world == "kinematic" else (k, sc, seed, world) for k in range(trials)]
    results = [None] * trials
    tag = (sc, seed) if world == "kinematic" else (sc, seed, world)  # kinematic: the tag as before
    study = None if journal is None else journal.study(study_tag("montecarlo", *tag))
    t0 = time.perf_counter()
    for k, s in parallel.imap(run_trial, jobs, workers, progress, desc="%s %s" % (sc.controller, sc.preset),
                              engine=engine, journal=study, key=lambda job: job[0]):
        results[k] = s
    wall = time.perf_counter() - t0
    rep = report(sc, results, seed, workers, wall)
    rep["world"] = world
    rep.update(parallel.describe(engine, workers))
    return rep, results


def report(sc, results, seed, workers, wall):
    """The study's JSON report from per-trial summaries."""
    failures = {}
    for s in results:
        for f in s["failures"]:
            failures[f] = failures.get(f, 0) + 1
    below = [s["first_below_2deg_s"] for s in results if s["first_below_2deg_s"] is not None]
    stay = [s["settle_s"] for s in results if s["settle_s"] is not None]
    steps = len(results) * int(round(sc.duration_s * sc.rate_hz))
    return {
        "trials": len(results),
        "controller": sc.controller,
        "preset": sc.preset,
        "placement": getattr(sc, "placement", "nominal"),
        "noise_height_m": sc.noise_height_m,
        "loss": sc.loss,
        "tilt_deg": sc.tilt_deg,
        "horizon_s": sc.duration_s,
        "rate_hz": sc.rate_hz,
        "seed": seed,
        "workers": workers,
        "success_rate": sum(1 for s in results if not s["failures"]) / len(results),
        "below_2deg_rate": len(below) / len(results),
        # "first below": the first tick under 2 deg (Fig. 9); "settle" = "stays below": the time
        # after which it stays under it (the per-run summary's settle_s; docs/RESULTS.md, "Two times")
        "first_below_s": stats(below),
        "crossed_2deg_s": stats(s["crossed_2deg_s"] for s in results),  # interpolated, of those below
        "stays_below_s": stats(stay),
        "settle_s": stats(stay),  # the same as stays_below_s (until session 7: first_below_s's numbers)
        "failures": failures,
        "max_residual_m": max(s["max_residual_m"] for s in results),
        "node_jumps": sum(s["node_jumps"] for s in results),
        "collisions": failures.get("collision", 0),
        "compression_violations": sum(s["compression_violations"] for s in results),
        "final_tilt_deg": stats(s["final_tilt_deg"] for s in results),
        "physics": physics_report(results),  # rod forces, tipping and sliding (statics)
        "trajectory": trajectory_report(results),  # tracking errors, time to each waypoint (or None)
        "wall_s": wall,
        "steps": steps,
        "steps_per_s": steps / wall if wall > 0 else None,
    }
