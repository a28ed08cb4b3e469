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
