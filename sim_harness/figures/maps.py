"""Lift-direction maps of the paper's Figs. 5 to 7, with the fast kinematics (sim_harness.worlds.kinematics).

A map asks, for one agent (the *mover*) and one agent placed around a circle (the *placed* agent,
often the mover itself): with every other agent fixed, put the placed agent at angle a on its
node's projection circle (centre: the node's floor projection; radius: the placed agent's
horizontal reach), solve the load there by continuation from the previous angle's nodes, then
move the mover STEP_M towards its own node's floor projection and record which way every node went.

Moving an agent along its node's projection circle with the others fixed leaves the load where
it is (its rod turns about the node: the observation of the paper's Fig. 1), so the solve at
each angle finds the same load; only the mechanism's Jacobian changes. An angle is grey when the
load cannot be assembled there (the placed agent on top of its partner: the node's two rod
spheres coincide) or when the load cannot follow the whole step (at or next to a singular
posture, where the solver blocks, as the simulator does). Dots drawn hollow mark positions where
the placed agent's footprint overlaps another agent's (kinematically fine, physically not).

Angles are measured around the node's projection from the node's outward radial line (seen from
the load centre), counter-clockwise, in degrees. Agents are ours (0..5; the paper's agent k is
our agent k - 1); agents 2j and 2j+1 hold node j.
"""

import math
import random

import numpy as np

from shared_algo.params import N_AGENTS, node_of, side_of
from sim_harness.worlds import cspace
from sim_harness.figures.theory import save_png
from sim_harness.worlds.kinematics import Pack

STEP_M = 0.002       # the inward test step [m]
N_ANGLES = 72        # positions around the circle (every 5 degrees)
FIG7_DRAWS = 4000    # random level placements searched for Fig. 7
FIG7_CLEARANCE_M = 0.02  # Fig. 7 configuration: footprints at least this far apart


def level_configuration(g, offsets_deg):
    """(ax, ay, nodes) of a level load at the preset's node height, agent i at offsets_deg[i]
    off its node's outward radial line (cspace conventions: node j at 120 j degrees)."""
    c = cspace._level_configuration(g, [math.radians(o) for o in offsets_deg])
    a, n = cspace.unpack(c)
    return list(a[:, 0]), list(a[:, 1]), [tuple(map(float, p)) for p in n]


def nominal_offsets(g):
    return [side_of(i) * g["spread_deg"] for i in range(N_AGENTS)]


def radial_angle(nodes, j):
    cx = sum(p[0] for p in nodes) / 3.0
    cy = sum(p[1] for p in nodes) / 3.0
    return math.atan2(nodes[j][1] - cy, nodes[j][0] - cx)


def inward_response(g, ax, ay, nodes, mover, step=STEP_M):
    """Node height changes [m] (3,) when `mover` steps `step` towards its node's projection, or
    (None, fraction achieved) when the load cannot follow the whole step. Fast kinematics."""
    p = Pack(g)
    p.set_from_nodes(ax, ay, nodes)
    z0 = p.nz[:]
    j = node_of(mover)
    dx, dy = nodes[j][0] - ax[mover], nodes[j][1] - ay[mover]
    d = math.hypot(dx, dy)
    bx, by = ax[:], ay[:]
    bx[mover] += step * dx / d
    by[mover] += step * dy / d
    frac = p.move_agents(bx, by)
    if frac < 1.0:
        return None, frac
    return [p.nz[k] - z0[k] for k in range(3)], 1.0


def linear_response(g, ax, ay, nodes, mover, step=STEP_M):
    """The same with the 21-D model linearised (node velocities with the agents prescribed):
    dz (3,) [m] for the step, and cond of the node block of the constraint gradient."""
    c = cspace.pack(np.column_stack([ax, ay]), np.array(nodes))
    G = cspace.constraint_gradient(c, g)
    j = node_of(mover)
    u = np.array([nodes[j][0] - ax[mover], nodes[j][1] - ay[mover]])
    da = np.zeros(2 * N_AGENTS)
    da[2 * mover:2 * mover + 2] = step * u / np.linalg.norm(u)
    Gn = G[:, cspace.NODE_SLICE]
    dn = -np.linalg.lstsq(Gn, G[:, cspace.AGENT_SLICE] @ da, rcond=None)[0]
    return dn.reshape(3, 3)[:, 2], float(np.linalg.cond(Gn))


