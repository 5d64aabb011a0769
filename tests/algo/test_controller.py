# The paper's per-agent controller (Sec. IV.B, Eq. 6), checked on hand-built Measurements:
# balancing and the toggle rule, stop band, goal and obstacle terms, speed limit, registry.
# The compression rule of Fig. 10 is in test_compression_rule.py (one module would not compile
# within MicroPython's 64 KB heap). Runs under CPython (pytest) and MicroPython (tests/algo/run.py).

import math

from shared_algo import params
from shared_algo.controller import ToggleController, make_controller

from controller_scene import A0, FAR_GOAL, N, P, close, ctrl, meas, unit


# --- balancing term k1 * delta * v_b_hat and the toggle rule ---------------------------------

def test_below_height_moves_towards_node_at_k1():
    k = ctrl()
    z = P["node_z"] - 0.05
    vx, vy = k.step(meas(A0, z))
    ux, uy = unit(N[0] - A0[0], N[1] - A0[1])
    assert k.delta == 1
    assert close(vx, P["k1"] * ux) and close(vy, P["k1"] * uy), (vx, vy)


def test_above_height_moves_away_from_node():
    k = ctrl()
    vx, vy = k.step(meas(A0, P["node_z"] + 0.05))
    ux, uy = unit(N[0] - A0[0], N[1] - A0[1])
    assert k.delta == -1
    assert close(vx, -P["k1"] * ux) and close(vy, -P["k1"] * uy), (vx, vy)


def test_wrong_way_step_flips_delta():
    k = ctrl()
    z = P["node_z"] - 0.05
    k.step(meas(A0, z))
    assert k.delta == 1
    vx, vy = k.step(meas(A0, z - 0.01))  # meant to lift, the node went down
    assert k.delta == -1 and k.flips == 1
    ux, uy = unit(N[0] - A0[0], N[1] - A0[1])
    assert close(vx, -P["k1"] * ux) and close(vy, -P["k1"] * uy)
    k.step(meas(A0, z - 0.005))  # now it went up: keep going
    assert k.delta == -1 and k.flips == 1


def test_wrong_way_step_flips_delta_when_lowering():
    k = ctrl()
    z = P["node_z"] + 0.05
    k.step(meas(A0, z))
    assert k.delta == -1
    k.step(meas(A0, z + 0.01))  # meant to lower, the node went up
    assert k.delta == 1 and k.flips == 1


def test_right_way_step_does_not_flip():
    k = ctrl()
    z = P["node_z"] - 0.05
    for dz in (0.0, 0.01, 0.02, 0.025):
        k.step(meas(A0, z + dz))
        assert k.delta == 1 and k.flips == 0


def test_no_flip_inside_deadband():
    k = ctrl(toggle_deadband=0.005)
    z = P["node_z"] - 0.05
    k.step(meas(A0, z))
    k.step(meas(A0, z - 0.003))  # down, but within the deadband: noise, not evidence
    assert k.delta == 1 and k.flips == 0
    k.step(meas(A0, z - 0.003 - 0.01))  # clearly the wrong way
    assert k.delta == -1 and k.flips == 1


def test_a_step_in_the_band_is_no_evidence():
    k = ctrl()
    k.step(meas(A0, P["node_z"], goal=FAR_GOAL))  # level: not balancing
    k.step(meas(A0, P["node_z"] - 0.05))  # fell, but nobody tried to lift it
    assert k.delta == 1 and k.flips == 0


# --- stop band ---------------------------------------------------------------------------------

def test_stop_band_outputs_exactly_zero():
    k = ctrl()
    for z in (P["node_z"], P["node_z"] + 0.95 * P["z_tol"], P["node_z"] - 0.95 * P["z_tol"]):
        for goal in ((0.0, 0.0), (0.03, -0.02)):  # within goal_tol 0.05
            assert k.step(meas(A0, z, goal)) == (0.0, 0.0)
            assert k.at_rest and k.delta == 0


def test_level_but_not_at_goal_keeps_moving():
    k = ctrl()
    vx, vy = k.step(meas(A0, P["node_z"], FAR_GOAL))
    assert not k.at_rest and vx > 0.0


# --- goal term k3 * v_goal_hat -----------------------------------------------------------------

def test_goal_term_points_along_goal_at_k3():
    k = ctrl()
    vx, vy = k.step(meas(A0, P["node_z"], (0.6, -0.8)))
    assert close(vx, P["k3"] * 0.6) and close(vy, -P["k3"] * 0.8), (vx, vy)


