"""Issue 16: the paper's Sec. IV.B error bound worked out for a tilted target
(sim_harness.figures.theory.tilted_bound) and checked against the simulator's kinematics. The
expected values are worked out by hand: `tip`'s pose, 8 degrees about the edge of nodes 1 and 2,
keeps that edge at h = 0.2142 m (reach 0.21 m) and puts node 0 1.5 R sin 8 deg lower."""

import itertools
import math

import pytest

from shared_algo.params import geometry
from shared_algo.trajectory import Pose
from sim_harness.figures.theory import bound_formula, tilted_agents_moved_error, tilted_bound

G = geometry("paper-sim")
H = G["node_z_m"]
R = G["circumradius_m"]
DV = 0.01  # the paper's dv_b


def _tip(deg):
    a = math.radians(deg)
    return Pose(0.0, 0.0, H - 0.5 * R * math.sin(a), a, math.radians(90.0), 0.0)


def test_level_it_is_the_papers_bound():
    deg, signs, dh = tilted_bound(G, _tip(0.0), DV)
    h, dh_paper, paper_deg = bound_formula(0.3, DV, 0.21, 0.3)
    assert dh == pytest.approx([dh_paper] * 3)
    assert deg == pytest.approx(math.degrees(math.atan(4 * dh_paper / (3 * R))))
    assert abs(deg - paper_deg) < 0.01 and len(set(signs)) == 2  # one node against the other two


def test_tilted_8_degrees_the_low_node_carries_the_larger_error():
    deg, signs, dh = tilted_bound(G, _tip(8.0), DV)
    z0 = H - 1.5 * R * math.sin(math.radians(8.0))  # node 0
    assert dh[0] == pytest.approx(math.sqrt(0.09 - z0 * z0) / z0 * DV)  # 17.1 mm
    assert dh[1] == pytest.approx(0.21 / H * DV) and dh[2] == pytest.approx(dh[1])  # 9.80 mm
    # worst: node 0 against the edge, (2 / (3 R)) (dh_0 + 2 dh_1 cos 60) = 2 (dh_0 + dh_1) / (3 R),
    # on the floor projection (the node 1.5 R cos 8 from the edge)
    want = math.degrees(math.atan((dh[0] + dh[1]) / (1.5 * R * math.cos(math.radians(8.0)))))
    assert deg == pytest.approx(want, rel=1e-9) and signs[0] == -signs[1] == -signs[2]
    assert 3.4 < deg < 3.5  # against 2.49 level


def test_the_simulator_agrees_with_the_tilted_bound():
    # the paper's check: agents on opposite sides of their circles (90 deg off the radial line),
    # every choice of up and down tried in the kinematics; its worst against the bound's
    for tilt in (0.0, 4.0, 8.0):
        pose = _tip(tilt)
        sims = {s: tilted_agents_moved_error(G, pose, DV, 90.0, s)
                for s in itertools.product((1, -1), repeat=3)}
        worst = max(sims, key=lambda s: sims[s][0])
        assert [math.copysign(1, z) for z in sims[worst][1]] == list(worst)  # each node went its way
        linear = tilted_bound(G, pose, DV)[0]
        exact, signs, _ = tilted_bound(G, pose, DV, exact=True)
        assert sims[worst][0] == pytest.approx(linear, rel=0.05), (tilt, sims[worst][0], linear)
        assert sims[worst][0] == pytest.approx(exact, rel=0.01), (tilt, sims[worst][0], exact)
        assert worst == signs  # the same choice of directions is the worst in both
    assert tilted_bound(G, _tip(8.0), DV, exact=True)[1] == (-1, 1, 1)  # the low node down
