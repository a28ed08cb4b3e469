"""The drag scale held while the vehicle hovers, and the inflow term's uncertainty (``adapt_drag``).

In steady wind the airspeed changes only where the ground velocity does: hovering, the force fixes
the product of the drag scale and the airspeed, so the filter holds the scale (a Schmidt update,
Joseph form) below ``adapt_drag_ground_speed`` (0.5 m/s). With ``adapt_drag_inflow_sigma`` the
thrust's dependence on the inflow (``k_inflow``) is taken as uncertain: an eighth entry of the
state, a consider parameter never updated, whose uncertainty enters the innovations, so that a
thrust change with the airspeed is not taken for a wind speed (and a drag scale) on the circle.
"""

from __future__ import annotations

import numpy as np
import pytest

from aerowrench.experiments.runner import scenario_run
from aerowrench.experiments.scenarios import MismatchSpec, find_scenario, load_scenario
from aerowrench.observer import Observer, ObserverConfig
from aerowrench.sim import simulate
from aerowrench.vehicle import get_preset

SEED = get_preset("seed")


def _manoeuvre(seed: int, duration: float | None = None, mismatch: dict | None = None, **wind_estimation):
    """``steady_wind_manoeuvre`` flown compiled (``duration`` s of it), with ``wind_estimation`` set."""
    sc = load_scenario(find_scenario("steady_wind_manoeuvre"))
    upd = {"mismatch": MismatchSpec(**(mismatch or {})),
           "wind_estimation": sc.wind_estimation.model_copy(update=wind_estimation)}
    if duration is not None:
        upd["sim"] = sc.sim.model_copy(update={"duration": duration, "wind_metrics_from": 0.0})
    sc, run = scenario_run(sc.model_copy(update=upd), seed=seed)
    res = simulate(**run, compiled=True)
    assert res.info.get("compiled"), res.info.get("compiled_reason")
    return res


def _arrays(log) -> dict:
    def cols(base, comps):
        return np.array(log[[f"{base}_{c}" for c in comps]].to_numpy(float))

    n = SEED.n_rotors
    t = log.t.to_numpy(float).copy()
    return {"t": t, "dt": np.diff(t, prepend=t[0] - (t[1] - t[0])), "acc_B": cols("meas_acc_B", "xyz"),
            "gyro_B": cols("meas_gyro_B", "xyz"), "omega": cols("meas_omega", [str(i) for i in range(n)]),
            "p_W": cols("meas_p_W", "xyz"), "v_W": cols("meas_v_W", "xyz"), "q_WB": cols("meas_q_WB", "wxyz"),
            "power": cols("meas_power", [str(i) for i in range(n)])}


def _observer(**wind) -> Observer:
    cfg = ObserverConfig(k_f=5.0, noise="realistic", calibration_runs=8,
                         wind={"model": "seed", "method": "fusion", "arm_time": 0.5, "adapt": True,
                               "adapt_drag": True, **wind})
    return Observer(cfg, SEED, dt=0.01)


@pytest.mark.parametrize("inflow_sigma", [0.0, 0.2])
def test_compiled_equals_step_with_the_drag_hold_and_the_inflow_state(inflow_sigma):
    """The first 3 s of the circle (ground speed 0 to 2 m/s: the scale held, then learning), inflow
    ×1.3, the wind of seed 1002, replayed: the compiled and the readable observer agree to 1e-9 on
    every column and on the state (seven entries, eight with the inflow term's uncertainty: its
    entry stays 0)."""
    a = _arrays(_manoeuvre(1002, duration=3.0, mismatch={"inflow_scale": 1.3}).log)
    speed = np.hypot(a["v_W"][:, 0], a["v_W"][:, 1])
    assert (speed[a["t"] > 0.5] < 1.0).any() and (speed > 1.0).any()  # both sides of the hold
    kw = dict(adapt_drag_airspeed=1.0, adapt_drag_ground_speed=1.0, adapt_drag_inflow_sigma=inflow_sigma)
    obs_a, obs_b = _observer(**kw), _observer(**kw)
    ref = obs_a.run(a, compiled=False)
    got = obs_b.run(a)
    for c in ref:
        np.testing.assert_allclose(np.asarray(got[c], float), np.asarray(ref[c], float), rtol=0, atol=1e-9,
                                   err_msg=c)
    WX, WP = obs_b._kernel_state()["WX"], obs_b._kernel_state()["WP"]
    assert WX.shape == ((8,) if inflow_sigma else (7,))
    np.testing.assert_allclose(obs_a.state.wind.x, WX, rtol=0, atol=1e-9)
    np.testing.assert_allclose(obs_a.state.wind.P, WP, rtol=0, atol=1e-9)
    assert abs(WX[5]) > 1e-3  # the drag scale learnt on the circle
    if inflow_sigma:
        assert WX[7] == 0.0 and WP[7, 7] == pytest.approx(inflow_sigma**2, rel=1e-12)


def test_hovering_the_drag_scale_is_held():
    """The circle's start, while its ground speed is under 1 m/s (the wind of seed 1002; the hold at
    1 m/s), learning from 0.5 s on: the drag scale does not move at all; the force-balance gain
    learns."""
    a = _arrays(_manoeuvre(1002, duration=3.0).log)
    hover = np.hypot(a["v_W"][:, 0], a["v_W"][:, 1]) < 1.0
    cut = int(np.argmax(~hover))  # the samples before the circle's speed passes 1 m/s
    obs = _observer(adapt_drag_airspeed=1.0, adapt_drag_ground_speed=1.0)
    obs.run({k: v[:cut] for k, v in a.items()})
    x = obs._kernel_state()["WX"]
    assert x[5] == 0.0 and abs(x[3]) > 0.0  # held exactly; the force-balance gain learns


def test_an_inflow_error_is_not_taken_for_drag_with_its_uncertainty():
    """Inflow ×1.3 (the plant's inflow term 30 % stronger than the model's), the wind of seed 1002: wind
    speed RMSE over the hover after the circle. Measured: 0.044 m/s with the inflow term's
    uncertainty (``adapt_drag_inflow_sigma = 0.2``), 3.76 m/s without (its thrust change taken for an
    airspeed, and the drag scale learnt to match). Tolerances: 0.044 ± 0.03 m/s; without, > 2 m/s."""
    mm = {"inflow_scale": 1.3}
    with_sigma = _manoeuvre(1002, mismatch=mm, adapt_drag_inflow_sigma=0.2).metrics["wind_speed_rmse_m_s"]
    without = _manoeuvre(1002, mismatch=mm).metrics["wind_speed_rmse_m_s"]
    assert with_sigma == pytest.approx(0.044, abs=0.03)
    assert without > 2.0
