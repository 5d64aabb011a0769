"""Scenario files a reviewer broke: each bad one is refused with one line naming the file and
the field (ScenarioError at load, PlacementError where the start is placed); good ones still
load and the built-ins run as before."""
import random

import pytest

from host.cli import main
from sim_harness.studies import montecarlo
from sim_harness import runner, scenario
from sim_harness.placement import PlacementError, obstacle_problem, start_configuration


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return p


def refused(p, *words):
    """The one-line ScenarioError of loading p; it names p and every word."""
    with pytest.raises(scenario.ScenarioError) as e:
        scenario.load(p)
    msg = str(e.value)
    assert "\n" not in msg and str(p) in msg, msg
    for w in words:
        assert w in msg, msg
    return msg


# ---- name, description, encoding -------------------------------------------------------
@pytest.mark.parametrize("name", ["a/b", "", ".hidden", "..", "a b", "x\\y"])
def test_a_name_unusable_as_a_file_name_is_refused(tmp_path, name):
    refused(write(tmp_path, 'name = "%s"\n' % name.replace("\\", "\\\\")), "name:")


@pytest.mark.parametrize("name", ["my-course", "course_01.v2", "A9"])
def test_a_file_name_safe_name_loads(tmp_path, name):
    assert scenario.load(write(tmp_path, 'name = "%s"\n' % name)).name == name


def test_the_name_defaults_to_the_file_stem(tmp_path):
    assert scenario.load(write(tmp_path, "seed = 2\n", "my-run.toml")).name == "my-run"


def test_description_must_be_a_string(tmp_path):
    refused(write(tmp_path, "description = 5\n"), "description", "expected a string")
    scenario.load(write(tmp_path, 'description = "fine"\n'))


def test_a_file_not_in_utf8_is_one_line(tmp_path):
    p = write(tmp_path, b'seed = 1\ndescription = "caf\xe9"\n')
    refused(p, "not valid UTF-8", "byte 27", "line 2")
    scenario.load(write(tmp_path, 'description = "caf\u00e9"\n'))  # UTF-8 is fine


# ---- controller ------------------------------------------------------------------------
@pytest.mark.parametrize("preset, z", [("paper-sim", 5.0), ("paper-sim", 0.3), ("lab", 0.11),
                                       ("lab", 0.05), ("lab", 0.47)])
def test_a_node_height_the_rods_cannot_reach_is_refused(tmp_path, preset, z):
    p = write(tmp_path, 'preset = "%s"\n[controller]\nnode_z = %r\n' % (preset, z))
    refused(p, "controller.node_z", "out of reach", preset)


def test_a_reachable_node_height_loads(tmp_path):
    sc = scenario.load(write(tmp_path, 'preset = "lab"\n[controller]\nnode_z = 0.40\n'))
    assert sc.controller_params()["node_z"] == 0.40


@pytest.mark.parametrize("text, words", [
    ("k1 = -0.08", ("controller: k1: must be >= 0, got -0.08",)),
    ("v_max = 0.0", ("controller: v_max: must be > 0",)),
    ("node_z = 0.0", ("controller: node_z: must be > 0",)),
    ("k2 = inf", ("controller.k2", "expected a number")),
    ("k3 = nan", ("controller.k3", "expected a number")),
])
def test_bad_gains_are_named(tmp_path, text, words):
    refused(write(tmp_path, "[controller]\n%s\n" % text), *words)


def test_controller_goal_tol_is_refused_in_favour_of_goal_tol_m(tmp_path):
    refused(write(tmp_path, "[controller]\ngoal_tol = 0.5\n"), "controller.goal_tol", "goal.tol_m")
    sc = scenario.load(write(tmp_path, "[goal]\nxy = [1.0, 0.0]\ntol_m = 0.5\n"))
    assert sc.controller_params()["goal_tol"] == 0.5


def test_preset_values_a_scenario_sets_win(tmp_path):
    # node_z, z_tol and agent_radius from [controller] override the preset's, visibly
    sc = scenario.load(write(tmp_path, "[controller]\nz_tol = 0.01\nnode_z = 0.25\nagent_radius = 0.07\n"))
    p = sc.controller_params()
    assert (p["z_tol"], p["node_z"], p["agent_radius"]) == (0.01, 0.25, 0.07)


