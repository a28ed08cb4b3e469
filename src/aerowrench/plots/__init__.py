"""Publication-style figures of aerowrench run logs.

Every ``fig_*`` function takes a run-log DataFrame (see :mod:`aerowrench.sim.schema`)
and returns a :class:`matplotlib.figure.Figure`; nothing is shown and pyplot's
global state is not touched. :func:`save_figure` / :func:`save_run_figures`
write figures atomically and :func:`write_index` writes a Markdown index of
several runs. Axis limits come from :func:`robust_limits`; :func:`enabled_detectors`
names the detectors a run used, which :func:`fig_detection` draws (legend counts by
:func:`detector_counts`, the definitions of ``metrics.json``).
"""

from __future__ import annotations

from aerowrench.plots.contact import fig_contact_location
from aerowrench.plots.figures import (
    FIGURES,
    detector_counts,
    enabled_detectors,
    fig_detection,
    fig_path3d,
    fig_tracking,
    fig_wrench,
    plotted_detectors,
    robust_limits,
    save_figure,
    save_run_figures,
    write_index,
)
from aerowrench.plots.wind import fig_adaptation, fig_discrimination

__all__ = [
    "FIGURES",
    "detector_counts",
    "enabled_detectors",
    "fig_adaptation",
    "fig_contact_location",
    "fig_discrimination",
    "fig_detection",
    "fig_path3d",
    "fig_tracking",
    "fig_wrench",
    "plotted_detectors",
    "robust_limits",
    "save_figure",
    "save_run_figures",
    "write_index",
]
