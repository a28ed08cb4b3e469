"""Wind figures: the discrimination (wind, aerodynamic and contact force, each estimated beside its
truth) and the model's terms learnt online."""

from __future__ import annotations

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from .figures import (
    _ACTUAL,
    _RC,
    _TRUTH,
    MIN_SPAN,
    STARTUP_S,
    _apply_limits,
    _caption,
    _col,
    _figure_legend,
    _mask,
    _new_figure,
    _no_data,
    _set_time_limits,
    _shade,
    _shade_contact,
    _spans,
    _startup_text,
    _time,
    _time_axes,
    _vec,
    robust_limits,
)

__all__ = ["fig_adaptation", "fig_discrimination", "has_adaptation", "has_discrimination"]

#: the learnt terms (``est_model_scale_*``), their symbols, and the panel each is drawn in
_TERMS = (("thrust", "g_T (thrust, force balance)", 0, "tab:blue"),
          ("power", "g_P (power)", 0, "tab:orange"),
          ("rotor_drag", "s_R (rotor drag)", 1, "tab:green"),
          ("body_drag", "s_B (body drag)", 1, "tab:purple"),
          ("inflow", "g_λ (inflow term)", 1, "tab:brown"))
_LEARNING = {"facecolor": "tab:green", "alpha": 0.12, "edgecolor": "none"}


def fig_discrimination(df: pd.DataFrame, title: str | None = None) -> Figure:
    """Wind (m/s, world NED), aerodynamic force and contact force (N, world), estimated vs true.

    Three rows of x, y, z panels (NED, z down), and a fourth with the wind estimation error
    ``estimate − truth`` when the log has the true wind; contact spans shaded. Y limits:
    :func:`~aerowrench.plots.figures.robust_limits` of the estimates after the start-up
    (:data:`~aerowrench.plots.figures.STARTUP_S`: the wind filter converging from zero does not
    set the wind axes) with the truth in full, floors of 1 m/s and 1 N. Needs the
    ``est_wind_W_*``, ``est_f_aero_W_*``, ``est_f_contact_W_*`` columns of a wind-estimation run.
    """
    t = _time(df)
    contact = _mask(df, "true_contact")
    spans = _spans(t, contact) if contact is not None else []
    rows = [("est_wind_W", "true_wind_W", "wind", "m/s"),
            ("est_f_aero_W", "true_f_aero_W", "aerodynamic force", "N"),
            ("est_f_contact_W", "true_f_contact_W", "contact force", "N")]
    w_est, w_true = _vec(df, "est_wind_W"), _vec(df, "true_wind_W")
    has_err = w_est is not None and w_true is not None
    with matplotlib.rc_context(_RC):
        fig = _new_figure((11.0, 7.5 + 1.8 * has_err), title)
        gs = fig.add_gridspec(3 + int(has_err), 3)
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
                    _no_data(ax, "no data")
                    continue
                _apply_limits(ax, robust_limits(None if est is None else est[:, c], t=t,
                                                startup_s=STARTUP_S,
                                                include=[None if true is None else true[:, c]],
                                                min_span=MIN_SPAN[unit]), unit,
                              data=[None if est is None else est[:, c]])
        if has_err:
            err = w_est - w_true
            for c, comp in enumerate("xyz"):
                ax = fig.add_subplot(gs[3, c], sharex=axes[0])
                axes.append(ax)
                _shade_contact(ax, spans)
                ax.plot(t, err[:, c], color="tab:red", linewidth=1.1, label="estimation error")
                ax.axhline(0.0, color="0.3", linewidth=0.7)
                ax.set_ylabel(f"ŵ_{comp} − w_{comp} (m/s)")
                if c == 0:
                    ax.set_title("wind estimation error (estimate − truth)", loc="left")
                _apply_limits(ax, robust_limits(err[:, c], t=t, startup_s=STARTUP_S, include=[0.0],
                                                min_span=MIN_SPAN["m/s"], center=0.0), "m/s",
                              data=[err[:, c]])
        for ax in axes:
            _set_time_limits(ax, t)
        _time_axes(axes)
        fig.align_ylabels(axes)
        _figure_legend(fig, axes)
        _caption(fig, f"Y limits: 0.5–99.5 % of the estimates after the first {_startup_text(t)} "
                      "(the filter converging), truth in full, at least the span floor.")
    return fig


def has_discrimination(df: pd.DataFrame) -> bool:
    """Whether a log carries the wind-estimation columns."""
    return all(f"est_f_contact_W_{c}" in df.columns for c in "xyz") and np.isfinite(
        df[["est_wind_W_x"]].to_numpy()).all()


def has_adaptation(df: pd.DataFrame) -> bool:
    """Whether a log carries the learnt terms of online adaptation (``est_model_scale_*``)."""
    return all(f"est_model_scale_{c}" in df.columns for c, *_ in _TERMS)


def fig_adaptation(df: pd.DataFrame, title: str | None = None) -> Figure:
    """The aerodynamic model's terms learnt online, as factors on the fitted model (1: as fitted).

    Top: the force-balance gain ``g_T`` and the power gain ``g_P``; bottom: the rotor and body drag
    scales ``s_R``, ``s_B`` and the inflow term ``g_λ`` (these two equal to ``s_R`` and 1 unless
    the drag is learnt, ``[wind] adapt_drag``), each with its ±1-sigma band where the log has
    ``est_model_scale_std_*``. Shaded green: the samples the drag and the inflow
    term learnt from (``est_drag_learnt`` rising); grey: contact (true), where the log has it.
    Needs the ``est_model_scale_*`` columns of a run that adapts (:func:`has_adaptation`).
    """
    t = _time(df)
    contact = _mask(df, "true_contact")
    spans = _spans(t, contact) if contact is not None else []
    learnt = _col(df, "est_drag_learnt")
    learning = _spans(t, np.r_[False, np.diff(learnt) > 0]) if learnt is not None else []
    with matplotlib.rc_context(_RC):
        fig = _new_figure((9.0, 5.6), title)
        axes = [fig.add_subplot(2, 1, 1)]
        axes.append(fig.add_subplot(2, 1, 2, sharex=axes[0]))
        for ax in axes:
            _shade_contact(ax, spans)
            ax.axhline(1.0, color="0.3", linewidth=0.7)
        _shade(axes[1], learning, _LEARNING, label="drag learning")
        for comp, label, row, color in _TERMS:
            v, sd = _col(df, f"est_model_scale_{comp}"), _col(df, f"est_model_scale_std_{comp}")
            if v is None:
                continue
            axes[row].plot(t, v, color=color, linewidth=1.2, label=label)
            if sd is not None:  # ±1 sigma of the logarithm
                axes[row].fill_between(t, v * np.exp(-sd), v * np.exp(sd), color=color, alpha=0.12,
                                       linewidth=0)
        axes[0].set_ylabel("gain (× model)")
        axes[0].set_title("force balance and power", loc="left")
        axes[1].set_ylabel("scale (× model)")
        axes[1].set_title("drag and inflow" + ("" if learnt is None or learnt[-1] > 0 else
                                               ": not learnt on this flight"), loc="left")
        for ax in axes:
            _set_time_limits(ax, t)
        _time_axes(axes)
        fig.align_ylabels(axes)
        _figure_legend(fig, axes, ncols=4)
        done = "" if learnt is None else f" Drag learnt from {learnt[-1]:.1f} s of flight."
        _caption(fig, "Online adaptation: the aerodynamic model's terms as factors on the fitted model "
                      f"(1: as fitted), bands ±1 sigma.{done}")
    return fig
