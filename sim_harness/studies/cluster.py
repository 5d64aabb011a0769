"""Studies on a Dask cluster: the engine behind parallel.imap when a study is given one.

    with cluster.connect("local:2") as engine:        # or "tcp://HOST:8786", a running scheduler
        rep, results = montecarlo.run_study(sc, 1000, 1, engine=engine)

Dask is imported only here, and only when an engine is made. Each task runs a batch of trials
in-process on its worker (Dask workers are daemonic: no pool of their own) under a key of its
own (identical arguments never collapse into one task). A worker lost mid-task has its tasks
run again elsewhere by the scheduler; every result is taken once, by its key. On connect every
worker must run the same robotic-pack as this process: the same version and the same sources of
shared_algo and sim_harness (a hash of them), or the engine refuses with one line saying what to
install where."""

import hashlib
import pathlib
import uuid

CONNECT_TIMEOUT_S = 10.0  # to reach the scheduler and to see its first worker


class ClusterError(RuntimeError):
    """The cluster cannot run the study (unreachable, no workers, other package); one line."""


def parse_address(text):
    """"tcp://HOST:PORT" -> ("tcp", "tcp://HOST:PORT"); "local:N" -> ("local", N). ValueError
    (one line) for anything else."""
    text = text.strip()
    if text.startswith("local:"):
        n = text[len("local:"):]
        if not n.isdigit() or int(n) < 1:
            raise ValueError("expected local:N with N >= 1 worker processes, got %r" % text)
        return "local", int(n)
    if text.startswith("tcp://"):
        host, sep, port = text[len("tcp://"):].rpartition(":")
        if sep and host and port.isdigit() and 1 <= int(port) <= 65535:
            return "tcp", "tcp://%s:%d" % (host, int(port))
    raise ValueError("expected tcp://HOST:PORT (a Dask scheduler) or local:N, got %r" % text)


def identity():
    """(robotic-pack's version, a hash of the shared_algo and sim_harness sources) of this process:
    what a worker must match. Runs on the workers too."""
    import importlib.metadata
    import shared_algo
    import sim_harness
    try:
        version = importlib.metadata.version("robotic-pack")
    except importlib.metadata.PackageNotFoundError:
        version = None
    h = hashlib.sha256()
    for pkg in (shared_algo, sim_harness):
        root = pathlib.Path(pkg.__file__).parent
        for f in sorted(root.rglob("*.py")):
            h.update(str(f.relative_to(root.parent)).encode() + b"\0" + f.read_bytes() + b"\0")
    return version, h.hexdigest()[:12]


def _batch(fn, jobs):
    """One task: fn over a batch of jobs, in this (worker) process."""
    return [fn(j) for j in jobs]


