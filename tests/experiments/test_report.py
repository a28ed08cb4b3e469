"""The reproduction report's pure-wind detection and its comparison with the paper (synthetic logs)."""

import math

import numpy as np
import pandas as pd
import pytest

from aerowrench.experiments.report import paper_comparison, pure_wind_detection


def _log(disturbed, flag, stat, contact=None):
    n = len(disturbed)
    return pd.DataFrame({"t": np.arange(n) * 0.01, "true_disturbed": disturbed,
                         "true_contact": np.zeros(n, bool) if contact is None else contact,
                         "det_seed_flag": flag, "det_seed_stat": stat, "det_seed_threshold": np.full(n, 0.2)})


def test_pure_wind_latency_fraction_and_peak():
    dist = np.r_[np.zeros(10, bool), np.ones(20, bool), np.zeros(10, bool)]
    flag = np.zeros(40, bool)
    flag[13:28] = True  # from 0.03 s after the onset, 15 of the 20 disturbed samples
    stat = np.where(flag, 0.3, 0.05)
    stat[20] = 0.5
    w = pure_wind_detection(_log(dist, flag, stat), "seed")
    assert w["onset_s"] == pytest.approx(0.10)
    assert w["latency_s"] == pytest.approx(0.03)
    assert w["flagged_fraction"] == pytest.approx(0.75)
    assert w["peak_ratio"] == pytest.approx(2.5) and w["peak_after_s"] == pytest.approx(0.10)


def test_not_flagged_wind_gives_its_peak_and_the_comparison_says_it_differs():
    dist = np.r_[np.ones(20, bool), np.zeros(20, bool)]
    stat = np.full(40, 0.05)
    stat[6] = 0.176
    w = pure_wind_detection(_log(dist, np.zeros(40, bool), stat), "seed")
    assert math.isinf(w["latency_s"]) and w["flagged_fraction"] == 0.0
    assert w["peak_ratio"] == pytest.approx(0.88)
    chi2 = {"onset_s": 0.0, "latency_s": 0.0, "flagged_fraction": 1.0, "peak_ratio": 30.0,
            "peak_after_s": 1.0}
    text = paper_comparison("exp1_wind_hover", {"wind_seed": w, "wind_chi2": chi2})
    assert text.startswith("differs for the paper's detector: its statistic peaks at 88 %")
    assert "chi-square detector takes the wind for contact (0 s, 100 %" in text


def test_runs_with_contact_or_without_disturbance_are_not_pure_wind():
    ones, zeros = np.ones(10, bool), np.zeros(10, bool)
    assert pure_wind_detection(_log(ones, zeros, np.zeros(10), contact=ones), "seed") is None
    assert pure_wind_detection(_log(zeros, zeros, np.zeros(10)), "seed") is None
    assert pure_wind_detection(_log(ones, zeros, np.zeros(10)), "chi2") is None


def test_exp3_comparison_states_the_peak_and_why():
    f = {"est_peak_force_N": 4.617, "true_peak_force_N": 4.650, "seed_latency_s": 0.03}
    text = paper_comparison("exp3_wind_contact_hover", f)
    assert text.startswith("differs in the peak: ‖f̂‖ peaks at 4.62 N, not ≈ 6 N")
    assert "true peak of 4.65 N" in text and "0.7 %" in text and "random draws" in text


def test_pure_wind_rows_of_the_committed_doc():
    """The committed page shows how each detector took the pure wind of experiments 1 and 5."""
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "reproduction.md").read_text(encoding="utf-8")
    rows = {}
    for line in doc.splitlines():  # the metric tables; the first one (the scenario files' gains) wins
        if line.startswith("| exp"):
            rows.setdefault(line.split(" | ")[0][2:], line.split(" | "))
    for name in ("exp1_wind_hover", "exp5_payload_wind"):
        chi2, paper = rows[name][5], rows[name][6]  # the two latency columns
        assert chi2.startswith("wind: ") and paper.startswith("wind: "), rows[name]
    assert rows["exp1_wind_hover"][6].startswith("wind: not flagged (peak ")
    assert "differs in the peak" in doc and "not ≈ 6 N" in doc
