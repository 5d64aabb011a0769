# `trim` near its Fig. 10 line (shared_algo/adaptive.py): an obstacle's outward push turns round
# the own node (never into that obstacle), and a null-motion pull brings the agent back round
# its node. A module of its
# own: with test_adaptive.py it would not compile in the robot's 64 KB heap.
# Runs under CPython (pytest) and MicroPython (tests/algo/run.py).

import math

from shared_algo import params
from shared_algo.adaptive import DEFAULTS
from shared_algo.controller import make_controller

from controller_scene import FAR_GOAL, N, P, meas


def trim(**over):
    p = params.controller_params("paper-sim")
    p.update(over)
    return make_controller("trim", 0, p)


def _near_line():
    # agent 0 (own side y < 0) 15 degrees off its radial line: 5.4 cm from its Fig. 10 line
    th = math.radians(-15.0)
    return (N[0] + 0.21 * math.cos(th), N[1] + 0.21 * math.sin(th)), (math.cos(th), math.sin(th))


def test_near_its_line_an_outward_push_swings_round_the_node():
    # an obstacle between the agent and its node pushes it straight out, away from its node:
    # near its line that would lower the node and swing the line (through the node) onto the
    # agent; trim turns that push round the node instead, away from the line
    a, out = _near_line()
    d = 0.06 + 0.10  # a return 10 cm from the footprint, towards the node
    obs = ((-out[0] * d, -out[1] * d),)
    m = meas(a, P["node_z"], goal=FAR_GOAL, obs=obs)
    plain = trim(trim_null_band=0.0).step(m)
    v = trim().step(m)
    free = trim().step(meas(a, P["node_z"], goal=FAR_GOAL))  # the same without the obstacle
    radial = lambda w: (w[0] - free[0]) * out[0] + (w[1] - free[1]) * out[1]  # push away from node
    assert radial(plain) > 0.03 and abs(radial(v)) < 0.1 * radial(plain), (plain, v, free)
    assert -v[1] > -plain[1] + 0.02, (plain, v)  # away from the line (own side is y < 0)


def test_near_its_line_a_null_motion_pulls_it_back_round_its_node():
    # nothing else brings an agent back from its line: the pull is round the node (no radial
    # share, so the node's height does not change), away from the line, at most trim_spread_speed
    a, out = _near_line()
    m = meas(a, P["node_z"], goal=FAR_GOAL)
    plain = trim(trim_spread_speed=0.0).step(m)
    v = trim().step(m)
    dx, dy = v[0] - plain[0], v[1] - plain[1]
    assert abs(dx * out[0] + dy * out[1]) < 1e-12, (dx, dy)
    assert -dy > 0.0 and (dx * dx + dy * dy) ** 0.5 <= DEFAULTS["trim_spread_speed"] + 1e-12, (dx, dy)
    far = (N[0] + 0.21 * 0.0, N[1] - 0.21)  # 90 degrees off: far from the line, no pull
    assert trim().step(meas(far, P["node_z"], goal=FAR_GOAL)) == trim(trim_spread_speed=0.0).step(
        meas(far, P["node_z"], goal=FAR_GOAL))


def test_near_its_line_a_push_is_not_turned_into_its_own_obstacle():
    # the obstacle lies between the node and the way round it (away from the line): turning its
    # outward push round the node would drive the agent into it. 5 mm from it, trim keeps Eq. 6's
    # push (away from the obstacle); with trim_turn_clear at min_clearance it turns it, into it
    a, out = _near_line()
    tx, ty = out[1], -out[0]  # round the node, away from the line (own side is y < 0)
    ox, oy = 0.3 * tx - out[0], 0.3 * ty - out[1]  # mostly towards the node, a little round
    n = (ox * ox + oy * oy) ** 0.5
    ox, oy = ox / n, oy / n
    d = 0.06 + 0.005
    m = meas(a, P["node_z"], goal=FAR_GOAL, obs=((ox * d, oy * d),))
    into = lambda w: w[0] * ox + w[1] * oy
    assert into(trim().step(m)) < -0.05, trim().step(m)
    old = trim(trim_turn_clear=params.CONTROLLER_DEFAULTS["min_clearance"]).step(m)
    assert into(old) > 0.01 and old[0] * old[0] + old[1] * old[1] > 0.09 ** 2, old  # full speed
    # 10 cm away the push is turned round the node as before
    far = meas(a, P["node_z"], goal=FAR_GOAL, obs=((ox * 0.16, oy * 0.16),))
    assert trim().step(far) == trim(trim_turn_clear=0.0).step(far)


def test_while_carrying_the_pull_round_the_node_is_always_on():
    # agent 0 at its nominal 60-degree spread, far from its line: carrying, it is pulled round
    # its node towards 90 degrees (no radial share); at the goal, balancing, it is left alone
    th = math.radians(-60.0)
    a = (N[0] + 0.21 * math.cos(th), N[1] + 0.21 * math.sin(th))
    out = (math.cos(th), math.sin(th))
    m = meas(a, P["node_z"], goal=FAR_GOAL)
    plain = trim(trim_spread_speed=0.0).step(m)
    v = trim().step(m)
    dx, dy = v[0] - plain[0], v[1] - plain[1]
    assert abs(dx * out[0] + dy * out[1]) < 1e-12, (dx, dy)
    tx, ty = out[1], -out[0]  # round the node, away from the line (towards 90 degrees)
    want = min(DEFAULTS["trim_spread_speed"], DEFAULTS["trim_spread_gain"] * math.radians(30.0))
    assert abs(dx * tx + dy * ty - want) < 1e-9, (dx, dy, want)
    at_goal = meas(a, P["node_z"])
    assert trim().step(at_goal) == trim(trim_spread_speed=0.0).step(at_goal) == (0.0, 0.0)
