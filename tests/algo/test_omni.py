# Three-omniwheel kinematics (shared_algo.omni). Runs under CPython (pytest) and MicroPython
# (tests/algo/run.py), so: plain functions, bare asserts, no third-party imports.

import math

from shared_algo import omni
from shared_algo.omni import Omni

TWISTS = [
    (0.0, 0.0, 0.0),
    (0.1, 0.0, 0.0),
    (0.0, -0.07, 0.0),
    (0.0, 0.0, 1.3),
    (0.05, -0.03, 0.4),
    (-0.2, 0.15, -2.0),
]
GEOMETRIES = [
    Omni(),
    Omni(0.03, 0.1, 10.0, offset=0.5),
    Omni(0.05, 0.2, 20.0, offset=-math.pi / 2),
]


def close(a, b, tol=1e-12):
    return abs(a - b) <= tol


def test_defaults_are_the_lab_robot():
    o = Omni()
    assert o.r == omni.WHEEL_RADIUS == 0.029
    assert o.R == omni.BASE_RADIUS == 0.08
    assert o.max_wheel_speed == omni.MAX_WHEEL_SPEED == 12.0


def test_inverse_then_forward_is_identity():
    w = [0.0, 0.0, 0.0]
    for o in GEOMETRIES:
        for vx, vy, wz in TWISTS:
            assert o.inverse(vx, vy, wz, w) is w
            fx, fy, fz = o.forward(w)
            assert close(fx, vx) and close(fy, vy) and close(fz, wz), (vx, vy, wz, fx, fy, fz)


def test_forward_then_inverse_is_identity():
    w = [0.0, 0.0, 0.0]
    for o in GEOMETRIES:
        for ws in ([1.0, 0.0, 0.0], [0.0, -3.0, 2.0], [5.0, 5.0, 5.0], [-1.5, 7.0, 0.25]):
            vx, vy, wz = o.forward(ws)
            o.inverse(vx, vy, wz, w)
            for k in range(3):
                assert close(w[k], ws[k], 1e-11), (ws, w)


def test_inverse_matches_the_wheel_equation():
    # w_k = (-sin(a_k) vx + cos(a_k) vy + R wz) / r, a_k = offset + k * 120 deg
    o = Omni(0.03, 0.1, 10.0, offset=0.5)
    w = [0.0, 0.0, 0.0]
    vx, vy, wz = 0.05, -0.03, 0.4
    o.inverse(vx, vy, wz, w)
    for k in range(3):
        a = 0.5 + k * 2.0 * math.pi / 3.0
        assert close(w[k], (-math.sin(a) * vx + math.cos(a) * vy + 0.1 * wz) / 0.03)


def test_exact_cases_worked_by_hand():
    # r = 0.03 m, R = 0.1 m, wheel 0 on the body's +x axis, wheels 1 and 2 at 120 and 240 deg:
    # w_k = (-sin(a_k) vx + cos(a_k) vy + R wz) / r with sin = 0, s3, -s3 and cos = 1, -1/2, -1/2
    s3 = 0.8660254037844386  # sin(120 deg) = sqrt(3) / 2
    o = Omni(0.03, 0.1, 100.0)
    w = [0.0, 0.0, 0.0]
    for (vx, vy, wz), want in (
            ((0.06, 0.0, 0.0), (0.0, -2.0 * s3, 2.0 * s3)),   # forward: wheel 0 rolls sideways, still
            ((0.0, 0.03, 0.0), (1.0, -0.5, -0.5)),            # left: wheel 0 drives it, 1 and 2 half back
            ((0.0, 0.0, 1.5), (5.0, 5.0, 5.0)),               # turning on the spot: R wz / r each
            ((0.06, 0.0, 1.5), (5.0, 5.0 - 2.0 * s3, 5.0 + 2.0 * s3))):  # both: the sums
        o.inverse(vx, vy, wz, w)
        for k in range(3):
            assert close(w[k], want[k], 1e-12), ((vx, vy, wz), w, want)
    # world frame: facing +y (heading 90 deg), world +x is the robot's right (body -y);
    # facing -x (180 deg), world +x is its back
    for heading, (vx, vy), want in ((math.pi / 2, (0.03, 0.0), (-1.0, 0.5, 0.5)),
                                    (math.pi, (0.06, 0.0), (0.0, 2.0 * s3, -2.0 * s3)),
                                    (math.pi / 2, (0.0, 0.06), (0.0, -2.0 * s3, 2.0 * s3))):
        assert o.drive(vx, vy, 0.0, heading, w) == 1.0
        for k in range(3):
            assert close(w[k], want[k], 1e-12), (heading, w, want)
    # over the wheel limit (10 rad/s here): the fastest wheel at the limit, the others scaled
    o = Omni(0.03, 0.1, 10.0)
    assert close(o.drive(0.6, 0.0, 0.0, 0.0, w), 10.0 / (20.0 * s3))
    for k, want in enumerate((0.0, -10.0, 10.0)):
        assert close(w[k], want, 1e-12), w


