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
from sim_harness.metrics import TILT_BOUND_DEG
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
    """One trial: (cell, controller, scenario, seed, k, push_cm, push_at_s) -> (cell, controller,
    k, summary dict)."""
    cell, name, sc, seed, k, push_cm, push_at_s = args
    ts = montecarlo.trial_seed(seed, k)
    hook = None
    if push_cm > 0.0:
        hook = Push(random.Random(ts ^ 0x5EED), push_at_s, push_cm / 100.0, sc.geometry)
    r = runner.run(sc, controller=name, record=False, seed=ts, on_tick=hook)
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
                workers=None, preset="paper-sim", tilt_deg=10.0, horizon_s=15.0, push_cm=0.0,
                push_at_s=5.0, progress=True, keep_trials=False, params=None):
    """Run the grid noise x loss x placement x controllers, `trials` seeded trials per cell.
    params: controller parameters over the defaults ({"trim_tau": 0.08}), for every controller
    that takes them. Returns the report dict (JSON-ready); with keep_trials,
    report["trials_detail"] holds every trial's summary per cell and controller."""
    known = runner.controller_names()
    for c in controllers:
        if c not in known:
            raise ValueError("unknown controller %r (known: %s)" % (c, ", ".join(known)))
    for p in placements:
        if p not in PLACEMENTS:
            raise ValueError("unknown placement %r (known: %s)" % (p, ", ".join(PLACEMENTS)))
    if trials < 1:
        raise ValueError("trials must be at least 1")
    if push_cm > 0.0 and not 0.0 < push_at_s < horizon_s:
        raise ValueError("the push (at %g s) must come within the horizon (%g s)" % (push_at_s, horizon_s))
    cells = []
    for nz in noise_mm:
        for ls in loss:
            for pl in placements:
                sc = montecarlo.study_scenario(preset=preset, tilt_deg=tilt_deg, horizon_s=horizon_s,
                                               noise_height_m=nz / 1000.0, loss=ls, seed=seed,
                                               placement=pl)
                sc.gains.update(params or {})
                cells.append((nz, ls, pl, sc))
    jobs = [(ci, name, cells[ci][3], seed, k, push_cm, push_at_s)
            for ci in range(len(cells)) for name in controllers for k in range(trials)]
    workers = workers or os.cpu_count() or 1
    results = {}
    t0 = time.perf_counter()
    chunk = max(1, min(64, len(jobs) // (workers * 16)))
    for ci, name, k, s in parallel.imap(trial, jobs, workers, progress, desc="compare", chunksize=chunk):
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
            row = {"noise_mm": nz, "loss": ls, "placement": pl, "controller": name}
            row.update(f)
            rows.append(row)
            if keep_trials:
                detail.append({"noise_mm": nz, "loss": ls, "placement": pl, "controller": name,
                               "trials": results[(ci, name)]})
    rep = {
        "controllers": list(controllers),
        "trials": trials,
        "seed": seed,
        "preset": preset,
        "tilt_deg": tilt_deg,
        "horizon_s": horizon_s,
        "rate_hz": cells[0][3].rate_hz,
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
    if keep_trials:
        rep["trials_detail"] = detail
    return rep


def _f(v, fmt="%.2f"):
    return "-" if v is None else fmt % v


def table(rep):
    """The report as one fixed-width text table."""
    push = rep.get("push_cm", 0.0) > 0.0
    w = max([8] + [len(c) for c in rep["controllers"]])  # every name whole: two may share 8 letters
    head = ("%5s %5s %-8s %-*s %7s %6s %6s %6s %6s %6s %-9s %6s %-9s %6s %5s %5s %7s %7s" % (
        "noise", "loss", "place", w, "control", "success", "b.med", "b.p95", "s.med", "s.p95",
        "xo.b", "xo.b.95%", "xo.x", "xo.x.95%", "xo.s", "coll", "compr", "err.mm", "trav.m"))
    if push:
        head += " %6s %6s %5s" % ("rec.md", "rec.95", "norec")
    lines = [head]
    for r in rep["cells"]:
        b, s = r["below_2deg_s"], r["stays_below_s"]
        ci = r.get("ratio_below_to_oracle_ci95")
        cx = r.get("ratio_crossed_to_oracle_ci95")
        line = ("%5g %5g %-8s %-*s %6.1f%% %6s %6s %6s %6s %6s %-9s %6s %-9s %6s %5d %5d %7s %7s" % (
            r["noise_mm"], r["loss"], r["placement"][:8], w, r["controller"], 100.0 * r["success_rate"],
            _f(b["median"]), _f(b["p95"]), _f(s["median"]), _f(s["p95"]),
            _f(r["ratio_below_to_oracle"]), "-" if ci is None else "%.2f-%.2f" % tuple(ci),
            _f(r.get("ratio_crossed_to_oracle"), "%.3f"), "-" if cx is None else "%.2f-%.2f" % tuple(cx),
            _f(r["ratio_stays_to_oracle"]), r["collisions"],
            r["compression_violation_trials"], _f(r["node_error_end_mm"]["median"], "%.1f"),
            _f(r["travel_m"]["median"], "%.3f")))
        if push:
            rc = r.get("recovery_s", {})
            line += " %6s %6s %5d" % (_f(rc.get("median")), _f(rc.get("p95")), r.get("not_recovered", 0))
        lines.append(line)
    if "oracle" not in rep["controllers"]:
        lines.append("no ratios: `oracle` is not among --controllers (the ratios are to it)")
    lines.append("b: time to below %g deg [s], the first tick below (-: the median or p95 trial never got "
                 "there); s: time after which it stays "
                 "below [s]; xo: median over the oracle's (xo.b.95%%: its 95%% interval, paired "
                 "bootstrap over the trials; xo.x: of the times the tilt crossed the bound, "
                 "interpolated between the ticks, free of their steps); "
                 "coll / compr: trials with a collision / a Fig. 10 violation; err.mm: "
                 "median node height error at the end; trav.m: median of the farthest-travelling agent"
                 % rep["tilt_bound_deg"] + ("; rec: recovery after the %g cm push at %g s [s], "
                                            "norec: never stayed below again" % (rep["push_cm"], rep["push_at_s"])
                                            if push else ""))
    return "\n".join(lines)
