"""Figures: a run (top view with paths, obstacles, goal and the load; tilt versus time) and the
settle-time histogram of a Monte-Carlo study (the paper's Fig. 9)."""

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Circle, Polygon  # noqa: E402

from sim_harness.metrics import TILT_BOUND_DEG  # noqa: E402

AGENT_COLOURS = ["tab:blue", "tab:cyan", "tab:green", "tab:olive", "tab:purple", "tab:pink"]


def _load_triangle(ax, nodes, **kw):
    xs = [nodes[0], nodes[3], nodes[6], nodes[0]]
    ys = [nodes[1], nodes[4], nodes[7], nodes[1]]
    ax.plot(xs, ys, **kw)


def run_figure(run, path):
    """Top view (with the planned route, if any) and tilt-versus-time of a recorded run, written
    to `path` (PNG)."""
    sc, tr, m = run.scenario, run.trace, run.metrics
    fig, (top, tilt) = plt.subplots(1, 2, figsize=(12, 5), gridspec_kw={"width_ratios": [1.3, 1]})
    for x, y, r in sc.discs:
        top.add_patch(Circle((x, y), r, color="tab:red", alpha=0.6))
    for poly in sc.polygons:
        top.add_patch(Polygon(poly, closed=True, color="tab:red", alpha=0.6))
    radius = sc.geometry["agent_radius_m"]
    for i in range(6):
        xs = [a[2 * i] for a in tr.agents]
        ys = [a[2 * i + 1] for a in tr.agents]
        top.plot(xs, ys, color=AGENT_COLOURS[i], lw=1, label="agent %d" % i)
        top.add_patch(Circle((xs[-1], ys[-1]), radius, fill=False, color=AGENT_COLOURS[i]))
        top.add_patch(Circle((xs[0], ys[0]), radius, fill=False, ls=":", color=AGENT_COLOURS[i]))
    _load_triangle(top, tr.nodes[0], color="grey", ls=":", lw=1.5, label="load at start")
    _load_triangle(top, tr.nodes[-1], color="black", lw=2, label="load at end")
    cx = [(n[0] + n[3] + n[6]) / 3 for n in tr.nodes]
    cy = [(n[1] + n[4] + n[7]) / 3 for n in tr.nodes]
    top.plot(cx, cy, color="black", lw=0.8, ls="--", label="load centre")
    route = run.route
    if route is not None and route.routed:
        top.plot([p[0] for p in route.path], [p[1] for p in route.path], color="tab:green", lw=1, ls=":",
                 label="route (round %d)" % route.routed)
    gx, gy = m.goal
    top.plot([gx], [gy], marker="*", ms=18, color="tab:green", ls="none", label="goal")
    top.set_aspect("equal")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.set_title("%s: top view" % sc.name)
    top.legend(fontsize=7, loc="best")
    top.grid(alpha=0.3)
    tilt.plot(tr.t, tr.tilt, color="black")
    tilt.axhline(TILT_BOUND_DEG, color="tab:red", ls="--", lw=1, label="%g deg" % TILT_BOUND_DEG)
    if m.first_below_s is not None:
        tilt.axvline(m.first_below_s, color="tab:green", ls=":", lw=1,
                     label="first below: %.2f s" % m.first_below_s)
    tilt.set_xlabel("time [s]")
    tilt.set_ylabel("tilt of the load normal [deg]")
    tilt.set_title("tilt (%s controller)" % run.controllers[0].name)
    tilt.legend()
    tilt.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def settle_histogram(studies, path, tick_s=0.02, bins=30):
    """Fig. 9: histogram of the time to first get below 2 degrees. `studies` maps a label to a
    list of per-trial summaries; bin edges fall between whole control ticks of `tick_s`."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    every = [s["first_below_2deg_s"] for r in studies.values() for s in r if s["first_below_2deg_s"] is not None]
    if every:
        lo, hi = min(every), max(every)
        width = tick_s * max(1, math.ceil((hi - lo) / tick_s / bins))
        first = math.floor(lo / tick_s) * tick_s - tick_s / 2
        bins = [first + k * width for k in range(int((hi - first) / width) + 2)]
    for label, results in studies.items():
        times = [s["first_below_2deg_s"] for s in results if s["first_below_2deg_s"] is not None]
        missed = len(results) - len(times)
        ax.hist(times, bins=bins, alpha=0.6,
                label="%s (%d trials%s)" % (label, len(results), ", %d never" % missed if missed else ""))
    ax.set_xlabel("time to tilt below %g deg [s]" % TILT_BOUND_DEG)
    ax.set_ylabel("trials")
    ax.set_title("Settle time from a tilted start (Fig. 9)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
