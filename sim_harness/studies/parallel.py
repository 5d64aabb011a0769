"""Seeded studies in parallel: `imap(fn, jobs, workers)` runs fn over jobs in forked worker
processes (in this process for one worker) and yields the results as they finish, with a
progress bar. Each job carries its own seed, so results do not depend on the worker count.

engine: another engine to run the jobs on instead of the built-in pool (cluster.Dask: a Dask
cluster), which has .imap(fn, jobs, chunksize) and .describe(). journal: a Journal's study
(Journal(path).study(tag)) and key(job) a JSON-able name of the job within it: every result is
appended to the journal's file as a JSON line as it finishes, and the jobs already there (from a
run that was interrupted, Journal(path, resume=True)) are not run again but yielded from it. With
a journal every result is yielded as read back from its JSON line, so a resumed study and one
that ran through see the very same values."""

import functools
import json
import multiprocessing
import pathlib


class ResumeError(ValueError):
    """A results file that cannot be resumed from; one line naming the file."""


class Journal:
    """A study's results file: one JSON line per finished job, {"study", "key", "result"}. resume:
    read the lines already there (a line torn by a kill is dropped) and append to the file;
    otherwise start it empty."""

    def __init__(self, path, resume=False):
        self.path = pathlib.Path(path)
        self.done = {}
        if resume:
            try:
                data = self.path.read_bytes()
            except OSError as e:
                raise ResumeError("%s: cannot read the results file (%s)" % (self.path, e.strerror)) from None
            whole = data[:data.rfind(b"\n") + 1]  # a kill may leave half a line at the end
            for n, line in enumerate(whole.splitlines(), 1):
                try:
                    rec = json.loads(line)
                    self.done[(rec["study"], json.dumps(rec["key"]))] = rec["result"]
                except (ValueError, KeyError, TypeError):
                    raise ResumeError("%s: line %d is not a results line of a study" % (self.path, n)) from None
            if len(whole) != len(data):
                with open(self.path, "r+b") as f:
                    f.truncate(len(whole))
        self.file = open(self.path, "a" if resume else "w")

    def study(self, tag):
        return _Study(self, tag)

    def close(self):
        self.file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _Study:
    def __init__(self, journal, tag):
        self.journal = journal
        self.tag = tag

    def get(self, key):
        """(True, result) of a job already in the file, else (False, None)."""
        k = (self.tag, json.dumps(key))
        return (True, self.journal.done[k]) if k in self.journal.done else (False, None)

    def put(self, key, result):
        """Append a finished job (once); returns the result as read back from its line."""
        k = (self.tag, json.dumps(key))
        if k in self.journal.done:
            return None
        line = json.dumps({"study": self.tag, "key": key, "result": result}, default=float)
        self.journal.file.write(line + "\n")
        self.journal.file.flush()
        self.journal.done[k] = back = json.loads(line)["result"]
        return back


def describe(engine, workers):
    """The engine fields of a study's report."""
    if engine is not None:
        return engine.describe()
    return {"engine": "pool", "address": None, "workers": workers}


def _indexed(fn, item):
    i, job = item
    return i, fn(job)


def imap(fn, jobs, workers, progress=False, desc="", unit="trial", chunksize=None, engine=None,
         journal=None, key=None):
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(jobs), unit=unit, desc=desc)
    todo = list(enumerate(jobs))
    if journal is not None:
        todo = []
        for i, job in enumerate(jobs):
            there, out = journal.get(key(job))
            if not there:
                todo.append((i, job))
                continue
            yield out
            if bar is not None:
                bar.update(1)
    pool = None
    run = functools.partial(_indexed, fn)
    if not todo:
        it = iter(())
    elif engine is not None:
        it = engine.imap(run, todo, chunksize=chunksize)
    elif workers == 1:
        it = map(run, todo)
    else:
        pool = multiprocessing.get_context("fork").Pool(workers)
        it = pool.imap_unordered(run, todo, chunksize=chunksize or max(1, len(todo) // (workers * 16)))
    finished = False
    try:
        for i, out in it:
            if journal is not None:
                out = journal.put(key(jobs[i]), out)
                if out is None:  # run twice (a lost worker's task run again): taken once
                    continue
            yield out
            if bar is not None:
                bar.update(1)
        finished = True
    finally:
        if pool is not None:
            if finished:
                pool.close()
            else:  # Ctrl-C, an error: the trials not yet run are not run
                pool.terminate()
            pool.join()
        if bar is not None:
            bar.close()
