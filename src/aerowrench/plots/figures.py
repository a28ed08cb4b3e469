"""Figures of one run log, atomic figure saving and a Markdown index of runs.

The figures are built on :class:`matplotlib.figure.Figure` directly, so this
module never imports :mod:`matplotlib.pyplot`, never selects a backend and
never shows anything: saving picks the Agg (PNG) or PDF canvas from the file
suffix. All functions accept logs with optional columns missing (real flight
logs have no ``true_*`` and usually no ``ref_*`` columns) and plot what exists.

Conventions (SPEC §1): SI units, world frame NED, body frame FRD, quaternions
(w, x, y, z) mapping body to world. One vertical convention in every figure of
a position: **altitude up**, ``h = −z`` (NED z is down), in
:func:`fig_tracking` and :func:`fig_path3d` alike. Forces and the wind keep
their NED components (z down), as the axis labels say.

Axis limits are robust (:func:`robust_limits`): the estimates' outer 0.5 % and,
for estimates, the first :data:`STARTUP_S` seconds (the estimators converging)
do not set them; truths, references and thresholds are always inside. A panel
whose data span less than a physical floor (:data:`MIN_SPAN`) is drawn on that
floor and says so, so that noise is not blown up to look like a signal.

Style used throughout: the vehicle's actual motion and the estimator's output
are solid blue, ground truth and references are dashed black, thresholds are
dashed red and time spans where a contact truly acts (``true_contact``) are
shaded grey.
"""

from __future__ import annotations

import numbers
import os
import re
import secrets
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from aerowrench.rotations import rpy_from_quat

__all__ = [
    "FIGURES",
    "MIN_SPAN",
    "STARTUP_S",
    "detector_counts",
    "enabled_detectors",
    "fig_tracking",
    "fig_wrench",
    "fig_detection",
    "fig_path3d",
    "plotted_detectors",
    "robust_limits",
    "save_figure",
    "save_run_figures",
    "write_index",
]

XYZ = ("x", "y", "z")
WXYZ = ("w", "x", "y", "z")

#: 5 cm tracking-error guide line of :func:`fig_tracking`, in metres.
TRACKING_TOL_M = 0.05
#: Start-up time (s) whose estimates do not set axis limits: the estimators' arm time (wind
#: filter) and about 3/K of the wrench estimator; at most a quarter of the run.
STARTUP_S = 1.5
#: Percentiles of noisy series (estimates, measurements) that set axis limits.
ROBUST_Q = (0.5, 99.5)
#: Smallest y span of a panel, by quantity: the scale on which noise is shown as noise. Force
#: 1 N (about twice the contact detectors' force floor, 10 % of the seed vehicle's weight),
#: torque 0.1 N·m (half the seed detector's 0.2 N·m threshold), wind 1 m/s, position 0.1 m
#: (twice the 5 cm tracking tolerance), attitude 2°.
MIN_SPAN = {"N": 1.0, "N·m": 0.1, "m/s": 1.0, "m": 0.1, "deg": 2.0}
#: Pseudo-detectors: decisions logged like detectors but drawn apart (not as detectors).
DECISIONS = {"contact": "fused contact decision", "landed": "landed (ground state)"}

_ACTUAL = {"color": "tab:blue", "linestyle": "-", "linewidth": 1.3}
_TRUTH = {"color": "0.1", "linestyle": "--", "linewidth": 1.1}
_THRESH = {"color": "tab:red", "linestyle": "--", "linewidth": 1.1}
_CONTACT = {"facecolor": "0.55", "alpha": 0.22, "edgecolor": "none"}
_FLAG = {"facecolor": "tab:red", "alpha": 0.85, "edgecolor": "none"}
_COMP = {"x": "tab:purple", "y": "tab:orange", "z": "tab:green"}
#: Statistic colours for known detectors; others cycle through _DET_CYCLE.
_DET_COLORS = {"seed": "tab:blue", "chi2": "tab:green", "nis": "tab:purple", "power": "tab:brown"}
_DET_CYCLE = ("tab:olive", "tab:cyan", "tab:pink", "tab:gray")
_DET_LABELS = {
    "seed": "‖m_B − m̂_ext‖ (N·m)",
    "chi2": "Mahalanobis d² (–)",
    "nis": "force NIS (–)",
    "power": "averaged power NIS (–)",
}

#: Paper-like rc settings, applied only while a figure is being built.
_RC = {
    "font.size": 9.0,
    "axes.titlesize": 9.5,
    "axes.labelsize": 9.0,
    "legend.fontsize": 8.5,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "axes.grid": True,
    "grid.alpha": 0.35,
    "grid.linewidth": 0.6,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.frameon": False,
    "figure.dpi": 100.0,
}

_SUFFIXES = {".png": "png", ".pdf": "pdf"}
#: File mode of written figures and indexes: readable by everyone, like any document.
FILE_MODE = 0o644


# --------------------------------------------------------------------------- column helpers


def _time(df: pd.DataFrame) -> np.ndarray:
    """Time axis in seconds: column ``t``, else the row number."""
    if "t" in df.columns:
        return df["t"].to_numpy(dtype=float)
    return np.arange(len(df), dtype=float)


def _col(df: pd.DataFrame, name: str) -> np.ndarray | None:
    """Column ``name`` as a float array, or None when absent."""
    if name not in df.columns:
        return None
    return pd.to_numeric(df[name], errors="coerce").to_numpy(dtype=float)


def _vec(df: pd.DataFrame, base: str, comps: Sequence[str] = XYZ) -> np.ndarray | None:
    """Columns ``base_<comp>`` stacked to shape (n, len(comps)); None unless all exist."""
    cols = [f"{base}_{c}" for c in comps]
    if not all(c in df.columns for c in cols):
        return None
    return np.column_stack([_col(df, c) for c in cols])


def _mask(df: pd.DataFrame, name: str) -> np.ndarray | None:
    """Boolean column ``name`` (NaN/NA read as False), or None when absent."""
    values = _col(df, name)
    if values is None:
        return None
    return np.nan_to_num(values, nan=0.0) != 0.0


