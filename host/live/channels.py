"""Every channel of the live view, defined once: its topic, its message encoding and schema, and
the function that makes its message from a View (what one tick of the pack looks like, whoever
made it: the relay, the simulator, a replay). host.live.server creates the channels from
CHANNELS; host.relay.recording takes FRAME_TRANSFORMS from here for its own /tf.

    /tf           foxglove.FrameTransforms, JSON (the same schema and layout as the recording's
                  /tf): world -> load (centre of the three nodes, x towards node 0, z along the
                  load's normal), world -> node0..2, world -> robot0..5, world -> each obstacle
    /scene        foxglove.SceneUpdate, protobuf (the SDK's own type): the load triangle, the
                  rods as lines, robots as cylinders coloured by their state, floor obstacles,
                  the goal and its tolerance, the planned route
    /pack/tilt    robotic_pack.Tilt, JSON: t, tick, tilt_deg, below_2deg, goal_distance_m
    /pack/nodes   robotic_pack.Nodes, JSON: t, tick, each node's height and its error from the
                  desired height
    /pack/robots  robotic_pack.Robots, JSON: per robot its state, toggle or estimate, wheel
                  commands, missed, rejected, link quality, why it was stopped
    /pack/log     foxglove.Log, JSON: warnings and commands (level, message, name)

Every message of one tick has the same log time (ns since the Unix epoch), so a client can
join /tf, /pack/tilt and /pack/robots by it; tick counts the ticks (frames) of the run from 0.
"""

import json
import math

__all__ = ["TF", "SCENE", "TILT", "NODES", "ROBOTS", "LOG", "CHANNELS", "FRAME_TRANSFORMS",
           "View", "STATE_COLOURS", "transforms", "transforms_json", "operator_text", "scene", "tilt", "nodes", "robots", "log"]

TF, SCENE, TILT, NODES, ROBOTS, LOG = "/tf", "/scene", "/pack/tilt", "/pack/nodes", "/pack/robots", "/pack/log"
TILT_MARK_DEG = 2.0  # "level": the paper's criterion


# ---- JSON Schemas (the recording's, host/relay/recording.py, are built of these too) ------------
def num(desc):
    return {"type": "number", "description": desc}


def integer(desc):
    return {"type": "integer", "description": desc}


_TIME = {"type": "object", "title": "time", "description": "time stamp",
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
VEC3 = {"type": "object", "title": "foxglove.Vector3",
         "properties": {k: num(k + " [m]") for k in "xyz"}, "required": ["x", "y", "z"]}
QUAT = {"type": "object", "title": "foxglove.Quaternion",
         "properties": {k: num(k) for k in "xyzw"}, "required": ["x", "y", "z", "w"]}

FRAME_TRANSFORMS = {
    "title": "foxglove.FrameTransforms",
    "description": "An array of FrameTransform messages",
    "type": "object",
    "properties": {"transforms": {"type": "array", "items": {
        "title": "foxglove.FrameTransform", "type": "object",
        "properties": {"timestamp": _TIME, "parent_frame_id": {"type": "string"},
                       "child_frame_id": {"type": "string"}, "translation": VEC3,
                       "rotation": QUAT},
        "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"]}}},
    "required": ["transforms"],
}

TILT_SCHEMA = {
    "title": "robotic_pack.Tilt", "type": "object",
    "description": "The load's tilt and the distance to the goal, one per tick",
    "properties": {"t": num("the run's time [s]"), "tick": integer("tick (frame) of the run, from 0"),
                   "tilt_deg": {"type": ["number", "null"], "description": "angle of the load normal to vertical [deg]"},
                   "below_2deg": {"type": ["boolean", "null"]},
                   "goal_distance_m": {"type": ["number", "null"], "description": "load centre to goal [m]"}},
    "required": ["t", "tick", "tilt_deg"],
}

NODES_SCHEMA = {
    "title": "robotic_pack.Nodes", "type": "object",
    "description": "Each load corner's height and its error from the desired node height",
    "properties": {"t": num("[s]"), "tick": integer("tick of the run"),
                   "z_m": {"type": "array", "items": {"type": "number"}, "description": "node heights [m]"},
                   "error_m": {"type": "array", "items": {"type": "number"}, "description": "height - desired [m]"},
                   "max_abs_error_m": num("[m]")},
    "required": ["t", "tick", "z_m", "error_m"],
}

