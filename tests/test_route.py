"""The planned route (sim_harness.route): round the obstacles the pack cannot straddle, straight past
the rest; in the simulator, the courses and the relay."""
import math

import pytest

from host.relay import packconfig, relay as rl
from sim_harness.route import Route, RouteError, level_footprint_radius, must_go_round, straddle_gap
from shared_algo.params import geometry
from sim_harness.studies import courses
from sim_harness import runner, scenario
from sim_harness.studies.courses import obstacle_clearance
from tests.test_relay import KEY, Capture, decoded, snapshot, start
from host.relay.mocap import RigidBody
from shared_algo import wire

G = geometry("paper-sim")
WALL = [(1.45, -0.4), (1.55, -0.4), (1.55, 0.4), (1.45, 0.4)]  # 0.8 m across the way at x = 1.5


def test_what_must_be_gone_round_is_what_is_wider_across_the_way_than_the_straddle_gap():
    gap = straddle_gap(G)
    assert gap == pytest.approx(0.30)
    wide_beside = (1.0, 0.9, 0.16)  # 0.32 m across, anywhere: round it
    snug_in_the_way = (2.0, 0.1, 0.14)  # 0.28 m, 0.1 m off the line: only at full stretch
    snug_beside = (1.0, -0.6, 0.14)  # 0.28 m beside the way: the fields pass it
    small_in_the_way = (1.5, 0.0, 0.12)  # 0.24 m: passes under the load
    along = [(0.5, -0.05), (1.5, -0.05), (1.5, 0.05), (0.5, 0.05)]  # 1 m long, 0.1 m across
    discs = [wide_beside, snug_in_the_way, snug_beside, small_in_the_way]
    d, p = must_go_round((0, 0), (3, 0), discs, [along, WALL], G)
    assert d == [wide_beside, snug_in_the_way] and p == [WALL]
    # the same wall along the way to a goal straight up: now the long one is across it
    d, p = must_go_round((0, 0), (0, 3), [], [along, WALL], G)
    assert p == [along]


def along(r, x, y):
    """Arc length of the route at its point (x, y)."""
    for i in range(len(r.path) - 1):
        (x0, y0), (x1, y1) = r.path[i], r.path[i + 1]
        seg = math.hypot(x1 - x0, y1 - y0)
        if seg and abs(math.hypot(x - x0, y - y0) + math.hypot(x1 - x, y1 - y) - seg) < 1e-9:
            return r.s[i] + math.hypot(x - x0, y - y0)
    raise AssertionError("(%g, %g) is not on the route" % (x, y))


def test_nothing_to_go_round_is_the_straight_line_to_the_goal():
    r = Route((0.0, 0.0), (3.0, 1.0), [(1.0, 0.3, 0.1)], [], G)
    assert r.routed == 0 and r.path == [(0.0, 0.0), (3.0, 1.0)]
    assert r.carrot(0.7, 0.1) == (3.0, 1.0) and r.carrot(2.9, 1.0) == (3.0, 1.0)


def test_a_route_goes_round_a_wide_wall_clear_of_it_and_leads_the_pack_by_the_lookahead():
    goal = (3.0, 0.0)
    r = Route((0.0, 0.0), goal, [], [WALL], G)
    assert r.routed == 1 and r.path[0] == (0.0, 0.0) and r.path[-1] == goal
    fp = level_footprint_radius(G)
    clear = [obstacle_clearance(x, y, [], [WALL]) for x, y in r.path]
    assert min(clear) >= 0.5 * fp  # the centre never where the pack would sit on the wall
    beside = [abs(y) for x, y in r.path if 1.4 < x < 1.6]
    assert beside and min(beside) > 0.4 + 0.5 * fp  # it passes the wall beside its end, not through
    assert 3.0 < r.length_m < 4.5
    # following the route: each carrot lies lookahead along it, ahead of the last, and moves
    # continuously with the load
    prev = None
    for k in range(0, len(r.path), 3):
        x, y = r.path[k]
        cx, cy = r.carrot(x + 0.01, y - 0.01)
        if (cx, cy) != goal:
            assert r.s[k] + r.lookahead_m - 0.03 < along(r, cx, cy) < r.s[k] + r.lookahead_m + 0.03
        if prev is not None:
            assert along(r, cx, cy) >= along(r, *prev) - 1e-9
        prev = (cx, cy)
    a = r.carrot(*r.path[30])
    b = r.carrot(r.path[30][0] + 1e-4, r.path[30][1])
    assert math.hypot(a[0] - b[0], a[1] - b[1]) < 1e-3
    assert r.carrot(*goal) == goal