def test_pure_rotation_turns_all_wheels_equally():
    for o in GEOMETRIES:
        w = o.inverse(0.0, 0.0, 1.5, [0.0, 0.0, 0.0])
        assert close(w[0], 1.5 * o.R / o.r)
        assert close(w[1], w[0]) and close(w[2], w[0])


def test_translation_along_an_axle_leaves_that_wheel_still():
    for o in GEOMETRIES:
        for k in range(3):
            a = o.offset + k * 2.0 * math.pi / 3.0
            w = o.inverse(0.1 * math.cos(a), 0.1 * math.sin(a), 0.0, [0.0, 0.0, 0.0])
            assert close(w[k], 0.0), (k, w)
            for j in range(3):
                if j != k:
                    assert abs(w[j]) > 1.0  # the other two do the work


def test_pure_translation_wheels_sum_to_zero():
    o = Omni()
    w = o.inverse(0.08, -0.05, 0.0, [0.0, 0.0, 0.0])
    assert close(w[0] + w[1] + w[2], 0.0)


def test_limit_leaves_slow_wheels_alone():
    w = [3.0, -11.9, 12.0]
    assert omni.limit(w, 12.0) == 1.0
    assert w == [3.0, -11.9, 12.0]


def test_limit_scales_uniformly_and_keeps_direction():
    o = Omni()
    w = o.inverse(0.5, 0.3, 2.0, [0.0, 0.0, 0.0])  # far over 12 rad/s
    before = list(w)
    vx0, vy0, wz0 = o.forward(before)
    s = o.limit(w)
    assert 0.0 < s < 1.0
    assert close(max(abs(w[0]), abs(w[1]), abs(w[2])), o.max_wheel_speed)
    for k in range(3):
        assert close(w[k], s * before[k])
    vx, vy, wz = o.forward(w)
    # the limited twist is the same twist scaled by s: same direction, same curvature
    assert close(vx, s * vx0) and close(vy, s * vy0) and close(wz, s * wz0)


def test_limit_negative_peak():
    w = [-24.0, 6.0, 0.0]
    s = omni.limit(w, 12.0)
    assert close(s, 0.5)
    assert close(w[0], -12.0) and close(w[1], 3.0) and close(w[2], 0.0)


def test_world_body_rotation_by_heading():
    # a robot facing +y (heading 90 deg) sees world +x on its right (body -y)
    bx, by = omni.world_to_body(1.0, 0.0, math.pi / 2)
    assert close(bx, 0.0) and close(by, -1.0)
    wx, wy = omni.body_to_world(1.0, 0.0, math.pi / 2)  # its forward is world +y
    assert close(wx, 0.0) and close(wy, 1.0)
    bx, by = omni.world_to_body(0.3, -0.2, 0.0)
    assert bx == 0.3 and by == -0.2


def test_world_body_round_trip_keeps_length():
    for h in (-3.0, -1.0, 0.0, 0.7, 2.5, 6.0):
        bx, by = omni.world_to_body(0.12, -0.05, h)
        assert close(bx * bx + by * by, 0.12 * 0.12 + 0.05 * 0.05)
        wx, wy = omni.body_to_world(bx, by, h)
        assert close(wx, 0.12) and close(wy, -0.05)
        # rotating by h: the body vector's angle is the world angle minus the heading
        d = math.atan2(by, bx) - (math.atan2(-0.05, 0.12) - h)
        assert close(math.sin(d), 0.0) and math.cos(d) > 0.0


def test_drive_is_world_to_body_then_inverse_then_limit():
    o = Omni()
    h = 1.1
    out = [0.0, 0.0, 0.0]
    assert o.drive(0.05, 0.02, 0.3, h, out) == 1.0
    bx, by = omni.world_to_body(0.05, 0.02, h)
    ref = o.inverse(bx, by, 0.3, [0.0, 0.0, 0.0])
    for k in range(3):
        assert close(out[k], ref[k])
    s = o.drive(1.0, 0.0, 0.0, h, out)
    assert s < 1.0 and close(max(abs(out[0]), abs(out[1]), abs(out[2])), 12.0)


def test_bad_geometry_raises():
    for args in ((0.0, 0.08, 12.0), (0.029, -0.08, 12.0), (0.029, 0.08, 0.0)):
        try:
            Omni(*args)
        except ValueError:
            continue
        assert False, args
