# The compression rule of Fig. 10 (Sec. VI.B): an agent must not cross the line through its
# node's and the load centre's floor projections. Agent 2j belongs on the clockwise side of the
# ray centre -> node, agent 2j+1 on the counter-clockwise side (params.side_of).
# Runs under CPython (pytest) and MicroPython (tests/algo/run.py).

import math

from shared_algo import params

from controller_scene import A0, C, FAR_GOAL, N, P, close, ctrl, meas, rot


def own_normal(agent, th=0.0):
    # unit normal to the line C -> N, pointing to the agent's own side
    ux, uy = rot((1.0, 0.0), th)
    s = params.side_of(agent)
    return -s * uy, s * ux


def test_side_of_agents():
    assert params.side_of(0) == -1 and params.side_of(1) == 1
    assert params.side_of(4) == -1 and params.side_of(5) == 1
    # agent 0 at A0 is on its own (clockwise) side: nothing holds it back
    nx, ny = own_normal(0)
    assert (A0[0] - C[0]) * nx + (A0[1] - C[1]) * ny > 0.0


def place(agent, dist, th):
    # a point 0.5 m out along the (rotated) ray, `dist` off the line towards the own side
    return rot((0.5, params.side_of(agent) * dist), th)


def across(agent, th, gap=0.1):
    # an obstacle return `gap` beyond the agent on its own side: it pushes towards the line
    return rot((0.0, params.side_of(agent) * gap), th)


def step(agent, dist, th, obs, **overrides):
    # one step, level, goal far along the ray; returns (v across to own side, v along the ray)
    k = ctrl(agent, **overrides)
    vx, vy = k.step(meas(place(agent, dist, th), P["node_z"], rot(FAR_GOAL, th), obs=obs,
                         n=rot(N, th)))
    nx, ny = own_normal(agent, th)
    ux, uy = rot((1.0, 0.0), th)
    return vx * nx + vy * ny, vx * ux + vy * uy


MARGIN = P["compression_margin"]
K1 = P["k1"]
K2 = P["k2"]
RADIUS = P["agent_radius"]
ANGLES = (0.0, 2.0, -0.7)


def test_near_the_line_no_velocity_across_it():
    # inside the margin, an obstacle on the own side pushes towards (and across) the line
    for agent in (0, 1, 4, 5):
        for th in ANGLES:
            vn, vt = step(agent, 0.2 * MARGIN, th, [across(agent, th)])
            assert vn >= -1e-12, (agent, th, vn)
            assert vt > 0.0  # still slides along the line towards the goal


def test_near_the_line_moving_away_is_not_slowed():
    c = math.sqrt(K2 / (2.0 * K1))  # a push away from the line at twice the balancing speed
    for agent in (0, 1):
        for th in ANGLES:
            vn, vt = step(agent, 0.2 * MARGIN, th, [across(agent, th, -(RADIUS + c))],
                          k3=0.0, v_max=1.0)
            assert vn >= K2 / (c * c) - 1e-12, (agent, th, vn)
            assert close(vt, 0.0)


def test_far_from_the_line_nothing_changes():
    gap = 0.14
    c = gap - RADIUS
    for agent in (0, 1):
        for th in ANGLES:
            vn, vt = step(agent, 2.0 * MARGIN, th, [across(agent, th, gap)], k3=0.0)
            assert close(vn, -K2 / (c * c)) and close(vt, 0.0), (agent, th, vn, vt)


def test_across_the_line_is_pushed_back():
    for agent in (0, 1, 4, 5):
        for th in ANGLES:
            for obs in ([], [across(agent, th)]):  # with and without a push further across
                vn, vt = step(agent, -0.6 * MARGIN, th, obs)
                assert vn > 0.0, (agent, th, obs, vn)
