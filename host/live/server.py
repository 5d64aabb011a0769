"""The live view's server: a Foxglove WebSocket server (foxglove-sdk) with the channels of
host.live.channels, on a context of its own.

    view = LiveView("127.0.0.1", 8765)      # port 0: a free one (view.port says which)
    view.publish(v, now_s)                   # a channels.View; now_s: the caller's clock [s]
    view.log("robot 2 stopped: ...")         # /pack/log
    view.close()

Never in the way of the caller:
- nothing is encoded for a channel no client subscribes to (has_sinks), and /tf, /pack/tilt and
  /pack/nodes go out at most `max_hz` times a second of the caller's clock (30; 0: every tick),
  /pack/robots and the moving part of /scene at most `slow_hz` (10), the scene's obstacles, goal
  and route every STATIC_S (a client that joins gets them within 2 s): a relay at 360 Hz
  spends its time on its frames, not on the view (tools/bench_relay.py --live);
- logging only hands the bytes to the SDK, whose server sends them from threads of its own and
  keeps at most `backlog` messages per client, dropping the oldest (a client that reads nothing
  costs a bounded queue, one that vanishes is dropped);
- nothing raises into the caller once the server runs: an error is kept in `error` and the view
  goes quiet.

Messages logged before a client subscribes are not sent to it (the SDK keeps no history).
"""

import argparse
import json
import sys
import threading
import time

from host.live import channels as ch

__all__ = ["LiveView", "LiveError", "address", "add_live_flag", "DEFAULT_PORT", "BACKLOG"]

DEFAULT_HOST = "127.0.0.1"  # the lab network only on an explicit host
DEFAULT_PORT = 8765  # Foxglove's default
BACKLOG = 256  # messages kept per client before the oldest is dropped
MAX_HZ = 30.0  # /tf, /pack/tilt, /pack/nodes at most this often (the caller's clock) ...
SLOW_HZ = 10.0  # ... /pack/robots and the moving part of /scene this often ...
STATIC_S = 2.0  # ... and the obstacles, goal and route of /scene every this many seconds
_ENC = json.JSONEncoder(separators=(",", ":"), allow_nan=False)


class LiveError(Exception):
    """The live view cannot start (one line)."""


def address(text):
    """`[HOST:]PORT` -> (host, port); the host defaults to 127.0.0.1 (an argparse type)."""
    host, sep, port = str(text).rpartition(":")
    host = host.strip("[]") if sep else DEFAULT_HOST
    try:
        p = int(port)
    except ValueError:
        p = -1
    if not 0 <= p <= 65535 or (sep and not host):
        raise argparse.ArgumentTypeError("expected [HOST:]PORT with PORT in 0..65535 (0: a free one), got %r" % text)
    return host, p


def add_live_flag(p):
    p.add_argument("--live", type=address, metavar="[HOST:]PORT",
                   help="serve a live view to Foxglove (WebSocket, foxglove-sdk) on this port; binds "
                        "127.0.0.1 unless a host is given (0.0.0.0: the lab network); docs/LIVE.md")


class _Listener:
    """Counts the subscriptions (wait_for_client)."""

    def __init__(self):
        self.subscribed = threading.Event()
        self.subscriptions = 0
        self.last_at = None

    def on_subscribe(self, client, channel):
        self.subscriptions += 1
        self.last_at = time.monotonic()
        self.subscribed.set()

    def on_unsubscribe(self, client, channel):
        self.subscriptions = max(0, self.subscriptions - 1)


