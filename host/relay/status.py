"""What `pack relay` tells the operator (issue 18, "the relay talks like an operator's tool"): a
short status line each second (at most about 120 characters: time, tilt, robots running out of
six, the worst link, mocap rate, warnings counted); each warning printed once when it starts
and once when it clears, not every second (a one-off, such as a send failure, only when it
happens); with `--verbose`, the long line of host.relay.relay.status_line instead; and at the
end a summary of the session: duration, frames, per-robot packets, missed and rejected,
warnings, tilt statistics and the recording's path.

Reporter reads only the status dicts of Relay.status() (one a second), so it never touches the
relay's latency path."""

import re
import time

SHORT_MAX = 120
_NUMBER = re.compile(r"-?\d+(\.\d+)?")


def warning_key(text):
    """A condition's identity while it lasts: its text with every measured number as '#'
    ("robot 4: no telemetry for 1.5 s ..." and "... for 2.5 s ..." are one warning going on);
    the numbers that name something stay ("robot 4", "robots[3]", "'robot3'", "r3")."""
    if text.endswith(" times)"):
        text = text[:text.rfind(" (")]

    def sub(m):
        before = text[:m.start()]
        if before.endswith(("robot ", "[", "'")) or (before and before[-1].isalnum()):
            return m.group(0)
        return "#"
    return _NUMBER.sub(sub, text)


def _tilt_stats(values):
    if not values:
        return None
    v = sorted(values)
    return {"min": v[0], "median": v[len(v) // 2], "max": v[-1], "last": values[-1], "samples": len(v)}


class Reporter:
    """Turns status dicts into the lines to print; keeps what the end-of-run summary needs."""

    def __init__(self, verbose=False, long_line=None, clock=time.monotonic):
        self.verbose = verbose
        self.clock = clock
        self.t0 = clock()
        self.long_line = long_line  # host.relay.relay.status_line, for --verbose
        self.active = {}  # warning key -> its latest text
        self.started = 0  # warnings that started (conditions and one-offs)
        self.statuses = 0
        self.commands = 0  # operator commands seen (host.relay.relay.run counts them)
        self.tilts = []
        self.last = None
        self.stop = None

    def lines(self, s, window_s=1.0):  # noqa: ARG002  (the window is the relay's)
        """The lines to print for one status dict `s`: warning starts and clears, then the
        status line."""
        self.statuses += 1
        self.last = s
        if s.get("tilt_deg") is not None:
            self.tilts.append(s["tilt_deg"])
        out = []
        news = set(s.get("news", ()))
        now = {}
        for w in s["warnings"]:
            if w == s.get("pack_stop"):
                continue  # said as STOPPED below
            if w in news:  # a one-off: said when it happens, nothing to clear
                self.started += 1
                out.append("WARNING: " + w)
                continue
            k = warning_key(w)
            if k not in self.active and k not in now:
                self.started += 1
                out.append("WARNING: " + w)
            now[k] = w
        for k, w in self.active.items():
            if k not in now:
                out.append("cleared: " + w)
        self.active = now
        if s.get("pack_stop") and s["pack_stop"] != self.stop:
            out.append("STOPPED: " + s["pack_stop"])
        self.stop = s.get("pack_stop")
        out.append(self.long_line(s) if self.verbose and self.long_line else self.short_line(s))
        return out

    def short_line(self, s):
        robots = s.get("robots", [])
        running = sum(1 for r in robots if r.get("state") == "running" and not r.get("stopped_for"))
        parts = ["%5.0fs" % (self.clock() - self.t0),
                 "tilt " + ("-" if s.get("tilt_deg") is None else "%.1f deg" % s["tilt_deg"]),
                 "running %d/%d" % (running, len(robots)),
                 "mocap %.0f Hz" % s["mocap_hz"]]
        tr = s.get("trajectory")  # a desired pose trajectory: how far it is (relay.start_trajectory)
        if tr:
            parts.insert(2, "traj waits" if tr["t_s"] is None else "traj %.1f/%.1fs" % (tr["t_s"], tr["end_s"]))
        worst = None
        for r in robots:
            age = r.get("telemetry_age_s")
            score = float("inf") if age is None else age
            if worst is None or score > worst[0]:
                worst = (score, r)
        if worst is not None:
            r = worst[1]
            parts.append("worst link r%d %s" % (r["id"], "silent" if r.get("telemetry_age_s") is None
                                                 else "tel %.1fs" % r["telemetry_age_s"]))
        parts.append("warnings %d" % len(self.active))
        if s.get("pack_stop"):
            parts.append("STOPPED")
        line = " | ".join(parts)
        return line if len(line) <= SHORT_MAX else line[:SHORT_MAX - 3] + "..."

    def summary(self, recording=None):
        """The end-of-run summary, lines."""
        s = self.last or {"frames": 0, "robots": []}
        out = ["relay summary: %.1f s, %d mocap frames, %d warnings" % (
            self.clock() - self.t0, s.get("frames", 0), self.started)]
        tilt = _tilt_stats(self.tilts)
        if tilt:
            out.append("  tilt (once a second, %d samples): min %.2f, median %.2f, max %.2f, last %.2f deg"
                       % (tilt["samples"], tilt["min"], tilt["median"], tilt["max"], tilt["last"]))
        for r in s.get("robots", []):
            out.append("  robot %d: %d packets sent, %s missed, %s rejected, %s%s" % (
                r["id"], r.get("sent", 0),
                "-" if r.get("missed") is None else r["missed"],
                "-" if r.get("rejected") is None else r["rejected"],
                r.get("state") or "never heard from",
                ", stopped: %s" % r["stopped_for"] if r.get("stopped_for") else ""))
        out.append("  operator commands: %d (%s)" % (
            self.commands, "in the recording's /pack/operator" if recording else "not recorded: no --record"))
        if self.stop:
            out.append("  pack stopped: " + self.stop)
        if self.active:
            out.append("  still warned of: " + "; ".join(self.active.values()))
        if recording:
            out.append("  recording: %s" % recording)
        return out
