"""External wrench estimators (SPEC §4): first-order filters of the true wrench.

Closed-loop checks run :func:`aerowrench.sim.harness.simulate` with PERFECT
sensors so that the only errors are the estimators' own (their discretisation
and the true dynamics they model); the algebraic checks drive
:func:`estimator_update` with random measurement sequences.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from aerowrench.control.trajectories import Hover
from aerowrench.errors import ParameterError
from aerowrench.estimation.wrench import (
    ESTIMATORS,
    EstimatorGains,
    WrenchEstimator,
    estimator_update,
    initial_state,
    make_estimator,
)
from aerowrench.observer import ObserverConfig
from aerowrench.plant.disturbances import Box, PointForce, Torque
from aerowrench.rotations import quat_normalize, quat_to_rotmat
from aerowrench.sensors import PERFECT, REALISTIC, Measurement
from aerowrench.sim.harness import SimConfig, simulate
from aerowrench.vehicle import SEED, rotor_wrench

F63 = 1.0 - math.exp(-1.0)
NO_COMP = dataclasses.replace(SimConfig().controller_gains, compensate_force=False,
                              compensate_torque=False)
EYE6 = np.eye(6)  # chi-square covariance: skips the noise calibration, unused here


def vec(log, base):
    return log[[f"{base}_x", f"{base}_y", f"{base}_z"]].to_numpy()


def rise_time(t, est, true, t0):
    """63 % crossing of the estimate projected on the true (constant) vector, by linear
    interpolation between samples; seconds after the onset ``t0``."""
    n = np.linalg.norm(true[-1])
    y = est @ true[-1] / n**2
    k = int(np.flatnonzero((t >= t0) & (y >= F63))[0])
    return float(t[k - 1] + (F63 - y[k - 1]) / (y[k] - y[k - 1]) * (t[k] - t[k - 1]) - t0)


STEP_F = np.array([1.0, 0.0, 0.0])  # N at the CoM, world frame
STEP_M = np.array([0.01, 0.0, 0.0])  # N·m, body frame


def step_run(kind, dt_control, t0, duration):
    cfg = SimConfig(duration=duration, dt_physics=1e-3, dt_control=dt_control,
                    observer=ObserverConfig(estimator=kind), sensors=PERFECT, controller_gains=NO_COMP)
    dist = [PointForce(tuple(STEP_F), profile=Box(t0)), Torque(tuple(STEP_M), profile=Box(t0))]
    return simulate(SEED, Hover(), dist, cfg, noise_covariance=EYE6).log


@pytest.mark.parametrize("kind", ESTIMATORS)
def test_step_response_reaches_63_percent_at_one_over_K(kind):
    """Rise time = 1/K within 2 % (K_f = 2 /s: 0.5 s; K_m = 6 /s: 0.1667 s).

    Sampled at dt_control = dt_physics = 1 ms, so that the sample grid (0.2 % of 1/K_f,
    0.6 % of 1/K_m) resolves the 2 % tolerance; compensation off, perfect sensors.
    """
    t0 = 0.2
    log = step_run(kind, 1e-3, t0, 0.9)
    t = log["t"].to_numpy()
    f_t, m_t = vec(log, "true_f_ext_W"), vec(log, "true_m_ext_B")
    np.testing.assert_array_equal(f_t[t >= t0], np.broadcast_to(STEP_F, f_t[t >= t0].shape))
    tf = rise_time(t, vec(log, "est_f_ext_W"), f_t, t0)
    tm = rise_time(t, vec(log, "est_m_ext_B"), m_t, t0)
    assert abs(tf * 2.0 - 1) < 0.02, f"{kind}: force rise time {tf:.4f} s vs 1/K_f = 0.5 s (2 %)"
    assert abs(tm * 6.0 - 1) < 0.02, f"{kind}: torque rise time {tm:.4f} s vs 1/K_m (2 %)"
    # before the onset nothing is estimated (perfect sensors, vehicle at rest): < 1e-9 N
    assert np.abs(vec(log, "est_f_ext_W")[t < t0]).max() < 1e-9


@pytest.mark.parametrize("kind", ESTIMATORS)
def test_step_response_at_seed_rate_within_one_sample(kind):
    """At the seed's 100 Hz the sample grid is 2 % of 1/K_f and 6 % of 1/K_m.

    Momentum-based channels (the momentum force, the momentum and hybrid torques) use the
    momentum change over the interval and still meet 1/K to 2 % (measured 0.4999 s and
    0.1672 s). The accelerometer force (acceleration and hybrid estimators) feeds the
    sample at the interval's end into the ZOH filter and reaches 63 % one sample early
    (measured 0.490 s: -2.0 %, on the edge of the tolerance at this rate); the acceleration
    estimator's differentiated-gyro torque takes the known torque at the sample only
    (rectangle rule) and, with the controller moving the rotors, measures 0.1617 s (-3 %).
    Bound for every channel: |t63 - 1/K| <= dt_control.
    """
    t0, dtc = 0.5, 0.01
    log = step_run(kind, dtc, t0, 1.6)
    t = log["t"].to_numpy()
    tf = rise_time(t, vec(log, "est_f_ext_W"), vec(log, "true_f_ext_W"), t0)
    tm = rise_time(t, vec(log, "est_m_ext_B"), vec(log, "true_m_ext_B"), t0)
    assert abs(tf - 0.5) <= dtc + 1e-9, f"{kind}: force rise {tf:.4f} s"
    assert abs(tm - 1 / 6) <= dtc + 1e-9, f"{kind}: torque rise {tm:.4f} s"
    if kind == "momentum":
        assert abs(tf * 2 - 1) < 0.02, f"momentum force rise {tf:.4f} s (2 %)"
    if kind in ("momentum", "hybrid"):
        assert abs(tm * 6 - 1) < 0.02, f"{kind} torque rise {tm:.4f} s (2 %)"


F_CONST = 2.0 * np.array([0.6, -0.5, 0.6]) / np.linalg.norm([0.6, -0.5, 0.6])  # 2 N
M_CONST = 0.1 * np.array([0.6, 0.5, -0.6]) / np.linalg.norm([0.6, 0.5, -0.6])  # 0.1 N·m


def const_run(kind, dt_physics, sensors=PERFECT, duration=3.5, t0=0.5):
    cfg = SimConfig(duration=duration, dt_physics=dt_physics, observer=ObserverConfig(estimator=kind),
                    sensors=sensors)
    dist = [PointForce(tuple(F_CONST), profile=Box(t0)), Torque(tuple(M_CONST), profile=Box(t0))]
    return simulate(SEED, Hover(), dist, cfg, noise_covariance=EYE6).log


@pytest.fixture(scope="module")
def const_runs():
    return {(k, dt): const_run(k, dt) for k in ESTIMATORS for dt in (1e-3, 5e-4)}


@pytest.mark.parametrize("kind", ESTIMATORS)
def test_tracks_constant_wrench_within_1_percent_after_5_over_K(kind, const_runs):
    """Closed loop, compensation on, seed preset, perfect sensors, (2 N, 0.1 N·m) from 0.5 s.

    After 5/K (2.5 s force, 0.83 s torque) a first-order filter is within e^-5 = 0.67 %;
    tolerance 1 % of the magnitude, over every sample from then to the end.
    """
    t0 = 0.5
    for dt in (1e-3, 5e-4):
        log = const_runs[(kind, dt)]
        t = log["t"].to_numpy()
        f_t, m_t = vec(log, "true_f_ext_W"), vec(log, "true_m_ext_B")
        np.testing.assert_allclose(f_t[t >= t0], np.broadcast_to(F_CONST, f_t[t >= t0].shape),
                                   atol=1e-15)
        np.testing.assert_allclose(m_t[t >= t0], np.broadcast_to(M_CONST, m_t[t >= t0].shape),
                                   atol=1e-15)
        ef = np.linalg.norm(vec(log, "est_f_ext_W") - f_t, axis=1)[t >= t0 + 5 / 2.0].max()
        em = np.linalg.norm(vec(log, "est_m_ext_B") - m_t, axis=1)[t >= t0 + 5 / 6.0].max()
        assert ef < 0.01 * 2.0, f"{kind} dt={dt}: force error {ef:.4g} N (1 % of 2 N)"
        assert em < 0.01 * 0.1, f"{kind} dt={dt}: torque error {em:.4g} N·m (1 % of 0.1 N·m)"


@pytest.mark.parametrize("kind", ESTIMATORS)
def test_estimate_does_not_depend_on_physics_step(kind, const_runs):
    """dt_physics 1 ms vs 0.5 ms: estimates agree to 1 % of the wrench at every sample."""
    a, b = const_runs[(kind, 1e-3)], const_runs[(kind, 5e-4)]
    df = np.abs(vec(a, "est_f_ext_W") - vec(b, "est_f_ext_W")).max()
    dm = np.abs(vec(a, "est_m_ext_B") - vec(b, "est_m_ext_B")).max()
    assert df < 0.01 * 2.0, f"{kind}: force differs by {df:.3g} N (1 % of 2 N)"
    assert dm < 0.01 * 0.1, f"{kind}: torque differs by {dm:.3g} N·m (1 % of 0.1 N·m)"


def test_physics_step_independence_with_realistic_noise():
    """Same with realistic sensors (same noise draws: they are taken at the control rate)."""
    a = const_run("hybrid", 1e-3, REALISTIC, duration=2.0)
    b = const_run("hybrid", 5e-4, REALISTIC, duration=2.0)
    assert np.abs(vec(a, "est_f_ext_W") - vec(b, "est_f_ext_W")).max() < 0.02
    assert np.abs(vec(a, "est_m_ext_B") - vec(b, "est_m_ext_B")).max() < 0.001


# --- algebra on random measurement sequences ----------------------------------------------

def random_measurements(n_samples, batch=(), seed=0, vehicle=SEED):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n_samples):
        out.append(Measurement(
            t=0.01 * k,
            acc_B=rng.normal(0, 1, batch + (3,)) + np.array([0, 0, -9.81]),
            gyro_B=rng.normal(0, 0.5, batch + (3,)),
            omega=vehicle.hover_omega * (1 + rng.uniform(-0.2, 0.2, batch + (vehicle.n_rotors,))),
            p_W=rng.normal(0, 1, batch + (3,)),
            v_W=rng.normal(0, 1, batch + (3,)),
            q_WB=quat_normalize(rng.normal(0, 1, batch + (4,)) + np.array([2.0, 0, 0, 0])),
        ))
    return out


def test_momentum_filter_equals_integral_residual_form():
    """SPEC eq. 10 in discrete time: r_k = K'[p_k - p_0 - Σ_{j=1..k} (κ̄_j + r_{j-1}) dt],
    K' = (1 - e^{-K dt})/dt, κ̄_j the trapezoid of the known terms over interval j,
    p = (m v_W, J w_B), κ = (m g e3 + R f_B, m_B - w × J w). Agreement to 1e-9 (relative)."""
    v, dt = SEED, 0.01
    gains = EstimatorGains(k_f=(2.0, 3.0, 4.0), k_m=(6.0, 5.0, 7.0))
    Kp_f = -np.expm1(-np.array(gains.k_f) * dt) / dt
    Kp_m = -np.expm1(-np.array(gains.k_m) * dt) / dt
    meas = random_measurements(300, seed=11)

    def p_and_kappa(mm):
        R = quat_to_rotmat(mm.q_WB)
        f_B, m_B = rotor_wrench(mm.omega, v)
        w = mm.gyro_B
        p = np.concatenate([v.mass * mm.v_W, v.J @ w])
        kappa = np.concatenate([v.mass * v.g * np.array([0, 0, 1.0]) + R @ f_B,
                                m_B - np.cross(w, v.J @ w)])
        return p, kappa

    st = initial_state()
    p0, kap_prev = p_and_kappa(meas[0])
    integral = np.zeros(6)
    r_prev = np.zeros(6)
    Kp = np.concatenate([Kp_f, Kp_m])
    for k, mm in enumerate(meas):
        st = estimator_update("momentum", st, mm, dt, v, gains)
        p, kap = p_and_kappa(mm)
        if k > 0:
            integral += (0.5 * (kap + kap_prev) + r_prev) * dt
        r = Kp * (p - p0 - integral)
        filt = np.concatenate([st.f_W, st.m_B])
        scale = max(1.0, float(np.abs(r).max()))
        np.testing.assert_allclose(filt, r, atol=1e-9 * scale, rtol=0, err_msg=f"sample {k}")
        r_prev, kap_prev = r, kap
    assert np.abs(r).max() > 1.0  # a non-trivial residual was compared


@pytest.mark.parametrize("kind", ESTIMATORS)
def test_batch_update_equals_per_element(kind):
    v, dt, B = SEED, 0.01, (4,)
    gains = EstimatorGains()
    seq = random_measurements(40, batch=B, seed=5)
    st = initial_state(B)
    singles = [initial_state() for _ in range(B[0])]
    for mm in seq:
        st = estimator_update(kind, st, mm, dt, v, gains)
        for i in range(B[0]):
            mi = Measurement(mm.t, mm.acc_B[i], mm.gyro_B[i], mm.omega[i], mm.p_W[i], mm.v_W[i],
                             mm.q_WB[i])
            singles[i] = estimator_update(kind, singles[i], mi, dt, v, gains)
    for i in range(B[0]):
        np.testing.assert_allclose(st.f_W[i], singles[i].f_W, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(st.m_B[i], singles[i].m_B, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("kind", ESTIMATORS)
def test_stateful_wrapper_equals_pure_function(kind):
    seq = random_measurements(20, seed=2)
    est = make_estimator(kind, SEED)
    st = initial_state()
    for mm in seq:
        f, m = est.update(mm, 0.01)
        st = estimator_update(kind, st, mm, 0.01, SEED, EstimatorGains())
        np.testing.assert_array_equal(f, st.f_W)
        np.testing.assert_array_equal(m, st.m_B)
    est.reset()
    assert not est.state.started and np.all(est.state.f_W == 0)


@pytest.mark.parametrize("kind", ESTIMATORS)
def test_known_wrench_is_subtracted(kind):
    """With the true wrench given as a known model term, the estimate is the remainder (~0).

    Replays the logged PERFECT measurements of the (2 N, 0.1 N·m) hover run offline;
    tolerance 1 % of the magnitudes after 5/K.
    """
    log = const_run(kind, 1e-3, duration=3.5, t0=0.0)
    n = SEED.n_rotors
    est = WrenchEstimator(kind, SEED)
    t = log["t"].to_numpy()
    F = []
    M = []
    for row in log.itertuples(index=False):
        r = row._asdict()
        mm = Measurement(r["t"], np.array([r[f"meas_acc_B_{c}"] for c in "xyz"]),
                         np.array([r[f"meas_gyro_B_{c}"] for c in "xyz"]),
                         np.array([r[f"meas_omega_{i}"] for i in range(n)]),
                         np.array([r[f"meas_p_W_{c}"] for c in "xyz"]),
                         np.array([r[f"meas_v_W_{c}"] for c in "xyz"]),
                         np.array([r[f"meas_q_WB_{c}"] for c in "wxyz"]))
        f, m = est.update(mm, 0.01, known_wrench=(F_CONST, M_CONST))
        F.append(f)
        M.append(m)
    F, M = np.array(F), np.array(M)
    assert np.linalg.norm(F, axis=1)[t >= 2.5].max() < 0.02
    assert np.linalg.norm(M, axis=1)[t >= 5 / 6].max() < 0.001


def test_unknown_estimator_name_raises():
    with pytest.raises(ParameterError) as ei:
        make_estimator("kalman", SEED)
    assert ei.value.field == "estimator" and "kalman" in str(ei.value)
    with pytest.raises(ParameterError):
        estimator_update("kalman", initial_state(), random_measurements(1)[0], 0.01, SEED,
                         EstimatorGains())


@pytest.mark.parametrize(
    "kw, field",
    [(dict(k_f=0.0), "k_f"), (dict(k_f=-2.0), "k_f"), (dict(k_m=(6.0, 0.0, 6.0)), "k_m"),
     (dict(k_m=float("inf")), "k_m"), (dict(k_f=float("nan")), "k_f"),
     # a settling time 2/K of 2e6 s: no contact estimator, and windows spanning 2/K without bound
     (dict(k_f=1e-6), "k_f"), (dict(k_m=(6.0, 6.0, 0.005)), "k_m")],
)
def test_invalid_gains_raise(kw, field):
    with pytest.raises(ParameterError) as ei:
        EstimatorGains(**kw)
    assert ei.value.field == f"EstimatorGains.{field}"


def test_invalid_dt_raises():
    with pytest.raises(ParameterError):
        EstimatorGains().alphas(0.0)
    with pytest.raises(ParameterError):
        EstimatorGains().alphas(-0.01)


def test_zoh_coefficients_closed_form():
    a_f, a_m = EstimatorGains(k_f=2.0, k_m=6.0).alphas(0.01)
    np.testing.assert_allclose(a_f, 1 - math.exp(-0.02), rtol=1e-14)
    np.testing.assert_allclose(a_m, 1 - math.exp(-0.06), rtol=1e-14)
