"""Online adaptation of the estimator's model (``[wind] adapt``): the learnt gains against the plant's
perturbation, measured on simulated flights of a plant perturbed against the observer's model.

Each flight is flown once (the observer in the loop keeps the nominal model, as a real vehicle's
logged flight would be), then its measurements are replayed through observers with and without
adaptation: the force-balance gain must converge to ``m_model / m_true`` (a mass error), the power
gain to ``1 / motor efficiency``, and the phantom vertical wind that the error makes without
adaptation must go.
"""

from __future__ import annotations

import numpy as np
import pytest

from aerowrench.experiments.runner import run_scenario
from aerowrench.experiments.scenarios import load_scenario
from aerowrench.observer import Observer, ObserverConfig
from aerowrench.vehicle import get_preset

SEED = get_preset("seed")
FLIGHT = """
name = "adapt"
[sim]
duration = 10.0
estimator = "momentum"
k_f = 5.0
[trajectory]
type = "hover"
position = [0.0, 0.0, -1.0]
[wind]
type = "constant"
speed = 0.0
[wind_estimation]
method = "fusion"
[mismatch]
"""

_COV: dict = {}


def _flight(tmp_path, mismatch: str, name: str, text: str = FLIGHT):
    p = tmp_path / f"{name}.toml"
    p.write_text(text + mismatch + "\n")
    log = run_scenario(load_scenario(p), None, figures=False).result.log
    n = SEED.n_rotors

    def cols(base, comps):
        return np.array(log[[f"{base}_{c}" for c in comps]].to_numpy(float))

    t = log.t.to_numpy(float)
    return {"t": t, "dt": np.diff(t, prepend=t[0] - (t[1] - t[0])), "acc_B": cols("meas_acc_B", "xyz"),
            "gyro_B": cols("meas_gyro_B", "xyz"), "omega": cols("meas_omega", [str(i) for i in range(n)]),
            "p_W": cols("meas_p_W", "xyz"), "v_W": cols("meas_v_W", "xyz"),
            "q_WB": cols("meas_q_WB", "wxyz"), "power": cols("meas_power", [str(i) for i in range(n)]),
            "contact": log.true_contact.to_numpy(bool), "wind": cols("true_wind_W", "xyz")}


def _replay(a, adapt: bool, **kw):
    cfg = ObserverConfig(k_f=5.0, noise="realistic", calibration_runs=8,
                         wind={"model": "seed", "adapt": adapt, **kw})
    obs = Observer(cfg, SEED, dt=0.01, noise_covariance=_COV.get("c"))
    _COV.setdefault("c", obs.noise_covariance)
    out = obs.run({k: v for k, v in a.items() if k not in ("contact", "wind")})
    return obs, out


@pytest.fixture(scope="module")
def heavy(tmp_path_factory):
    return _flight(tmp_path_factory.mktemp("heavy"), "mass_scale = 1.1", "heavy")


@pytest.fixture(scope="module")
def inefficient(tmp_path_factory):
    return _flight(tmp_path_factory.mktemp("ineff"), "motor_efficiency_scale = 0.9", "ineff")


def _gains(obs):
    """``g_T``, ``g_P``, ``s_R`` and, learning the drag (its identifying filter's state after the
    filter's), ``s_B``, ``g_λ``."""
    WX = obs._kernel_state()["WX"]
    assert WX.shape in ((7,), (18,))
    return np.exp(WX[[3, 4, 5, 7, 8]] if WX.shape == (18,) else WX[3:6])


def test_mass_error_is_learnt_as_the_force_balance_gain(heavy):
    """Mass +10 %: ``g_T`` converges to ``m_model/m_true = 1/1.1 = 0.909``; the power gain and the
    drag scale stay nominal.

    Measured: ``g_T`` 0.9053 after 10 s (0.4 % from 0.909; learning starts after the 1.5 s
    start-up), ``g_P`` 0.9998; the vertical wind over the last 5 s -0.049 m/s mean, against
    +1.23 m/s without adaptation. Tolerances: 1.5 %, 0.01, 0.1 m/s (and > 0.8 m/s without).
    """
    obs, out = _replay(heavy, adapt=True)
    gT, gP, sD = _gains(obs)
    assert gT == pytest.approx(1 / 1.1, rel=0.015)
    assert gP == pytest.approx(1.0, abs=0.01) and sD == 1.0
    late = heavy["t"] > 5.0
    assert abs(out["est_wind_W_z"][late].mean()) < 0.1
    assert not out["det_contact_flag"].any()  # the fixture's flight has no contact
    _, plain = _replay(heavy, adapt=False)
    assert plain["est_wind_W_z"][late].mean() > 0.8  # the phantom (an updraft taken for the error)


