"""The closed loop: the paper's behaviour on the built-in scenarios, and what the metrics say."""
import math

from sim_harness import record, runner, scenario
from shared_algo.sensing import Measurement, sense


def test_balance_rebalances_below_2_degrees():
    r = runner.run(scenario.load("balance"))
    m = r.metrics
    # the paper's bar is 15 s over 1,000 trials; this one start takes 0.68 s, and the toggle's
    # first belief (towards the projection lifts, Sec. IV.B) is right for every agent: from the
    # first tick each node moves towards the desired height, no toggle ever flips
    assert m.first_below_s is not None and m.first_below_s < 1.0, m.first_below_s
    z = r.scenario.controller_params()["node_z"]
    for k in range(1, 6):
        for j in range(3):
            before, after = r.trace.nodes[k - 1][3 * j + 2], r.trace.nodes[k][3 * j + 2]
            assert abs(after - z) < abs(before - z), (k, j, before, after)
    assert [c.flips for c in r.controllers] == [0] * 6
    assert m.final_tilt_deg < 2.0
    assert m.max_residual_m < 1e-9 and m.node_jumps == 0 and m.compression_violations == 0
    assert m.node_height_error_m <= r.scenario.controller_params()["z_tol"] + 1e-3
    assert r.trace.tilt[0] > 9.99


def test_obstacle_course_reaches_goal_without_collision():
    r = runner.run(scenario.load("obstacle-course"))
    s = r.metrics.summary()
    assert s["success"], s["failures"]
    assert s["goal_error_m"] <= r.scenario.goal_tol_m + 1e-9
    assert s["min_obstacle_clearance_m"] > 0 and s["min_agent_clearance_m"] > 0


def test_agents_stop_once_level_and_at_goal():
    r = runner.run(scenario.load("balance"))
    last = r.trace.agents[-50:]
    assert max(abs(a - b) for a, b in zip(last[0], last[-1])) == 0.0
    assert all(c.at_rest for c in r.controllers)


def test_same_seed_same_run_other_seed_other_run():
    sc = scenario.load("balance")
    sc.random_start = True
    a = runner.run(sc, seed=5).trace
    b = runner.run(sc, seed=5).trace
    c = runner.run(sc, seed=6).trace
    assert a.agents == b.agents and a.tilt == b.tilt
    assert a.agents[0] != c.agents[0]


def test_every_controller_steps_once_per_tick():
    # six controllers, one step each per tick, and their velocities move the agents
    sc = scenario.load("obstacle-course")
    seen = []

    class Spy:
        name = "spy"

        def __init__(self, agent, params):
            self.agent = agent

        def step(self, m):
            seen.append((self.agent, m.node_z, m.n_obs))
            return 0.05, 0.0

    from shared_algo import controller
    controller.CONTROLLERS["spy"] = Spy
    try:
        r = runner.run(sc, controller="spy", horizon_s=0.2)
    finally:
        del controller.CONTROLLERS["spy"]
    assert len(seen) == 6 * 10
    assert r.trace.agents[-1][0] > r.trace.agents[0][0]  # everyone drove +x


def test_noise_and_loss_are_seeded():
    sc = scenario.load("balance")
    sc.noise_height_m = 0.002
    sc.loss = 0.2
    a = runner.run(sc, record=True)
    b = runner.run(sc, record=True)
    assert a.trace.tilt == b.trace.tilt
    clean = runner.run(scenario.load("balance"))
    assert a.trace.tilt != clean.trace.tilt


def test_trajectory_csv_round_trip(tmp_path):
    r = runner.run(scenario.load("balance"), horizon_s=1.0)
    p = record.write_csv(r, tmp_path / "t.csv")
    rows = record.read_csv(p)
    assert len(rows) == len(r.trace.t) == 51
    assert math.isclose(rows[-1]["tilt_deg"], r.trace.tilt[-1], abs_tol=1e-4)
    assert math.isclose(rows[0]["agent3_y_m"], r.trace.agents[0][7], abs_tol=1e-5)


def test_lab_rig_settles_into_its_band():
    r = runner.run(scenario.load("lab-balance"))
    band = r.scenario.controller_params()["z_tol"]
    assert r.metrics.node_height_error_m <= band + 1e-3
    assert r.metrics.max_residual_m < 1e-9


def test_trim_keeps_its_balancing_speed_beside_a_neighbour():
    # a neighbour 5 cm away across v_b (repulsion 0.16 m/s, across): the node is far below, so
    # trim moves towards its node's projection, pushed away from the neighbour too, and the
    # speed limit takes far less from its balancing than with the term unweighted; far from
    # everyone it moves at exactly the approach law's speed along v_b
    from shared_algo import params
    from shared_algo.adaptive import DEFAULTS
    from shared_algo.controller import make_controller
    p = params.controller_params("paper-sim")
    m = Measurement()
    m.node_dx, m.node_dy = 0.21, 0.0                  # v_b along +x
    m.centre_dx, m.centre_dy = 0.21 + 0.15, 0.26      # own side of the Fig. 10 line, far from it
    m.node_z = p["node_z"] - 0.03
    m.n_obs = 1
    m.obs_dx[0], m.obs_dy[0] = 0.0, -(p["agent_radius"] + 0.05)  # neighbour's footprint, -y
    rep = p["k2"] / 0.05 ** 2
    w = DEFAULTS["trim_weight"]
    sp = DEFAULTS["trim_speed"]
    for weight, want in ((w, w * sp), (1.0, sp)):
        q = dict(p, trim_weight=weight)
        vx, vy = make_controller("trim", 0, q).step(m)
        # the sum of the weighted balancing term and the repulsion, at the speed limit
        assert math.isclose(math.hypot(vx, vy), p["v_max"], rel_tol=1e-12)
        assert math.isclose(vy / vx, rep / want, rel_tol=1e-9), (weight, vx, vy)
    assert make_controller("trim", 0, p).step(m)[0] > 0.085 > 0.06 > vx  # 0.088 vs 0.053 m/s
    # no one near, close to the height: the weight does not speed up the approach law
    k = make_controller("trim", 0, dict(p, trim_prior=1.0))
    m.n_obs = 0
    err = 0.7 * p["z_tol"]  # outside the rest band, inside the approach law's slow band
    m.node_z = p["node_z"] - err
    vx, vy = k.step(m)
    u = err / (1.0 * DEFAULTS["trim_tau"])
    assert u < sp and abs(vx - u) < 1e-12 and abs(vy) < 1e-12, (vx, u)
