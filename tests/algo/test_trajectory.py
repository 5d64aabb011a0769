# The desired pose trajectory (shared_algo.trajectory, issue 16) and what the controllers make
# of it (the controllers' side: test_trajectory_controllers.py). Expected values are worked out by hand here (geometry of a triangle of circumradius R),
# not taken from the module. Runs under CPython (pytest) and MicroPython (tests/algo/run.py).

import math

from shared_algo.trajectory import (Pose, Trajectory, node_height, node_offset, plane_height,
                                    pose_problem, yaw_error)

R = 0.3  # circumradius [m] (paper-sim)
D = math.radians


def close(a, b, tol=1e-9):
    return abs(a - b) <= tol


def test_a_level_pose_puts_every_node_at_the_centre_height():
    p = Pose(1.0, -2.0, 0.25, 0.0, D(40.0), D(17.0))
    for j in range(3):
        assert close(node_height(p, j, R), 0.25)
        dx, dy, dz = node_offset(p, j, R)
        assert close(dz, 0.0) and close(math.sqrt(dx * dx + dy * dy), R)
    assert close(plane_height(p, 0.2, -0.1), 0.25)


def test_a_tilt_about_an_edge_moves_the_opposite_node_by_its_distance_times_sin():
    # node 0 at yaw 0 sits at azimuth 90 deg; the edge of nodes 1 and 2 is R / 2 from the centre
    # on the other side, node 0 1.5 R from it. Tilting by a towards node 0 about that edge,
    # the edge kept at h: node 0 at h - 1.5 R sin a, the centre at h - 0.5 R sin a.
    h = 0.2142
    for a_deg in (3.0, 8.0, 20.0):
        a = D(a_deg)
        p = Pose(0.0, 0.0, h - 0.5 * R * math.sin(a), a, D(90.0), 0.0)
        assert close(node_height(p, 1, R), h) and close(node_height(p, 2, R), h)
        assert close(node_height(p, 0, R), h - 1.5 * R * math.sin(a))


def test_node_offsets_lie_in_the_desired_plane_at_the_circumradius():
    p = Pose(0.0, 0.0, 0.2, D(12.0), D(-35.0), D(50.0))
    n = (math.sin(p.tilt) * math.cos(p.tilt_dir), math.sin(p.tilt) * math.sin(p.tilt_dir),
         math.cos(p.tilt))
    for j in range(3):
        dx, dy, dz = node_offset(p, j, R)
        assert close(dx * n[0] + dy * n[1] + dz * n[2], 0.0)
        assert close(dx * dx + dy * dy + dz * dz, R * R)
        assert close(0.2 + dz, node_height(p, j, R))
        assert close(plane_height(p, dx, dy), node_height(p, j, R))


def test_yaw_error_is_desired_minus_actual_the_short_way():
    for want, have in ((10.0, 0.0), (170.0, -170.0), (-90.0, 45.0)):
        p = Pose(0.0, 0.0, 0.2, 0.0, 0.0, D(want))
        for j in range(3):
            a = D(have) + math.pi / 2 + 2 * math.pi * j / 3  # node j of a load at yaw `have`
            e = math.degrees(yaw_error(p, j, R * math.cos(a), R * math.sin(a)))
            d = (want - have + 180.0) % 360.0 - 180.0
            assert close(e, d, 1e-7), (want, have, j, e)


WAYPOINTS = [(1.0, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0),
             (3.0, 2.0, -1.0, 0.3, D(8.0), D(90.0), D(90.0)),
             (5.0, 2.0, -1.0, 0.3, 0.0, 0.0, D(90.0))]


def _traj():
    return Trajectory(WAYPOINTS)


def test_the_pose_holds_before_the_first_and_after_the_last_waypoint():
    tr = _traj()
    for t, want in ((0.0, (0.0, 0.0, 0.2, 0.0)), (1.0, (0.0, 0.0, 0.2, 0.0)),
                    (3.0, (2.0, -1.0, 0.3, D(90.0))), (9.0, (2.0, -1.0, 0.3, D(90.0)))):
        p = tr.pose_at(t)
        assert close(p.x, want[0]) and close(p.y, want[1]) and close(p.z, want[2])
        assert close(p.yaw, want[3]) and p.vx == 0.0 and not p.moving
    assert close(tr.pose_at(3.0).tilt, D(8.0)) and close(tr.pose_at(9.0).tilt, 0.0)


def test_smoothstep_between_waypoints_is_c1():
    tr = _traj()
    p = tr.pose_at(2.0)  # halfway: s = 1/2, ds/dt = 1.5 / T
    assert close(p.x, 1.0) and close(p.z, 0.25) and close(p.yaw, D(45.0))
    assert close(p.vx, 1.5 * 2.0 / 2.0) and close(p.vy, -1.5 / 2.0) and close(p.wz, 1.5 * D(90.0) / 2.0)
    assert p.moving
    assert close(tr.pose_at(1.25).x, 2.0 * (3 * 0.125 ** 2 - 2 * 0.125 ** 3))
    h = 1e-6
    for t in (1.1, 1.7, 2.9, 3.0 - h, 3.3, 4.6):  # the rates are the derivative of the pose
        a = tr.pose_at(t - h)
        b = tr.pose_at(t + h)
        m = tr.pose_at(t)
        assert close((b.x - a.x) / (2 * h), m.vx, 1e-5) and close((b.yaw - a.yaw) / (2 * h), m.wz, 1e-5)
    for t in (1.0, 3.0, 5.0):  # at rest at each waypoint: the rate is continuous through it
        assert abs(tr.pose_at(t - h).vx) < 1e-4 and abs(tr.pose_at(t + h).vx) < 1e-4


def test_a_tilt_to_and_from_level_keeps_its_direction():
    tr = _traj()
    for t in (1.0, 1.5, 2.5, 3.5, 4.5, 5.0, 6.0):
        assert close(tr.pose_at(t).tilt_dir, D(90.0)), t


def test_waypoint_times_must_increase_and_be_named():
    for rows in ([(0.0, 0, 0, 0.2, 0, 0, 0), (0.0, 0, 0, 0.2, 0, 0, 0)],
                 [(0.0, 0, 0, 0.2, 0, 0, 0), (1.0, 0, 0, 0.2, 0, 0, 0), (0.5, 0, 0, 0.2, 0, 0, 0)]):
        try:
            Trajectory(rows)
        except ValueError as e:
            assert "trajectory[%d]" % (len(rows) - 1) in str(e), str(e)
        else:
            assert False, rows
    try:
        Trajectory([])
    except ValueError:
        pass
    else:
        assert False


def test_pose_problem_names_the_node_or_the_tilt():
    ok = Pose(0.0, 0.0, 0.2, D(8.0), 0.0, 0.0)
    assert pose_problem(ok, R, 0.0, 0.3) is None
    high = Pose(0.0, 0.0, 0.29, D(8.0), D(90.0), 0.0)  # nodes 1, 2 at 0.29 + 0.15 sin 8 > 0.3
    msg = pose_problem(high, R, 0.0, 0.3)
    assert msg is not None and "node 1" in msg, msg
    steep = Pose(0.0, 0.0, 0.15, D(60.0), D(90.0), 0.0)  # 1.5 R sin 60 = 0.39 m > 0.3 m rods
    msg = pose_problem(steep, R, 0.0, 0.3)
    assert msg is not None and "tilt" in msg, msg


