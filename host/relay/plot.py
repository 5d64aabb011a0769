"""`pack plot session.mcap [--out DIR]`: one figure and one CSV of a relay recording
(host.relay.recording), from the recording alone (its stored pack config names the bodies):

- the load's tilt against time, 2 degrees marked (estimated from every /mocap/frame as the relay
  estimates it; where the load was not tracked, the gap shows);
- the top view: each robot's path, the load triangle at the start and at the end, the tracked
  obstacles, the goal;
- each robot's state over time as a strip (its /robot/telemetry; grey: nothing heard yet);
- the commands (the operator's, /pack/operator; the relay's own stops; each robot's
  acknowledged commands and state changes) and the warnings of /relay/status, marked on the
  time axis.

The CSV has one row per frame (t_s, tilt_deg, load centre, each robot's x, y and state) and
the events (t_s, kind: operator, command or warning, text) after an empty line. Time is seconds from the first frame, on the
recording's log time.
"""

import csv
import json
import math
import pathlib

from host.live.channels import operator_text
from host.relay import replay
from shared_algo.wire_fmt import STATE_NAMES

__all__ = ["read_session", "plot_session", "do_plot", "add_plot"]

TILT_MARK_DEG = 2.0
STATE_COLOURS = {"idle": "#9e9e9e", "armed": "#f2bf26", "running": "#33bf4d", "stopped": "#e6731a",
                 "estop": "#d91a1a", "fault": "#8c1a8c", "unknown": "#dddddd"}


def _messages(path, topics, info):
    """(topic, log time [ns], message dict) in file order."""
    from mcap.records import Channel, Message  # noqa: PLC0415
    f = replay._open(path)
    channels = {}
    try:
        for rec in replay._records(f, path, info):
            if isinstance(rec, Channel):
                channels[rec.id] = rec.topic
            elif isinstance(rec, Message):
                topic = channels.get(rec.channel_id)
                if topic in topics:
                    try:
                        yield topic, rec.log_time, json.loads(rec.data)
                    except ValueError:
                        pass
    finally:
        f.close()


def read_session(path):
    """What the figure shows, as plain lists: {"frames": [(t, tilt or None, centre or None,
    [(x, y) or None] * robots)], "states": {robot: [(t, state)]}, "events": [(t, kind, text)],
    "discs": [(x, y, r)], "goal": (x, y) or None, "robots": [ids], "first_nodes", "last_nodes",
    "truncated"}."""
    from host.relay import relay as rl  # noqa: PLC0415
    d = replay.recorded_config(path)
    if d is None:
        raise replay.ReplayError("%s holds no pack config (not a `pack relay --record` file, or cut short "
                                 "before its end)" % path)
    cfg = replay.config_from_record(d)
    est = rl.Relay(cfg, replay._DUMMY_KEY, sock=None, resolve=lambda h: h)  # estimates only: signs nothing sent
    ids = [link.id for link in est.links]
    info = {}
    t0 = None
    frames, events, states = [], [], {i: [] for i in ids}
    discs = {}
    first_nodes = last_nodes = None
    last_state, last_ack, warned = {}, {}, set()
    stop_at = {}
    topics = ("/mocap/frame", "/robot/telemetry", "/relay/status", "/relay/packet", "/pack/operator")
    for topic, log_ns, m in _messages(path, topics, info):
        if t0 is None:
            t0 = log_ns
        t = (log_ns - t0) * 1e-9
        if topic == "/mocap/frame":
            snap = replay.snapshot_of(m)
            agents_ok, load_ok = est.estimate(snap)
            st = est.state
            nodes = [(st.nx[j], st.ny[j], st.nz[j]) for j in range(3)] if load_ok else None
            if nodes is not None:
                first_nodes = first_nodes or nodes
                last_nodes = nodes
            for x, y, r in st.discs:
                discs.setdefault((round(x, 2), round(y, 2), round(r, 3)), (x, y, r))
            centre = None if nodes is None else (sum(n[0] for n in nodes) / 3, sum(n[1] for n in nodes) / 3)
            frames.append((t, est.tilt_deg if load_ok else None, centre,
                           [(st.ax[i], st.ay[i]) if agents_ok[i] else None for i in range(len(ids))]))
        elif topic == "/robot/telemetry":
            rid = m.get("robot_id")
            s = m.get("state")
            s = STATE_NAMES[s] if isinstance(s, int) and 0 <= s < len(STATE_NAMES) else (s or "unknown")
            if rid in states and last_state.get(rid) != s:
                if rid in last_state:
                    events.append((t, "command", "robot %d: %s -> %s" % (rid, last_state[rid], s)))
                last_state[rid] = s
                states[rid].append((t, s))
            ack = m.get("last_ack")
            if ack is not None and last_ack.get(rid, ack) != ack:
                events.append((t, "command", "robot %d acknowledged command %d" % (rid, ack)))
            last_ack[rid] = ack
        elif topic == "/relay/status":
            now = set(m.get("warnings") or ())
            for w in sorted(now - warned):
                events.append((t, "warning", w))
            warned = now
        elif topic == "/pack/operator":  # an operator's pack command (arm, start, stop, estop ...)
            events.append((t, "operator", operator_text(m)))
        elif m.get("type") == "command" and m.get("fields"):  # the relay's own commands (stops)
            op = m["fields"].get("op")
            if op == "ping":
                continue
            key = op
            if key not in stop_at or t - stop_at[key] > 0.5:  # the same command to every robot: once
                events.append((t, "command", "relay sent %s to robot %s" % (op, m.get("robot_id"))))
            stop_at[key] = t
    if not frames:
        raise replay.ReplayError("%s holds no /mocap/frame%s" % (path, " (%s)" % info["truncated"] if "truncated" in info else ""))
    return {"frames": frames, "states": states, "events": sorted(events, key=lambda e: e[0]),
            "discs": list(discs.values()), "goal": cfg.goal, "robots": ids, "first_nodes": first_nodes,
            "last_nodes": last_nodes, "truncated": info.get("truncated"), "config": d}


