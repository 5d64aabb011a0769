"""`pack compare` and the oracle: the plan is the min-max level configuration and a real
assembly, the oracle runs by name and levels the load, compare runs identical trials for every
controller and reports the table, the push disturbance, the wide placement, the CLI."""
import argparse
import json
import math
import random
import statistics

import pytest

from registry_names import UNKNOWN
from sim_harness.studies import compare, montecarlo
from host import studies_cli
from sim_harness import oracle, runner
from sim_harness.worlds.kinematics import Pack
from sim_harness.placement import PLACEMENTS, start_configuration


def _start(seed=3, placement="nominal"):
    sc = montecarlo.study_scenario(placement=placement)
    return sc, start_configuration(sc, random.Random(seed))


def test_plan_is_the_min_max_level_pose():
    sc, st = _start()
    g = sc.geometry
    z_d = sc.controller_params()["node_z"]
    q, targets, worst = oracle.plan(g, z_d, st.ax, st.ay, oracle.current_pose(st.pack))
    r = oracle.level_reach(g, z_d)
    # no pose on a fine grid around the plan does better (the plan is a local min-max)
    best = math.inf
    for dx in range(-4, 5):
        for dy in range(-4, 5):
            for dw in range(-4, 5):
                p = (q[0] + 0.002 * dx, q[1] + 0.002 * dy, q[2] + 0.005 * dw)
                best = min(best, oracle.worst_move(g, r, st.ax, st.ay, p))
    assert worst <= best + 1e-9
    # every agent's move is | |a - P| - r | and the largest is `worst`
    moves = [math.hypot(t[0] - st.ax[i], t[1] - st.ay[i]) for i, t in enumerate(targets)]
    assert math.isclose(max(moves), worst, abs_tol=1e-12)
    # the targets are one level assembly at z_d: all nine constraints hold
    P = oracle.level_nodes(g, *q)
    pack = Pack(g)
    pack.set_from_nodes([t[0] for t in targets], [t[1] for t in targets], [(x, y, z_d) for x, y in P])
    assert pack.worst_residual() < 1e-12 and pack.tilt_deg() < 1e-9


@pytest.mark.parametrize("seed", [5, 11])  # on 11 the two motions come closest differently
def test_plan_keeps_the_agents_apart_on_their_way(seed):
    sc, st = _start(seed, "wide")
    g = sc.geometry
    z_d = sc.controller_params()["node_z"]
    r = g["agent_radius_m"]
    for mode in oracle.MODES:
        _, targets, _ = oracle.plan(g, z_d, st.ax, st.ay, oracle.current_pose(st.pack), mode=mode)
        tx, ty = [t[0] for t in targets], [t[1] for t in targets]
        gap = oracle.path_clearance(st.ax, st.ay, tx, ty, r, mode)
        assert gap >= min(oracle.CLEARANCE_M, oracle.path_clearance(st.ax, st.ay, st.ax, st.ay, r)) - 1e-6
        # the closed form is the closest approach of the motion itself, sampled finely
        d = [math.hypot(tx[i] - st.ax[i], ty[i] - st.ay[i]) for i in range(6)]
        seen = math.inf
        for n in range(2001):
            f = n / 2000.0
            pos = []
            for i in range(6):
                g_i = f if mode == "together" else min(1.0, f * max(d) / d[i]) if d[i] > 0 else 0.0
                pos.append((st.ax[i] + g_i * (tx[i] - st.ax[i]), st.ay[i] + g_i * (ty[i] - st.ay[i])))
            seen = min([seen] + [math.dist(pos[i], pos[k]) - 2 * r for i in range(6) for k in range(i + 1, 6)])
        assert gap == pytest.approx(seen, abs=2e-4), (mode, gap, seen)


def test_oracle_by_name_levels_the_load():
    sc = montecarlo.study_scenario(horizon_s=2.0)
    r = runner.run(sc, controller="oracle", seed=montecarlo.trial_seed(1, 0))
    m = r.metrics
    assert m.failures() == [], m.failures()
    assert m.final_tilt_deg < 1e-6 and m.node_height_error_m < 1e-9
    o = r.controllers[0]
    assert o.name == "oracle" and o.plans == 1
    # every agent straight at full speed: level once the largest move is done
    v_max = sc.controller_params()["v_max"]
    assert m.first_below_s <= o.planned_move_m / v_max + 0.02
    assert "oracle" in runner.controller_names() and "trim" in runner.controller_names()
    with pytest.raises(ValueError):
        runner.run(sc, controller=UNKNOWN)


