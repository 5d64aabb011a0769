# set_trajectory on the robot (docs/WIRE.md, issue 16): imported by app.py only when one comes,
# so a robot never given a trajectory spends no heap on it.
#
#   result = take(robot, (first, total, t0, rows))    app.OK / INVALID, robot.traj set when whole
#
# The waypoints of one trajectory come in up to three packets, in order; when the last has come
# the whole is checked (times, tilt, the rods' reach: shared_algo.trajectory.rows_problem, with
# the robot's preset geometry) and its controller follows it from the measurements' time t0 on.

from shared_algo import trajectory
from shared_algo.params import geometry

OK = 0
INVALID = 2


def take(robot, arg):
    first, total, t0, rows = arg
    if total == 0:  # none: hold the node level at node_z, as without one
        robot.parts = None
        robot.traj = None
        robot.ctrl.set_trajectory(None)
        return OK
    if first == 0:
        robot.parts = [total, t0, []]
    p = robot.parts
    if p is None or p[0] != total or p[1] != t0 or len(p[2]) != first:
        robot.parts = None
        robot.say("set_trajectory: waypoints from %d out of order: send it again from 0" % first)
        return INVALID
    p[2].extend(rows)
    if len(p[2]) < total:
        return OK
    robot.parts = None
    if not getattr(robot.ctrl, "FOLLOWS_TRAJECTORY", False):
        robot.say("set_trajectory refused: controller %s does not follow one" % robot.ctrl.name)
        return INVALID
    g = geometry(robot.cfg["preset"])
    why = trajectory.rows_problem(p[2], g["circumradius_m"], g["joint_z_m"], g["rod_m"])
    if why is not None:
        robot.say("set_trajectory refused: " + why)
        return INVALID
    # its times from t0 of the measurements' clock, which trajectory.track reads at m.t
    robot.traj = trajectory.Trajectory([(w[0] + t0,) + tuple(w[1:]) for w in p[2]])
    robot.ctrl.set_trajectory(robot.traj)
    robot.say("trajectory: %d waypoints, %.2f s from t %.3f s" % (total, p[2][-1][0], t0))
    return OK
