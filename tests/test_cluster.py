"""Studies on a Dask cluster (--cluster) and resumable studies (--resume): the same report and the
same per-trial records on the built-in pool, on `local:2` and on a scheduler plus two workers
started as processes of their own; a worker killed mid-study loses no trial and runs none twice;
a study killed and resumed gives the report of one that ran through; bad addresses, unreachable
schedulers and workers with other sources are one-line errors naming the flag."""
import contextlib
import json
import os
import pathlib
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from host.cli import main
from sim_harness.studies import cluster, montecarlo, parallel
from waiting import wait_until

import needs  # noqa: E402  (tests/needs.py: a test-extra module missing fails, not skips)

needs.module("distributed")

ROOT = pathlib.Path(__file__).resolve().parents[1]
BIN = pathlib.Path(sys.executable).parent
VOLATILE = {"wall_s", "steps_per_s", "engine", "address", "workers", "histogram"}


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def lines(path):
    return path.read_text().splitlines() if path.exists() else []


def stable(obj):
    """A report without its wall times and engine fields (at any depth)."""
    if isinstance(obj, dict):
        return {k: stable(v) for k, v in obj.items() if k not in VOLATILE}
    if isinstance(obj, list):
        return [stable(v) for v in obj]
    return obj


def records(path):
    """The per-trial records of a results file, by study and key (each must be there once)."""
    out = {}
    for line in lines(path):
        rec = json.loads(line)
        k = json.dumps([rec["study"], rec["key"]])
        assert k not in out, "trial %s twice in %s" % (k, path)
        out[k] = stable(rec["result"])
    return out


def stop(proc):
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=10)


@contextlib.contextmanager
def dask_processes(n_workers=2, env=None):
    """`dask scheduler` and n `dask worker` processes on 127.0.0.1 at free ports; yields
    (address, [worker Popen], scheduler Popen) once the scheduler sees them all; ends every one
    by its pid."""
    port = free_port()
    address = "tcp://127.0.0.1:%d" % port
    procs = []
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=str(ROOT))
    try:
        procs.append(subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port",
                                       str(port), "--no-dashboard", "--dashboard-address", "127.0.0.1:0"], **quiet))
        workers = [subprocess.Popen([str(BIN / "dask"), "worker", address, "--nthreads", "1", "--no-nanny",
                                     "--host", "127.0.0.1", "--no-dashboard", "--dashboard-address", "127.0.0.1:0"],
                                    env=dict(os.environ, **(env or {})), **quiet)
                   for _ in range(n_workers)]
        procs += workers
        from distributed import Client
        with Client(address, timeout=30, set_as_default=False) as c:
            c.wait_for_workers(n_workers, timeout=60)
        yield address, workers, procs[0]
    finally:
        for p in reversed(procs):
            stop(p)


@pytest.fixture(scope="module")
def scheduler():
    with dask_processes() as (address, _, _s):
        yield address


COMPARE = ["compare", "--controllers", "toggle,oracle", "--trials", "3", "--noise-mm", "0,2", "--loss", "0.1",
           "--placement", "nominal", "--horizon-s", "3", "--seed", "5", "--quiet"]


def run_compare(tmp, name, *extra):
    out = tmp / name / "compare.json"
    assert main(COMPARE + ["--json", str(out), "--trials-json", str(tmp / name / "trials.json")] + list(extra)) == 0
    return out


def test_same_report_and_trials_on_the_pool_local_and_separate_processes(tmp_path, scheduler):
    outs = {"pool": run_compare(tmp_path, "pool"),
            "local": run_compare(tmp_path, "local", "--cluster", "local:2"),
            "procs": run_compare(tmp_path, "procs", "--cluster", scheduler)}
    reps = {k: json.loads(v.read_text()) for k, v in outs.items()}
    assert reps["pool"]["engine"] == "pool"
    assert (reps["local"]["engine"], reps["local"]["address"], reps["local"]["workers"]) == ("dask", "local:2", 2)
    assert (reps["procs"]["engine"], reps["procs"]["address"], reps["procs"]["workers"]) == ("dask", scheduler, 2)
    for k in ("local", "procs"):
        assert json.dumps(stable(reps[k]), sort_keys=True) == json.dumps(stable(reps["pool"]), sort_keys=True)
        assert (tmp_path / k / "trials.json").read_text() == (tmp_path / "pool" / "trials.json").read_text()
    trials = {k: records(v.with_name("compare.trials.jsonl")) for k, v in outs.items()}
    assert len(trials["pool"]) == 2 * 2 * 3
    assert trials["local"] == trials["pool"] and trials["procs"] == trials["pool"]


