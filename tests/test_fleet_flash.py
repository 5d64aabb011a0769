"""`pack flash`, without a board: the esptool v5 commands and offsets per chip, the image checks,
the errors for a missing file or port, and real esptool against a pty with no chip behind it.
Nothing here can show a flash actually written: there is no ESP32 on this machine."""
import os
import pty
import struct
import sys

import pytest

from host.fleet import flash
from host.fleet.errors import FleetError


def image(path, chip_id):
    """An ESP image header (magic 0xE9, extended header chip id at byte 12) + padding."""
    head = bytes([0xE9, 3, 2, 0x20]) + struct.pack("<I", 0x40080000) + bytes(4) + \
        struct.pack("<H", chip_id) + bytes(10)
    path.write_bytes(head + bytes(1000))
    return str(path)


@pytest.fixture
def port(tmp_path):
    m, s = pty.openpty()  # a serial device that exists, with nothing behind it
    yield os.ttyname(s)
    os.close(m)
    os.close(s)


def test_offsets_agree_with_esptool_and_micropython():
    from esptool.targets import CHIP_DEFS
    assert flash.CHIPS["ESP32"][1] == 0x1000 and flash.CHIPS["ESP32-S3"][1] == 0x0
    assert flash.CHIPS["ESP32-C3"][1] == 0x0
    for name, (arg, offset, chip_id) in flash.CHIPS.items():
        d = CHIP_DEFS[arg]
        assert d.CHIP_NAME == name
        assert d.BOOTLOADER_FLASH_OFFSET == offset
        assert d.IMAGE_CHIP_ID == chip_id


def test_commands_use_esptool_v5_names(tmp_path):
    fw = image(tmp_path / "fw.bin", 0)
    erase, write = flash.flash_cmds("/dev/ttyUSB0", "ESP32", fw)
    assert erase == [sys.executable, "-m", "esptool", "--chip", "esp32", "--port",
                     "/dev/ttyUSB0", "erase-flash"]
    assert write == [sys.executable, "-m", "esptool", "--chip", "esp32", "--port",
                     "/dev/ttyUSB0", "--baud", "460800", "write-flash", "0x1000", fw]
    _, write = flash.flash_cmds("/dev/ttyACM0", "ESP32-S3", fw, connect_attempts=2)
    assert write[-5:] == ["--connect-attempts", "2", "write-flash", "0x0", fw]
    assert flash.chip_id_cmd("/dev/ttyUSB0")[-3:] == ["--port", "/dev/ttyUSB0", "chip-id"]


def test_chip_detection_output():
    assert flash.parse_chip("esptool v5.6.0\nConnected to ESP32-S3 on /dev/ttyACM0:\n"
                            "Chip type:          ESP32-S3 (QFN56) (revision v0.2)") == "ESP32-S3"
    assert flash.parse_chip("Detecting chip type... ESP32\nChip is ESP32-D0WD-V3") == "ESP32"
    assert flash.parse_chip("No serial data received.") is None


def test_flow_with_a_stand_in_for_esptool(tmp_path, port):
    """detect -> erase -> write, as run() sees it; the chip decides the offset."""
    ran = []

    def run(cmd, capture):
        ran.append(cmd[3:])
        if cmd[-1] == "chip-id":
            return 0, "Connected to ESP32-C3 on %s:\nChip type: ESP32-C3 (QFN32)\n" % port
        return 0, ""

    lines = []
    flash.flash(port, image(tmp_path / "c3.bin", 5), run=run, out=lines.append)
    assert [c[-1] if c[-1] != str(tmp_path / "c3.bin") else c[-3:-1] for c in ran] == [
        "chip-id", "erase-flash", ["write-flash", "0x0"]]
    assert "ESP32-C3" in lines[0] and "0x0" in lines[0]


def test_image_for_another_chip_is_refused_before_erasing(tmp_path, port):
    ran = []

    def run(cmd, capture):
        ran.append(cmd)
        return 0, "Connected to ESP32 on %s:" % port

    with pytest.raises(FleetError, match=r"built for ESP32-S3 \(image chip id 9\), the board is "
                       r"an ESP32 \(download the ESP32 firmware"):
        flash.flash(port, image(tmp_path / "s3.bin", 9), run=run)
    assert len(ran) == 1  # only the detection


def test_missing_or_wrong_firmware_file(tmp_path, port):
    with pytest.raises(FleetError, match=r"cannot read firmware .*nope.bin \(No such file"):
        flash.flash(port, str(tmp_path / "nope.bin"), chip="esp32", dry_run=True)
    (tmp_path / "fw.uf2").write_bytes(b"UF2\n" + bytes(100))
    with pytest.raises(FleetError, match=r"not an ESP32 firmware image .*not the .uf2"):
        flash.flash(port, str(tmp_path / "fw.uf2"), chip="esp32", dry_run=True)


def test_a_port_that_does_not_exist(tmp_path):
    with pytest.raises(FleetError) as e:
        flash.flash("/dev/ttyUSB97", image(tmp_path / "fw.bin", 0))
    msg = str(e.value)
    assert msg.startswith("no serial port /dev/ttyUSB97 (serial ports here: ")
    assert "dialout" in msg and "\n" not in msg


def test_dry_run_prints_the_commands(tmp_path):
    lines = []
    cmds = flash.flash("/dev/ttyUSB0", image(tmp_path / "fw.bin", 0), chip="esp32",
                       dry_run=True, out=lines.append)
    assert len(cmds) == 2
    assert lines[1] == "$ esptool --chip esp32 --port /dev/ttyUSB0 erase-flash"
    assert lines[2].endswith("write-flash 0x1000 %s" % (tmp_path / "fw.bin"))


def test_real_esptool_with_no_chip_on_the_port(tmp_path, port):
    """esptool v5 itself, on a serial device where no bootloader answers: one line, a hint."""
    with pytest.raises(FleetError) as e:
        flash.flash(port, image(tmp_path / "fw.bin", 0), connect_attempts=1)
    msg = str(e.value)
    assert msg.startswith("esptool on %s: Failed to connect to Espressif device" % port), msg
    assert "hold BOOT" in msg and "\n" not in msg


def test_cli_line(tmp_path):
    import subprocess
    r = subprocess.run([sys.executable, "-m", "host.cli", "flash", "--port", "/dev/ttyUSB97",
                        "--firmware", str(tmp_path / "x.bin")], capture_output=True, text=True,
                       timeout=60, cwd=os.path.dirname(os.path.dirname(__file__)))
    assert r.returncode == 1 and r.stderr.startswith("pack: flash: no serial port /dev/ttyUSB97")
