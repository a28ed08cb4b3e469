"""Sensor faults: NaN, dropouts, bit-error spikes and stuck values on every channel, simulated and logged.

The observer's validity layer drops what no sensor can read and coasts over it; the controller flies on
the accepted measurements. Tolerances are stated with each assertion.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from aerowrench.aero.wind import ConstantWind
from aerowrench.control import ControllerGains
from aerowrench.control.trajectories import Hover
from aerowrench.errors import ParameterError
from aerowrench.io.offline import estimate_log
from aerowrench.observer import ESTIMATOR_CHANNELS, ObserverConfig
from aerowrench.plant.disturbances import Box, PointForce
from aerowrench.sensors import REALISTIC, SensorFault
from aerowrench.sim import SimConfig, simulate
from aerowrench.vehicle import get_preset

sys.path.insert(0, str(Path(__file__).parent / "io"))
from ulog_edit_helpers import set_float  # noqa: E402

SEED = get_preset("seed")
GAINS = ControllerGains(kp=(4.0, 4.0, 4.0), kv=(5.0, 5.0, 8.0), kR=(400.0, 400.0, 100.0),
                        kw=(40.0, 40.0, 20.0))
K = 5.0
SAMPLE = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "sample_px4_events.ulg"
EXPECTED_DROPS = {"nan": 1, "spike": 1, "dropout": 50, "stuck": 0}  # 0.5 s at 100 Hz
# a stuck accelerometer or gyro is dropped once it has read the same for longer than 0.05 s: from the
# seventh of its 50 samples (3.06 s) on; the state estimate's channels and the rotor speeds may repeat
STUCK_IMU_DROPS = 44


def _run(faults, push=True, duration=5.0, **kw):
    dist = [PointForce((1.0, 0.0, 0.0), (0.0, 0.0, 0.0), Box(0.5), kind="wind")] if push else []
    cfg = SimConfig(duration=duration, observer=ObserverConfig(k_f=K, **kw), controller_gains=GAINS,
                    sensors=REALISTIC, seed=1, faults=tuple(faults))
    return simulate(SEED, Hover((0.0, 0.0, -1.0)), dist, cfg)


@pytest.mark.parametrize("kind", ["nan", "dropout", "spike", "stuck"])
@pytest.mark.parametrize("channel", ["acc", "gyro", "omega", "pos", "vel", "att"])
def test_fault_is_survived_and_counted(channel, kind):
    """A 1 N push is held; a fault at t = 3 s: commands and estimates stay finite, the estimate is back
    within 0.05 N of the push 2/K after the fault ends, and the dropped samples are counted exactly."""
    r = _run([SensorFault(channel, kind, 3.0, 0.5)])
    L = r.log
    t = L.t.to_numpy()
    cmd = L[[c for c in L if c.startswith("cmd_")]].to_numpy(float)
    est = L[[c for c in L if c.startswith(("est_f", "est_m"))]].to_numpy(float)
    assert np.isfinite(cmd).all() and np.isfinite(est).all()
    end = 3.0 + (0.5 if kind in ("dropout", "stuck") else 0.01)
    after = t >= end + 2.0 / K
    assert np.abs(L.est_f_ext_W_x.to_numpy()[after] - 1.0).max() < 0.05
    assert np.abs(L.true_p_W_x.to_numpy()).max() < 0.3, "the vehicle keeps its position"
    expected = STUCK_IMU_DROPS if kind == "stuck" and channel in ("acc", "gyro") else EXPECTED_DROPS[kind]
    assert r.metrics["dropped_samples"][channel] == expected
    assert sum(r.metrics["dropped_samples"].values()) == expected
    if kind == "dropout" and channel in ESTIMATOR_CHANNELS["hybrid"]:
        assert not L.est_valid.to_numpy()[(t > 3.15) & (t < 3.45)].any(), "invalid after the 0.1 s gap"
        assert not L.cmd_compensating.to_numpy()[(t > 3.15) & (t < 3.45)].any()
        assert L.est_valid.to_numpy()[t > 3.6].all()


def test_no_false_contact_during_or_after_faults():
    """Contact-free hover with a fault on every channel in turn: no detector fires at any time."""
    faults = [SensorFault("acc", "dropout", 1.0, 0.5), SensorFault("gyro", "spike", 2.0),
              SensorFault("att", "nan", 2.5), SensorFault("omega", "dropout", 3.0, 0.5),
              SensorFault("vel", "spike", 4.0), SensorFault("acc", "stuck", 4.5, 0.5),
              SensorFault("gyro", "dropout", 5.5, 0.5)]
    for est in ("hybrid", "momentum"):
        L = _run(faults, push=False, duration=7.0, estimator=est).log
        flags = [c for c in L if c.startswith("det_") and c.endswith("_flag")]
        assert not L[flags].to_numpy().any(), (est, L[flags].sum().to_dict())


def test_power_faults_in_wind():
    """With wind estimation a power dropout is dropped and counted, the wind filter only predicts, and
    nothing is flagged."""
    cfg = SimConfig(duration=6.0, observer=ObserverConfig(k_f=K, wind={"model": "seed"}),
                    controller_gains=GAINS, sensors=REALISTIC, seed=2,
                    faults=(SensorFault("power", "dropout", 3.0, 0.5), SensorFault("power", "spike", 4.5)))
    r = simulate(SEED, Hover((0.0, 0.0, -1.0)), [], cfg, wind=ConstantWind(4.0, 0.3))
    assert r.metrics["dropped_samples"]["power"] == 51
    L = r.log
    w = L[["est_wind_W_x", "est_wind_W_y"]].to_numpy()
    assert np.isfinite(w).all()
    t = L.t.to_numpy()
    assert np.abs(np.linalg.norm(w[t > 5.0], axis=1) - 4.0).max() < 0.3
    assert not L.det_contact_flag.any()


def test_fault_validation():
    with pytest.raises(ParameterError, match="channel"):
        SensorFault("baro", "nan", 1.0)
    with pytest.raises(ParameterError, match="kind"):
        SensorFault("acc", "melt", 1.0)
    with pytest.raises(ParameterError, match="start"):
        SensorFault("acc", "nan", float("nan"))


@pytest.mark.skipif(not SAMPLE.exists(), reason="PX4 sample log not present")
def test_bit_flipped_px4_log_gives_the_clean_figures(tmp_path):
    """One accelerometer sample of 7.5e36 m/s² (a bit flip): the same landed agreement and steady-flight
    force as the clean log (1 %), one dropped sample."""
    bad = tmp_path / "flip.ulg"
    bad.write_bytes(set_float(SAMPLE.read_bytes(), "sensor_combined", "accelerometer_m_s2[2]", 3000, 7.5e36))
    clean = estimate_log(SAMPLE, figures=False).metrics
    m = estimate_log(bad, figures=False).metrics
    assert m["dropped_samples"]["acc"] == 1
    assert m["px4_agreement"] == pytest.approx(clean["px4_agreement"], rel=0.01)
    assert m["steady_flight_max_force_frac_weight"] == pytest.approx(
        clean["steady_flight_max_force_frac_weight"], rel=0.01)
    assert m["contact_fraction"] == pytest.approx(clean["contact_fraction"], rel=0.01)


def test_csv_with_one_huge_cell_still_detects_its_contact(tmp_path):
    """A simulated impulse-contact run exported as CSV with one accelerometer cell of 1e300 (and one
    rotor speed of 1e200): the contact is still detected at its onset, nothing else is flagged."""
    from aerowrench.experiments.runner import run_scenario

    o = run_scenario("exp6_impulse_hover", None)
    on = o.result.log
    df = on[[c for c in on.columns if c == "t" or c.startswith("meas_")]].copy()
    df.loc[700, "meas_acc_B_x"] = 1e300
    df.loc[900, "meas_omega_2"] = 1e200
    p = tmp_path / "flight.csv"
    df.to_csv(p, index=False)
    res = estimate_log(p, vehicle="seed", observer=o.result.info["observer_config"], figures=False)
    off = res.log
    assert res.metrics["dropped_samples"]["acc"] == 1 and res.metrics["dropped_samples"]["omega"] == 1
    t = off.t.to_numpy()
    flag = off.det_chi2_flag.to_numpy()
    onset = o.result.info["contact_onsets"][0]
    assert flag[(t >= onset) & (t < onset + 0.1)].any()
    est = off[["est_f_ext_W_x", "est_f_ext_W_y", "est_f_ext_W_z"]].to_numpy()
    assert np.abs(est).max() < 10.0
    assert (flag == on.det_chi2_flag.to_numpy()).mean() > 0.99


def test_csv_with_nan_cells_coasts_over_them(tmp_path):
    """A simulated impulse-contact run exported as CSV with empty cells: one accelerometer sample, and
    every column but t over 0.3 s (a logger dropout) well before the contact. ``estimate`` keeps the
    rows (the default ``coast``): the dropped samples are counted per channel exactly, the estimate is
    invalid over the gap only, the contact is detected at its onset and the flags agree with the
    clean export's on 99 % of the samples; ``raise`` refuses the log, ``drop`` drops whole rows."""
    from aerowrench.errors import LogError
    from aerowrench.experiments.runner import run_scenario

    o = run_scenario("exp6_impulse_hover", None)
    on = o.result.log
    df = on[[c for c in on.columns if c == "t" or c.startswith("meas_")]].copy()
    meas = [c for c in df.columns if c.startswith("meas_") and not c.startswith("meas_power")]
    t = df.t.to_numpy()
    onset = o.result.info["contact_onsets"][0]
    i0 = int(np.searchsorted(t, onset - 2.0))
    df.loc[i0 - 50, "meas_acc_B_y"] = np.nan
    df.loc[i0:i0 + 29, meas] = np.nan  # 30 samples at 100 Hz
    p = tmp_path / "flight.csv"
    df.to_csv(p, index=False)
    cfg = o.result.info["observer_config"]
    res = estimate_log(p, vehicle="seed", observer=cfg, figures=False)
    d = res.metrics["dropped_samples"]
    assert d["acc"] == 31 and d["gyro"] == d["omega"] == d["pos"] == d["vel"] == d["att"] == 30
    assert any("coasts" in w for w in res.metrics["warnings"])
    off = res.log
    valid = off.est_valid.to_numpy()
    assert not valid[i0 + 10:i0 + 30].any() and valid[i0 + 30 + int(2.0 / cfg.gains.k_f[0] / 0.01):].all()
    flag = off.det_chi2_flag.to_numpy()
    assert flag[(t >= onset) & (t < onset + 0.1)].any()
    assert not flag[t < onset - 0.1].any()
    assert (flag == on.det_chi2_flag.to_numpy()).mean() > 0.99
    with pytest.raises(LogError, match="--nan-policy"):
        estimate_log(p, vehicle="seed", observer=cfg, figures=False, nan_policy="raise")
    dropped = estimate_log(p, vehicle="seed", observer=cfg, figures=False, nan_policy="drop")
    assert dropped.metrics["samples"] == len(df) - 31