def _first(df: pd.DataFrame, bases: Iterable[str], comps: Sequence[str] = XYZ):
    """The first of ``bases`` whose columns all exist: ``(base, array)`` or ``(None, None)``."""
    for base in bases:
        values = _vec(df, base, comps)
        if values is not None:
            return base, values
    return None, None


def _source_label(base: str | None) -> str:
    if base is None:
        return ""
    if base.startswith("true_"):
        return "actual (true)"
    if base.startswith("meas_"):
        return "actual (state estimate)"
    return "actual"


def _spans(t: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    """Time spans ``[t_start, t_end)`` where ``mask`` holds; sample i covers ``[t_i, t_{i+1})``."""
    n = len(mask)
    if n == 0 or not mask.any():
        return []
    edges = np.diff(mask.astype(np.int8), prepend=0, append=0)
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)
    dt = float(np.nanmedian(np.diff(t))) if n > 1 else 0.0
    if not np.isfinite(dt):
        dt = 0.0
    t_end = np.append(t, t[-1] + dt)
    return [(float(t[a]), float(t_end[b])) for a, b in zip(starts, ends, strict=True)]


def _shade(
    ax: Axes,
    spans: Sequence[tuple[float, float]],
    style: Mapping[str, Any],
    label: str | None = None,
    y: tuple[float, float] = (0.0, 1.0),
) -> PolyCollection | None:
    """Shade ``spans`` over the axes height fraction ``y`` as one collection."""
    if not spans:
        return None
    y0, y1 = y
    rects = [[(a, y0), (b, y0), (b, y1), (a, y1)] for a, b in spans]
    coll = PolyCollection(
        rects, transform=ax.get_xaxis_transform(), label=label, zorder=0.5, **style
    )
    ax.add_collection(coll, autolim=False)
    return coll


def _shade_contact(ax: Axes, spans: Sequence[tuple[float, float]]) -> None:
    _shade(ax, spans, _CONTACT, label="contact (true)")


def _unwrap_deg(a: np.ndarray) -> np.ndarray:
    """Unwrap an angle series in degrees, skipping non-finite samples."""
    out = np.array(a, dtype=float)
    ok = np.isfinite(out)
    if ok.any():
        out[ok] = np.rad2deg(np.unwrap(np.deg2rad(out[ok])))
    return out


def _first_finite(a: np.ndarray) -> float | None:
    ok = np.flatnonzero(np.isfinite(a))
    return float(a[ok[0]]) if ok.size else None


# --------------------------------------------------------------------------- axis limits


def _startup_end(t: np.ndarray, startup_s: float) -> float:
    """End (s) of the start-up window: ``startup_s`` after the first sample, at most a quarter
    of the run."""
    ok = t[np.isfinite(t)]
    if not ok.size:
        return -np.inf
    return float(ok.min() + min(startup_s, 0.25 * (ok.max() - ok.min())))


def _startup_text(t: np.ndarray) -> str:
    """The start-up window of a run, for captions: ``"1.5 s"`` (shorter for short runs)."""
    ok = t[np.isfinite(t)]
    skip = _startup_end(t, STARTUP_S) - float(ok.min()) if ok.size else 0.0
    return f"{skip:.2g} s"


def robust_limits(
    *series: Any,
    t: np.ndarray | None = None,
    startup_s: float = 0.0,
    include: Iterable[Any] = (),
    q: tuple[float, float] = ROBUST_Q,
    margin: float = 0.08,
    min_span: float = 0.0,
    center: float | None = None,
) -> tuple[float, float, bool]:
    """Y limits that a spike or a start-up transient does not set.

    Parameters
    ----------
    *series : array_like
        Noisy series (estimates, measurements), each of shape (n,) or (n, k) with ``n = len(t)``
        when ``t`` is given. Their ``q`` percentiles, over the samples after the start-up
        window, set the limits; non-finite samples are ignored.
    t : (n,) array, s, optional
        Time of the samples of ``series``; needed for ``startup_s``.
    startup_s : float, s, default 0
        Samples before ``t[0] + startup_s`` (at most a quarter of the run) are ignored.
    include : iterable of array_like or float
        Values always inside the limits, in full: truths, references, thresholds.
    q : (float, float), default (0.5, 99.5)
        Lower and upper percentiles of ``series``.
    margin : float, default 0.08
        Fraction of the span added on each side.
    min_span : float, default 0
        Smallest span (before the margin), in the data's unit; a narrower range is widened to
        it around its middle (or around ``center``).
    center : float, optional
        Centre of a range widened to ``min_span`` (e.g. 0 for an error); default its middle.

    Returns
    -------
    (float, float, bool)
        Lower and upper limit, and whether the ``min_span`` floor set them (the data alone span
        less: noise only).
    """
    lo, hi = np.inf, -np.inf
    if t is not None:
        t = np.asarray(t, dtype=float)
        keep = t >= _startup_end(t, startup_s) if startup_s > 0 else np.ones(t.shape, bool)
    for s in series:
        if s is None:
            continue
        a = np.asarray(s, dtype=float)
        if t is not None and a.shape[:1] == t.shape and not keep.all():
            a = a[keep] if keep.any() else a
        a = a[np.isfinite(a)]
        if a.size:
            lo = min(lo, float(np.percentile(a, q[0])))
            hi = max(hi, float(np.percentile(a, q[1])))
    for v in include:
        if v is None:
            continue
        a = np.asarray(v, dtype=float).ravel()
        a = a[np.isfinite(a)]
        if a.size:
            lo, hi = min(lo, float(a.min())), max(hi, float(a.max()))
    if not (np.isfinite(lo) and np.isfinite(hi)):
        half = 0.5 * (min_span or 1.0)
        c = 0.0 if center is None else center
        return c - half, c + half, bool(min_span)
    floored = hi - lo < min_span
    if floored:
        c = 0.5 * (lo + hi) if center is None else center
        half = max(0.5 * min_span, c - lo, hi - c)
        lo, hi = c - half, c + half
    pad = margin * (hi - lo) if hi > lo else max(abs(hi), 1.0) * margin
    return lo - pad, hi + pad, bool(floored)


def _note(ax: Axes, text: str, x: float = 0.995) -> None:
    ax.text(x, 0.96, text, transform=ax.transAxes, ha="right" if x > 0.5 else "left", va="top",
            fontsize=7, color="0.35", zorder=6)