# ---- sim.loss ---------------------------------------------------------------------------
def test_loss_is_below_one_as_for_pack_compare(tmp_path):
    refused(write(tmp_path, "[sim]\nloss = 1.0\n"), "sim.loss", "[0, 1)")
    refused(write(tmp_path, "[sim]\nloss = -0.1\n"), "sim.loss", "[0, 1)")
    assert scenario.load(write(tmp_path, "[sim]\nloss = 0.99\n")).loss == 0.99


# ---- polygons ---------------------------------------------------------------------------
@pytest.mark.parametrize("poly, words", [
    ("[[0, 0], [1, 1], [2, 2]]", ("zero area",)),
    ("[[0, 0], [1, 0], [2, 0], [3, 0]]", ("zero area",)),
    ("[[1, 1], [1, 1], [1, 1]]", ("zero area",)),
    ("[[2, 0], [3, 1], [3, 0], [2, 1]]", ("self-intersecting",)),         # a bow tie
    ("[[0, 0], [4, 0], [4, 4], [2, -1], [0, 4]]", ("self-intersecting",)),
    ("[[2, 0], [4, 0], [3, 0], [3, 1]]", ("self-intersecting",)),          # a spike back
])
def test_degenerate_polygons_are_refused_with_their_index(tmp_path, poly, words):
    p = write(tmp_path, "[[obstacles]]\ndisc = [5.0, 5.0, 0.1]\n[[obstacles]]\npolygon = %s\n" % poly)
    refused(p, "obstacles[1].polygon", *words)


def test_good_polygons_load(tmp_path):
    for poly in ("[[2, 0], [3, 0], [3, 1]]", "[[2, 0], [3, 0], [3, 1], [2, 1], [2, 0]]",  # closed ring
                 "[[2, 0], [4, 0], [4, 4], [3, 1], [2, 4]]"):                         # concave
        assert len(scenario.load(write(tmp_path, "[[obstacles]]\npolygon = %s\n" % poly)).polygons) == 1


# ---- starts in obstacles ----------------------------------------------------------------
def placement_error(sc, rng=None):
    with pytest.raises(PlacementError) as e:
        start_configuration(sc, rng)
    msg = str(e.value)
    assert "\n" not in msg, msg
    return msg


def test_a_start_inside_a_disc_is_refused_naming_file_and_obstacle(tmp_path):
    p = write(tmp_path, "[[obstacles]]\ndisc = [0.0, 0.0, 0.5]\n")
    msg = placement_error(scenario.load(p))
    assert msg.startswith(str(p) + ": start: agent ") and "inside obstacles[0] (clearance -0.1" in msg, msg


def test_a_start_inside_a_polygon_names_its_file_index(tmp_path):
    p = write(tmp_path, "[[obstacles]]\npolygon = [[3, 3], [4, 3], [4, 4]]\n"
                        "[[obstacles]]\ndisc = [5.0, 5.0, 0.1]\n"
                        "[[obstacles]]\npolygon = [[-1, -1], [1, -1], [1, 1], [-1, 1]]\n")
    assert "inside obstacles[2]" in placement_error(scenario.load(p))


def test_a_footprint_touching_an_obstacle_is_refused(tmp_path):
    sc = scenario.load("balance")
    st = start_configuration(sc)
    x, y = st.ax[4], st.ay[4]
    sc.discs = [(x + 0.1, y, 0.05)]  # 5 cm from the agent's centre: 1 cm into its footprint
    assert "agent 4 starts inside obstacles[0] (clearance -0.010 m" in placement_error(sc)
    sc.discs = [(x + 0.12, y, 0.05)]  # 1 cm clear
    assert obstacle_problem(sc, st.ax, st.ay) is None
    start_configuration(sc)


def test_a_planned_route_from_inside_an_obstacle_says_so_not_no_way(tmp_path):
    p = write(tmp_path, '[[obstacles]]\ndisc = [0.0, 0.0, 0.5]\n[goal]\nxy = [3.0, 0.0]\nroute = "planned"\n')
    with pytest.raises(PlacementError, match=r"start: agent \d starts inside obstacles\[0\]"):
        runner.run(scenario.load(p), record=False)