def test_no_way_round_and_a_goal_on_a_wide_obstacle_are_clear_errors():
    # a room with walls 0.4 m thick (a thin wall along the way could pass under the load)
    box = [[(-1.0, 1.0), (1.0, 1.0), (1.0, 1.4), (-1.0, 1.4)], [(-1.0, -1.4), (1.0, -1.4), (1.0, -1.0), (-1.0, -1.0)],
           [(1.0, -1.4), (1.4, -1.4), (1.4, 1.4), (1.0, 1.4)], [(-1.4, -1.4), (-1.0, -1.4), (-1.0, 1.4), (-1.4, 1.4)]]
    with pytest.raises(RouteError, match=r"route: no way from \(0.00, 0.00\) to the goal \(3.00, 0.00\) round the 4"):
        Route((0.0, 0.0), (3.0, 0.0), [], box, G)
    with pytest.raises(RouteError, match=r"route: the goal \(3.00, 0.00\) is within 0.27 m of an obstacle"):
        Route((0.0, 0.0), (3.0, 0.0), [(3.1, 0.0, 0.3)], [], G)
    # a pack that starts that close to one may still leave
    r = Route((0.0, 0.0), (3.0, 0.0), [(0.0, 0.35, 0.3)], [], G)
    assert r.routed == 1 and r.path[-1] == (3.0, 0.0)


def test_a_detour_that_would_cross_a_thin_wall_goes_round_it_too():
    # the goal in a closed box of 0.1 m walls: the straight line meets only the near wall
    # across (1.4 m); the top and bottom ones lie along it, but a way round the near wall
    # crosses them, so they are gone round as well, and then there is no way in
    box = [[(2.5, -0.7), (3.5, -0.7), (3.5, -0.6), (2.5, -0.6)], [(2.5, 0.6), (3.5, 0.6), (3.5, 0.7), (2.5, 0.7)],
           [(2.4, -0.7), (2.5, -0.7), (2.5, 0.7), (2.4, 0.7)], [(3.5, -0.7), (3.6, -0.7), (3.6, 0.7), (3.5, 0.7)]]
    d, p = must_go_round((0, 0), (3, 0), [], box, G)
    assert p == [box[2], box[3]]
    with pytest.raises(RouteError, match=r"no way from \(0.00, 0.00\) to the goal \(3.00, 0.00\) round the 4"):
        Route((0.0, 0.0), (3.0, 0.0), [], box, G)
    # open the box's far side: the route goes round and in from there, clear of every wall
    r = Route((0.0, 0.0), (3.0, 0.0), [], box[:3], G)
    assert r.routed == 3 and r.path[-1] == (3.0, 0.0)
    fp = level_footprint_radius(G)
    assert min(obstacle_clearance(x, y, [], box[:3]) for x, y in r.path) >= 0.5 * fp - 1e-9
    assert max(x for x, y in r.path) > 3.6  # in from the open side


def test_the_way_round_may_lie_far_beyond_the_start_and_goal():
    # a wall 100 m long with its one gap 10 m off the line: the grid covers the wall
    wall = [[(5.0, -50.0), (5.2, -50.0), (5.2, 9.25), (5.0, 9.25)], [(5.0, 10.75), (5.2, 10.75), (5.2, 50.0), (5.0, 50.0)]]
    r = Route((0.0, 0.0), (20.0, 0.0), [], wall, G)
    assert r.routed == 2 and 30.0 < r.length_m < 33.0
    at_wall = [y for x, y in r.path if 4.9 < x < 5.3]  # (a 0.25 m grid over this area)
    assert at_wall and all(9.25 < y < 10.75 for y in at_wall)  # through the gap


