"""firmware/fwconfig.py's checks of a robot's config.json, the file the robot runs, here under
CPython with a stand-in HAL (its REQUIRED fields, CLOCKS and check_pin, as hal_esp32.Hal has
them): the integer bounds met exactly (id 0..5, timeout_ms 10..60000, port 1..65535), the fields
the ESP32 requires and that must not be empty, a clock the platform lacks, motor pins the board
cannot drive, and the key file found beside the config file. A bad field is one error line and
None in the config, so the robot starts in the fault state (tests/test_firmware_safety.py runs
that on MicroPython). Expected values: the bounds and messages fwconfig documents."""
import importlib.util
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("fwconfig_under_test", ROOT / "firmware" / "fwconfig.py")
fwconfig = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fwconfig)

KEY_HEX = bytes(range(1, 33)).hex()


class Esp32Like:
    """The ESP32 HAL's config-facing parts (firmware/hal_esp32.py)."""
    platform = "esp32"
    REQUIRED = ("wifi_ssid", "motor_pins")
    CLOCKS = ("realtime",)

    @staticmethod
    def check_pin(g):
        return "is input only" if 34 <= g <= 39 else None


class UnixLike:
    platform = "linux"


def checked(raw, tmp_path, hal=UnixLike(), key=True):
    if key:
        (tmp_path / "key.hex").write_text(KEY_HEX + "\n")
    return fwconfig.check(raw, str(tmp_path / "config.json"), hal)


def errors_of(raw, tmp_path, **kw):
    return [e.split(": ", 1)[1] for e in checked(raw, tmp_path, **kw)[1]]


@pytest.mark.parametrize("field, good, bad", [
    ("id", (0, 5), (-1, 6)),
    ("timeout_ms", (10, 60000), (9, 60001)),
    ("port", (1, 65535), (0, 65536)),
    ("motor_pwm_hz", (100, 100000), (99, 100001)),
])
def test_integer_fields_are_taken_at_their_bounds_and_refused_one_past(field, good, bad, tmp_path):
    lo, hi = good
    for v in good:
        cfg, errors = checked({"id": 1, field: v}, tmp_path)
        assert errors == [] and cfg[field] == v, (field, v, errors)
    for v in bad + (float(lo), True, "%d" % lo):  # 10.0, a bool, a string: not integers
        cfg, errors = checked({"id": 1, field: v}, tmp_path)
        assert cfg[field] is None, (field, v)
        assert [e.split(": ", 1)[1] for e in errors] == [
            "%s: must be an integer in %d..%d, got %s" % (field, lo, hi, fwconfig._got(v))], errors


def test_the_default_timeout_is_250_ms(tmp_path):
    cfg, errors = checked({"id": 0}, tmp_path)
    assert errors == [] and cfg["timeout_ms"] == 250


def test_the_esp32s_required_fields_must_be_there_and_not_empty(tmp_path):
    pins = [[12, 13], [14, 15], [16, 17]]
    assert errors_of({"id": 0, "wifi_ssid": "lab", "motor_pins": pins}, tmp_path, hal=Esp32Like()) == []
    assert errors_of({"id": 0}, tmp_path, hal=Esp32Like()) == [
        "motor_pins: missing (required)", "wifi_ssid: missing (required)"]
    assert errors_of({"id": 0, "wifi_ssid": "", "motor_pins": pins}, tmp_path, hal=Esp32Like()) == [
        "wifi_ssid: must not be empty"]
    assert errors_of({"id": 0, "wifi_ssid": ""}, tmp_path) == []  # the unix port needs no wifi
    assert errors_of({}, tmp_path) == ["id: missing (required)"]


def test_a_clock_the_platform_lacks_is_refused(tmp_path):
    base = {"id": 0, "wifi_ssid": "lab", "motor_pins": [[12, 13], [14, 15], [16, 17]]}
    cfg, errors = checked(dict(base, clock="lockstep"), tmp_path, hal=Esp32Like())
    assert [e.split(": ", 1)[1] for e in errors] == [
        "clock: 'lockstep' is not available on esp32 (use realtime)"] and cfg["clock"] is None
    cfg, errors = checked(dict(base, clock="realtime"), tmp_path, hal=Esp32Like())
    assert errors == [] and cfg["clock"] == "realtime"
    cfg, errors = checked({"id": 0, "clock": "lockstep"}, tmp_path)  # the unix port has both
    assert errors == [] and cfg["clock"] == "lockstep"
    cfg, errors = checked(dict(base, clock="fast"), tmp_path, hal=Esp32Like())  # one error, not two
    assert [e.split(": ", 1)[1] for e in errors] == [
        "clock: must be one of realtime, lockstep, got 'fast'"], errors


def test_motor_pins_the_board_cannot_drive_are_named_each(tmp_path):
    base = {"id": 0, "wifi_ssid": "lab"}
    cfg, errors = checked(dict(base, motor_pins=[[12, 35], [14, 15], [16, 39]]), tmp_path, hal=Esp32Like())
    assert [e.split(": ", 1)[1] for e in errors] == [
        "motor_pins: GPIO 35 is input only", "motor_pins: GPIO 39 is input only"]
    assert cfg["motor_pins"] is None
    cfg, errors = checked(dict(base, motor_pins=[[12, 13], [14, 15], [16, 17]]), tmp_path, hal=Esp32Like())
    assert errors == [] and cfg["motor_pins"] == [[12, 13], [14, 15], [16, 17]]


def test_the_key_file_is_found_beside_the_config_file(tmp_path):
    cfg, errors = checked({"id": 0}, tmp_path)
    assert errors == [] and cfg["key_file"] == str(tmp_path / "key.hex")
    assert cfg["key"] == bytes(range(1, 33))
    other = tmp_path / "elsewhere"
    other.mkdir()
    (other / "k.hex").write_text(KEY_HEX)
    cfg, errors = checked({"id": 0, "key_file": str(other / "k.hex")}, tmp_path)  # absolute: as is
    assert errors == [] and cfg["key_file"] == str(other / "k.hex") and cfg["key"] == bytes(range(1, 33))
    cfg, errors = checked({"id": 0, "key_file": "sub/k.hex"}, tmp_path)  # relative: from the folder
    assert cfg["key_file"] == str(tmp_path / "sub" / "k.hex") and cfg["key"] is None
    assert errors[0].startswith("%s: key_file: cannot read %r" % (tmp_path / "config.json", str(tmp_path / "sub" / "k.hex")))
    # a config at the root of the file system (the ESP32's /config.json): the key is /key.hex
    cfg, errors = fwconfig.check({"id": 0}, "/config.json", UnixLike())
    assert cfg["key_file"] == "/key.hex"
    # a config path without a folder (the current one): the key file's name as it is
    cfg, errors = fwconfig.check({"id": 0}, "config.json", UnixLike())
    assert cfg["key_file"] == "key.hex"
