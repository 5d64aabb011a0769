"""Scenario files: the built-ins load, bad files get one-line errors naming the field."""
import pytest

from sim_harness import scenario
from sim_harness.placement import PlacementError, start_configuration


def test_builtins_load_and_start_assembled():
    assert {"balance", "obstacle-course", "narrow-passage", "lab-balance"} <= set(scenario.names())
    for name in scenario.names():
        sc = scenario.load(name)
        st = start_configuration(sc)
        assert max(abs(r) for r in st.pack.residuals()) < 1e-9, name
        assert abs(st.pack.tilt_deg() - sc.tilt_deg) < 1e-6, name


def write(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, field", [
    ("preset = 'moon'", "preset"),
    ("[start]\ntilt_deg = 'ten'", "start.tilt_deg"),
    ("[start]\ntilt_deg = 80.0", "start.tilt_deg"),
    ("[start]\ncentre = [1.0]", "start.centre"),
    ("[start]\ncolour = 'red'", "start.colour"),
    ("[goal]\nxy = [1.0, 'x']", "goal.xy"),
    ("[sim]\nrate_hz = 0.0", "sim.rate_hz"),
    ("[sim]\nloss = 1.5", "sim.loss"),
    ("[controller]\nk9 = 1.0", "controller.k9"),
    ("[controller]\nname = 'magic'", "controller.name"),
    ("[controller]\nname = 'oracle'\n[goal]\nxy = [2.0, 0.0]", "controller.name: 'oracle' only levels"),
    ("[[obstacles]]\ndisc = [1.0, 2.0, -1.0]", "obstacles[0].disc"),
    ("[[obstacles]]\npolygon = [[0.0, 0.0], [1.0, 0.0]]", "obstacles[0].polygon"),
    ("[[obstacles]]\nbox = [1.0]", "obstacles[0]"),
    ("seed = 1.5", "seed"),
    ("nonsense = 3", "nonsense"),
    ("name = 'a/b'", "name"),
    ("description = 5", "description"),
    ("[sim]\nloss = 1.0", "sim.loss"),
    ("[controller]\nnode_z = 5.0", "controller.node_z"),
    ("[controller]\ngoal_tol = 0.5", "controller.goal_tol"),
    ("[[obstacles]]\npolygon = [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]", "obstacles[0].polygon"),
])
def test_bad_field_is_named(tmp_path, text, field):
    p = write(tmp_path, text)
    with pytest.raises(scenario.ScenarioError) as e:
        scenario.load(p)
    msg = str(e.value)
    assert "\n" not in msg
    assert str(p) in msg and field in msg, msg


def test_not_toml_and_missing_file(tmp_path):
    p = write(tmp_path, "this is = = not toml")
    with pytest.raises(scenario.ScenarioError, match="not valid TOML"):
        scenario.load(p)
    with pytest.raises(scenario.ScenarioError, match="no such scenario"):
        scenario.load(tmp_path / "absent.toml")


def test_full_file_parses(tmp_path):
    p = write(tmp_path, """
name = "mine"
preset = "lab"
seed = 9
[start]
centre = [1.0, 2.0]
height_m = 0.38
tilt_deg = 4
spread_deg = [50, 55, 60, 65, 70, 60]
heading_deg = [0, 10, 20, 30, 40, 50]
[goal]
xy = [3, 2]
tol_m = 0.1
[[obstacles]]
disc = [2.0, 2.0, 0.1]
[[obstacles]]
polygon = [[0, 0], [1, 0], [1, 1]]
[sim]
duration_s = 5
sensor_range_m = 0.3
noise_height_m = 0.001
[controller]
name = "toggle"
k1 = 0.05
""")
    sc = scenario.load(p)
    assert sc.name == "mine" and sc.preset == "lab" and sc.seed == 9
    assert sc.centre == (1.0, 2.0) and sc.goal == (3.0, 2.0) and sc.goal_tol_m == 0.1
    assert sc.discs == [(2.0, 2.0, 0.1)] and len(sc.polygons) == 1
    assert sc.controller_params()["k1"] == 0.05
    st = start_configuration(sc)
    assert abs(st.pack.centre()[2] - 0.38) < 1e-9


def test_too_high_tilted_start_is_lowered_or_refused():
    sc = scenario.load("lab-balance")
    st = start_configuration(sc)
    assert st.height < sc.geometry["node_z_m"] and st.notes, "lab 10-degree start must be lowered"
    sc.height_m = 0.44
    with pytest.raises(PlacementError, match="start.height_m"):
        start_configuration(sc)


def test_explicit_agent_positions(tmp_path):
    sc = scenario.load("balance")
    st = start_configuration(sc)
    pts = ", ".join("[%.6f, %.6f]" % (x + 0.01 * (i % 2), y) for i, (x, y) in enumerate(zip(st.ax, st.ay)))
    sc2 = scenario.load(write(tmp_path, "preset = 'paper-sim'\n[start]\nagents = [%s]\n" % pts))
    st2 = start_configuration(sc2)
    assert max(abs(r) for r in st2.pack.residuals()) < 1e-9
    assert abs(st2.pack.tilt_deg() - 10.0) < 3.0  # near the pose the agents came from
    far = ", ".join("[%d.0, 0.0]" % (3 * i) for i in range(6))
    with pytest.raises(PlacementError, match="start.agents"):
        start_configuration(scenario.load(write(tmp_path, "[start]\nagents = [%s]\n" % far)))
    with pytest.raises(scenario.ScenarioError, match="start.agents"):
        scenario.load(write(tmp_path, "[start]\nagents = [[0.0, 0.0]]\n"))


def test_a_controllers_own_parameters_are_set_from_the_scenario_file(tmp_path):
    # trim's own parameters (shared_algo/adaptive.py DEFAULTS) are tunable like Eq. 6's gains
    from shared_algo.controller import make_controller
    p = tmp_path / "trim.toml"
    p.write_text('preset = "paper-sim"\n[controller]\nname = "trim"\ntrim_tau = 0.2\nk1 = 0.05\n')
    sc = scenario.load(p)
    q = sc.controller_params()
    assert q["trim_tau"] == 0.2 and q["k1"] == 0.05 and q["trim_speed"] == 0.10
    assert make_controller("trim", 0, q).trim_tau == 0.2
    # a misspelt one names the field and lists the real names
    p.write_text('preset = "paper-sim"\n[controller]\nname = "trim"\ntrim_tauu = 0.2\n')
    with pytest.raises(scenario.ScenarioError, match=r"controller\.trim_tauu: unknown controller parameter.*trim_tau,"):
        scenario.load(p)