class Dask:
    """A Dask client on a scheduler at `address` ("tcp://...") or on a LocalCluster of n worker
    processes (one thread each, 127.0.0.1, no dashboard). A context manager: the LocalCluster
    and the client end with it."""

    name = "dask"

    def __init__(self, address, timeout_s=None):
        self.address = address
        self.kind, self.target = parse_address(address)
        self.timeout_s = CONNECT_TIMEOUT_S if timeout_s is None else timeout_s
        self.client = None
        self._cluster = None
        self.workers = 0

    def __enter__(self):
        if self.client is not None:
            return self
        try:
            self.start()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc):
        self.close()

    def start(self):
        try:
            import distributed
        except ImportError:
            raise ClusterError("Dask is not installed here: pip install 'robotic-pack[cluster]'") from None
        import dask
        import logging
        for name in ["distributed"] + list(logging.root.manager.loggerDict):  # a lost scheduler: our one line
            if name.startswith("distributed"):
                logging.getLogger(name).setLevel(logging.CRITICAL)
        with dask.config.set({"distributed.comm.timeouts.connect": "%ds" % max(1, int(self.timeout_s))}):
            if self.kind == "local":
                self._cluster = distributed.LocalCluster(
                    n_workers=self.target, threads_per_worker=1, processes=True, host="127.0.0.1",
                    dashboard_address=None, silence_logs=logging.ERROR,
                    # no dashboard; the scheduler's health routes on a free port of 127.0.0.1
                    scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})
                address = self._cluster.scheduler_address
            else:
                address = self.target
            try:
                self.client = distributed.Client(address, timeout=self.timeout_s, set_as_default=False)
            except (OSError, TimeoutError) as e:
                raise ClusterError("cannot reach a Dask scheduler at %s within %g s (%s)"
                                   % (self.target, self.timeout_s, str(e).splitlines()[0] if str(e) else
                                      type(e).__name__)) from None
        try:
            self.client.wait_for_workers(self.target if self.kind == "local" else 1, timeout=self.timeout_s)
        except (OSError, TimeoutError):
            raise ClusterError("the Dask scheduler at %s has no workers (waited %g s): start some with "
                               "`dask worker %s`" % (address, self.timeout_s, address)) from None
        self.check_workers()
        self.workers = sum(w.get("nthreads", 1) for w in self.client.scheduler_info()["workers"].values())

    def check_workers(self):
        try:
            self.client.get_versions(check=True)  # Python, dask, distributed, msgpack, ... alike
        except ValueError as e:
            raise ClusterError("the scheduler or a worker runs other versions of Python or Dask (%s): install "
                               "the same on every machine" % " ".join(str(e).split())[:300]) from None
        mine = identity()
        try:
            theirs = self.client.run(identity)
        except Exception as e:  # a worker that cannot even import the package
            raise ClusterError("a worker cannot run the studies (%s: %s): install robotic-pack %s with "
                               "`pip install -e '.[cluster]'` from this checkout on every worker machine"
                               % (type(e).__name__, str(e).splitlines()[0] if str(e) else "", mine[0])) from None
        for addr, got in sorted(theirs.items()):
            if tuple(got) != mine:
                raise ClusterError("worker %s runs robotic-pack %s (sources %s), this host %s (sources %s): "
                                   "install the same robotic-pack on every worker (pip install -e "
                                   "'.[cluster]' from this checkout) and restart the workers"
                                   % (addr, got[0], got[1], mine[0], mine[1]))

    def close(self):
        if self.client is not None:
            try:
                self.client.close(timeout=self.timeout_s)
            except Exception:
                pass
            self.client = None
        if self._cluster is not None:
            try:
                self._cluster.close(timeout=self.timeout_s)
            except Exception:
                pass
            self._cluster = None

    def describe(self):
        return {"engine": self.name, "address": self.address, "workers": self.workers}

    def imap(self, fn, jobs, chunksize=None):
        """fn over jobs on the cluster, yielding the results as their batches finish."""
        import asyncio
        import concurrent.futures
        from distributed import KilledWorker, as_completed
        if not jobs:
            return
        size = chunksize or max(1, min(64, len(jobs) // (max(1, self.workers) * 16)))
        prefix = "%s-%s" % (getattr(fn, "__name__", "trial"), uuid.uuid4().hex[:12])
        futures = [self.client.submit(_batch, fn, jobs[i:i + size], key="%s-%d" % (prefix, i), pure=False)
                   for i in range(0, len(jobs), size)]
        seen = set()
        try:
            for fut in as_completed(futures, loop=self.client.loop):
                if fut.key in seen:
                    continue
                seen.add(fut.key)
                try:
                    out = fut.result()
                except KilledWorker as e:
                    raise ClusterError("a batch of trials killed worker after worker (%s)"
                                       % str(e).splitlines()[0]) from None
                except (OSError, TimeoutError, asyncio.CancelledError, concurrent.futures.CancelledError) as e:
                    raise ClusterError("lost the Dask scheduler at %s (%s)"
                                       % (self.address, str(e).splitlines()[0] if str(e) else type(e).__name__)) from None
                fut.release()
                yield from out
        finally:
            for fut in futures:
                if not fut.done():
                    fut.cancel()


def connect(address, timeout_s=None):
    """A Dask engine on `address` (tcp://HOST:PORT or local:N), started; use it in a with block."""
    eng = Dask(address, timeout_s)
    return eng.__enter__() and eng
