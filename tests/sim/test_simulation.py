"""The simulation harness: log schema, ground truth, information flow, configuration."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from aerowrench.control.tracking import SEED_GAINS, controller_step
from aerowrench.control.trajectories import Helix, Hover
from aerowrench.errors import ParameterError
from aerowrench.estimation.wrench import make_estimator
from aerowrench.observer import ObserverConfig
from aerowrench.plant.disturbances import Box, Payload, PointForce, Torque
from aerowrench.rotations import quat_to_rotmat
from aerowrench.sensors import PERFECT, REALISTIC, Measurement
from aerowrench.sim import schema
from aerowrench.sim.harness import SimConfig, simulate
from aerowrench.vehicle import SEED, get_preset

EYE6 = np.eye(6)
Q1 = np.array([1.0, 0.0, 0.0, 0.0])
X, Q = ("x", "y", "z"), ("w", "x", "y", "z")


def cols(base, comps=X):
    return [f"{base}_{c}" for c in comps]


def arr(log, base, comps=X):
    return log[cols(base, comps)].to_numpy()


# a bit of everything: a world push at an offset point (contact), a body-frame force,
# a pure torque and an offset payload, switched on and off at different times
P_C = (0.1, -0.2, 0.05)
F_C = (1.5, -0.5, 0.8)
F_BODY = (0.0, 0.3, -0.2)
M_T = (0.01, -0.02, 0.005)
PAY = Payload(0.05, (-0.1, 0.05, 0.02), start=0.3)
DIST = [
    PointForce(F_C, P_C, Box(0.5, 1.2), "W", "contact"),
    PointForce(F_BODY, (0.0, 0.0, 0.0), Box(0.8, 1.5), "B", "wind"),
    Torque(M_T, Box(0.2, 0.9), "wind"),
    PAY,
]


@pytest.fixture(scope="module")
def mixed_run():
    cfg = SimConfig(duration=2.0, sensors=PERFECT, log_physics=True)
    return simulate(SEED, Helix(), DIST, cfg, noise_covariance=EYE6)


def test_log_has_every_schema_column(mixed_run):
    log = mixed_run.log
    expected = schema.columns(SEED.n_rotors)
    for d in ("seed", "chi2"):
        expected += schema.detector_columns(d)
    assert list(log.columns) == expected
    assert len(log) == 200
    np.testing.assert_allclose(log["t"].to_numpy(), np.arange(200) * 0.01, atol=1e-12)
    for c in ("true_contact", "true_disturbed", "det_seed_flag", "det_chi2_flag"):
        assert log[c].dtype == bool
    assert np.all(np.isfinite(log.drop(columns=[c for c in log if log[c].dtype == bool])))
    # every column is documented in the schema (the detector triple by its pattern)
    documented = {b for b, *_ in schema.COLUMNS}
    for c in expected:
        assert c.startswith("det_") or any(c == b or c.startswith(b + "_") for b in documented)


def test_truth_columns_match_the_disturbances(mixed_run):
    """true_f_ext_W / true_m_ext_B equal the disturbances' closed forms at every row (1e-12)."""
    log = mixed_run.log
    t = log["t"].to_numpy()
    R = quat_to_rotmat(arr(log, "true_q_WB", Q))
    Rt = np.swapaxes(R, 1, 2)
    on_c = ((t >= 0.5) & (t < 1.2))[:, None]
    on_b = ((t >= 0.8) & (t < 1.5))[:, None]
    on_m = ((t >= 0.2) & (t < 0.9))[:, None]
    on_p = (t >= 0.3)[:, None]
    w_pay = np.array([0.0, 0.0, PAY.mass * 9.81])
    Fc = on_c * np.array(F_C)
    Fb_W = on_b * np.einsum("tij,j->ti", R, np.array(F_BODY))
    Fp = on_p * w_pay
    f_expected = Fc + Fb_W + Fp
    m_expected = (np.cross(P_C, np.einsum("tij,tj->ti", Rt, Fc))
                  + on_m * np.array(M_T)
                  + np.cross(PAY.point_B, np.einsum("tij,tj->ti", Rt, Fp)))
    np.testing.assert_allclose(arr(log, "true_f_ext_W"), f_expected, atol=1e-12)
    np.testing.assert_allclose(arr(log, "true_m_ext_B"), m_expected, atol=1e-12)
    # the contact part is the contact push alone
    np.testing.assert_allclose(arr(log, "true_f_contact_W"), Fc, atol=1e-12)
    np.testing.assert_allclose(arr(log, "true_m_contact_B"),
                               np.cross(P_C, np.einsum("tij,tj->ti", Rt, Fc)), atol=1e-12)
    np.testing.assert_array_equal(log["true_contact"].to_numpy(), on_c[:, 0])
    np.testing.assert_array_equal(log["true_disturbed"].to_numpy(), t >= 0.2)
    assert mixed_run.info["onsets"] == [0.2, 0.3, 0.5, 0.8]
    assert mixed_run.info["contact_onsets"] == [0.5]


