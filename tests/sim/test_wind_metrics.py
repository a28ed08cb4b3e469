"""The wind figures of a run's metrics: NaN where no sample is scored (a flight shorter than the
settling window), and their measuring window (``SimConfig.wind_metrics_from``, ``[sim]
wind_metrics_from``)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from aerowrench.errors import ParameterError, ScenarioError
from aerowrench.experiments.scenarios import load_scenario
from aerowrench.sim.harness import SimConfig
from aerowrench.sim.metrics import compute_metrics


def _log(duration: float, est_x, dt: float = 0.01) -> dict:
    """A contact-free log with 3 m/s of wind along x, estimated as ``est_x(t)`` (m/s) along x and
    exactly on the other axes."""
    t = np.arange(int(round(duration / dt))) * dt
    n = len(t)
    log = {"t": t, "true_disturbed": np.zeros(n, bool), "true_contact": np.zeros(n, bool)}
    for base in ("true_f_ext_W", "est_f_ext_W", "true_m_ext_B", "est_m_ext_B", "true_p_W", "ref_p_W",
                 "true_f_contact_W", "est_f_contact_W"):
        for c in "xyz":
            log[f"{base}_{c}"] = np.zeros(n)
    for c in "xyz":
        log[f"true_wind_W_{c}"] = np.full(n, 3.0 if c == "x" else 0.0)
        log[f"est_wind_W_{c}"] = np.asarray(est_x(t), dtype=float) if c == "x" else np.zeros(n)
    return log


def _half_fast(t):
    return np.full(len(t), 3.5)  # 0.5 m/s faster along the wind at every sample


def test_wind_figures_of_a_flight_shorter_than_the_settling_window_are_nan_without_a_warning():
    cfg = SimConfig(duration=1.0)
    assert 3.0 / 2.0 > cfg.duration  # settle = 3 / min(K) with the seed gains (K = 2 /s): 1.5 s
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = compute_metrics(_log(1.0, _half_fast), cfg, {"discrimination": True})
    assert math.isnan(m["wind_rmse_m_s"])
    assert math.isnan(m["wind_speed_rmse_m_s"])
    assert math.isnan(m["wind_direction_err_deg"])


def test_wind_speed_error_after_the_settling_window_is_scored():
    m = compute_metrics(_log(3.0, _half_fast), SimConfig(duration=3.0), {"discrimination": True})
    assert m["wind_speed_rmse_m_s"] == 0.5
    assert m["wind_rmse_m_s"] == 0.5


def test_the_wind_figures_count_from_the_window_start():
    # 2 m/s too fast before 6 s, 0.5 m/s too fast from it on
    log = _log(10.0, lambda t: np.where(t < 6.0, 5.0, 3.5))
    late = compute_metrics(log, SimConfig(duration=10.0, wind_metrics_from=6.0), {"discrimination": True})
    assert late["wind_speed_rmse_m_s"] == pytest.approx(0.5, abs=1e-12)
    assert late["wind_rmse_m_s"] == pytest.approx(0.5, abs=1e-12)
    # the default: from the settling window (3 / K = 1.5 s with the seed gains): 4.5 s at 2, 4 s at 0.5
    whole = compute_metrics(log, SimConfig(duration=10.0), {"discrimination": True})
    assert whole["wind_speed_rmse_m_s"] == pytest.approx(np.sqrt((450 * 4.0 + 400 * 0.25) / 850), rel=1e-12)
    # a window start earlier than the settling window changes nothing
    early = compute_metrics(log, SimConfig(duration=10.0, wind_metrics_from=1.0), {"discrimination": True})
    assert early["wind_speed_rmse_m_s"] == whole["wind_speed_rmse_m_s"]


@pytest.mark.parametrize("value", [-1.0, 10.0, float("nan"), True])
def test_a_window_outside_the_flight_names_the_field(value):
    with pytest.raises(ParameterError, match="SimConfig.wind_metrics_from"):
        SimConfig(duration=10.0, wind_metrics_from=value)


def test_a_scenario_window_after_its_end_names_the_field(tmp_path):
    p = tmp_path / "w.toml"
    p.write_text('[sim]\nduration = 5.0\nwind_metrics_from = 5.0\n[trajectory]\ntype = "hover"\n')
    with pytest.raises(ScenarioError, match="wind_metrics_from"):
        load_scenario(p)