def test_montecarlo_and_courses_alike_on_local_2(tmp_path):
    mc = ["montecarlo", "--trials", "6", "--horizon-s", "2", "--seed", "2", "--quiet"]
    co = ["courses", "--courses", "2", "--limit-s", "3", "--seed", "2", "--quiet"]
    for name, argv, report in (("mc", mc, "mc.json"), ("co", co, "co.json")):
        a, b = tmp_path / name / "pool" / report, tmp_path / name / "local" / report
        assert main(argv + ["--json", str(a)]) == 0
        assert main(argv + ["--json", str(b), "--cluster", "local:2"]) == 0
        ra, rb = json.loads(a.read_text()), json.loads(b.read_text())
        assert (ra["engine"], rb["engine"], rb["address"]) == ("pool", "dask", "local:2")
        assert stable(ra) == stable(rb)
        ta, tb = records(a.with_name(a.stem + ".trials.jsonl")), records(b.with_name(b.stem + ".trials.jsonl"))
        assert ta == tb and len(ta) == (6 if name == "mc" else 2)


def test_a_worker_killed_mid_study_loses_no_trial(tmp_path):
    n = 16
    sc = montecarlo.study_scenario(horizon_s=15.0)
    ref, ref_trials = montecarlo.run_study(sc, n, seed=7, workers=2, progress=False)
    path = tmp_path / "mc.trials.jsonl"
    killed = {}
    with dask_processes() as (address, workers, _):
        def killer():
            try:
                wait_until(lambda: len(lines(path)) >= n // 2, 60.0, "half the trials")
                killed["done_then"] = len(lines(path))
                os.kill(workers[0].pid, signal.SIGKILL)
                killed["pid"] = workers[0].pid
            except AssertionError as e:
                killed["error"] = str(e)
        t = threading.Thread(target=killer, daemon=True)
        with cluster.connect(address) as engine, parallel.Journal(path) as journal:
            assert engine.workers == 2
            t.start()
            rep, trials = montecarlo.run_study(sc, n, seed=7, progress=False, engine=engine, journal=journal)
        t.join(timeout=30)
        assert "error" not in killed, killed
        assert killed["done_then"] < n, "the study was over before the kill"
        workers[0].wait(timeout=10)
        assert workers[0].returncode == -signal.SIGKILL
    assert stable(rep) == stable(ref)
    assert json.dumps(trials) == json.dumps(ref_trials)
    keys = sorted(json.loads(line)["key"] for line in lines(path))
    assert keys == list(range(n))  # every trial exactly once


def test_a_killed_study_resumed_gives_the_same_report(tmp_path):
    argv = ["montecarlo", "--trials", "40", "--horizon-s", "15", "--seed", "3", "--quiet"]
    full = tmp_path / "full" / "mc.json"
    assert main(argv + ["--workers", "2", "--json", str(full), "--trials-json", str(full.with_name("t.json"))]) == 0
    part = tmp_path / "part" / "mc.json"
    results = part.with_name("mc.trials.jsonl")
    proc = subprocess.Popen([str(BIN / "pack")] + argv + ["--workers", "1", "--json", str(part)], cwd=str(tmp_path),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_until(lambda: len(lines(results)) >= 10 or proc.poll() is not None, 60.0, "10 trials in the results file")
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        stop(proc)
    assert proc.returncode == -signal.SIGKILL, "the study ended before it was killed"
    done = len(lines(results))
    assert 10 <= done < 40 and not part.exists()
    # resumed on another engine: the report is that of the run that was never interrupted
    assert main(argv + ["--cluster", "local:2", "--resume", str(results), "--json", str(part),
                        "--trials-json", str(part.with_name("t.json"))]) == 0
    a, b = json.loads(full.read_text()), json.loads(part.read_text())
    assert json.dumps(stable(a), sort_keys=True) == json.dumps(stable(b), sort_keys=True)
    assert part.with_name("t.json").read_text() == full.with_name("t.json").read_text()
    assert records(results) == records(full.with_name("mc.trials.jsonl"))


def test_resume_of_a_finished_study_runs_nothing(tmp_path):
    out = tmp_path / "mc.json"
    argv = ["montecarlo", "--trials", "4", "--horizon-s", "2", "--quiet", "--json", str(out)]
    assert main(argv) == 0
    before = out.read_text()
    results = tmp_path / "mc.trials.jsonl"
    # a line torn by a kill at the end is dropped, its trial run again
    text = results.read_text().splitlines()
    results.write_text("\n".join(text[:3]) + "\n" + text[3][:20])
    assert main(argv + ["--resume", str(results)]) == 0
    assert stable(json.loads(out.read_text())) == stable(json.loads(before))
    assert len(records(results)) == 4


def one_line_error(capsys, argv):
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def test_bad_addresses_and_unreachable_schedulers(tmp_path, capsys, monkeypatch):
    out = str(tmp_path / "mc.json")
    for bad in ("tcp:/x", "local:0", "localhost:8786", "tcp://host:99999"):
        err = one_line_error(capsys, ["montecarlo", "--trials", "2", "--json", out, "--cluster", bad])
        assert "--cluster" in err and bad in err
    err = one_line_error(capsys, ["compare", "--trials", "2", "--json", out, "--cluster", "local:2", "--workers", "2"])
    assert "--workers: not with --cluster" in err
    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT_S", 2.0)
    address = "tcp://127.0.0.1:%d" % free_port()
    t0 = time.monotonic()
    err = one_line_error(capsys, ["compare", "--trials", "2", "--json", out, "--cluster", address])
    assert "--cluster %s: cannot reach a Dask scheduler" % address in err
    assert time.monotonic() - t0 < 20.0
    err = one_line_error(capsys, ["montecarlo", "--trials", "2", "--json", out, "--resume",
                                  str(tmp_path / "none.jsonl")])
    assert err.startswith("pack: montecarlo: --resume: ") and "none.jsonl" in err


def test_workers_with_other_sources_are_refused(tmp_path, capsys):
    other = tmp_path / "other"
    for pkg in ("shared_algo", "sim_harness"):
        shutil.copytree(ROOT / pkg, other / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    with open(other / "sim_harness" / "runner.py", "a") as f:
        f.write("\n# a worker on another commit\n")
    with dask_processes(1, env={"PYTHONPATH": str(other)}) as (address, _, _s):
        err = one_line_error(capsys, ["montecarlo", "--trials", "2", "--json", str(tmp_path / "mc.json"),
                                      "--cluster", address])
    assert "--cluster %s: worker" % address in err and "install the same robotic-pack" in err


def test_a_lost_scheduler_is_one_line_and_the_finished_trials_are_kept(tmp_path):
    out = tmp_path / "mc.json"
    results = tmp_path / "mc.trials.jsonl"
    with dask_processes(1) as (address, _, scheduler):
        proc = subprocess.Popen([str(BIN / "pack"), "montecarlo", "--trials", "200", "--quiet", "--json", str(out),
                                 "--cluster", address], cwd=str(tmp_path), stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
        try:
            wait_until(lambda: len(lines(results)) >= 4 or proc.poll() is not None, 60.0, "4 trials done")
            os.kill(scheduler.pid, signal.SIGKILL)
            err = proc.communicate(timeout=60)[1].strip()
        finally:
            stop(proc)
    assert proc.returncode == 1
    assert err.splitlines() == [err] and err.startswith("pack: montecarlo: --cluster %s: lost the Dask scheduler" % address)
    assert "--resume %s" % results in err
    done = records(results)
    assert 4 <= len(done) < 200 and not out.exists()


def test_ctrl_c_is_one_line_naming_the_results_file_and_resuming_finishes_it(tmp_path):
    argv = ["montecarlo", "--trials", "60", "--horizon-s", "10", "--seed", "4", "--workers", "2", "--quiet"]
    full = tmp_path / "full" / "mc.json"
    assert main(argv + ["--json", str(full)]) == 0
    part = tmp_path / "part" / "mc.json"
    results = part.with_name("mc.trials.jsonl")
    proc = subprocess.Popen([str(BIN / "pack")] + argv + ["--json", str(part)], cwd=str(tmp_path),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        wait_until(lambda: len(lines(results)) >= 6 or proc.poll() is not None, 60.0, "6 trials in the results file")
        os.kill(proc.pid, signal.SIGINT)
        err = proc.communicate(timeout=30)[1].strip()
    finally:
        stop(proc)
    assert proc.returncode == 1 and err.splitlines() == [err], err
    assert err == "pack: montecarlo: interrupted; the finished trials are in %s (go on with --resume %s)" % (
        results, results)
    assert 6 <= len(records(results)) < 60 and not part.exists()
    assert main(argv + ["--resume", str(results), "--json", str(part)]) == 0
    assert stable(json.loads(part.read_text())) == stable(json.loads(full.read_text()))


def test_figures_fig9_alike_on_local_2(tmp_path):
    for name, extra in (("pool", []), ("local", ["--cluster", "local:2"])):
        assert main(["figures", "--only", "fig9", "--trials", "3", "--seed", "2", "--quiet",
                     "--out", str(tmp_path / name)] + extra) == 0
    a, b = (json.loads((tmp_path / k / "figures.json").read_text()) for k in ("pool", "local"))
    assert (b["engine"], b["address"], b["workers"]) == ("dask", "local:2", 2)
    assert stable(a) == stable(b) and a["fig9"]
    ta, tb = (records(tmp_path / k / "fig9.trials.jsonl") for k in ("pool", "local"))
    assert ta == tb and len(ta) == 3 * len([k for k in a["fig9"] if not k.startswith("_")])
