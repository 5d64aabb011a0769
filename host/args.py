"""What the `pack` commands share: the error a command fails with (one line, exit status 1),
the flag types (a bad value is a one-line usage error naming the flag) and the checks of
output paths made before a long run, the engine and results file of a study (--cluster,
--resume). Imports only the standard library, shared_algo and sim_harness (inside the functions
that need them)."""

import argparse
import contextlib
import json
import pathlib
import re


class PackError(Exception):
    """A user-facing failure of a command; its message is one line."""


# ---- flag types: a bad value is a one-line usage error naming the flag --------------------
def number(lo, hi):
    """A float in [lo, hi] (NaN never is)."""
    def parse(text):
        try:
            v = float(text)
        except ValueError:
            v = None
        if v is None or not lo <= v <= hi:
            raise argparse.ArgumentTypeError("expected a number in [%g, %g], got %r" % (lo, hi, text))
        return v
    return parse


def integer(lo):
    """An integer >= lo."""
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            v = None
        if v is None or v < lo:
            raise argparse.ArgumentTypeError("expected an integer >= %d, got %r" % (lo, text))
        return v
    return parse


# the limits of a scenario file (sim_harness/scenario.py)
TILT_DEG = number(0.0, 45.0)
DURATION_S = number(1e-3, 3600.0)
RATE_HZ = number(1.0, 1000.0)
TRIALS = integer(1)
WORKERS = integer(0)
SEED = integer(0)  # random.Random(-n) draws what random.Random(n) does; numpy refuses -n


def param(text):
    """NAME=VALUE: a controller parameter (shared_algo.params.check_param's rules)."""
    from shared_algo.controller import parameter_defaults
    from shared_algo.params import CONTROLLER_DEFAULTS, check_param
    name, eq, value = text.partition("=")
    name = name.strip()
    if not eq or not name:
        raise argparse.ArgumentTypeError("expected NAME=VALUE, got %r" % text)
    if name not in CONTROLLER_DEFAULTS and name not in parameter_defaults():
        raise argparse.ArgumentTypeError("unknown controller parameter %r (known: %s)" % (
            name, " ".join(sorted(set(CONTROLLER_DEFAULTS) | set(parameter_defaults())))))
    try:
        return name, check_param(name, value)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def add_param_flag(p):
    p.add_argument("--param", type=param, action="append", default=[], metavar="NAME=VALUE",
                   help="a controller parameter over its default, repeatable (e.g. trim_tau=0.08; "
                   "as a scenario's [controller] table)")


def controller(name):
    """A controller the simulator can run."""
    from sim_harness.runner import controller_names
    if name not in controller_names():
        raise argparse.ArgumentTypeError("unknown controller %r (known: %s)"
                                         % (name, ", ".join(controller_names())))
    return name


# ---- a study's engine and results file: --cluster, --resume ---------------------------------
def cluster_address(text):
    """tcp://HOST:PORT (a running Dask scheduler) or local:N (a LocalCluster of N processes)."""
    from sim_harness.studies.cluster import parse_address
    try:
        parse_address(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text.strip()


def add_study_flags(p):
    p.add_argument("--cluster", type=cluster_address, metavar="ADDRESS",
                   help="run the trials on Dask: tcp://HOST:8786 (a running scheduler) or local:N (N worker "
                   "processes here); default: the built-in pool (docs/CLUSTER.md)")
    p.add_argument("--resume", metavar="FILE", help="a results file (JSON lines, written next to the report as "
                   "the trials finish) of an interrupted run: its trials are not run again")


def results_file(report):
    """The results file next to a report: out/compare.json -> out/compare.trials.jsonl."""
    report = pathlib.Path(report)
    return report.with_name(report.stem + ".trials.jsonl")


@contextlib.contextmanager
def study_run(args, report):
    """(engine, journal) of a study command: the Dask engine of --cluster (None: the built-in pool)
    and the results file (--resume FILE, or the one next to `report`, started afresh). Their
    failures are one-line PackErrors naming the flag."""
    from sim_harness.studies import parallel
    from sim_harness.studies.cluster import ClusterError, Dask
    if args.cluster and getattr(args, "workers", 0):
        raise PackError("--workers: not with --cluster (the cluster's workers run the trials)")
    path = pathlib.Path(args.resume) if args.resume else results_file(report)
    if not args.resume:
        out_file(path)
    try:
        journal = parallel.Journal(path, resume=bool(args.resume))
    except parallel.ResumeError as e:
        raise PackError("--resume: %s" % e) from None
    except OSError as e:
        raise write_error(e, path) from None
    engine = None
    try:
        if args.cluster:
            engine = Dask(args.cluster)
            try:
                engine.__enter__()
            except ClusterError as e:
                raise PackError("--cluster %s: %s" % (args.cluster, e)) from None
        try:
            yield engine, journal
        except ClusterError as e:
            raise PackError("--cluster %s: %s; the finished trials are in %s (go on with --resume %s)"
                            % (args.cluster, e, path, path)) from None
        except KeyboardInterrupt:
            raise PackError("interrupted; the finished trials are in %s (go on with --resume %s)"
                            % (path, path)) from None
    finally:
        if engine is not None:
            engine.close()
        journal.close()


# ---- output files: checked before a long run, so a bad path costs no time -----------------
def out_dir(path):
    """Create the folder `path` (and its parents)."""
    path = pathlib.Path(path)
    if path.exists() and not path.is_dir():
        raise PackError("%s: not a folder" % path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise PackError("%s: cannot create the folder (%s)" % (path, e.strerror)) from None
    return path


def out_file(path):
    """Check that the file `path` can be written: create its folder, open it, leave no new file."""
    path = pathlib.Path(path)
    out_dir(path.parent)
    existed = path.exists()
    try:
        with open(path, "a"):
            pass
    except OSError as e:
        raise PackError("%s: cannot write (%s)" % (path, e.strerror)) from None
    if not existed:
        path.unlink()
    return path


def write_error(e, path):
    """A PackError for an OSError writing `path`."""
    return PackError("%s: cannot write (%s)" % (e.filename or path, e.strerror or e))


def write_json(path, obj):
    path = out_file(path)
    try:
        path.write_text(json.dumps(obj, indent=2, default=float) + "\n")
    except OSError as e:
        raise write_error(e, path) from None


# ---- addresses: a host in a config file, a flag, a pack file ---------------------------
DOTTED = re.compile(r"^[0-9.]+$")
_LABEL = re.compile(r"^(?!-)[A-Za-z0-9-]{1,63}(?<!-)$")


def host_problem(host):
    """Why `host` is neither an IPv4 address (a dotted quad of 0..255) nor a hostname, or None."""
    if not isinstance(host, str) or not host.strip():
        return "expected an IPv4 address or a hostname, got %r" % (host,)
    if DOTTED.match(host):
        parts = host.split(".")
        if len(parts) != 4 or not all(p.isdigit() and len(p) <= 3 and int(p) <= 255 for p in parts):
            return "%r is not an IPv4 address (four numbers 0..255)" % host
        return None
    name = host[:-1] if host.endswith(".") else host
    if len(name) > 253 or not all(_LABEL.match(label) for label in name.split(".")):
        return "%r is not an IPv4 address or a hostname (letters, digits, '-' and '.')" % host
    return None


def is_multicast(addr):
    """A dotted quad in 224.0.0.0/4."""
    return host_problem(addr) is None and DOTTED.match(addr) is not None and 224 <= int(addr.split(".")[0]) <= 239
