"""The compiled closed loop (:mod:`aerowrench.sim.compiled`) against the harness (the readable reference).

Short flights (2 s, a push, realistic sensors): every estimator, with and without wind estimation,
with sensor faults; both paths give every log column to 1e-9 (1e-13 relative on the samples a
spike fault multiplies by 1e6) and the same metrics. A batch of different vehicles, seeds,
disturbances and winds gives each vehicle's single run exactly.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from aerowrench.aero.wind import ConstantWind
from aerowrench.control import ControllerGains
from aerowrench.control.tracking import controller_step
from aerowrench.control.trajectories import Helix, Hover
from aerowrench.observer import ObserverConfig
from aerowrench.plant.disturbances import Box, HalfSinePulse, PointForce, Torque
from aerowrench.sensors import REALISTIC, SensorFault, SensorModel
from aerowrench.sim import SimConfig, simulate, simulate_batch, simulate_compiled
from aerowrench.sim.compiled import compiled_reason, controller_kernel
from aerowrench.vehicle import get_preset

SEED = get_preset("seed")
GAINS = ControllerGains(kp=(4.0, 4.0, 4.0), kv=(5.0, 5.0, 8.0), kR=(400.0, 400.0, 100.0),
                        kw=(40.0, 40.0, 20.0))
PUSH = PointForce((1.2, -0.8, 0.0), (0.0, 0.2, 0.0), Box(0.8, 1.6), kind="contact")
FAULTS = (SensorFault("acc", "nan", 0.3), SensorFault("gyro", "dropout", 0.4, 0.2),
          SensorFault("omega", "spike", 0.7), SensorFault("att", "dropout", 0.8, 0.05),
          SensorFault("vel", "stuck", 0.9, 0.3), SensorFault("acc", "spike", 1.3),
          SensorFault("pos", "nan", 1.35), SensorFault("power", "dropout", 1.45, 0.2),
          SensorFault("att", "stuck", 1.7, 0.1))
#: metrics of the run's speed, not of its flight
TIMING = ("wall_time_s", "wall_s_per_sim_s", "realtime_factor")


def _config(estimator, wind, faults=(), seed=3, duration=2.0):
    ocfg = ObserverConfig(estimator=estimator, k_f=5.0, calibration_runs=8,
                          wind=None if wind is None else {"model": "seed", "method": wind})
    return SimConfig(duration=duration, observer=ocfg, controller_gains=GAINS, sensors=REALISTIC, seed=seed,
                     faults=faults)


def _same(ref, got, exact=False):
    assert list(got.log.columns) == list(ref.log.columns)
    for c in ref.log.columns:
        a, b = ref.log[c].to_numpy(), got.log[c].to_numpy()
        if a.dtype == bool or exact:
            assert b.dtype == a.dtype and np.array_equal(a, b, equal_nan=True), (c, np.flatnonzero(a != b))
        else:
            np.testing.assert_allclose(b, a, rtol=1e-13, atol=1e-9, err_msg=c)
    assert set(got.metrics) == set(ref.metrics)
    for k, v in ref.metrics.items():
        if k in TIMING:
            continue
        if isinstance(v, float) and not exact:
            assert got.metrics[k] == pytest.approx(v, rel=1e-9, abs=1e-9, nan_ok=True), k
        else:
            assert got.metrics[k] == v or (v != v and got.metrics[k] != got.metrics[k]), k


@pytest.mark.parametrize("wind", [None, "fusion"])
@pytest.mark.parametrize("estimator", ["momentum", "acceleration", "hybrid"])
def test_compiled_loop_equals_the_harness(estimator, wind):
    cfg = _config(estimator, wind)
    w = None if wind is None else ConstantWind(3.0, 0.5)
    ref = simulate(SEED, Hover((0.0, 0.0, -1.0)), [PUSH], cfg, wind=w)
    got = simulate(SEED, Hover((0.0, 0.0, -1.0)), [PUSH], cfg, wind=w, compiled=True)
    assert got.info["compiled"] and "compiled_reason" not in got.info
    _same(ref, got)
    # the push is flown against and seen (the comparison is of a real flight)
    assert got.log["det_chi2_flag"].any() and got.log["cmd_compensating"].all()
    if wind:
        assert "meas_power_0" in got.log and np.abs(got.log["est_wind_W_x"]).max() > 0.05  # off calm air


def test_compiled_loop_with_faults_and_a_helix():
    """Sensor faults of every kind (NaN, dropout, spike, stuck) on a helix in wind, with a torque."""
    cfg = _config("hybrid", "fusion", FAULTS, seed=7)
    dist = [PUSH, Torque((0.0, 0.0, 0.01), HalfSinePulse(1.1, 0.3))]
    ref = simulate(SEED, Helix(), dist, cfg, wind=ConstantWind(2.0, 1.0))
    got = simulate(SEED, Helix(), dist, cfg, wind=ConstantWind(2.0, 1.0), compiled=True)
    _same(ref, got)
    d = got.metrics["dropped_samples"]
    assert min(d["acc"], d["gyro"], d["omega"], d["pos"], d["att"], d["power"]) >= 1
    assert not got.log["est_valid"].all()


def test_batch_equals_single_runs():
    """Vehicles of different mass, seeds, pushes and winds in one call: each its own single run, exactly."""
    heavy = dataclasses.replace(SEED, mass=0.55, name="seed")
    runs = [dict(vehicle=SEED, trajectory=Hover((0.0, 0.0, -1.0)), disturbances=[PUSH],
                 config=_config("hybrid", None, seed=1)),
            dict(vehicle=heavy, trajectory=Hover((0.0, 0.0, -1.0)),
                 disturbances=[PUSH, PointForce((0.0, 0.0, 0.5), profile=Box(0.2, 0.5))],
                 config=_config("hybrid", None, FAULTS[:3], seed=2)),
            dict(vehicle=SEED, trajectory=Hover((0.0, 0.0, -1.0)), config=_config("momentum", None, seed=3)),
            dict(vehicle=heavy, trajectory=Hover((0.0, 0.0, -1.0)), disturbances=[PUSH],
                 config=_config("hybrid", "fusion", seed=4), wind=ConstantWind(3.0, 0.5)),
            dict(vehicle=SEED, trajectory=Hover((0.0, 0.0, -1.0)), disturbances=[PUSH],
                 config=_config("acceleration", "fusion", seed=5), wind=ConstantWind(1.0, 2.0))]
    batch = simulate_batch(runs, max_batch=2)
    assert len(batch) == len(runs)
    for kw, got in zip(runs, batch, strict=True):
        kw = dict(kw)
        ref = simulate_compiled(kw.pop("vehicle"), kw.pop("trajectory"), kw.pop("disturbances", ()),
                                kw.pop("config"), **kw)
        _same(ref, got, exact=True)
    # they differ from one another (not one run five times)
    assert len({float(r.log["true_p_W_x"].iloc[-1]) for r in batch}) == len(batch)
    # on two threads, in one call: the same
    for a, b in zip(simulate_batch(runs, threads=2), batch, strict=True):
        _same(b, a, exact=True)


def test_what_does_not_compile_flies_on_the_python_path():
    cfg = dataclasses.replace(_config("hybrid", None, duration=0.3), log_physics=True)
    r = simulate(SEED, Hover(), [], cfg, compiled=True)
    assert "physics log" in r.info["compiled_reason"] and r.physics is not None
    assert compiled_reason(cfg) == r.info["compiled_reason"]
    assert compiled_reason(_config("hybrid", None)) is None
    (b,) = simulate_batch([dict(vehicle=SEED, trajectory=Hover(), config=cfg)])
    assert b.info["compiled_reason"] == r.info["compiled_reason"]


def test_controller_kernel_equals_controller_step():
    """Random states, references and wrench estimates, tilt limit and rotor saturation included: 1e-12."""
    rng = np.random.default_rng(0)
    g = ControllerGains(compensate_torque=False)
    cp = np.array([SEED.mass, SEED.g, *g.kp, *g.kv, *g.kR, *g.kw, float(g.compensate_force),
                   float(g.compensate_torque), math.tan(g.max_tilt), g.min_lift, SEED.omega_min,
                   SEED.omega_max])
    m, om = np.empty(3), np.empty(SEED.n_rotors)
    saturated = tilted = 0
    for _ in range(300):
        p_d, v_d, a_d, p, v, w = (rng.normal(0, s, 3) for s in (1.0, 1.0, 3.0, 1.0, 1.5, 2.0))
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        yaw, f_hat, m_hat = rng.uniform(-3, 3), rng.normal(0, 2, 3), rng.normal(0, 0.05, 3)
        T_ref, m_ref, om_ref, _ = controller_step(p_d, v_d, a_d, yaw, p, v, q, w, f_hat, m_hat, SEED, g)
        T = controller_kernel(p_d, v_d, a_d, yaw, p, v, q, w, f_hat, m_hat, cp, SEED.J, SEED.allocation_pinv,
                              m, om)
        assert T == pytest.approx(float(T_ref), rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(m, m_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(om, om_ref, rtol=1e-12, atol=1e-9)
        saturated += bool(np.any((om_ref <= SEED.omega_min) | (om_ref >= SEED.omega_max)))
        f_cmd = SEED.mass * (a_d - np.asarray(g.kv) * (v - v_d) - np.asarray(g.kp) * (p - p_d)) - f_hat
        tilted += bool(np.hypot(*f_cmd[:2]) > math.tan(g.max_tilt) * max(SEED.mass * SEED.g - f_cmd[2], 0.0))
    assert saturated > 30 and tilted > 10  # both limits were exercised


def test_sensor_noise_drawn_up_front_is_what_measure_draws():
    """SensorModel.draw hands out the rows measure takes: the same numbers, however the stream is cut."""
    n, K, dt = SEED.n_rotors, 700, 0.01  # more than one block
    a, b = SensorModel(REALISTIC, n, seed=11), SensorModel(REALISTIC, n, seed=11)
    white, power = a.draw(K)
    s = REALISTIC.sample_std(dt)
    z3, P = np.zeros(3), np.full(n, 20.0)
    for k in range(K):
        m = b.measure(k * dt, dt, z3, z3, np.array([1.0, 0.0, 0.0, 0.0]), z3, z3, np.zeros(n), P)
        np.testing.assert_allclose(m.acc_B, b.acc_bias + s["acc"] * white[k, 0:3], rtol=0, atol=1e-15)
        np.testing.assert_allclose(m.omega, s["omega"] * white[k, 15:], rtol=0, atol=1e-12)
        sd = math.hypot(REALISTIC.power_noise_rel * 20.0, REALISTIC.power_noise_abs)
        np.testing.assert_allclose(m.power, 20.0 + sd * power[k], rtol=0, atol=1e-12)
    # the same numbers as one draw per sample from the seeded streams (the stream before blocks)
    rng = np.random.default_rng(11)
    rng.normal(0.0, 1.0, 6)
    np.testing.assert_array_equal(white[:3], np.stack([rng.standard_normal(15 + n) for _ in range(3)]))


def _close(a, b, path=""):
    """Nested sweep results equal: numbers to 1e-9 (relative above 1), everything else exactly."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            if k not in TIMING:
                _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for x, y in zip(a, b, strict=True):
            _close(x, y, path + "[]")
    elif isinstance(a, float) and not isinstance(b, bool):
        assert b == pytest.approx(a, rel=1e-9, abs=1e-9, nan_ok=True), path
    else:
        assert a == b, path


def test_sweep_in_batches_equals_the_sweep_run_by_run():
    """A sweep in turbulence with random contacts: chunks as batches give the run-by-run figures."""
    from aerowrench.experiments.sweep import run_sweep

    kw = dict(workers=1, duration=9.0, chunk_size=2)
    a = run_sweep("sweep_contact_turbulence", 3, None, **kw)
    b = run_sweep("sweep_contact_turbulence", 3, None, compiled=False, **kw)
    _close(b.runs, a.runs)
    _close(b.summary, a.summary)
    assert a.summary["detectors"]["contact"]["contacts"] > 0
