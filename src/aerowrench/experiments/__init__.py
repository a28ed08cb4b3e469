"""Experiments: scenario files and what is run from them.

:mod:`~aerowrench.experiments.scenarios` loads and validates the TOML scenarios (shipped as
package data in ``aerowrench/experiments/scenarios/``; the wind-tunnel models they use are in
``aerowrench/aero/models/``); :mod:`~aerowrench.experiments.runner` runs one and writes its log,
metrics and figures; :mod:`~aerowrench.experiments.report` the seed paper's reproduction report;
:mod:`~aerowrench.experiments.sweep` seeded Monte-Carlo sweeps with rates, intervals and ROC
curves; :mod:`~aerowrench.experiments.wind_table` the steady-wind accuracy table of the wind
estimators. The names below are loaded on first use, so importing this package is cheap.
"""

from __future__ import annotations

from .._lazy import lazy_names

#: public name -> submodule that defines it (loaded lazily by :func:`__getattr__`)
_NAMES = {
    **dict.fromkeys(("Scenario", "load_scenario", "scenario_dir", "models_dir", "list_scenarios",
                     "find_scenario"), "scenarios"),
    **dict.fromkeys(("RunOutput", "run_scenario", "evaluate_checks", "write_run", "paper_scenarios"),
                    "runner"),
    **dict.fromkeys(("wilson", "poisson_ci", "run_sweep", "SweepResult", "roc_curve"), "sweep"),
    **dict.fromkeys(("PAPER_CLAIMS", "write_reproduction", "experiment_figures"), "report"),
    **dict.fromkeys(("steady_wind_case", "steady_wind_table", "summarise", "format_table"), "wind_table"),
}

__all__ = list(_NAMES)


__getattr__, __dir__ = lazy_names(__name__, _NAMES)
