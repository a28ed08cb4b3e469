"""Figures a user can trust: robust axis limits, noise floors, error panels, one vertical
convention, only real detectors, and legend counts that are those of ``metrics.json``."""

from __future__ import annotations

import json
import math
import re
import stat
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from test_figures import make_log  # tests/plots is on sys.path (rootdir-relative imports)

from aerowrench.plots.figures import (
    MIN_SPAN,
    detector_counts,
    enabled_detectors,
    fig_detection,
    fig_path3d,
    fig_tracking,
    fig_wrench,
    plotted_detectors,
    robust_limits,
    save_run_figures,
)
from aerowrench.sim.metrics import compute_metrics

SCENARIOS = Path(__file__).resolve().parents[2] / "src" / "aerowrench" / "experiments" / "scenarios"
LEGEND_RE = re.compile(r"flagged (?P<s>[\d.]+) s in (?P<n>\d+) stretch(?:es)?"
                       r"(?:\n(?:(?P<det>\d+) of (?P<nc>\d+) contacts? detected)?(?:; )?"
                       r"(?:(?P<fa>\d+) false \((?P<fa_s>[\d.]+) s\))?)?")


# --------------------------------------------------------------------------- robust limits


def test_robust_limits_ignore_a_spike():
    rng = np.random.default_rng(0)
    y = 1.0 + 0.1 * rng.standard_normal(1000)
    y[500] = 100.0  # one spike in 1000 samples
    lo, hi, floored = robust_limits(y)
    # this sample's 0.5-99.5 % are 0.707 and 1.247 (N(1, 0.1): 1 ± 0.258), plus 8 % of the
    # span on each side
    assert hi == pytest.approx(1.290, abs=0.002)
    assert lo == pytest.approx(0.664, abs=0.002)
    assert not floored
    # min/max limits would have been set by the spike
    assert max(y) == 100.0 and hi < 1.4


def test_robust_limits_ignore_the_start_up_transient():
    t = np.arange(1000) * 0.01  # 10 s
    rng = np.random.default_rng(1)
    y = 5.0 * (1.0 - np.exp(-t / 0.3)) + 0.01 * rng.standard_normal(t.size)  # converging from 0
    lo, hi, _ = robust_limits(y, t=t, startup_s=1.5)
    # after 1.5 s the estimate is within 5 e^-5 = 0.034 of 5 (measured 4.957-5.028)
    assert lo == pytest.approx(4.957, abs=0.002)
    assert hi == pytest.approx(5.028, abs=0.002)
    # percentiles alone keep the transient: the lower limit drops to 0.43
    lo_all, _, _ = robust_limits(y)
    assert lo_all == pytest.approx(0.431, abs=0.002)


def test_robust_limits_truth_in_full_and_noise_floor():
    rng = np.random.default_rng(2)
    noise = 0.002 * rng.standard_normal(500)
    lo, hi, floored = robust_limits(noise, min_span=MIN_SPAN["N"], center=0.0)
    assert floored
    assert (lo, hi) == pytest.approx((-0.5 - 0.08, 0.5 + 0.08), abs=1e-9)
    lo, hi, floored = robust_limits(noise, include=[np.array([0.0, 3.0])], min_span=1.0)
    assert not floored and hi >= 3.0 and lo <= 0.0


def test_noise_only_panels_on_their_floor_and_say_so():
    df = make_log()
    zero = np.zeros(len(df))
    rng = np.random.default_rng(3)
    for c in "xyz":  # a contact-free run: the torque estimate is noise of 1 mN·m
        df[f"true_m_ext_B_{c}"] = zero
        df[f"est_m_ext_B_{c}"] = 1e-3 * rng.standard_normal(len(df))
    fig = fig_wrench(df)
    m_x = next(ax for ax in fig.axes if ax.get_ylabel().startswith("m_x"))
    lo, hi = m_x.get_ylim()
    assert hi - lo == pytest.approx(MIN_SPAN["N·m"] * 1.16, rel=1e-6)
    assert any("span floor 0.1 N·m" in txt.get_text() for txt in m_x.texts)


