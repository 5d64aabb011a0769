"""`pack figures`: every figure is written and valid, and the numbers that matter hold."""
import argparse
import math
import pathlib

import pytest
from PIL import Image

from shared_algo.params import geometry
from host import studies_cli
from sim_harness.figures import maps as fig_maps, paper as figures, theory as fig_theory
from sim_harness import runner

PNGS = ("fig3_singular.png", "sec3b_velocity.png", "fig5_lift_map.png", "fig6_lift_map_pair.png",
        "fig7_move_away.png", "sec4b_error_bound.png", "fig8_obstacle_course.png",
        "fig9_settle_histogram.png")


def describe(fig):
    """What a reader sees of a figure, by file name: every legend's labels (the axes' and the
    figure's), every other text, each axes' y-tick values and x-tick labels, and whether a
    legend lies over an axes' plotting area."""
    fig.canvas.draw()
    legends = [lg for lg in [ax.get_legend() for ax in fig.axes] + list(fig.legends) if lg is not None]
    covered = []
    for ax in fig.axes:
        box = ax.get_window_extent()
        covered.append([lg.get_window_extent().overlaps(box) for lg in legends])
    return {"legend": [t.get_text() for lg in legends for t in lg.get_texts()],
            "text": [t.get_text() for t in fig.texts] + [fig._suptitle.get_text() if fig._suptitle else ""]
                    + [t for ax in fig.axes for t in [ax.get_title(), ax.get_xlabel(), ax.get_ylabel()]
                       + [c.get_text() for c in ax.texts]],
            "yticks": [[v for v in ax.get_yticks() if ax.get_ylim()[0] <= v <= ax.get_ylim()[1]] for ax in fig.axes],
            "xticklabels": [[t.get_text() for t in ax.get_xticklabels()] for ax in fig.axes],
            "axes": fig.axes, "legends": legends, "covered": covered,
            # per axes: (text, its box on the page) of every label drawn in it, and the display
            # points of its thick black line (the load triangle, where there is one)
            "boxes": [[(t.get_text(), t.get_window_extent()) for t in ax.texts if t.get_text()] for ax in fig.axes],
            "triangle": [_triangle_points(ax) for ax in fig.axes]}


def _triangle_points(ax):
    import numpy as np
    for line in ax.get_lines():
        if line.get_color() == "black" and line.get_linewidth() >= 2 and len(line.get_xdata()) == 4:
            xy = np.column_stack([line.get_xdata(), line.get_ydata()]).astype(float)
            pts = [a + f * (b - a) for a, b in zip(xy[:-1], xy[1:]) for f in np.linspace(0, 1, 60)]
            return ax.transData.transform(np.array(pts))
    return None


@pytest.fixture(scope="module")
def seen():
    """Every figure saved while the module runs, described (describe) by file name."""
    from matplotlib.figure import Figure
    out, save = {}, Figure.savefig

    def spy(self, fname, *a, **kw):
        out[pathlib.Path(str(fname)).name] = describe(self)
        return save(self, fname, *a, **kw)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Figure, "savefig", spy)
        yield out


@pytest.fixture(scope="module")
def generated(tmp_path_factory, seen):
    out = tmp_path_factory.mktemp("figures")
    return out, figures.generate(out, trials=6, seed=1, workers=2, log=None)


def test_every_png_is_written_valid_and_small(generated):
    out, n = generated
    for name in PNGS:
        p = out / name
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        with Image.open(p) as im:
            im.verify()
        with Image.open(p) as im:
            assert im.size[0] >= 600 and im.size[1] >= 400, (name, im.size)
        assert p.stat().st_size < 150_000, (name, p.stat().st_size)
    assert (out / "figures.json").stat().st_size > 1000
    assert set(figures.FIGURES) <= set(n)


