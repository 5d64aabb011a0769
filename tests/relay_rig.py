"""A lab on loopback for attacking `pack relay`: a fake Motive (real NatNet over UDP), the real
`pack relay` as a subprocess (as a user runs it), six robot stand-in sockets that decode what the
relay sends them, and the relay's status lines as they are printed.

    with RelayRig(tmp_path) as rig:
        rig.wait(lambda: rig.count(0) >= 20, 10)     # measurements flow to robot 0
        rig.spoof_data(datagram)                     # from the server's own data socket
        rig.status_lines() ...

The scene holds still (the `balance` scenario's start) unless `bodies_fn` says otherwise, so every
robot's measurement is the same from frame to frame but for its time stamp. Every wait is bounded;
the relay is ended (SIGTERM, then SIGKILL) by its pid.
"""
import gc
import os
import signal
import socket
import subprocess
import sys
import threading
import time

from shared_algo import wire
from host.standin import motive_world
from sim_harness import scenario
from host.standin.fake_motive import FakeMotive
from sim_harness.placement import start_configuration

import waiting

KEY = bytes(range(7, 39))
LO = "127.0.0.1"
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MEAS_FIELDS = ("heading", "node_dx", "node_dy", "node_z", "centre_dx", "centre_dy", "goal_dx", "goal_dy")


def still_bodies(load_body=False):
    """The balance scenario's start as Motive streams it (Y up): [(id, name, pos, quat)]; with
    load_body, the load as one body "load" (level, at the corners' centre) for the corners."""
    sc = scenario.load("balance")
    st = start_configuration(sc)
    out = motive_world.bodies(sc, st.ax, st.ay, st.headings, st.nodes)
    if load_body:
        corners = [b for b in out if b[1].startswith("corner")]
        centre = tuple(sum(c[2][k] for c in corners) / 3.0 for k in range(3))
        out = [b for b in out if not b[1].startswith("corner")] + [(10, "load", centre, (0.0, 0.0, 0.0, 1.0))]
    return out


def decoder(robot):
    """decode(datagram) -> (kind, x) of a packet sent to robot `robot` (shared_algo.wire), as a
    logger decodes it: the stand-in robots never answer the relay's pings, so its packets are
    bound to no boot nonce, which a robot's own receiver would refuse."""
    return wire.Receiver(KEY, None).decode


def meas_values(m):
    """A measurement's fields but its time stamp (the scene holds still: these do too)."""
    return tuple(round(getattr(m, f), 5) for f in MEAS_FIELDS) + tuple(
        (round(m.obs_dx[k], 5), round(m.obs_dy[k], 5)) for k in range(m.n_obs))