def clearance(g, ax, ay, who):
    """Smallest footprint-to-footprint distance [m] from agent `who` to any other agent."""
    return min(math.hypot(ax[who] - ax[k], ay[who] - ay[k]) for k in range(N_AGENTS)
               if k != who) - 2.0 * g["agent_radius_m"]


def ring(g, ax, ay, nodes, mover, placed=None, n=N_ANGLES, step=STEP_M):
    """The map: `placed` (default: the mover) around its node's projection circle, `mover`'s
    inward step at each position. Returns a dict of lists (one entry per angle): angle_deg,
    x, y (the placed agent), status ("ok", "unassembled", "blocked"), dz ([3] or None) [m],
    dz_linear ([3]) [m], overlap (footprint overlaps another agent)."""
    placed = mover if placed is None else placed
    j = node_of(placed)
    px, py = nodes[j][0], nodes[j][1]
    r = math.hypot(ax[placed] - px, ay[placed] - py)
    base = radial_angle(nodes, j)
    out = {"angle_deg": [], "x": [], "y": [], "status": [], "dz": [], "dz_linear": [],
           "overlap": [], "mover": mover, "placed": placed, "node": j, "radius_m": r,
           "centre": (px, py)}
    prev = nodes
    for k in range(n):
        a = 360.0 * k / n
        bx, by = ax[:], ay[:]
        bx[placed] = px + r * math.cos(base + math.radians(a))
        by[placed] = py + r * math.sin(base + math.radians(a))
        out["angle_deg"].append(a)
        out["x"].append(bx[placed])
        out["y"].append(by[placed])
        out["overlap"].append(clearance(g, bx, by, placed) < 0.0)
        status, dz, lin = "unassembled", None, None
        try:
            p = Pack(g)
            p.set_from_nodes(bx, by, prev)  # continuation: start from the last angle's load
            here = [(p.nx[q], p.ny[q], p.nz[q]) for q in range(3)]
            prev = here
            dz, _ = inward_response(g, bx, by, here, mover, step)
            status = "ok" if dz is not None else "blocked"
            lin = [float(v) for v in linear_response(g, bx, by, here, mover, step)[0]]
        except ValueError:
            pass
        out["status"].append(status)
        out["dz"].append(dz)
        out["dz_linear"].append(lin)
    return out


def summary(m, node=None):
    """Counts of a map for `node` (default: the mover's): fraction of the assemblable positions
    where the mover's inward step lifts it, overall and where no footprints overlap."""
    node = node_of(m["mover"]) if node is None else node
    ok = [k for k, s in enumerate(m["status"]) if s == "ok"]
    lifts = [k for k in ok if m["dz"][k][node] > 0.0]
    free = [k for k in ok if not m["overlap"][k]]
    agree = [k for k in ok if (m["dz"][k][node] > 0.0) == (m["dz_linear"][k][node] > 0.0)]
    return {"mover": m["mover"], "placed": m["placed"], "node": node, "positions": len(m["status"]),
            "ok": len(ok), "unassembled": m["status"].count("unassembled"),
            "blocked": m["status"].count("blocked"),
            "lift_fraction": len(lifts) / len(ok) if ok else None,
            "lift_fraction_no_overlap": (sum(1 for k in free if k in lifts) / len(free)
                                         if free else None),
            "linear_sign_agreement": len(agree) / len(ok) if ok else None}


def neighbour_of(ax, ay, agent):
    """The agent of another node nearest `agent` (across the triangle edge)."""
    others = [k for k in range(N_AGENTS) if node_of(k) != node_of(agent)]
    return min(others, key=lambda k: math.hypot(ax[k] - ax[agent], ay[k] - ay[agent]))


