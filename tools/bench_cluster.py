"""Dask's cost over the built-in pool: one `compare` grid (3 noise x 3 loss x 2 placements x 3
controllers) run on the built-in pool and on a LocalCluster, with the same worker count and a
results file each (as `pack compare` writes), checked to give the same report.

    .venv/bin/python tools/bench_cluster.py                  # 10,000 trials, 2 workers
    .venv/bin/python tools/bench_cluster.py --trials 1000

Prints both wall times (the study itself; the LocalCluster's start apart), Dask's overhead over
the pool in per cent and in milliseconds per trial."""

import argparse
import json
import math
import os
import pathlib
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from sim_harness.studies import cluster, compare, parallel  # noqa: E402

GRID = dict(controllers=["toggle", "trim", "oracle"], noise_mm=(0.0, 1.0, 2.0), loss=(0.0, 0.1, 0.3),
            placements=("nominal", "wide"))
VOLATILE = ("wall_s", "engine", "address", "workers")


def run(trials_per_cell, workers, engine, path, seed):
    with parallel.Journal(path) as journal:
        rep = compare.run_compare(trials=trials_per_cell, seed=seed, workers=workers, progress=False,
                                  engine=engine, journal=journal, **GRID)
    return rep


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10000, help="trials in all (default 10000)")
    ap.add_argument("--workers", type=int, default=2, help="pool processes and LocalCluster workers (default 2)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--dask-first", action="store_true", help="run on Dask first (the order's own effect)")
    a = ap.parse_args(argv)
    cells = len(GRID["controllers"]) * len(GRID["noise_mm"]) * len(GRID["loss"]) * len(GRID["placements"])
    per_cell = max(1, math.ceil(a.trials / cells))
    n = per_cell * cells
    print("compare: %d trials (%d per cell, %d cells x controllers), %d workers, %d cores"
          % (n, per_cell, cells, a.workers, os.cpu_count() or 1))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        for which in (("dask", "pool") if a.dask_first else ("pool", "dask")):
            if which == "pool":
                pool = run(per_cell, a.workers, None, tmp / "pool.jsonl", a.seed)
                print("built-in pool:   %7.1f s wall, %.2f ms per trial" % (pool["wall_s"], 1000 * pool["wall_s"] / n))
                continue
            t0 = time.perf_counter()
            with cluster.connect("local:%d" % a.workers) as engine:
                started = time.perf_counter() - t0
                dask = run(per_cell, None, engine, tmp / "dask.jsonl", a.seed)
            print("dask local:%d:   %7.1f s wall, %.2f ms per trial (+ %.1f s to start the LocalCluster)"
                  % (a.workers, dask["wall_s"], 1000 * dask["wall_s"] / n, started))
    same = all(json.dumps({k: v for k, v in r.items() if k not in VOLATILE}, sort_keys=True)
               == json.dumps({k: v for k, v in pool.items() if k not in VOLATILE}, sort_keys=True)
               for r in (dask,))
    over = dask["wall_s"] - pool["wall_s"]
    print("dask over the pool: %+.1f %% (%+.3f ms per trial; %+.1f %% counting its start); same report: %s"
          % (100 * over / pool["wall_s"], 1000 * over / n, 100 * (over + started) / pool["wall_s"],
             "yes" if same else "NO"))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