def test_error_panels_show_estimate_minus_truth():
    df = make_log()
    fig = fig_wrench(df)
    errs = [ax for ax in fig.axes if "error" in ax.get_title()]
    assert [ax.get_title() for ax in errs] == ["estimation error, force", "estimation error, torque"]
    lines = [ln for ln in errs[0].get_lines() if ln.get_label() == "error x"]
    expected = df["est_f_ext_W_x"] - df["true_f_ext_W_x"]
    np.testing.assert_allclose(lines[0].get_ydata(), expected.to_numpy(), rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- vertical convention


def test_altitude_up_in_tracking_and_path3d():
    df = make_log()  # the synthetic vehicle climbs: z_NED from -1 to -2
    tracking = fig_tracking(df)
    alt_ax = next(ax for ax in tracking.axes if "altitude" in ax.get_ylabel())
    assert "−z" in alt_ax.get_ylabel() and "up" in alt_ax.get_ylabel()
    h_tracking = np.asarray(next(ln for ln in alt_ax.get_lines()
                                 if ln.get_label().startswith("actual")).get_ydata())
    ax3 = fig_path3d(df).axes[0]
    assert "−z" in ax3.get_zlabel() and "up" in ax3.get_zlabel()
    h_path = np.asarray(next(ln for ln in ax3.get_lines()
                             if ln.get_label().startswith("actual")).get_data_3d()[2])
    np.testing.assert_allclose(h_tracking, -df["true_p_W_z"].to_numpy(), atol=0)
    np.testing.assert_allclose(h_path, h_tracking, atol=0)
    assert h_tracking[-1] > h_tracking[0] > 0  # climbing reads as going up in both
    assert not any("down" in ax.get_ylabel() for ax in tracking.axes)


# --------------------------------------------------------------------------- detection figure


def _legend_counts(fig) -> dict[str, dict]:
    """Detector / decision name -> numbers parsed from its legend's flag entry."""
    out = {}
    for ax in fig.axes:
        name = re.search(r"'(.+)'|\(det_(.+)_flag\)", ax.get_title())
        leg = ax.get_legend()
        if name is None or leg is None:
            continue
        text = next(t.get_text() for t in leg.get_texts() if t.get_text().startswith("flagged"))
        m = LEGEND_RE.fullmatch(text)
        assert m, text
        out[name.group(1) or name.group(2)] = m.groupdict()
    return out


def _check_against_metrics(counts: dict[str, dict], metrics: dict) -> None:
    for name, c in counts.items():
        lat = metrics[f"{name}_detection_latencies_s"]
        assert int(c["nc"]) == len(lat)
        assert int(c["det"]) == sum(1 for x in lat if x is not None and math.isfinite(float(x)))
        assert int(c["fa"]) == metrics[f"{name}_false_stretches"]
        assert float(c["fa_s"]) == pytest.approx(metrics[f"{name}_false_flag_s"], abs=0.005)


def test_detection_legend_counts_equal_metrics_synthetic():
    df = make_log()
    t = df["t"].to_numpy()
    # two false alarms of the seed detector, far from the contact (2-3 s): 0.2 s and 0.1 s
    df["det_seed_flag"] = df["det_seed_flag"] | ((t >= 0.5) & (t < 0.7)) | ((t >= 4.0) & (t < 4.1))
    cfg = SimpleNamespace(dt_control=0.01, estimator_gains=SimpleNamespace(k_f=(2.0,), k_m=(6.0,)))
    metrics = compute_metrics(df, cfg, {"estimator": "x", "vehicle": "y", "wall_time_s": 1.0})
    counts = _legend_counts(fig_detection(df))
    assert set(counts) == {"seed", "chi2"}
    assert counts["seed"]["fa"] == "2" and float(counts["seed"]["fa_s"]) == pytest.approx(0.3)
    assert float(counts["seed"]["s"]) == pytest.approx(df["det_seed_flag"].sum() * 0.01)
    assert counts["seed"]["n"] == "3"  # the contact's stretch and the two false ones
    _check_against_metrics(counts, metrics)


@pytest.fixture(scope="module")
def wind_run(tmp_path_factory):
    """A 4 s wind run with a 1 s contact (the wind_push_5ms scenario moved to t = 2-3 s)."""
    from aerowrench.experiments.runner import run_scenario

    root = tmp_path_factory.mktemp("wind")
    text = (SCENARIOS / "wind_push_5ms.toml").read_text(encoding="utf-8")
    text = re.sub(r'^name = ".*"', 'name = "wind_push_short"', text, flags=re.M)
    text = text.replace("duration = 20.0", "duration = 4.0")
    text = text.replace("start = 10.0, end = 15.0", "start = 2.0, end = 3.0")
    path = root / "wind_push_short.toml"
    path.write_text(text, encoding="utf-8")
    o = run_scenario(path, root / "run", figures=False)  # figures are built below, in memory
    metrics = json.loads((root / "run" / "metrics.json").read_text(encoding="utf-8"))
    return o, pd.read_parquet(root / "run" / "log.parquet"), metrics, root / "run"


def test_wind_run_figures_written_readable(wind_run, tmp_path):
    _, log, _, _ = wind_run
    # the first second only, at low resolution: what is checked is which files and their mode
    paths = save_run_figures(log.iloc[:100], tmp_path, dpi=20)
    assert set(paths) == {"tracking", "wrench", "detection", "path3d", "discrimination"}
    for p in paths.values():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert stat.S_IMODE(p.stat().st_mode) == 0o644  # documents, readable by everyone


def test_wind_detectors_are_the_enabled_ones(wind_run):
    o, log, _, _ = wind_run
    cfg = o.result.info["observer_config"]
    enabled = enabled_detectors(cfg)
    # the power test is off in this scenario; the windowed onset test on (fusion, 5 samples)
    assert cfg.wind.method == "fusion" and cfg.wind.onset_window == 5
    assert enabled == ("seed", "chi2", "nis", "window")
    assert {"det_power_flag", "det_contact_flag"} <= set(log.columns)  # but logged
    fig = fig_detection(log, detectors=enabled)
    titles = [ax.get_title() for ax in fig.axes]
    assert [t for t in titles if t.startswith("detector")] == [f"detector '{n}'" for n in enabled]
    # the fused flag is drawn apart, as a decision, not as a detector
    assert titles[-1].startswith("fused contact decision") and "not a detector" in titles[-1]
    assert not any("power" in t for t in titles)
    with_power = cfg.model_copy(update={"wind": cfg.wind.model_copy(update={"power_test": True})})
    assert enabled_detectors(with_power) == ("seed", "chi2", "nis", "window", "power")
    no_window = cfg.model_copy(update={"wind": cfg.wind.model_copy(update={"onset_window": 0})})
    assert enabled_detectors(no_window) == ("seed", "chi2", "nis")
    assert enabled_detectors(None) == ("seed", "chi2")
    assert "contact" not in plotted_detectors(log)


def test_wind_legend_counts_equal_metrics_json(wind_run):
    o, log, metrics, _ = wind_run
    fig = fig_detection(log, detectors=enabled_detectors(o.result.info["observer_config"]))
    counts = _legend_counts(fig)
    assert set(counts) == {"seed", "chi2", "nis", "window", "contact"}
    # the 1 s push is seen (by the force gate at once: the windowed test, which runs while no flag is
    # up, has nothing left to see)
    assert all(c["nc"] == "1" and c["det"] == "1" for n, c in counts.items() if n != "window")
    _check_against_metrics(counts, metrics)
    for name in counts:  # the legend's flagged seconds are the flag's samples × dt
        flagged = detector_counts(log, name)["flag_s"]
        assert float(counts[name]["s"]) == pytest.approx(flagged, abs=0.005)
        assert flagged == pytest.approx(log[f"det_{name}_flag"].sum() * 0.01)
