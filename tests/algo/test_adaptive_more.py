# `trim` (shared_algo/adaptive.py) where its earlier tests left it free (docs/MUTATION.md, the
# adaptive scope's survivors): an obstacle's push turned sideways against a goal that is not
# along an axis, head on, and not turned at all with trim_sideways = 0; carrying the load
# rigidly in y is no height evidence; a weak but right-way gain never turns it round; the pull
# round its node has the size its angle gives. Expected values are worked out from Eq. 6 (push
# k2 / clearance^2 straight away from the return) and the module's comments, not by the code.
# Runs under CPython (pytest) and MicroPython (tests/algo/run.py).

import math

from shared_algo.adaptive import TrimController  # first: compiling it wants the heap's room
from shared_algo import params

from controller_scene import A0, N, P, close, meas, rot

DT = 0.02
K2 = P["k2"]


def trim(**over):
    p = params.controller_params("paper-sim")
    p.update(over)
    return TrimController(0, p)


def diff(a, b):
    return (a[0] - b[0], a[1] - b[1])


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1]


def norm(a):
    return math.sqrt(dot(a, a))


# A goal 45 degrees off the axes, far; the agent level (resting: no balancing term), no pull
# round its node: the obstacle's push is then the difference of two steps, with and without it.
G = (math.sqrt(0.5), math.sqrt(0.5))
GOAL = (2.0 * G[0], 2.0 * G[1])
LEFT = (-G[1], G[0])
D = 0.06 + 0.10  # a return 10 cm from the footprint: Eq. 6's push is k2 / 0.1^2 = 0.04 m/s
PUSH = K2 / (0.10 * 0.10)


def push(k_over, obs_dir):
    """The velocity a return at distance D in direction obs_dir adds (trim, GOAL, level)."""
    o = (D * obs_dir[0], D * obs_dir[1])
    k = dict(trim_spread_speed=0.0, trim_null_band=0.0)
    k.update(k_over)
    with_obs = trim(**k).step(meas(A0, P["node_z"], goal=GOAL, obs=(o,)))
    without = trim(**k).step(meas(A0, P["node_z"], goal=GOAL))
    return diff(with_obs, without)


def test_a_push_against_a_diagonal_goal_turns_sideways_keeping_its_size():
    # ahead and 20 degrees to the left: Eq. 6 pushes back and to the right; turned, all of it
    # goes to the right (trim_sideways = 1: none of it holds the agent back), same size
    p = push({}, rot(G, math.radians(20.0)))
    assert close(dot(p, G), 0.0, 1e-9), p
    assert close(dot(p, LEFT), -PUSH, 1e-9), (p, PUSH)


def test_half_turned_with_trim_sideways_one_half():
    # a fraction f of the backward part is turned sideways: (1 - f) of it stays, and the
    # sideways part becomes sqrt(pl^2 + f pg^2), on its own side
    f = 0.5
    a = math.radians(20.0)
    pg = -PUSH * math.cos(a)  # Eq. 6's push, along the goal and to the left
    pl = -PUSH * math.sin(a)
    p = push({"trim_sideways": f}, rot(G, a))
    assert close(dot(p, G), (1.0 - f) * pg, 1e-9), (p, pg)
    assert close(dot(p, LEFT), -math.sqrt(pl * pl + f * pg * pg), 1e-9), (p, pl)


def test_head_on_it_steps_to_its_own_side_of_its_line_keeping_the_size():
    # straight ahead: to the side of its Fig. 10 line the agent is on (agent 0: y < 0, so of the
    # goal's left and right, the right: LEFT . (0, -1) < 0)
    p = push({}, G)
    assert close(dot(p, G), 0.0, 1e-9) and close(norm(p), PUSH, 1e-9), (p, PUSH)
    assert dot(p, LEFT) < 0.0 and p[1] < 0.0, p


