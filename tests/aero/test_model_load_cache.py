"""EstimatorAeroModel.load reads a file once: later loads of the same bytes are independent copies."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np

from aerowrench.aero.model import EstimatorAeroModel
from aerowrench.experiments.scenarios import models_dir


def test_loads_of_one_file_are_equal_and_independent(tmp_path):
    p = tmp_path / "seed.aero.npz"
    shutil.copy(models_dir() / "seed.aero.npz", p)
    a, b = EstimatorAeroModel.load(p), EstimatorAeroModel.load(p)
    assert a is not b
    np.testing.assert_array_equal(a.rotor_positions, b.rotor_positions)
    assert (a.d_xy, a.cd_area, a.report) == (b.d_xy, b.cd_area, b.report)
    a.rotor_positions[0, 0] += 1.0  # a caller changing its model changes no other load
    a.report["residual_force_N"] = -1.0
    c = EstimatorAeroModel.load(p)
    np.testing.assert_array_equal(c.rotor_positions, b.rotor_positions)
    assert c.report == b.report


def test_a_rewritten_file_is_read_again(tmp_path):
    p = tmp_path / "seed.aero.npz"
    shutil.copy(models_dir() / "seed.aero.npz", p)
    first = EstimatorAeroModel.load(p)
    dataclasses.replace(first, d_xy=2.0 * first.d_xy + 1e-6).save(p)
    again = EstimatorAeroModel.load(p)
    assert again.d_xy == 2.0 * first.d_xy + 1e-6