def test_gyro_dropout_during_a_pushing_contact_keeps_the_attitude():
    """A 2 N push at an arm tip (0.5 N·m) and the gyro out for 0.5 s during it: the controller takes the
    body rates from the attitude's change (a held rate leaves it no damping: 34 m off and 23 rad/s
    that way), so the vehicle stays within 0.25 m (0.21 m measured; 0.12 m without the dropout), its
    rates within 2 rad/s (1.6 measured; 0.9 without)."""
    push = PointForce((0.0, -2.0, 0.0), (0.0, 0.25, 0.0), Box(2.0, 5.0), kind="contact")
    cfg = SimConfig(duration=7.0, observer=ObserverConfig(k_f=K), controller_gains=GAINS,
                    sensors=REALISTIC, seed=1, faults=(SensorFault("gyro", "dropout", 3.0, 0.5),))
    L = simulate(SEED, Hover((0.0, 0.0, -1.0)), [push], cfg).log
    e = np.linalg.norm(L[["true_p_W_x", "true_p_W_y", "true_p_W_z"]].to_numpy() - [0.0, 0.0, -1.0], axis=1)
    w = np.linalg.norm(L[["true_w_B_x", "true_w_B_y", "true_w_B_z"]].to_numpy(), axis=1)
    t = L.t.to_numpy()
    assert e.max() < 0.25
    assert w[(t > 3.0) & (t < 3.6)].max() < 2.0