def test_error_bound_formula_and_simulator(generated):
    b = generated[1]["bound"]
    # the paper's chain with its values: h = 0.2142, dh = 0.0098, 4 dh / (3 b) = 2.50 deg (paper: ~2.6)
    assert math.isclose(b["h"], 0.21424, abs_tol=1e-5)
    assert math.isclose(b["dh"], 0.0098020, abs_tol=1e-6)
    assert math.isclose(b["formula_deg"], 2.496, abs_tol=0.002)
    h, dh, deg = fig_theory.bound_formula(0.3, 0.01, 0.21, 0.3)
    assert math.isclose(deg, math.degrees(4 * 0.21 / math.sqrt(0.09 - 0.0441) * 0.01 / 0.9), rel_tol=1e-12)
    # the geometry behind 4/3: two nodes up by dh, one down, read by the simulator's own normal
    assert abs(b["displaced_nodes_deg"] - b["formula_deg"]) < 0.01
    # the simulator: agents of two nodes 1 cm in, of the third 1 cm out, the load following
    assert abs(b["simulator"][90.0]["tilt_deg"] - b["formula_deg"]) < 0.05
    assert abs(b["simulator"][60.0]["tilt_deg"] - b["formula_deg"]) < 0.1
    for m in b["simulator"].values():  # the same whichever node goes down
        assert all(abs(t - m["tilt_deg"]) < 1e-6 for t in m["low_node_symmetry_deg"])
        for dv, tilt in m["sweep"]:  # and close to linear over 0.25 .. 2 cm
            assert abs(tilt - fig_theory.bound_formula(0.3, dv, 0.21, 0.3)[2]) < 0.25


def test_lift_maps(generated):
    n = generated[1]
    for preset in figures.PRESETS:
        for s in n["fig5"][preset]:
            assert s["positions"] == fig_maps.N_ANGLES
            assert 0.0 <= s["lift_fraction"] <= 1.0
            assert s["lift_fraction"] > 0.8  # nominal: inward lifts on most of the circle
            assert s["lift_fraction_no_overlap"] > 0.9
            assert s["linear_sign_agreement"] > 0.95  # fast kinematics vs the 21-D linearisation
            assert s["unassembled"] + s["blocked"] < 10
        for pair in n["fig6"][preset]:
            for s in pair.values():
                assert 0.0 < s["lift_fraction"] < 1.0  # both signs occur
        f7 = n["fig7"][preset]
        assert f7 is not None and f7["agent0_inward_dz_m"] < 0.0
        g = geometry(preset)
        ax, ay, nodes = fig_maps.level_configuration(g, f7["offsets_deg"])
        dz, frac = fig_maps.inward_response(g, ax, ay, nodes, 0)
        assert frac == 1.0 and dz[0] < 0.0  # inward lowers: agent 0 must move away to lift
        dz, _ = fig_maps.inward_response(g, ax, ay, nodes, 0, step=-fig_maps.STEP_M)
        assert dz[0] > 0.0
        assert min(fig_maps.clearance(g, ax, ay, i) for i in range(6)) >= fig_maps.FIG7_CLEARANCE_M


def test_moving_around_the_circle_leaves_the_load_in_place():
    # Fig. 1's observation, which the maps rely on: an agent going round its node's projection
    # circle (the others fixed) turns its rod about the node; the solved load does not move
    from sim_harness.worlds.kinematics import Pack
    g = geometry("paper-sim")
    ax, ay, nodes = fig_maps.level_configuration(g, fig_maps.nominal_offsets(g))
    m = fig_maps.ring(g, ax, ay, nodes, 0, n=12)
    assert m["status"].count("ok") >= 10
    for k, s in enumerate(m["status"]):
        if s == "unassembled":
            continue
        bx, by = ax[:], ay[:]
        bx[0], by[0] = m["x"][k], m["y"][k]
        p = Pack(g)
        p.set_from_nodes(bx, by, nodes)
        assert max(abs(p.nz[j] - nodes[j][2]) + abs(p.nx[j] - nodes[j][0]) for j in range(3)) < 1e-9


def test_section_3b_speeds_are_1_2_3(generated):
    for preset in figures.PRESETS:
        v = generated[1]["sec3b"][preset]
        r = v["KG_cap_A"]["speed_ratio"]
        assert all(abs(a - b) < 1e-9 for a, b in zip(r, (1, 2, 3, 0, 0, 0))), r
        assert all(abs(a[1]) < 1e-9 for a in v["KG_cap_A"]["agents"])  # x only
        assert v["KG_cap_A"]["max_constraint_rate"] < 1e-12
        assert v["eq4_KG"]["max_constraint_rate"] < 1e-12
        assert any(abs(a - b) > 0.05 for a, b in zip(v["eq4_KG"]["speed_ratio"], (1, 2, 3, 0, 0, 0)))


def test_fig3_condition_numbers(generated):
    for preset in figures.PRESETS:
        v = generated[1]["fig3"][preset]
        assert 1.0 < v["nominal"]["J1"] < 50.0
        for s in v["singular"].values():
            assert s["J1"] > 1e12 and s["G"] < 10.0  # J1 singular; the 9 x 21 gradient is not
        j = v["J1_along_path_alpha0"]
        assert j[0] == pytest.approx(v["nominal"]["J1"]) and j[-2] > 1e6