ROBOTS_SCHEMA = {
    "title": "robotic_pack.Robots", "type": "object",
    "description": "Per robot: state, toggle or estimate, wheel commands, missed, rejected, link quality",
    "properties": {"t": num("[s]"), "tick": integer("tick of the run"), "robots": {"type": "array", "items": {
        "type": "object",
        "properties": {"id": integer("robot 0..5"), "state": {"type": "string"},
                       "toggle": {"type": ["integer", "null"], "description": "the toggle rule's delta"},
                       "estimate": {"type": ["number", "null"], "description": "trim's gain estimate"},
                       "wheels": {"type": ["array", "null"], "items": {"type": "number"}, "description": "[rad/s]"},
                       "missed": {"type": ["integer", "null"]}, "rejected": {"type": ["integer", "null"]},
                       "link": {"type": ["number", "null"], "description": "share of packets received, 0..1"},
                       "stopped_for": {"type": ["string", "null"]}},
        "required": ["id", "state"]}}},
    "required": ["t", "tick", "robots"],
}

LOG_SCHEMA = {
    "title": "foxglove.Log", "type": "object",
    "description": "A warning or a command (Foxglove's Log panel reads it)",
    "properties": {"timestamp": _TIME, "level": {"type": "integer", "description": "1 debug, 2 info, 3 warning, 4 error, 5 fatal"},
                   "message": {"type": "string"}, "name": {"type": "string", "description": "who: relay, robot3, operator, sim"},
                   "file": {"type": "string"}, "line": {"type": "integer"}},
    "required": ["timestamp", "level", "message", "name"],
}

INFO, WARNING, ERROR = 2, 3, 4

# topic -> (message encoding, JSON schema, or the name of the SDK's own type)
CHANNELS = {
    TF: ("json", FRAME_TRANSFORMS),
    SCENE: ("protobuf", "SceneUpdate"),
    TILT: ("json", TILT_SCHEMA),
    NODES: ("json", NODES_SCHEMA),
    ROBOTS: ("json", ROBOTS_SCHEMA),
    LOG: ("json", LOG_SCHEMA),
}


# ---- what one tick looks like --------------------------------------------------------------------
class View:
    """One tick of the pack, whoever computed it (plain lists, world frame, Z up, metres).

    agents [(x, y, z)] * 6 and headings [rad]; nodes [(x, y, z)] * 3 (None: the load is not
    tracked); tilt_deg; states [str] * 6; robots [dict] (ROBOTS_SCHEMA's items); extra
    [(name, (x, y, z), (qx, qy, qz, qw))] more bodies for /tf; discs [(x, y, r)], polygons
    [[(x, y), ...]], goal (x, y) or None, goal_tol_m, route [(x, y), ...] or None; geometry:
    shared_algo.params.geometry()'s dict (agent_radius_m, joint_z_m, node_z_m)."""

    __slots__ = ("t", "tick", "agents", "headings", "nodes", "tilt_deg", "states", "robots", "extra",
                 "discs", "polygons", "goal", "goal_tol_m", "route", "geometry")

    def __init__(self, **kw):
        self.t, self.tick = 0.0, 0
        self.agents, self.headings, self.nodes = [], [], None
        self.tilt_deg, self.states, self.robots, self.extra = None, [], [], []
        self.discs, self.polygons, self.goal, self.goal_tol_m, self.route = [], [], None, 0.05, None
        self.geometry = {}
        for k, v in kw.items():
            setattr(self, k, v)

    def centre(self):
        n = self.nodes
        return None if n is None else tuple(sum(p[k] for p in n) / 3.0 for k in range(3))


def _yaw_q(h):
    return (0.0, 0.0, math.sin(h / 2.0), math.cos(h / 2.0))


