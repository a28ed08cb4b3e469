"""The observer's fixed figures made once per inputs: the same numbers as made afresh, never shared
where an input differs, and read-only where shared."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aerowrench.contact.detection import Chi2Detector
from aerowrench.observer import Observer, ObserverConfig
from aerowrench.vehicle import get_preset

SEED = get_preset("seed")


def _cov(scale: float) -> np.ndarray:
    return np.diag([0.01, 0.01, 0.02, 1e-4, 1e-4, 2e-4]) * scale


def test_detector_figures_are_those_made_afresh_and_follow_every_input():
    cfg = ObserverConfig(estimator="hybrid", min_force_weight=0.1)
    a = Observer(cfg, SEED, dt=0.01, noise_covariance=_cov(1.0))
    ref = Chi2Detector(_cov(1.0), 0.01, cfg.false_alarm_rate, a.min_force, a.min_torque)
    assert a.chi2_threshold == ref.threshold
    np.testing.assert_array_equal(a._det.chi2_info, ref.info)
    with pytest.raises(ValueError):
        a._det.chi2_info[0, 0] = 0.0  # shared with the observers made alike: read-only
    b = Observer(cfg, SEED, dt=0.01, noise_covariance=_cov(2.0))  # another covariance
    assert not np.array_equal(a._det.chi2_info, b._det.chi2_info)
    heavy = dataclasses.replace(SEED, mass=1.05 * SEED.mass)  # the floor follows the weight
    c = Observer(cfg, heavy, dt=0.01, noise_covariance=_cov(1.0))
    assert c.min_force == pytest.approx(1.05 * a.min_force, rel=1e-12)
    ref_c = Chi2Detector(_cov(1.0), 0.01, cfg.false_alarm_rate, c.min_force, c.min_torque)
    np.testing.assert_array_equal(c._det.chi2_info, ref_c.info)
    assert not np.array_equal(a._det.chi2_info, c._det.chi2_info)
    d = Observer(cfg, SEED, dt=0.02, noise_covariance=_cov(1.0))  # another period: another threshold
    assert d.chi2_threshold == Chi2Detector(_cov(1.0), 0.02, cfg.false_alarm_rate, d.min_force,
                                            d.min_torque).threshold
    assert d.chi2_threshold != a.chi2_threshold
