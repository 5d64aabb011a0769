# ESP32 HAL (stock MicroPython): three DC motors through DRV8833-style H-bridges, WiFi station,
# UDP, the hardware watchdog. Interface: see hal_unix.py (same methods).
#
# Motors: each wheel's bridge has two inputs, IN1 and IN2, both driven by machine.PWM
# (config motor_pins [[in1, in2], [in1, in2], [in1, in2]], wheel 0..2 as in shared_algo.omni).
#   forward  IN1 = duty, IN2 = 0      reverse  IN1 = 0, IN2 = duty      stop  both 0 (coast)
# duty = |w| / max_wheel_speed_rad_s of full scale: open loop, no encoders; calibrate
# max_wheel_speed_rad_s to the wheel speed at full duty. motor_invert flips a wheel wired the
# other way round. Until setup() the pins are left alone (inputs; the DRV8833's inputs have
# pull-downs, so its outputs coast): a robot with a bad motor_pins never drives them.
#
# Watchdog: machine.WDT cannot be stopped once started, so it is started only when the robot
# is armed (the app then feeds it every <= 50 ms from its loop). Before that, mpremote and
# other host tools can interrupt and upload at leisure. Once it runs and no loop feeds it
# (Ctrl-C to the REPL: release(); a soft reset, which does not stop it: boot.py calls
# after_reset()), a timer feeds it, so the REPL and an upload are not cut short by a reset;
# the motors are stopped then. Arming again stops that timer: the loop feeds it from then on.
# RTC memory holds b"wdt" from arming until a hard reset, which is what tells boot.py.
#
# Safe mode: a file /nomain, or the BOOT button (GPIO0) held down while main.py starts
# (press EN/RST, let go, then hold BOOT for a second; held during the reset itself it enters
# the ROM bootloader instead, which is harmless), and main.py does not start the app.

import os
import select
import socket
import time

import machine
import network

try:
    from micropython import const
except ImportError:
    def const(x):
        return x

_SAFE_PIN = const(0)  # BOOT button on most ESP32 DevKits, low when pressed
_RX_MAX = const(257)  # wire.MAX_PACKET + 1
_WIFI_WAIT_MS = const(15000)  # how long setup() waits for the access point
_FULL = const(65535)  # duty_u16 full scale
_BOOT_WDT_MS = const(2000)  # timeout given when boot.py takes over a running watchdog
_feeder = None  # machine.Timer feeding a started watchdog while no loop does


def _keep_fed(wdt):
    global _feeder
    if _feeder is None:
        _feeder = machine.Timer(0)
        _feeder.init(period=500, mode=machine.Timer.PERIODIC, callback=lambda t: wdt.feed())


def after_reset():
    """boot.py: after a soft reset with the watchdog running, keep it fed. Returns whether it
    was running."""
    rtc = machine.RTC()
    if machine.reset_cause() != machine.SOFT_RESET:
        rtc.memory(b"")  # a hard reset stops the watchdog
        return False
    if rtc.memory() != b"wdt":
        return False
    _keep_fed(machine.WDT(timeout=_BOOT_WDT_MS))
    return True


