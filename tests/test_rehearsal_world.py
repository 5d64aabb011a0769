"""The rehearsal's room (host/standin/rehearsal.py World, Console): each agent moves at the
velocity its board's virtual motors were set to, from the moment they were set, read from the
board's console (hal_unix's PACK_DEBUG lines) rather than from its 10 Hz telemetry. With the
telemetry's wheels the room followed a command up to 100 ms late: a drive lag the toggle rule
does not survive (docs/PHYSICS.md), and 1 rehearsal in 8 ran away to a blocked 20-deg tilt.
No boards here: the console bytes are what a board prints."""

from host.relay import packconfig
from host.standin.hil import wheel_velocity
from host.standin.rehearsal import Console, World
from sim_harness.scenario import load


def world(tmp_path):
    path = tmp_path / "pack.toml"
    path.write_text('[pack]\nwifi_ssid = "lab"\nmode = "onboard"\ncontroller = "toggle"\npreset = "paper-sim"\n'
                    'motor_pins = [[25, 26], [27, 14], [32, 33]]\n' + "".join(
                        '[[robot]]\nid = %d\naddress = "127.0.0.1"\nport = %d\n' % (i, 5810 + i) for i in range(6)))
    return World(load("balance"), packconfig.load(path))


def test_an_agent_moves_piecewise_at_each_velocity_from_the_moment_it_was_set(tmp_path):
    w = world(tmp_path)
    t0 = w.t0
    x0, y0 = w.pack.ax[2], w.pack.ay[2]
    others = [(w.pack.ax[i], w.pack.ay[i]) for i in (0, 1, 3, 4, 5)]
    v1, v2 = [0.5, -0.2, 0.1], [-0.3, 0.4, 0.0]
    w.set_wheels(2, v1, now=t0 + 0.01)
    w.set_wheels(2, v2, now=t0 + 0.05)  # changed between two frames: both count, each for its time
    w.advance(now=t0 + 0.08)
    (a, b), (c, d) = (wheel_velocity(w.omni, v, w.headings[2]) for v in (v1, v2))
    assert abs(w.pack.ax[2] - (x0 + a * 0.04 + c * 0.03)) < 1e-12
    assert abs(w.pack.ay[2] - (y0 + b * 0.04 + d * 0.03)) < 1e-12
    assert [(w.pack.ax[i], w.pack.ay[i]) for i in (0, 1, 3, 4, 5)] == others  # their motors are off
    w.set_wheels(2, [0.0, 0.0, 0.0], now=t0 + 0.1)
    w.advance(now=t0 + 0.5)
    assert abs(w.pack.ax[2] - (x0 + a * 0.04 + c * 0.05)) < 1e-12  # stopped at 0.1 s, not at 0.5
    assert w.fastest() == 0.0


def test_the_console_sets_the_motors_and_says_the_apps_lines(tmp_path):
    w = world(tmp_path)
    said = []
    con = Console(4, w, out=said.append)
    for chunk in (b"whe", b"els 0.500 -0.200 0.100\r\npack-4: estop (lat", b"ched until clear_estop)\n", b"wheels 1"):
        con(chunk)  # a pty hands over bytes as they come, not lines
    assert w.vel[4] == wheel_velocity(w.omni, [0.5, -0.2, 0.1], w.headings[4]) and w.fastest() > 0
    assert said == ["robot 4 console: pack-4: estop (latched until clear_estop)"]
    con(b" 2\n")  # "wheels 1 2": not three speeds, said as it is
    assert said[-1] == "robot 4 console: wheels 1 2"
    assert w.vel[4] == wheel_velocity(w.omni, [0.5, -0.2, 0.1], w.headings[4])