def load_quaternion(nodes):
    """The load frame's rotation: x from the centre towards node 0, z the triangle's normal
    (upwards), as (qx, qy, qz, qw)."""
    c = [sum(p[k] for p in nodes) / 3.0 for k in range(3)]
    u = [nodes[1][k] - nodes[0][k] for k in range(3)]
    v = [nodes[2][k] - nodes[0][k] for k in range(3)]
    z = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]
    if z[2] < 0:
        z = [-a for a in z]
    x = [nodes[0][k] - c[k] for k in range(3)]
    nz = math.sqrt(sum(a * a for a in z))
    if nz == 0.0:
        return (0.0, 0.0, 0.0, 1.0)
    z = [a / nz for a in z]
    d = sum(x[k] * z[k] for k in range(3))
    x = [x[k] - d * z[k] for k in range(3)]
    nx = math.sqrt(sum(a * a for a in x))
    if nx == 0.0:
        return (0.0, 0.0, 0.0, 1.0)
    x = [a / nx for a in x]
    y = [z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]]
    m00, m01, m02 = x[0], y[0], z[0]
    m10, m11, m12 = x[1], y[1], z[1]
    m20, m21, m22 = x[2], y[2], z[2]
    tr = m00 + m11 + m22
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        return ((m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s)
    if m00 > m11 and m00 > m22:
        s = math.sqrt(1.0 + m00 - m11 - m22) * 2
        return (0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s)
    if m11 > m22:
        s = math.sqrt(1.0 + m11 - m00 - m22) * 2
        return ((m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s)
    s = math.sqrt(1.0 + m22 - m00 - m11) * 2
    return ((m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s)


def _stamp(log_ns):
    return {"sec": log_ns // 1_000_000_000, "nsec": log_ns % 1_000_000_000}


def _finite(v):
    return v if isinstance(v, (int, float)) and v - v == 0 else None


def _tf(stamp, child, p, q):
    return {"timestamp": stamp, "parent_frame_id": "world", "child_frame_id": child,
            "translation": {"x": p[0], "y": p[1], "z": p[2]},
            "rotation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]}}


# ---- the messages -------------------------------------------------------------------------------
def transforms(view, log_ns):
    """/tf: world -> load, node0..2, robot0..5 and view.extra."""
    st = _stamp(log_ns)
    out = []
    if view.nodes is not None:
        out.append(_tf(st, "load", view.centre(), load_quaternion(view.nodes)))
        for j, p in enumerate(view.nodes):
            out.append(_tf(st, "node%d" % j, p, (0.0, 0.0, 0.0, 1.0)))
    for i, p in enumerate(view.agents):
        h = view.headings[i] if i < len(view.headings) else 0.0
        out.append(_tf(st, "robot%d" % i, p, _yaw_q(h)))
    for name, p, q in view.extra:
        out.append(_tf(st, name, p, q))
    return {"transforms": out}


def _r(v):
    """A float as JSON: repr (what json.dumps writes), NaN and inf as null."""
    return repr(v) if v - v == 0.0 else "null"


def transforms_json(view, log_ns):
    """transforms(view, log_ns) as JSON bytes, formatted directly (a fifth of the time of the
    dicts and json.dumps; the same text json.loads gives back)."""
    r = _r
    stamp = '{"sec":%d,"nsec":%d}' % (log_ns // 1_000_000_000, log_ns % 1_000_000_000)
    head = '{"timestamp":%s,"parent_frame_id":"world","child_frame_id":' % stamp
    out = []

    def add(name, p, q):
        out.append('%s"%s","translation":{"x":%s,"y":%s,"z":%s},"rotation":{"x":%s,"y":%s,"z":%s,"w":%s}}'
                   % (head, name, r(p[0]), r(p[1]), r(p[2]), r(q[0]), r(q[1]), r(q[2]), r(q[3])))
    if view.nodes is not None:
        add("load", view.centre(), load_quaternion(view.nodes))
        for j, p in enumerate(view.nodes):
            add("node%d" % j, p, (0.0, 0.0, 0.0, 1.0))
    heads = view.headings
    for i, p in enumerate(view.agents):
        h = heads[i] if i < len(heads) else 0.0
        add("robot%d" % i, p, (0.0, 0.0, math.sin(h / 2.0), math.cos(h / 2.0)))
    for name, p, q in view.extra:
        add(json.dumps(str(name))[1:-1], p, q)
    return ('{"transforms":[%s]}' % ",".join(out)).encode()


def tilt(view):
    """/pack/tilt."""
    d = None
    c = view.centre()
    if view.goal is not None and c is not None:
        d = math.hypot(c[0] - view.goal[0], c[1] - view.goal[1])
    tl = _finite(view.tilt_deg)
    return {"t": view.t, "tick": view.tick, "tilt_deg": tl,
            "below_2deg": None if tl is None else tl < TILT_MARK_DEG, "goal_distance_m": d}


def nodes(view):
    """/pack/nodes (None when the load is not tracked)."""
    if view.nodes is None:
        return None
    want = view.geometry.get("node_z_m", 0.0)
    z = [p[2] for p in view.nodes]
    err = [h - want for h in z]
    return {"t": view.t, "tick": view.tick, "z_m": z, "error_m": err,
            "max_abs_error_m": max(abs(e) for e in err)}


def robots(view):
    """/pack/robots."""
    return {"t": view.t, "tick": view.tick, "robots": view.robots}


def log(text, log_ns, level=WARNING, name="relay"):
    """/pack/log: one line."""
    return {"timestamp": _stamp(log_ns), "level": level, "message": str(text), "name": name}


def operator_text(rec):
    """An operator's pack command (a host/fleet/oplog.py record, as the relay hands it over and
    records it on /pack/operator) as one line."""
    targets = rec.get("targets") or []
    acked = rec.get("acknowledged") or []
    silent = [t for t in targets if t not in acked]
    return "operator: %s from %s to %s: acknowledged by %s%s" % (
        rec.get("command"), rec.get("tool") or "?", "robots " + " ".join(map(str, targets)) if targets else "no robot",
        " ".join(map(str, acked)) or "none", "; not by " + " ".join(map(str, silent)) if silent else "")


# robot state -> RGBA (the SDK's Color: 0..1)
STATE_COLOURS = {
    "running": (0.20, 0.75, 0.30, 1.0),
    "armed": (0.95, 0.75, 0.15, 1.0),
    "idle": (0.60, 0.60, 0.60, 1.0),
    "stopped": (0.90, 0.45, 0.10, 1.0),
    "estop": (0.85, 0.10, 0.10, 1.0),
    "fault": (0.55, 0.10, 0.55, 1.0),
    "lost": (0.30, 0.30, 0.30, 0.5),
}
_UNKNOWN = (0.40, 0.40, 0.90, 1.0)


def scene(view, log_ns, static=True):
    """/scene: a foxglove.messages.SceneUpdate (needs the SDK); static: with the obstacles,
    goal and route."""
    from foxglove.messages import (Color, CylinderPrimitive, LinePrimitive, LinePrimitiveLineType,  # noqa: PLC0415
                                   Point3, Pose, Quaternion, SceneEntity, SceneUpdate, Timestamp, Vector3)

    ts = Timestamp(sec=log_ns // 1_000_000_000, nsec=log_ns % 1_000_000_000)
    ident = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)

    def col(c):
        return Color(r=c[0], g=c[1], b=c[2], a=c[3])

    def ent(eid, **kw):
        return SceneEntity(timestamp=ts, frame_id="world", id=eid, **kw)

    g = view.geometry
    r = g.get("agent_radius_m", 0.06)
    joint_z = g.get("joint_z_m", 0.0)
    h = max(joint_z, 0.08)
    ents = []
    for i, p in enumerate(view.agents):
        state = view.states[i] if i < len(view.states) else "unknown"
        ents.append(ent("robot%d" % i, cylinders=[CylinderPrimitive(
            pose=Pose(position=Vector3(x=p[0], y=p[1], z=h / 2.0), orientation=ident),
            size=Vector3(x=2 * r, y=2 * r, z=h), bottom_scale=1.0, top_scale=1.0,
            color=col(STATE_COLOURS.get(state, _UNKNOWN)))],
            metadata=[]))
    if view.nodes is not None:
        pts = [Point3(x=p[0], y=p[1], z=p[2]) for p in view.nodes]
        ents.append(ent("load", lines=[LinePrimitive(
            type=LinePrimitiveLineType.LineLoop, pose=Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=ident),
            thickness=0.01, scale_invariant=False, points=pts, color=col((0.15, 0.35, 0.85, 1.0)))]))
        rods = []
        for i, p in enumerate(view.agents):
            n = view.nodes[i >> 1]
            rods += [Point3(x=p[0], y=p[1], z=joint_z), Point3(x=n[0], y=n[1], z=n[2])]
        ents.append(ent("rods", lines=[LinePrimitive(
            type=LinePrimitiveLineType.LineList, pose=Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=ident),
            thickness=0.005, scale_invariant=False, points=rods, color=col((0.3, 0.3, 0.3, 1.0)))]))
    if static:
        obs = [CylinderPrimitive(pose=Pose(position=Vector3(x=x, y=y, z=0.01), orientation=ident),
                                 size=Vector3(x=2 * rr, y=2 * rr, z=0.02), bottom_scale=1.0, top_scale=1.0,
                                 color=col((0.5, 0.5, 0.5, 0.8))) for x, y, rr in view.discs]
        lines = [LinePrimitive(type=LinePrimitiveLineType.LineLoop,
                               pose=Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=ident),
                               thickness=0.01, scale_invariant=False,
                               points=[Point3(x=x, y=y, z=0.01) for x, y in poly],
                               color=col((0.5, 0.5, 0.5, 1.0))) for poly in view.polygons]
        ents.append(ent("obstacles", cylinders=obs, lines=lines))
        if view.goal is not None:
            gx, gy = view.goal
            tol = view.goal_tol_m
            ring = [Point3(x=gx + tol * math.cos(a * math.pi / 16), y=gy + tol * math.sin(a * math.pi / 16), z=0.0)
                    for a in range(32)]
            ents.append(ent("goal", lines=[LinePrimitive(
                type=LinePrimitiveLineType.LineLoop, pose=Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=ident),
                thickness=0.01, scale_invariant=False, points=ring, color=col((0.1, 0.7, 0.2, 1.0)))]))
        if view.route:
            ents.append(ent("route", lines=[LinePrimitive(
                type=LinePrimitiveLineType.LineStrip, pose=Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=ident),
                thickness=0.01, scale_invariant=False, points=[Point3(x=x, y=y, z=0.005) for x, y in view.route],
                color=col((0.9, 0.6, 0.1, 1.0)))]))
    return SceneUpdate(entities=ents)
