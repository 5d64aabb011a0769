# sense() at its edges, with expected values worked by hand: empty state and measurement, the
# load centre of an uneven triangle, the sensor range met exactly, a return in an oblique
# direction, coincident bodies (nothing may raise), polygons: the even-odd test on a concave
# one, the nearest boundary point off the origin and past a vertex, and an agent inside one
# (pushed out the nearest way). CPython (pytest) and MicroPython (tests/algo/run.py). Each test
# here kills mutants that tools/mutation.sh --scope sensing found alive (docs/MUTATION.md).

from shared_algo.params import MAX_OBS, N_AGENTS
from shared_algo.sensing import Measurement, PackState, inside_polygon, nearest_on_polygon, sense

RANGE = 0.5  # exact binary fractions: the range met exactly, not up to rounding
RADIUS = 0.125
SQUARE = ((1.0, 0.0), (2.0, 0.0), (2.0, 1.0), (1.0, 1.0))  # 1 m square, 1 m off the origin


def close(a, b, tol=1e-12):
    return abs(a - b) <= tol


def alone():
    """Agent 0 at the origin; every other agent 100 m away and apart; nodes of an uneven
    triangle."""
    s = PackState()
    for k in range(1, N_AGENTS):
        s.ax[k], s.ay[k] = 100.0 * k, 100.0
    s.nx[:] = [0.0, 0.375, 0.125]
    s.ny[:] = [0.0, 0.0, 0.375]
    s.nz[:] = [0.4, 0.5, 0.6]
    return s


def look(s, i=0):
    return sense(s, i, RANGE, RADIUS, Measurement())


def rets(m):
    return [(m.obs_dx[k], m.obs_dy[k]) for k in range(m.n_obs)]


def test_a_new_state_and_measurement_hold_nothing():
    s = PackState()
    assert (s.ax, s.ay, s.heading) == ([0.0] * N_AGENTS, [0.0] * N_AGENTS, [0.0] * N_AGENTS)
    assert (s.nx, s.ny, s.nz) == ([0.0] * 3, [0.0] * 3, [0.0] * 3)
    assert (s.goal_x, s.goal_y, s.t, s.discs, s.polys) == (0.0, 0.0, 0.0, [], [])
    m = Measurement()
    assert (m.t, m.heading, m.node_dx, m.node_dy, m.node_z, m.centre_dx, m.centre_dy,
            m.goal_dx, m.goal_dy, m.n_obs) == (0.0,) * 9 + (0,)
    assert m.obs_dx == [0.0] * MAX_OBS and m.obs_dy == [0.0] * MAX_OBS


def test_the_load_centre_is_the_mean_of_three_uneven_nodes():
    s = alone()
    s.goal_x, s.goal_y = 1.0, 1.0
    m = look(s)
    assert close(m.centre_dx, 0.5 / 3.0) and close(m.centre_dy, 0.125), (m.centre_dx, m.centre_dy)
    assert close(m.goal_dx, 1.0 - 0.5 / 3.0) and close(m.goal_dy, 0.875)


def test_a_body_exactly_at_the_range_is_seen_and_its_return_points_at_it():
    s = alone()
    s.ax[1], s.ay[1] = 0.375, 0.5  # centre 0.625 away (3-4-5): its footprint exactly at 0.5
    got = rets(look(s))
    assert len(got) == 1 and close(got[0][0], 0.3) and close(got[0][1], 0.4), got
    s = alone()
    s.discs = [(0.0, -0.75, 0.25)]  # a disc whose surface is exactly 0.5 away
    got = rets(look(s))
    assert len(got) == 1 and close(got[0][0], 0.0) and close(got[0][1], -0.5), got
    s = alone()
    s.polys = [((0.5, -1.0), (1.0, -1.0), (1.0, 1.0), (0.5, 1.0))]  # an edge exactly 0.5 away
    assert rets(look(s)) == [(0.5, 0.0)]