def fig5(g, offsets=None, n=N_ANGLES):
    """Six maps, one per agent moving alone around its own circle (Fig. 5 / Fig. 7)."""
    ax, ay, nodes = level_configuration(g, offsets or nominal_offsets(g))
    return (ax, ay, nodes), [ring(g, ax, ay, nodes, i, n=n) for i in range(N_AGENTS)]


def fig6(g, n=N_ANGLES):
    """Agent 0 steps inward while its partner (agent 1), then its neighbour across the edge,
    is placed around its circle (Fig. 6). Returns (config, [(map, neighbour node)])."""
    ax, ay, nodes = level_configuration(g, nominal_offsets(g))
    nb = neighbour_of(ax, ay, 0)
    return (ax, ay, nodes), [ring(g, ax, ay, nodes, 0, placed=1, n=n),
                             ring(g, ax, ay, nodes, 0, placed=nb, n=n)], node_of(nb)


def fig7_search(g, seed=7, draws=FIG7_DRAWS):
    """A level configuration where agent 0's inward step LOWERS its node (it must move away to
    lift), with every agent on its own side of the Fig. 10 line (offsets 5..175 deg on its side)
    and all footprints FIG7_CLEARANCE_M apart. Of the hits with a clear drop (between a quarter
    and four times the step: neither a near tie nor next to a singular posture), the one closest
    to the nominal placement (smallest largest offset change). Returns (offsets_deg, dz0 [m],
    hits, valid draws) or None."""
    rng = random.Random(seed)
    nominal = nominal_offsets(g)
    best, hits, valid = None, 0, 0
    for _ in range(draws):
        offs = [side_of(i) * rng.uniform(5.0, 175.0) for i in range(N_AGENTS)]
        offs = [round(o, 1) for o in offs]
        ax, ay, nodes = level_configuration(g, offs)
        if min(clearance(g, ax, ay, i) for i in range(N_AGENTS)) < FIG7_CLEARANCE_M:
            continue
        try:
            dz, _ = inward_response(g, ax, ay, nodes, 0)
        except ValueError:
            continue
        if dz is None:
            continue
        valid += 1
        if dz[0] < 0.0:
            hits += 1
            if not 0.25 * STEP_M < -dz[0] < 4.0 * STEP_M:
                continue
            change = max(abs(o - n) for o, n in zip(offs, nominal))
            if best is None or change < best[0]:
                best = (change, offs, dz[0])
    if best is None:
        return None
    return best[1], best[2], hits, valid


# --- drawing ------------------------------------------------------------------------------------

RING_GAP_M = 0.012  # rings of dots drawn this far inside / outside the projection circle [m]
GREY = "lightgrey"
AGENT_EDGE, HIGHLIGHT_EDGE = "tab:blue", "tab:purple"


def _colours(m, node, up, down):
    return [GREY if s != "ok" else (up if m["dz"][k][node] > 0.0 else down)
            for k, s in enumerate(m["status"])]


def draw_ring(ax, m, node, up, down, offset):
    """One ring of dots, `offset` [m] outside the placed agent's projection circle."""
    cx, cy = m["centre"]
    cols = _colours(m, node, up, down)
    s = (m["radius_m"] + offset) / m["radius_m"]
    xs = [cx + s * (x - cx) for x in m["x"]]
    ys = [cy + s * (y - cy) for y in m["y"]]
    face = ["none" if m["overlap"][k] and col != GREY else col for k, col in enumerate(cols)]
    ax.scatter(xs, ys, s=14, facecolors=face, edgecolors=cols, linewidths=0.9, zorder=3)


def label_positions(g, ax_, ay_, nodes):
    """Where each agent's number goes: outside its footprint, on the side away from the load
    centre, so that neither the rings of dots nor the footprint hide it."""
    cx = sum(p[0] for p in nodes) / 3.0
    cy = sum(p[1] for p in nodes) / 3.0
    out = []
    for i in range(N_AGENTS):
        dx, dy = ax_[i] - cx, ay_[i] - cy
        d = math.hypot(dx, dy) or 1.0
        r = g["agent_radius_m"] + 2.2 * RING_GAP_M
        out.append((ax_[i] + r * dx / d, ay_[i] + r * dy / d))
    return out


