"""The Monte-Carlo study: repeatable on any worker count, and the report has the fields."""
import json

from host.cli import main
from sim_harness.studies import montecarlo


def test_same_trials_on_any_worker_count():
    sc = montecarlo.study_scenario(horizon_s=2.0)
    rep1, res1 = montecarlo.run_study(sc, 8, seed=3, workers=1, progress=False)
    rep2, res2 = montecarlo.run_study(sc, 8, seed=3, workers=2, progress=False)
    assert res1 == res2
    _, res3 = montecarlo.run_study(sc, 8, seed=4, workers=1, progress=False)
    assert [r["tilt_dir_deg"] for r in res1] != [r["tilt_dir_deg"] for r in res3]


def test_cli_writes_report_and_histogram(tmp_path, capsys):
    out = tmp_path / "mc.json"
    rc = main(["montecarlo", "--trials", "20", "--seed", "1", "--workers", "2", "--horizon-s", "5",
               "--json", str(out), "--quiet"])
    assert rc == 0
    rep = json.loads(out.read_text())
    for k in ("trials", "controller", "success_rate", "settle_s", "failures", "wall_s"):
        assert k in rep
    assert rep["trials"] == 20 and rep["controller"] == "toggle"
    assert set(rep["settle_s"]) >= {"median", "p95", "max"}
    assert rep["success_rate"] == 1.0, rep["failures"]
    assert rep["settle_s"]["max"] < 5.0
    # the interpolated crossing comes before the first tick below, by under a tick
    c, b = rep["crossed_2deg_s"], rep["first_below_s"]
    assert c["n"] == b["n"] == 20 and b["median"] - 0.02 < c["median"] <= b["median"]
    # one meaning of "settle": the time the tilt stays below from (never before the first time below)
    assert rep["settle_s"] == rep["stays_below_s"]
    assert rep["stays_below_s"]["median"] >= b["median"] and rep["stays_below_s"]["max"] >= b["max"]
    png = out.with_suffix(".png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    printed = capsys.readouterr().out
    assert "success 100.0%" in printed
    assert "time to first below 2 deg: median" in printed and "settled (stays below 2 deg) from: median" in printed
