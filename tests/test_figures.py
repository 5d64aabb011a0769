"""`pack figures`: every figure is written and valid, and the numbers that matter hold."""
import argparse
import math

import pytest
from PIL import Image

from shared_algo.params import geometry
from host import studies_cli
from sim_harness.figures import maps as fig_maps, paper as figures, theory as fig_theory
from sim_harness import runner

PNGS = ("fig3_singular.png", "sec3b_velocity.png", "fig5_lift_map.png", "fig6_lift_map_pair.png",
        "fig7_move_away.png", "sec4b_error_bound.png", "fig8_obstacle_course.png",
        "fig9_settle_histogram.png")


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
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
        assert n["fig9"][name]["settle_s"]["n"] == 6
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