def plot_session(s, png, title=""):
    import matplotlib  # noqa: PLC0415
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415
    from matplotlib.patches import Circle, Patch, Polygon  # noqa: PLC0415
    from matplotlib.lines import Line2D  # noqa: PLC0415
    frames, ids = s["frames"], s["robots"]
    t_end = frames[-1][0] if frames[-1][0] > 0 else 1.0
    fig = plt.figure(figsize=(13, 7.5))
    gs = fig.add_gridspec(2, 2, width_ratios=[1.6, 1], height_ratios=[2.2, 1], hspace=0.3, wspace=0.2)
    ax_t = fig.add_subplot(gs[0, 0])
    ax_s = fig.add_subplot(gs[1, 0], sharex=ax_t)
    ax_m = fig.add_subplot(gs[:, 1])
    # tilt against time
    ts = [f[0] for f in frames]
    tilt = [f[1] if f[1] is not None else math.nan for f in frames]
    ax_t.plot(ts, tilt, color="#1f4fbf", lw=1.3, label="load tilt")
    ax_t.axhline(TILT_MARK_DEG, color="#33bf4d", ls="--", lw=1, label="2 degrees (level)")
    ax_t.set_ylabel("tilt [deg]")
    ax_t.set_ylim(bottom=0)
    ax_t.grid(alpha=0.3)
    cmd_t = [e[0] for e in s["events"] if e[1] == "command"]
    op_t = [e[0] for e in s["events"] if e[1] == "operator"]
    warn_t = [e[0] for e in s["events"] if e[1] == "warning"]
    for t in cmd_t:
        for a in (ax_t, ax_s):
            a.axvline(t, color="#7a3db8", lw=0.8, alpha=0.7)
    for t in op_t:
        for a in (ax_t, ax_s):
            a.axvline(t, color="k", ls="--", lw=1.2)
    if warn_t:
        top = ax_t.get_ylim()[1]
        ax_t.plot(warn_t, [top * 0.97] * len(warn_t), "v", color="#d91a1a", ms=7, clip_on=False)
    handles, _ = ax_t.get_legend_handles_labels()
    handles += [Line2D([], [], color="k", ls="--", lw=1.2, label="operator's command (%d)" % len(op_t)),
                Line2D([], [], color="#7a3db8", lw=0.8, label="relay's stop, robot's ack or state change (%d)" % len(cmd_t)),
                Line2D([], [], color="#d91a1a", marker="v", ls="", label="warning (%d)" % len(warn_t))]
    ax_t.legend(handles=handles, loc="center right", fontsize=8, framealpha=0.8)
    ax_t.set_title("load tilt against time")
    plt.setp(ax_t.get_xticklabels(), visible=False)
    # each robot's state as a strip
    for row, rid in enumerate(ids):
        changes = s["states"].get(rid) or []
        spans = [(0.0, changes[0][0] if changes else t_end, "unknown")] if not changes or changes[0][0] > 0 else []
        for k, (t, st) in enumerate(changes):
            end = changes[k + 1][0] if k + 1 < len(changes) else t_end
            spans.append((t, end, st))
        for a, b, st in spans:
            ax_s.broken_barh([(a, max(b - a, 1e-6))], (row - 0.4, 0.8), color=STATE_COLOURS.get(st, "#5b5bd6"))
    ax_s.set_yticks(range(len(ids)))
    ax_s.set_yticklabels(["robot %d" % i for i in ids], fontsize=8)
    ax_s.set_ylim(len(ids) - 0.5, -0.5)
    ax_s.set_xlabel("time since the first frame [s]")
    ax_s.set_xlim(0, t_end)
    seen = sorted({st for rid in ids for _t, st in (s["states"].get(rid) or [])} | (
        {"unknown"} if any(not s["states"].get(rid) or s["states"][rid][0][0] > 0 for rid in ids) else set()))
    ax_s.legend(handles=[Patch(color=STATE_COLOURS.get(st, "#5b5bd6"),
                               label=st if st != "unknown" else "no telemetry yet") for st in seen],
                loc="upper center", bbox_to_anchor=(0.5, -0.32), ncol=7, fontsize=7, frameon=False)
    ax_s.set_title("each robot's state (its telemetry)", fontsize=10)
    # top view
    colours = plt.cm.tab10.colors
    for k, rid in enumerate(ids):
        xy = [f[3][k] for f in frames if f[3][k] is not None]
        if xy:
            ax_m.plot([p[0] for p in xy], [p[1] for p in xy], color=colours[k % 10], lw=1.2, label="robot %d" % rid)
            ax_m.plot(*xy[0], "o", color=colours[k % 10], ms=5)
            ax_m.plot(*xy[-1], "s", color=colours[k % 10], ms=5)
    cx = [f[2] for f in frames if f[2] is not None]
    if cx:
        ax_m.plot([p[0] for p in cx], [p[1] for p in cx], color="k", ls=":", lw=1, label="load centre")
    for nodes, ls, lab in ((s["first_nodes"], "-", "load at the start"), (s["last_nodes"], "--", "load at the end")):
        if nodes:
            ax_m.add_patch(Polygon([n[:2] for n in nodes], closed=True, fill=False, ec="#1f4fbf", ls=ls, lw=1.5, label=lab))
    for x, y, r in s["discs"]:
        ax_m.add_patch(Circle((x, y), r, color="#888888", alpha=0.5))
    if s["discs"]:
        ax_m.add_patch(Circle((0, 0), 0, color="#888888", alpha=0.5, label="obstacle"))
    if s["goal"] is not None:
        ax_m.plot(*s["goal"], "*", color="#33bf4d", ms=14, label="goal")
    ax_m.plot([], [], "o", color="k", ms=4, label="start (circle), end (square)")
    ax_m.set_aspect("equal", adjustable="datalim")
    ax_m.autoscale_view()
    ax_m.grid(alpha=0.3)
    ax_m.set_xlabel("x [m]")
    ax_m.set_ylabel("y [m]")
    ax_m.set_title("top view")
    ax_m.legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=11)
    fig.savefig(png, dpi=110, bbox_inches="tight")
    plt.close(fig)


