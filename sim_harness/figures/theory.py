"""The paper's analytic figures: the singular posture of Fig. 3 with cond(J1), the Section III.B
example (agents 1 to 3 at 1:2:3 projected onto K_G ∩ A, against the plain Eq. 4 projection), and
the Section IV.B error bound checked against the fast kinematics."""

import math

import numpy as np

from shared_algo.params import N_AGENTS, node_of, side_of
from sim_harness.worlds import cspace
from sim_harness.worlds.kinematics import Pack

# Section IV.B: "b = 0.3, dv_b = 0.01, v_b = 0.21" with l = 0.3 (paper-sim); the paper: ~2.6 deg
PAPER_BOUND = {"b": 0.3, "dv_b": 0.01, "v_b": 0.21, "l": 0.3, "paper_deg": 2.6}


def save_png(fig, path, dpi=100):
    """Save a figure as a palette PNG (256 colours: a third of the size, same look) and close it."""
    import matplotlib.pyplot as plt
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    shrink_png(path)
    return path


def shrink_png(path):
    from PIL import Image
    with Image.open(path) as im:
        q = im.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT)
    q.save(path, optimize=True)


# --- Fig. 3 -------------------------------------------------------------------------------------

def fig3_ts():
    """Path parameters from nominal (0) to singular (1), dense near 1 (cond grows like 1/(1-t))."""
    return np.concatenate([np.linspace(0.0, 0.9, 10), 1.0 - np.logspace(-1.25, -8, 28), [1.0]])


def fig3_numbers(g, alphas=(0.0, 30.0)):
    """cond(J1) and cond(G) (9 x 21) along cspace.condition_along_path, for each alpha."""
    out = {"nominal": cspace.condition_numbers(cspace.nominal_configuration(g), g), "paths": {}}
    for a in alphas:
        ts, j1 = cspace.condition_along_path(g, fig3_ts(), a)
        gc = [float(np.linalg.cond(cspace.constraint_gradient(cspace.singular_family(g, t, a), g)))
              for t in ts]
        out["paths"][a] = {"t": [float(t) for t in ts], "J1": [float(v) for v in j1], "G": gc,
                           "singular": cspace.condition_numbers(cspace.singular_posture(g, a), g)}
    return out


def draw_posture(ax, c, g, title, side=False):
    """Top view (x, y) or side view (x, z) of a configuration: load, rods, agents."""
    agents, nodes = cspace.unpack(c)
    k = 2 if side else 1
    tri = np.vstack([nodes, nodes[:1]])
    ax.plot(tri[:, 0], tri[:, k], color="black", lw=2)
    z0 = g["joint_z_m"]
    spots = {}  # agents drawn at the same point (the side view stacks them) share one label
    for i in range(N_AGENTS):
        j = node_of(i)
        a = (agents[i, 0], agents[i, 1] if not side else z0)
        ax.plot([a[0], nodes[j, 0]], [a[1], nodes[j, k]], color="tab:blue" if side_of(i) < 0 else
                "tab:orange", lw=1.2)
        ax.plot(*a, "o", ms=7, color="tab:blue" if side_of(i) < 0 else "tab:orange")
        spots.setdefault((round(a[0], 3), round(a[1], 3)), []).append(i)
    for (x, y), who in spots.items():
        ax.annotate("agent%s %s" % ("s" if len(who) > 1 else "", " & ".join(map(str, who))), (x, y),
                    textcoords="offset points", xytext=(0, -11 if side else 6), ha="center", fontsize=7,
                    bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.8))
    ax.margins(0.1, 0.25 if side else 0.1)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]" if side else "y [m]")