def test_fig8_and_fig9(generated):
    n = generated[1]
    assert n["fig8"]["success"], n["fig8"]["failures"]
    assert set(n["fig9"]) >= set(runner.controller_names()) >= {"toggle"}
    for name in runner.controller_names():
        assert n["fig9"][name]["trials"] == 6
        assert n["fig9"][name]["first_below_s"]["n"] == 6
        # figures.json holds the first time below under its own name, and no "settle" with another meaning
        assert "settle_s" not in n["fig9"][name]
        assert n["fig9"][name]["stays_below_s"]["median"] >= n["fig9"][name]["first_below_s"]["median"]
    assert 1.0 < n["fig9"]["_stop_band_tilt_deg"] < 2.0  # +-5 mm band: under the 2 deg bound


def test_command(tmp_path, capsys):
    p = argparse.ArgumentParser()
    studies_cli.add_figures(p)
    assert studies_cli.do_figures(p.parse_args(["--out", str(tmp_path), "--only", "bound", "--only", "sec3b",
                                            "--quiet"])) == 0
    assert (tmp_path / "sec4b_error_bound.png").exists() and not (tmp_path / "fig5_lift_map.png").exists()
    assert studies_cli.do_figures(p.parse_args(["--out", str(tmp_path), "--only", "bound"])) == 0
    assert "Sec. IV.B: formula 2.50 deg" in capsys.readouterr().out
    from host.cli import PackError
    with pytest.raises(PackError):
        studies_cli.do_figures(p.parse_args(["--out", str(tmp_path), "--trials", "0"]))


def test_inward_step_matches_the_21d_corrector():
    # the fast kinematics' answer for a map's step equals the 21-D model's corrector (Sec. III.B)
    # followed along the same 2 mm in 20 substeps, even where the linearised sign differs
    import numpy as np
    from sim_harness.worlds import cspace
    g = geometry("paper-sim")
    ax, ay, nodes = fig_maps.level_configuration(g, [-81.6, 11.9, -19.2, 39.0, -9.8, 120.0])
    m = fig_maps.ring(g, ax, ay, nodes, 5, n=36)
    for k in range(0, 36, 5):
        if m["status"][k] != "ok":
            continue
        bx, by = ax[:], ay[:]
        bx[5], by[5] = m["x"][k], m["y"][k]
        u = np.array([nodes[2][0] - bx[5], nodes[2][1] - by[5]])
        u /= np.linalg.norm(u)
        n = np.array(nodes)
        for s in range(1, 21):
            a = np.column_stack([bx, by])
            a[5] += fig_maps.STEP_M * s / 20 * u
            n = cspace.solve_nodes_from_agents(a, n, g)
        assert np.allclose(n[:, 2] - np.array(nodes)[:, 2], m["dz"][k], atol=1e-9)


# ---- what a reader sees (issue 19, part 3) ---------------------------------------------------

def test_fig8_names_every_mark_and_the_times_that_matter(generated, seen):
    f = seen["fig8_obstacle_course.png"]
    for label in ("agent 0's path", "agent at start", "agent at end", "floor obstacle", "load at start",
                  "load at end", "load centre's path", "goal"):
        assert any(label in t for t in f["legend"]), (label, f["legend"])
    n = generated[1]["fig8"]
    assert "first below 2 deg: %.2f s" % n["first_below_2deg_s"] in f["legend"]
    assert any(t.startswith("stays below 2 deg from %.2f s" % n["settle_s"]) for t in f["legend"]), f["legend"]
    assert any(t.startswith("goal reached") and "%.1f s" % n["time_to_goal_s"] in t for t in f["legend"])
    top = f["axes"][0]
    assert not any(f["covered"][0]), "a legend lies over the top view (the start triangle)"
    assert top.get_title().endswith("top view")