def test_stuck_imu_is_dropped_only_where_the_sensor_is_noisy():
    """A stuck gyro under a 0.5 N·m push is dropped after 0.05 s and the attitude's change stands in
    for it (the vehicle within 0.25 m; 0.16 m measured, 5 m off when the stuck rates were flown); the
    same rule leaves a noise-free sensor alone (in a still hover a perfect accelerometer repeats its
    reading: 235 of 600 samples were dropped when the rule followed the detectors' noise figures) and
    is off with ``max_stuck = 0`` (or None)."""
    from aerowrench.sensors import PERFECT

    push = PointForce((0.0, -2.0, 0.0), (0.0, 0.25, 0.0), Box(2.0, 5.0), kind="contact")
    fault = (SensorFault("gyro", "stuck", 3.0, 0.5),)

    def run(sensors, **validity):
        cfg = SimConfig(duration=6.0, observer=ObserverConfig(k_f=K, validity=validity),
                        controller_gains=GAINS, sensors=sensors, seed=1, faults=fault)
        return simulate(SEED, Hover((0.0, 0.0, -1.0)), [push], cfg)

    r = run(REALISTIC)
    p = r.log[["true_p_W_x", "true_p_W_y", "true_p_W_z"]].to_numpy()
    assert r.metrics["dropped_samples"]["gyro"] == STUCK_IMU_DROPS
    assert np.linalg.norm(p - [0.0, 0.0, -1.0], axis=1).max() < 0.25
    assert run(REALISTIC, max_stuck=0.0).metrics["dropped_samples"]["gyro"] == 0
    assert run(REALISTIC, max_stuck=None).metrics["dropped_samples"]["gyro"] == 0
    calm = SimConfig(duration=6.0, observer=ObserverConfig(k_f=K), controller_gains=GAINS, sensors=PERFECT)
    assert sum(simulate(SEED, Hover((0.0, 0.0, -1.0)), [], calm).metrics["dropped_samples"].values()) == 0