def fig3_figure(g, numbers, path, dpi=100):
    import matplotlib.pyplot as plt
    fig, axs = plt.subplots(2, 2, figsize=(10, 8))
    draw_posture(axs[0, 0], cspace.singular_posture(g, 0.0), g,
                 "singular posture (alpha = 0): top view; cond(J1) = %.1e"
                 % numbers["paths"][0.0]["singular"]["J1"])
    draw_posture(axs[1, 0], cspace.singular_posture(g, 0.0), g, "side view (alpha = 0)", side=True)
    from matplotlib.lines import Line2D
    axs[1, 0].legend(handles=[
        Line2D([], [], color="tab:blue", marker="o", label="agents 0, 2, 4 and their rods (clockwise of the radial line)"),
        Line2D([], [], color="tab:orange", marker="o", label="agents 1, 3, 5 and their rods"),
        Line2D([], [], color="black", lw=2, label="load triangle")], fontsize=7, loc="lower center",
        bbox_to_anchor=(0.5, 1.15))  # in the space above the side view, off every posture
    draw_posture(axs[0, 1], cspace.singular_posture(g, 30.0), g,
                 "reachable singular posture (alpha = 30): cond(J1) = %.1e"
                 % numbers["paths"][30.0]["singular"]["J1"])
    ax = axs[1, 1]
    for a, ls in ((0.0, "-"), (30.0, "--")):
        p = numbers["paths"][a]
        d = 1.0 - np.array(p["t"][:-1])  # distance to the singular posture along the path
        ax.loglog(d, p["J1"][:-1], ls, color="tab:red", label="cond(J1), alpha = %g" % a)
        ax.loglog(d, p["G"][:-1], ls, color="tab:green", label="cond(grad G, 9x21), alpha = %g" % a)
    nom = numbers["nominal"]["J1"]
    ax.plot([1.0], [nom], "ko", label="nominal posture: cond(J1) %.2f" % nom)
    ax.invert_xaxis()
    # ticks named by t, the fraction of the way from the nominal posture (0) to the singular one (1)
    ticks = [1.0, 1e-1, 1e-2, 1e-4, 1e-6, 1e-8]
    ax.set_xticks(ticks, ["0\n(nominal)", "0.9", "0.99", "0.9999", "1 - 1e-6", "1 - 1e-8"], fontsize=7)
    ax.xaxis.set_minor_formatter(plt.NullFormatter())
    ax.set_xlabel("t along the path: 0 nominal, 1 singular (log scale of 1 - t)", fontsize=8)
    ax.set_ylabel("condition number")
    ax.set_title("cond(J1) (Eq. 2) from nominal towards singular, %s\nat t = 1: %.1e (alpha 0), %.1e "
                 "(alpha 30)" % (g["name"], numbers["paths"][0.0]["J1"][-1], numbers["paths"][30.0]["J1"][-1]),
                 fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    save_png(fig, path, dpi)


# --- Section III.B ------------------------------------------------------------------------------

def section_3b_numbers(g):
    """The K_G ∩ A velocity and the plain Eq. 4 projection at the nominal posture."""
    c = cspace.nominal_configuration(g)
    v_d = np.concatenate([cspace.BETA1, np.zeros(3 * 3)])
    G = cspace.constraint_gradient(c, g)
    out = {}
    for name, v in (("KG_cap_A", cspace.section_3b_velocity(c, g)),
                    ("eq4_KG", cspace.project(v_d, cspace.tangent_basis(c, g)))):
        agents, nodes = cspace.unpack(v)
        out[name] = {"agents": agents.tolist(), "nodes": nodes.tolist(),
                     "speed_ratio": (np.linalg.norm(agents, axis=1) / np.linalg.norm(agents[0])).tolist(),
                     "max_constraint_rate": float(np.max(np.abs(G @ v)))}
    return out


def section_3b_figure(g, numbers, path, dpi=100):
    import matplotlib.pyplot as plt
    c = cspace.nominal_configuration(g)
    fig, (top, bars) = plt.subplots(1, 2, figsize=(12, 5), gridspec_kw={"width_ratios": [1.1, 1]})
    draw_posture(top, c, g, "Sec. III.B at the nominal posture (%s): velocities of the agents and nodes\n"
                 "(arrows: x, y; the nodes' vertical speeds in the box)" % g["name"])
    agents, nodes = cspace.unpack(c)
    scale = 0.08  # m of arrow per unit of velocity
    styles = (("KG_cap_A", "tab:green", "agents 0-2 kept at 1 : 2 : 3, agents 3-5 still"),
              ("eq4_KG", "tab:purple", "nearest motion the rig allows (plain projection)"))
    for name, colour, label in styles:
        va, vn = np.array(numbers[name]["agents"]), np.array(numbers[name]["nodes"])
        top.quiver(np.r_[agents[:, 0], nodes[:, 0]], np.r_[agents[:, 1], nodes[:, 1]],
                   np.r_[va[:, 0], vn[:, 0]] * scale, np.r_[va[:, 1], vn[:, 1]] * scale, color=colour,
                   angles="xy", scale_units="xy", scale=1, width=0.004, label=label)
    cx, cy = nodes[:, 0].mean(), nodes[:, 1].mean()
    for j in range(3):  # node names inside the triangle (empty there), the speeds in one box
        at = nodes[j, :2] + 0.45 * (np.array([cx, cy]) - nodes[j, :2])
        top.text(at[0], at[1], "node %d" % j, fontsize=7, ha="center", va="center", color="dimgrey")
    top.text(0.98, 0.98, "nodes' vertical speed\n(green / purple)\n" + "\n".join(
        "node %d: %.2f / %.2f" % (j, numbers["KG_cap_A"]["nodes"][j][2], numbers["eq4_KG"]["nodes"][j][2])
        for j in range(3)), transform=top.transAxes, fontsize=7, ha="right", va="top",
        bbox=dict(boxstyle="round,pad=0.3", fc="white", ec="lightgrey"))
    top.set_xlim(-0.5, 0.8)
    top.set_ylim(-0.72, 0.6)  # room for the legend below agent 5
    top.legend(fontsize=7, loc="lower right", title="velocity (per unit of the desired motion)", title_fontsize=7)
    x = np.arange(N_AGENTS)
    w = 0.2
    for k, (name, colour, label) in enumerate(styles):
        va = np.array(numbers[name]["agents"])
        bars.bar(x + (2 * k - 1.5) * w, va[:, 0], w, color=colour, label=label + ": x speed")
        bars.bar(x + (2 * k - 0.5) * w, va[:, 1], w, color=colour, alpha=0.35, hatch="//",
                 label=label + ": y speed")
    ref = numbers["KG_cap_A"]["agents"][0][0]
    bars.plot(x[:3] - 1.5 * w, cspace.BETA1[[0, 2, 4]] * ref, "k_", ms=16, mew=2, label="asked for: 1 : 2 : 3 (scaled to agent 0)")
    bars.set_xticks(x, ["agent %d" % i for i in x], fontsize=8)
    bars.set_ylabel("agent velocity per unit of the desired motion")
    r = numbers["eq4_KG"]["speed_ratio"]
    bars.set_title("green: speeds 1 : 2 : 3 kept; purple: 1 : %.2f : %.2f, and agents 3-5 move"
                   % (r[1], r[2]), fontsize=9)
    bars.set_ylim(top=1.45 * bars.get_ylim()[1])  # room for the key above the bars
    bars.legend(fontsize=7, loc="upper right")
    bars.grid(alpha=0.3)
    fig.tight_layout()
    save_png(fig, path, dpi)


# --- Section IV.B error bound -------------------------------------------------------------------

def bound_formula(b, dv_b, v_b, l):
    """The paper's chain: h^2 = l^2 - v_b^2, dh = (v_b / h) dv_b, dtheta ~ 4 dh / (3 |b|).
    Returns (h, dh, dtheta_deg)."""
    h = math.sqrt(l * l - v_b * v_b)
    dh = v_b / h * dv_b
    return h, dh, math.degrees(4.0 * dh / (3.0 * b))


def displaced_nodes_tilt(g, dh):
    """Tilt [deg] of the level triangle's nodes with two raised by dh and one lowered by dh
    (the paper's worst case, nodes moved vertically only), by the simulator's own normal."""
    c = cspace.nominal_configuration(g)
    agents, nodes = cspace.unpack(c)
    p = Pack(g)
    p.nx[:], p.ny[:] = list(nodes[:, 0]), list(nodes[:, 1])
    p.nz[:] = [nodes[0, 2] - dh, nodes[1, 2] + dh, nodes[2, 2] + dh]
    return p.tilt_deg()


def agents_moved_tilt(g, dv_b, spread_deg, low_node=0):
    """The simulator: a level load with every agent at spread_deg off its radial line; the
    agents of two nodes step dv_b towards their node's projection (lift), those of `low_node`
    dv_b away (lower), all at once (Pack.move_agents). Returns (tilt [deg], node dz [m] (3,))."""
    c = cspace.nominal_configuration(g, spread_deg=spread_deg)
    agents, nodes = cspace.unpack(c)
    p = Pack(g)
    p.set_from_nodes(list(agents[:, 0]), list(agents[:, 1]), [tuple(n) for n in nodes])
    z0 = p.nz[:]
    bx, by = p.ax[:], p.ay[:]
    for i in range(N_AGENTS):
        j = node_of(i)
        u = nodes[j, :2] - agents[i]
        u = u / np.linalg.norm(u) * (dv_b if j != low_node else -dv_b)
        bx[i] += u[0]
        by[i] += u[1]
    if p.move_agents(bx, by) < 1.0:
        raise RuntimeError("the load could not follow the agents")
    return p.tilt_deg(), [p.nz[k] - z0[k] for k in range(3)]


def bound_numbers(g, spreads=(90.0, 60.0), dvs=None):
    b, dv, vb, l = (PAPER_BOUND[k] for k in ("b", "dv_b", "v_b", "l"))
    h, dh, deg = bound_formula(b, dv, vb, l)
    up = math.sqrt(l * l - (vb - dv) ** 2) - h
    down = h - math.sqrt(l * l - (vb + dv) ** 2)
    out = {"inputs": dict(PAPER_BOUND), "h": h, "dh": dh, "formula_deg": deg,
           "exact_plane_deg": math.degrees(math.atan(4.0 * dh / (3.0 * b))),
           "nonlinear_dh_up": up, "nonlinear_dh_down": down,
           "displaced_nodes_deg": displaced_nodes_tilt(g, dh), "simulator": {}}
    dvs = list(np.linspace(0.0025, 0.02, 8)) if dvs is None else dvs
    for s in spreads:
        tilt, dz = agents_moved_tilt(g, dv, s)
        out["simulator"][s] = {"tilt_deg": tilt, "node_dz": dz,
                               "low_node_symmetry_deg": [agents_moved_tilt(g, dv, s, k)[0] for k in (1, 2)],
                               "sweep": [(float(x), agents_moved_tilt(g, float(x), s)[0]) for x in dvs]}
    out["sweep_formula"] = [(float(x), bound_formula(b, float(x), vb, l)[2]) for x in dvs]
    return out


def bound_figure(numbers, path, dpi=100):
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.5))
    xs, ys = zip(*numbers["sweep_formula"])
    ax.plot(np.array(xs) * 100, ys, "k-", label="formula 4 dh / (3 b), dh = (v_b / h) dv_b")
    for s, m in numbers["simulator"].items():
        x, y = zip(*m["sweep"])
        ax.plot(np.array(x) * 100, y, "o--", ms=4,
                label="simulator: agents %g deg off radial (%s)" % (s, "opposite sides" if s == 90 else "nominal"))
    ax.axhline(PAPER_BOUND["paper_deg"], color="tab:red", ls=":", label="paper: ~2.6 deg")
    ax.plot([1.0], [numbers["formula_deg"]], "k*", ms=12, label="formula at dv_b = 1 cm: %.2f deg"
            % numbers["formula_deg"])
    ax.set_xlabel("dv_b: each agent's radial error [cm]")
    ax.set_ylabel("load tilt [deg]")
    ax.set_title("Sec. IV.B error bound: two nodes up, one down (paper-sim, b = 0.3, v_b = 0.21)", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_png(fig, path, dpi)


# --- Section IV.B for a tilted target (issue 16) ------------------------------------------------
# Each node j of a tilted desired pose has its own desired height z_j, so its own rise
# h_j = z_j - joint_z and horizontal reach v_j = sqrt(l^2 - h_j^2), and the paper's chain gives
# each its own height error for one agent position error dv_b: dh_j = (v_j / h_j) dv_b. The
# orientation error of the plane through the three displaced nodes is, to first order, the slope
# of the linear function taking the value dh_j at node j's floor projection p_j. For the
# triangle's projection (centroid 0, sum_j p_j p_j^T = (3 R^2 / 2) I when level), that slope is
# |(2 / (3 R^2)) sum_j dh_j p_j| = (2 / (3 R)) |sum_j s_j dh_j u_j|, u_j the unit direction of
# node j from the centre and s_j = +-1 the sign of each error; the worst is the largest over the
# signs. Level (every dh_j = dh) the worst is two up and one down: (2 / (3 R)) 2 dh = 4 dh / (3 R),
# the paper's 4 dh / (3 |b|) with b = R. The projection of a tilted triangle is shortened by
# cos(tilt) along the tilt; tilted_bound uses the exact projected positions.

def tilted_bound(g, pose, dv_b, exact=False):
    """The Sec. IV.B bound for the desired pose `pose` (shared_algo.trajectory.Pose) of preset
    geometry g: (worst orientation error [deg], signs (s_0, s_1, s_2) of the worst (+1: that
    node up), dh_j [m] x3, the linear ones). exact: each node's step up or down is the exact
    change of sqrt(l^2 - v^2) for v -> v -+ dv_b (an outward step drops a node further than an
    inward one lifts it), not the linear (v_j / h_j) dv_b."""
    from itertools import product
    from shared_algo.trajectory import node_offset
    L, z0, R = g["rod_m"], g["joint_z_m"], g["circumradius_m"]
    offs = [node_offset(pose, j, R) for j in range(3)]
    dh, up, down = [], [], []
    for j in range(3):
        rise = pose.z + offs[j][2] - z0
        v = math.sqrt(L * L - rise * rise)
        dh.append(v / rise * dv_b)
        up.append(math.sqrt(L * L - (v - dv_b) ** 2) - rise)
        down.append(rise - math.sqrt(L * L - (v + dv_b) ** 2))
    P = np.array([[o[0], o[1]] for o in offs])
    P -= P.mean(axis=0)
    A = np.hstack([P, np.ones((3, 1))])  # dh_j = gx px_j + gy py_j + c, solved exactly
    best = (-1.0, None)
    for signs in product((1, -1), repeat=3):
        step = [(up[j] if s > 0 else -down[j]) if exact else s * dh[j] for j, s in enumerate(signs)]
        gx, gy, _ = np.linalg.solve(A, np.array(step))
        slope = math.hypot(gx, gy)
        if slope > best[0] + 1e-15:
            best = (slope, signs)
    return math.degrees(math.atan(best[0])), best[1], dh


def tilted_agents_moved_error(g, pose, dv_b, spread_deg, signs):
    """The simulator: the pack assembled in `pose` with every agent spread_deg off its node's
    radial line; the agents of node j step dv_b towards their node's floor projection (lift)
    where signs[j] > 0, away (lower) where < 0, all at once (Pack.move_agents). Returns (angle
    between the load's normal and the desired normal [deg], node dz [m] x3)."""
    from shared_algo.trajectory import normal
    from sim_harness.placement import load_nodes, place_agents
    nodes = load_nodes(g, (pose.x, pose.y), pose.z, pose.yaw, pose.tilt, pose.tilt_dir)
    ax, ay = place_agents(g, nodes, [spread_deg] * N_AGENTS)
    p = Pack(g)
    p.set_from_nodes(ax, ay, nodes)
    z0 = p.nz[:]
    bx, by = p.ax[:], p.ay[:]
    for i in range(N_AGENTS):
        j = node_of(i)
        ux, uy = nodes[j][0] - ax[i], nodes[j][1] - ay[i]
        d = math.hypot(ux, uy)
        bx[i] += signs[j] * dv_b * ux / d
        by[i] += signs[j] * dv_b * uy / d
    if p.move_agents(bx, by) < 1.0:
        raise RuntimeError("the load could not follow the agents")
    n, d = p.normal(), normal(pose)
    c = max(-1.0, min(1.0, sum(a * b for a, b in zip(n, d))))
    return math.degrees(math.acos(c)), [p.nz[k] - z0[k] for k in range(3)]
