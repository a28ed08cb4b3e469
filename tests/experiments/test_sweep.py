"""Monte-Carlo sweeps: Wilson intervals against closed forms, a small parallel sweep end to end."""

import json
import math

from aerowrench.experiments.sweep import roc_curve, run_sweep, wilson


def test_wilson_closed_forms():
    # 0 of n: upper bound z²/(n + z²); n of n: lower bound n/(n + z²)
    z2 = 1.959963984540054**2
    lo0, hi0 = wilson(0, 100)
    assert math.isclose(lo0, 0.0, abs_tol=1e-15) and math.isclose(hi0, z2 / (100 + z2), rel_tol=1e-12)
    assert math.isclose(wilson(100, 100)[0], 100 / (100 + z2), rel_tol=1e-12)
    lo, hi = wilson(50, 100)
    assert math.isclose((lo + hi) / 2, 0.5, abs_tol=1e-12) and math.isclose(hi - lo, 0.1923, abs_tol=1e-3)


def test_roc_is_monotone():
    s, tpr, fph = roc_curve([2.0, 3.0, 0.5], [0.2, 0.8, 1.5], quiet_hours=1.0)
    assert (tpr[:-1] >= tpr[1:]).all() and (fph[:-1] >= fph[1:]).all()
    k = int(abs(s - 1.0).argmin())
    assert math.isclose(tpr[k], 2 / 3) and fph[k] == 1.0


def test_parallel_sweep_writes_rates_and_roc(tmp_path):
    res = run_sweep("exp6_impulse_hover", 4, tmp_path, workers=2)
    s = json.loads((tmp_path / "sweep.json").read_text())
    assert s["runs"] == 4 and [r["seed"] for r in res.runs] == [1000, 1001, 1002, 1003]
    chi2 = s["detectors"]["chi2"]
    assert chi2["contacts"] == 4 and chi2["detection_rate"] == 1.0
    assert chi2["false_alarm_stretches"] == 0
    assert (tmp_path / "roc.png").stat().st_size > 5000