def test_motor_efficiency_error_is_learnt_as_the_power_gain(inefficient):
    """Motor efficiency ×0.9 (11 % more electrical power for the same thrust): ``g_P`` converges to
    1/0.9 = 1.111; the force-balance gain stays nominal.

    Measured: ``g_P`` 1.1106 after 10 s (0.05 %), ``g_T`` 0.996; the vertical wind over the last 5 s
    -0.041 m/s mean. Without adaptation the force holds the vertical wind (0.10 m/s) but the powers
    disagree with the model: their averaged NIS is 22.4 (2.9 adapted; 4 rotors), which is why a push
    (force gated, powers only) then moves the wind by 1.6 m/s. Tolerances: 1 %, 0.015, 0.1 m/s, NIS
    < 4 adapted and > 12 not.
    """
    obs, out = _replay(inefficient, adapt=True)
    gT, gP, _ = _gains(obs)
    assert gP == pytest.approx(1 / 0.9, rel=0.01)
    assert gT == pytest.approx(1.0, abs=0.015)
    late = inefficient["t"] > 5.0
    assert abs(out["est_wind_W_z"][late].mean()) < 0.1
    assert out["det_power_stat"][late].mean() < 4.0
    _, plain = _replay(inefficient, adapt=False)
    assert plain["det_power_stat"][late].mean() > 12.0


def test_adaptation_off_keeps_the_three_state_filter():
    cfg = ObserverConfig(k_f=5.0, noise="realistic", calibration_runs=8, wind={"model": "seed"})
    obs = Observer(cfg, SEED, dt=0.01, noise_covariance=_COV.get("c"))
    _COV.setdefault("c", obs.noise_covariance)
    assert obs._kernel_state()["WX"].shape == (3,) and obs.state.wind.x.shape == (3,)


PUSH = """
[[disturbance]]
type = "force"
kind = "contact"
vector = [0.0, -2.0, 0.0]
point = [0.0, 0.25, 0.0]
profile = [{ type = "box", start = 6.0, end = 9.0 }]
"""


@pytest.mark.parametrize("mismatch", ["mass_scale = 1.1", "motor_efficiency_scale = 0.9"])
def test_a_push_on_a_mismatched_vehicle_is_not_taken_for_wind(tmp_path, mismatch):
    """A 2 N push for 3 s in calm air on a vehicle 10 % heavier (or with 10 % less efficient motors)
    than its model: adapted, the reported wind moves little during the push and the contact force is
    right; not adapted, the wind moves by about a metre per second (the powers, alone during the
    contact, disagree with the model) and the contact force is 0.4-0.5 N off.

    Measured (adapted / not): mass +10 %: wind shift 0.097 / 1.14 m/s, contact force RMSE over the
    settled push 0.22 / 0.36 N (adapted, the contact is seen through the heavier vehicle's inertia:
    0.91 of 2 N); motor efficiency ×0.9: 0.095 / 1.78 m/s, 0.058 / 0.60 N; flag held through the
    push, down 0.12-0.15 s after it. Tolerances: 0.3 m/s and 0.25 N (the requirements: 0.3, 0.3),
    not adapted > 0.8 m/s.
    """
    a = _flight(tmp_path, mismatch + "\n" + PUSH, "push")
    c = a["contact"]
    k0 = int(np.flatnonzero(c)[0])
    f_true = np.array([0.0, -2.0, 0.0])
    figs = {}
    for adapt in (True, False):
        _, out = _replay(a, adapt)
        w = np.stack([out[f"est_wind_W_{x}"] for x in "xyz"], axis=1)
        f = np.stack([out[f"est_f_contact_W_{x}"] for x in "xyz"], axis=1)
        settled = c & (a["t"] > a["t"][k0] + 0.6)
        figs[adapt] = (float(np.linalg.norm(w[c] - w[k0 - 1], axis=1).max()),
                       float(np.sqrt(np.mean(np.sum((f[settled] - f_true) ** 2, axis=1)))),
                       bool(out["det_contact_flag"][c][5:].all()))
    shift, rmse, held = figs[True]
    assert shift <= 0.3 and rmse <= 0.25 and held, figs
    assert figs[False][0] > 0.8, figs


