"""Why obstacle-course is lost in the MuJoCo world (docs/PHYSICS.md): the drives' lag against the
toggle rule's one-tick test. Prints the two tables there:

  1. the MuJoCo world with its servo gains and drive force changed: the median (and 5th
     percentile) share of a tick's commanded step a robot completes within that tick, the toggle
     flips, the largest tilt and the verdict;
  2. the kinematic world with an injected lag (each robot does (1 - lag) of this tick's step and
     lag of the last tick's), for toggle and trim.

    .venv/bin/python tools/toggle_lag.py [--scenario obstacle-course] [--quick]

One process, deterministic (the scenario's seed); about 60 s on a free core (--quick: the first
rows only)."""

import argparse
import os
import random
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from sim_harness import runner, scenario  # noqa: E402
from sim_harness.placement import start_configuration  # noqa: E402


def mujoco_row(name, tau, drive=None, robot_kg=None, mu=None, wheel_base=None):
    from sim_harness.worlds import mujoco_model as mm
    sc = scenario.load(name)
    sc.bodies = dict(sc.bodies, drive_tau_s=tau)
    if drive is not None:
        sc.bodies = dict(sc.bodies, drive_force_n=drive)
    if mu is not None:
        sc.bodies = dict(sc.bodies, mu=mu)
    if wheel_base is not None:
        sc.bodies = dict(sc.bodies, wheel_base_m=wheel_base)
    if robot_kg is not None:
        sc.bodies = dict(sc.bodies, robot_mass_kg=robot_kg)
    done = []
    move = mm.MujocoWorld.move_agents

    def tracked(self, ax, ay):  # the share of the commanded step done within the tick
        a0 = np.array([self.ax, self.ay])
        d = np.array([ax, ay]) - a0
        out = move(self, ax, ay)
        got = np.array([self.ax, self.ay]) - a0
        n = np.linalg.norm(d, axis=0)
        ok = n > 5e-4  # steps of at least 0.5 mm (0.025 m/s)
        done.extend((got[:, ok] * d[:, ok]).sum(0) / n[ok] ** 2)
        return out

    mm.MujocoWorld.move_agents = tracked
    try:
        t0 = time.perf_counter()
        r = runner.run(sc, world="mujoco", record=False)
    finally:
        mm.MujocoWorld.move_agents = move
    s = r.metrics.summary()
    return dict(step_done_median=float(np.median(done)), step_done_p5=float(np.percentile(done, 5)),
                flips=s["toggle_flips"], max_tilt_deg=s["max_tilt_deg"], success=s["success"],
                failures=s["failures"], time_to_goal_s=s["time_to_goal_s"], wall_s=time.perf_counter() - t0)


def lagged_start(sc, lag):
    """Scenario sc's start with its pack's drives lagging: each tick every robot moves (1 - lag)
    of that tick's commanded step and `lag` of the previous tick's (the servos' lag, no mass)."""
    st = start_configuration(sc, random.Random(sc.seed))
    pack = st.pack
    move = pack.move_agents
    last = [[0.0] * 6, [0.0] * 6]

    def lagging(ax, ay):
        dx = [ax[i] - pack.ax[i] for i in range(6)]
        dy = [ay[i] - pack.ay[i] for i in range(6)]
        tx = [pack.ax[i] + (1 - lag) * dx[i] + lag * last[0][i] for i in range(6)]
        ty = [pack.ay[i] + (1 - lag) * dy[i] + lag * last[1][i] for i in range(6)]
        last[0], last[1] = dx, dy
        return move(tx, ty)

    pack.move_agents = lagging
    return st


def lagged_row(name, lag, controller=None, deadband=None):
    sc = scenario.load(name)
    if deadband is not None:
        sc.gains = dict(sc.gains, toggle_deadband=deadband)
    st = lagged_start(sc, lag)
    s = runner.run(sc, start=st, controller=controller, record=False).metrics.summary()
    return dict(flips=s["toggle_flips"], max_tilt_deg=s["max_tilt_deg"], success=s["success"],
                failures=s["failures"], time_to_goal_s=s["time_to_goal_s"])


def verdict(r):
    return "success, goal %.2f s" % r["time_to_goal_s"] if r["success"] else ", ".join(r["failures"])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="obstacle-course")
    ap.add_argument("--quick", action="store_true", help="the first rows of each table only")
    a = ap.parse_args(argv)
    # drive_tau_s, drive_force_n, robot_mass_kg, mu, wheel_base_m (None: the scenario's). A
    # drive stronger than friction (mu N, about 5 N for a 1 kg robot on mu 0.5) only spins its
    # wheels, so the strong drives get a floor that grips them (mu 20); and one whose
    # accelerations beat g * arm / h (about 4 m/s^2 on the lab robot) tips its robot over, so
    # they get a 1 m wheel base
    rows = [("10 ms servo, 3 N (default)", 0.01, None, None, None, None),
            ("10 ms servo, 20 N, mu 20, 1 m base", 0.01, 20.0, None, 20.0, 1.0),
            ("10 ms servo, 1000 N, mu 20, 1 m base", 0.01, 1000.0, None, 20.0, 1.0),
            ("2 ms servo, 3 N", 0.002, None, None, None, None),
            ("2 ms servo, 3 N, 0.25 kg", 0.002, None, 0.25, None, None),
            ("2 ms servo, 20 N, mu 20, 1 m base", 0.002, 20.0, None, 20.0, 1.0),
            ("2 ms servo, 100 N, mu 20, 1 m base", 0.002, 100.0, None, 20.0, 1.0)]
    print("| drive | step done (median / 5th pct) | toggle flips | max tilt | verdict |")
    print("|---|---|---|---|---|")
    for label, tau, drive, kg, mu, base in rows[:1] if a.quick else rows:
        r = mujoco_row(a.scenario, tau, drive, kg, mu, base)
        print("| %s | %.2f / %.2f | %d | %.1f deg | %s |" % (label, r["step_done_median"], r["step_done_p5"],
                                                          r["flips"], r["max_tilt_deg"], verdict(r)), flush=True)
    print("\n| kinematic world, lag | controller | toggle flips | max tilt | verdict |")
    print("|---|---|---|---|---|")
    lags = [(0.0, None, None), (0.2, None, None), (0.43, None, None), (0.6, None, None),
            (0.43, "trim", None), (0.43, None, 0.0005)]
    for lag, ctl, db in lags[:2] if a.quick else lags:
        r = lagged_row(a.scenario, lag, ctl, db)
        print("| %g | %s%s | %d | %.1f deg | %s |" % (lag, ctl or "toggle", "" if db is None else
                                                     ", deadband %g mm" % (1e3 * db), r["flips"],
                                                     r["max_tilt_deg"], verdict(r)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
