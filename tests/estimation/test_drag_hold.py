"""The drag scales and the inflow gain (``adapt_drag``): held while the vehicle hovers, learnt on a
manoeuvre by the identifying filter.

In steady wind the airspeed changes only where the ground velocity does: hovering, the force fixes
the product of a drag scale and the airspeed, so the scales are held (a Schmidt update, Joseph
form) below ``adapt_drag_ground_speed`` (0.5 m/s). On the manoeuvre an identifying filter, its wind
taken as steady over the learning window, learns the rotor and body drag scales and the inflow
gain; the wind filter takes them and holds them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from aerowrench.experiments.runner import scenario_run
from aerowrench.experiments.scenarios import MismatchSpec, find_scenario, load_scenario
from aerowrench.kernels import OBS_STATE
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


@pytest.mark.parametrize("window", [math.inf, 1.0])
def test_compiled_equals_step_with_the_identifying_filter(window):
    """The first 3 s of the circle (ground speed 0 to 2 m/s: the scales held, then learning), inflow
    ×1.3, the wind of seed 1002, replayed: the compiled and the readable observer agree to 1e-9 on
    every column and on both filters' states (nine entries each), with the learning window open
    throughout and ending after 1 s of learning (the scales then held where they were)."""
    a = _arrays(_manoeuvre(1002, duration=3.0, mismatch={"inflow_scale": 1.3}).log)
    speed = np.hypot(a["v_W"][:, 0], a["v_W"][:, 1])
    assert (speed[a["t"] > 0.5] < 1.0).any() and (speed > 1.0).any()  # both sides of the hold
    kw = dict(adapt_drag_airspeed=1.0, adapt_drag_ground_speed=1.0, adapt_drag_window=window)
    obs_a, obs_b = _observer(**kw), _observer(**kw)
    ref = obs_a.run(a, compiled=False)
    got = obs_b.run(a)
    for c in ref:
        np.testing.assert_allclose(np.asarray(got[c], float), np.asarray(ref[c], float), rtol=0, atol=1e-9,
                                   err_msg=c)
    ks = obs_b._kernel_state()
    WX, WP = ks["WX"], ks["WP"]
    ws = obs_a.state.wind
    assert WX.shape == (18,) and WP.shape == (18, 9)
    np.testing.assert_allclose(np.concatenate([ws.x, ws.xs]), WX, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.vstack([ws.P, ws.Ps]), WP, rtol=0, atol=1e-9)
    assert ks["S"][OBS_STATE["drag_time"]] == pytest.approx(ws.drag_time, abs=1e-12)
    # the scales and the inflow gain learnt on the circle, and taken by the wind filter
    assert all(abs(WX[j]) > 1e-3 for j in (5, 7, 8))
    np.testing.assert_array_equal(WX[[5, 7, 8]], WX[[14, 16, 17]])
    if window == math.inf:
        assert 1.0 < ws.drag_time < 2.6
    else:  # learnt for 1 s (to a sample), then held
        assert ws.drag_time == pytest.approx(1.0, abs=0.011)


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


def test_an_inflow_error_is_learnt_not_taken_for_drag():
    """Inflow ×1.3 (the plant's inflow term 30 % stronger than the model's), the wind of seed 1002
    (7.2 m/s): wind error over the hover after the circle. Measured, speed / vector RMSE: 0.059 /
    0.099 m/s with the inflow gain learnt (the default), 0.043 / 0.481 m/s with it taken as known
    (``adapt_sigma0_inflow = 0``: the thrust's change with the airspeed is taken for a vertical wind
    and drag). With one drag scale for both drags and the inflow known, before the identifying
    filter, the speed was 3.76 m/s off. Tolerances: learnt within 0.09 / 0.13 m/s; known, a vector
    error over 0.35 m/s."""
    mm = {"inflow_scale": 1.3}
    learnt = _manoeuvre(1002, mismatch=mm).metrics
    known = _manoeuvre(1002, mismatch=mm, adapt_sigma0_inflow=0.0).metrics
    assert learnt["wind_speed_rmse_m_s"] <= 0.09 and learnt["wind_rmse_m_s"] <= 0.13
    assert known["wind_rmse_m_s"] > 0.35