@pytest.mark.parametrize("field, value", [("adapt_bound", -0.1), ("adapt_vertical_window", 0.0),
                                          ("adapt_q", float("nan")), ("adapt_max_airspeed", -1.0),
                                          ("adapt_drag_window", 0.0), ("adapt_drag_window", float("nan")),
                                          ("adapt_drag_noise_factor", 0.5),
                                          ("adapt_drag_noise_factor", float("inf")),
                                          ("adapt_drag_q_factor", -0.01), ("adapt_sigma0_inflow", -0.1),
                                          ("adapt_sigma0_inflow", float("inf"))])
def test_bad_adaptation_settings_name_the_field(field, value):
    from aerowrench.errors import ParameterError
    from aerowrench.estimation.wind import WindEstimatorParams

    with pytest.raises(ParameterError, match=f"wind.{field}"):
        WindEstimatorParams(adapt=True, **{field: value})
    with pytest.raises(ValueError, match=field):  # the observer file's [wind] section says the same
        ObserverConfig(wind={"model": "seed", "adapt": True, field: value})


DRAG = """
name = "drag"
[sim]
duration = 30.0
estimator = "momentum"
k_f = 5.0
initial_position = [0.0, 0.0, -1.0]
[wind]
type = "constant"
speed = 6.0
direction_from = 0.5
[wind_estimation]
method = "fusion"
TRAJECTORY
[mismatch]
"""
HOVER = '[trajectory]\ntype = "hover"\nposition = [0.0, 0.0, -1.0]'
CIRCLE = '[trajectory]\ntype = "helix"\nradius = 2.0\nomega = 1.0\nz0 = 1.0\nclimb_rate = 0.0'


def _speed_rmse(a, out, t0=15.0):
    late = a["t"] > t0
    we = np.stack([out[f"est_wind_W_{x}"] for x in "xy"], axis=1)[late]
    err = np.linalg.norm(we, axis=1) - np.linalg.norm(a["wind"][late, :2], axis=1)
    return float(np.sqrt(np.mean(err**2)))


def test_drag_scale_is_learnt_when_the_vehicle_manoeuvres_not_in_hover(tmp_path):
    """Rotor drag ×0.7 in 6 m/s of steady wind. Circling (2 m radius at 1 rad/s: the airspeed changes
    by ±2 m/s around the circle) the drag is observable, and learnt by the identifying filter: the
    rotor drag scale to the plant's, the body drag and the inflow term left at the model's. In hover
    it is not (the force fixes the product of a scale and the drag at the airspeed): the scales are
    held while the ground speed is under ``adapt_drag_ground_speed`` (0.5 m/s), so hovering they do
    not move (before that hold a single drag scale went the wrong way: 2.94 m/s, ×1.56).

    Measured, wind speed RMSE over 15-30 s: circling, 1.18 m/s not adapted, 0.027 m/s learning the
    drag (``s_R`` 0.707, ``s_B`` 0.975, ``g_λ`` 0.994; with one scale for both drags, before the
    identifying filter, 0.084 m/s and ×0.755); hover, 1.33 m/s with the gains, 1.34 m/s with the
    drag learning on (the scales held at 1 exactly).
    Tolerances: 0.06 m/s, ``s_R`` 0.707 ± 0.03, ``s_B`` 1 ± 0.1, ``g_λ`` 1 ± 0.03 circling; hover
    the scales 1, 1.34 ± 0.15 m/s.
    """
    circ = _flight(tmp_path, "rotor_drag_scale = 0.7", "circle", DRAG.replace("TRAJECTORY", CIRCLE))
    obs, out = _replay(circ, True, adapt_drag=True)
    assert _speed_rmse(circ, out) <= 0.06
    g = _gains(obs)
    assert g[2] == pytest.approx(0.707, abs=0.03)
    assert g[3] == pytest.approx(1.0, abs=0.1) and g[4] == pytest.approx(1.0, abs=0.03)
    _, plain = _replay(circ, False)
    assert _speed_rmse(circ, plain) > 1.0
    hov = _flight(tmp_path, "rotor_drag_scale = 0.7", "hover", DRAG.replace("TRAJECTORY", HOVER))
    held, learnt = _replay(hov, True, adapt_drag=True)
    assert np.all(_gains(held)[2:] == 1.0)
    assert _speed_rmse(hov, learnt) == pytest.approx(1.34, abs=0.15)


