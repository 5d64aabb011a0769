# The `trim` controller (shared_algo/adaptive.py) on hand-built Measurements: registry, approach
# law, stop band, the learned gain and its direction belief, pushes, packet loss, goal term.
# Runs under CPython (pytest) and MicroPython (tests/algo/run.py).

from shared_algo import params
from shared_algo.adaptive import DEFAULTS, TrimController
from shared_algo.controller import CONTROLLER_IDS, CONTROLLERS, make_controller

from controller_scene import A0, FAR_GOAL, N, P, close, meas, unit

DT = 0.02
U = unit(N[0] - A0[0], N[1] - A0[1])  # towards the node's projection


def trim(**over):
    p = params.controller_params("paper-sim")
    p.update(over)
    return make_controller("trim", 0, p)


def inward(v):
    return v[0] * U[0] + v[1] * U[1]


def world(k, z0, rise, n, t0=0.0):
    # n steps in a world where the node rises `rise` per metre of own inward motion
    z = z0
    v = (0.0, 0.0)
    for i in range(n):
        m = meas(A0, z)
        m.t = t0 + i * DT
        v = k.step(m)
        z += rise * inward(v) * DT
    return v


def test_registry():
    assert CONTROLLER_IDS[0] == "toggle"  # the toggle keeps wire id 0
    assert "trim" in CONTROLLERS
    k = trim()
    assert isinstance(k, TrimController) and k.name == "trim" and k.delta == 0


def test_far_below_moves_towards_node_at_full_speed():
    k = trim()
    v = k.step(meas(A0, P["node_z"] - 0.03))
    assert close(inward(v), DEFAULTS["trim_speed"], 1e-9) and k.delta == 1, v


def test_far_above_moves_away():
    k = trim()
    v = k.step(meas(A0, P["node_z"] + 0.03))
    assert close(inward(v), -DEFAULTS["trim_speed"], 1e-9) and k.delta == -1


def test_approach_slows_near_the_height():
    k = trim(trim_tau=0.2)
    err = 0.004  # rise err / tau wanted: slower than full speed this close
    v = k.step(meas(A0, P["node_z"] - err))
    want = err / (DEFAULTS["trim_prior"] * 0.2)
    assert want < DEFAULTS["trim_speed"]
    assert close(inward(v), want, 1e-9), (v, want)


def test_stop_band_with_hysteresis():
    k = trim()
    tol = P["z_tol"]
    assert k.step(meas(A0, P["node_z"] - 0.4 * tol)) == (0.0, 0.0)  # rests inside tol / 2
    assert k.step(meas(A0, P["node_z"] - 0.9 * tol)) == (0.0, 0.0)  # stays at rest inside tol
    assert inward(k.step(meas(A0, P["node_z"] - 1.2 * tol))) > 0.0  # moves outside it


def test_learns_the_gain_where_towards_lifts():
    k = trim()
    world(k, P["node_z"] - 0.05, 1.0, 15)
    assert 0.8 < k.g < 1.1 and k.lifts == 1 and k.flips == 0, k.g


def test_one_wrong_way_step_is_no_evidence():
    k = trim()
    z = P["node_z"] - 0.05
    k.step(meas(A0, z))
    m = meas(A0, z - 0.004)  # 4 mm of noise against the move
    m.t = DT
    v = k.step(m)
    assert k.lifts == 1 and k.flips == 0 and inward(v) > 0.0


def test_turns_round_where_towards_lowers_and_lifts_the_node():
    k = trim()
    z0 = P["node_z"] - 0.05
    v = world(k, z0, -1.0, 30)
    assert k.lifts == -1 and k.flips == 1, (k.g, k.flips)
    assert inward(v) < 0.0  # away from the projection: that lifts here


def test_a_push_restarts_the_estimate():
    k = trim()
    world(k, P["node_z"] - 0.05, 1.0, 10)
    m = meas(A0, P["node_z"] + 0.04)  # centimetres up in one step: not own doing
    m.t = 10 * DT
    k.step(m)
    assert k.jumps == 1 and k.sxx == 0.0 and k.lifts == 1


def test_a_lost_packet_counts_the_held_motion_up_to_the_timeout():
    k = trim()
    z = P["node_z"] - 0.05
    k.step(meas(A0, z))
    m = meas(A0, z + 0.005)
    m.t = 1.0  # 1 s of silence: the robot held its velocity for hold_s, then stopped
    k.step(m)
    ds = DEFAULTS["trim_speed"] * DEFAULTS["hold_s"]
    w0 = DEFAULTS["trim_prior_w"]
    want = (ds * 0.005 + w0 * DEFAULTS["trim_prior"]) / (ds * ds + w0)
    assert close(k.g, want, 1e-9), (k.g, want)


def test_goal_term_kept_and_not_counted_as_own_motion():
    k = trim(trim_spread_speed=0.0)  # (without the pull round the node while carrying)
    v = k.step(meas(A0, P["node_z"], goal=FAR_GOAL))  # level: goal term only
    assert close(v[0], P["k3"]) and close(v[1], 0.0)
    assert k.vx == 0.0 and k.vy == 0.0  # the pack moves rigidly: no height evidence

