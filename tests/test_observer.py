"""The observer: one chain for simulated and recorded flights (configuration, order, round trips)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from aerowrench.aero.wind import ConstantWind
from aerowrench.control import ControllerGains
from aerowrench.control.trajectories import Hover
from aerowrench.errors import ScenarioError
from aerowrench.estimation.wrench import estimator_update, initial_state
from aerowrench.io.offline import estimate_log
from aerowrench.observer import Observer, ObserverConfig, load_observer_config
from aerowrench.plant.disturbances import Box, PointForce
from aerowrench.sensors import REALISTIC, Measurement
from aerowrench.sim import SimConfig, simulate
from aerowrench.vehicle import get_preset

SEED = get_preset("seed")
GAINS = ControllerGains(kp=(4.0, 4.0, 4.0), kv=(5.0, 5.0, 8.0), kR=(400.0, 400.0, 100.0),
                        kw=(40.0, 40.0, 20.0))
EYE6 = np.eye(6)


def _hover_meas(t, f_ext_W=None, veh=SEED):
    """A hovering vehicle's measurement with a constant external force (perfect sensors)."""
    f_ext_W = np.zeros(3) if f_ext_W is None else f_ext_W
    n = veh.n_rotors
    om = np.full(n, veh.hover_omega)
    # the rotors hold the weight; the external force accelerates the vehicle: a = f/m
    acc = np.array([0.0, 0.0, -veh.g]) + f_ext_W / veh.mass
    return Measurement(t, acc, np.zeros(3), om, np.zeros(3), f_ext_W / veh.mass * t, np.array([1.0, 0, 0, 0]))


# ------------------------------------------------------------------------------ configuration
def test_config_from_toml_and_errors_name_the_field(tmp_path):
    p = tmp_path / "obs.toml"
    p.write_text('estimator = "momentum"\nk_f = [2.0, 2.0, 4.0]\nnoise = "realistic"\n'
                 '[wind]\nmodel = "seed"\nq_wind = 1.5\n[localisation]\nhull = "vehicle"\n')
    c = load_observer_config(p)
    assert c.estimator == "momentum" and c.gains.k_f == (2.0, 2.0, 4.0)
    assert c.wind.model == "seed" and c.wind.params(1e-3).q_wind == 1.5
    assert c.localisation.hull == "vehicle"
    # the same under an [observer] table, and written back
    q = tmp_path / "obs2.toml"
    q.write_text(c.to_toml())
    assert load_observer_config(q) == c
    for text, field in (('estimator = "kalman"', "estimator"), ("k_f = -1.0", "k_f"),
                        ("bogus = 1", "bogus"), ('noise = "loud"', "noise"),
                        ('[wind]\nmodel = "seed"\nmethod = "guess"', "wind"),
                        ('[wind]\nmodel = "seed"\nq_wind = -2.0', "q_wind"),
                        ("false_alarm_rate = 0.0", "false_alarm_rate")):
        p.write_text(text + "\n")
        with pytest.raises(ScenarioError, match=field):
            load_observer_config(p)
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ScenarioError, match="UTF-8"):
        load_observer_config(p)


def test_observer_needs_noise_figures_or_a_covariance():
    from aerowrench.errors import ParameterError

    with pytest.raises(ParameterError, match="noise"):
        Observer(ObserverConfig(), SEED)
    Observer(ObserverConfig(), SEED, noise_covariance=EYE6)
    Observer(ObserverConfig(noise="realistic"), SEED)


# ------------------------------------------------------------------------------ physics through it
@pytest.mark.parametrize("kind", ["momentum", "acceleration", "hybrid"])
def test_force_step_reaches_63_percent_at_one_over_K(kind):
    """A 1 N step through the whole observer: 63.2 % of it after 1/K (first-order filter)."""
    K = 4.0
    obs = Observer(ObserverConfig(estimator=kind, k_f=K, k_m=6.0, noise="perfect"), SEED, dt=1e-3)
    f = np.array([1.0, 0.0, 0.0])
    dt = 1e-3
    out = [obs.step(_hover_meas(k * dt, f), dt).f_ext_W[0] for k in range(int(round(1.0 / K / dt)) + 1)]
    # momentum: one sample of delay (it needs two samples of momentum)
    assert out[-1] == pytest.approx(1 - math.exp(-1), abs=0.01)


