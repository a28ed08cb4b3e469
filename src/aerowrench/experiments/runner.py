"""Running scenarios end to end: simulate, check, and write log, metrics and figures."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ..atomic import atomic_dir, check_output_dir, write_frame, write_json
from ..sim.harness import SimResult, simulate
from .scenarios import Scenario, find_scenario, list_scenarios, load_scenario

__all__ = ["RunOutput", "run_scenario", "scenario_run", "evaluate_checks", "write_run", "paper_scenarios"]


@dataclass
class RunOutput:
    scenario: Scenario
    result: SimResult
    checks: dict
    out_dir: Path | None
    files: dict


def evaluate_checks(sc: Scenario, metrics: dict, detector: str = "chi2") -> dict:
    """Pass/fail of the scenario's ``[checks]`` against the run's metrics."""
    c = sc.checks
    out = {}
    if c.recover_by is not None:
        out["recovered"] = bool(metrics["recovery_time_s"] <= c.recover_by)
    if c.detect_within is not None:
        lat = metrics.get(f"{detector}_detection_latencies_s", [])
        out["detected_in_time"] = bool(lat) and all(x <= c.detect_within for x in lat)
    if c.no_detection_before_onset:
        out["no_detection_before_onset"] = not metrics[f"{detector}_detected_before_onset"]
    if c.max_wind_rmse is not None:
        out["wind_rmse_ok"] = bool(metrics.get("wind_rmse_m_s", math.inf) <= c.max_wind_rmse)
    if c.max_contact_force_rmse is not None:
        out["contact_force_rmse_ok"] = bool(metrics.get("contact_force_rmse_N", math.inf)
                                            <= c.max_contact_force_rmse)
    if c.max_false_alarms is not None:
        out["false_alarms_ok"] = bool(metrics[f"{detector}_false_alarm_events"] <= c.max_false_alarms)
    out["all_passed"] = all(out.values())
    return out


def write_run(sc: Scenario, res: SimResult, checks: dict, out_dir: Path,
              fmt: str = "parquet", figures: bool = True, *, atomic: bool = True) -> dict:
    """Write ``log.<fmt>``, ``metrics.json`` and the figures into ``out_dir``; returns their paths.

    With ``atomic`` (the default) the files are written into a temporary sibling folder renamed
    to ``out_dir`` when all are written (an earlier run's folder there is replaced only then), so
    an interrupted or failed write leaves either no folder or a complete one
    (:func:`aerowrench.atomic.atomic_dir`). Without, they are written into ``out_dir`` directly.
    """
    out_dir = Path(out_dir)
    if atomic:
        with atomic_dir(out_dir) as tmp:
            files = write_run(sc, res, checks, tmp, fmt, figures, atomic=False)
        return {k: out_dir / Path(v).relative_to(tmp) for k, v in files.items()}
    out_dir.mkdir(parents=True, exist_ok=True)
    files = {}
    files["log"] = write_frame(res.log, out_dir / f"log.{fmt}")
    if res.physics is not None:
        files["truth_physics"] = write_frame(res.physics, out_dir / f"truth_physics.{fmt}")
    metrics = dict(res.metrics)
    metrics["scenario"] = sc.name
    metrics["paper"] = sc.paper
    metrics["seed"] = sc.sim.seed
    metrics["checks"] = checks
    files["metrics"] = write_json(out_dir / "metrics.json", metrics)
    if figures:
        from ..plots import save_run_figures
        from ..plots.figures import enabled_detectors

        title = f"{sc.name} ({res.metrics['estimator']}, {res.metrics['vehicle']})"
        files.update(save_run_figures(res.log, out_dir, title=title,
                                      detectors=enabled_detectors(res.info.get("observer_config"))))
        if "hull_B" in res.info and "est_contact_point_B_x" in res.log:
            from ..plots.contact import fig_contact_location
            from ..plots.figures import save_figure

            hull = res.info["hull_B"]
            fig = fig_contact_location(res.log, hull["vertices_B"], hull["faces"], title=title)
            files["contact_location"] = save_figure(fig, out_dir / "contact_location.png")
    return files


def run_scenario(path_or_name, out_dir: Path | None = None, *, estimator: str | None = None,
                 seed: int | None = None, fmt: str = "parquet", figures: bool = True,
                 progress=None, log_physics: bool = False, plant: str | None = None,
                 compiled: bool = True, **overrides) -> RunOutput:
    """Load, simulate and (if ``out_dir``) write one scenario.

    ``plant``: ``"builtin"`` or ``"mujoco"``; default MuJoCo for scenarios with a ``[world]``,
    built-in otherwise. MuJoCo runs of scenarios with world contacts also localise the contact.
    ``compiled``: fly the compiled closed loop where it covers the run (:mod:`aerowrench.sim.compiled`;
    the same log and metrics to 1e-9, ``info["compiled_reason"]`` says why not where it does not),
    otherwise the Python loop.
    """
    sc = path_or_name if isinstance(path_or_name, Scenario) else load_scenario(find_scenario(path_or_name))
    if out_dir is not None:
        check_output_dir(out_dir)  # before the simulation, not after
    sc, run = scenario_run(sc, estimator=estimator, seed=seed, log_physics=log_physics, plant=plant,
                           **overrides)
    cfg = run["config"]
    res = simulate(**run, progress=progress, compiled=compiled)
    checks = evaluate_checks(sc, res.metrics, detector="contact" if cfg.observer.wind is not None else "chi2")
    files = write_run(sc, res, checks, out_dir, fmt, figures) if out_dir is not None else {}
    return RunOutput(sc, res, checks, out_dir, files)


def scenario_run(sc: Scenario, *, estimator: str | None = None, seed: int | None = None,
                 log_physics: bool = False, plant: str | None = None, **overrides) -> tuple[Scenario, dict]:
    """The scenario (with its seed) and the keyword arguments of :func:`~aerowrench.sim.simulate`
    that fly it (what :func:`run_scenario` flies; sweeps hand many of them to
    :func:`~aerowrench.sim.compiled.simulate_batch`)."""
    if seed is not None:
        sc = sc.with_seed(seed)
    pl = sc.build_plant(plant, overrides.get("dt_physics"))
    localise = bool(pl is not None and sc.world is not None and sc.world.localise and pl.world.has_contacts)
    cfg = sc.build_config(estimator=estimator, log_physics=log_physics, localise=localise, **overrides)
    run = {"vehicle": sc.build_plant_vehicle(),  # the nominal vehicle unless [mismatch] perturbs the plant
           "trajectory": sc.build_trajectory(), "disturbances": sc.build_disturbances(), "config": cfg}
    if pl is not None:
        run["plant"] = pl
    run.update(sc.model_kwargs(pl))
    wind = sc.build_wind()
    if wind is not None:
        run["wind"] = wind
    return sc, run


def paper_scenarios() -> list[Path]:
    """The seed paper's experiments (scenarios tagged ``paper``)."""
    return [p for p in list_scenarios() if "paper" in load_scenario(p).tags]


def fmt_num(x, nd=3) -> str:
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int | float):
        if isinstance(x, float) and math.isinf(x):
            return "∞"
        if isinstance(x, float) and math.isnan(x):
            return "—"
        return f"{x:.{nd}g}"
    return str(x)