def test_truth_is_physically_consistent(mixed_run):
    """Physics log (1 ms) against the control log and Newton.

    - the control log's truth is the physics log at the control instants (exact);
    - p_W integrates v_W (trapezoid over 1 ms; tolerance 1e-6 m);
    - the ideal accelerometer reading (PERFECT sensors: meas_acc_B) is the specific force
      a_B = Rᵀ(dv_W/dt - g e3), with dv/dt from the one-sided third-order difference of the
      1 kHz true velocity just after each control instant (smooth there: the command and
      the disturbances switch only at control instants). Its error, (dt³/4)·|d⁴v/dt⁴|, is
      ~3e-6 m/s² typically and up to ~8e-4 m/s² just after the largest rotor command jumps
      (~380 rad/s, 20 ms motor lag) that follow a disturbance switching on; tolerance
      2e-3 m/s² on every row.
    """
    log, ph = mixed_run.log, mixed_run.physics
    assert len(ph) == 2000
    k = np.arange(200) * 10
    np.testing.assert_array_equal(ph[cols("true_p_W")].to_numpy()[k], arr(log, "true_p_W"))
    np.testing.assert_array_equal(ph[cols("true_q_WB", Q)].to_numpy()[k], arr(log, "true_q_WB", Q))
    np.testing.assert_array_equal(ph[cols("true_omega", range(4))].to_numpy()[k],
                                  arr(log, "true_omega", range(4)))
    np.testing.assert_allclose(ph[cols("true_f_ext_W")].to_numpy()[k], arr(log, "true_f_ext_W"),
                               atol=1e-12)
    v = ph[cols("true_v_W")].to_numpy()
    p = ph[cols("true_p_W")].to_numpy()
    dt = 1e-3
    np.testing.assert_allclose(p[1:] - p[:-1], 0.5 * (v[1:] + v[:-1]) * dt, atol=1e-6)
    k = k[:-1]  # the last row has no three physics steps after it
    dv = (-11 * v[k] + 18 * v[k + 1] - 9 * v[k + 2] + 2 * v[k + 3]) / (6 * dt)
    acc_W = dv - np.array([0.0, 0.0, 9.81])
    R = quat_to_rotmat(arr(log, "true_q_WB", Q))[:-1]
    a_B = np.einsum("tji,tj->ti", R, acc_W)
    np.testing.assert_allclose(arr(log, "meas_acc_B")[:-1], a_B, atol=2e-3)


def test_perfect_sensors_measure_the_truth():
    r = simulate(SEED, Helix(), DIST, SimConfig(duration=1.0, sensors=PERFECT),
                 noise_covariance=EYE6)
    log = r.log
    for m, tcol, comps in (("meas_p_W", "true_p_W", X), ("meas_v_W", "true_v_W", X),
                           ("meas_q_WB", "true_q_WB", Q), ("meas_gyro_B", "true_w_B", X),
                           ("meas_omega", "true_omega", range(4))):
        np.testing.assert_array_equal(arr(log, m, comps), arr(log, tcol, comps))


def _measurements(log, n):
    for row in log.itertuples(index=False):
        r = row._asdict()
        yield Measurement(r["t"], np.array([r[f"meas_acc_B_{c}"] for c in X]),
                          np.array([r[f"meas_gyro_B_{c}"] for c in X]),
                          np.array([r[f"meas_omega_{i}"] for i in range(n)]),
                          np.array([r[f"meas_p_W_{c}"] for c in X]),
                          np.array([r[f"meas_v_W_{c}"] for c in X]),
                          np.array([r[f"meas_q_WB_{c}"] for c in Q])), r