def draw_top(ax, g, ax_, ay_, nodes, title, highlight=()):
    """Triangle, projection circles, agents (footprints; numbers outside them)."""
    from matplotlib.patches import Circle
    xs = [p[0] for p in nodes] + [nodes[0][0]]
    ys = [p[1] for p in nodes] + [nodes[0][1]]
    ax.plot(xs, ys, color="black", lw=2)
    for i, (lx, ly) in enumerate(label_positions(g, ax_, ay_, nodes)):
        j = node_of(i)
        r = math.hypot(ax_[i] - nodes[j][0], ay_[i] - nodes[j][1])
        ax.add_patch(Circle(nodes[j][:2], r, fill=False, ls=":", lw=0.8, color="grey"))
        ax.plot([ax_[i], nodes[j][0]], [ay_[i], nodes[j][1]], color="black", lw=0.6, alpha=0.5)
        ax.add_patch(Circle((ax_[i], ay_[i]), g["agent_radius_m"], fill=False,
                            lw=2.0 if i in highlight else 1.0,
                            color=HIGHLIGHT_EDGE if i in highlight else AGENT_EDGE))
        ax.text(lx, ly, str(i), ha="center", va="center", fontsize=9, weight="bold", zorder=5,
                color=HIGHLIGHT_EDGE if i in highlight else "black",
                bbox=dict(boxstyle="circle,pad=0.15", fc="white", ec="none", alpha=0.85))
    for j in range(3):
        ax.text(nodes[j][0], nodes[j][1], "n%d" % j, fontsize=7, ha="left", va="bottom", color="dimgrey",
                zorder=5)
    ax.set_aspect("equal")
    ax.margins(0.08)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.25)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def key_handles(rings, highlight=None):
    """The colour key: `rings` is [(colour, meaning)] for the dots; then grey, hollow and the
    drawing's other marks."""
    from matplotlib.lines import Line2D
    dot = dict(ls="none", marker="o", ms=6)
    h = [Line2D([], [], color=c, **dot, label=t) for c, t in rings]
    h.append(Line2D([], [], color=GREY, **dot, label="grey: load cannot be assembled there, or blocked "
                    "(singular posture)"))
    h.append(Line2D([], [], mfc="none", mec="dimgrey", **dot, label="hollow: the placed agent's footprint "
                    "overlaps another agent's"))
    h.append(Line2D([], [], ls="none", marker="o", ms=11, mfc="none", mec=AGENT_EDGE,
                    label="agent's footprint, number beside it"))
    if highlight:
        h.append(Line2D([], [], ls="none", marker="o", ms=11, mfc="none", mec=HIGHLIGHT_EDGE, mew=2,
                        label=highlight))
    h.append(Line2D([], [], color="black", lw=2, label="load triangle (nodes n0-n2, seen from above)"))
    h.append(Line2D([], [], color="black", lw=0.6, alpha=0.5, label="rod, agent to its node"))
    h.append(Line2D([], [], color="grey", ls=":", lw=0.8, label="circle an agent can stand on (its reach "
                    "round its node)"))
    return h


def _pct(v):
    return "-" if v is None else "%.0f%%" % (100 * v)