class Hal:
    platform = "esp32"
    REQUIRED = ("wifi_ssid", "motor_pins")
    CLOCKS = ("realtime",)

    def __init__(self, compass=None):
        # compass: any object with heading() -> [rad, CCW from world +x], or None (then the
        # heading field of each packet, from the mocap relay, is used)
        self._compass = compass
        self._pwm = None  # [(in1, in2), ...] machine.PWM per wheel
        self._inv = (False, False, False)
        self._max = 1.0
        self._sock = None
        self._poll = None
        self._wlan = None
        self._wdt = None

    def config_path(self):
        return "/config.json"

    def safe_mode(self):
        try:
            if "nomain" in os.listdir("/"):
                return "file /nomain present"
        except OSError:
            pass
        if machine.Pin(_SAFE_PIN, machine.Pin.IN, machine.Pin.PULL_UP).value() == 0:
            return "BOOT button held"
        return None

    def check_pin(self, g):
        if 6 <= g <= 11:
            return "is wired to the SPI flash"
        if 34 <= g <= 39:
            return "is input only"
        if g > 39:
            return "does not exist on the ESP32"
        return None

    def setup(self, cfg):
        errors = []
        if cfg.get("motor_pins") and cfg.get("motor_pwm_hz"):
            self._max = cfg.get("max_wheel_speed_rad_s") or 1.0
            self._inv = tuple(cfg.get("motor_invert") or (False, False, False))
            try:
                f = cfg["motor_pwm_hz"]
                self._pwm = [(machine.PWM(machine.Pin(a), freq=f, duty_u16=0),
                              machine.PWM(machine.Pin(b), freq=f, duty_u16=0))
                             for a, b in cfg["motor_pins"]]
            except (ValueError, OSError) as e:
                errors.append("%s: motor_pins: %s" % (self.config_path(), e))
                self._pwm = None
        if cfg.get("id") is None or cfg.get("port") is None or not cfg.get("wifi_ssid"):
            return errors
        self._wifi(cfg)
        try:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(socket.getaddrinfo(cfg.get("bind") or "0.0.0.0", cfg["port"])[0][-1])
            s.setblocking(False)
        except OSError as e:
            errors.append("%s: port: cannot bind udp %d (%s)" % (
                self.config_path(), cfg["port"], e))
            return errors
        self._sock = s
        self._poll = select.poll()
        self._poll.register(s, select.POLLIN)
        return errors

    def _wifi(self, cfg):
        name = "pack-%d" % cfg["id"]
        try:
            network.hostname(name)  # before the interface comes up, so DHCP sends it
        except AttributeError:
            pass  # MicroPython before 1.20: set below with dhcp_hostname
        w = network.WLAN(network.STA_IF)
        w.active(True)
        if not hasattr(network, "hostname"):
            w.config(dhcp_hostname=name)
        w.config(pm=w.PM_NONE)  # power saving off: it adds 100+ ms of receive latency
        self._wlan = w
        if not w.isconnected():
            w.connect(cfg["wifi_ssid"], cfg.get("wifi_password") or "")
        t0 = time.ticks_ms()
        while not w.isconnected() and time.ticks_diff(time.ticks_ms(), t0) < _WIFI_WAIT_MS:
            time.sleep_ms(100)  # Ctrl-C works here: no watchdog yet
        if w.isconnected():
            print("%s: wifi %s, address %s" % (name, cfg["wifi_ssid"], w.ifconfig()[0]))
        else:
            # the driver keeps trying by itself; the robot stays still until packets come
            print("%s: wifi %s not connected yet (status %s), still trying" % (
                name, cfg["wifi_ssid"], w.status()))

    # -- motors --------------------------------------------------------------------------------
    def motors(self, w):
        p = self._pwm
        if p is None:
            return
        for k in range(3):
            x = -w[k] if self._inv[k] else w[k]
            d = int(abs(x) * _FULL / self._max)
            if d > _FULL:
                d = _FULL
            if x >= 0.0:
                p[k][1].duty_u16(0)
                p[k][0].duty_u16(d)
            else:
                p[k][0].duty_u16(0)
                p[k][1].duty_u16(d)

    def stop(self):
        p = self._pwm
        if p is None:
            return
        for a, b in p:
            a.duty_u16(0)
            b.duty_u16(0)

    def compass(self):
        c = self._compass
        return None if c is None else c.heading()

    # -- network -------------------------------------------------------------------------------
    def recv(self, ms):
        if self._sock is None:
            if ms > 0:
                time.sleep_ms(ms)
            return None
        for _ in self._poll.ipoll(ms):
            try:
                return self._sock.recvfrom(_RX_MAX)
            except OSError:
                return None
        return None

    def send(self, pkt, addr):
        try:
            self._sock.sendto(pkt, addr)
        except OSError:
            pass  # WiFi down or buffers full: telemetry is best effort

    # -- clock ---------------------------------------------------------------------------------
    def ticks_ms(self):
        return time.ticks_ms()

    def advance(self, t):
        pass  # real time only

    # -- watchdog ------------------------------------------------------------------------------
    def wdt_start(self, ms):
        global _feeder
        if _feeder is not None:  # the loop feeds it from now on
            _feeder.deinit()
            _feeder = None
        if self._wdt is None:
            self._wdt = machine.WDT(timeout=ms)
            machine.RTC().memory(b"wdt")

    def feed(self):
        if self._wdt is not None:
            self._wdt.feed()

    def release(self):
        # after Ctrl-C: motors are off; keep a running watchdog fed so the REPL stays usable
        if self._wdt is not None:
            _keep_fed(self._wdt)
