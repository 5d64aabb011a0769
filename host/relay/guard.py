"""What the relay checks before it believes a mocap frame, and before it signs a packet.

    guard = RelayGuard(cfg)                      # host.relay.relay.Relay makes one
    snap = guard.check(snap, now, relay)         # bad bodies come back as lost tracking
    guard.check_measurement(m)                   # ValueError naming the field: never signed
    guard.after_frame(relay, now)                # a stall: no measurement while frames arrive
    guard.status(out)                            # the stall warnings of the last status period

A configured body (a robot, the load or a corner, an obstacle) whose frame says "tracked" is
taken as lost tracking for that frame when
- a position coordinate is not finite or is beyond ``room_m`` from the mocap origin (pack
  config ``[pack] room_m``, default 25 m);
- its quaternion is not finite or not a unit quaternion (norm off 1 by more than 5 %);
- it moved farther than ``max_speed_m_s`` (default 5 m/s) times the time since its last
  accepted position, plus 5 cm: a jump no body of the pack makes (a flipped bit, a spoofed
  frame, a mislabelled body). The time is the largest step of the three clocks, the mocap
  system's (the frame's time_s), the relay host's at its arrival (received_s) and the relay's
  own (replay runs it on the recording's), so neither a stalled clock nor a burst of frames
  makes a false jump. A body that stays where it jumped to for
  ``RENEW_FRAMES`` frames in a row (each consistent with the one before) is taken there: a body
  really moved (carried, or re-labelled) is not lost for good.
A robot's body lost this way gets that robot a stop, the load's stops the pack, an obstacle's is
not avoided in that frame: as for any loss of tracking. Each is a warning naming the body, its
config field and the value, at most once a second per body and reason.

A measurement (or velocity) with a field that is not finite, or that a float32 cannot hold, is
never signed: the packet is skipped and a warning names the robot and the field (at most once a
second per robot and field). With the checks above such values cannot come from the mocap; the
check is the last line, so that no packing error can end the relay.

A stall: no measurement sent for more than 2 control periods (1 / rate_hz) while mocap frames
kept arriving (the source received more frames than the relay handled in that time: the relay
was busy, not the mocap silent). Counted, with the longest gap, on the next status line.
"""

import math

DEFAULT_ROOM_M = 25.0
DEFAULT_MAX_SPEED_M_S = 5.0
JUMP_SLACK_M = 0.05  # a body may always move this much between two frames (noise, rounding)
QUAT_NORM_TOL = 0.05
RENEW_FRAMES = 3  # frames in a row at the new place that make a jumped body's place its own
WARN_EVERY_S = 1.0  # a warning of one kind, per body or robot, at most this often
STALL_PERIODS = 2.0
F32_MAX = 3.4028234663852886e38

_isfinite = math.isfinite
_LO, _HI = -F32_MAX, F32_MAX
_Q2_LO, _Q2_HI = (1.0 - QUAT_NORM_TOL) ** 2, (1.0 + QUAT_NORM_TOL) ** 2
_SLACK2 = JUMP_SLACK_M * JUMP_SLACK_M
_MEAS_FIELDS = ("t", "heading", "node_dx", "node_dy", "node_z", "centre_dx", "centre_dy",
                "goal_dx", "goal_dy")


def _finite_within(values, bound):
    """True if every value is a finite number within [-bound, bound]."""
    try:
        for v in values:
            if not (_isfinite(v) and -bound <= v <= bound):
                return False
    except TypeError:  # None (a recording's NaN), or not a number at all
        return False
    return True


def _fmt(values):
    try:
        return "(%s)" % ", ".join("%.4g" % (v + 0.0) for v in values)  # + 0.0: no "-0"
    except TypeError:
        return repr(tuple(values))