def fig5_figure(results, path, title, dpi=100, mark_agent0=False):
    """results: [(g, (ax, ay, nodes), maps)] (one panel each): every agent's ring (green: the
    inward step lifts its node, red: lowers it, grey: cannot be assembled / blocked)."""
    import matplotlib.pyplot as plt
    fig, axs = plt.subplots(1, len(results), figsize=(6.2 * len(results), 7.4))
    for ax, (g, (ax_, ay_, nodes), maps) in zip(np.atleast_1d(axs), results):
        sm = [summary(m) for m in maps]
        fr = [(s["lift_fraction"], s["lift_fraction_no_overlap"]) for s in sm]
        if len(set(fr)) == 1:
            lifts = "%s of the circle, every agent\n(%s where no footprints overlap)" % tuple(map(_pct, fr[0]))
        else:
            lifts = "agents 0-5: %s of the circle\n(where no footprints overlap: %s)" % (
                ", ".join(_pct(a) for a, _ in fr), ", ".join(_pct(b) for _, b in fr))
        draw_top(ax, g, ax_, ay_, nodes, "%s: %s\ninward lifts the node on %s" % (g["name"], title, lifts),
                 highlight=(0,) if mark_agent0 else ())
        for m in maps:
            draw_ring(ax, m, m["node"], "tab:green", "tab:red", side_of(m["placed"]) * RING_GAP_M)
        if mark_agent0:
            j = node_of(0)
            dz, _ = inward_response(g, ax_, ay_, nodes, 0)
            ax.annotate("agent 0: inward %s its node (%+.2f mm per 2 mm)"
                        % ("lowers" if dz[j] < 0 else "lifts", 1e3 * dz[j]), (ax_[0], ay_[0]),
                        xytext=(0.02, 0.02), textcoords="axes fraction", fontsize=8,
                        arrowprops=dict(arrowstyle="->", color=HIGHLIGHT_EDGE))
    fig.suptitle("Each dot: one place of an agent on its circle (every 5 deg; the even agent of a node just "
                 "inside the circle, the odd one just outside),\ncoloured by what a 2 mm step of that agent "
                 "towards its node's floor point does to its node; the other agents stay where drawn", fontsize=8)
    key = key_handles([("tab:green", "green: the inward step lifts the agent's node"),
                       ("tab:red", "red: it lowers the node")],
                      "agent 0, which must move away to lift" if mark_agent0 else None)
    fig.legend(handles=key, loc="lower center", bbox_to_anchor=(0.5, 0.03), ncol=3, fontsize=7, frameon=False)
    fig.text(0.5, 0.008, "The percentages count every place where the load can be assembled; those in brackets "
             "(the README's \"95%\" for Fig. 5, paper-sim) count only the places where no footprints overlap "
             "(filled dots).", ha="center", fontsize=7)
    fig.tight_layout(rect=(0, 0.14, 1, 0.93 if mark_agent0 else 0.95))
    save_png(fig, path, dpi)


def fig6_figure(results, path, dpi=100):
    """results: [(g, (ax, ay, nodes), maps, neighbour node)]: for each preset two panels (agent 0's
    partner placed around, then its neighbour across the edge)."""
    import matplotlib.pyplot as plt
    fig, axs = plt.subplots(len(results), 2, figsize=(12, 6.0 * len(results) + 1.2), squeeze=False)
    for row, (g, (ax_, ay_, nodes), maps, nbn) in zip(axs, results):
        for ax, m in zip(row, maps):
            s0, s1 = summary(m), summary(m, nbn)
            draw_top(ax, g, ax_, ay_, nodes, "%s: agent %d placed round node %d's circle, agent 0 steps in\n"
                     "node 0 rises (green) on %.0f%%; node %d rises (blue) on %.0f%%"
                     % (g["name"], m["placed"], m["node"], 100 * s0["lift_fraction"], nbn,
                        100 * s1["lift_fraction"]), highlight=(0, m["placed"]))
            draw_ring(ax, m, 0, "tab:green", "tab:red", -RING_GAP_M)
            draw_ring(ax, m, nbn, "tab:blue", "gold", RING_GAP_M)
    fig.suptitle("Fig. 6: each dot is one place of the placed agent (every 5 deg round its circle); agent 0 "
                 "stays put and steps 2 mm towards node 0's floor point.\nInner ring: what node 0 does; "
                 "outer ring: what the neighbouring node does", fontsize=8)
    key = key_handles([("tab:green", "inner ring, green: node 0 rises"), ("tab:red", "inner ring, red: node 0 falls"),
                       ("tab:blue", "outer ring, blue: the neighbouring node rises"),
                       ("gold", "outer ring, yellow: the neighbouring node falls")],
                      "agent 0 (steps in) and the placed agent (where the rings are)")
    fig.legend(handles=key, loc="lower center", ncol=3, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 0.97))
    save_png(fig, path, dpi)
