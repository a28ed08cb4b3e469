"""Seeded Monte-Carlo sweeps of a scenario in parallel processes, with rates, intervals and ROC curves.

Run ``i`` of a sweep is the scenario with ``[sim].seed = base_seed + i``: sensor noise and every
random disturbance element change, reproducibly. Each worker returns the run's metrics and, per
detector, the statistic it needs for the ROC: for every contact onset the largest statistic within
the detection window after it, and the largest statistic over each contact-free stretch (the
quiet samples of :mod:`aerowrench.sim.metrics`). Rates come with Wilson score intervals (95 %).

The runs go out in chunks of consecutive runs: to local processes by default, or to the workers of
a Dask distributed cluster (``scheduler``, the ``dask`` extra). Results are ordered by run, whatever
order the chunks finish in, so a sweep gives the same figures however it is spread. With an output
folder, each finished chunk's runs are kept (written whole) in a hidden state folder beside it,
``.<name>.sweep-chunks/``; an interrupted sweep started again with the same scenario, base seed
and options re-runs only what is missing, and the state folder is removed once the output folder
is written.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..atomic import _TMP_RE, _pid_alive, _stem, atomic_dir, atomic_path, check_output_dir, write_json
from ..errors import OutputError, ParameterError, did_you_mean
from ..estimation.wind import WindEstimatorParams
from ..sim.metrics import CONTACT_TOL_S, LATCH_S, edges, flag_figures, quiet_mask

__all__ = ["wilson", "poisson_ci", "run_sweep", "SweepResult", "roc_curve", "user_summary", "user_table",
           "pool_map", "dask_map", "state_dir"]

#: The most runs in one chunk (the unit sent to a worker, kept on disk, counted by the progress bar).
MAX_CHUNK = 16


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
    path, seed, window, kw = args[:4]
    tol, latch = args[4] if len(args) > 4 else (CONTACT_TOL_S, LATCH_S)
    from .runner import run_scenario

    o = run_scenario(path, None, seed=seed, figures=False, compiled=False, **kw)
    return _summarise(o.scenario, o.result, seed, window, tol, latch)


def _summarise(scenario, result, seed: int, window: float, tol: float, latch: float) -> dict:
    """What a sweep keeps of one run (module doc): its metrics and the detectors' ROC statistics."""
    from types import SimpleNamespace

    o = SimpleNamespace(scenario=scenario, result=result)
    log = o.result.log
    t = log["t"].to_numpy()
    dt = float(t[1] - t[0])
    contact = log["true_contact"].to_numpy()
    dist = log["true_disturbed"].to_numpy()
    r, _ = edges(contact)
    w = int(round(window / dt))
    out = {"seed": seed, "metrics": {k: v for k, v in o.result.metrics.items() if not isinstance(v, list)},
           "latencies": {}, "onset_max": {}, "quiet_max": {}, "quiet_s": 0.0, "user": {}, "samples": len(t)}
    if "wind_speed_rmse_m_s" in o.result.metrics:
        out["wind_speed_rmse_m_s"] = float(o.result.metrics["wind_speed_rmse_m_s"])
    mm = o.scenario.draw_mismatch()
    if mm:
        out["mismatch"] = mm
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
        # every sample, contacts included: what a user sees of the flag
        out["user"][name] = flag_figures(t, log[f"det_{name}_flag"].to_numpy(), dist, tol, latch)
    return out


def _chunk(args):
    """The runs of one chunk: ``(src, seeds, window, kw, (tolerance, latch)[, compiled])`` -> one result
    per seed.

    Compiled (default): the chunk's runs fly as one batch (:func:`aerowrench.sim.compiled.simulate_batch`,
    the same figures as one run at a time; a run that does not compile flies on the Python path).
    """
    src, seeds, window, kw, tl = args[:5]
    compiled = args[5] if len(args) > 5 else True
    if not compiled:
        return [_plain(_one((src, seed, window, kw, tl))) for seed in seeds]
    from ..sim.compiled import simulate_batch
    from .runner import scenario_run
    from .scenarios import Scenario, find_scenario, load_scenario

    sc0 = src if isinstance(src, Scenario) else load_scenario(find_scenario(str(src)))
    kw = dict(kw)
    kw.pop("figures", None)
    prepared = [scenario_run(sc0, seed=seed, **kw) for seed in seeds]
    results = simulate_batch([run for _, run in prepared])
    return [_plain(_summarise(sc, res, seed, window, *tl))
            for (sc, _), res, seed in zip(prepared, results, seeds, strict=True)]


