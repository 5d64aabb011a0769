"""`pack compare`: identical seeded re-balancing trials for several controllers over a grid of
height noise, packet loss and placement, in parallel processes, summed up in one table.

Trial k of every cell uses the seed montecarlo.trial_seed(seed, k): the same start (for the
same placement), the same headings, the same noise and loss draws for every controller (the
runner draws the noise generator identically for the host-only oracle too). A cell's figures:
success rate; median and p95 of the time to first get below 2 degrees and of the time after
which the tilt stays below; each median over the oracle's in the same cell; trials with a
collision and with a compression-rule (Fig. 10) violation; node height error at the end of the
run (once settled); the largest distance one agent travelled.

Disturbance (push_cm > 0): at push_at_s two agents of different nodes (drawn per trial) are
pushed push_cm along their radial line (towards or away from their node's floor projection,
drawn per trial; the other way if that would overlap another agent or cross the Fig. 10 line),
the paper's lab test of Sec. VI.B; recovery is the time from the push until the tilt is, and
stays, below 2 degrees (and until it is first below again).
"""

import math
import os
import random
import statistics
import time

from shared_algo.params import side_of
from sim_harness.studies import montecarlo, parallel
from sim_harness import runner
from sim_harness.metrics import TILT_BOUND_DEG, physics_report, trajectory_report
from sim_harness.placement import PLACEMENTS

PUSH_CLEARANCE_M = 0.02  # a push leaves at least this between footprints [m]


class Push:
    """on_tick hook: pushes two agents once, at the first tick at or after at_s, and records the
    tilt after it. rng draws the agents and the directions (the same for every controller)."""

    def __init__(self, rng, at_s, dist_m, geometry):
        self.at_s = at_s
        self.dist = dist_m
        self.radius = geometry["agent_radius_m"]
        a = rng.randrange(6)
        b = rng.choice([i for i in range(6) if i >> 1 != a >> 1])
        self.agents = (a, b)
        self.signs = (rng.choice((-1, 1)), rng.choice((-1, 1)))
        self.t_push = None
        self.moved = []          # (agent, sign) actually applied
        self.frac = 1.0          # share of the push the load could follow
        self.first_below = None  # first time below the bound after the push [s]
        self.last_above = None   # last time at or above it after the push [s]
        self.t_end = None

    def _ok(self, pack, ax, ay, i, x, y):
        # ax, ay: the agents as pushed so far (so the two pushed agents keep apart too)
        for k in range(6):
            if k != i and math.hypot(ax[k] - x, ay[k] - y) - 2 * self.radius < PUSH_CLEARANCE_M:
                return False
        cx = sum(pack.nx) / 3.0
        cy = sum(pack.ny) / 3.0
        j = i >> 1
        ux = pack.nx[j] - cx
        uy = pack.ny[j] - cy
        return side_of(i) * (ux * (y - cy) - uy * (x - cx)) > 0.0

    def __call__(self, t, pack):
        if self.t_push is None:
            if t + 1e-9 < self.at_s:
                return
            ax, ay = pack.ax[:], pack.ay[:]
            for i, sign in zip(self.agents, self.signs):
                j = i >> 1
                dx = pack.nx[j] - ax[i]
                dy = pack.ny[j] - ay[i]
                d = math.hypot(dx, dy)
                for s in (sign, -sign):
                    x = ax[i] + s * self.dist * dx / d
                    y = ay[i] + s * self.dist * dy / d
                    if self._ok(pack, ax, ay, i, x, y):
                        ax[i], ay[i] = x, y
                        self.moved.append((i, s))
                        break
            self.frac = pack.move_agents(ax, ay)
            self.t_push = t
            return
        self.t_end = t
        if pack.tilt_deg() < TILT_BOUND_DEG:
            if self.first_below is None:
                self.first_below = t
        else:
            self.last_above = t

    def summary(self, dt):
        if self.t_push is None:
            return {"push_applied": False}
        if self.last_above is None:
            stays = 0.0
        elif self.t_end is not None and self.last_above >= self.t_end:
            stays = None
        else:
            stays = round(self.last_above + dt - self.t_push, 9)  # whole ticks, without float dust
        first = None if self.first_below is None else round(self.first_below - self.t_push, 9)
        if self.last_above is None:
            first = 0.0
        return {"push_applied": True, "push_t_s": self.t_push, "pushed": self.moved,
                "push_frac": self.frac, "recovery_s": stays, "first_recovery_s": first}