def test_observer_is_the_composition_of_its_pure_steps():
    """Without wind the observer's wrench is exactly estimator_update's, and chi2 its quadratic form.
    (The synthetic samples repeat their IMU readings exactly: the stuck-sensor test is off here.)"""
    cfg = ObserverConfig(estimator="hybrid", k_f=5.0, noise="realistic", validity={"max_stuck": None})
    obs = Observer(cfg, SEED)
    st = initial_state()
    rng = np.random.default_rng(3)
    for k in range(50):
        m = _hover_meas(0.01 * k, rng.normal(0, 0.5, 3))
        e = obs.step(m, 0.01)
        st = estimator_update("hybrid", st, m, 0.01, SEED, cfg.gains)
        np.testing.assert_array_equal(e.f_ext_W, st.f_W)
        np.testing.assert_array_equal(e.m_ext_B, st.m_B)
        x = np.concatenate([st.f_W, st.m_B])
        chi2 = dict((d.name, d) for d in e.detectors)["chi2"]
        assert chi2.stat == pytest.approx(x @ np.linalg.inv(obs.noise_covariance + np.diag(
            np.array([cfg.min_force] * 3 + [cfg.min_torque] * 3) ** 2 / chi2.threshold)) @ x, rel=1e-9)
        assert e.contact == chi2.flag
    # the row has every column the observer announces, in the log schema's names
    assert list(e.row()) == obs.columns


def test_reset_forgets_everything():
    obs = Observer(ObserverConfig(noise="realistic", wind={"model": "seed"}, localisation={}), SEED)
    ms = [_hover_meas(0.01 * k, np.array([0.0, 1.0, 0.0])) for k in range(30)]
    a = [obs.step(m, 0.01) for m in ms]
    obs.reset()
    b = [obs.step(m, 0.01) for m in ms]
    for x, y in zip(a, b, strict=True):
        assert x.row() == pytest.approx(y.row(), nan_ok=True)


# ------------------------------------------------------------------------------ round trip
def test_sim_to_csv_to_estimate_reproduces_the_online_observer(tmp_path):
    """A windy run with a contact and localisation, exported as CSV and re-estimated offline with the
    same observer file, gives the same wrench, wind, flags and contact point to 1e-9."""
    p = tmp_path / "observer.toml"
    p.write_text('estimator = "hybrid"\nk_f = 5.0\nk_m = 6.0\nnoise = "realistic"\n'
                 '[wind]\nmodel = "seed"\n[localisation]\nhull = "vehicle"\n')
    ocfg = load_observer_config(p)
    cfg = SimConfig(duration=8.0, observer=ocfg, controller_gains=GAINS, sensors=REALISTIC, seed=4)
    push = PointForce((0.0, -2.0, 0.0), (0.0, 0.25, 0.0), Box(4.0, 6.5), kind="contact")
    res = simulate(SEED, Hover((0.0, 0.0, -1.0)), [push], cfg, wind=ConstantWind(3.0, 0.5))
    on = res.log
    assert on["det_contact_flag"].any() and np.isfinite(on["est_contact_point_B_x"]).any()
    csv = tmp_path / "flight.csv"
    on[[c for c in on.columns if c == "t" or c.startswith("meas_")]].to_csv(csv, index=False)
    off = estimate_log(csv, vehicle="seed", observer=load_observer_config(p), figures=False).log
    est_cols = [c for c in on.columns if c.startswith(("est_", "det_"))]
    assert {"est_wind_W_x", "est_f_contact_W_x", "est_contact_point_B_x", "det_nis_flag"} <= set(est_cols)
    for c in est_cols:
        a, b = on[c].to_numpy(), off[c].to_numpy()
        if c.endswith("_flag"):
            assert (a == b).all(), c
        else:
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-9, err_msg=c)


def test_localisation_is_fed_the_contact_part_in_wind():
    """In 3 m/s wind the contact point of a push comes out as in calm air (the aerodynamic wrench
    is taken out before the line of action is formed)."""
    ocfg = ObserverConfig(k_f=8.0, k_m=8.0, wind={"model": "seed"}, localisation={})
    errs = {}
    for V in (0.0, 3.0):
        cfg = SimConfig(duration=7.0, observer=ocfg, controller_gains=GAINS, sensors=REALISTIC, seed=2)
        push = PointForce((0.0, -2.0, 0.0), (0.0, 0.25, 0.0), Box(4.0, 6.5), kind="contact")
        log = simulate(SEED, Hover((0.0, 0.0, -1.0)), [push], cfg, wind=ConstantWind(V, 0.5)).log
        e = log[["est_contact_point_B_x", "est_contact_point_B_y", "est_contact_point_B_z"]].to_numpy()
        tr = log[["true_contact_point_B_x", "true_contact_point_B_y", "true_contact_point_B_z"]].to_numpy()
        ok = np.isfinite(e).all(1) & np.isfinite(tr).all(1) & (log.t.to_numpy() > 4.5)
        assert ok.sum() > 100
        errs[V] = float(np.median(np.linalg.norm(e[ok] - tr[ok], axis=1)))
    print(f"median contact-point error: calm {errs[0.0] * 1e3:.1f} mm, 3 m/s {errs[3.0] * 1e3:.1f} mm")
    assert errs[3.0] <= 2.0 * max(errs[0.0], 0.005)