def _plain(o):
    """A run's result as plain lists, dicts and Python numbers (what its JSON state reads back as)."""
    if isinstance(o, dict):
        return {k: _plain(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_plain(v) for v in o]
    if isinstance(o, np.generic):
        return o.item()
    return o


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
    """A sweep: the scenario's name, each run's result (ordered by run), the summary, the files
    written, and how many runs were taken from an interrupted earlier start (``reused_runs``)."""

    scenario: str
    runs: list
    summary: dict = field(default_factory=dict)
    files: dict = field(default_factory=dict)
    reused_runs: int = 0


def run_sweep(path, n_runs: int, out_dir: Path | None = None, *, base_seed: int = 1000,
              workers: int | None = None, window: float = 0.1, progress=None,
              tolerance: float = CONTACT_TOL_S, latch: float = LATCH_S, scheduler: str | None = None,
              chunk_size: int | None = None, resume: bool = True, compiled: bool = True,
              **kw) -> SweepResult:
    """Run ``n_runs`` seeded variations of a scenario: rates with 95 % intervals, ROC per detector.

    ``path``: a scenario file or name, or a :class:`~aerowrench.experiments.scenarios.Scenario`.
    Besides the detection figures, each detector's summary holds what a user suffers, counted over
    every sample (contacts included; :func:`aerowrench.sim.metrics.flag_figures`): false stretches
    per hour (flags farther than ``tolerance`` s from every contact), release-time percentiles
    and latched runs (flag up more than ``latch`` s with no contact near).

    Parameters
    ----------
    workers : int, optional
        Local processes (default: all cores); unused with ``scheduler``.
    progress : callable, optional
        ``progress(fraction)`` after each finished chunk (and once at the start when earlier
        chunks are reused).
    scheduler : str, optional
        Address of a running Dask distributed scheduler (``"tcp://host:8786"``): the chunks run on
        its workers, which need aerowrench installed (and any file the scenario refers to).
    chunk_size : int, optional
        Runs per chunk; default ``ceil(runs / (4 × worker slots))``, at most :data:`MAX_CHUNK`.
    resume : bool
        With ``out_dir``: reuse the runs of an interrupted earlier start of the same sweep (same
        scenario, base seed and options) kept in :func:`state_dir`; ``False`` discards them.
    compiled : bool
        Fly each chunk's runs as one compiled batch (:func:`aerowrench.sim.compiled.simulate_batch`;
        runs that do not compile fly one by one on the Python path); ``False``: every run on the
        Python path. The figures are the same either way (to rounding).
    **kw
        Passed to :func:`~aerowrench.experiments.runner.run_scenario` (``estimator``, or a
        :class:`~aerowrench.sim.SimConfig` field such as ``duration``).
    """
    from .scenarios import find_scenario, load_scenario

    _check_int("n_runs", n_runs, 1)
    _check_int("base_seed", base_seed, 0)
    if workers is not None:
        _check_int("workers", workers, 1)
    if isinstance(window, bool) or not isinstance(window, int | float) or not (0 < window < math.inf):
        raise ParameterError("window", f"must be a finite number of seconds > 0, got {window!r}")
    from .scenarios import Scenario

    for name, v in (("tolerance", tolerance), ("latch", latch)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not (0 <= v < math.inf):
            raise ParameterError(name, f"must be a finite number of seconds >= 0, got {v!r}")
    if isinstance(path, Scenario):
        sc = p = path
    else:
        p = find_scenario(str(path))
        sc = load_scenario(p)
    if out_dir is not None:
        check_output_dir(out_dir)  # before any run, not after
    est = kw.get("estimator")
    if est is not None:  # a bad name fails here, not in every worker
        from ..estimation.wrench import ESTIMATORS

        if est not in ESTIMATORS:
            raise ParameterError("estimator", f"unknown estimator {est!r}; known: "
                                 f"{', '.join(ESTIMATORS)}{did_you_mean(est, ESTIMATORS)}")
    if chunk_size is not None:
        _check_int("chunk_size", chunk_size, 1)
    if scheduler is not None:
        if not isinstance(scheduler, str) or not scheduler.strip():
            raise ParameterError("scheduler", f"must be a Dask scheduler address such as "
                                 f"'tcp://127.0.0.1:8786', got {scheduler!r}")
        _distributed()  # the extra is missing: say so before any run
    workers = min(workers or max(1, (os.cpu_count() or 1)), n_runs)
    # to a cluster the scenario itself travels (its file need not be there); locally its path
    src = sc if isinstance(path, Scenario) or scheduler is not None else str(p)
    tl = (tolerance, latch)
    state = None
    done: dict[int, dict] = {}
    if out_dir is not None:
        state = _State(state_dir(out_dir), _state_key(sc, base_seed, window, tl, kw))
        done = state.load(n_runs) if resume else state.clear()
    todo = [i for i in range(n_runs) if i not in done]
    by_run: dict[int, dict] = dict(done)

    def finished(_k, chunk_runs):
        for r in chunk_runs:
            by_run[r["seed"] - base_seed] = r
        if state is not None:
            state.save(chunk_runs, base_seed)

    if todo:
        if progress and done:
            progress(len(done) / n_runs)
        step = (lambda f: progress((len(done) + f * len(todo)) / n_runs)) if progress else None
        if scheduler is not None:
            with _client(scheduler) as client:
                slots = max(1, sum(client.nthreads().values()))
                jobs = [j + (compiled,) for j in _chunk_jobs(src, todo, base_seed, window, kw, tl, chunk_size,
                                                            slots)]
                dask_map(_chunk, jobs, client, step, finished)
        else:
            jobs = [j + (compiled,) for j in _chunk_jobs(src, todo, base_seed, window, kw, tl, chunk_size,
                                                        workers)]
            pool_map(_chunk, jobs, workers, step, finished)
    runs = [by_run[i] for i in range(n_runs)]  # by run, not by completion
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
            "false_alarms_per_hour_ci95": poisson_ci(fa, quiet_h),
            "roc": {"threshold_scale": s.tolist(), "detection_rate": tpr.tolist(),
                    "false_alarms_per_hour": fph.tolist()},
        }
        summary["detectors"][name].update(user_summary(runs, name))
    summary.update(contact_tolerance_s=tolerance, latch_s=latch)
    wsr = [r["wind_speed_rmse_m_s"] for r in runs if "wind_speed_rmse_m_s" in r]
    if wsr:  # runs of equal length: the pooled RMSE is the root of the mean square
        v = np.asarray(wsr, dtype=float)
        summary["wind_speed_rmse_m_s"] = {"pooled": float(np.sqrt(np.nanmean(v**2))),
                                          "p95": float(np.nanpercentile(v, 95)), "max": float(np.nanmax(v))}
    for key in ("position_rmse_m", "force_rmse_N", "torque_rmse_Nm"):
        v = np.array([r["metrics"][key] for r in runs], dtype=float)
        summary[key] = {"mean": float(np.nanmean(v)), "p95": float(np.nanpercentile(v, 95))}
    summary["observer_health"] = observer_health(runs)
    res = SweepResult(sc.name, runs, summary)
    if out_dir is not None:  # whole or absent: a temporary folder renamed into place
        from ..plots import save_figure
        from ..plots.roc import fig_roc

        out_dir = Path(out_dir)
        with atomic_dir(out_dir) as tmp:
            write_json(tmp / "sweep.json", summary)
            write_json(tmp / "runs.json", runs)
            save_figure(fig_roc(summary), tmp / "roc.png")
        res.files = {"summary": out_dir / "sweep.json", "runs": out_dir / "runs.json",
                     "roc": out_dir / "roc.png"}
        state.clear()  # the output is whole: the kept chunks are no longer needed
    res.reused_runs = len(done)
    return res


def _chunk_jobs(src, todo: list[int], base_seed: int, window: float, kw: dict, tl: tuple,
                chunk_size: int | None, slots: int) -> list[tuple]:
    """The runs still to do as chunks of consecutive runs (four chunks per worker slot at least)."""
    size = chunk_size or max(1, min(MAX_CHUNK, math.ceil(len(todo) / (4 * slots))))
    groups: list[list[int]] = []
    for i in todo:  # runs in a chunk are consecutive: a chunk never spans a gap left by resuming
        if groups and groups[-1][-1] == i - 1 and len(groups[-1]) < size:
            groups[-1].append(i)
        else:
            groups.append([i])
    return [(src, [base_seed + i for i in g], window, kw, tl) for g in groups]


def state_dir(out_dir: str | Path) -> Path:
    """Where a sweep writing ``out_dir`` keeps its finished chunks: ``.<name>.sweep-chunks`` beside it."""
    out_dir = Path(out_dir)
    if out_dir.name in ("", ".", ".."):
        out_dir = Path(os.path.abspath(out_dir))
    return out_dir.parent / f".{_stem(out_dir.name)}.sweep-chunks"


_CHUNK_FILE = "runs-{:07d}-{:07d}.json"


@functools.cache
def code_digest() -> str:
    """A digest of the installed package's code and data (every file under ``aerowrench/`` but the
    bytecode caches): a development install whose sources, defaults or fitted models changed gives
    another digest, where the version number alone would not change."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for f in sorted(root.rglob("*")):
        rel = f.relative_to(root)
        if "__pycache__" in rel.parts or not f.is_file() or f.suffix in (".pyc", ".nbi", ".nbc"):
            continue
        h.update(str(rel.as_posix()).encode() + b"\0" + hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()


def _state_key(sc, base_seed: int, window: float, tl: tuple, kw: dict) -> str:
    """A digest of everything a run's result depends on except its index: the scenario, the options
    and the package's own code and data (its defaults among them)."""
    from .. import __version__

    try:
        scen = sc.model_dump(mode="json")
    except Exception:  # noqa: BLE001 - a field JSON cannot hold: its repr identifies it as well
        scen = repr(sc)
    blob = json.dumps({"aerowrench": __version__, "code": code_digest(), "scenario": scen,
                       "base_seed": base_seed, "window": window, "tolerance_latch": list(tl),
                       "options": kw},
                      sort_keys=True, default=repr)
    return hashlib.sha256(blob.encode()).hexdigest()


class _State:
    """The finished chunks of a sweep, one JSON file per chunk (written whole: temp + rename)."""

    def __init__(self, path: Path, key: str):
        self.path, self.key = path, key
        if os.path.lexists(path) and (path.is_symlink() or not path.is_dir()):
            raise OutputError(str(path), "exists and is not a folder (a sweep keeps its finished "
                                         "chunks there); remove it or give another --out")

    def _files(self) -> list[Path]:
        try:
            return sorted(p for p in self.path.iterdir()
                          if p.name.startswith("runs-") and p.suffix == ".json" and p.is_file())
        except OSError:
            return []

    def load(self, n_runs: int) -> dict[int, dict]:
        """Runs of earlier chunks of this sweep by index (those of another sweep are discarded)."""
        done = {}
        for f in self._files():
            try:
                d = json.loads(f.read_text(encoding="utf-8"))
                ok = d["key"] == self.key
                got = {int(r["seed"]) - int(d["base_seed"]): r for r in d["runs"]} if ok else {}
            except (OSError, ValueError, KeyError, TypeError):
                ok = False  # unreadable: its runs are run again
            if not ok:  # another sweep's (other scenario, seed or options) or unreadable: replaced
                try:
                    f.unlink()
                except OSError:
                    pass
                continue
            done.update((i, r) for i, r in got.items() if 0 <= i < n_runs)
        return done

    def save(self, runs: list, base_seed: int) -> None:
        i0, i1 = runs[0]["seed"] - base_seed, runs[-1]["seed"] - base_seed
        f = self.path / _CHUNK_FILE.format(i0, i1)
        with atomic_path(f) as tmp:  # NaN and infinities kept as such: they must read back the same
            tmp.write_text(json.dumps({"key": self.key, "base_seed": base_seed, "runs": runs}),
                           encoding="utf-8")

    def clear(self) -> dict:
        """Remove the chunk files (and the folder if nothing else is in it); returns ``{}``."""
        for f in self._files():
            try:
                f.unlink()
            except OSError:
                pass
        try:
            for e in os.scandir(self.path):  # temporaries of a chunk write killed midway
                m = _TMP_RE.match(e.name)
                if m and m["stem"].startswith("runs-") and not _pid_alive(int(m["pid"])):
                    os.unlink(e.path)
        except OSError:
            pass
        try:
            self.path.rmdir()
        except OSError:
            pass
        return {}


def _quantile(x: np.ndarray, q: float) -> float:
    """Empirical quantile without interpolation (an infinite release stays infinite)."""
    return float(np.quantile(x, q, method="inverted_cdf")) if x.size else math.nan


def user_summary(runs: list, name: str) -> dict:
    """One detector's user-facing figures over the runs of a sweep (from each run's ``user``).

    Returns false stretches (all samples, contacts included), their rate per hour of flight
    farther than the tolerance from every contact with its Poisson 95 % interval, flagged seconds
    there, release-time median/p90/p99 (s; empirical quantiles, inf where a flag never dropped),
    and the latched runs with their seeds.
    """
    u = [r["user"][name] for r in runs if name in r.get("user", {})]
    fs = sum(x["false_stretches"] for x in u)
    hours = sum(x["exposure_s"] for x in u) / 3600.0
    rel = np.array(sorted(v for x in u for v in x["release_s"]), dtype=float)
    latched = [r["seed"] for r in runs if r.get("user", {}).get(name, {}).get("latched")]
    return {
        "false_stretches_all": fs, "flight_hours_outside_contact": hours,
        "false_stretches_per_hour_all": fs / hours if hours > 0 else math.nan,
        "false_stretches_per_hour_all_ci95": poisson_ci(fs, hours),
        "false_flag_s": float(sum(x["false_flag_s"] for x in u)),
        "release_s": {"contacts": int(rel.size), "median": _quantile(rel, 0.5), "p90": _quantile(rel, 0.9),
                      "p99": _quantile(rel, 0.99), "max": float(rel.max()) if rel.size else math.nan,
                      "never_dropped": int(np.isinf(rel).sum())},
        "latched_runs": len(latched), "latched_seeds": latched,
        "latched_at_end_runs": sum(1 for x in u if x["latched_at_end"]),
    }


def observer_health(runs: list[dict]) -> dict:
    """What the observer's validity layer did over the runs (sums): ``dropped_samples`` per channel,
    ``coasted_samples``, ``invalid_samples``, ``saturated_samples``, ``model_invalid_samples``, and the
    observer's ``samples``."""
    from .._term import add_observer_counts

    out: dict = {"dropped_samples": {}, "samples": 0}
    for r in runs:
        add_observer_counts(out, r["metrics"])
        out["samples"] += int(r.get("samples", 0))
    return out


def user_table(summary: dict) -> tuple[tuple[str, ...], list[list[str]], str]:
    """The user-facing figures of a sweep summary as a table: ``(head, rows, title)``, one row per
    detector: false stretches over all samples and per hour, release percentiles, latched runs,
    with the wind speed RMSE in the title."""
    from .runner import fmt_num

    tol, latch = summary.get("contact_tolerance_s", CONTACT_TOL_S), summary.get("latch_s", LATCH_S)
    title = (f"what a user sees (every sample, contacts included; false = farther than {tol:g} s from "
             f"a contact; latched = up > {latch:g} s with no contact)")
    w = summary.get("wind_speed_rmse_m_s")
    if w:
        title += f"; wind speed RMSE {fmt_num(w['pooled'])} m/s (run p95 {fmt_num(w['p95'])})"
    head = ("detector", "false stretches", "per hour (95 % CI)", "false flag (s)", "releases",
            "release median / p90 / p99 (s)", "never dropped", "latched runs")
    rows = []
    for name, d in summary["detectors"].items():
        if "false_stretches_all" not in d:
            continue
        lo, hi = d["false_stretches_per_hour_all_ci95"]
        r = d["release_s"]
        rows.append([name, str(d["false_stretches_all"]),
                     f"{fmt_num(d['false_stretches_per_hour_all'])} ({fmt_num(lo)}–{fmt_num(hi)})",
                     fmt_num(d["false_flag_s"]), str(r["contacts"]),
                     f"{fmt_num(r['median'])} / {fmt_num(r['p90'])} / {fmt_num(r['p99'])}",
                     str(r["never_dropped"]), f"{d['latched_runs']} of {summary['runs']}"])
    return head, rows, title


def _check_int(name: str, v, lo: int) -> None:
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < lo:
        raise ParameterError(name, f"must be an integer >= {lo}, got {v!r}")


def pool_map(fn, jobs: list, workers: int = 1, progress=None, on_result=None) -> list:
    """``[fn(j) for j in jobs]`` in ``workers`` processes (in order); ``progress(fraction)`` after each.

    ``on_result(k, result)`` is called (in the caller's process) as job ``k`` finishes, before
    ``progress``. An error in a worker reaches the caller as raised (the project's errors pickle
    intact); an error or interruption (Ctrl-C, SIGTERM) in the caller cancels the jobs not started
    and ends the workers at once rather than waiting for them.
    """
    jobs = list(jobs)
    out = [None] * len(jobs)
    if workers <= 1 or len(jobs) <= 1:
        for i, j in enumerate(jobs):
            out[i] = fn(j)
            if on_result:
                on_result(i, out[i])
            if progress:
                progress((i + 1) / len(jobs))
        return out
    ex = ProcessPoolExecutor(max_workers=min(workers, len(jobs)), initializer=_worker_init)
    try:
        futs = {ex.submit(fn, j): i for i, j in enumerate(jobs)}
        for n, fu in enumerate(as_completed(futs), 1):
            out[futs[fu]] = fu.result()
            if on_result:
                on_result(futs[fu], out[futs[fu]])
            if progress:
                progress(n / len(jobs))
    except BaseException:
        _stop_pool(ex)
        raise
    ex.shutdown(wait=True)
    return out


def _distributed():
    """The ``distributed`` module, or a :class:`ParameterError` naming the extra that brings it."""
    try:
        import distributed
    except ImportError:
        raise ParameterError("--scheduler", "running on a Dask cluster needs the 'dask' extra: "
                             "pip install 'aerowrench[dask]'") from None
    return distributed


def _client(address: str):
    """A :class:`distributed.Client` of the scheduler at ``address``; one that cannot be reached (within
    Dask's ``distributed.comm.timeouts.connect``, 30 s by default) is a :class:`ParameterError`."""
    distributed = _distributed()
    try:
        return distributed.Client(address, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as e:
        why = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ParameterError("--scheduler", f"cannot reach the Dask scheduler at {address!r}: "
                             f"{why}") from None


def dask_map(fn, jobs: list, client, progress=None, on_result=None) -> list:
    """``[fn(j) for j in jobs]`` on the workers of a Dask ``client`` (a
    :class:`distributed.Client`), in order; as :func:`pool_map` otherwise.

    Results are put back in job order whatever order they finish in. An error in a worker is
    raised here as it was raised there (the project's errors pickle intact); an error or
    interruption in the caller cancels every job not finished.
    """
    distributed = _distributed()
    jobs = list(jobs)
    out = [None] * len(jobs)
    futs = [client.submit(fn, j, pure=False) for j in jobs]
    index = {f.key: k for k, f in enumerate(futs)}
    try:
        for n, fu in enumerate(distributed.as_completed(futs, loop=client.loop), 1):
            k = index[fu.key]
            out[k] = fu.result()
            fu.release()
            if on_result:
                on_result(k, out[k])
            if progress:
                progress(n / len(jobs))
    except BaseException:
        client.cancel(futs)
        raise
    return out


def _worker_init() -> None:
    """Workers leave Ctrl-C and SIGTERM to the parent, which stops them."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _stop_pool(ex: ProcessPoolExecutor) -> None:
    """Cancel what has not started and end the running workers (on an error or interruption)."""
    procs = list((getattr(ex, "_processes", None) or {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for pr in procs:
        if pr.is_alive():
            pr.terminate()
    for pr in procs:
        pr.join(timeout=5)


def poisson_ci(k: int, hours: float) -> list[float]:
    """Exact (Garwood) 95 % interval of a Poisson rate per hour."""
    from scipy import stats

    if hours <= 0:
        return [math.nan, math.nan]
    lo = 0.0 if k == 0 else stats.chi2.ppf(0.025, 2 * k) / 2
    hi = stats.chi2.ppf(0.975, 2 * k + 2) / 2
    return [lo / hours, hi / hours]
