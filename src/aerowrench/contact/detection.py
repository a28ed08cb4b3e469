"""Contact detectors (SPEC §6, seed eq. 23-26).

Both detectors look at the estimated external wrench against what a model
expects (zero, or an aerodynamic prediction once one is given). Without an
aerodynamic model any external wrench -- wind included -- is flagged, which
is what the seed paper did.

- :class:`SeedDetector`: the seed's fallback residual ``‖m_B - m̂_ext‖ > 0.2``
  (``m_B`` the commanded body torque).
- :class:`Chi2Detector`: the normalised residual ``e = (f̂ - f_model, m̂ - m_model)``,
  statistic ``d² = eᵀ Σ⁻¹ e``. ``Σ`` is the covariance of the estimate under
  sensor noise alone at hover, measured by :func:`calibrate_noise` (a
  Monte-Carlo of the estimator itself on simulated measurements, with the
  sensor biases drawn per run so that they are in ``Σ``). If ``e`` were white,
  ``d²`` would be chi-square with 6 degrees of freedom; the threshold is
  ``chi2.ppf(1 - λ·dt, 6)`` for a stated false-alarm rate ``λ`` (per second).
  The estimate is low-pass filtered, so successive samples are correlated and
  the realised false-alarm rate is below ``λ`` (a conservative threshold);
  the test suite measures it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from ..errors import ParameterError
from ..estimation.wrench import EstimatorGains, estimator_update, initial_state
from ..rotations import quat_exp, quat_mul
from ..sensors import Measurement, SensorParams
from ..vehicle import VehicleParams

__all__ = ["SeedDetector", "Chi2Detector", "calibrate_noise", "DETECTORS"]

DETECTORS = ("seed", "chi2")


@dataclass
class SeedDetector:
    """The seed paper's torque-residual test, ``‖m_B - m̂_ext‖ > threshold`` (N·m)."""

    threshold: float = 0.2
    name: str = "seed"

    def __post_init__(self):
        if not (math.isfinite(self.threshold) and self.threshold > 0):
            raise ParameterError("SeedDetector.threshold", f"must be > 0, got {self.threshold!r}")

    def reset(self):
        pass

    def update(self, f_hat_W, m_hat_B, m_B_cmd, model=None):
        """Returns ``(statistic N·m, threshold, flag)``."""
        stat = float(np.linalg.norm(np.asarray(m_B_cmd) - np.asarray(m_hat_B)))
        return stat, self.threshold, stat > self.threshold


def calibrate_noise(
    kind: str,
    vehicle: VehicleParams,
    sensors: SensorParams,
    gains: EstimatorGains,
    dt: float,
    n_runs: int = 256,
    seed: int = 12345,
) -> np.ndarray:
    """Covariance (6, 6) of an estimator's output at hover under sensor noise alone.

    ``n_runs`` independent hovering vehicles (biases drawn per run) are fed to
    the estimator as one batch for ``6/min(K)`` seconds; the covariance is
    taken over the batch and the last second of samples. Units N², N·m².

    A small floor (1e-4 of the largest variance, and 1e-12) keeps Σ invertible
    with perfect sensors.
    """
    rng = np.random.default_rng(seed)
    s = sensors.sample_std(dt)
    n = vehicle.n_rotors
    # bounded whatever the gains: below 0.2 1/s the estimator is not settled in 30 s, and its noise
    # there is smaller still, so the covariance stays an upper bound
    T_settle = min(6.0 / min(min(gains.k_f), min(gains.k_m)), 30.0)
    # (a tolerance: a log's median step is 0.01 s only to rounding, and must give the same count)
    steps = int(math.ceil((T_settle + 1.0) / dt - 1e-6))
    keep = int(math.ceil(1.0 / dt - 1e-6))
    B = (n_runs,)
    om_h = np.full(B + (n,), vehicle.hover_omega)
    acc_b = rng.normal(0, sensors.accel_bias, B + (3,))
    gyr_b = rng.normal(0, sensors.gyro_bias, B + (3,))
    q0 = np.zeros(B + (4,))
    q0[..., 0] = 1.0
    st = initial_state(B)
    samples = []
    g = np.array([0.0, 0.0, -vehicle.g])
    for k in range(steps):
        meas = Measurement(
            k * dt,
            g + acc_b + s["acc"] * rng.standard_normal(B + (3,)),
            gyr_b + s["gyro"] * rng.standard_normal(B + (3,)),
            om_h + s["omega"] * rng.standard_normal(B + (n,)),
            s["pos"] * rng.standard_normal(B + (3,)),
            s["vel"] * rng.standard_normal(B + (3,)),
            quat_mul(q0, quat_exp(s["att"] * rng.standard_normal(B + (3,)))),
        )
        st = estimator_update(kind, st, meas, dt, vehicle, gains)
        if k >= steps - keep:
            samples.append(np.concatenate([st.f_W, st.m_B], axis=-1))
    X = np.concatenate(samples, axis=0)
    X = X - X.mean(axis=0)  # the estimator's own mean offset (discretisation) is not noise
    cov = X.T @ X / (X.shape[0] - 1)
    floor = max(1e-12, 1e-4 * float(np.max(np.diag(cov))))
    return cov + floor * np.eye(6)


class Chi2Detector:
    """Chi-square test on the normalised wrench residual with a stated false-alarm rate.

    Parameters
    ----------
    covariance : (6, 6) array
        Residual covariance under noise alone (N², N·m²), e.g. from
        :func:`calibrate_noise`.
    dt : float
        Sample period (s).
    false_alarm_rate : float
        Allowed false alarms per second for white residuals (default 1 per hour).
    min_force, min_torque : float
        Floors on the detectable force (N) and torque (N·m): the residual
        covariance is inflated so that an estimate below these never alarms
        alone, which absorbs model mismatch that sensor noise does not
        explain (e.g. a mass error).
    """

    name = "chi2"

    def __init__(self, covariance, dt: float, false_alarm_rate: float = 1.0 / 3600.0,
                 min_force: float = 0.0, min_torque: float = 0.0):
        cov = np.asarray(covariance, dtype=float)
        if cov.shape != (6, 6) or not np.all(np.isfinite(cov)):
            raise ParameterError("Chi2Detector.covariance", "must be a finite 6x6 matrix")
        if not (0 < false_alarm_rate * dt < 0.5):
            raise ParameterError(
                "Chi2Detector.false_alarm_rate",
                f"rate·dt must be in (0, 0.5), got {false_alarm_rate}·{dt}",
            )
        self.false_alarm_rate = float(false_alarm_rate)
        self.threshold = float(stats.chi2.isf(false_alarm_rate * dt, 6))
        # a floor of x on an axis: x alone gives d² = threshold
        infl = np.array([min_force] * 3 + [min_torque] * 3) ** 2 / self.threshold
        cov = cov + np.diag(infl)
        if np.linalg.eigvalsh(cov)[0] <= 0:
            raise ParameterError("Chi2Detector.covariance", "must be positive definite")
        self.covariance = cov
        self.info = np.linalg.inv(cov)
        #: per-axis variances (N², N·m²): the diagonal form used with a model's own error in wind
        self.variances = np.diag(cov).copy()

    def reset(self):
        pass

    def update(self, f_hat_W, m_hat_B, m_B_cmd=None, model=None):
        """Returns ``(d², threshold, flag)``; ``model`` is an expected ``(f_W, m_B)`` or None."""
        e = np.concatenate([np.asarray(f_hat_W), np.asarray(m_hat_B)])
        if model is not None:
            e = e - np.concatenate(model)
        d2 = float(e @ self.info @ e)
        return d2, self.threshold, d2 > self.threshold
