# The wheel limit with the fastest wheel each of the three in turn, the default wheel layout,
# and the geometry checks at their bounds. CPython (pytest) and MicroPython (tests/algo/run.py).
# Each test here kills mutants that tools/mutation.sh --scope omni found alive
# (docs/MUTATION.md); expected values are worked by hand, not taken from the code.
from shared_algo import omni


def test_the_limit_scales_by_whichever_wheel_is_fastest():
    for peak in range(3):
        for sign in (1.0, -1.0):
            w = [3.0, -2.0, 1.0]
            w[peak] = sign * 24.0  # twice the limit, on wheel `peak` alone
            want = [x / 2.0 for x in w]
            assert omni.limit(w, 12.0) == 0.5 and w == want, (peak, sign, w)
    for second in range(3):  # the largest first and a larger one after it
        w = [1.0, 1.0, 1.0]
        w[second] = 20.0
        w[(second + 1) % 3] = -30.0
        assert omni.limit(w, 15.0) == 0.5, (second, w)


def test_the_default_robot_has_wheel_0_on_its_x_axis():
    o = omni.Omni()
    w = o.inverse(0.0, 0.29, 0.0, [0.0, 0.0, 0.0])  # sideways (body +y) at 0.29 m/s
    # wheel 0 at angle 0 rolls along +y: all of it, 0.29 / 0.029 = 10 rad/s
    assert abs(w[0] - 10.0) < 1e-12, w
    w = o.inverse(0.29, 0.0, 0.0, [0.0, 0.0, 0.0])  # forward: along wheel 0's axle
    assert abs(w[0]) < 1e-12, w


def test_geometry_must_be_positive_and_any_positive_speed_will_do():
    for bad in ({"wheel_radius": 0.0}, {"base_radius": 0.0}, {"max_wheel_speed": 0.0},
                {"base_radius": -0.08}):
        try:
            omni.Omni(**bad)
            raise AssertionError("accepted %r" % (bad,))
        except ValueError:
            pass
    slow = omni.Omni(max_wheel_speed=0.5)  # a slow gearbox: valid
    w = [0.0, 0.0, 0.0]
    assert slow.drive(0.1, 0.0, 0.0, 0.0, w) < 1.0 and max(abs(x) for x in w) <= 0.5 + 1e-12