def test_coincident_bodies_raise_nothing():
    s = alone()
    s.ax[1], s.ay[1] = 0.0, 0.0  # another agent reported at the same point (a mocap glitch)
    s.discs = [(0.0, 0.0, 0.1)]  # and a disc centred on it
    assert look(s).n_obs == 0


def test_the_even_odd_rule_on_a_concave_polygon():
    # a U open to +y: the notch (1 < x < 2, y > 1) is outside
    u = ((0.0, 0.0), (3.0, 0.0), (3.0, 3.0), (2.0, 3.0), (2.0, 1.0), (1.0, 1.0), (1.0, 3.0),
         (0.0, 3.0))
    for p, want in (((0.5, 0.5), True), ((1.5, 0.5), True), ((2.5, 2.5), True), ((0.5, 2.5), True),
                    ((1.5, 2.0), False), ((1.5, 3.5), False), ((-0.5, 0.5), False),
                    ((3.5, 2.0), False), ((1.5, -0.5), False)):
        assert inside_polygon(p[0], p[1], u) is want, (p, want)
    # a dart, every edge slanted: inside between the crossings worked out by hand
    dart = ((0.0, 0.0), (4.0, 1.0), (0.0, 2.0), (1.0, 1.0))
    for p, want in (((0.5, 0.75), False), ((1.0, 0.75), True), ((2.9, 0.75), True),
                    ((3.1, 0.75), False), ((0.4, 1.5), False), ((0.6, 1.5), True),
                    ((1.9, 1.5), True), ((2.1, 1.5), False)):
        assert inside_polygon(p[0], p[1], dart) is want, (p, want)
    # a right triangle whose slanted edge rises 2 m over 4 m (not 1 m: a slope written upside
    # down, dx * dy for dx / dy, gives the same crossing when dy is +-1): at y = 1 the edge is
    # at x = 2
    tri = ((0.0, 0.0), (4.0, 0.0), (0.0, 2.0))
    for p, want in (((1.5, 1.0), True), ((1.9, 1.0), True), ((2.1, 1.0), False),
                    ((3.0, 0.25), True), ((3.75, 0.25), False)):
        assert inside_polygon(p[0], p[1], tri) is want, (p, want)


def test_the_nearest_boundary_point_off_the_origin():
    for p, want in (((1.5, -0.5), (1.5, 0.0)),   # below the bottom edge
                    ((2.25, 0.75), (2.0, 0.75)),  # right of the right edge
                    ((1.25, 1.5), (1.25, 1.0)),   # above the top edge
                    ((2.5, 0.125), (2.0, 0.125)),  # near the bottom edge's line, past its end
                    ((0.5, -0.5), (1.0, 0.0)),    # past a vertex: the vertex
                    ((1.5, 0.25), (1.5, 0.0))):   # inside: the nearest edge
        q = nearest_on_polygon(p[0], p[1], SQUARE)
        assert close(q[0], want[0]) and close(q[1], want[1]), (p, q, want)
    dup = ((1.0, 0.0), (2.0, 0.0), (2.0, 0.0), (2.0, 1.0))  # a repeated vertex: an edge of 0 m
    q = nearest_on_polygon(2.5, -0.5, dup)
    assert close(q[0], 2.0) and close(q[1], 0.0), q


def test_an_agent_inside_a_polygon_is_pushed_out_the_nearest_way():
    # one contact return, 0.1 mm long, pointing away from the nearest edge: Eq. 6's repulsion
    # (away from the return) then points out through that edge
    for a, out in (((1.875, 0.5), (1.0, 0.0)), ((1.5, 0.75), (0.0, 1.0)),
                   ((1.25, 0.5), (-1.0, 0.0))):
        s = alone()
        s.ax[0], s.ay[0] = a
        s.polys = [SQUARE]
        got = rets(look(s))
        assert len(got) == 1, got
        assert close(got[0][0], -1e-4 * out[0]) and close(got[0][1], -1e-4 * out[1]), (a, got)
    s = alone()
    s.ax[0], s.ay[0] = 1.5, 0.0  # on the boundary, counted inside: a return, no error
    s.polys = [SQUARE]
    assert look(s).n_obs == 1
