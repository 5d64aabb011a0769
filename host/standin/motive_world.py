"""The simulator's world as OptiTrack Motive would stream it: one rigid body per agent
(`robot0`..`robot5`), one per load corner (`corner0`..`corner2`, nodes 0..2) and one per disc
obstacle (`obstacle0`..), in Motive's axes (Y up); and the pack config a relay reads them with.
host.standin.fake_motive serves these bodies over real NatNet."""

import math

from host.relay.packconfig import PackConfig, Robot

AGENT_BODY_Z = 0.05  # height of an agent's marker set above the floor [m]


def to_motive(x, y, z):
    """Pack axes (Z up) -> Motive's default axes (Y up): the inverse of host.relay.mocap's conversion."""
    return (x, z, -y)


def yaw_quaternion_motive(heading):
    """A yaw by `heading` [rad] about the pack's z, as a Motive (Y up) quaternion (qx, qy, qz, qw)."""
    return (0.0, math.sin(heading / 2.0), 0.0, math.cos(heading / 2.0))


def bodies(sc, ax, ay, headings, nodes, names=None):
    """Rigid bodies (id, name, position, quaternion) in Motive's axes for one instant. names:
    {"robots": [6 names], "corners": [3], "obstacles": [...]} (default robot<i>, corner<j>,
    obstacle<k>), as a relay config names them."""
    names = names or {}
    robots = names.get("robots") or ["robot%d" % i for i in range(6)]
    corners = names.get("corners") or ["corner%d" % j for j in range(3)]
    obstacles = list(names.get("obstacles") or ())
    out = []
    for i in range(6):
        out.append((i + 1, robots[i], to_motive(ax[i], ay[i], AGENT_BODY_Z), yaw_quaternion_motive(headings[i])))
    for j in range(3):
        x, y, z = nodes[j]
        out.append((10 + j, corners[j], to_motive(x, y, z), (0.0, 0.0, 0.0, 1.0)))
    for k, (x, y, r) in enumerate(sc.discs):
        name = obstacles[k] if k < len(obstacles) else "obstacle%d" % k
        out.append((20 + k, name, to_motive(x, y, 0.0), (0.0, 0.0, 0.0, 1.0)))
    return out


def pack_bodies(sc, pack, headings, names=None):
    """bodies() of a sim_harness.worlds.kinematics.Pack."""
    return bodies(sc, pack.ax, pack.ay, headings, [(pack.nx[j], pack.ny[j], pack.nz[j]) for j in range(3)],
                  names)


def trace_bodies_fn(run, names=None):
    """bodies_fn(t) for FakeMotive replaying a recorded sim run in real time (holding the last
    state after its end); names as bodies() takes them."""
    tr, sc, headings = run.trace, run.scenario, run.start.headings
    dt = 1.0 / sc.rate_hz

    def fn(t):
        k = min(len(tr.t) - 1, max(0, int(t / dt)))
        a, n = tr.agents[k], tr.nodes[k]
        return bodies(sc, a[0::2], a[1::2], headings, [n[3 * j:3 * j + 3] for j in range(3)], names)
    return fn


def relay_config(sc, ports, mode="onboard", host="127.0.0.1", goal=None):
    """A PackConfig for a relay reading pack_bodies() of scenario `sc`, robots on (host, ports[i]).
    Polygon obstacles cannot be streamed as rigid bodies: ValueError."""
    if sc.polygons:
        raise ValueError("%s: polygon obstacles cannot be streamed as mocap rigid bodies; "
                         "use disc obstacles" % sc.name)
    return PackConfig(
        path="<%s via fake Motive>" % sc.name, preset=sc.preset, mode=mode, controller=sc.controller,
        rate_hz=1e9,  # every frame is sent on: the simulator sets the pace
        sensor_range_m=sc.sensor_range_m, goal=goal if goal is not None else sc.goal, route=sc.route, tilt_stop_deg=45.0,
        source="natnet", robots=[Robot(i, "robot%d" % i, host, ports[i]) for i in range(6)],
        corner_bodies=["corner0", "corner1", "corner2"],
        obstacle_bodies=[("obstacle%d" % k, r) for k, (_, _, r) in enumerate(sc.discs)],
        gains=dict(sc.gains, goal_tol=sc.goal_tol_m))