def _apply_limits(ax: Axes, limits: tuple[float, float, bool], unit: str | None = None,
                  data: Iterable[Any] = ()) -> None:
    """Set the y limits. A panel on its floor says so (top right); a panel where samples of
    ``data`` lie beyond the limits says how many (top left)."""
    lo, hi, floored = limits
    if hi > lo:
        ax.set_ylim(lo, hi)
    if floored and unit:
        span = MIN_SPAN.get(unit)
        _note(ax, f"axis span floor {span:g} {unit}" if span else "axis span floor")
    n = out = 0
    for d in data:
        if d is None:
            continue
        a = np.asarray(d, dtype=float)
        a = a[np.isfinite(a)]
        n += a.size
        out += int(np.count_nonzero((a < lo) | (a > hi)))
    if out:
        _note(ax, f"{100.0 * out / n:.1f} % of samples off scale", x=0.005)


# --------------------------------------------------------------------------- figure helpers


def _new_figure(figsize: tuple[float, float], title: str | None) -> Figure:
    fig = Figure(figsize=figsize, layout="constrained")
    if title:
        fig.suptitle(title)
    return fig


def _caption(fig: Figure, text: str) -> None:
    """A caption under the figure (what the axes show and how they are scaled).

    It goes into the figure legend's title when the figure has a legend below its axes (the
    two would overlap otherwise), else into the bottom label of the figure.
    """
    for leg in fig.legends:
        if leg.get_title().get_text() == "":
            leg.set_title(text, prop={"size": 7.5})
            leg.get_title().set_color("0.3")
            return
    fig.supxlabel(text, fontsize=7.5, color="0.3")


