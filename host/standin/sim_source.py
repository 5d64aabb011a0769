"""The simulator as a mocap source, `sim` (registered with host.relay.mocap when this module is
imported: `pack relay` imports it when its config asks for source "sim", so that the other
commands, and `import host.cli`, do not pay for the simulator's imports): a scenario is simulated once and its
bodies (robot0..5, corner0..2, obstacle<k>, pack axes) are handed out as Snapshots at the
scenario's rate, in real time times `speed` (0: as fast as polled). For running the relay, or
any tool built on a MocapSource, without a motion-capture system or NatNet in between."""

import math
import time

from host.relay.mocap import MocapSource, RigidBody, Snapshot, register_source
from host.standin import motive_world
from sim_harness import runner
from sim_harness.scenario import load


class SimSource(MocapSource):
    name = "sim"

    def __init__(self, scenario="balance", speed=1.0, controller=None, seed=None):
        self.sc = load(scenario)
        if seed is not None:
            self.sc.seed = int(seed)
        self.speed = float(speed)
        self.controller = controller
        self.run = None
        self.k = 0
        self.t0 = None
        self.finished = False

    def open(self):
        self.run = runner.run(self.sc, controller=self.controller)
        self.k = 0
        self.t0 = time.monotonic()
        return self

    def _snapshot(self, k):
        tr, sc = self.run.trace, self.sc
        a, n = tr.agents[k], tr.nodes[k]
        bodies = {}
        for i in range(6):
            h = self.run.start.headings[i]
            bodies["robot%d" % i] = RigidBody(i + 1, "robot%d" % i, (a[2 * i], a[2 * i + 1], motive_world.AGENT_BODY_Z),
                                              (0.0, 0.0, math.sin(h / 2), math.cos(h / 2)), True, 0.0)
        for j in range(3):
            bodies["corner%d" % j] = RigidBody(10 + j, "corner%d" % j, tuple(n[3 * j:3 * j + 3]),
                                               (0.0, 0.0, 0.0, 1.0), True, 0.0)
        for m, (x, y, _r) in enumerate(sc.discs):
            bodies["obstacle%d" % m] = RigidBody(20 + m, "obstacle%d" % m, (x, y, 0.0), (0.0, 0.0, 0.0, 1.0), True, 0.0)
        return Snapshot(tr.t[k], k + 1, time.monotonic(), None, bodies)

    def poll(self, timeout_s=0.0):
        if self.run is None or self.finished:
            return None
        last = len(self.run.trace.t) - 1
        if self.speed <= 0:
            k = self.k
        else:
            due = (time.monotonic() - self.t0) * self.speed * self.sc.rate_hz
            k = min(last, int(due))
            if k < self.k:  # not due yet: wait (bounded by timeout_s) for the next frame
                wait = (self.k / (self.sc.rate_hz * self.speed)) - (time.monotonic() - self.t0)
                if wait > timeout_s:
                    time.sleep(max(0.0, timeout_s))
                    return None
                time.sleep(max(0.0, wait))
                k = self.k
        snap = self._snapshot(k)
        self.k = k + 1
        if self.k > last:
            self.finished = True
        return snap

    def close(self):
        self.run = None

    def stats(self):
        return {"frames": self.k, "finished": self.finished, "scenario": self.sc.name}


register_source("sim", SimSource)