def test_oracle_moves_every_agent_at_full_speed_and_oracle_together_in_step():
    sc = montecarlo.study_scenario(horizon_s=1.0)
    seed = montecarlo.trial_seed(1, 2)
    v_max = sc.controller_params()["v_max"]
    speeds = {}
    for name in ("oracle", "oracle-together"):
        first = []

        def hook(t, pack, first=first):
            if not first:
                first.append((pack.ax[:], pack.ay[:]))
        r = runner.run(sc, controller=name, seed=seed, on_tick=hook)
        st = r.start
        ax, ay = first[0]
        speeds[name] = [math.hypot(ax[i] - st.ax[i], ay[i] - st.ay[i]) * sc.rate_hz
                        for i in range(6)]
        assert r.controllers[0].name == name and r.metrics.failures() == []
    # oracle: all six at v_max on the first tick; together: only the farthest, the rest slower
    assert all(abs(v - v_max) < 1e-9 for v in speeds["oracle"]), speeds["oracle"]
    slow = [v for v in speeds["oracle-together"] if v < 0.9 * v_max]
    assert abs(max(speeds["oracle-together"]) - v_max) < 1e-9 and slow, speeds["oracle-together"]


def test_every_controller_gets_the_same_start():
    sc = montecarlo.study_scenario(horizon_s=0.5, noise_height_m=0.002, loss=0.3)
    seed = montecarlo.trial_seed(7, 1)
    runs = [runner.run(sc, controller=c, seed=seed) for c in ("toggle", "trim", "oracle")]
    assert runs[0].start.ax == runs[1].start.ax == runs[2].start.ax
    assert runs[0].trace.agents[0] == runs[2].trace.agents[0]


def test_wide_placement_spreads_the_agents():
    _, st = _start(2, "wide")
    lo, hi = PLACEMENTS["wide"][0] - PLACEMENTS["wide"][1], sum(PLACEMENTS["wide"])
    assert all(lo <= s <= hi for s in st.spreads)
    # nominal draws exactly what the default study draws
    a = start_configuration(montecarlo.study_scenario(), random.Random(4))
    b = start_configuration(montecarlo.study_scenario(placement="nominal"), random.Random(4))
    assert a.ax == b.ax and a.spreads == b.spreads


def test_compare_grid_and_table():
    rep = compare.run_compare(["toggle", "trim", "oracle"], 3, noise_mm=(0.0, 2.0), loss=(0.1,),
                              placements=("nominal", "wide"), seed=2, workers=2, horizon_s=3.0,
                              progress=False)
    assert len(rep["cells"]) == 2 * 1 * 2 * 3
    for c in rep["cells"]:
        # docs/RESULTS.md: trim and the oracle cross 2 degrees within 0.6 s in every trial, the
        # toggle too but for `wide` placements with 2 mm of noise, where it takes 4.5 s (median
        # of 1,000): none of these 3 s trials gets there
        slow = (c["controller"], c["placement"], c["noise_mm"]) == ("toggle", "wide", 2.0)
        assert c["trials"] == 3 and c["success_rate"] == (0.0 if slow else 1.0), c
        assert c["failures"] == ({"never_below_2deg": 3} if slow else {}), c
        for k in ("below_2deg_s", "stays_below_s", "node_error_end_mm", "travel_m"):
            assert set(c[k]) >= {"median", "p95"}
        if c["controller"] == "oracle":
            assert c["ratio_below_to_oracle"] == 1.0 and c["success_rate"] == 1.0
            assert c["ratio_below_to_oracle_ci95"] == [1.0, 1.0]
            assert c["ratio_crossed_to_oracle"] == 1.0
    text = compare.table(rep)
    assert text.count("\n") == len(rep["cells"]) + compare.HEADER_LINES and "oracle" in text
    rep2 = compare.run_compare(["trim"], 2, seed=2, workers=1, horizon_s=1.0, progress=False)
    assert rep2["cells"][0]["ratio_below_to_oracle"] is None
    assert "no ratios: `oracle` is not among --controllers" in compare.table(rep2)
    with pytest.raises(ValueError):
        compare.run_compare(["toggle", UNKNOWN], 1, progress=False)


def test_the_table_shows_every_controller_name_whole():
    # two names that share their first 8 letters stay two names in the table
    rep = compare.run_compare(["oracle", "oracle-together"], 1, seed=2, workers=1, horizon_s=1.0,
                              progress=False)
    rows = compare.table(rep).splitlines()[compare.HEADER_LINES:compare.HEADER_LINES + 2]
    assert [r.split()[3] for r in rows] == ["oracle", "oracle-together"], rows