class RelayRig:
    def __init__(self, tmp_path, bodies_fn=None, version=(3, 0), rate_hz=120.0, pack_extra="",
                 record=None, duration_s=30.0, mode="onboard", load_body=False, extra_args=(), verbose=True):
        self.tmp = tmp_path
        self.verbose = verbose  # --verbose: the long status line each second (status_lines() reads it)
        self.load_body = load_body
        self.bodies = still_bodies(load_body)
        self._user_bodies = bodies_fn or (lambda t: self.bodies)
        self._glitch = None  # [frames left, fn(bodies) -> bodies]
        self._lock = threading.Lock()
        self.version, self.rate_hz, self.pack_extra = version, rate_hz, pack_extra
        self.record, self.duration_s, self.mode = record, duration_s, mode
        self.extra_args = list(extra_args)  # more flags for `pack relay` (--live 0 ...)
        self.fake = self.proc = None
        self.sinks = []
        self.got = [[] for _ in range(6)]  # per robot: (time received, kind, x)
        self.lines = []  # the relay's stdout, line by line: (time, text)
        self.err = []
        self._stop = threading.Event()
        self._threads = []
        self.telemetry_port = None

    # ---- set up, tear down -------------------------------------------------------------------
    def __enter__(self):
        try:
            self.start()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc):
        self.close()

    def start(self):
        # the stand-in Motive streams from a thread of this (the test's) process: a collection of
        # everything earlier tests left in it would stall its frames, and so the relay, for up to
        # a second late in a whole suite (seen once, 1.2 s). The objects alive now are left out
        # of the collections until close() (gc.freeze); what the run makes is still collected.
        gc.collect()
        gc.freeze()
        self._frozen = True
        self.fake = FakeMotive(self._bodies_fn, version=self.version, rate_hz=self.rate_hz, command_port=0,
                               data_port=0, multicast=False, interface=LO).start(self.duration_s + 10)
        for _ in range(6):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((LO, 0))
            s.settimeout(0.05)
            waiting.stamp_arrivals(s)  # arrival times by the kernel: this process's own load is not in them
            self.sinks.append(s)
        key = self.tmp / "pack.key"
        key.write_text(KEY.hex())
        os.chmod(key, 0o600)
        robots = "".join('[[robots]]\nid = %d\nbody = "robot%d"\naddress = "127.0.0.1"\nport = %d\n'
                         % (i, i, s.getsockname()[1]) for i, s in enumerate(self.sinks))
        self.config = self.tmp / "pack.toml"
        self.config.write_text(
            '[pack]\npreset = "paper-sim"\nmode = "%s"\nkey_file = "%s"\nrate_hz = 50\n%s\n'
            '[mocap]\nsource = "natnet"\nserver_ip = "127.0.0.1"\ncommand_port = %d\nmulticast = false\n'
            'local_ip = "127.0.0.1"\n[load]\n%s\n%s'
            % (self.mode, key, self.pack_extra, self.fake.command_port,
               'body = "load"' if self.load_body else 'corners = ["corner0", "corner1", "corner2"]', robots))
        cmd = [sys.executable, "-m", "host.cli", "relay", "--config", str(self.config), "--bind", LO,
               "--no-advertise", "--duration-s", str(self.duration_s)] + (["--verbose"] if self.verbose else [])
        if self.record:
            cmd += ["--record", str(self.record)]
        cmd += self.extra_args
        env = dict(os.environ, PYTHONUNBUFFERED="1")  # status lines as they are printed
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, bufsize=1, env=env)
        for target in (self._read_out, self._read_err, *[(lambda i=i: self._read_sink(i)) for i in range(6)]):
            t = threading.Thread(target=target, daemon=True)
            t.start()
            self._threads.append(t)
        self.wait(lambda: self.telemetry_port is not None or self.proc.poll() is not None, 20)
        assert self.telemetry_port is not None, (self.proc.poll(), self.stderr())
        assert self.wait(lambda: min(self.count(i) for i in range(6)) >= 5, 20), (self.counts(), self.stderr())

    def close(self):
        if getattr(self, "_frozen", False):
            gc.unfreeze()
            self._frozen = False
        if self.proc is not None:
            waiting.end_process(self.proc)
        self._stop.set()
        for t in self._threads:
            t.join(5)
        for s in self.sinks:
            s.close()
        if self.fake is not None:
            self.fake.stop()

    def end(self, timeout_s=20):
        """SIGTERM the relay (as Ctrl-C) and wait for it; its return code."""
        os.kill(self.proc.pid, signal.SIGTERM)
        rc = self.proc.wait(timeout_s)
        for t in self._threads[:2]:
            t.join(5)
        return rc

    # ---- readers -------------------------------------------------------------------------------
    def _read_out(self):
        for line in self.proc.stdout:
            self.lines.append((time.monotonic(), line.rstrip("\n")))
            if self.telemetry_port is None and "telemetry on UDP" in line:
                self.telemetry_port = int(line.split("telemetry on UDP", 1)[1].split(",")[0])

    def _read_err(self):
        for line in self.proc.stderr:
            self.err.append(line)

    def _read_sink(self, i):
        decode = decoder(i)
        s = self.sinks[i]
        deadline = time.monotonic() + self.duration_s + 30
        while not self._stop.is_set() and time.monotonic() < deadline:
            try:
                got = waiting.recv_stamped(s, 0.05)
            except OSError:
                return
            if got is None:
                continue
            data, stamp = got
            kind, x = decode(data)
            if kind == wire.MEASUREMENT:
                x = (x.t, meas_values(x), x)
            # its arrival, on time.monotonic()'s clock
            self.got[i].append((stamp - time.time() + time.monotonic(), kind, x))

    # ---- what happened ------------------------------------------------------------------------
    def stderr(self):
        return "".join(self.err)

    def status_lines(self, since=0.0):
        return [text for t, text in self.lines if t >= since and text.startswith("mocap")]

    def measurements(self, robot, since=0.0):
        """[(time received, values but the time stamp, Measurement)] robot `robot` was sent."""
        return [(t, x[1], x[2]) for t, kind, x in list(self.got[robot]) if kind == wire.MEASUREMENT and t >= since]

    def count(self, robot, since=0.0):
        return len(self.measurements(robot, since))

    def counts(self, since=0.0):
        return [self.count(i, since) for i in range(6)]

    def packets(self, robot, since=0.0):
        return [(t, kind, x) for t, kind, x in list(self.got[robot]) if t >= since]

    @staticmethod
    def wait(cond, timeout_s, step_s=0.01):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if cond():
                return True
            time.sleep(step_s)
        return cond()

    def alive(self):
        return self.proc.poll() is None

    # ---- attacks -------------------------------------------------------------------------------
    def _bodies_fn(self, t):
        out = self._user_bodies(t)
        with self._lock:
            g = self._glitch
            if g is not None and g[0] > 0:
                g[0] -= 1
                g.append(self.fake.counters["frames_sent"])  # this frame's is sent after it
                return g[1]([tuple(b) for b in out])
        return out

    def glitch(self, fn, frames=1, timeout_s=5.0):
        """The next `frames` frames Motive streams carry fn(bodies) instead of the bodies
        ([(id, name, position, quaternion)], Motive's axes); returns once they are sent."""
        with self._lock:
            self._glitch = [frames, fn]
        assert self.wait(lambda: self._glitch[0] == 0, timeout_s)
        sent = self._glitch[-1]
        assert self.wait(lambda: self.fake.counters["frames_sent"] > sent, timeout_s)  # on the wire

    def client_address(self):
        """The relay's NatNet socket, where Motive unicasts its frames."""
        assert self.wait(lambda: bool(self.fake.clients), 5)
        return self.fake.clients[0]

    def spoof_data(self, data, to=None):
        """Send `data` from the server's own data socket (a buggy Motive, or a spoofer on the
        path: the source address and port are the server's)."""
        self.fake._data.sendto(data, to or self.client_address())

    def spoof_command(self, data, to=None):
        """Send `data` from the server's own command socket (its replies come from there)."""
        self.fake._cmd.sendto(data, to or self.client_address())

    def foreign(self, data, to=None):
        """Send `data` from another socket on the same host (another program, another port)."""
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.sendto(data, to or self.client_address())
        finally:
            s.close()

    def frame(self, **change):
        """The fake's next frame (as it would send it), changed: a NatNet Frame."""
        k = int((time.perf_counter() - (self.fake._t0 or time.perf_counter())) * self.rate_hz)
        f = self.fake.make_frame(k)
        for name, v in change.items():
            setattr(f, name, v)
        return f