def test_trim_sideways_zero_leaves_eq6s_push():
    # nearly head on (10 degrees to the right of the goal: Eq. 6 pushes back and to the left,
    # away from the agent's own side): with trim_sideways = 0 nothing is turned
    o = rot(G, math.radians(-10.0))
    p = push({"trim_sideways": 0.0}, o)
    assert close(p[0], -PUSH * o[0], 1e-9) and close(p[1], -PUSH * o[1], 1e-9), (p, o)


def test_carrying_the_load_rigidly_along_y_is_no_height_evidence():
    # the goal term moves the whole pack alike (goal minus load centre is every agent's), so a
    # level node that stays level while carrying says nothing about own height response
    k = trim(trim_spread_speed=0.0)
    for i in range(10):
        m = meas(A0, P["node_z"], goal=(0.0, 2.0))
        m.t = i * DT
        v = k.step(m)
        assert close(v[0], 0.0, 1e-12) and close(v[1], P["k3"], 1e-12), v
    assert k.g == k.trim_prior and k.vx == 0.0 and k.vy == 0.0, (k.g, k.vx, k.vy)


def test_a_weak_right_way_gain_never_turns_it_round():
    # the node rises 0.2 m per metre of own inward motion: towards still lifts, only weakly
    # (under trim_flip); the belief stays, and the agent keeps moving towards the projection
    k = trim()
    u = (N[0] - A0[0], N[1] - A0[1])
    u = (u[0] / norm(u), u[1] / norm(u))
    z = P["node_z"] - 0.05
    for i in range(60):
        m = meas(A0, z)
        m.t = i * DT
        v = k.step(m)
        z += 0.2 * dot(v, u) * DT
    assert k.lifts == 1 and k.flips == 0, (k.g, k.flips)
    assert 0.15 < k.g < 0.25 and k.sxx > k.trim_evidence, (k.g, k.sxx)
    assert dot(v, u) > 0.0


def test_the_pull_round_its_node_is_its_gain_times_the_angle_still_to_go():
    # agent 0 at 85 degrees off its node's radial line on its own side (clockwise), carrying
    # (goal far), the load centre -> node line 30 degrees off the x axis: 5 degrees short of
    # trim_spread_deg (90), a pull of trim_spread_gain * 5 degrees [m/s] (0.044, under
    # trim_spread_speed), round the node (across the node -> agent line), onwards (clockwise)
    radial = rot((1.0, 0.0), math.radians(30.0))  # load centre -> node
    c = (N[0] - 0.3 * radial[0], N[1] - 0.3 * radial[1])
    r = rot(radial, math.radians(-85.0))  # node projection -> agent
    a = (N[0] + 0.21 * r[0], N[1] + 0.21 * r[1])
    goal = (2.0, 0.0)
    k = trim()
    v = trim().step(meas(a, P["node_z"], goal=goal, c=c))
    v0 = trim(trim_spread_speed=0.0).step(meas(a, P["node_z"], goal=goal, c=c))
    p = diff(v, v0)
    want = k.trim_spread_gain * math.radians(5.0)
    assert close(dot(p, rot(r, -math.pi / 2)), want, 1e-9), (p, want)
    assert close(dot(p, r), 0.0, 1e-9), p


def test_own_motion_along_its_rod_is_capped_at_the_approach_speed_whatever_the_weight():
    # far below: the approach speed u is trim_speed (0.1 m/s) inwards; the balancing term goes
    # into the field weighted trim_weight and is then slowed to u, never sped up (v_max 0.5 so
    # that the speed limit does not do it instead)
    u = (N[0] - A0[0], N[1] - A0[1])
    u = (u[0] / norm(u), u[1] / norm(u))
    for w, inward in ((0.5, 0.05), (1.5, 0.1), (3.0, 0.1)):
        v = trim(v_max=0.5, trim_weight=w).step(meas(A0, P["node_z"] - 0.03))
        assert close(dot(v, u), inward, 1e-9) and close(norm(v), inward, 1e-9), (w, v)