def test_the_crossing_lies_between_the_last_tick_above_and_the_first_below():
    sc = montecarlo.study_scenario(horizon_s=6.0, noise_height_m=0.002, loss=0.1)
    dt = 1.0 / sc.rate_hz
    for name in ("toggle", "trim", "oracle"):
        tilts = []
        r = runner.run(sc, controller=name, seed=montecarlo.trial_seed(3, 1),
                       on_tick=lambda t, pack: tilts.append((t, pack.tilt_deg())))
        s = r.metrics.summary()
        t1 = s["first_below_2deg_s"]
        k = [t for t, _ in tilts].index(t1)
        (ta, a), (tb, b) = tilts[k - 1], tilts[k]
        assert a >= 2.0 > b and tb == t1 and abs(tb - ta - dt) < 1e-9
        # linear between the two ticks: where the straight line through them meets 2 degrees
        assert ta < s["crossed_2deg_s"] <= t1
        assert s["crossed_2deg_s"] == pytest.approx(ta + dt * (a - 2.0) / (a - b))


def test_ratio_interval_is_paired_seeded_and_brackets_the_ratio():
    rng = random.Random(7)
    ref = [0.3 + 0.02 * rng.randrange(6) for _ in range(400)]
    assert compare.ratio_ci95([2.0 * v for v in ref], ref, 1) == pytest.approx([2.0, 2.0])
    mine = [v + 0.02 * rng.randrange(8) for v in ref]
    lo, hi = compare.ratio_ci95(mine, ref, 1)
    point = statistics.median(mine) / statistics.median(ref)
    assert lo <= point <= hi and hi - lo > 0.01
    assert compare.ratio_ci95(mine, ref, 1) == [lo, hi]  # seeded
    lo4, hi4 = compare.ratio_ci95(mine[:40], ref[:40], 1)  # ten times fewer trials: wider
    assert hi4 - lo4 > hi - lo
    # a trial that never got below the bound counts as later than every time: one such trial
    # moves the interval up a little; a controller that mostly never gets there has none
    lo1, hi1 = compare.ratio_ci95([None] + mine[1:], ref, 1)
    assert lo1 >= lo and hi1 >= hi
    assert compare.ratio_ci95([None] * 5, ref[:5], 1) is None
    assert compare.ratio_ci95([None if k % 3 else v for k, v in enumerate(mine)], ref, 1) is None
    assert compare.ratio_ci95(mine, [None] * 399 + ref[:1], 1) is None  # nor to a reference that does not


def test_a_controller_that_mostly_never_levels_shows_no_median():
    # 62 of 100 never below 2 deg: the median trial is one of them, so there is no median time
    # and no ratio, not the median of the 38 that made it (which looked as fast as the oracle)
    done = [0.30 + 0.001 * k for k in range(38)]
    s = compare.cell_figures([{"failures": [] if t else ["never_below_2deg"], "success": bool(t),
                               "first_below_2deg_s": t, "crossed_2deg_s": t, "settle_s": t,
                               "compression_violations": 0, "node_height_error_m": 0.0,
                               "travel_m": 0.1, "toggle_flips": 0}
                              for t in done + [None] * 62])
    assert s["below_2deg_s"] == {"median": None, "p95": None, "max": None, "n": 38}
    assert s["crossed_2deg_s"]["median"] is None and s["success_rate"] == 0.38


def test_push_is_recovered_from():
    sc = montecarlo.study_scenario(horizon_s=3.0, noise_height_m=0.002, loss=0.1)
    for name in ("trim", "oracle"):
        _, _, _, s = compare.trial((0, name, sc, 1, 0, 5.0, 1.5))
        assert s["push_applied"] and len(s["pushed"]) == 2 and s["push_frac"] == 1.0
        assert s["recovery_s"] is not None and s["recovery_s"] < 1.0, s
        assert s["success"], s["failures"]


def test_push_keeps_the_two_pushed_agents_apart():
    # trial 333 of seed 1, wide: agents 3 and 4 (neighbouring nodes) are both pushed outwards,
    # towards each other; the second push must see where the first one went
    sc = montecarlo.study_scenario(horizon_s=1.2, noise_height_m=0.002, loss=0.1, placement="wide")
    _, _, _, s = compare.trial((0, "trim", sc, 1, 333, 5.0, 1.0))
    assert s["push_applied"] and "collision" not in s["failures"], s


def _cli(argv):
    ap = argparse.ArgumentParser()
    studies_cli.add_compare(ap)
    return studies_cli.do_compare(ap.parse_args(argv))


