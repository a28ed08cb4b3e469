"""A vehicle that manoeuvres learns its drag, then hovers with the right wind (``adapt_drag``).

In hover in steady wind the drag scale and the wind speed are not separable (the force fixes their
product; the powers hardly see the airspeed: ``test_the_powers_hardly_see_the_wind_speed_in_hover``).
On the circle of the shipped ``steady_wind_manoeuvre`` (2 m radius at 1 rad/s, 20 s) the airspeed
changes by ±2 m/s in a known way, the drag scale is learnt, and the hover after it reads the wind
right. Flown on the compiled path, as ``aerowrench run`` flies it.
"""

from __future__ import annotations

import pytest

from aerowrench.experiments.runner import run_scenario
from aerowrench.experiments.scenarios import MismatchSpec, find_scenario, load_scenario

SEED = 1002  # the wind: 6.1 m/s


def _hover_speed_rmse(part: str, **wind_estimation) -> float:
    """Wind speed RMSE (m/s) of ``part`` on rotor drag ×0.7, over its scored samples."""
    sc = load_scenario(find_scenario(part))
    sc = sc.model_copy(update={"mismatch": MismatchSpec(rotor_drag_scale=0.7),
                               "wind_estimation": sc.wind_estimation.model_copy(update=wind_estimation)})
    o = run_scenario(sc, None, seed=SEED, figures=False)
    assert o.result.info.get("compiled"), o.result.info.get("compiled_reason")
    return float(o.result.metrics["wind_speed_rmse_m_s"])


def test_the_drag_learnt_on_a_circle_gives_the_hover_the_right_wind():
    """Rotor drag ×0.7, 6.1 m/s of wind. Measured, wind speed RMSE over the hover (20-30 s) after the
    circle: 0.079 m/s learning the drag (the scenario as shipped; 0.053 with one drag scale learnt in
    the wind filter itself), 1.35 m/s with the gains only; hovering from the start
    (``steady_wind_random``, the same wind): 1.41 m/s with the gains, 1.41 m/s with the drag learning
    on too (the scales held while the ground speed is under 0.5 m/s: not learnt where they are not
    observable; before the hold one scale went the wrong way, 2.62 m/s).
    Tolerances: 0.079 ± 0.03 m/s; more than 1.2 / 1.2 m/s; 1.41 ± 0.15 m/s.
    """
    assert _hover_speed_rmse("steady_wind_manoeuvre") == pytest.approx(0.079, abs=0.03)
    assert _hover_speed_rmse("steady_wind_manoeuvre", adapt_drag=False) > 1.2
    assert _hover_speed_rmse("steady_wind_random", adapt=True) > 1.2
    held = _hover_speed_rmse("steady_wind_random", adapt=True, adapt_drag=True)
    assert held == pytest.approx(1.41, abs=0.15)


def _learnt(part: str, **wind_estimation):
    sc = load_scenario(find_scenario(part))
    sc = sc.model_copy(update={"mismatch": MismatchSpec(rotor_drag_scale=0.7),
                               "wind_estimation": sc.wind_estimation.model_copy(update=wind_estimation)})
    o = run_scenario(sc, None, seed=SEED, figures=False)
    return o.result.log, o.result.metrics


def test_the_log_says_what_the_model_learnt_and_from_how_much_flight():
    """``est_model_scale_*`` and ``est_drag_learnt`` (and the run's metrics) on rotor drag ×0.7, 6.1 m/s
    of wind. Measured: after the circle ``s_R`` 0.696 (the plant's 0.7), ``s_B`` 0.997, ``g_λ``
    0.981, learnt from 15.0 s of samples (the window, from 1.5 s on), held through the hover;
    hovering from the start nothing of the drag is learnt: 0 s, ``s_R`` = ``s_B`` = ``g_λ`` = 1
    exactly, while the gains take the force (``g_T`` 1.025, ``g_P`` 0.982). Their 1-sigma
    (``est_model_scale_std_*``, of the logarithms): after the circle 0.063 on ``s_R``, 0.150 on
    ``s_B`` (part of the way), 0.018 on ``g_λ``; hovering, the priors' 0.3 on all three. Tolerances
    0.02 on the scales, one sample on the time, 0.02 on the sigmas after the circle; the metrics are
    the log's last row.
    """
    log, m = _learnt("steady_wind_manoeuvre")
    last = log.iloc[-1]
    assert last["est_model_scale_rotor_drag"] == pytest.approx(0.696, abs=0.02)
    assert last["est_model_scale_body_drag"] == pytest.approx(0.997, abs=0.02)
    assert last["est_model_scale_inflow"] == pytest.approx(0.981, abs=0.02)
    assert last["est_drag_learnt"] == pytest.approx(15.0, abs=0.011)
    hover = log[log.t >= 20.5]
    for c in ("rotor_drag", "body_drag", "inflow"):
        assert hover[f"est_model_scale_{c}"].nunique() == 1, c  # held once the window has closed
        assert m[f"model_scale_{c}"] == last[f"est_model_scale_{c}"]
    assert m["drag_learnt_s"] == last["est_drag_learnt"]
    assert m["model_scale_std_rotor_drag"] == pytest.approx(0.063, abs=0.02)
    assert m["model_scale_std_body_drag"] == pytest.approx(0.150, abs=0.02)
    assert m["model_scale_std_inflow"] == pytest.approx(0.018, abs=0.02)
    log, m = _learnt("steady_wind_random", adapt=True, adapt_drag=True)
    assert (log["est_drag_learnt"] == 0.0).all()
    for c in ("rotor_drag", "body_drag", "inflow"):
        assert (log[f"est_model_scale_{c}"] == 1.0).all(), c
        assert m[f"model_scale_std_{c}"] == pytest.approx(0.3, abs=1e-3), c  # the prior's
    assert m["model_scale_thrust"] == pytest.approx(1.025, abs=0.01)
    assert m["model_scale_power"] == pytest.approx(0.982, abs=0.01)
    log, _ = _learnt("steady_wind_random")  # no adaptation: no such column
    assert not any(c.startswith(("est_model_scale", "est_drag_learnt")) for c in log.columns)
