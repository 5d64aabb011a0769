"""Seeded studies in parallel: `imap(fn, jobs, workers)` runs fn over jobs in forked worker
processes (in this process for one worker) and yields the results as they finish, with a
progress bar. Each job carries its own seed, so results do not depend on the worker count."""

import multiprocessing


def imap(fn, jobs, workers, progress=False, desc="", unit="trial", chunksize=None):
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(jobs), unit=unit, desc=desc)
    pool = None
    if workers == 1:
        it = map(fn, jobs)
    else:
        pool = multiprocessing.get_context("fork").Pool(workers)
        it = pool.imap_unordered(fn, jobs, chunksize=chunksize or max(1, len(jobs) // (workers * 16)))
    try:
        for out in it:
            yield out
            if bar is not None:
                bar.update(1)
    finally:
        if pool is not None:
            pool.close()
            pool.join()
        if bar is not None:
            bar.close()
