"""The generated obstacle-course benchmark (pack courses): the generator, the success criteria,
the stall detector and the report."""
import argparse
import dataclasses
import json
import math
import random

from shared_algo import params
from shared_algo.params import N_AGENTS
from host import studies_cli
from sim_harness.studies import courses
from sim_harness import runner, scenario
from sim_harness.placement import check_start, start_configuration
from sim_harness.scenario import Scenario


def _fields(sc):
    return dataclasses.asdict(sc)


def test_generator_is_deterministic_and_covers_every_family():
    a = courses.generate(20, seed=1)
    b = courses.generate(20, seed=1)
    assert len(a) == 20
    assert [_fields(c.scenario) for c in a] == [_fields(c.scenario) for c in b]
    assert [c.params for c in a] == [c.params for c in b]
    # course k does not depend on how many are drawn
    assert [_fields(c.scenario) for c in courses.generate(6, seed=1)] == [_fields(c.scenario) for c in a[:6]]
    other = courses.generate(20, seed=2)
    assert [c.scenario.goal for c in other] != [c.scenario.goal for c in a]
    fams = {f: sum(1 for c in a if c.family == f) for f in courses.FAMILIES}
    assert set(fams) == {"clutter", "narrow", "behind", "past"} and min(fams.values()) >= 5
    for c in a:
        sc = c.scenario
        assert sc.discs or sc.polygons, c.name
        d = math.hypot(*sc.goal)
        assert 2.5 <= d <= 4.0 and 0.0 <= sc.tilt_deg <= 10.0
        assert sc.duration_s >= d / sc.controller_params()["k3"]
    assert {c.params["density_per_m2"] for c in a if c.family == "clutter"} == set(courses.DENSITIES)


def test_behind_obstacles_are_told_apart_by_whether_they_fit_under_the_load():
    # a node's two agents, each at its rod's reach on either side of the node, leave at most
    # 2 (reach - radius) between their footprints: 0.30 m on paper-sim
    g = params.geometry("paper-sim")
    gap = courses.straddle_gap(g)
    assert math.isclose(gap, 2 * (g["reach_m"] - g["agent_radius_m"])) and 0.29 < gap < 0.31
    behind = [c for c in courses.generate(40, seed=1) if c.family == "behind"]
    assert {c.params["fits_under"] for c in behind} == {True, False}
    for c in behind:
        w = 2 * c.params["disc_r_m"] if "disc_r_m" in c.params else c.params["wall_m"]
        assert c.params["width_m"] == w and c.params["fits_under"] == (w <= gap)


def test_every_start_is_valid_and_clear_of_obstacles():
    for c in courses.generate(24, seed=7):
        sc, g = c.scenario, c.scenario.geometry
        st = start_configuration(sc, random.Random(sc.seed))
        assert st.pack.worst_residual() < 1e-9, c.name
        assert check_start(g, st.ax, st.ay, st.nodes) is None, c.name  # no overlap, rods not vertical
        assert abs(st.pack.tilt_deg() - sc.tilt_deg) < 1e-6
        r = g["agent_radius_m"]
        for i in range(N_AGENTS):
            clear = courses.obstacle_clearance(st.ax[i], st.ay[i], sc.discs, sc.polygons) - r
            assert clear >= courses.CLEAR_M - 1e-9, (c.name, i, clear)
        fp = max(courses.footprint_radius(g, st.ax, st.ay, 0.0, 0.0), courses.level_footprint_radius(g))
        goal_clear = courses.obstacle_clearance(sc.goal[0], sc.goal[1], sc.discs, sc.polygons)
        assert goal_clear >= fp + courses.CLEAR_M - 1e-9, c.name
        if c.family == "narrow":
            width = 2 * courses.footprint_radius(g, st.ax, st.ay, 0.0, 0.0)
            assert 1.3 <= c.params["gap_m"] <= 1.6
            assert c.params["gap_m"] >= width + 2 * courses.GAP_MARGIN_M - 1e-9


def test_course_round_trips_through_a_scenario_file(tmp_path):
    c = courses.generate(3, seed=1)[2]
    path = tmp_path / (c.name + ".toml")
    path.write_text(courses.to_toml(c))
    back = scenario.load(path)
    want = _fields(c.scenario)
    got = _fields(back)
    for k in want:
        if k == "polygons":
            assert [[tuple(p) for p in poly] for poly in got[k]] == [[tuple(p) for p in poly] for poly in want[k]]
        else:
            assert got[k] == want[k], k


def _course(sc, family="hand-made"):
    return courses.Course(0, family, sc, {})


def _run(sc, controller="toggle"):
    return courses.run_course((0, _course(sc), controller))[2]


class _Push:
    """on_tick: at 5 s, agents 0 and 1 are shoved 5 cm away from their node (the lab's push)."""

    def __init__(self):
        self.tilt = None

    def __call__(self, t, pack):
        if self.tilt is not None or t < 5.0:
            return
        ax, ay = pack.ax[:], pack.ay[:]
        for i in (0, 1):
            dx, dy = ax[i] - pack.nx[0], ay[i] - pack.ny[0]
            d = math.hypot(dx, dy)
            ax[i] += 0.05 * dx / d
            ay[i] += 0.05 * dy / d
        assert pack.move_agents(ax, ay) == 1.0
        self.tilt = pack.tilt_deg()