def test_mujoco_wall_in_wind_localises_on_the_contact_part(tmp_path):
    """The MuJoCo wall press in a 3 m/s side wind, from the shipped scenario (wind + MuJoCo + wind
    estimation + localisation): the contact point comes out within a few mm (measured 3.7 mm median,
    against 1.0 mm in calm air and 92 mm when the localiser is fed the total external wrench). The
    scenario holds the wind during the contact (``track_during_contact = false``): the press builds
    up after the flag rises, along the arm and at an airspeed the powers hardly see, and tracked the
    growth was taken for wind (wind RMSE 2.35 m/s, contact point 8.5 mm off)."""
    pytest.importorskip("mujoco")
    from aerowrench.experiments.runner import run_scenario

    calm = run_scenario("mujoco_wall_contact", None).result.metrics
    out = tmp_path / "wall_wind"
    r = subprocess.run([sys.executable, "-m", "aerowrench.cli", "run", "mujoco_wall_wind", "--out", str(out),
                        "--no-figures"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["plant"] == "mujoco" and "wind_rmse_m_s" in m
    print(f"wall contact point: calm {calm['contact_location_median_err_m'] * 1e3:.1f} mm, "
          f"3 m/s wind {m['contact_location_median_err_m'] * 1e3:.1f} mm")
    assert calm["contact_location_median_err_m"] < 0.0015
    assert m["contact_location_median_err_m"] < 0.005
    assert m["wind_rmse_m_s"] < 0.15
    assert m["contact_detection_latency_s"] <= 0.02 and m["contact_false_alarm_events"] == 0


def _meas_at_speed(t, omega, veh=SEED):
    """A level, still vehicle reading 1 g with the given rotor speeds (perfect sensors)."""
    return Measurement(t, np.array([0.0, 0.0, -veh.g]), np.zeros(3), np.asarray(omega, dtype=float),
                       np.zeros(3), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))


def test_rotor_speeds_beyond_the_model_disarm_the_detectors():
    """Rotor speeds 10 % above omega_max (a plausible reading, so not dropped, but outside the thrust
    model) while the accelerometer reads 1 g: the estimate shows the excess thrust as a large external
    force, yet every such sample is "model not valid" and saturated, and no detector fires on it;
    the same kind of excess at a speed inside the model is flagged."""
    obs = Observer(ObserverConfig(noise="perfect"), SEED, dt=0.01, noise_covariance=EYE6 * 1e-6)
    h = SEED.hover_omega
    inside = 0.9 * SEED.omega_max  # (0.9² ω_max² - h²) k_f n: several newtons inside the model
    out = []
    for k in range(400):
        om = 1.1 * SEED.omega_max if 100 <= k < 200 else (inside if 300 <= k else h)
        e = obs.step(_meas_at_speed(0.01 * k, np.full(SEED.n_rotors, om)), 0.01)
        out.append((e.contact, e.model_valid, e.saturated, float(np.linalg.norm(e.f_ext_W))))
    flags, valid, sat, f = (np.array(x) for x in zip(*out, strict=True))
    assert valid[:100].all() and not valid[100:200].any() and valid[200:].all()
    assert sat[100:200].all() and not sat[:100].any() and not sat[200:].any()
    assert f[150:200].min() > 5.0, "the estimate does see the excess thrust"
    assert not flags[:300].any()
    assert flags[300:].any(), "an excess inside the model's range is a contact"
    s = obs.stats()
    assert s["model_invalid_samples"] == 100 and s["saturated_samples"] == 100


@pytest.mark.parametrize("disarms", [None, True])
def test_a_push_that_saturates_the_rotors_is_flagged(disarms):
    """A 12 N downward push on the 0.5 kg vehicle drives the rotors to omega_max: those samples are
    flagged saturated (measured: about 110 of 400 control steps) and counted. The simulation measures
    its rotor speeds, so by default the estimate stays trusted and the push is flagged throughout;
    where saturation disarms (rotor speeds from commands) no detector fires on a saturated sample."""
    dist = [PointForce((0.0, 0.0, 12.0), (0.0, 0.0, 0.0), Box(2.0, 3.0), kind="contact")]
    ocfg = ObserverConfig(k_f=5.0, validity={"saturation_disarms": disarms})
    r = simulate(SEED, Hover((0.0, 0.0, -1.0)), dist,
                 SimConfig(duration=4.0, observer=ocfg, sensors=REALISTIC, seed=1))
    L = r.log
    sat = L.est_saturated.to_numpy()
    assert 80 <= sat.sum() <= 140
    assert r.metrics["saturated_samples"] == sat.sum()
    t = L.t.to_numpy()
    assert not sat[(t < 2.0) | (t > 3.5)].any(), "only while pushed"
    flags = L[[c for c in L if c.startswith("det_") and c.endswith("_flag")]].to_numpy()
    chi2 = L.det_chi2_flag.to_numpy()
    if disarms:
        assert not flags[sat].any()
        assert chi2[(t > 2.0) & (t < 3.0) & ~sat].any(), "detected where not saturated"
    else:
        assert chi2[(t > 2.05) & (t < 3.0)].all(), "held through the saturation"
    assert L.est_model_valid.all()
