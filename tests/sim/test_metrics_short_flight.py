"""Metrics of a flight shorter than the settling window: NaN where no sample is scored, no warning."""

from __future__ import annotations

import math
import warnings

import numpy as np

from aerowrench.sim.harness import SimConfig
from aerowrench.sim.metrics import compute_metrics


def _log(duration: float, dt: float = 0.01) -> dict:
    t = np.arange(int(round(duration / dt))) * dt
    n = len(t)
    log = {"t": t, "true_disturbed": np.zeros(n, bool), "true_contact": np.zeros(n, bool)}
    for base in ("true_f_ext_W", "est_f_ext_W", "true_m_ext_B", "est_m_ext_B", "true_p_W", "ref_p_W",
                 "true_f_contact_W", "est_f_contact_W"):
        for c in "xyz":
            log[f"{base}_{c}"] = np.zeros(n)
    wind = {"x": 3.0, "y": 0.0, "z": 0.0}
    for c in "xyz":
        log[f"true_wind_W_{c}"] = np.full(n, wind[c])
        log[f"est_wind_W_{c}"] = np.full(n, wind[c] + (0.5 if c == "x" else 0.0))  # 0.5 m/s off on x
    return log


def test_wind_figures_of_a_flight_shorter_than_the_settling_window_are_nan_without_a_warning():
    cfg = SimConfig(duration=1.0)
    assert 3.0 / 2.0 > cfg.duration  # settle = 3 / min(K) with the seed gains (K = 2 /s): 1.5 s
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = compute_metrics(_log(1.0), cfg, {"discrimination": True})
    assert math.isnan(m["wind_rmse_m_s"])
    assert math.isnan(m["wind_speed_rmse_m_s"])
    assert math.isnan(m["wind_direction_err_deg"])


def test_wind_speed_error_after_the_settling_window_is_scored():
    m = compute_metrics(_log(3.0), SimConfig(duration=3.0), {"discrimination": True})
    # the estimate 0.5 m/s faster along the wind at every sample after 1.5 s
    assert m["wind_speed_rmse_m_s"] == 0.5
    assert m["wind_rmse_m_s"] == 0.5