def test_scenario_route_field(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('[goal]\nxy = [2.0, 0.0]\nroute = "planned"\n')
    assert scenario.load(str(p)).route == "planned"
    assert scenario.load("balance").route == "straight"
    p.write_text('[goal]\nxy = [2.0, 0.0]\nroute = "curvy"\n')
    with pytest.raises(scenario.ScenarioError, match=r"s.toml: goal.route: unknown route 'curvy' \(known: straight, planned\)"):
        scenario.load(str(p))


def test_planned_run_with_nothing_to_go_round_is_the_straight_run_exactly():
    c = courses.make_course(0, seed=1)  # clutter: small discs only
    assert not any(must_go_round((0, 0), c.scenario.goal, c.scenario.discs, c.scenario.polygons, G))
    a = runner.run(c.scenario, controller="trim", horizon_s=6.0)
    c.scenario.route = "planned"
    b = runner.run(c.scenario, controller="trim", horizon_s=6.0)
    assert b.route is not None and b.route.routed == 0
    assert a.trace.agents == b.trace.agents and a.trace.nodes == b.trace.nodes


def test_a_goal_behind_a_wall_the_pack_cannot_straddle_is_reached_along_the_route():
    # course 2 of seed 1: the goal behind a 0.54 m wall, 0.13 m off the straight line. Straight
    # at it, the fields meet the wall and the pack stalls there (a local minimum); along the
    # route it goes round and arrives, levelled, with nothing touched.
    c = courses.make_course(2, seed=1)
    assert c.family == "behind" and not c.params["fits_under"]
    straight = courses.result(c, runner.run(c.scenario, controller="trim", record=False, stop=courses.doomed))
    assert not straight["success"] and "stalled" in straight["reasons"], straight["reasons"]
    c.scenario.route = "planned"
    run = runner.run(c.scenario, controller="trim", record=False, stop=courses.doomed)
    planned = courses.result(c, run)
    assert planned["success"], planned["reasons"]
    assert planned["min_obstacle_clearance_m"] > 0.05 and planned["carry_max_tilt_deg"] < 5.0
    assert run.route.routed == 1


def test_pack_file_route_field(tmp_path):
    p = tmp_path / "p.toml"
    p.write_text('[pack]\nroute = "wiggly"\n')
    with pytest.raises(packconfig.PackConfigError, match=r"p.toml: pack.route: expected one of straight, planned, got 'wiggly'"):
        packconfig.load(p)


def _relay_cfg(tmp_path, route):
    from tests.test_relay import make_cfg
    cfg = make_cfg(tmp_path)
    cfg.route = route
    cfg.obstacle_bodies.append(("wide", 0.3))
    return cfg


def _wide(x, y):
    return {"wide": RigidBody(21, "wide", (x, y, 0.0), (0, 0, 0, 1), True, 0.0)}


def _goal_dirs(cap):
    """Per robot port: the (goal_dx, goal_dy) of the measurements it was sent."""
    return {port: [(x[6], x[7]) for k, x in decoded(cap, port)] for port in range(6000, 6006)}


def test_relay_tells_the_robots_a_point_along_the_route_and_replans_when_an_obstacle_moves(tmp_path):
    ax, ay, hd, nodes = start()
    cx, cy = sum(n[0] for n in nodes) / 3, sum(n[1] for n in nodes) / 3
    clock = [10.0]
    straight, planned = Capture(), Capture()
    rl.Relay(_relay_cfg(tmp_path, "straight"), KEY, sock=straight).on_snapshot(
        snapshot(ax, ay, hd, nodes, extra=_wide(1.0, 0.0)))
    r = rl.Relay(_relay_cfg(tmp_path, "planned"), KEY, sock=planned, now=lambda: clock[0])
    r.on_snapshot(snapshot(ax, ay, hd, nodes, extra=_wide(1.0, 0.0)))
    s, p = _goal_dirs(straight), _goal_dirs(planned)
    for port in s:
        assert s[port] == [(round(2.0 - cx, 6), round(0.0 - cy, 6))]  # the goal itself
        (gx, gy), = p[port]
        assert math.hypot(gx, gy) == pytest.approx(0.6, abs=0.05)  # the carrot, lookahead ahead
        assert abs(math.degrees(math.atan2(gy, gx))) > 10  # turned off the line, round the disc
        assert p[port] == p[6000]  # the same for every robot
    assert r.plans == 1 and 2.0 < r.route.length_m < 3.5
    assert "route %.1f m round 1 (plan 1)" % r.route.length_m in rl.status_line(r.status())
    # the obstacle moves: not replanned within REPLAN_S, then replanned round it where it is
    clock[0] += 0.5
    r.on_snapshot(snapshot(ax, ay, hd, nodes, extra=_wide(1.0, -0.4)))
    assert r.plans == 1
    clock[0] += 0.6
    r.on_snapshot(snapshot(ax, ay, hd, nodes, extra=_wide(1.0, -0.4)))
    assert r.plans == 2 and r.route_discs[-1][:2] == (1.0, -0.4)
    clock[0] += 1.5
    r.on_snapshot(snapshot(ax, ay, hd, nodes, extra=_wide(1.0, -0.41)))  # moved 1 cm: kept
    assert r.plans == 2
    # the obstacle parked on the goal: no way there, the pack is stopped with the reason
    clock[0] += 1.5
    cap = Capture()
    r.sock = cap
    r.on_snapshot(snapshot(ax, ay, hd, nodes, extra=_wide(2.0, 0.1)))
    assert r.pack_stop.startswith("route: the goal (2.00, 0.00) is within")
    assert all(k == wire.COMMAND for port in range(6000, 6006) for k, _ in decoded(cap, port))  # stops only


@pytest.mark.parametrize("world", ["direct", "motive"])
def test_robots_on_micropython_reach_a_goal_behind_a_wide_disc_along_the_route(world):
    # course 30 of seed 1: the goal behind a disc 0.49 m across. Host-in-the-loop, the six
    # robots run trim as deployed (mpy); "motive": the relay plans the route from the disc's
    # tracked body, as in the lab, and tells each robot its own measurement along it.
    from host.standin import hil
    c = courses.make_course(30, seed=1)
    assert c.family == "behind" and c.params["disc_r_m"] > 0.2 and not c.scenario.polygons
    sc = c.scenario
    sc.route, sc.controller = "planned", "trim"
    s, trace = hil.run_hil(sc, world=world, mpy=True)
    assert s["success"], s["failures"]
    assert s["goal_error_m"] <= sc.goal_tol_m
    ref = runner.run(sc, stop=None)
    assert courses.result(c, ref)["success"]
    # the wire carries float32: over 100 s past an obstacle one of trim's yes/no decisions
    # (rest band, a return kept or not) comes out the other way a tick apart (here after 25 s),
    # and the runs part by millimetres from there
    assert hil.max_deviation_m(trace, ref.trace) < 0.01


def test_a_large_room_is_planned_on_a_coarser_grid_of_bounded_size():
    # the relay plans between mocap frames: the grid never exceeds MAX_CELLS, so even a search
    # that must visit every cell (no way) stays short
    from sim_harness.route import BORDER_M, MAX_CELLS, RESOLUTION_M
    near = Route((0.0, 0.0), (3.0, 0.0), [], [WALL], G)
    assert near.resolution_m == RESOLUTION_M
    r = Route((0.0, 0.0), (15.0, 15.0), [(7.5, 7.5, 0.4)], [], G)
    assert r.routed == 1 and r.resolution_m > RESOLUTION_M and r.path[-1] == (15.0, 15.0)
    side = 15.0 + 2 * BORDER_M
    assert (side / r.resolution_m + 1) ** 2 <= MAX_CELLS * 1.02
    assert min(math.hypot(x - 7.5, y - 7.5) for x, y in r.path) > 0.4 + 0.5 * level_footprint_radius(G)