def test_a_failed_run_says_when_and_why(tmp_path, seen):
    from sim_harness.failures import EXPLAIN
    from sim_harness.figures import plots
    from sim_harness.scenario import load
    run = runner.run(load("obstacle-course"), horizon_s=4.0)  # stopped long before the goal
    kinds = run.metrics.failures()
    assert "goal_not_reached" in kinds, kinds
    times = dict((k, t) for k, t, _ in plots.failure_times(run))
    assert times["goal_not_reached"] == pytest.approx(run.trace.t[-1])
    plots.run_figure(run, tmp_path / "failed.png")
    f = seen["failed.png"]
    assert any(t.startswith("FAILED goal_not_reached: %.2f s" % run.trace.t[-1]) for t in f["legend"]), f["legend"]
    assert any(t.startswith("goal not reached") for t in f["legend"])
    assert any(EXPLAIN["goal_not_reached"][0] in t for t in f["text"])  # the kind explained in words


def test_fig9_counts_whole_trials_and_names_its_time(generated, seen):
    f = seen["fig9_settle_histogram.png"]
    for ticks in f["yticks"]:
        assert ticks and all(float(v).is_integer() for v in ticks), ticks
    n = generated[1]["fig9"]
    for name in runner.controller_names():
        assert "median %.2f s" % n[name]["first_below_s"]["median"] in f["legend"]
    assert any("FIRST tick below 2 deg" in t for t in f["text"])
    assert not any(any(c) for c in f["covered"]), "a legend lies over the bars"


def test_monte_carlo_histogram_legend_and_ticks(tmp_path, seen):
    from sim_harness.figures import plots
    studies = {"toggle": [{"first_below_2deg_s": t} for t in (0.4, 0.42, 0.42, 0.5)] + [{"first_below_2deg_s": None}]}
    plots.first_below_histogram(studies, tmp_path / "h.png")
    f = seen["h.png"]
    assert "toggle median: 0.42 s" in f["legend"] and "toggle (5 trials, 1 never)" in f["legend"]
    assert all(float(v).is_integer() for v in f["yticks"][0])
    assert any("FIRST" in t for t in f["text"])


def test_lift_maps_have_a_key_and_readable_numbers(generated, seen):
    for name in ("fig5_lift_map.png", "fig6_lift_map_pair.png", "fig7_move_away.png"):
        f = seen[name]
        for word in ("grey:", "hollow:", "footprint", "load triangle", "rod", "circle an agent can stand on"):
            assert any(word in t for t in f["legend"]), (name, word, f["legend"])
        assert any(t.startswith("green") or "green" in t for t in f["legend"]), name
    assert any("node 2 rises" not in t and "outer ring, blue" in t for t in seen["fig6_lift_map_pair.png"]["legend"])
    # Fig. 5's 88% and the README's 95%: both on the figure, each said for what it counts
    n = generated[1]["fig5"]["paper-sim"][0]
    text = " ".join(seen["fig5_lift_map.png"]["text"])
    assert "%.0f%% of the circle" % (100 * n["lift_fraction"]) in text
    assert "(%.0f%% where no footprints overlap)" % (100 * n["lift_fraction_no_overlap"]) in text
    assert "README" in text and "95%" in text
    # the agents' numbers are outside every footprint (no marker on top of them) and inside the axes
    for preset in figures.PRESETS:
        g = geometry(preset)
        ax_, ay_, nodes = fig_maps.level_configuration(g, fig_maps.nominal_offsets(g))
        for x, y in fig_maps.label_positions(g, ax_, ay_, nodes):
            for i in range(6):
                assert math.hypot(x - ax_[i], y - ay_[i]) > g["agent_radius_m"], (preset, i)


def test_fig3_and_sec3b_read_without_the_paper(generated, seen):
    f3 = seen["fig3_singular.png"]
    side = [t for t in f3["text"] if t.startswith("agent")]
    assert "agents 2 & 4" in side and "agents 3 & 5" in side  # agents drawn on one spot share a label
    for boxes in f3["boxes"]:  # no two labels of a panel overlap
        for k, (t1, b1) in enumerate(boxes):
            for t2, b2 in boxes[k + 1:]:
                assert not b1.overlaps(b2), (t1, t2)
    ticks = [t for labels in f3["xticklabels"] for t in labels]
    assert "0.99" in ticks and any("nominal" in t for t in ticks)  # the path parameter t, not 1 - t
    sb = seen["sec3b_velocity.png"]
    for label in sb["legend"]:
        assert not any(notation in label for notation in ("K_G", "Eq.", "∩", "v_d")), label
    top = 0  # the top view: no label on the load triangle's edges
    assert sb["triangle"][top] is not None
    for text, box in sb["boxes"][top]:
        assert not any(box.contains(x, y) for x, y in sb["triangle"][top]), text
    assert any("vertical speed" in t for t, _ in sb["boxes"][top])
