"""The firmware's drain bound and what it answers, on the unchanged firmware under the real
MicroPython unix port (docs/MUTATION.md, firmware-safety survivors):

- A flood that never runs dry: the robot takes at most 16 datagrams a turn, then acts, checks
  its motor timeout and reports. tests/test_firmware_safety.py floods it from a thread of the
  test, which on a loaded machine cannot always keep the robot's socket full, so an unbounded
  drain got through there sometimes. Here the HAL stand-in (hal_unix.Hal with recv() handing
  out a junk datagram whenever the socket has none, once the robot took a velocity) is a
  socket that is never empty: an unbounded drain never comes out.
- In lockstep, as in real time (tests/test_firmware.py), telemetry and acks sent to a robot are
  robot packets it neither acts on nor answers: lockstep answers setpoints alone."""
import socket
import time

from shared_algo import wire

from host.fleet import soak

Firmware = soak.FirmwareProcess
GEOM = {"wheel_radius_m": 0.03, "base_radius_m": 0.1, "max_wheel_speed_rad_s": 10.0,
        "wheel_offset_rad": 0.3}
TIMEOUT_MS = 150

_FLOODED = """import sys
sys.path.insert(0, %(firmware)r)
sys.path.append(%(root)r)
import app, fwconfig, hal_unix

JUNK = (bytes(40), ("127.0.0.1", 9))


class FloodedHal(hal_unix.Hal):
    flooded = False

    def recv(self, ms):
        if not self.flooded:
            got = hal_unix.Hal.recv(self, ms)
            if got is not None and got[0][3] == 2:  # a velocity (wire type, byte 3): flood on
                self.flooded = True
            return got
        got = hal_unix.Hal.recv(self, 0)
        return JUNK if got is None else got


hal = FloodedHal(sys.argv)
cfg, errors = fwconfig.load(hal.config_path(), hal)
errors += hal.setup(cfg)
app.Robot(hal, cfg, errors).run()
"""


def test_a_flood_that_never_runs_dry_holds_off_neither_the_timeout_nor_the_telemetry(tmp_path):
    main = tmp_path / "flooded.py"
    main.write_text(_FLOODED % {"firmware": str(soak.ROOT / "firmware"), "root": str(soak.ROOT)})
    cfg = dict(GEOM, id=1, mode="offboard", telemetry_hz=100, timeout_ms=TIMEOUT_MS)
    with Firmware(cfg, main=main) as fw:
        assert fw.command(wire.ARM) == "ok" and fw.command(wire.START) == "ok"
        fw.drain()
        t0 = time.monotonic()
        fw.send(fw.tx.velocity(fw.rid, 0.05, 0.0, 0.0, 0.0))  # takes it, then the flood
        moved = stopped = None
        tels = []
        while time.monotonic() - t0 < 2.0 and (stopped is None or len(tels) < 20):
            tel = fw.expect(wire.TELEMETRY, 0.5)
            if tel is None:
                break
            tels.append(tel)
            if any(tel["wheels"]):
                moved = time.monotonic() - t0
            elif moved is not None and stopped is None:
                stopped = time.monotonic() - t0
        print("\nendless flood: %d telemetry, wheels stopped %s s after the velocity, rejected %s"
              % (len(tels), stopped and round(stopped, 3), tels and tels[-1]["rejected"]))
        assert moved is not None and stopped is not None, (moved, stopped, len(tels), fw.console()[-500:])
        # the timeout (150 ms; the robot's clock counts whole ms), within TIMING.md's 100 ms margin
        assert 0.149 <= stopped < TIMEOUT_MS / 1000.0 + 0.1, stopped
        assert len(tels) >= 20, len(tels)  # it kept reporting while flooded
        # and it kept reading the flood: 16 a turn, every one decoded and counted as rejected
        assert tels[-1]["rejected"] > tels[0]["rejected"] + 100, (tels[0]["rejected"], tels[-1]["rejected"])


def test_in_lockstep_robot_packets_sent_to_a_robot_are_not_answered():
    cfg = dict(GEOM, id=3, clock="lockstep", preset="lab", controller="toggle")
    with Firmware(cfg) as fw:
        assert fw.command(wire.CLEAR_ESTOP) == "ok"  # a checked command: we are its peer
        nonce = fw.tx.bound(fw.rid)
        fw.drain()
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            other.bind(("127.0.0.1", 0))
            other.settimeout(0.3)
            for who in (4, wire.HOST_CLI):  # as a robot (refused: 'sender'), as a host tool
                tx = wire.Sender(soak.KEY, who)
                other.sendto(bytes(tx.telemetry(fw.rid, 0, 0, (0.0, 0.0, 0.0), 0, 0, 0, 0, 0,
                                                (0, 2, 0), 1, 1, 0, to=nonce)), fw.addr)
                other.sendto(bytes(tx.ack(fw.rid, 1, 0, to=nonce)), fw.addr)
            try:
                got = other.recv(512)
            except socket.timeout:
                got = None
            assert got is None, got  # nothing to the sender of those
        finally:
            other.close()
        assert fw.expect(wire.TELEMETRY, 0.3) is None  # nor to us: lockstep answers setpoints only
        tel = fw.measurement(soak.example_measurement())
        assert tel is not None and tel["rejected"] == 2, tel  # the two robot-signed ones refused
