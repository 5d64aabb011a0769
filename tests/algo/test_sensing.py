# sense(): full pack state -> one agent's Measurement (Sec. II.A, IV.B), on hand-built states:
# node, centre and goal vectors; obstacle returns in and out of range; the MAX_OBS nearest.
# The information limit is in test_information_limit.py (two modules keep each one compiling
# within MicroPython's 64 KB heap). Runs under CPython (pytest) and MicroPython (tests/algo/run.py).

import math

from shared_algo.params import MAX_OBS, N_AGENTS
from shared_algo.sensing import Measurement, nearest_on_polygon, sense

from sensing_scene import FAR, RADIUS, RANGE, close, look, returns, state


def test_node_centre_and_goal_vectors():
    s = state()
    for i in range(N_AGENTS):
        m = look(s, i)
        j = i >> 1
        cx = (s.nx[0] + s.nx[1] + s.nx[2]) / 3.0
        cy = (s.ny[0] + s.ny[1] + s.ny[2]) / 3.0
        assert close(m.node_dx, s.nx[j] - s.ax[i]) and close(m.node_dy, s.ny[j] - s.ay[i])
        assert m.node_z == s.nz[j]
        assert close(m.centre_dx, cx - s.ax[i]) and close(m.centre_dy, cy - s.ay[i])
        assert close(m.goal_dx, 1.0 - cx) and close(m.goal_dy, 2.0 - cy)
        assert m.t == 12.5 and m.heading == s.heading[i]


def test_sense_returns_the_measurement_it_filled():
    m = Measurement()
    assert sense(state(), 0, RANGE, RADIUS, m) is m


def test_other_agent_in_range_is_its_nearest_footprint_point():
    m = look(state())
    # agent 1 is 0.36 m straight up (+y): its footprint's nearest point is 0.30 m up
    assert m.n_obs == 1
    assert close(m.obs_dx[0], 0.0) and close(m.obs_dy[0], 0.36 - RADIUS)


def test_agents_out_of_range_are_not_seen():
    s = state()
    s.ay[1] = -0.18 + RADIUS + RANGE + 0.001  # footprint 1 mm beyond the range
    assert look(s).n_obs == 0
    s.ay[1] = -0.18 + RADIUS + RANGE - 0.001  # 1 mm inside
    assert look(s).n_obs == 1
    for k in range(2, N_AGENTS):  # the far agents see nobody
        assert look(s, k).n_obs == 0


def test_discs_in_range_appear_as_nearest_surface_points():
    s = state()
    s.ax[1], s.ay[1] = FAR, FAR
    s.discs = [(0.4 + 0.3, -0.18, 0.1), (0.4, -0.18 - 0.5, 0.2), (3.0, 3.0, 0.1)]
    m = look(s)
    assert returns(m) == sorted([(0.2, 0.0), (0.0, -0.3)]), returns(m)


def test_disc_at_the_range_edge():
    s = state()
    s.ax[1], s.ay[1] = FAR, FAR
    s.discs = [(0.4 - 0.1 - RANGE + 1e-6, -0.18, 0.1)]
    assert look(s).n_obs == 1
    s.discs = [(0.4 - 0.1 - RANGE - 1e-6, -0.18, 0.1)]
    assert look(s).n_obs == 0


def test_overlapping_disc_gives_a_return_at_contact():
    s = state()
    s.ax[1], s.ay[1] = FAR, FAR
    s.discs = [(0.4 + 0.05, -0.18, 0.1)]  # own centre inside the disc
    m = look(s)
    assert m.n_obs == 1 and m.obs_dx[0] > 0.0 and close(m.obs_dy[0], 0.0)
    assert m.obs_dx[0] <= 1e-3


def test_polygons_in_range_appear_as_nearest_boundary_points():
    s = state()
    s.ax[1], s.ay[1] = FAR, FAR
    x, y = 0.4, -0.18
    wall = [(x + 0.25, y - 0.1), (x + 0.45, y - 0.1), (x + 0.45, y + 0.1), (x + 0.25, y + 0.1)]
    corner = [(x - 0.3, y + 0.3), (x - 0.5, y + 0.3), (x - 0.3, y + 0.5)]  # nearest: a vertex
    far = [(x + 0.6, y), (x + 0.8, y), (x + 0.7, y + 0.1)]
    s.polys = [wall, corner, far]
    assert returns(look(s)) == sorted([(0.25, 0.0), (-0.3, 0.3)]), returns(look(s))


def test_nearest_on_polygon():
    sq = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    qx, qy = nearest_on_polygon(0.5, -2.0, sq)
    assert close(qx, 0.5) and close(qy, 0.0)
    qx, qy = nearest_on_polygon(3.0, 4.0, sq)
    assert close(qx, 1.0) and close(qy, 1.0)
    qx, qy = nearest_on_polygon(0.5, 0.4, sq)  # inside: the nearest edge
    assert close(qx, 0.5) and close(qy, 0.0)


def test_only_the_max_obs_nearest_are_kept():
    s = state()
    s.ax[1], s.ay[1] = FAR, FAR
    x, y = 0.4, -0.18
    n = MAX_OBS + 4
    gaps = [0.02 + 0.035 * ((5 * k) % n) for k in range(n)]  # shuffled, all within range
    s.discs = [(x + (g + 0.05) * math.cos(k), y + (g + 0.05) * math.sin(k), 0.05)
               for k, g in enumerate(gaps)]
    m = look(s)
    assert m.n_obs == MAX_OBS
    seen = sorted([math.sqrt(m.obs_dx[k] ** 2 + m.obs_dy[k] ** 2) for k in range(m.n_obs)])
    want = sorted(gaps)[:MAX_OBS]
    for a, b in zip(seen, want):
        assert close(a, b, 1e-9), (seen, want)