@pytest.mark.parametrize("kind", ["momentum", "acceleration", "hybrid"])
def test_estimator_and_controller_see_only_measurements(kind):
    """Replaying the logged measurements offline reproduces the logged estimates and the
    commands exactly (1e-12): nothing else (no truth) went into them."""
    cfg = SimConfig(duration=1.5, observer=ObserverConfig(estimator=kind), sensors=REALISTIC, seed=9)
    log = simulate(SEED, Helix(), DIST, cfg, noise_covariance=EYE6).log
    est = make_estimator(kind, SEED)
    F, M, T = [], [], []
    for mm, r in _measurements(log, 4):
        f, m = est.update(mm, 0.01)
        th, mb, om, _ = controller_step(
            np.array([r[f"ref_p_W_{c}"] for c in X]), np.array([r[f"ref_v_W_{c}"] for c in X]),
            np.array([r[f"ref_a_W_{c}"] for c in X]), r["ref_yaw"], mm.p_W, mm.v_W, mm.q_WB,
            mm.gyro_B, f, m, SEED, SEED_GAINS)
        F.append(f)
        M.append(m)
        T.append(np.concatenate([[th], mb, om]))
    np.testing.assert_allclose(np.array(F), arr(log, "est_f_ext_W"), atol=1e-12, rtol=0)
    np.testing.assert_allclose(np.array(M), arr(log, "est_m_ext_B"), atol=1e-12, rtol=0)
    cmd = log[["cmd_thrust"] + cols("cmd_m_B") + cols("cmd_omega", range(4))].to_numpy()
    np.testing.assert_allclose(np.array(T), cmd, atol=1e-9, rtol=1e-12)
    # and the measurements really differ from the truth (the replay is not trivially the truth)
    assert np.abs(arr(log, "meas_p_W") - arr(log, "true_p_W")).max() > 1e-3


def test_sensor_seed_changes_estimates_not_initial_truth():
    a = simulate(SEED, Hover(), DIST, SimConfig(duration=0.5, seed=1), noise_covariance=EYE6).log
    b = simulate(SEED, Hover(), DIST, SimConfig(duration=0.5, seed=2), noise_covariance=EYE6).log
    truth0 = [c for c in a.columns if c.startswith("true_")]
    np.testing.assert_array_equal(a[truth0].iloc[0].to_numpy(), b[truth0].iloc[0].to_numpy())
    assert not np.array_equal(a[cols("meas_acc_B")].iloc[0], b[cols("meas_acc_B")].iloc[0])
    assert not np.array_equal(arr(a, "est_f_ext_W")[0], arr(b, "est_f_ext_W")[0])
    # the disturbance truth does not depend on the sensor seed at all (world force at t=0 ...)
    np.testing.assert_array_equal(a["true_disturbed"].to_numpy(), b["true_disturbed"].to_numpy())
    # later the trajectories differ (closed loop on different noise)
    assert not np.array_equal(arr(a, "true_p_W")[-1], arr(b, "true_p_W")[-1])


def test_runs_are_reproducible():
    cfg = SimConfig(duration=0.5, seed=5)
    a = simulate(SEED, Helix(), DIST, cfg, noise_covariance=EYE6)
    b = simulate(SEED, Helix(), DIST, cfg, noise_covariance=EYE6)
    assert a.log.equals(b.log)
    ma = {k: v for k, v in a.metrics.items() if "wall" not in k and "realtime" not in k}
    mb = {k: v for k, v in b.metrics.items() if "wall" not in k and "realtime" not in k}
    assert ma.keys() == mb.keys()
    for k in ma:
        va, vb = ma[k], mb[k]
        if isinstance(va, float) and math.isnan(va):
            assert math.isnan(vb)
        else:
            assert va == vb, k


