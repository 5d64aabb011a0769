"""set_trajectory on the robot (docs/WIRE.md, issue 16): the real firmware on the MicroPython unix
port takes a trajectory in order, checks the whole against its preset's rods, refuses one it
cannot follow saying why, and the host splits one into packets within the wire's bounds."""
import pytest

from host.fleet.soak import FirmwareProcess
from shared_algo import wire
from sim_harness import scenario

pytestmark = pytest.mark.usefixtures("micropython")  # missing: fails (tests/needs.py)


def _waypoints(change):
    sc = scenario.load("tip")
    rows = [list(w) for w in sc.waypoints()]
    for (k, col), v in change.items():
        rows[k][col] = v
    return [tuple(w) for w in rows]


def test_a_robot_refuses_a_trajectory_it_cannot_follow_and_says_why():
    # as `pack deploy --mpy` leaves a board: from source the trajectory does not fit (docs/HEAP.md)
    with FirmwareProcess({"id": 0, "preset": "paper-sim"}, mpy=True) as robot:
        # tipped 8 degrees at a centre height of 0.28 m: nodes 1 and 2 above the rods' 0.3 m
        parts = wire.trajectory_parts(_waypoints({(1, 3): 0.28}), 0.0)
        assert [robot.command(wire.SET_TRAJECTORY, a) for a in parts] == ["invalid"]
        robot.wait_console("set_trajectory refused: waypoint 1: cannot be reached: ", 2.0)
        # times that do not increase
        parts = wire.trajectory_parts(_waypoints({(2, 0): 3.0}), 0.0)
        assert robot.command(wire.SET_TRAJECTORY, parts[0]) == "invalid"
        robot.wait_console("waypoint 2: t 3 s is not after waypoint 1's 4 s", 2.0)
        # a part that does not follow the one before
        rows = [(float(k), 0.0, 0.0, 0.2142, 0.0, 0.0, 0.0) for k in range(8)]
        first, second = wire.trajectory_parts(rows, 0.0)
        assert robot.command(wire.SET_TRAJECTORY, second) == "invalid"
        robot.wait_console("set_trajectory: waypoints from 6 out of order: send it again from 0", 2.0)
        # in order it is taken: 8 waypoints in two packets; then cleared
        assert robot.command(wire.SET_TRAJECTORY, first) == "ok"
        assert robot.command(wire.SET_TRAJECTORY, second) == "ok"
        robot.wait_console("trajectory: 8 waypoints, 7.00 s from t 0.000 s", 2.0)
        assert robot.command(wire.SET_TRAJECTORY, wire.trajectory_parts([], 0.0)[0]) == "ok"


def test_the_host_splits_a_trajectory_into_packets_within_the_bounds():
    rows = [(float(k), 0.0, 0.0, 0.2, 0.0, 0.0, 0.0) for k in range(wire.MAX_WAYPOINTS)]
    parts = wire.trajectory_parts(rows, 12.5)
    assert [(a[0], a[1], len(a[3])) for a in parts] == [(0, 16, 6), (6, 16, 6), (12, 16, 4)]
    tx = wire.Sender(bytes(range(1, 33)), wire.HOST)
    assert max(len(tx.command(3, 1, wire.SET_TRAJECTORY, a)) for a in parts) == 48 + 13 + 28 * 6 <= wire.MAX_PACKET
    with pytest.raises(ValueError, match="at most 16 waypoints, got 17"):
        wire.trajectory_parts(rows + rows[:1], 0.0)