class LiveView:
    def __init__(self, host=DEFAULT_HOST, port=DEFAULT_PORT, name="robotic-pack", backlog=BACKLOG,
                 max_hz=MAX_HZ, slow_hz=SLOW_HZ, clock_ns=None):
        try:
            import foxglove  # noqa: PLC0415  (the `live` extra: only loaded for a live view)
            import foxglove.channels  # noqa: PLC0415
        except ImportError:
            raise LiveError("the live view needs the Foxglove SDK: pip install -e '.[live]' (foxglove-sdk)") from None
        self.host = host
        self._ctx = foxglove.Context()
        self._listener = _Listener()
        try:
            self._server = foxglove.start_server(name=name, host=host, port=port, context=self._ctx,
                                                 server_listener=self._listener, message_backlog_size=backlog)
        except Exception as e:  # noqa: BLE001  (the SDK raises its own error types)
            raise LiveError("cannot serve the live view on %s:%d: %s" % (host, port, e)) from None
        self.port = self._server.port
        self._chan = {}
        for topic, (encoding, schema) in ch.CHANNELS.items():
            if encoding == "json":
                self._chan[topic] = foxglove.Channel(topic, schema=schema, context=self._ctx)
            else:
                self._chan[topic] = getattr(foxglove.channels, schema + "Channel")(topic, context=self._ctx)
        if clock_ns is None:
            epoch, perf0 = time.time_ns(), time.perf_counter_ns()
            clock_ns = lambda: epoch + time.perf_counter_ns() - perf0  # noqa: E731
        self._clock = clock_ns
        self._last = 0
        self.fast_period = 1.0 / max_hz if max_hz > 0 else 0.0
        self.slow_period = 1.0 / slow_hz if slow_hz > 0 else 0.0
        self._next_fast = self._next_slow = self._next_static = None
        self.published = dict.fromkeys(ch.CHANNELS, 0)
        self.error = None
        self.closed = False

    @property
    def url(self):
        return "ws://%s:%d" % (self.host, self.port)

    def now_ns(self):
        t = self._clock()
        if t <= self._last:
            t = self._last + 1
        self._last = t
        return t

    def wants(self, topic):
        """Whether some client subscribes to the topic."""
        return not self.closed and self.error is None and self._chan[topic].has_sinks()

    def wait_for_client(self, timeout_s, settle_s=0.2):
        """True once some client has subscribed (within timeout_s), and its subscriptions have
        settled: none more for settle_s (a client subscribes to its panels' channels one after
        the other), 2 s at most."""
        if not self._listener.subscribed.wait(timeout_s):
            return False
        end = time.monotonic() + 2.0
        while time.monotonic() < end and time.monotonic() - self._listener.last_at < settle_s:
            time.sleep(0.01)
        return True

    def _json(self, topic, obj, log_ns):
        try:
            data = _ENC.encode(obj).encode()
        except ValueError:  # NaN or inf: not JSON, Foxglove would refuse it; the view skips it
            return
        self._chan[topic].log(data, log_time=log_ns)
        self.published[topic] += 1

    def publish(self, view, now_s, log_ns=None):
        """One tick (a channels.View) to the subscribed channels, within the rate limits of the
        caller's clock now_s; returns the log time used (None: nothing was due)."""
        if self.closed or self.error is not None:
            return None
        fast = self._next_fast is None or now_s >= self._next_fast
        slow = self._next_slow is None or now_s >= self._next_slow
        if not (fast or slow):
            return None
        try:
            log_ns = self.now_ns() if log_ns is None else log_ns
            if fast:
                self._next_fast = now_s + self.fast_period if self._next_fast is None else max(
                    self._next_fast + self.fast_period, now_s - self.fast_period)
                if self.wants(ch.TF):
                    self._chan[ch.TF].log(ch.transforms_json(view, log_ns), log_time=log_ns)
                    self.published[ch.TF] += 1
                if self.wants(ch.TILT):
                    self._json(ch.TILT, ch.tilt(view), log_ns)
                if view.nodes is not None and self.wants(ch.NODES):
                    self._json(ch.NODES, ch.nodes(view), log_ns)
            if slow:
                self._next_slow = now_s + self.slow_period if self._next_slow is None else max(
                    self._next_slow + self.slow_period, now_s - self.slow_period)
                if self.wants(ch.ROBOTS):
                    self._json(ch.ROBOTS, ch.robots(view), log_ns)
                if self.wants(ch.SCENE):
                    static = self._next_static is None or now_s >= self._next_static
                    if static:
                        self._next_static = now_s + STATIC_S
                    self._chan[ch.SCENE].log(ch.scene(view, log_ns, static=static), log_time=log_ns)
                    self.published[ch.SCENE] += 1
        except Exception as e:  # noqa: BLE001  (the view never ends a run)
            self.error = "live view: %s: %s" % (type(e).__name__, e)
            return None
        return log_ns

    def log(self, text, level=ch.WARNING, name="relay", log_ns=None):
        """One line on /pack/log (a warning by default; ch.INFO for a command)."""
        if not self.wants(ch.LOG):
            return
        try:
            log_ns = self.now_ns() if log_ns is None else log_ns
            self._json(ch.LOG, ch.log(text, log_ns, level, name), log_ns)
        except Exception as e:  # noqa: BLE001
            self.error = "live view: %s: %s" % (type(e).__name__, e)

    def close(self, timeout_s=1.0):
        """Stop the server. The SDK's stop() waits for every client to take what was sent to it,
        which a client that reads nothing never does: it is waited for timeout_s at most, in a
        thread of its own (the process then ends all the same)."""
        if not self.closed:
            self.closed = True
            if self.error is not None:  # it went quiet: say why, once
                print("pack: %s (the view stopped; the run went on)" % self.error, file=sys.stderr)

            def stop():
                try:
                    self._server.stop()
                except Exception:  # noqa: BLE001
                    pass
            t = threading.Thread(target=stop, name="live-view-stop", daemon=True)
            t.start()
            t.join(timeout_s)