def trial(args):
    """One trial: (cell, controller, scenario, seed, k, push_cm, push_at_s[, world]) -> (cell,
    controller, k, summary dict). world: runner.run's ("kinematic" when absent)."""
    cell, name, sc, seed, k, push_cm, push_at_s = args[:7]
    world = args[7] if len(args) > 7 else "kinematic"
    ts = montecarlo.trial_seed(seed, k)
    hook = None
    if push_cm > 0.0:
        hook = Push(random.Random(ts ^ 0x5EED), push_at_s, push_cm / 100.0, sc.geometry)
    r = runner.run(sc, controller=name, record=False, seed=ts, on_tick=hook, world=world)
    s = r.metrics.summary()
    s["trial"] = k
    if hook is not None:
        s.update(hook.summary(1.0 / sc.rate_hz))
    return cell, name, k, s


def _time_stats(values):
    """montecarlo.stats for a time to get somewhere, where None (it never got there) counts as later
    than every time: a median or p95 that falls on such a trial is None, not the median of the
    trials that made it. n: how many got there."""
    v = sorted(math.inf if x is None else x for x in values)
    if not v:
        return {"median": None, "p95": None, "max": None, "n": 0}
    p95 = v[min(len(v) - 1, int(math.ceil(0.95 * len(v))) - 1)]
    figs = (statistics.median(v), p95, v[-1])
    return dict(zip(("median", "p95", "max"), (None if math.isinf(x) else x for x in figs)),
                n=sum(1 for x in v if not math.isinf(x)))


def cell_figures(results):
    """The figures of one controller in one cell, from its per-trial summaries."""
    n = len(results)
    failures = {}
    for s in results:
        for f in s["failures"]:
            failures[f] = failures.get(f, 0) + 1
    out = {
        "trials": n,
        "success_rate": sum(1 for s in results if s["success"]) / n,
        "failures": failures,
        "below_2deg_s": _time_stats(s["first_below_2deg_s"] for s in results),
        "crossed_2deg_s": _time_stats(s["crossed_2deg_s"] for s in results),
        "stays_below_s": _time_stats(s["settle_s"] for s in results),
        "collisions": sum(1 for s in results if "collision" in s["failures"]),
        "compression_violation_trials": sum(1 for s in results if s["compression_violations"]),
        "compression_violations": sum(s["compression_violations"] for s in results),
        "node_error_end_mm": montecarlo.stats(1000.0 * s["node_height_error_m"] for s in results),
        "travel_m": montecarlo.stats(s["travel_m"] for s in results),
        "flips": statistics.mean(s["toggle_flips"] for s in results),
        "physics": physics_report(results),  # rod forces, tipping and sliding (statics)
        "trajectory": trajectory_report(results),  # tracking errors, time to each waypoint (or None)
    }
    if results and "push_applied" in results[0]:
        out["recovery_s"] = _time_stats(s.get("recovery_s") for s in results)
        out["first_recovery_s"] = _time_stats(s.get("first_recovery_s") for s in results)
        out["not_recovered"] = sum(1 for s in results if s.get("push_applied") and s.get("recovery_s") is None)
    return out


def _ratio(a, b):
    return None if a is None or b is None or b <= 0.0 else a / b


BOOTSTRAP = 2000  # resamples of the ratio's confidence interval


def ratio_ci95(mine, ref, seed):
    """95% confidence interval of median(mine) / median(ref) over paired trials (mine[k] and
    ref[k] are trial k of two controllers; None: never got there, later than any time):
    percentile bootstrap, resampling trials, both controllers with the same draw. None when a
    bound is not finite (in over 2.5 % of the resamples a median falls on a trial that never
    got there). A median of times in whole ticks moves in steps, so the interval is in steps too."""
    import numpy as np
    a = np.array([np.inf if v is None else v for v in mine], dtype=float)
    b = np.array([np.inf if v is None else v for v in ref], dtype=float)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(a), size=(BOOTSTRAP, len(a)))
    ma, mb = np.median(a[idx], axis=1), np.median(b[idx], axis=1)
    with np.errstate(all="ignore"):  # a reference that never got there: no ratio (inf)
        r = np.where(np.isinf(mb), np.inf, ma / mb)
        lo, hi = np.percentile(r, [2.5, 97.5])  # beside an inf: nan, no bound
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return None
    return [float(lo), float(hi)]