def _no_data(ax: Axes, message: str) -> None:
    ax.text(0.5, 0.5, message, transform=ax.transAxes, ha="center", va="center", color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.grid(False)


def _figure_legend(fig: Figure, axes: Iterable[Axes], ncols: int = 5) -> None:
    """One legend below the axes (clear of the title) with each label once."""
    seen: dict[str, Any] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if label and not label.startswith("_") and label not in seen:
                seen[label] = handle
    if seen:
        fig.legend(
            list(seen.values()),
            list(seen.keys()),
            loc="outside lower center",
            ncols=min(ncols, len(seen)),
        )


def _time_axes(axes: Sequence[Axes]) -> None:
    """Label the bottom axes of each column with time and hide inner x tick labels."""
    for ax in axes:
        spec = ax.get_subplotspec()
        if spec is not None and spec.is_last_row():
            ax.set_xlabel("time (s)")
        else:
            ax.tick_params(labelbottom=False)


def _set_time_limits(ax: Axes, t: np.ndarray) -> None:
    ok = t[np.isfinite(t)]
    if ok.size and ok.max() > ok.min():
        ax.set_xlim(float(ok.min()), float(ok.max()))


def _altitude(p_W: np.ndarray | None) -> np.ndarray | None:
    """Altitude ``h = −z`` (m, up) of NED positions (n, 3)."""
    return None if p_W is None else -p_W[:, 2]


# --------------------------------------------------------------------------- figures


def fig_tracking(df: pd.DataFrame, title: str | None = None) -> Figure:
    """Position and attitude tracking of one run.

    Left column: north and east position and the altitude ``h = −z`` (up, the
    convention of :func:`fig_path3d`), the actual one (``true_p_W_*``, or
    ``meas_p_W_*`` for real logs) solid against the reference ``ref_p_W_*``
    dashed. Right column: roll, pitch and yaw in degrees from ``true_q_WB_*``
    (else ``meas_q_WB_*``), with the reference yaw ``ref_yaw`` dashed. A bottom
    panel spanning both columns shows the position-error norm with a dashed
    5 cm guide line. Time spans with ``true_contact`` are shaded. Y limits:
    :func:`robust_limits` of the actual motion with the reference in full and
    floors of 0.1 m and 2° (:data:`MIN_SPAN`).

    Parameters
    ----------
    df : pandas.DataFrame
        Run log (see :mod:`aerowrench.sim.schema`). Missing optional columns are
        skipped: a column of panels is drawn only when its data exist and the
        error panel only when both an actual and a reference position exist.
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        Up to 7 axes: north, east, altitude (left), roll, pitch, yaw (right),
        error norm (bottom). A single placeholder axes when the log has none of
        the data.
    """
    t = _time(df)
    p_base, p = _first(df, ("true_p_W", "meas_p_W"))
    p_ref = _vec(df, "ref_p_W")
    q_base, q = _first(df, ("true_q_WB", "meas_q_WB"), WXYZ)
    yaw_ref = _col(df, "ref_yaw")
    contact = _mask(df, "true_contact")
    spans = _spans(t, contact) if contact is not None else []

    has_pos = p is not None or p_ref is not None
    has_att = q is not None or yaw_ref is not None
    has_err = p is not None and p_ref is not None

    with matplotlib.rc_context(_RC):
        ncols = int(has_pos) + int(has_att)
        fig = _new_figure((10.0 if ncols > 1 else 6.0, 8.3 if has_err else 6.8), title)
        if ncols == 0:
            _no_data(fig.add_subplot(), "no position or attitude columns in log")
            return fig
        gs = fig.add_gridspec(3 + int(has_err), ncols)
        axes: list[Axes] = []
        share: Axes | None = None

        def new_ax(spec) -> Axes:
            nonlocal share
            ax = fig.add_subplot(spec, sharex=share)
            share = share or ax
            axes.append(ax)
            return ax

        col = 0
        if has_pos:
            ylabels = ("north, x (m)", "east, y (m)", "altitude, −z (m, up)")
            for i in range(3):
                ax = new_ax(gs[i, col])
                _shade_contact(ax, spans)
                a = None if p is None else (p[:, i] if i < 2 else _altitude(p))
                r = None if p_ref is None else (p_ref[:, i] if i < 2 else _altitude(p_ref))
                if a is not None:
                    ax.plot(t, a, label=_source_label(p_base), **_ACTUAL)
                if r is not None:
                    ax.plot(t, r, label="reference", **_TRUTH)
                ax.set_ylabel(ylabels[i])
                _apply_limits(ax, robust_limits(a, include=[r], min_span=MIN_SPAN["m"]), "m")
            axes[0].set_title("position, world NED (altitude up)")
            col += 1
        if has_att:
            rpy = np.rad2deg(rpy_from_quat(q)) if q is not None else None
            ylabels = ("roll (deg)", "pitch (deg)", "yaw (deg)")
            for i in range(3):
                ax = new_ax(gs[i, col])
                _shade_contact(ax, spans)
                if i == 0:
                    ax.set_title("attitude, body FRD w.r.t. NED (Z-Y-X Euler)")
                a = ref_deg = None
                if i < 2:
                    if rpy is not None:
                        a = rpy[:, i]
                        ax.plot(t, a, label=_source_label(q_base), **_ACTUAL)
                else:
                    ref_deg = _unwrap_deg(np.rad2deg(yaw_ref)) if yaw_ref is not None else None
                    if rpy is not None:
                        a = _unwrap_deg(rpy[:, 2])
                        # put the actual yaw on the reference's 360° branch
                        a0 = _first_finite(a)
                        r0 = _first_finite(ref_deg) if ref_deg is not None else None
                        if a0 is not None and r0 is not None:
                            a = a + 360.0 * np.round((r0 - a0) / 360.0)
                        ax.plot(t, a, label=_source_label(q_base), **_ACTUAL)
                    if ref_deg is not None:
                        ax.plot(t, ref_deg, label="reference", **_TRUTH)
                ax.set_ylabel(ylabels[i])
                _apply_limits(ax, robust_limits(a, include=[ref_deg], min_span=MIN_SPAN["deg"]),
                              "deg")
        if has_err:
            ax = new_ax(gs[3, :])
            _shade_contact(ax, spans)
            err = np.linalg.norm(p - p_ref, axis=1)
            ax.plot(t, err, label="_error", **_ACTUAL)
            ax.axhline(TRACKING_TOL_M, label="5 cm", **_THRESH)
            ax.set_ylabel("‖p − p_ref‖ (m)")
            _, hi, _ = robust_limits(err, include=[0.0, 2.0 * TRACKING_TOL_M])
            ax.set_ylim(0.0, hi)
            ax.set_title("position error norm")

        for ax in axes:
            _set_time_limits(ax, t)
        _time_axes(axes)
        fig.align_ylabels(axes)
        _figure_legend(fig, axes)
        _caption(fig, "Altitude up (h = −z of NED), as in path3d.png. Y limits: 0.5–99.5 % of the "
                      "actual motion, reference in full, at least the span floor.")
    return fig


def _error_limits(e: np.ndarray, t: np.ndarray, unit: str) -> tuple[float, float, bool]:
    return robust_limits(e, t=t, startup_s=STARTUP_S, include=[0.0], min_span=MIN_SPAN[unit],
                         center=0.0)


def _plot_error(ax: Axes, t: np.ndarray, err: np.ndarray, sym: str, unit: str) -> None:
    """Components x, y, z of an estimation error (estimate − truth) on one axes."""
    for i, c in enumerate(XYZ):
        ax.plot(t, err[:, i], color=_COMP[c], linewidth=1.0, label=f"error {c}")
    ax.axhline(0.0, color="0.3", linewidth=0.7)
    ax.set_ylabel(f"{sym}̂ − {sym} ({unit})")
    _apply_limits(ax, _error_limits(err, t, unit), unit, data=[err])


def fig_wrench(df: pd.DataFrame, title: str | None = None) -> Figure:
    """Estimated against true external wrench of one run, and the estimation error.

    Left column: external force in the world frame (``est_f_ext_W_*`` solid,
    ``true_f_ext_W_*`` dashed), components x, y, z (NED, z down) and the norm;
    below, when both exist, the error ``estimate − truth`` (x, y, z). Right
    column: the same for the external torque in the body frame
    (``*_m_ext_B_*``). Time spans with ``true_contact`` are shaded. Y limits:
    :func:`robust_limits` of the estimate after :data:`STARTUP_S` with the
    truth in full, floors of 1 N and 0.1 N·m (:data:`MIN_SPAN`).

    Parameters
    ----------
    df : pandas.DataFrame
        Run log (see :mod:`aerowrench.sim.schema`). A column of panels is drawn
        when its estimated or its true columns exist.
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        4 axes per wrench part present, 5 with the error panel (10 with force
        and torque and their truths), or a single placeholder axes when the log
        has no wrench columns.
    """
    t = _time(df)
    contact = _mask(df, "true_contact")
    spans = _spans(t, contact) if contact is not None else []
    parts = []
    for est_base, true_base, sym, unit, heading in (
        ("est_f_ext_W", "true_f_ext_W", "f", "N", "external force, world NED"),
        ("est_m_ext_B", "true_m_ext_B", "m", "N·m", "external torque, body FRD"),
    ):
        est, true = _vec(df, est_base), _vec(df, true_base)
        if est is not None or true is not None:
            parts.append((est, true, sym, unit, heading))

    with matplotlib.rc_context(_RC):
        has_err = any(e is not None and tr is not None for e, tr, *_ in parts)
        nrows = 4 + int(has_err)
        fig = _new_figure((10.0 if len(parts) > 1 else 6.0, 7.5 + 1.5 * has_err), title)
        if not parts:
            _no_data(fig.add_subplot(), "no external-wrench columns in log")
            return fig
        gs = fig.add_gridspec(nrows, len(parts))
        axes: list[Axes] = []
        for col, (est, true, sym, unit, heading) in enumerate(parts):
            comp_labels = (f"{sym}_x", f"{sym}_y", f"{sym}_z", f"‖{sym}‖")
            for i in range(4):
                ax = fig.add_subplot(gs[i, col], sharex=axes[0] if axes else None)
                axes.append(ax)
                _shade_contact(ax, spans)
                ys = {}
                for values, style, label in ((est, _ACTUAL, "estimated"), (true, _TRUTH, "true")):
                    if values is None:
                        continue
                    y = values[:, i] if i < 3 else np.linalg.norm(values, axis=1)
                    ys[label] = y
                    ax.plot(t, y, label=label, **style)
                suffix = ", down" if (i == 2 and sym == "f") else ""
                ax.set_ylabel(f"{comp_labels[i]} ({unit}{suffix})")
                if i == 0:
                    ax.set_title(heading)
                inc = [ys.get("true")] + ([0.0] if i == 3 else [])
                lim = robust_limits(ys.get("estimated"), t=t, startup_s=STARTUP_S, include=inc,
                                    min_span=MIN_SPAN[unit], center=None)
                if i == 3:
                    lim = (0.0, lim[1], lim[2])
                _apply_limits(ax, lim, unit, data=[ys.get("estimated")])
            if has_err:
                ax = fig.add_subplot(gs[4, col], sharex=axes[0])
                axes.append(ax)
                _shade_contact(ax, spans)
                if est is not None and true is not None:
                    _plot_error(ax, t, est - true, sym, unit)
                    ax.set_title(f"estimation error, {heading.split(',')[0].split()[-1]}")
                else:
                    _no_data(ax, "no truth in log")
        for ax in axes:
            _set_time_limits(ax, t)
        _time_axes(axes)
        fig.align_ylabels(axes)
        _figure_legend(fig, axes, ncols=6)
        _caption(fig, f"Y limits: 0.5–99.5 % of the estimate after the first {_startup_text(t)} "
                      "(start-up), truth in full, at least the span floor; force in NED (z down).")
    return fig


_DET_RE = re.compile(r"^det_(.+)_(stat|threshold|flag)$")


def _detector_names(df: pd.DataFrame) -> list[str]:
    names: list[str] = []
    for col in df.columns:
        m = _DET_RE.match(str(col))
        if m and m.group(1) not in names:
            names.append(m.group(1))
    return names


def _spans_decades(values: np.ndarray, decades: float = 2.0) -> bool:
    pos = values[np.isfinite(values) & (values > 0)]
    return bool(pos.size) and float(pos.max()) > float(pos.min()) * 10.0**decades


def enabled_detectors(observer_config: Any) -> tuple[str, ...]:
    """The detectors an observer configuration actually uses, by log name.

    ``seed`` and ``chi2`` always; in wind (a ``[wind]`` section) also ``nis`` (the wind
    filter's force-innovation test), ``window`` (the windowed onset test, method ``fusion`` with
    ``onset_window`` > 0) and ``power`` only when its ``power_test`` is on. The fused
    ``contact`` flag is a decision, not a detector, and is not listed.

    Parameters
    ----------
    observer_config : aerowrench.observer.ObserverConfig or None
        The run's observer (``SimResult.info["observer_config"]``); None: no wind.

    Returns
    -------
    tuple of str
    """
    wind = getattr(observer_config, "wind", None)
    if wind is None:
        return ("seed", "chi2")
    window = getattr(wind, "method", "fusion") == "fusion" and getattr(wind, "onset_window", 0) > 0
    return (("seed", "chi2", "nis") + (("window",) if window else ())
            + (("power",) if getattr(wind, "power_test", False) else ()))


def plotted_detectors(df: pd.DataFrame, detectors: Iterable[str] | None = None) -> list[str]:
    """The detectors :func:`fig_detection` draws as detectors, in log column order.

    Every ``det_<name>_*`` group of the log except the decisions of :data:`DECISIONS` (the
    fused ``contact`` flag, ``landed``), restricted to ``detectors`` when given (see
    :func:`enabled_detectors`). Without ``detectors``, a detector whose threshold is never
    finite, or that never flags although its statistic is above its threshold while another
    detector flags (so the detectors were armed), is taken as switched off and left out.
    """
    names = [n for n in _detector_names(df) if n not in DECISIONS]
    if detectors is not None:
        keep = set(detectors)
        return [n for n in names if n in keep]
    flags = {n: _mask(df, f"det_{n}_flag") for n in _detector_names(df)}
    out = []
    for n in names:
        stat, thr, flag = _col(df, f"det_{n}_stat"), _col(df, f"det_{n}_threshold"), flags[n]
        if thr is not None and not np.isfinite(thr).any():
            continue
        if flag is not None and not flag.any() and stat is not None and thr is not None:
            armed = np.zeros(len(df), dtype=bool)
            for m, f in flags.items():
                if m != n and f is not None:
                    armed |= f
            with np.errstate(invalid="ignore"):
                if np.any(armed & (stat > thr)):
                    continue
        out.append(n)
    return out


def _positive(df: pd.DataFrame) -> np.ndarray | None:
    """What a detector should flag, as :func:`aerowrench.sim.metrics.compute_metrics` has it:
    the true contact with wind estimation (discrimination), any true disturbance without."""
    wind = "est_wind_W_x" in df.columns
    return _mask(df, "true_contact" if wind else "true_disturbed")


def detector_counts(df: pd.DataFrame, name: str) -> dict[str, Any] | None:
    """Flag figures of one detector (or decision), by the definitions of ``metrics.json``.

    Uses :func:`aerowrench.sim.metrics.edges` and :func:`~aerowrench.sim.metrics.flag_figures`
    and the metrics' latency window, so the numbers are those ``compute_metrics`` writes:
    ``false_stretches`` is ``<name>_false_stretches`` and ``detected`` counts the finite entries
    of ``<name>_detection_latencies_s``.

    Returns
    -------
    dict or None
        ``flag_s`` (s flagged), ``stretches`` (flag-up stretches), ``false_stretches`` and
        ``false_flag_s`` (None without ground truth), ``contacts`` and ``detected`` (contacts
        flagged within ``LATENCY_WINDOW_S`` of their onset; None without ground truth); None
        when the log has no ``det_<name>_flag``.
    """
    from aerowrench.sim.metrics import LATENCY_WINDOW_S, edges, flag_figures

    flag = _mask(df, f"det_{name}_flag")
    if flag is None:
        return None
    t = _time(df)
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    rises, _ = edges(flag)
    out: dict[str, Any] = {"flag_s": float(flag.sum() * dt), "stretches": int(rises.size),
                           "false_stretches": None, "false_flag_s": None, "contacts": None,
                           "detected": None}
    positive, contact = _positive(df), _mask(df, "true_contact")
    if positive is not None and len(t) > 1:
        ff = flag_figures(t, flag, positive)
        out.update(false_stretches=int(ff["false_stretches"]), false_flag_s=float(ff["false_flag_s"]))
    if contact is not None and dt > 0:
        onsets, _ = edges(contact)
        win = int(round(LATENCY_WINDOW_S / dt)) + 1
        out.update(contacts=int(onsets.size),
                   detected=int(sum(bool(flag[k:k + win].any()) for k in onsets)))
    return out


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}es" if word.endswith("ch") else f"{n} {word}s"