def test_goal_term_slows_inside_goal_slow():
    k = ctrl()
    gd = 0.1  # inside goal_slow (0.15), outside goal_tol (0.05)
    vx, vy = k.step(meas(A0, P["node_z"], (0.6 * gd, -0.8 * gd)))
    s = P["k3"] * gd / P["goal_slow"]
    assert close(vx, s * 0.6) and close(vy, -s * 0.8), (vx, vy)
    prev = math.sqrt(vx * vx + vy * vy)
    for gd in (0.09, 0.07, 0.06):
        vx, vy = k.step(meas(A0, P["node_z"], (0.6 * gd, -0.8 * gd)))
        v = math.sqrt(vx * vx + vy * vy)
        assert v < prev
        prev = v


# --- obstacle term k2 * v_obs --------------------------------------------------------------------

def test_obstacle_on_plus_x_pushes_towards_minus_x():
    k = ctrl(k3=0.0)  # goal term off, goal far so the stop band does not apply
    d = 0.14
    vx, vy = k.step(meas(A0, P["node_z"], FAR_GOAL, obs=[(d, 0.0)]))
    c = d - P["agent_radius"]  # clearance = distance - agent_radius
    assert close(vx, -P["k2"] / (c * c)) and close(vy, 0.0), (vx, vy)


def test_obstacle_repulsion_is_inverse_square_of_clearance():
    k = ctrl(k3=0.0)
    v = []
    for c in (0.08, 0.16):
        vx, vy = k.step(meas(A0, P["node_z"], FAR_GOAL, obs=[(0.0, P["agent_radius"] + c)]))
        assert close(vx, 0.0) and vy < 0.0
        v.append(-vy)
    assert close(v[0] / v[1], 4.0, 1e-9)


def test_obstacle_clearance_is_capped_at_min_clearance():
    k = ctrl(k3=0.0, v_max=100.0)
    for d in (P["agent_radius"] + 0.005, P["agent_radius"], P["agent_radius"] - 0.02):  # too close, touching, inside
        vx, vy = k.step(meas(A0, P["node_z"], FAR_GOAL, obs=[(d, 0.0)]))
        assert close(vx, -P["k2"] / (P["min_clearance"] * P["min_clearance"]), 1e-9) and close(vy, 0.0), (d, vx)


def test_obstacle_returns_add_up():
    k = ctrl(k3=0.0)
    d = 0.14
    c = d - P["agent_radius"]
    vx, vy = k.step(meas(A0, P["node_z"], FAR_GOAL, obs=[(d, 0.0), (0.0, d)]))
    assert close(vx, -P["k2"] / (c * c)) and close(vy, -P["k2"] / (c * c))
    vx, vy = k.step(meas(A0, P["node_z"], FAR_GOAL, obs=[(d, 0.0), (-d, 0.0)]))
    assert close(vx, 0.0) and close(vy, 0.0)


# --- speed limit ---------------------------------------------------------------------------------

def test_speed_limit_caps_at_v_max_and_keeps_direction():
    k = ctrl()
    free = ctrl(v_max=1e9)
    m = meas(A0, P["node_z"] - 0.1, (1.0, 1.0), obs=[(0.08, 0.02), (0.0, 0.1)])
    vx, vy = k.step(m)
    fx, fy = free.step(m)
    assert math.sqrt(fx * fx + fy * fy) > P["v_max"]  # the limit matters here
    assert close(math.sqrt(vx * vx + vy * vy), P["v_max"])
    assert close(vx * fy - vy * fx, 0.0) and vx * fx + vy * fy > 0.0


def test_speed_never_exceeds_v_max():
    k = ctrl()
    for z in (P["node_z"] - 0.1, P["node_z"] + 0.1):
        for goal in ((1.0, 0.0), (-0.3, 0.4)):
            for d in (0.07, 0.1, 0.2):
                vx, vy = k.step(meas(A0, z, goal, obs=[(d, 0.0), (0.0, -d)]))
                assert math.sqrt(vx * vx + vy * vy) <= P["v_max"] * (1.0 + 1e-12)


# --- registry ------------------------------------------------------------------------------------

def test_make_controller_by_name():
    k = make_controller("toggle", 3, params.controller_params("paper-sim"))
    assert isinstance(k, ToggleController) and k.agent == 3 and k.side == 1


def test_make_controller_unknown_name_raises():
    try:
        make_controller("no-such-controller", 0, params.controller_params("paper-sim"))
    except ValueError as e:
        assert "no-such-controller" in str(e), str(e)
        return
    assert False, "no ValueError"
