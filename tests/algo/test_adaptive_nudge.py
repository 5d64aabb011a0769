# trim's nudge (shared_algo/adaptive.py): an agent whose node has just come level at the goal,
# after an error over 3 z_tol, moves towards the load centre at trim_speed for trim_nudge
# seconds, then stands still; a small error never arms it, and trim_nudge = 0 turns it off.
# Runs under CPython (pytest) and MicroPython (tests/algo/run.py).

from shared_algo.adaptive import TrimController  # first: compiling it wants the heap's room
from shared_algo import params

from controller_scene import A0, C, close, meas, unit

DT = 0.02
TO_C = unit(C[0] - 0.3, C[1] - 0.0)  # own node (0.3, 0) -> load centre: -x


def trim(**over):
    p = params.controller_params("paper-sim")
    p.update(over)
    return TrimController(0, p)


def run(k, errors, t0=0.0):
    """Step k through node height errors (below the desired height by e) at 50 Hz; -> commands."""
    z_d = params.controller_params("paper-sim")["node_z"]
    out = []
    for i, e in enumerate(errors):
        m = meas(A0, z_d - e)
        m.t = t0 + i * DT
        out.append(k.step(m))
    return out


def test_level_after_a_large_error_moves_towards_the_centre_then_stops():
    k = trim()
    z_tol = params.controller_params("paper-sim")["z_tol"]
    v_max = params.controller_params("paper-sim")["v_max"]
    # far below (armed), then level for half a second
    v = run(k, [5.0 * z_tol] * 3 + [0.0] * 25)
    level = v[3:]
    speed = min(k.trim_speed, v_max)
    nudging = [c for c in level if c != (0.0, 0.0)]
    assert len(nudging) == round(k.trim_nudge / DT), level  # trim_nudge seconds of it
    for c in nudging:  # straight towards the load centre, at trim_speed
        assert close(c[0], speed * TO_C[0], 1e-9) and close(c[1], speed * TO_C[1], 1e-9), c
    assert level[-1] == (0.0, 0.0)


def test_a_small_error_never_nudges():
    k = trim()
    z_tol = params.controller_params("paper-sim")["z_tol"]
    v = run(k, [2.0 * z_tol] * 3 + [0.0] * 20)  # under 3 z_tol: not armed
    assert v[3:] == [(0.0, 0.0)] * 20


def test_once_per_large_error():
    k = trim()
    z_tol = params.controller_params("paper-sim")["z_tol"]
    v = run(k, [5.0 * z_tol] * 2 + [0.0] * 15 + [1.5 * z_tol] * 2 + [0.0] * 15)
    # level after the large error: the nudge; after the small one (1.5 z_tol wakes the agent,
    # which balances) it comes level again with no nudge
    assert v[2] != (0.0, 0.0) and v[16] == (0.0, 0.0)
    assert v[17] != (0.0, 0.0) and v[19:] == [(0.0, 0.0)] * 15, v[17:]


def test_off_and_capped_at_v_max():
    k = trim(trim_nudge=0.0)
    z_tol = params.controller_params("paper-sim")["z_tol"]
    assert run(k, [5.0 * z_tol] * 3 + [0.0] * 10)[3:] == [(0.0, 0.0)] * 10
    k = trim(v_max=0.03)
    v = run(k, [5.0 * z_tol] * 3 + [0.0] * 5)[3:]
    assert close((v[0][0] ** 2 + v[0][1] ** 2) ** 0.5, 0.03, 1e-9), v