def test_cli_writes_the_report(tmp_path, capsys):
    out = tmp_path / "c.json"
    rc = _cli(["--trials", "2", "--noise-mm", "2", "--loss", "0.1", "--placement", "nominal",
               "--horizon-s", "2", "--workers", "1", "--quiet", "--json", str(out)])
    assert rc == 0
    rep = json.loads(out.read_text())
    assert [c["controller"] for c in rep["cells"]] == ["toggle", "trim", "oracle"]
    assert "median / oracle's median" in capsys.readouterr().out


def test_cli_errors_are_one_line():
    from host.cli import PackError
    for argv, what in ((["--controllers", "toggle," + UNKNOWN], "unknown controller"),
                       (["--placement", "sideways"], "unknown placement"),
                       (["--noise-mm", "two"], "not a number"),
                       (["--loss", "1.5"], "--loss")):
        with pytest.raises(PackError) as e:
            _cli(argv + ["--trials", "1", "--quiet"])
        assert what in str(e.value) and "\n" not in str(e.value)


# ---- the table and the figure a reader gets (issue 19, part 3) --------------------------------

def _small_report():
    return compare.run_compare(["trim", "oracle"], 2, noise_mm=(0.0, 2.0), loss=(0.1,), placements=("nominal",),
                               seed=2, workers=1, horizon_s=1.5, progress=False)


def test_the_header_names_every_column_and_groups_them():
    import re
    rep = _small_report()
    for wide in (False, True):
        lines = compare.table(rep, wide=wide).splitlines()
        groups, names, rows = lines[0], lines[1], lines[compare.HEADER_LINES:compare.HEADER_LINES + len(rep["cells"])]
        cols = compare.table_columns(rep, wide)
        # each column's name is in the header, over its own values (rows and header as wide)
        assert [n.strip() for _, n, _ in cols] == re.split(r"  +", names.strip()), names
        for row in rows:
            assert len(re.split(r"  +", row.strip())) == len(cols), row
            assert len(row) == len(names)
        for g in set(g for g, _, _ in cols if g):
            assert g in groups  # e.g. "first below 2 deg [s]" over its median and p95
        assert "first below 2 deg [s]" in groups and "stays below 2 deg [s]" in groups
        assert "median / oracle's median" in groups
        assert ("collision" in names) == wide and ("Fig.10" in names) == wide


def test_help_says_trials_are_per_cell_and_every_json_flag_is_explained():
    from host import cli
    ap = argparse.ArgumentParser()
    studies_cli.add_compare(ap)
    help_text = {a.dest: a.help for a in ap._actions}
    assert "PER CELL" in help_text["trials"]
    assert help_text["wide"] and help_text["plot"]
    missing = []
    for a in cli.parser()._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sub in a.choices.items():
                for b in sub._actions:
                    if any(o.endswith("json") for o in b.option_strings) and not b.help:
                        missing.append("%s %s" % (name, b.option_strings[0]))
    assert not missing, missing


def test_cli_plot_writes_the_grid_figure(tmp_path, capsys):
    from PIL import Image
    out = tmp_path / "c.json"
    rc = _cli(["--controllers", "trim,oracle", "--trials", "2", "--noise-mm", "0,2", "--loss", "0.1",
               "--placement", "nominal", "--horizon-s", "1.5", "--workers", "1", "--quiet", "--json", str(out),
               "--plot", "--wide"])
    assert rc == 0
    png = out.with_suffix(".png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(png) as im:
        im.verify()
    printed = capsys.readouterr().out
    assert str(png) in printed and "collision" in printed  # --wide: every column


def test_the_grid_figure_has_one_line_per_controller_and_loss_and_the_oracle_in_black(tmp_path):
    from matplotlib.figure import Figure
    from sim_harness.figures import plots
    rep = _small_report()
    seen = {}
    save = Figure.savefig

    def spy(self, fname, *a, **kw):
        seen["fig"] = self
        return save(self, fname, *a, **kw)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Figure, "savefig", spy)
        plots.compare_figure(rep, tmp_path / "g.png")
    fig = seen["fig"]
    labels = [t.get_text() for lg in fig.legends for t in lg.get_texts()]
    assert labels == ["trim, loss 0.1", "oracle, loss 0.1 (the ratios' yardstick)"], labels
    ax = fig.axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    oracle = lines["oracle, loss 0.1 (the ratios' yardstick)"]
    assert oracle.get_color() == "black" and list(oracle.get_xdata()) == [0.0, 2.0]
    medians = [c["below_2deg_s"]["median"] for c in rep["cells"] if c["controller"] == "oracle"]
    assert list(oracle.get_ydata()) == medians
    assert "noise" in ax.get_xlabel() and "median time to first get below 2 deg" in ax.get_ylabel()