def _power_sensitivity(a, t0=3.0, h=0.05):
    """Per rotor, mean over the samples after ``t0``: ``dP_el/d|w|`` with the wind scaled along its own
    direction (attitude, rotor speeds and ground velocity as flown), ``dP_el/dV_xy`` (the in-plane
    airspeed alone) (W/(m/s)), and the power above idle (W), on the estimator's model."""
    from aerowrench.aero.model import EstimatorAeroModel
    from aerowrench.estimation.wind import model_eval
    from aerowrench.experiments.scenarios import models_dir
    from aerowrench.rotations import quat_to_rotmat

    model = EstimatorAeroModel.load(models_dir() / "seed.aero.npz")
    d_w, d_xy, above = [], [], []
    for k in np.flatnonzero(a["t"] > t0)[::10]:
        R_WB, w_W, om = quat_to_rotmat(a["q_WB"][k]), a["wind"][k], a["omega"][k]
        u_W = w_W / np.linalg.norm(w_W)

        def P(v_r_B, om=om):
            return model_eval(model, om, v_r_B)[2]

        v_r_B = R_WB.T @ (a["v_W"][k] - w_W)
        d_w.append((P(R_WB.T @ (a["v_W"][k] - w_W - h * u_W)) - P(R_WB.T @ (a["v_W"][k] - w_W + h * u_W)))
                   / (2 * h))
        e_B = np.r_[v_r_B[:2] / np.linalg.norm(v_r_B[:2]), 0.0]
        d_xy.append((P(v_r_B + h * e_B) - P(v_r_B - h * e_B)) / (2 * h))
        above.append(P(v_r_B) - model.p_idle)
    return float(np.mean(d_w)), float(np.mean(d_xy)), float(np.mean(above))


@pytest.mark.parametrize("mismatch, dP_dw, dP_dVxy", [("", -0.0288, -0.145),
                                                      ("rotor_drag_scale = 0.7", -0.0824, -0.193)])
def test_the_powers_hardly_see_the_wind_speed_in_hover(tmp_path, mismatch, dP_dw, dP_dVxy):
    """Why the drag scale is not learnt in hover: in 6 m/s of steady wind the electrical powers
    hardly depend on the wind speed, and what they do is a power gain's worth.

    Scaling the wind along its direction at the attitude flown, each rotor's power moves by
    dP/d|w| = -0.029 W/(m/s) on the model's own plant and -0.082 W/(m/s) on rotor drag ×0.7 (tilted
    12.8° and 9.7° into the wind): the in-plane induced-power drop, -0.145 / -0.193 W/(m/s) alone,
    is mostly cancelled by the climb power of the axial flow the tilt makes. Against 0.21-0.23 W of
    power noise per sample (2 % + 0.05 W) and 9.8-10.5 W above idle, 1 % of the power gain ``g_P``
    is 3.7 / 1.2 m/s of wind: the powers could fix the airspeed, and with it the drag scale, only
    with a motor efficiency known to ~0.1-0.3 %, which no calm phase of these flights gives (the
    wind blows from t = 0). Tolerances: 15 %.
    """
    text = DRAG.replace("TRAJECTORY", HOVER).replace("duration = 30.0", "duration = 6.0")
    a = _flight(tmp_path, mismatch, "hover6", text)
    d_w, d_xy, above = _power_sensitivity(a)
    assert d_w == pytest.approx(dP_dw, rel=0.15)
    assert d_xy == pytest.approx(dP_dVxy, rel=0.15)
    assert abs(d_xy) > 2.0 * abs(d_w)  # the tilt's climb power cancels most of the in-plane drop
    assert 0.01 * above / abs(d_w) > 1.0  # 1 % of g_P is more than 1 m/s of wind
