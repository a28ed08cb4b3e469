"""Online wind estimation, discrimination and contact detection in wind.

The estimator's aerodynamic model is the one fitted in the virtual wind tunnel
(aerowrench/aero/models/seed.aero.npz, from `aerowrench wind-tunnel` + `aerowrench fit-aero`), never
the plant's.
"""

import dataclasses
import math

import numpy as np
import pytest

from aerowrench.aero.model import INFLOW_NEWTON, EstimatorAeroModel
from aerowrench.estimation.wind import WindEstimatorParams, model_eval
from aerowrench.experiments.runner import run_scenario
from aerowrench.experiments.scenarios import models_dir
from aerowrench.experiments.wind_table import steady_wind_table, summarise

MODEL = EstimatorAeroModel.load(models_dir() / "seed.aero.npz")


def numpy_model(model: EstimatorAeroModel, omega, v_r_B):
    """The estimator's model transcribed in numpy, vectorised (the reference of the compiled kernel).

    Every rotor at the airspeed of the CoM: ``T = max(0, k_f ϖ² - k_λ ϖ (V_c + v_i - v_h0))``, ``v_i``
    from Glauert's equation at that thrust by INFLOW_NEWTON Newton steps from the hover value; rotor
    drag ``-|ϖ| diag(d_xy, d_xy, d_z) v`` and the thrust change at the hubs, body drag at the CoM;
    ``P_el = P_idle + T (v_i + V_c)/η``. Returns f_B, m_B (..., 3), P_el (..., n), T, v_h0, v_i (..., n).
    """
    w = np.abs(np.asarray(omega, dtype=float))
    v = np.asarray(v_r_B, dtype=float)
    c = 1.0 / (2.0 * model.rho * model.rotor_area)
    T0 = model.k_f * w * w
    vh0 = np.sqrt(T0 * c)
    Vc = -v[..., 2][..., None]
    V2 = (v[..., 0] ** 2 + v[..., 1] ** 2)[..., None]
    a = model.k_inflow * w
    c0 = T0 + a * (vh0 - Vc)
    vi = vh0.copy()
    for _ in range(INFLOW_NEWTON):
        u = Vc + vi
        S = np.sqrt(V2 + u * u)
        T = c0 - a * vi
        pos = T > 0.0
        g = vi * S - np.where(pos, T, 0.0) * c
        dg = S + vi * u / np.maximum(S, 1e-12) + np.where(pos, a * c, 0.0)
        vi = np.maximum(vi - g / np.maximum(dg, 1e-12), 0.0)
    T = np.maximum(c0 - a * vi, 0.0)
    A = np.array([model.d_xy, model.d_xy, model.d_z])
    f_i = -w[..., None] * A * v[..., None, :]  # (..., n, 3)
    f_i[..., 2] -= T - T0
    r = np.asarray(model.rotor_positions, dtype=float)
    f = f_i.sum(-2) - 0.5 * model.rho * model.cd_area * np.linalg.norm(v, axis=-1, keepdims=True) * v
    m = np.cross(r, f_i).sum(-2)
    return f, m, model.p_idle + T * (vi + Vc) / model.eta, T, vh0, vi


