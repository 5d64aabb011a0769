# The paper's information limit, enforced by sense() (Sec. II.A): an agent's measurement holds
# only relative vectors, and nothing outside its sensor range reaches it.
# Runs under CPython (pytest) and MicroPython (tests/algo/run.py).

from shared_algo.params import N_AGENTS
from shared_algo.sensing import Measurement, sense

from sensing_scene import FAR, RADIUS, RANGE, clone, close, fields, look, returns, sees, state


def test_reused_measurement_forgets_old_returns():
    s = state()
    m = Measurement()
    s.discs = [(0.4 + 0.1 * k, -0.1, 0.02) for k in range(1, 4)]
    sense(s, 0, RANGE, RADIUS, m)
    assert m.n_obs == 4
    s.discs = []
    sense(s, 0, RANGE, RADIUS, m)
    assert m.n_obs == 1


def test_measurement_is_relative():
    # shifting the whole world leaves every agent's measurement as it was (no absolute position)
    s = state()
    s.discs = [(0.7, -0.1, 0.05)]
    s.polys = [[(0.6, -0.4), (0.8, -0.4), (0.7, -0.3)]]
    before = [look(s, i) for i in range(N_AGENTS)]
    dx, dy = 1.25, -0.75
    for k in range(N_AGENTS):
        s.ax[k] += dx
        s.ay[k] += dy
    for j in range(3):
        s.nx[j] += dx
        s.ny[j] += dy
    s.goal_x += dx
    s.goal_y += dy
    s.discs = [(0.7 + dx, -0.1 + dy, 0.05)]
    s.polys = [[(p[0] + dx, p[1] + dy) for p in s.polys[0]]]
    for i in range(N_AGENTS):
        a, b = fields(before[i]), fields(look(s, i))
        for u, v in zip(a[:10], b[:10]):
            assert close(u, v, 1e-9), (i, a, b)
        assert returns(before[i]) == returns(look(s, i))


def test_information_limit_agents_out_of_range_change_nothing():
    # THE information limit: with the nodes held still, moving (or turning) an agent that agent
    # i cannot see, its node partner included, leaves i's measurement unchanged field by field.
    spots = ((FAR, 3.0), (-7.0, -7.0), (0.4, 20.0), (-FAR, FAR))
    for partner_far in (False, True):
        base = state()
        base.discs = [(0.7, -0.1, 0.05)]
        if partner_far:
            base.ax[1], base.ay[1] = -FAR, -FAR
        for i in range(N_AGENTS):
            ref = fields(look(base, i))
            for k in range(N_AGENTS):
                if k == i or sees(base, i, k):
                    continue
                for x, y in spots:
                    s = clone(base)
                    s.ax[k], s.ay[k] = x, y
                    s.heading[k] = x - y
                    assert not sees(s, i, k)
                    got = fields(look(s, i))
                    assert got == ref, (partner_far, i, k, got, ref)


def test_an_agent_in_range_changes_only_the_returns():
    base = state()
    ref = fields(look(base))
    s = clone(base)
    s.ay[1] += 0.05
    got = fields(look(s))
    assert got[:9] == ref[:9] and got[9] == ref[9] == 1 and got[11] != ref[11]


def test_copy_from_copies_every_field():
    s = state()
    s.discs = [(0.7, -0.1, 0.05)]
    m = look(s)
    c = Measurement()
    c.copy_from(m)
    assert fields(c) == fields(m)