def write_csv(s, path):
    ids = s["robots"]
    states = {rid: list(s["states"].get(rid) or []) for rid in ids}
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t_s", "tilt_deg", "centre_x", "centre_y"] + [c % i for i in ids for c in ("r%d_x", "r%d_y", "r%d_state")])
        pos = {rid: 0 for rid in ids}
        for t, tilt, centre, agents in s["frames"]:
            row = ["%.4f" % t, "" if tilt is None else "%.4f" % tilt,
                   "" if centre is None else "%.5f" % centre[0], "" if centre is None else "%.5f" % centre[1]]
            for k, rid in enumerate(ids):
                ch = states[rid]
                while pos[rid] + 1 < len(ch) and ch[pos[rid] + 1][0] <= t:
                    pos[rid] += 1
                st = ch[pos[rid]][1] if ch and ch[pos[rid]][0] <= t else "unknown"
                p = agents[k]
                row += ["" if p is None else "%.5f" % p[0], "" if p is None else "%.5f" % p[1], st]
            w.writerow(row)
        w.writerow([])
        w.writerow(["event_t_s", "kind", "text"])
        for t, kind, text in s["events"]:
            w.writerow(["%.4f" % t, kind, text])


def do_plot(args):
    from host.args import PackError, out_dir, write_error  # noqa: PLC0415
    src = pathlib.Path(args.file)
    if not src.exists():
        raise PackError("no recording at %s" % src)
    try:
        s = read_session(src)
    except replay.ReplayError as e:
        raise PackError(str(e)) from None
    out = out_dir(args.out) if args.out else src.parent
    png, csv_path = out / (src.stem + ".png"), out / (src.stem + ".csv")
    tilts = [f[1] for f in s["frames"] if f[1] is not None]
    title = "%s: %d frames over %.1f s; %s; %d operator's commands, %d other commands, %d warnings" % (
        src.name, len(s["frames"]), s["frames"][-1][0],
        "tilt %.1f -> %.1f deg" % (tilts[0], tilts[-1]) if tilts else "load never tracked",
        sum(e[1] == "operator" for e in s["events"]), sum(e[1] == "command" for e in s["events"]),
        sum(e[1] == "warning" for e in s["events"]))
    try:
        plot_session(s, png, title)
        write_csv(s, csv_path)
    except OSError as e:
        raise write_error(e, out) from None
    print(title)
    if s["truncated"]:
        print("note: %s" % s["truncated"])
    print("wrote %s, %s" % (png, csv_path))
    return 0


def add_plot(p):
    p.add_argument("file", metavar="SESSION.mcap", help="a `pack relay --record` recording")
    p.add_argument("--out", help="folder for the PNG and the CSV (default: the recording's)")
