"""Contact detectors (SPEC §6): noise calibration against closed forms, false alarms, latency."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import stats

from aerowrench.contact.detection import Chi2Detector, SeedDetector, calibrate_noise
from aerowrench.control.trajectories import Hover
from aerowrench.errors import ParameterError
from aerowrench.estimation.wrench import EstimatorGains
from aerowrench.observer import ObserverConfig
from aerowrench.plant.disturbances import Box, PointForce
from aerowrench.sensors import REALISTIC
from aerowrench.sim.harness import SimConfig, simulate
from aerowrench.sim.metrics import edges
from aerowrench.vehicle import SEED

DT = 0.01
GAINS = EstimatorGains()  # K_f = 2, K_m = 6 (seed)
A_F = 1 - math.exp(-2.0 * DT)
A_M = 1 - math.exp(-6.0 * DT)
STD = REALISTIC.sample_std(DT)
NO_BIAS = dataclasses.replace(REALISTIC, accel_bias=0.0, gyro_bias=0.0, name="nobias")


def white_var(alpha, sigma_u):
    """y_k = (1-α) y_{k-1} + α u_k driven by white u: var y = α/(2-α) σ_u²."""
    return alpha / (2 - alpha) * sigma_u**2


def diff_var(alpha, a):
    """Input u_k = a (n_k - n_{k-1}) (a differentiated white sequence): var = 2α²a²/(2-α)."""
    return 2 * alpha**2 * a**2 / (2 - alpha)


def trap_var(alpha, a):
    """Input u_k = a (n_k + n_{k-1}) (the trapezoid of a white sequence): var = 2α a²."""
    return 2 * alpha * a**2


m, kf, wh, n = SEED.mass, SEED.k_f, SEED.hover_omega, SEED.n_rotors
# hybrid force: u = R(m a_B - f_B); at hover m a_B - f_B ≈ 0, so attitude noise drops out at
# first order, the accelerometer gives m σ_acc on every axis and the rotor speeds
# 2 k_f ω_h σ_ω √n on z (thrust noise)
VAR_HYB_FX = white_var(A_F, m * STD["acc"])
VAR_HYB_FZ = white_var(A_F, math.hypot(m * STD["acc"], 2 * kf * wh * STD["omega"] * math.sqrt(n)))
# hybrid torque (momentum form): J(w_k - w_{k-1})/dt of gyro noise, and the trapezoid of the
# roll torque noise of the '+' layout: 0.25 m · 2 k_f ω_h σ_ω · √2 (rotors 1 and 3)
VAR_HYB_MX = (diff_var(A_M, SEED.J[0, 0] * STD["gyro"] / DT)
              + trap_var(A_M, 0.5 * 0.25 * 2 * kf * wh * STD["omega"] * math.sqrt(2)))
# momentum force: m(v_k - v_{k-1})/dt of velocity noise, and the trapezoid of R f_B, whose
# x part is -m g θ_y under attitude noise θ
VAR_MOM_FX = diff_var(A_F, m * STD["vel"] / DT) + trap_var(A_F, 0.5 * m * SEED.g * STD["att"])


def test_calibrate_noise_hybrid_matches_first_order_filter_closed_form():
    """White noise only (biases 0), 1024 runs: variances within 15 % of the closed forms."""
    C = calibrate_noise("hybrid", SEED, NO_BIAS, GAINS, DT, n_runs=1024)
    for i, (got, want, what) in enumerate([
        (C[0, 0], VAR_HYB_FX, "f_x: accelerometer"),
        (C[1, 1], VAR_HYB_FX, "f_y: accelerometer"),
        (C[2, 2], VAR_HYB_FZ, "f_z: accelerometer + rotor speeds"),
        (C[3, 3], VAR_HYB_MX, "m_x: gyro + rotor speeds"),
        (C[4, 4], VAR_HYB_MX, "m_y: gyro + rotor speeds"),
    ]):
        assert got == pytest.approx(want, rel=0.15), f"[{i}] {what}: {got:.3e} vs {want:.3e}"


def test_calibrate_noise_hybrid_with_bias():
    """REALISTIC (per-run accelerometer bias σ_b = 0.02 m/s²), the default 256 runs: per axis
    var = α/(2-α)·σ_u² + (m σ_b)², x within 15 % (the bias term, 99 % of it, is sampled
    from 256 draws: ~9 % standard error)."""
    C = calibrate_noise("hybrid", SEED, REALISTIC, GAINS, DT)
    want = VAR_HYB_FX + (m * REALISTIC.accel_bias) ** 2
    assert C[0, 0] == pytest.approx(want, rel=0.15)
    assert C.shape == (6, 6) and np.allclose(C, C.T)
    assert np.linalg.eigvalsh(C)[0] > 0


def test_calibrate_noise_momentum_matches_closed_form():
    """Momentum force x: differentiated velocity noise plus attitude noise through R f_B (15 %)."""
    C = calibrate_noise("momentum", SEED, NO_BIAS, GAINS, DT, n_runs=512)
    assert C[0, 0] == pytest.approx(VAR_MOM_FX, rel=0.15)
    assert C[1, 1] == pytest.approx(VAR_MOM_FX, rel=0.15)


@pytest.fixture(scope="module")
def quiet_hover():
    """120 s contact-free hover, realistic noise, pure chi-square (no detection floors)."""
    cfg = SimConfig(duration=120.0, observer=ObserverConfig(min_force=0.0, min_torque=0.0), seed=7)
    return simulate(SEED, Hover(), [], cfg)


@pytest.mark.parametrize("rate", [1 / 3600, 1 / 60, 1 / 10])
def test_chi2_false_alarm_rate_below_design(quiet_hover, rate):
    """Realised false-alarm events in 120 s stay at or below the design count λ·120 s.

    The estimate is low-pass filtered (correlated samples), so the white-residual
    threshold is conservative: realised 0 events at λ = 1/h, 1/min and 1/(10 s)
    (design 0.03, 2 and 12).
    """
    log = quiet_hover.log
    assert not log["true_disturbed"].any()
    stat = log["det_chi2_stat"].to_numpy()
    thr = stats.chi2.isf(rate * DT, 6)
    events = edges(stat > thr)[0].size
    design = rate * 120.0
    assert events <= design, f"λ = {rate:.4g}/s: {events} false alarms vs design {design:.3g}"
    if rate == 1 / 3600:  # the run's own detector used exactly this threshold
        assert log["det_chi2_threshold"].iloc[0] == pytest.approx(thr, rel=1e-12)
        assert quiet_hover.metrics["chi2_false_alarm_events"] == events == 0
        assert quiet_hover.metrics["seed_false_alarm_events"] == 0


@pytest.mark.parametrize("vector", [(1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, 1.0)])
def test_chi2_detects_1N_step_within_100ms(vector):
    """1 N contact step at the CoM at t = 2 s, realistic noise, default detector settings."""
    push = [PointForce(vector, profile=Box(2.0), kind="contact")]
    r = simulate(SEED, Hover(), push, SimConfig(duration=2.6, seed=1))
    lat = r.metrics["chi2_detection_latency_s"]
    assert lat <= 0.1, f"chi2 latency {lat} s (limit 0.1 s)"
    assert not r.metrics["chi2_detected_before_onset"]
    t = r.log["t"].to_numpy()
    assert not r.log["det_chi2_flag"].to_numpy()[t < 2.0].any()


def test_seed_detector_threshold():
    """Fires iff ‖m_B - m̂_ext‖ > 0.2 N·m (seed), statistic exact."""
    d = SeedDetector()
    assert d.threshold == 0.2
    m_cmd = np.array([0.05, -0.02, 0.0])
    for mag, fires in ((0.199, False), (0.2, False), (0.201, True), (1.0, True)):
        u = np.array([0.6, 0.0, 0.8])
        stat, thr, flag = d.update(np.zeros(3), m_cmd - mag * u, m_cmd)
        assert stat == pytest.approx(mag, rel=1e-12)
        assert thr == 0.2 and flag is fires
    with pytest.raises(ParameterError):
        SeedDetector(threshold=0.0)


def test_chi2_detector_threshold_and_statistic():
    cov = np.diag([1e-4, 2e-4, 3e-4, 1e-6, 2e-6, 3e-6])
    d = Chi2Detector(cov, DT, false_alarm_rate=1 / 60)
    assert d.threshold == pytest.approx(stats.chi2.isf(DT / 60, 6), rel=1e-12)
    e = np.array([0.01, -0.02, 0.03, 1e-3, 0.0, -2e-3])
    stat, thr, flag = d.update(e[:3], e[3:])
    assert stat == pytest.approx(float(e @ np.linalg.inv(cov) @ e), rel=1e-12)
    # with a model prediction the residual is what the model does not explain
    stat0, _, flag0 = d.update(e[:3], e[3:], model=(e[:3], e[3:]))
    assert stat0 == pytest.approx(0.0, abs=1e-20) and not flag0
    # floors: a force of exactly min_force on one axis with negligible noise sits at threshold
    d = Chi2Detector(np.eye(6) * 1e-14, DT, min_force=0.05, min_torque=0.005)
    s, thr, _ = d.update(np.array([0.05, 0, 0]), np.zeros(3))
    assert s == pytest.approx(thr, rel=1e-6)
    s, thr, _ = d.update(np.zeros(3), np.array([0, 0, 0.005]))
    assert s == pytest.approx(thr, rel=1e-6)


@pytest.mark.parametrize(
    "kw",
    [dict(covariance=np.eye(5)), dict(covariance=np.full((6, 6), np.nan)),
     dict(covariance=-np.eye(6)), dict(false_alarm_rate=0.0), dict(false_alarm_rate=100.0)],
)
def test_chi2_detector_validation(kw):
    args = dict(covariance=np.eye(6), dt=DT, false_alarm_rate=1 / 3600)
    args.update(kw)
    with pytest.raises(ParameterError):
        Chi2Detector(**args)
