"""What a run's preparation shares between vehicles: the same numbers as each vehicle's own."""

from __future__ import annotations

import dataclasses

import numpy as np

from aerowrench.control.trajectories import Hover
from aerowrench.sim.harness import SimConfig, sample_run
from aerowrench.vehicle import get_preset

SEED = get_preset("seed")


def test_vehicles_of_one_layout_share_its_inverses_exactly():
    cfg = SimConfig(duration=0.1)
    first = dataclasses.replace(SEED, mass=0.9 * SEED.mass)
    second = dataclasses.replace(SEED, mass=1.1 * SEED.mass)
    sample_run(first, Hover(), (), cfg)
    r = sample_run(second, Hover(), (), cfg)
    for name, source in (("allocation_pinv", "allocation_matrix"), ("J_inv", "J")):
        got = getattr(second, name)
        want = np.linalg.pinv(second.allocation_matrix) if source == "allocation_matrix" else \
            np.linalg.inv(second.J)
        np.testing.assert_array_equal(got, want)
        assert not got.flags.writeable
    # the hover state is the vehicle's own: its thrust is its weight
    thrust = second.allocation_matrix[0] @ r.om0**2
    assert abs(thrust - second.mass * second.g) < 1e-12 * second.mass * second.g
