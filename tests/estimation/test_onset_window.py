"""The windowed onset test (``onset_window``): the in-plane force innovations of the last samples
summed against their summed covariance."""

import math

import numpy as np
import pytest
from scipy import stats
from wind_runs import run_with_wind

from aerowrench.errors import ParameterError
from aerowrench.estimation.wind import WindEstimatorParams
from aerowrench.kernels import ONSET_WINDOW_MAX, window_nis


def _row(y, S):
    return np.array([*y, S[0, 0], S[0, 1], S[0, 2], S[1, 1], S[1, 2], S[2, 2]])


def _spd(rng):
    A = rng.normal(size=(3, 3))
    return A @ A.T + 0.5 * np.eye(3)


def _plane(y, S):
    """The in-plane (body x, y) NIS of ``y`` against ``S``."""
    return float(y[:2] @ np.linalg.solve(S[:2, :2], y[:2]))


def test_against_the_closed_form():
    """``(Σ y)ᵀ (Σ S)⁻¹ (Σ y)`` in the rotor plane to 1e-12 for random covariances, whatever row the
    window starts on; a step that persists over n samples with one covariance gives n times one
    sample's in-plane NIS; the axial component does not enter."""
    rng = np.random.default_rng(0)
    ys, Ss = rng.normal(size=(5, 3)), [_spd(rng) for _ in range(5)]
    ring = np.array([_row(y, S) for y, S in zip(ys, Ss, strict=True)])
    Y, S = ys.sum(axis=0), sum(Ss)
    want = _plane(Y, S)
    assert window_nis(ring, 5, 0) == pytest.approx(want, rel=1e-12)
    assert window_nis(np.roll(ring, 2, axis=0), 5, 2) == pytest.approx(want, rel=1e-12)
    # three of five rows, from row 3 on cyclically: rows 3, 4, 0
    Y3, S3 = ys[[3, 4, 0]].sum(axis=0), Ss[3] + Ss[4] + Ss[0]
    assert window_nis(ring, 3, 3) == pytest.approx(_plane(Y3, S3), rel=1e-12)
    y, S0 = np.array([0.3, -0.2, 0.5]), _spd(rng)
    step = np.array([_row(y, S0)] * 4)
    assert window_nis(step, 4, 0) == pytest.approx(4 * _plane(y, S0), rel=1e-12)
    axial = np.array([_row([0.3, -0.2, 9.0], S0)] * 4)
    assert window_nis(axial, 4, 0) == pytest.approx(window_nis(step, 4, 0), rel=1e-12)


def test_a_covariance_that_is_not_positive_definite_gives_zero():
    bad = np.diag([1.0, -1.0, 1.0])
    assert window_nis(np.array([_row([1.0, 0.0, 0.0], bad)]), 1, 0) == 0.0


def test_white_innovations_give_chi_square_with_two_dof():
    """Without a contact (a consistent filter's innovations: independent, zero mean, each with its
    own covariance) the statistic over a window of 5 is chi-squared with 2 dof: mean 2 and the
    1 % tail at 9.21, within the sampling error of 20 000 windows."""
    rng = np.random.default_rng(1)
    T = np.empty(20_000)
    for k in range(T.size):
        Ss = [_spd(rng) for _ in range(5)]
        ring = np.array([_row(rng.multivariate_normal(np.zeros(3), S), S) for S in Ss])
        T[k] = window_nis(ring, 5, 0)
    assert T.mean() == pytest.approx(2.0, abs=0.06)  # sd of the mean: sqrt(4 / 20000) = 0.014
    tail = (T > stats.chi2.isf(0.01, 2)).mean()
    assert tail == pytest.approx(0.01, abs=0.003)  # binomial sd 0.0007


@pytest.mark.parametrize("bad", [-1, ONSET_WINDOW_MAX + 1, 2.5, True])
def test_window_out_of_range_is_refused(bad):
    with pytest.raises(ParameterError, match="wind.onset_window"):
        WindEstimatorParams(onset_window=bad)


def _first_flag(log, t_on: float) -> float:
    t = log.t.to_numpy()
    k = np.flatnonzero((t >= t_on - 1e-9) & log["det_contact_flag"].to_numpy(bool))
    return float(t[k[0]] - t_on) if len(k) else math.inf


def test_a_contact_the_wind_takes_up_slowly_is_seen_within_a_tenth_of_a_second():
    """``mismatch_contact_1n`` run 1024 on a plant whose inflow is 0.7 of the model's (adapting,
    about 10 m/s), third contact (1 N at 22 s): its force NIS is 11.4, 10.9, 6.6, 4.4, 4.3, below the
    gate (28.6) and, but for the first, below the onset confirmation's level (11.3), as the wind
    takes it up; only the remainder test flags it, 0.20 s in. Its in-plane innovations add up: the
    windowed test (the default's 5 samples) flags it at 0.03 s, and the flag then stays up (one
    stretch over the contact) and drops within 0.1 s of its end (measured)."""
    kw = dict(mismatch={"inflow_scale": 0.7}, adapt=True)
    off = run_with_wind("mismatch_contact_1n", 1024, onset_window=0, **kw).log
    assert _first_flag(off, 22.0) == pytest.approx(0.20, abs=1e-6)
    on = run_with_wind("mismatch_contact_1n", 1024, **kw).log
    assert _first_flag(on, 22.0) == pytest.approx(0.03, abs=1e-6)
    t, flag = on.t.to_numpy(), on["det_contact_flag"].to_numpy(bool)
    during = flag[(t >= 22.03 - 1e-9) & (t < 24.0 - 1e-9)]
    assert during.all()
    assert not flag[(t >= 24.1) & (t < 26.0)].any()
    # the windowed test is logged as the `window` detector: it is what raised the flag, its statistic
    # above its gate while the force NIS is under the force gate; the test is off with the window off
    k = int(np.flatnonzero((t >= 22.0 - 1e-9) & flag)[0])
    gate = float(on["det_window_threshold"].iloc[k])
    assert gate == pytest.approx(stats.chi2.isf(0.01 / 3600.0, 2), rel=1e-9)  # 1 false alarm an hour
    assert on["det_window_flag"].iloc[k] and on["det_window_stat"].iloc[k] > gate
    assert on["det_nis_stat"].iloc[k] < on["det_nis_threshold"].iloc[k]
    assert not off["det_window_flag"].any() and (off["det_window_stat"] == 0.0).all()