def test_compiled_model_matches_numpy_model():
    """The one implementation of the estimator's model (aerowrench.kernels.est_model), per sample in the
    filter (model_eval) and along samples in EstimatorAeroModel, against its numpy transcription."""
    rng = np.random.default_rng(0)
    W = rng.uniform(300, 700, (50, 4))
    V = rng.normal(0, 5, (50, 3))
    fr, mr, Pr, Tr, vhr, vir = numpy_model(MODEL, W, V)
    for k in range(50):
        f, m, P = model_eval(MODEL, W[k], V[k])
        np.testing.assert_allclose(f, fr[k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(m, mr[k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(P, Pr[k], rtol=1e-12)
    f, m = MODEL.wrench_B(W, V)
    np.testing.assert_allclose(f, fr, rtol=0, atol=1e-12)
    np.testing.assert_allclose(m, mr, rtol=0, atol=1e-12)
    np.testing.assert_allclose(MODEL.force_B(W, V), fr, rtol=0, atol=1e-12)
    np.testing.assert_allclose(MODEL.power_el(W, V), Pr, rtol=1e-12)
    np.testing.assert_allclose(MODEL.aero_power(W, V), Tr * (vir - V[:, 2:3]), rtol=1e-12)
    T, vh0, vi, V_c = MODEL.rotor_inflow(W, V)
    for got, ref in ((T, Tr), (vh0, vhr), (vi, vir), (V_c, -V[:, 2])):
        np.testing.assert_allclose(got, ref, rtol=1e-12)
    np.testing.assert_array_equal(MODEL.thrust(W, V), T)
    # broadcasting: one airspeed for every sample, one sample, and a fitting override of k_inflow
    np.testing.assert_allclose(MODEL.wrench_B(W, V[0])[0], numpy_model(MODEL, W, V[0])[0], rtol=0, atol=1e-12)
    assert MODEL.power_el(W[0], V[0]).shape == (4,) and MODEL.force_B(W[0], V[0]).shape == (3,)
    other = dataclasses.replace(MODEL, k_inflow=2.0 * MODEL.k_inflow)
    np.testing.assert_allclose(MODEL.rotor_inflow(W, V, k_inflow=other.k_inflow)[0],
                               numpy_model(other, W, V)[3], rtol=1e-12)


def test_power_does_not_observe_horizontal_direction():
    """SPEC §6: with parallel rotors and w = 0, powers depend on |V_xy| only."""
    w = np.full(4, 470.0)
    for ang in np.linspace(0, 2 * np.pi, 7):
        v = 4.0 * np.array([np.cos(ang), np.sin(ang), 0.0])
        np.testing.assert_allclose(model_eval(MODEL, w, v)[2], model_eval(MODEL, w, [4.0, 0, 0])[2],
                                   rtol=1e-12)


def test_params_validated():
    with pytest.raises(ValueError, match="method"):
        WindEstimatorParams(method="psychic")
    with pytest.raises(ValueError, match="q_wind"):
        WindEstimatorParams(q_wind=-1.0)


@pytest.fixture(scope="module")
def push5():
    return run_scenario("wind_push_5ms", None, figures=False)


def test_wind_5ms_push_2N(push5):
    """Wind 5 m/s + 2 N push for 5 s: wind moves <= 0.5 m/s, contact force RMSE <= 0.25 N, <= 0.1 s."""
    m = push5.result.metrics
    assert m["wind_shift_during_contact_m_s"] <= 0.5
    assert m["contact_force_rmse_N"] <= 0.25
    assert m["contact_detection_latency_s"] <= 0.1
    assert m["contact_false_alarm_events"] == 0 and not m["contact_detected_before_onset"]
    assert m["wind_rmse_m_s"] <= 0.5


def test_calm_push_reports_no_wind():
    """The same push with no wind: reported wind <= 0.3 m/s while pushed (a peer reports 1.6 m/s)."""
    o = run_scenario("calm_push", None, figures=False)
    L = o.result.log
    during = L[L.true_contact]
    w = np.linalg.norm(during[["est_wind_W_x", "est_wind_W_y", "est_wind_W_z"]].to_numpy(), axis=1)
    assert w.max() <= 0.3, f"max reported wind {w.max():.3f} m/s"
    assert o.result.metrics["contact_detection_latency_s"] <= 0.1


def test_push_through_com_in_wind_detected():
    """A push through the CoM (no torque) in 5 m/s wind: detected within 0.2 s (force-side test)."""
    o = run_scenario("wind_push_com", None, figures=False)
    L = o.result.log
    assert np.abs(L[L.true_contact][["true_m_contact_B_x", "true_m_contact_B_y",
                                     "true_m_contact_B_z"]].to_numpy()).max() < 1e-12
    assert o.result.metrics["contact_detection_latency_s"] <= 0.2


def test_steady_wind_accuracy_fusion_and_force():
    """Steady wind 0-10 m/s, 4 directions, 6 s runs (the docs' requirement: speed RMSE <= 0.5 m/s,
    direction <= 15° above 2 m/s).

    Measured: speed RMSE 0.089 m/s (fusion and force alike), vector RMSE 0.096 m/s, direction at most
    0.68°, no false alarm; the tolerances are about 1.7× that.
    """
    rows = steady_wind_table(methods=("fusion", "force"), speeds=(0.0, 3.0, 6.0, 10.0), directions=4,
                             duration=6.0)
    summary = summarise(rows)
    assert {s["method"] for s in summary} == {"fusion", "force"}
    for s in summary:
        assert s["cases"] == 16, s
        assert s["speed_rmse_m_s"] <= 0.15, s
        assert s["vector_rmse_m_s"] <= 0.16, s
        assert s["direction_max_deg"] <= 1.2, s
        assert s["false_alarm_cases"] == 0, s


def test_turbulence_no_false_alarm_and_wind_tracked():
    """Contact-free moderate Dryden turbulence (5 m/s mean), 60 s: no false contact, wind RMSE <= 0.5."""
    o = run_scenario("dryden_hover", None, figures=False)
    m = o.result.metrics
    assert m["contact_false_alarm_events"] == 0 and not o.result.log.det_contact_flag.any()
    assert m["wind_rmse_m_s"] <= 0.5


def test_small_sweep_detects_every_contact_of_1N_or_more(tmp_path):
    """Six seeded runs (contacts 0.56-3.25 N in light turbulence): every contact detected at its first
    sample and held to its end, released promptly, and the false flags the detector does raise.

    Measured (seeds 1000-1005): latency 0 s for all six contacts (the 0.56 N one included); release
    times 0.17, 1.22, 0.22, 0.16, 0.18, 1.13 s (the two slow ones after the largest contacts, whose
    end leaves the vehicle recovering at 4-5 m/s with its rotors saturating: the manoeuvre's torque
    remainder keeps the flag up); no false stretch farther than 0.5 s from a contact; 2.26 s flagged
    outside the contacts in all (those recoveries); none latched. Tolerances: latency <= 0.1 s (the
    requirement), four releases <= 0.3 s and all <= 1.5 s, at most one false stretch, 3.5 s flagged
    outside contacts in all.
    """
    from aerowrench.experiments.scenarios import find_scenario, load_scenario
    from aerowrench.experiments.sweep import run_sweep

    res = run_sweep("sweep_contact_turbulence", 6, tmp_path, workers=2)
    sc = load_scenario(find_scenario("sweep_contact_turbulence"))
    mags = []
    for r in res.runs:
        mag = float(np.linalg.norm(sc.with_seed(r["seed"]).build_disturbances()[0].vector))
        mags.append(mag)
        lat = r["latencies"]["contact"]
        assert len(lat) == 1 and lat[0] <= 0.1, (r["seed"], mag, lat)
        user = r["user"]["contact"]
        assert len(user["release_s"]) == 1 and user["release_s"][0] <= 1.5, (r["seed"], user)
        assert not user["latched"], (r["seed"], user)
    assert sum(m >= 1.0 for m in mags) == 5 and min(mags) == pytest.approx(0.56, abs=0.01)
    users = [r["user"]["contact"] for r in res.runs]
    assert sum(u["release_s"][0] <= 0.3 for u in users) >= 4
    assert sum(u["false_stretches"] for u in users) <= 1
    assert sum(u["false_flag_s"] for u in users) <= 3.5
    d = res.summary["detectors"]["contact"]
    assert d["contacts"] == 6 and d["detected_within_window"] == 6
    assert math.isfinite(res.summary["contact_free_hours"]) and res.summary["contact_free_hours"] > 0


# ----------------------------------------------------------------- start-up and release rules
def _wind_hover(wind, dist=(), duration=6.0, seed=4, **wind_kw):
    from aerowrench.control import ControllerGains
    from aerowrench.control.trajectories import Hover
    from aerowrench.observer import ObserverConfig
    from aerowrench.sensors import REALISTIC
    from aerowrench.sim import SimConfig, simulate
    from aerowrench.vehicle import get_preset

    gains = ControllerGains(kp=(4.0, 4.0, 4.0), kv=(5.0, 5.0, 8.0), kR=(400.0, 400.0, 100.0),
                            kw=(40.0, 40.0, 20.0))
    cfg = SimConfig(duration=duration, observer=ObserverConfig(k_f=5.0, wind={"model": "seed", **wind_kw}),
                    controller_gains=gains, sensors=REALISTIC, seed=seed)
    return simulate(get_preset("seed"), Hover((0.0, 0.0, -1.0)), list(dist), cfg, wind=wind).log


def test_strong_wind_from_the_start_is_acquired_not_taken_for_contact():
    """12 m/s of steady wind from t = 0, the filter starting from calm air: the force is not gated
    while the filter converges (before arm_time), so the wind is acquired -- error 0.20 m/s at the
    1.5 s arm time, at most 0.43 m/s afterwards (measured) -- and nothing is flagged. Gating from the
    start, the 12 m/s error itself was taken for a contact: 16.7 m/s of error and a flag latched
    from 1.5 s to the end."""
    from aerowrench.aero.wind import ConstantWind

    L = _wind_hover(ConstantWind(12.0, 4.0))
    t = L.t.to_numpy()
    err = np.linalg.norm(L[["est_wind_W_x", "est_wind_W_y", "est_wind_W_z"]].to_numpy()
                         - L[["true_wind_W_x", "true_wind_W_y", "true_wind_W_z"]].to_numpy(), axis=1)
    assert err[np.searchsorted(t, 1.5)] < 0.3
    assert err[t > 3.0].max() < 0.6
    assert not L.det_contact_flag.any()


@pytest.mark.parametrize("track", [None, False], ids=["tracked", "held"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_contact_flag_drops_promptly_although_the_wind_changed_during_the_contact(seed, track):
    """A 2 N push (4-7 s) while the wind rises from 8 to 10 m/s (5-6 s). Held during the contact
    (``track_during_contact = false``) the wind stays at 8 m/s; tracked (the default) it follows the
    force less the known contact, to 9.6 m/s at the push's end (the known contact ``c_W`` moved by
    0.1 N meanwhile). Either way the stale wind would keep the remainder up when the push ends.
    The release rule sees the step drop of the external force (here of the contact estimate
    itself), restarts the contact estimate and re-acquires the wind: the flag is down 0.13-0.15 s
    after the push ends (measured, both rules), against 0.40-0.42 s without the rule (the remainder
    decaying below the threshold; 0.50-0.53 s before the hubs' velocities were in the model's
    torque; tracked, the force test takes a force the wind alone explains
    as no contact: with only the known contact taken out it kept the flag up past the run's end,
    1.5 s). With
    seeds 1 and 3 the roll torque of the manoeuvre after the push still shows as the detectors
    re-arm (two samples): within the sweeps' 0.5 s settle margin, so no stretch counts as false
    beyond it."""
    from aerowrench.aero.wind import WindSteps
    from aerowrench.plant.disturbances import Box, PointForce

    ts = np.r_[0.0, np.linspace(5.0, 6.0, 11)]
    wind = WindSteps(ts, [[8.0, 0.0, 0.0]] + [[8.0 + 0.2 * k, 0.0, 0.0] for k in range(11)])
    push = PointForce((0.0, 2.0, 0.0), (0.0, 0.0, 0.0), Box(4.0, 7.0), kind="contact")
    out = {}
    for frac in (0.5, 0.999999):  # the default, and the rule as good as off
        L = _wind_hover(wind, [push], duration=8.5, seed=seed, release_fraction=frac,
                        track_during_contact=track)
        t, f = L.t.to_numpy(), L.det_contact_flag.to_numpy()
        assert f[(t > 4.1) & (t < 7.0)].all(), "held through the contact"
        assert not f[t < 4.0].any()
        down = np.flatnonzero(~f & (t >= 7.0))
        assert len(down), f"release_fraction {frac}: the flag never dropped"
        out[frac] = t[down[0]] - 7.0  # the first sample down
        if frac == 0.5:
            assert not f[t >= 7.5].any()
    assert out[0.5] == pytest.approx(0.14, abs=0.02)
    assert out[0.999999] == pytest.approx(0.41, abs=0.03)