def test_metrics_of_a_perfect_run():
    """Perfect sensors, constant 2 N push at the CoM from t = 0: metrics in SPEC §8 units."""
    push = [PointForce((2.0, 0.0, 0.0), profile=Box(0.0), kind="contact")]
    r = simulate(SEED, Hover(), push, SimConfig(duration=4.0, sensors=PERFECT),
                 noise_covariance=EYE6)
    m = r.metrics
    for key in ("force_rmse_N", "torque_rmse_Nm", "position_rmse_m", "recovery_time_s",
                "force_rise_time_63_s", "chi2_detection_latency_s", "realtime_factor",
                "wall_s_per_sim_s", "duration_s"):
        assert key in m, key
    assert m["duration_s"] == pytest.approx(4.0)
    # after the 3/K settling window (1.5 s) the estimate is within e^-3 of the push: < 0.1 N
    assert m["force_rmse_N"] < 0.1
    # first-order filter at K_f = 2 (one-sample lead of the accelerometer force at 100 Hz)
    assert m["force_rise_time_63_s"] == pytest.approx(0.5, abs=0.0101)


@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(dt_physics=0.0), "SimConfig.dt_physics"),
        (dict(dt_physics=1e-6), "SimConfig.dt_physics"),
        (dict(dt_physics=0.02, dt_control=0.04), "SimConfig.dt_physics"),
        (dict(dt_physics=float("nan")), "SimConfig.dt_physics"),
        (dict(dt_control=0.0105), "SimConfig.dt_control"),  # not a multiple of 1 ms
        (dict(dt_control=5e-4), "SimConfig.dt_control"),  # below dt_physics
        (dict(dt_control=0.2), "SimConfig.dt_control"),
        (dict(duration=0.0), "SimConfig.duration"),
        (dict(duration=float("inf")), "SimConfig.duration"),
        (dict(observer="kalman"), "SimConfig.observer"),
    ],
)
def test_simconfig_validation(kw, field):
    with pytest.raises(ParameterError) as ei:
        SimConfig(**kw)
    assert ei.value.field == field
    assert field in str(ei.value)


def test_other_presets_hover_with_a_payload():
    """Large and heavy presets hold an offset payload: back within 5 cm, estimate = weight."""
    for name, mass in (("large", 0.2), ("heavy", 0.5)):
        v = get_preset(name)
        pay = Payload(mass, (0.05, 0.0, 0.0), start=0.5)
        r = simulate(v, Hover(), [pay], SimConfig(duration=6.0, sensors=PERFECT),
                     noise_covariance=EYE6)
        log = r.log
        assert r.metrics["position_final_err_m"] < 0.05, name
        # estimated world force: the payload's weight m g e3 (after 5/K_f = 2.5 s: 1 %)
        f = arr(log, "est_f_ext_W")[-1]
        np.testing.assert_allclose(f, [0.0, 0.0, mass * 9.81], atol=0.01 * mass * 9.81)


def test_progress_callback_and_replace_config():
    seen = []
    cfg = dataclasses.replace(SimConfig(duration=0.3), sensors=PERFECT)
    simulate(SEED, Hover(), [], cfg, progress=seen.append, noise_covariance=EYE6)
    assert seen[-1] == 1.0 and all(0 < a <= b for a, b in zip(seen, seen[1:], strict=False))
    with pytest.raises(ParameterError):
        dataclasses.replace(cfg, dt_control=0.0123)


def test_perfect_means_zero_noise_not_a_name():
    """A PERFECT copy with noise added measures with noise (the name does not decide);
    an all-zero custom set measures the truth. Per-sample std = density·sqrt(rate)."""
    from aerowrench.sensors import SensorModel

    noisy = dataclasses.replace(PERFECT, accel_noise_density=0.01)
    assert noisy.name == "perfect" and not noisy.is_perfect
    assert PERFECT.is_perfect and dataclasses.replace(REALISTIC, name="x").is_perfect is False
    sm = SensorModel(noisy, 4, seed=0)
    acc = np.array([0.0, 0.0, -9.81])
    z = np.zeros(3)
    a = np.array([sm.measure(0.0, 0.01, z, z, Q1, z, acc, np.full(4, 400.0)).acc_B
                  for _ in range(4000)])
    # std 0.01·sqrt(100) = 0.1 m/s² per axis; 4000 samples: 3 % (about 3σ of the estimate)
    np.testing.assert_allclose(a.std(axis=0), 0.1, rtol=0.03)
    zero = SensorModel(dataclasses.replace(PERFECT, name="custom"), 4, seed=0)
    m = zero.measure(0.0, 0.01, z, z, Q1, z, acc, np.full(4, 400.0))
    np.testing.assert_array_equal(m.acc_B, acc)
    np.testing.assert_array_equal(m.q_WB, Q1)

