"""Publication-style figures of aerowrench run logs.

Every ``fig_*`` function takes a run-log DataFrame (see :mod:`aerowrench.sim.schema`)
and returns a :class:`matplotlib.figure.Figure`; nothing is shown and pyplot's
global state is not touched. :func:`save_figure` / :func:`save_run_figures`
write figures atomically and :func:`write_index` writes a Markdown index of
several runs.
"""

from __future__ import annotations

from aerowrench.plots.contact import fig_contact_location
from aerowrench.plots.figures import (
    FIGURES,
    fig_detection,
    fig_path3d,
    fig_tracking,
    fig_wrench,
    save_figure,
    save_run_figures,
    write_index,
)
from aerowrench.plots.wind import fig_discrimination

__all__ = [
    "FIGURES",
    "fig_contact_location",
    "fig_discrimination",
    "fig_detection",
    "fig_path3d",
    "fig_tracking",
    "fig_wrench",
    "save_figure",
    "save_run_figures",
    "write_index",
]
