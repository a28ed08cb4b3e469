"""Seeded Monte-Carlo sweeps of a scenario in parallel processes, with rates, intervals and ROC curves.

Run ``i`` of a sweep is the scenario with ``[sim].seed = base_seed + i``: sensor noise and every
random disturbance element change, reproducibly. Each worker returns the run's metrics and, per
detector, the statistic it needs for the ROC: for every contact onset the largest statistic within
the detection window after it, and the largest statistic over each contact-free stretch (the
quiet samples of :mod:`aerowrench.sim.metrics`). Rates come with Wilson score intervals (95 %).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..atomic import write_json
from ..estimation.wind import WindEstimatorParams
from ..sim.metrics import edges, quiet_mask

__all__ = ["wilson", "run_sweep", "SweepResult", "roc_curve"]


def wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of a proportion ``k/n`` (95 % by default); (nan, nan) for n = 0."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def _one(args):
    path, seed, window, kw = args
    from .runner import run_scenario

    o = run_scenario(path, None, seed=seed, figures=False, **kw)
    log = o.result.log
    t = log["t"].to_numpy()
    dt = float(t[1] - t[0])
    contact = log["true_contact"].to_numpy()
    dist = log["true_disturbed"].to_numpy()
    r, _ = edges(contact)
    w = int(round(window / dt))
    out = {"seed": seed, "metrics": {k: v for k, v in o.result.metrics.items() if not isinstance(v, list)},
           "latencies": {}, "onset_max": {}, "quiet_max": {}, "quiet_s": 0.0}
    start = -math.inf
    if "est_wind_W_x" in log.columns:
        dist = contact  # with discrimination the detectors look for contact, wind is not a positive
        start = WindEstimatorParams().arm_time  # no detector may flag while the wind filter starts
    quiet = quiet_mask(t, dist, min(o.scenario.sim.k_f, o.scenario.sim.k_m), start)
    out["quiet_s"] = float(quiet.sum() * dt)
    qr, qf = edges(quiet)
    for name in sorted({c[4:-5] for c in log.columns if c.startswith("det_") and c.endswith("_flag")}):
        stat = log[f"det_{name}_stat"].to_numpy()
        thr = float(log[f"det_{name}_threshold"].iloc[0])
        out["onset_max"][name] = [float(stat[k:k + w + 1].max() / thr) for k in r]
        out["quiet_max"][name] = [float(stat[a:b].max() / thr) for a, b in zip(qr, qf, strict=True) if b > a]
        out["latencies"][name] = o.result.metrics.get(f"{name}_detection_latencies_s", [])
    return out


def roc_curve(onset_max: list[float], quiet_max: list[float], quiet_hours: float, n: int = 200):
    """Detection rate vs false alarms per hour over threshold scales (threshold × s).

    ``onset_max``: per contact onset, max statistic/threshold within the window; ``quiet_max``: per
    contact-free stretch, its max statistic/threshold (a stretch whose max passes counts one false
    alarm -- a lower bound on alarm events).
    """
    allv = np.array(onset_max + quiet_max + [1.0])
    s = np.unique(np.concatenate([np.geomspace(max(allv.min(), 1e-6), allv.max() * 1.01, n), [1.0]]))
    on = np.asarray(onset_max)
    qm = np.asarray(quiet_max)
    tpr = np.array([(on > x).mean() if on.size else math.nan for x in s])
    fph = np.array([(qm > x).sum() / quiet_hours if quiet_hours > 0 else math.nan for x in s])
    return s, tpr, fph


@dataclass
class SweepResult:
    scenario: str
    runs: list
    summary: dict = field(default_factory=dict)
    files: dict = field(default_factory=dict)


def run_sweep(path, n_runs: int, out_dir: Path | None = None, *, base_seed: int = 1000,
              workers: int | None = None, window: float = 0.1, progress=None, **kw) -> SweepResult:
    """Run ``n_runs`` seeded variations of a scenario: rates with 95 % intervals, ROC per detector."""
    from .scenarios import find_scenario, load_scenario

    p = find_scenario(str(path))
    sc = load_scenario(p)
    workers = workers or max(1, (os.cpu_count() or 1))
    jobs = [(str(p), base_seed + i, window, kw) for i in range(n_runs)]
    runs = []
    if workers == 1:
        for j in jobs:
            runs.append(_one(j))
            if progress:
                progress(len(runs) / n_runs)
    else:
        with ProcessPoolExecutor(max_workers=workers) as ex:
            futs = [ex.submit(_one, j) for j in jobs]
            for fu in as_completed(futs):
                runs.append(fu.result())
                if progress:
                    progress(len(runs) / n_runs)
    runs.sort(key=lambda r: r["seed"])
    quiet_h = sum(r["quiet_s"] for r in runs) / 3600.0
    summary = {"scenario": sc.name, "runs": n_runs, "base_seed": base_seed, "window_s": window,
               "contact_free_hours": quiet_h, "detectors": {}}
    for name in sorted(runs[0]["onset_max"]):
        lat = [x for r in runs for x in r["latencies"][name]]
        hit = sum(1 for x in lat if x <= window)
        fa = sum(sum(1 for v in r["quiet_max"][name] if v > 1.0) for r in runs)
        lo, hi = wilson(hit, len(lat))
        s, tpr, fph = roc_curve([x for r in runs for x in r["onset_max"][name]],
                                [x for r in runs for x in r["quiet_max"][name]], quiet_h)
        finite = [x for x in lat if math.isfinite(x)]
        summary["detectors"][name] = {
            "contacts": len(lat), "detected_within_window": hit,
            "detection_rate": hit / len(lat) if lat else math.nan, "detection_rate_ci95": [lo, hi],
            "median_latency_s": float(np.median(finite)) if finite else math.nan,
            "false_alarm_stretches": fa,
            "false_alarms_per_hour": fa / quiet_h if quiet_h > 0 else math.nan,
            "false_alarms_per_hour_ci95": _poisson_ci(fa, quiet_h),
            "roc": {"threshold_scale": s.tolist(), "detection_rate": tpr.tolist(),
                    "false_alarms_per_hour": fph.tolist()},
        }
    for key in ("position_rmse_m", "force_rmse_N", "torque_rmse_Nm"):
        v = np.array([r["metrics"][key] for r in runs], dtype=float)
        summary[key] = {"mean": float(np.nanmean(v)), "p95": float(np.nanpercentile(v, 95))}
    res = SweepResult(sc.name, runs, summary)
    if out_dir is not None:
        out_dir = Path(out_dir)
        res.files["summary"] = write_json(out_dir / "sweep.json", summary)
        res.files["runs"] = write_json(out_dir / "runs.json", runs)
        from ..plots import save_figure
        from ..plots.roc import fig_roc

        res.files["roc"] = save_figure(fig_roc(summary), out_dir / "roc.png")
    return res


def _poisson_ci(k: int, hours: float) -> list[float]:
    """Exact (Garwood) 95 % interval of a Poisson rate per hour."""
    from scipy import stats

    if hours <= 0:
        return [math.nan, math.nan]
    lo = 0.0 if k == 0 else stats.chi2.ppf(0.025, 2 * k) / 2
    hi = stats.chi2.ppf(0.975, 2 * k + 2) / 2
    return [lo / hours, hi / hours]