def test_it_turns_back_when_towards_lifts_again_and_counts_both_flips():
    # where towards lowers (rise -1 per metre) it turns round; when the world turns back
    # (rise +1) so does its belief: two flips, and the node comes up to its height
    k = trim()
    u = (N[0] - A0[0], N[1] - A0[1])
    u = (u[0] / norm(u), u[1] / norm(u))
    z = P["node_z"] - 0.05
    for i in range(70):
        m = meas(A0, z)
        m.t = i * DT
        v = k.step(m)
        z += (-1.0 if i < 30 else 1.0) * dot(v, u) * DT
        if i == 29:
            assert k.lifts == -1 and k.flips == 1, (k.g, k.flips)
    assert k.lifts == 1 and k.flips == 2, (k.g, k.flips)
    assert abs(z - P["node_z"]) < P["z_tol"], z


def test_within_its_compression_margin_an_outward_push_goes_wholly_round_its_node():
    # agent 0 8 degrees off its radial line (2.9 cm from its Fig. 10 line, inside the 5 cm
    # margin), a return between it and its node: Eq. 6's push (0.04 m/s) points straight out,
    # which would lower the node; all of it is turned round the node, away from the line
    # (radial share 0, same size), and with that the agent leaves the margin fast enough that
    # the compression rule adds nothing: the command is the goal term plus the turned push
    th = math.radians(-8.0)
    out = (math.cos(th), math.sin(th))  # node projection -> agent
    a = (N[0] + 0.21 * out[0], N[1] + 0.21 * out[1])
    t = (out[1], -out[0])  # round the node, away from the line (towards y < 0, own side)
    v = trim(trim_spread_speed=0.0).step(
        meas(a, P["node_z"], goal=(2.0, 0.0), obs=((-D * out[0], -D * out[1]),)))
    want = (P["k3"] + PUSH * t[0], PUSH * t[1])
    assert close(v[0], want[0], 1e-9) and close(v[1], want[1], 1e-9), (v, want)


def test_nearly_head_on_it_still_steps_to_its_own_side():
    # 10 degrees to the right of the goal: Eq. 6 pushes back and a little to the left, but the
    # sideways share is under 0.3 of the backward one (head on): the agent steps to its own side
    # of its line (the right, for agent 0 here), with all of the push's size
    p = push({}, rot(G, math.radians(-10.0)))
    assert close(dot(p, G), 0.0, 1e-9) and close(dot(p, LEFT), -PUSH, 1e-9), (p, PUSH)


def test_a_rise_its_own_held_motion_explains_is_no_push():
    # a lost packet: 0.3 s without a measurement, the robot held 0.1 m/s inwards for hold_s
    # (0.25 s): 2.5 cm of own motion, which at the prior gain (0.5) lifts the node 1.25 cm. A
    # rise of just that is own doing, not a push, although it is over trim_jump (2 cm) of nothing
    k = trim()
    z = P["node_z"] - 0.05
    k.step(meas(A0, z))
    ds = k.trim_speed * k.hold_s
    m = meas(A0, z + k.trim_prior * ds)
    m.t = 0.3
    k.step(m)
    assert k.jumps == 0 and k.sxx > 0.0 and close(k.g, k.trim_prior, 1e-9), (k.jumps, k.g)


def test_carrying_it_caps_only_its_own_motion_along_the_rod_not_the_goal_term():
    # far below, the goal far along +x: the command is the goal term (k3 along x) plus own
    # motion along the rod capped at the approach speed u (trim_speed), the goal term untouched
    u = (N[0] - A0[0], N[1] - A0[1])
    u = (u[0] / norm(u), u[1] / norm(u))
    v = trim(v_max=0.5, trim_spread_speed=0.0).step(meas(A0, P["node_z"] - 0.03, goal=(2.0, 0.0)))
    own = (v[0] - P["k3"], v[1])
    assert close(own[0], 0.1 * u[0], 1e-9) and close(own[1], 0.1 * u[1], 1e-9), (v, own)
