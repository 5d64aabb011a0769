"""Shared by the kinematics tests: random valid starts and a Pack's coordinates as arrays."""
import random

import numpy as np

from sim_harness import placement, scenario


def random_start(preset, seed):
    """A valid random start (10-degree tilt, random tilt direction, yaw and spreads) of `preset`,
    drawn by the placement module from random.Random(seed)."""
    sc = scenario.load("balance")
    sc.preset = preset
    sc.random_start = True
    return placement.start_configuration(sc, random.Random(seed))


def nodes_of(pack):
    return np.array([[pack.nx[j], pack.ny[j], pack.nz[j]] for j in range(3)])


def agents_of(pack):
    return np.column_stack([pack.ax, pack.ay])
