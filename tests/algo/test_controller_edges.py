# The toggle controller at its edges: a fresh start, the bands at exactly their tolerance, a
# measurement repeated, degenerate geometry (nothing may raise), and the Fig. 10 barrier's
# strength inside the margin, k1 (1 - dist / margin), at its exact value. CPython (pytest) and
# MicroPython (tests/algo/run.py). Each test here kills mutants that tools/mutation.sh --scope
# controller found alive (docs/MUTATION.md). Expected values come from the parameters, never
# from the controller.

import math

from shared_algo import params

from controller_scene import A0, FAR_GOAL, N, P, close, ctrl, meas, rot

# exact binary fractions: a tolerance met exactly, not up to rounding
NODE_Z = 0.5
TOL = 0.0078125  # 2 ** -7 [m]


def test_a_new_or_reset_controller_has_applied_nothing():
    k = ctrl()
    # telemetry reports delta; before a measurement no toggle has been applied, none flipped
    assert (k.delta, k.flips, k.at_rest, k.gvx, k.gvy) == (0, 0, False, 0.0, 0.0)
    k.step(meas(A0, P["node_z"] - 0.05, FAR_GOAL))
    k.step(meas(A0, P["node_z"] - 0.06, FAR_GOAL))  # the wrong way: flipped
    assert k.delta == -1 and k.flips == 1 and k.gvx > 0.0
    k.reset()  # as the robot does at start
    assert (k.delta, k.flips, k.at_rest, k.gvx, k.gvy) == (0, 0, False, 0.0, 0.0)


def test_the_height_band_and_the_goal_are_closed_at_their_tolerance():
    k = ctrl(node_z=NODE_Z, z_tol=TOL, goal_tol=0.0625)
    for z in (NODE_Z - TOL, NODE_Z + TOL):  # exactly z_tol off: level
        for goal in ((0.0, 0.0), (0.0625, 0.0), (0.0, -0.0625)):  # exactly goal_tol off: there
            assert k.step(meas(A0, z, goal)) == (0.0, 0.0), (z, goal)
            assert k.at_rest and k.delta == 0 and (k.gvx, k.gvy) == (0.0, 0.0)
    vx, vy = k.step(meas(A0, NODE_Z - 2 * TOL, (0.0, 0.0)))  # outside the band: it balances
    assert k.delta == 1 and not k.at_rest and vx * vx + vy * vy > 0.0


def test_a_repeated_measurement_is_no_evidence_of_a_wrong_way_step():
    # the relay can send one mocap frame twice: the node did not move, the toggle must not flip
    k = ctrl()  # toggle_deadband 0, the default
    m = meas(A0, P["node_z"] - 0.05, FAR_GOAL)
    for _ in range(3):
        k.step(m)
        assert k.delta == 1 and k.flips == 0


def test_degenerate_geometry_gives_a_finite_command():
    free = ctrl().step(meas(A0, P["node_z"] - 0.05, FAR_GOAL))
    # the agent exactly under its node: no direction to balance in, the goal term alone (to
    # its own side of the Fig. 10 line it is on, faster than the barrier's k1)
    k = ctrl(k3=0.1, v_max=1.0)
    assert k.step(meas(N, P["node_z"] - 0.05, (0.0, -1.0))) == (0.0, -0.1)
    assert k.delta == 1
    # an obstacle return at the agent's own centre (a mocap glitch): no push, no error
    assert ctrl().step(meas(A0, P["node_z"] - 0.05, FAR_GOAL, obs=[(0.0, 0.0)])) == free
    # the node's floor projection on the load centre's: no Fig. 10 line, no error
    vx, vy = ctrl().step(meas(A0, P["node_z"], (0.6, -0.8), n=(0.0, 0.0)))
    assert close(vx, P["k3"] * 0.6) and close(vy, -P["k3"] * 0.8), (vx, vy)


def _across(agent, dist, th):
    """One step of `agent` dist [m] off its Fig. 10 line on its own side (the line rotated by
    th), level, the goal far along the line, an obstacle beyond it pushing it towards the line,
    no speed limit in the way: -> (velocity across the line towards own side, along it)."""
    s = params.side_of(agent)
    ux, uy = rot((1.0, 0.0), th)
    nx, ny = -s * uy, s * ux  # unit normal towards own side
    a = rot((0.5, s * dist), th)
    k = ctrl(agent, v_max=100.0)
    vx, vy = k.step(meas(a, P["node_z"], rot(FAR_GOAL, th), obs=[rot((0.0, s * 0.1), th)],
                         n=rot(N, th)))
    return vx * nx + vy * ny, vx * ux + vy * uy


def test_inside_the_margin_the_barrier_is_k1_times_the_share_of_it_left():
    margin = P["compression_margin"]
    for agent in (0, 1):
        for th in (0.0, 2.0, -0.7):
            for frac in (0.8, 0.5, 0.2, -0.5):  # dist / margin; below 0: across the line
                vn, vt = _across(agent, frac * margin, th)
                want = P["k1"] * (1.0 - frac)
                assert abs(vn - want) <= 1e-9, (agent, th, frac, vn, want)
                assert close(vt, P["k3"], 1e-9)  # along the line: the goal term, untouched
