"""`pack plot session.mcap`: one PNG and one CSV from a recording alone, here one a real
`pack relay --record` made on loopback (tests/relay_rig.py): the still balance start, an
operator's `pack arm` (in the operator's log the relay reads), one robot losing tracking, then the
relay ended as by Ctrl-C."""
import csv
import os
import subprocess
import sys

from relay_rig import RelayRig
from sim_harness.placement import start_configuration
from sim_harness.scenario import load

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def pack(*args):
    return subprocess.run([sys.executable, "-m", "host.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)


def test_pack_plot_draws_a_relay_recording_with_its_commands_and_warnings(tmp_path, monkeypatch):
    from host.fleet import oplog
    rec = tmp_path / "session.mcap"
    monkeypatch.setenv("PACK_HOME", str(tmp_path / "home"))
    with RelayRig(tmp_path, record=rec) as rig:
        assert oplog.append(oplog.entry("arm", {}, range(6), True, "pack arm", True))  # as `pack arm` logs it
        assert rig.wait(lambda: any("operator: arm" in x for _t, x in rig.lines), 20), rig.lines
        assert rig.wait(lambda: any("no telemetry" in x for _t, x in rig.lines), 20), rig.lines
        rig.glitch(lambda bodies: [b for b in bodies if b[1] != "robot2"], frames=5)  # robot 2 vanishes
        assert rig.wait(lambda: any("robot 2 stopped" in x for _t, x in rig.lines), 20), rig.lines
        assert rig.end() == 130
    out = tmp_path / "figs"
    r = pack("plot", str(rec), "--out", str(out))
    assert r.returncode == 0, r.stderr
    png, table = out / "session.png", out / "session.csv"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20000
    rows = list(csv.reader(table.open()))
    blank = rows.index([])
    head, frames, events = rows[0], rows[1:blank], rows[blank + 2:]
    assert head[:4] == ["t_s", "tilt_deg", "centre_x", "centre_y"] and "r5_state" in head
    assert len(frames) >= 100  # 120 Hz for a second or more
    st = start_configuration(load("balance"))
    want = st.pack.tilt_deg()
    assert all(abs(float(f[1]) - want) < 1e-3 for f in frames), (frames[0][1], want)
    r2 = head.index("r2_x")
    assert frames[0][r2] != "" and any(f[r2] == "" for f in frames)  # tracked, then lost
    assert all(f[head.index("r0_state")] == "unknown" for f in frames)  # the stand-ins never answer
    times = [float(f[0]) for f in frames]
    assert times == sorted(times)
    kinds = {(e[1], e[2].split(":")[0]) for e in events}
    assert ("warning", "robot 2 stopped") in kinds, events
    assert any(e[1] == "warning" and "no telemetry" in e[2] for e in events)
    assert any(e[1] == "operator" and e[2].startswith("operator: arm from pack arm to robots 0 1 2 3 4 5") for e in events)
    assert any(e[1] == "command" and e[2].startswith("relay sent stop") for e in events)
    assert all(0 <= float(e[0]) <= times[-1] + 1.0 for e in events)
    assert "1 operator's commands" in r.stdout and "wrote" in r.stdout
    # next to the recording by default; a missing file is one line
    assert pack("plot", str(rec)).returncode == 0 and (tmp_path / "session.png").exists()
    bad = pack("plot", str(tmp_path / "nothing.mcap"))
    assert bad.returncode == 1 and bad.stderr.strip().startswith("pack: plot: no recording at")