class RelayGuard:
    """The relay's input checks and stall watch (see the module docstring)."""

    def __init__(self, cfg):
        self.room_m = float(getattr(cfg, "room_m", DEFAULT_ROOM_M))
        self.max_speed = float(getattr(cfg, "max_speed_m_s", DEFAULT_MAX_SPEED_M_S))
        self.rate_hz = float(getattr(cfg, "rate_hz", 50.0))
        self._fields = None  # body name -> its config field, from the relay's configured bodies
        self._ref = {}  # body name -> (clocks, position) of its last accepted pose
        self._run = {}  # body name -> (clocks, position, frames) at the place it jumped to
        self._warned = {}  # (what, reason) -> when last warned [s, the relay's clock]
        self.refused = {}  # reason -> bodies taken as lost for it (counts)
        self.skipped = 0  # packets not signed: a field out of range
        # stall watch
        self.frames_received = None  # callable: frames the source has received (None: unknown)
        self._sent_total = 0
        self._sent_at = None  # when a measurement last went out [s]
        self._received_at_send = None
        self.stalls = 0
        self._stall_news = [0, 0.0]  # since the last status: stalls, longest gap [s]

    # ---- mocap frames ----------------------------------------------------------------------
    def check(self, snap, now, relay):
        """snap with every body the relay's config names that fails a check marked not tracked
        (the same snap if none does); each is a warning through relay.warn."""
        fields = self._fields
        if fields is None:
            fields = self._fields = {name: field for field, name, _what in relay.configured_bodies()}
        bodies = snap.bodies
        clocks = None
        bad = None
        room = self.room_m
        ref = self._ref
        runs = self._run
        for name in fields:
            b = bodies.get(name)
            if b is None or not b.tracking_valid:
                continue
            # the common case inline and allocation-free: inside the room, a unit quaternion,
            # within JUMP_SLACK_M of the last pose (comparisons are false for NaN: it fails them)
            try:
                x, y, z = b.position
                qx, qy, qz, qw = b.quaternion
                ok = (-room <= x <= room and -room <= y <= room and -room <= z <= room
                      and _Q2_LO <= qx * qx + qy * qy + qz * qz + qw * qw <= _Q2_HI)
                if ok:
                    last = ref.get(name)
                    if last is not None:
                        lx, ly, lz = last[1]
                        dx, dy, dz = x - lx, y - ly, z - lz
                        ok = dx * dx + dy * dy + dz * dz <= _SLACK2
            except (TypeError, ValueError):  # None (a recording's NaN), not a number at all
                ok = False
            if ok:
                if clocks is None:
                    clocks = (snap.time_s, snap.received_s, now)
                ref[name] = (clocks, b.position)
                if runs:
                    runs.pop(name, None)  # back where it was: a jump before it is forgotten
                continue
            why = self._why(name, b, snap, now)
            if why is not None:
                if bad is None:
                    bad = dict(bodies)
                bad[name] = b._replace(tracking_valid=False)
                reason, text = why
                self.refused[reason] = self.refused.get(reason, 0) + 1
                self._warn(relay.warn, now, (name, reason), "%s %r: %s: taken as lost tracking"
                           % (fields[name], name, text))
        return snap if bad is None else snap._replace(bodies=bad)

    def _why(self, name, b, snap, now):
        """(reason, text) why body b cannot be believed, or None (then it is its new pose)."""
        room = self.room_m
        p, q = b.position, b.quaternion
        if not _finite_within(p, room):
            return "room", "position %s m is not finite or is outside the room (room_m = %g)" % (_fmt(p), room)
        if not _finite_within(q, 1.1):
            return "quaternion", "quaternion %s is not a unit quaternion" % _fmt(q)
        n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        if abs(n - 1.0) > QUAT_NORM_TOL:
            return "quaternion", "quaternion %s (norm %.3g) is not a unit quaternion" % (_fmt(q), n)
        t = (snap.time_s, snap.received_s, now)
        ref = self._ref.get(name)
        if ref is not None:
            d = math.dist(p, ref[1])
            dt = self._dt(ref[0], t)
            if d > self.max_speed * dt + JUMP_SLACK_M:
                run = self._run.get(name)
                k = 1
                if run is not None and math.dist(p, run[1]) <= self.max_speed * self._dt(run[0], t) + JUMP_SLACK_M:
                    k = run[2] + 1
                if k < RENEW_FRAMES:
                    self._run[name] = (t, p, k)
                    return "jump", "moved %.3g m in %.3g s (more than max_speed_m_s = %g allows)" % (
                        d, dt, self.max_speed)
        self._ref[name] = (t, p)
        self._run.pop(name, None)
        return None

    @staticmethod
    def _dt(then, t):
        """Time from the clocks `then` to the clocks t: the largest step (>= 0)."""
        dt = 0.0
        for a, b in zip(t, then):
            try:
                step = a - b
            except TypeError:
                continue
            if step > dt and _isfinite(step):
                dt = step
        return dt

    # ---- packets ---------------------------------------------------------------------------
    def check_measurement(self, m):
        """ValueError naming the first field of Measurement m a packet cannot carry."""
        try:  # one chain of comparisons, false for NaN, inf and what a float32 cannot hold
            if (_LO <= m.t <= _HI and _LO <= m.heading <= _HI and _LO <= m.node_dx <= _HI
                    and _LO <= m.node_dy <= _HI and _LO <= m.node_z <= _HI and _LO <= m.centre_dx <= _HI
                    and _LO <= m.centre_dy <= _HI and _LO <= m.goal_dx <= _HI and _LO <= m.goal_dy <= _HI):
                ox, oy = m.obs_dx, m.obs_dy
                for k in range(m.n_obs):
                    if not (_LO <= ox[k] <= _HI and _LO <= oy[k] <= _HI):
                        raise ValueError("obs[%d] = (%r, %r)" % (k, ox[k], oy[k]))
                return
        except TypeError:
            pass
        for f in _MEAS_FIELDS:
            v = getattr(m, f)
            if not _finite_within((v,), F32_MAX):
                raise ValueError("%s = %r" % (f, v))
        raise ValueError("n_obs = %r" % (m.n_obs,))

    def check_velocity(self, vx, vy, wz, heading):
        """ValueError naming the first of the velocity's fields a packet cannot carry."""
        try:
            if _LO <= vx <= _HI and _LO <= vy <= _HI and _LO <= wz <= _HI and _LO <= heading <= _HI:
                return
        except TypeError:
            pass
        for f, v in (("vx", vx), ("vy", vy), ("wz", wz), ("heading", heading)):
            if not _finite_within((v,), F32_MAX):
                raise ValueError("%s = %r" % (f, v))

    def skip(self, robot_id, error, now, warn):
        """A packet to robot_id was not signed because of error: counted, warned of."""
        self.skipped += 1
        text = str(error) or type(error).__name__
        field = text.split(" ", 1)[0]
        self._warn(warn, now, (robot_id, field), "robot %d: packet not sent: %s (%s): a value out of "
                   "range is never signed" % (robot_id, text, type(error).__name__))

    def _warn(self, warn, now, key, text):
        last = self._warned.get(key)
        if last is None or not now - last < WARN_EVERY_S:
            self._warned[key] = now
            warn(text)

    # ---- stalls ----------------------------------------------------------------------------
    def after_frame(self, relay, now):
        """After each frame the relay handled (host.relay.relay.Relay.on_snapshot)."""
        sent_total = 0
        sending = False
        for link in relay.links:
            sent_total += link.sent
            sending = sending or link.stopped_for is None
        if relay.pack_stop is not None or not sending:
            self._sent_at = None  # nothing is sent on purpose: no stall across it
            return
        if sent_total == self._sent_total:
            return
        received = self.frames_received() if self.frames_received is not None else None
        self._sent_total = sent_total
        last, self._sent_at = self._sent_at, now
        got, self._received_at_send = self._received_at_send, received
        if last is None or received is None or got is None:
            return
        gap = now - last
        # frames kept arriving: more were received than the one that ended the gap
        if gap > STALL_PERIODS / self.rate_hz and received - got >= 2:
            self.stalls += 1
            self._stall_news[0] += 1
            self._stall_news[1] = max(self._stall_news[1], gap)

    def status(self, out):
        """Add the stall warning of the last status period to a status dict."""
        n, longest = self._stall_news
        out["stalls"] = self.stalls
        if n:
            out["warnings"].append(
                "relay stalled %d time(s): up to %.0f ms without a measurement sent while mocap frames "
                "arrived (more than 2 control periods, %.0f ms: the relay's computer is overloaded, or "
                "it is flooded)" % (n, 1000.0 * longest, 1000.0 * STALL_PERIODS / self.rate_hz))
        self._stall_news = [0, 0.0]