def _counts_label(c: Mapping[str, Any]) -> str:
    """Legend text of :func:`detector_counts`: seconds and events, never steps."""
    text = f"flagged {c['flag_s']:.2f} s in {_plural(c['stretches'], 'stretch')}"
    extra = []
    if c["contacts"]:
        extra.append(f"{c['detected']} of {_plural(c['contacts'], 'contact')} detected")
    if c["false_stretches"] is not None:
        extra.append(f"{c['false_stretches']} false ({c['false_flag_s']:.2f} s)")
    return text + ("\n" + "; ".join(extra) if extra else "")


def _disarmed(df: pd.DataFrame) -> np.ndarray | None:
    """Samples where the observer keeps its detectors off: estimate invalid (``est_valid``
    false), rotors saturated (``est_saturated``) or outside the model (``est_model_valid``
    false); None when the log has none of these columns."""
    out = None
    for name, bad in (("est_valid", False), ("est_saturated", True), ("est_model_valid", False)):
        m = _mask(df, name)
        if m is not None:
            m = m if bad else ~m
            out = m if out is None else out | m
    return out


_OFF = {"facecolor": "tab:orange", "alpha": 0.55, "edgecolor": "none"}


def fig_detection(df: pd.DataFrame, title: str | None = None, *,
                  detectors: Iterable[str] | None = None) -> Figure:
    """Contact-detector statistics, thresholds and flags of one run.

    One panel per detector (:func:`plotted_detectors`: columns
    ``det_<name>_stat``, ``det_<name>_threshold``, ``det_<name>_flag``, in
    column order): the statistic against time with its threshold dashed red,
    the flagged time spans as a red rug along the bottom of the panel and the
    true contact spans (``true_contact``) shaded grey for comparison. The y
    axis is logarithmic when the positive values of the statistic span more
    than two decades, and always includes the threshold, so a statistic far
    below it reads as quiet. The legend gives the flagged time in seconds and
    the events as ``metrics.json`` counts them (:func:`detector_counts`); an
    orange band along the top marks samples where the observer keeps the
    detectors off (``est_valid`` false, ``est_saturated``, ``est_model_valid``
    false; they re-arm a while after). Decisions that are not detectors
    (:data:`DECISIONS`: the fused contact flag in wind) are drawn in a thin
    strip below, not as detectors.

    Parameters
    ----------
    df : pandas.DataFrame
        Run log (see :mod:`aerowrench.sim.schema`).
    title : str, optional
        Figure title.
    detectors : iterable of str, optional
        The detectors the run used (:func:`enabled_detectors`); others in the
        log (e.g. a switched-off power test) are not drawn. Default: inferred by
        :func:`plotted_detectors`.

    Returns
    -------
    matplotlib.figure.Figure
        One axes per detector plus one per decision present; a single axes
        with only the true contact spans (and a note) when the log has no
        detector columns.
    """
    t = _time(df)
    contact = _mask(df, "true_contact")
    spans = _spans(t, contact) if contact is not None else []
    names = plotted_detectors(df, detectors)
    off = _disarmed(df)
    off_spans = _spans(t, off) if off is not None else []
    decisions = [n for n in _detector_names(df) if n in DECISIONS and _mask(df, f"det_{n}_flag") is not None]

    with matplotlib.rc_context(_RC):
        fig = _new_figure((9.5, 1.3 + 2.2 * max(1, len(names)) + 0.9 * len(decisions)), title)
        if not names and not decisions:
            ax = fig.add_subplot()
            _shade_contact(ax, spans)
            _set_time_limits(ax, t)
            ax.text(0.5, 0.5, "no detector columns in log", transform=ax.transAxes,
                    ha="center", va="center", color="0.4")
            ax.set_yticks([])
            ax.set_xlabel("time (s)")
            if spans:
                ax.legend(loc="upper right")
            return fig
        gs = fig.add_gridspec(len(names) + len(decisions), 1,
                              height_ratios=[1.0] * len(names) + [0.3] * len(decisions))
        axes: list[Axes] = []
        cycle = iter(_DET_CYCLE * (1 + len(names) // len(_DET_CYCLE)))
        for row, name in enumerate(names):
            ax = fig.add_subplot(gs[row, 0], sharex=axes[0] if axes else None)
            axes.append(ax)
            color = _DET_COLORS.get(name) or next(cycle)
            _shade_contact(ax, spans)
            stat = _col(df, f"det_{name}_stat")
            thr = _col(df, f"det_{name}_threshold")
            counts = detector_counts(df, name)
            _shade(ax, off_spans, _OFF, label="detectors off (invalid, saturated or outside model)",
                   y=(0.94, 1.0))
            log_scale = stat is not None and _spans_decades(stat)
            if stat is not None:
                ax.plot(t, stat, color=color, linewidth=1.2, label="statistic")
            if thr is not None:
                fin = thr[np.isfinite(thr)]
                const = fin.size and np.ptp(fin) <= 1e-12 * max(abs(float(fin[0])), 1.0)
                ax.plot(t, thr, label=f"threshold {fin[0]:.3g}" if const else "threshold", **_THRESH)
            if counts is not None:
                flag = _mask(df, f"det_{name}_flag")
                coll = _shade(ax, _spans(t, flag), _FLAG, label=_counts_label(counts), y=(0.0, 0.06))
                if coll is None:  # never flagged: still say so in the legend
                    ax.fill_between([], [], label=_counts_label(counts), **_FLAG)
            if log_scale:
                ax.set_yscale("log")
                pos = stat[np.isfinite(stat) & (stat > 0)]
                thr_ok = thr[np.isfinite(thr) & (thr > 0)] if thr is not None else np.array([])
                lo = float(np.percentile(pos, ROBUST_Q[0]))
                hi = max(float(np.percentile(pos, ROBUST_Q[1])), float(thr_ok.max()) if thr_ok.size else 0)
                lo = min(lo, float(thr_ok.min()) if thr_ok.size else lo)
                ax.set_ylim(lo / 2.0, hi * 2.0)
            elif stat is not None or thr is not None:
                lo, hi, _ = robust_limits(stat, t=t, startup_s=STARTUP_S, include=[thr, 0.0])
                nonneg = stat is None or not np.any(stat[np.isfinite(stat)] < 0)
                ax.set_ylim(0.0 if nonneg else lo, hi)  # statistics are ≥ 0: start at 0
            ax.set_title(f"detector '{name}'")
            ax.set_ylabel(_DET_LABELS.get(name, f"{name} statistic"))
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
            _set_time_limits(ax, t)
        for k, name in enumerate(decisions):
            ax = fig.add_subplot(gs[len(names) + k, 0], sharex=axes[0] if axes else None)
            axes.append(ax)
            _shade_contact(ax, spans)
            counts = detector_counts(df, name)
            flag = _mask(df, f"det_{name}_flag")
            coll = _shade(ax, _spans(t, flag), _FLAG, label=_counts_label(counts), y=(0.15, 0.85))
            if coll is None:
                ax.fill_between([], [], label=_counts_label(counts), **_FLAG)
            ax.set_yticks([])
            ax.grid(False)
            ax.set_title(f"{DECISIONS[name]} (det_{name}_flag): not a detector", fontsize=8.5)
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
            _set_time_limits(ax, t)
        _time_axes(axes)
        fig.align_ylabels(axes)
        if _positive(df) is not None:
            _caption(fig, "Counts as in metrics.json: false = flag-up stretches farther than 0.5 s "
                          "from every contact (<name>_false_stretches); contacts flagged within 5 s "
                          "of onset.")
        else:
            _caption(fig, "Flagged time and flag-up stretches; the log has no ground truth, so no "
                          "false alarms or detections are counted.")
    return fig


#: A 3-D path is drawn through at most this many of its points (:func:`fig_path3d`).
PATH3D_POINTS = 4000


def fig_path3d(df: pd.DataFrame, title: str | None = None) -> Figure:
    """3-D path of one run, actual against reference, drawn with altitude up.

    NED positions are drawn on a right-handed east/north/up frame: horizontal
    axes east (``y``) and north (``x``), vertical axis the altitude ``h = −z``
    (the convention of :func:`fig_tracking`), so a view from above reads like
    a map. The actual path (``true_p_W_*``, else ``meas_p_W_*``) is solid, the
    reference (``ref_p_W_*``) dashed; start and end of the actual path (or of
    the reference when it is alone) are marked. The three axes share one scale.

    Parameters
    ----------
    df : pandas.DataFrame
        Run log (see :mod:`aerowrench.sim.schema`).
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        One 3-D axes.
    """
    p_base, p = _first(df, ("true_p_W", "meas_p_W"))
    p_ref = _vec(df, "ref_p_W")

    def enu(a: np.ndarray) -> np.ndarray:  # NED (n, 3) -> plotted (east, north, altitude)
        # mplot3d projects every vertex in Python objects: a long path is drawn through at most
        # PATH3D_POINTS of its points (its ends kept), which the eye cannot tell from all of them
        step = -(-len(a) // PATH3D_POINTS)
        if step > 1:
            a = np.concatenate([a[::step], a[-1:]])
        return np.column_stack([a[:, 1], a[:, 0], _altitude(a)])

    with matplotlib.rc_context(_RC):
        fig = _new_figure((6.5, 6.0), title)
        ax = fig.add_subplot(projection="3d")
        ax.set_xlabel("east, y (m)")
        ax.set_ylabel("north, x (m)")
        ax.set_zlabel("altitude, −z (m, up)")
        _caption(fig, "Altitude up (h = −z of NED), as in tracking.png.")
        shown = []
        if p_ref is not None:
            r = enu(p_ref)
            ax.plot(r[:, 0], r[:, 1], r[:, 2], label="reference", **_TRUTH)
            shown.append(r)
        if p is not None:
            a = enu(p)
            ax.plot(a[:, 0], a[:, 1], a[:, 2], label=_source_label(p_base), **_ACTUAL)
            shown.append(a)
        if not shown:
            ax.text2D(0.5, 0.5, "no position columns in log", transform=ax.transAxes,
                      ha="center", va="center", color="0.4")
            return fig
        marked = shown[-1]
        ok = np.flatnonzero(np.isfinite(marked).all(axis=1))
        if ok.size:
            s, e = marked[ok[0]], marked[ok[-1]]
            ax.scatter(*s, marker="o", s=40, color="tab:green", depthshade=False,
                       label="start", zorder=5)
            ax.scatter(*e, marker="s", s=40, color="tab:red", depthshade=False,
                       label="end", zorder=5)
        pts = np.vstack(shown)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if pts.size:
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            center = 0.5 * (lo + hi)
            half = max(0.5 * float((hi - lo).max()), 0.05) * 1.05
            ax.set_xlim(center[0] - half, center[0] + half)
            ax.set_ylim(center[1] - half, center[1] + half)
            ax.set_zlim(center[2] - half, center[2] + half)
            ax.set_box_aspect((1.0, 1.0, 1.0))
        ax.legend(loc="upper left")
    return fig


#: The figures of one run, by name, as written by :func:`save_run_figures`.
FIGURES: dict[str, Callable[..., Figure]] = {
    "tracking": fig_tracking,
    "wrench": fig_wrench,
    "detection": fig_detection,
    "path3d": fig_path3d,
}


# --------------------------------------------------------------------------- writing


def _temp_path(path: Path) -> Path:
    """A fresh hidden name next to ``path`` with the same suffix."""
    return path.with_name(f".{path.stem}.{secrets.token_hex(6)}.tmp{path.suffix}")


def _close(fig: Figure) -> None:
    """Release ``fig``: drop it from pyplot if pyplot manages it (never imports pyplot)."""
    plt = sys.modules.get("matplotlib.pyplot")
    if plt is not None:
        plt.close(fig)


def save_figure(fig: Figure, path: str | os.PathLike[str], dpi: float = 150.0) -> Path:
    """Write ``fig`` to ``path`` atomically and close it.

    The figure is first saved to a temporary file in the destination
    directory with the same suffix, which then replaces ``path`` with
    :func:`os.replace`, so readers never see a partial file. Missing parent
    directories are created. The file is readable by everyone (mode 0644).
    The figure is closed afterwards (also on error): removed from pyplot's
    figure manager when pyplot manages it.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        Figure to write.
    path : str or os.PathLike
        Destination, ending in ``.png`` or ``.pdf`` (case-insensitive).
    dpi : float, default 150
        Resolution of raster output.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        If the suffix is neither ``.png`` nor ``.pdf``.
    """
    path = Path(path)
    try:
        fmt = _SUFFIXES.get(path.suffix.lower())
        if fmt is None:
            raise ValueError(f"unsupported figure format {path.suffix!r} for {path}; "
                             f"use one of {sorted(_SUFFIXES)}")
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = _temp_path(path)
        try:
            fig.savefig(tmp, format=fmt, dpi=dpi)
            os.chmod(tmp, FILE_MODE)
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    finally:
        _close(fig)
    return path


def save_run_figures(
    df: pd.DataFrame,
    out_dir: str | os.PathLike[str],
    prefix: str = "",
    *,
    title: str | None = None,
    dpi: float = 150.0,
    detectors: Iterable[str] | None = None,
) -> dict[str, Path]:
    """Build and write the figures of one run as PNG files (mode 0644).

    Parameters
    ----------
    df : pandas.DataFrame
        Run log (see :mod:`aerowrench.sim.schema`).
    out_dir : str or os.PathLike
        Output directory, created when missing.
    prefix : str, default ""
        Prepended verbatim to each file name: ``f"{prefix}{name}.png"``
        (e.g. ``prefix="run03_"`` gives ``run03_tracking.png``).
    title : str, optional
        Title given to every figure.
    dpi : float, default 150
        Resolution.
    detectors : iterable of str, optional
        The detectors the run used, for ``detection.png``
        (:func:`enabled_detectors` of the run's observer); default inferred
        from the log (:func:`plotted_detectors`).

    Returns
    -------
    dict of str to pathlib.Path
        ``{"tracking", "wrench", "detection", "path3d"}`` (and
        ``"discrimination"`` for runs with wind estimation, ``"adaptation"`` for those that adapt
        the model online) to the written files.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    for name, make in FIGURES.items():
        fig = make(df, title=title, detectors=detectors) if make is fig_detection else make(df, title=title)
        paths[name] = save_figure(fig, out / f"{prefix}{name}.png", dpi=dpi)
    from .wind import fig_adaptation, fig_discrimination, has_adaptation, has_discrimination

    if has_discrimination(df):
        paths["discrimination"] = save_figure(fig_discrimination(df, title=title),
                                              out / f"{prefix}discrimination.png", dpi=dpi)
    if has_adaptation(df):
        paths["adaptation"] = save_figure(fig_adaptation(df, title=title),
                                          out / f"{prefix}adaptation.png", dpi=dpi)
    return paths


def _fmt(value: Any) -> str:
    """Table text of one metric value."""
    if isinstance(value, bool | np.bool_):
        return "yes" if value else "no"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        v = float(value)
        if not np.isfinite(v):
            return str(v)
        return f"{v:.4g}"
    return _cell(str(value))


def _cell(text: str) -> str:
    """Escape text for a Markdown table cell."""
    return text.replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def _link(target: str | os.PathLike[str], base: Path) -> str:
    """Image target relative to the index directory, in POSIX form, spaces-safe."""
    p = Path(target)
    if p.is_absolute():
        p = Path(os.path.relpath(p, base))
    s = p.as_posix()
    return f"<{s}>" if any(c in s for c in " ()<>") else s


def write_index(
    entries: Sequence[Mapping[str, Any]],
    path: str | os.PathLike[str],
    *,
    title: str = "aerowrench runs",
    metrics: Sequence[str] | None = None,
) -> Path:
    """Write a Markdown index of several runs atomically.

    The index holds a summary table with one row per run and one column per
    selected metric, then one section per run with its remaining metrics and
    its figures as Markdown images. The file is written to a temporary file in
    the same directory and moved over ``path`` with :func:`os.replace`.

    Parameters
    ----------
    entries : sequence of mapping
        One per run, with keys ``name`` (str), ``metrics`` (flat mapping of
        str to float / int / bool / str) and ``figures`` (mapping of figure
        name to its path relative to the index file; absolute paths are made
        relative). ``metrics`` and ``figures`` may be missing or empty.
    path : str or os.PathLike
        Destination Markdown file; missing parent directories are created.
    title : str, default "aerowrench runs"
        Top-level heading.
    metrics : sequence of str, optional
        Metrics of the summary table, in this order. Default: the keys common
        to every entry, in the order of the first entry.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = Path(path)
    runs = [
        (str(e["name"]), dict(e.get("metrics") or {}), dict(e.get("figures") or {}))
        for e in entries
    ]
    if metrics is None:
        common: list[str] = list(runs[0][1]) if runs else []
        for _, m, _ in runs[1:]:
            common = [k for k in common if k in m]
        metrics = common
    metrics = list(metrics)

    lines = [f"# {title}", ""]
    if runs:
        lines += ["| run | " + " | ".join(_cell(k) for k in metrics) + " |",
                  "|---|" + "---:|" * len(metrics)]
        for name, m, _ in runs:
            cells = [_fmt(m[k]) if k in m else "—" for k in metrics]
            lines.append(f"| {_cell(name)} | " + " | ".join(cells) + " |")
        lines.append("")
    else:
        lines += ["No runs.", ""]
    for name, m, figs in runs:
        lines += [f"## {name}", ""]
        rest = [k for k in m if k not in metrics]
        if rest:
            lines += [f"- {k}: {_fmt(m[k])}" for k in rest] + [""]
        for fig_name, target in figs.items():
            lines += [f"![{name} — {fig_name}]({_link(target, path.parent)})", ""]

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_path(path)
    try:
        tmp.write_text("\n".join(lines), encoding="utf-8")
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