def run_compare(controllers, trials, noise_mm=(2.0,), loss=(0.1,), placements=("nominal",), seed=1,
                workers=None, preset="paper-sim", tilt_deg=10.0, horizon_s=None, push_cm=0.0,
                push_at_s=5.0, progress=True, keep_trials=False, params=None, engine=None, journal=None,
                world="kinematic", scenario=None):
    """Run the grid noise x loss x placement x controllers, `trials` seeded trials per cell.
    params: controller parameters over the defaults ({"trim_tau": 0.08}), for every controller
    that takes them. Returns the report dict (JSON-ready); with keep_trials,
    report["trials_detail"] holds every trial's summary per cell and controller. engine: a cluster
    engine instead of the built-in pool; journal: a parallel.Journal (every trial appended to it
    as it finishes, those already there not run again). world: runner.run's ("kinematic" or
    "mujoco"): the same seeds, starts, noise, loss and pushes in either. scenario: a Scenario
    (sim_harness.scenario.load) whose trials these are instead of the balance study's: its
    obstacles, [[trajectory]] and start tilt, random starts (tilt direction and spreads drawn per
    trial from `placements`), its duration unless horizon_s is given (tilt_deg is then unused);
    with a trajectory each cell also has the tracking figures (metrics.trajectory_report) and
    each waypoint's median time over the oracle's."""
    if world not in runner.WORLDS:
        raise ValueError("world: %r (known: %s)" % (world, ", ".join(runner.WORLDS)))
    known = runner.controller_names()
    for c in controllers:
        if c not in known:
            raise ValueError("unknown controller %r (known: %s)" % (c, ", ".join(known)))
    for p in placements:
        if p not in PLACEMENTS:
            raise ValueError("unknown placement %r (known: %s)" % (p, ", ".join(PLACEMENTS)))
    if trials < 1:
        raise ValueError("trials must be at least 1")
    if horizon_s is None:  # the balance study's 15 s, or the scenario's own duration
        horizon_s = 15.0 if scenario is None else scenario.duration_s
    if push_cm > 0.0 and not 0.0 < push_at_s < horizon_s:
        raise ValueError("the push (at %g s) must come within the horizon (%g s)" % (push_at_s, horizon_s))
    cells = []
    for nz in noise_mm:
        for ls in loss:
            for pl in placements:
                if scenario is None:
                    sc = montecarlo.study_scenario(preset=preset, tilt_deg=tilt_deg, horizon_s=horizon_s,
                                                   noise_height_m=nz / 1000.0, loss=ls, seed=seed,
                                                   placement=pl)
                else:
                    sc = scenario_cell(scenario, pl, nz / 1000.0, ls, seed, horizon_s)
                sc.gains.update(params or {})
                cells.append((nz, ls, pl, sc))
    extra = () if world == "kinematic" else (world,)  # kinematic: the jobs and tag as before
    jobs = [(ci, name, cells[ci][3], seed, k, push_cm, push_at_s) + extra
            for ci in range(len(cells)) for name in controllers for k in range(trials)]
    workers = engine.workers if engine is not None else (workers or os.cpu_count() or 1)
    results = {}
    study = None if journal is None else journal.study(montecarlo.study_tag(
        "compare", [c[3] for c in cells], seed, push_cm, push_at_s, *extra))
    t0 = time.perf_counter()
    chunk = max(1, min(64, len(jobs) // (workers * 16)))
    for ci, name, k, s in parallel.imap(trial, jobs, workers, progress, desc="compare", chunksize=chunk,
                                        engine=engine, journal=study, key=lambda job: job[:2] + job[4:5]):
        results.setdefault((ci, name), [None] * trials)[k] = s
    wall = time.perf_counter() - t0
    rows = []
    detail = []
    for ci, (nz, ls, pl, sc) in enumerate(cells):
        figs = {name: cell_figures(results[(ci, name)]) for name in controllers}
        ref = figs.get("oracle")
        for name in controllers:
            f = figs[name]
            f["ratio_below_to_oracle"] = None if ref is None else _ratio(
                f["below_2deg_s"]["median"], ref["below_2deg_s"]["median"])
            f["ratio_below_to_oracle_ci95"] = None if ref is None else ratio_ci95(
                [t["first_below_2deg_s"] for t in results[(ci, name)]],
                [t["first_below_2deg_s"] for t in results[(ci, "oracle")]], seed)
            f["ratio_crossed_to_oracle"] = None if ref is None else _ratio(
                f["crossed_2deg_s"]["median"], ref["crossed_2deg_s"]["median"])
            f["ratio_crossed_to_oracle_ci95"] = None if ref is None else ratio_ci95(
                [t["crossed_2deg_s"] for t in results[(ci, name)]],
                [t["crossed_2deg_s"] for t in results[(ci, "oracle")]], seed)
            f["ratio_stays_to_oracle"] = None if ref is None else _ratio(
                f["stays_below_s"]["median"], ref["stays_below_s"]["median"])
            if f["trajectory"] is not None:  # each waypoint's median time over the oracle's
                f["ratio_waypoint_time_to_oracle"] = None if ref is None else [
                    _ratio(a["median"], b["median"])
                    for a, b in zip(f["trajectory"]["waypoint_time_s"], ref["trajectory"]["waypoint_time_s"])]
            row = {"noise_mm": nz, "loss": ls, "placement": pl, "controller": name}
            row.update(f)
            rows.append(row)
            if keep_trials:
                detail.append({"noise_mm": nz, "loss": ls, "placement": pl, "controller": name,
                               "trials": results[(ci, name)]})
    rep = {
        "scenario": None if scenario is None else scenario.name,
        "controllers": list(controllers),
        "trials": trials,
        "seed": seed,
        "preset": preset,
        "tilt_deg": cells[0][3].tilt_deg,
        "horizon_s": cells[0][3].duration_s,
        "rate_hz": cells[0][3].rate_hz,
        "world": world,
        "noise_mm": list(noise_mm),
        "loss": list(loss),
        "placements": {p: {"spread_deg": PLACEMENTS[p][0], "jitter_deg": PLACEMENTS[p][1]} for p in placements},
        "params": dict(params or {}),
        "push_cm": push_cm,
        "push_at_s": push_at_s if push_cm > 0.0 else None,
        "tilt_bound_deg": TILT_BOUND_DEG,
        "workers": workers,
        "wall_s": wall,
        "cells": rows,
    }
    rep.update(parallel.describe(engine, workers))
    if keep_trials:
        rep["trials_detail"] = detail
    return rep


def scenario_cell(base, placement, noise_height_m, loss, seed, horizon_s=None):
    """The scenario of one cell of a study of `base` (a Scenario): random starts with the
    placement's spreads, this noise and loss, its own duration unless horizon_s is given."""
    import dataclasses
    spread, jitter = PLACEMENTS[placement]
    sc = dataclasses.replace(base, random_start=True, spread_deg=(spread,) * 6, spread_jitter_deg=jitter,
                             noise_height_m=noise_height_m, loss=loss, seed=seed,
                             duration_s=base.duration_s if horizon_s is None else horizon_s,
                             gains=dict(base.gains))
    sc.placement = placement
    return sc


def worst_waypoint_ratio(row):
    """The largest of a cell's waypoint time ratios to the oracle (ratio_waypoint_time_to_oracle),
    math.inf when the controller's median trial never reached a waypoint the oracle's did in a
    positive time, None when there is no ratio (no oracle, no trajectory, only holds)."""
    ratios = row.get("ratio_waypoint_time_to_oracle")
    if not ratios:
        return None
    out = None
    for k, r in enumerate(ratios):
        if r is None and row["trajectory"]["waypoint_time_s"][k]["median"] is None:
            return math.inf
        if r is not None and (out is None or r > out):
            out = r
    return out


def _worst(row):
    w = worst_waypoint_ratio(row)
    return "never" if w == math.inf else _f(w)


def _f(v, fmt="%.2f"):
    return "-" if v is None else fmt % v


HEADER_LINES = 2  # table(): a line of column groups, then the columns' names


def _ci(v):
    return "-" if v is None else "%.2f-%.2f" % tuple(v)


def table_columns(rep, wide=False):
    """The table's columns: [(group, name, cell -> text)], the group a header spanning its
    columns ("" for none). The default is what a reader compares; `wide` adds the ratio of the
    stays-below times, the safety counts, the node error and the travel."""
    b = "first below %g deg [s]" % rep["tilt_bound_deg"]
    st = "stays below %g deg [s]" % rep["tilt_bound_deg"]
    ro = "median / oracle's median"
    cols = [("", "noise mm", lambda r: "%g" % r["noise_mm"]), ("", "loss", lambda r: "%g" % r["loss"]),
            ("", "placement", lambda r: r["placement"]), ("", "controller", lambda r: r["controller"]),
            ("", "success", lambda r: "%.1f%%" % (100.0 * r["success_rate"])),
            (b, "median", lambda r: _f(r["below_2deg_s"]["median"])), (b, "p95", lambda r: _f(r["below_2deg_s"]["p95"])),
            (st, "median", lambda r: _f(r["stays_below_s"]["median"])),
            (st, "p95", lambda r: _f(r["stays_below_s"]["p95"])),
            (ro, "first below", lambda r: _f(r["ratio_below_to_oracle"])),
            (ro, "95% CI", lambda r: _ci(r.get("ratio_below_to_oracle_ci95"))),
            (ro, "crossing", lambda r: _f(r.get("ratio_crossed_to_oracle"), "%.3f")),
            (ro, "95% CI ", lambda r: _ci(r.get("ratio_crossed_to_oracle_ci95")))]
    if wide:
        cols += [(ro, "stays below", lambda r: _f(r["ratio_stays_to_oracle"])),
                 ("trials with", "collision", lambda r: "%d" % r["collisions"]),
                 ("trials with", "Fig.10", lambda r: "%d" % r["compression_violation_trials"]),
                 ("median at the end", "node err mm", lambda r: _f(r["node_error_end_mm"]["median"], "%.1f")),
                 ("median at the end", "travel m", lambda r: _f(r["travel_m"]["median"], "%.3f"))]
    if any(r.get("trajectory") for r in rep["cells"]):
        tg = "tracking: RMS over the trajectory, p95 of the trials"
        tr = lambda r, k: (r.get("trajectory") or {}).get(k, {}).get("p95")  # noqa: E731
        cols += [(tg, "tilt deg", lambda r: _f(tr(r, "rms_orientation_error_deg"))),
                 (tg, "yaw deg", lambda r: _f(tr(r, "rms_yaw_error_deg"))),
                 (tg, "height mm", lambda r: _f(tr(r, "rms_height_error_mm"), "%.1f")),
                 (tg, "waypoint time / oracle's, worst", _worst)]
    if rep.get("push_cm", 0.0) > 0.0:
        pg = "after the %g cm push at %g s" % (rep["push_cm"], rep["push_at_s"])
        cols += [(pg, "recovery med", lambda r: _f(r.get("recovery_s", {}).get("median"))),
                 (pg, "p95", lambda r: _f(r.get("recovery_s", {}).get("p95"))),
                 (pg, "never", lambda r: "%d" % r.get("not_recovered", 0))]
    return cols


def table(rep, wide=False):
    """The report as a fixed-width text table: a line of column groups (e.g. "first below 2 deg
    [s]" over its "median" and "p95"), the columns' names, one row per cell, then a note. wide:
    every column (table_columns)."""
    cols = table_columns(rep, wide)
    cells = [[f(r) for _, _, f in cols] for r in rep["cells"]]
    width = [max([len(name.strip())] + [len(row[k]) for row in cells]) for k, (_, name, _) in enumerate(cols)]
    # a group's label must fit over its columns: widen its last column if it does not
    k = 0
    while k < len(cols):
        g, end = cols[k][0], k
        while end + 1 < len(cols) and cols[end + 1][0] == g:
            end += 1
        if g:
            span = sum(width[k:end + 1]) + 2 * (end - k)
            for extra in range(len(g) + 2 - span):  # spread over the group's columns
                width[k + extra % (end - k + 1)] += 1
        k = end + 1
    left = {"placement", "controller"}
    groups, names, k = [], [], 0
    while k < len(cols):
        g, end = cols[k][0], k
        while end + 1 < len(cols) and cols[end + 1][0] == g:
            end += 1
        span = sum(width[k:end + 1]) + 2 * (end - k)
        groups.append((" %s " % g).center(span, "-") if g else " " * span)
        k = end + 1
    for k, (_, name, _) in enumerate(cols):
        names.append(name.strip().ljust(width[k]) if name in left else name.strip().rjust(width[k]))
    lines = ["  ".join(groups).rstrip(), "  ".join(names)]
    for row in cells:
        lines.append("  ".join(v.ljust(width[k]) if cols[k][1] in left else v.rjust(width[k])
                               for k, v in enumerate(row)))
    if "oracle" not in rep["controllers"]:
        lines.append("no ratios: `oracle` is not among --controllers (the ratios are to it)")
    lines.append("first below: the first tick below %g deg; stays below: from then on to the end (-: the "
                 "median or p95 trial never got there); crossing: of the interpolated times the tilt crossed "
                 "it; 95%% CI: paired bootstrap over the trials%s"
                 % (rep["tilt_bound_deg"], "" if wide else "; --wide: also collisions, Fig. 10 violations, "
                    "node error and travel"))
    return "\n".join(lines)
