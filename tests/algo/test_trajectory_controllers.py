# What the controllers make of a desired pose trajectory (shared_algo.trajectory, issue 16),
# every registered one: own node's height from it, a turn of the load towards its yaw, rest at
# its end, nothing changed without one, and no information about the other agents in it.
# Runs under CPython (pytest) and MicroPython (tests/algo/run.py).

import gc
import math

from shared_algo.controller import controller_class

from controllers_under_test import names

ONCE_PER_CONTROLLER = True  # tools/micropython_tests.py: each controller in an interpreter of its own
# every controller that says it follows a trajectory (FOLLOWS_TRAJECTORY, inherited True from
# ToggleController: a controller whose own step() does not call self.track sets it False)
NAMES = [n for n in names() if getattr(controller_class(n), "FOLLOWS_TRAJECTORY", False)]
for _name in NAMES:  # first, while the heap is in one piece (every_controller.py)
    gc.collect()
    controller_class(_name)
gc.collect()

from shared_algo.controller import make_controller  # noqa: E402
from shared_algo.params import N_AGENTS, controller_params  # noqa: E402
from shared_algo.sensing import Measurement, sense  # noqa: E402
from shared_algo.trajectory import Trajectory  # noqa: E402

from sensing_scene import RADIUS, RANGE, clone, sees, state  # noqa: E402

R = 0.3  # circumradius [m] (paper-sim)
P = controller_params("paper-sim")
D = math.radians
WAYPOINTS = [(1.0, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0),
             (3.0, 2.0, -1.0, 0.3, D(8.0), D(90.0), D(90.0)),
             (5.0, 2.0, -1.0, 0.3, 0.0, 0.0, D(90.0))]


def close(a, b, tol=1e-9):
    return abs(a - b) <= tol


def _meas(yaw_deg, z, a_deg=-60.0):
    """Agent 0 (node 0) of a level load at yaw_deg, centre at the origin, its node at height z,
    the agent 0.21 m from the node's projection at a_deg off the radial line."""
    th = D(yaw_deg + 90.0)
    nx, ny = R * math.cos(th), R * math.sin(th)
    ax = nx + 0.21 * math.cos(th + D(a_deg))
    ay = ny + 0.21 * math.sin(th + D(a_deg))
    m = Measurement()
    m.t = 6.0
    m.node_dx, m.node_dy, m.node_z = nx - ax, ny - ay, z
    m.centre_dx, m.centre_dy = -ax, -ay
    return m, ax, ay


def test_controllers_take_their_height_from_the_trajectory_and_turn_the_load():
    for name in NAMES:
        flat = Trajectory([(0.0, 0.0, 0.0, 0.25, 0.0, 0.0, D(30.0))])
        c = make_controller(name, 0, P)
        c.set_trajectory(flat)
        m, ax, ay = _meas(0.0, 0.25)
        vx, vy = c.step(m)
        assert close(c.node_z, 0.25)
        # desired yaw 30 deg, load at 0: turn counter-clockwise round the centre
        assert ax * vy - ay * vx > 0.0, (name, vx, vy)
        c = make_controller(name, 0, P)
        c.set_trajectory(flat)
        m, ax, ay = _meas(60.0, 0.25)  # now 30 deg too far: clockwise
        vx, vy = c.step(m)
        assert ax * vy - ay * vx < 0.0, (name, vx, vy)
        c = make_controller(name, 0, P)
        c.set_trajectory(flat)
        m, ax, ay = _meas(30.0, 0.25)  # there, level, at height, trajectory ended: at rest
        assert c.step(m) == (0.0, 0.0) and c.at_rest, name


def test_without_a_trajectory_a_controller_is_as_before():
    for name in NAMES:
        a = make_controller(name, 0, P)
        b = make_controller(name, 0, P)
        b.set_trajectory(Trajectory([(0.0, 0.0, 0.0, 0.3, 0.0, 0.0, 1.0)]))
        b.set_trajectory(None)
        for z in (0.18, 0.2142, 0.25):
            m, ax, ay = _meas(20.0, z)
            m.goal_dx, m.goal_dy = 0.5, 0.1
            assert a.step(m) == b.step(m), (name, z)


def test_the_trajectory_gives_every_agent_the_same_data():
    # one Trajectory for six controllers: it holds nothing per agent, steps do not change it,
    # and whatever an agent derives comes from it and its own Measurement: moving an agent it
    # cannot see changes nothing of its command.
    tr = Trajectory(WAYPOINTS)
    rows = list(tr.rows)
    base = state()
    s = c = None
    for name in NAMES:
        for i in range(N_AGENTS):
            ref = None
            for k in range(N_AGENTS):
                if k == i or sees(base, i, k):
                    continue
                s = c = None  # the last ones freed before the next are made (a trim needs 1 KB in one piece)
                gc.collect()
                s = clone(base)
                s.t = 2.0
                s.ax[k] += 7.0
                s.ay[k] -= 3.0
                assert not sees(s, i, k)
                gc.collect()
                c = make_controller(name, i, P)
                c.set_trajectory(tr)
                got = c.step(sense(s, i, RANGE, RADIUS, Measurement()))
                if ref is None:
                    ref = got
                assert got == ref, (name, i, k, got, ref)
    assert tr.rows == rows
    a = tr.pose_at(2.0)
    b = Trajectory(WAYPOINTS).pose_at(2.0)
    assert (a.x, a.y, a.z, a.tilt, a.tilt_dir, a.yaw) == (b.x, b.y, b.z, b.tilt, b.tilt_dir, b.yaw)