def test_explicit_agents_inside_an_obstacle_are_refused(tmp_path):
    st = start_configuration(scenario.load("balance"))
    pts = ", ".join("[%.6f, %.6f]" % (x, y) for x, y in zip(st.ax, st.ay))
    p = write(tmp_path, "[start]\nagents = [%s]\n[[obstacles]]\ndisc = [%.6f, %.6f, 0.02]\n"
              % (pts, st.ax[1], st.ay[1]))
    msg = placement_error(scenario.load(p))
    assert str(p) in msg and "start.agents: agent 1 starts inside obstacles[0]" in msg, msg


def test_random_starts_redraw_round_obstacles(tmp_path):
    # a disc where some draws put an agent: every start drawn clears it
    p = write(tmp_path, "[start]\nrandom = true\n[[obstacles]]\ndisc = [0.45, 0.0, 0.05]\n")
    sc = scenario.load(p)
    bare = scenario.load(write(tmp_path, "[start]\nrandom = true\n", "bare.toml"))
    hit = 0
    for seed in range(30):
        st = start_configuration(sc, random.Random(seed))
        assert obstacle_problem(sc, st.ax, st.ay) is None, seed
        first = start_configuration(bare, random.Random(seed))  # the draw without the disc
        hit += obstacle_problem(sc, first.ax, first.ay) is not None
    assert hit >= 5  # the disc was in the way of many first draws
    # one covering every placement: a clear error naming the file and the obstacle
    sc = scenario.load(write(tmp_path, "[start]\nrandom = true\n[[obstacles]]\ndisc = [0.0, 0.0, 0.5]\n"))
    msg = placement_error(sc)
    assert msg.startswith(str(sc.source) + ": start: no valid random start") and "obstacles[0]" in msg, msg


def test_a_monte_carlo_draw_into_an_obstacle_is_an_error_not_a_collision():
    sc = montecarlo.study_scenario(horizon_s=0.1)
    sc.discs = [(0.0, 0.0, 0.5)]
    with pytest.raises(PlacementError, match=r"^start: no valid random start .*obstacles\[0\]"):
        runner.run(sc, record=False, seed=montecarlo.trial_seed(1, 0))


# ---- built-ins and the command line -----------------------------------------------------
def test_builtins_load_start_clear_and_describe_their_tilt():
    import tomllib
    for name in scenario.names():
        sc = scenario.load(name)
        st = start_configuration(sc, random.Random(sc.seed))
        assert obstacle_problem(sc, st.ax, st.ay) is None, name
        doc = tomllib.loads((scenario.SCENARIO_DIR / (name + ".toml")).read_text())
        assert ("level" in doc["description"]) == (sc.tilt_deg == 0.0), name


def test_narrow_passage_description_matches_its_tilt():
    import tomllib
    doc = tomllib.loads((scenario.SCENARIO_DIR / "narrow-passage.toml").read_text())
    assert doc["start"]["tilt_deg"] == 5.0 and "5-degree tilt" in doc["description"]


@pytest.mark.parametrize("text, field", [
    ('name = "a/b"\n', "name"),
    ("description = 5\n", "description"),
    (b"seed = 1 # \xff\n", "not valid UTF-8"),
    ("[controller]\nnode_z = 5.0\n", "controller.node_z"),
    ("[controller]\ngoal_tol = 0.5\n", "controller.goal_tol"),
    ("[sim]\nloss = 1.0\n", "sim.loss"),
    ("[[obstacles]]\ndisc = [0.0, 0.0, 0.5]\n", "obstacles[0]"),
])
def test_pack_sim_refuses_with_one_line(tmp_path, capsys, text, field):
    p = write(tmp_path, text, "bad.toml")
    rc = main(["sim", "--scenario", str(p), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and "\n" not in err and err.startswith("pack: sim: "), err
    assert str(p) in err and field in err, err
    assert not list((tmp_path / "out").glob("*"))  # nothing written