def test_a_load_tilted_past_5_degrees_on_the_way_fails_on_tilt():
    sc = Scenario(name="pushed", tilt_deg=3.0, goal=(1.0, 0.0), duration_s=40.0, heading_deg=(0.0,) * 6)
    c = _course(sc)
    calm = courses.result(c, runner.run(sc, record=False))
    assert calm["success"] and calm["carry_max_tilt_deg"] < 2.0  # levelled, carried, arrived
    push = _Push()
    out = courses.result(c, runner.run(sc, record=False, on_tick=push))
    assert push.tilt > 5.0
    assert out["time_to_goal_s"] is not None  # it recovers and arrives, but the tilt went past 5
    assert out["reasons"] == ["tilt"] and not out["success"] and out["carry_max_tilt_deg"] > 5.0


def test_a_collision_is_a_failure_with_that_reason():
    # no repulsion (k2 = 0) and a disc in agent 0's way
    sc = Scenario(name="crash", tilt_deg=0.0, goal=(1.0, 0.0), duration_s=20.0, gains={"k2": 0.0},
                  heading_deg=(0.0,) * 6)
    st = start_configuration(sc, random.Random(sc.seed))
    sc.discs = [(st.ax[0] + 0.35, st.ay[0], 0.05)]
    out = _run(sc)
    assert "collision" in out["reasons"] and out["min_obstacle_clearance_m"] < 0.0


def _dead_end(duration_s):
    # a U of walls open towards the start, the goal behind its bottom
    walls = [[(1.6, -0.95), (1.7, -0.95), (1.7, 0.95), (1.6, 0.95)],
             [(0.75, 0.85), (1.7, 0.85), (1.7, 0.95), (0.75, 0.95)],
             [(0.75, -0.95), (1.7, -0.95), (1.7, -0.85), (0.75, -0.85)]]
    return Scenario(name="dead-end", tilt_deg=3.0, goal=(3.0, 0.0), duration_s=duration_s,
                    polygons=walls, heading_deg=(0.0,) * 6)


def test_a_boxed_in_pack_is_stalled_not_timed_out():
    out = _run(_dead_end(45.0))
    assert out["time_to_goal_s"] is None
    assert "stalled" in out["reasons"] and "timeout" not in out["reasons"]
    assert out["stalled"] and 10.0 < out["stalled_since_s"] < 35.0, out["stalled_since_s"]
    assert out["diagnosis"]["held"], out["diagnosis"]
    # the same course with too little time: still on its way, so a timeout, not a stall
    short = _run(_dead_end(12.0))
    assert "timeout" in short["reasons"] and "stalled" not in short["reasons"]
    assert not short["stalled"] and short["stalled_since_s"] is None


def test_small_benchmark_has_the_report_fields_on_any_worker_count(tmp_path, capsys):
    rep1 = courses.run_benchmark(["toggle", "trim"], n=4, seed=1, workers=1, limit_s=12.0)
    rep2 = courses.run_benchmark(["toggle", "trim"], n=4, seed=1, workers=2, limit_s=12.0)
    strip = lambda rep: [{k: v for k, v in r.items() if k != "wall_s"} for r in rep["runs"]]
    assert strip(rep1) == strip(rep2)
    assert rep1["courses"] == 4 and rep1["controllers"] == ["toggle", "trim"]
    for name in ("toggle", "trim"):
        p = rep1["per_controller"][name]
        for k in ("success_rate", "failures", "median_time_to_goal_s", "max_tilt_deg",
                  "min_agent_clearance_m", "min_obstacle_clearance_m", "stuck_modes", "families"):
            assert k in p, k
        assert set(p["families"]) == set(courses.FAMILIES)
        assert p["courses"] == 4
        split = p["behind_split"]
        assert split["fits_under"]["courses"] + split["go_round"]["courses"] == \
            p["families"]["behind"]["courses"]
    # 12 s is too short for any course: every run fails on time, by reason
    assert all(("timeout" in r["reasons"]) != ("stalled" in r["reasons"]) for r in rep1["runs"])
    assert {"best", "best_success_rate", "meets_95", "paper_lab_reference"} <= set(rep1)
    # the command
    ap = argparse.ArgumentParser()
    studies_cli.add_courses(ap)
    out = tmp_path / "c.json"
    args = ap.parse_args(["--controllers", "toggle", "--courses", "4", "--workers", "2", "--json", str(out),
                          "--limit-s", "12", "--quiet", "--export", str(tmp_path / "sc")])
    assert studies_cli.do_courses(args) == 0
    text = capsys.readouterr().out
    assert "toggle, route planned: " in text and "narrow" in text and "best: toggle" in text
    rep = json.loads(out.read_text())
    assert rep["per_controller"]["toggle"]["courses"] == 4 and rep["route"] == "planned"
    exported = sorted((tmp_path / "sc").glob("course-*.toml"))
    assert len(exported) == 4 and all(scenario.load(str(f)).route == "planned" for f in exported)


def test_a_collapsed_run_ends_early_with_the_same_verdict():
    # course 2 of seed 1 (the goal behind a 0.54 m wall): the toggle's pack drags a corner down
    # against the wall and stalls there. Ended once collapsed, the run must be judged exactly
    # as the full run is, and end well before the time limit.
    c = courses.make_course(2, seed=1)
    full = runner.run(c.scenario, controller="toggle", record=False)
    short = runner.run(c.scenario, controller="toggle", record=False, stop=courses.doomed)
    a, b = courses.result(c, full, "toggle"), courses.result(c, short, "toggle")
    assert not a["success"] and a["reasons"] == b["reasons"], (a["reasons"], b["reasons"])
    assert "stalled" in b["reasons"] and "tilt" in b["reasons"]
    assert short.metrics.t_end < 0.8 * c.time_limit_s < full.metrics.t_end
    # a run that succeeds is never stopped
    ok = courses.make_course(1, seed=1)  # a narrow passage every controller gets through
    r = runner.run(ok.scenario, controller="toggle", record=False, stop=courses.doomed)
    assert courses.result(ok, r, "toggle")["success"]
