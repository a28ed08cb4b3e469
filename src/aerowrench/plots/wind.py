"""Discrimination figure: wind, aerodynamic and contact force, each estimated beside its truth."""

from __future__ import annotations

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from .figures import (
    _ACTUAL,
    _RC,
    _TRUTH,
    _figure_legend,
    _mask,
    _new_figure,
    _set_time_limits,
    _shade_contact,
    _spans,
    _time,
    _time_axes,
    _vec,
)

__all__ = ["fig_discrimination"]


def fig_discrimination(df: pd.DataFrame, title: str | None = None) -> Figure:
    """Wind (m/s, world NED), aerodynamic force and contact force (N, world), estimated vs true.

    Three rows of x, y, z panels; contact spans shaded. Needs the ``est_wind_W_*``,
    ``est_f_aero_W_*``, ``est_f_contact_W_*`` columns of a wind-estimation run.
    """
    t = _time(df)
    contact = _mask(df, "true_contact")
    spans = _spans(t, contact) if contact is not None else []
    rows = [("est_wind_W", "true_wind_W", "wind", "m/s"),
            ("est_f_aero_W", "true_f_aero_W", "aerodynamic force", "N"),
            ("est_f_contact_W", "true_f_contact_W", "contact force", "N")]
    with matplotlib.rc_context(_RC):
        fig = _new_figure((11.0, 7.5), title)
        gs = fig.add_gridspec(3, 3)
        axes = []
        for r, (eb, tb, name, unit) in enumerate(rows):
            est, true = _vec(df, eb), _vec(df, tb)
            for c, comp in enumerate("xyz"):
                ax = fig.add_subplot(gs[r, c], sharex=axes[0] if axes else None)
                axes.append(ax)
                _shade_contact(ax, spans)
                for values, style, label in ((est, _ACTUAL, "estimated"), (true, _TRUTH, "true")):
                    if values is not None:
                        ax.plot(t, values[:, c], label=label, **style)
                down = ", down" if comp == "z" else ""
                ax.set_ylabel(f"{name} {comp} ({unit}{down})")
                if r == 0:
                    ax.set_title(f"{comp} (world NED)")
                if est is None and true is None:
                    ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center")
        for ax in axes:
            _set_time_limits(ax, t)
        _time_axes(axes)
        fig.align_ylabels(axes)
        _figure_legend(fig, axes)
    return fig


def has_discrimination(df: pd.DataFrame) -> bool:
    """Whether a log carries the wind-estimation columns."""
    return all(f"est_f_contact_W_{c}" in df.columns for c in "xyz") and np.isfinite(
        df[["est_wind_W_x"]].to_numpy()).all()
