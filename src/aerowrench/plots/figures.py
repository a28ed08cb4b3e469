"""Figures of one run log, atomic figure saving and a Markdown index of runs.

The figures are built on :class:`matplotlib.figure.Figure` directly, so this
module never imports :mod:`matplotlib.pyplot`, never selects a backend and
never shows anything: saving picks the Agg (PNG) or PDF canvas from the file
suffix. All functions accept logs with optional columns missing (real flight
logs have no ``true_*`` and usually no ``ref_*`` columns) and plot what exists.

Conventions (SPEC §1): SI units, world frame NED (z down), body frame FRD,
quaternions (w, x, y, z) mapping body to world.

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
    "fig_tracking",
    "fig_wrench",
    "fig_detection",
    "fig_path3d",
    "save_figure",
    "save_run_figures",
    "write_index",
]

XYZ = ("x", "y", "z")
WXYZ = ("w", "x", "y", "z")

#: 5 cm tracking-error guide line of :func:`fig_tracking`, in metres.
TRACKING_TOL_M = 0.05

_ACTUAL = {"color": "tab:blue", "linestyle": "-", "linewidth": 1.3}
_TRUTH = {"color": "0.1", "linestyle": "--", "linewidth": 1.1}
_THRESH = {"color": "tab:red", "linestyle": "--", "linewidth": 1.1}
_CONTACT = {"facecolor": "0.55", "alpha": 0.22, "edgecolor": "none"}
_FLAG = {"facecolor": "tab:red", "alpha": 0.85, "edgecolor": "none"}
#: Statistic colours for known detectors; others cycle through _DET_CYCLE.
_DET_COLORS = {"seed": "tab:blue", "chi2": "tab:green"}
_DET_CYCLE = ("tab:purple", "tab:brown", "tab:olive", "tab:cyan", "tab:pink")
_DET_LABELS = {
    "seed": "‖m_B − m̂_ext‖ (N·m)",
    "chi2": "Mahalanobis d² (–)",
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


# --------------------------------------------------------------------------- figure helpers


def _new_figure(figsize: tuple[float, float], title: str | None) -> Figure:
    fig = Figure(figsize=figsize, layout="constrained")
    if title:
        fig.suptitle(title)
    return fig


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


def _min_span(ax: Axes, span: float) -> None:
    """Widen the y limits to at least ``span`` so numerical noise is not blown up."""
    lo, hi = ax.get_ylim()
    if np.isfinite(lo) and np.isfinite(hi) and hi - lo < span:
        mid = 0.5 * (lo + hi)
        ax.set_ylim(mid - 0.5 * span, mid + 0.5 * span)


def _set_time_limits(ax: Axes, t: np.ndarray) -> None:
    ok = t[np.isfinite(t)]
    if ok.size and ok.max() > ok.min():
        ax.set_xlim(float(ok.min()), float(ok.max()))


# --------------------------------------------------------------------------- figures


def fig_tracking(df: pd.DataFrame, title: str | None = None) -> Figure:
    """Position and attitude tracking of one run.

    Left column: north/east/down position, the actual one (``true_p_W_*``, or
    ``meas_p_W_*`` for real logs) solid against the reference ``ref_p_W_*``
    dashed. Right column: roll, pitch and yaw in degrees from ``true_q_WB_*``
    (else ``meas_q_WB_*``), with the reference yaw ``ref_yaw`` dashed. A bottom
    panel spanning both columns shows the position-error norm with a dashed
    5 cm guide line. Time spans with ``true_contact`` are shaded.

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
        Up to 7 axes: x, y, z (left), roll, pitch, yaw (right), error norm
        (bottom). A single placeholder axes when the log has none of the data.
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
        fig = _new_figure((10.0 if ncols > 1 else 6.0, 8.0 if has_err else 6.5), title)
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
            ylabels = ("x (m, north)", "y (m, east)", "z (m, down)")
            for i in range(3):
                ax = new_ax(gs[i, col])
                _shade_contact(ax, spans)
                if p is not None:
                    ax.plot(t, p[:, i], label=_source_label(p_base), **_ACTUAL)
                if p_ref is not None:
                    ax.plot(t, p_ref[:, i], label="reference", **_TRUTH)
                ax.set_ylabel(ylabels[i])
                _min_span(ax, 0.02)
            axes[0].set_title("position, world frame (NED)")
            col += 1
        if has_att:
            rpy = np.rad2deg(rpy_from_quat(q)) if q is not None else None
            ylabels = ("roll (deg)", "pitch (deg)", "yaw (deg)")
            for i in range(3):
                ax = new_ax(gs[i, col])
                _shade_contact(ax, spans)
                if i == 0:
                    ax.set_title("attitude, body FRD w.r.t. NED (Z-Y-X Euler)")
                if i < 2:
                    if rpy is not None:
                        ax.plot(t, rpy[:, i], label=_source_label(q_base), **_ACTUAL)
                    ax.set_ylabel(ylabels[i])
                    _min_span(ax, 1.0)
                    continue
                ref_deg = _unwrap_deg(np.rad2deg(yaw_ref)) if yaw_ref is not None else None
                if rpy is not None:
                    yaw = _unwrap_deg(rpy[:, 2])
                    # put the actual yaw on the reference's 360° branch
                    a0 = _first_finite(yaw)
                    r0 = _first_finite(ref_deg) if ref_deg is not None else None
                    if a0 is not None and r0 is not None:
                        yaw = yaw + 360.0 * np.round((r0 - a0) / 360.0)
                    ax.plot(t, yaw, label=_source_label(q_base), **_ACTUAL)
                if ref_deg is not None:
                    ax.plot(t, ref_deg, label="reference", **_TRUTH)
                ax.set_ylabel(ylabels[i])
                _min_span(ax, 1.0)
        if has_err:
            ax = new_ax(gs[3, :])
            _shade_contact(ax, spans)
            err = np.linalg.norm(p - p_ref, axis=1)
            ax.plot(t, err, label="_error", **_ACTUAL)
            ax.axhline(TRACKING_TOL_M, label="5 cm", **_THRESH)
            ax.set_ylabel("‖p − p_ref‖ (m)")
            ax.set_ylim(bottom=0.0)
            ax.set_title("position error norm")

        for ax in axes:
            _set_time_limits(ax, t)
        _time_axes(axes)
        fig.align_ylabels(axes)
        _figure_legend(fig, axes)
    return fig


def fig_wrench(df: pd.DataFrame, title: str | None = None) -> Figure:
    """Estimated against true external wrench of one run.

    Left column: external force in the world frame (``est_f_ext_W_*`` solid,
    ``true_f_ext_W_*`` dashed), components x, y, z and the norm. Right column:
    the same for the external torque in the body frame (``*_m_ext_B_*``).
    Time spans with ``true_contact`` are shaded.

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
        4 axes per wrench part present (8 with force and torque), or a single
        placeholder axes when the log has no wrench columns.
    """
    t = _time(df)
    contact = _mask(df, "true_contact")
    spans = _spans(t, contact) if contact is not None else []
    parts = []
    for est_base, true_base, sym, unit, heading in (
        ("est_f_ext_W", "true_f_ext_W", "f", "N", "external force, world frame (NED)"),
        ("est_m_ext_B", "true_m_ext_B", "τ", "N·m", "external torque, body frame (FRD)"),
    ):
        est, true = _vec(df, est_base), _vec(df, true_base)
        if est is not None or true is not None:
            parts.append((est, true, sym, unit, heading))

    with matplotlib.rc_context(_RC):
        fig = _new_figure((10.0 if len(parts) > 1 else 6.0, 7.5), title)
        if not parts:
            _no_data(fig.add_subplot(), "no external-wrench columns in log")
            return fig
        gs = fig.add_gridspec(4, len(parts))
        axes: list[Axes] = []
        for col, (est, true, sym, unit, heading) in enumerate(parts):
            comp_labels = (f"{sym}_x", f"{sym}_y", f"{sym}_z", f"‖{sym}‖")
            for i in range(4):
                ax = fig.add_subplot(gs[i, col], sharex=axes[0] if axes else None)
                axes.append(ax)
                _shade_contact(ax, spans)
                for values, style, label in ((est, _ACTUAL, "estimated"), (true, _TRUTH, "true")):
                    if values is None:
                        continue
                    y = values[:, i] if i < 3 else np.linalg.norm(values, axis=1)
                    ax.plot(t, y, label=label, **style)
                suffix = ", down" if (i == 2 and sym == "f") else ""
                ax.set_ylabel(f"{comp_labels[i]} ({unit}{suffix})")
                if i == 0:
                    ax.set_title(heading)
                if i == 3:
                    ax.set_ylim(bottom=0.0)
        for ax in axes:
            _set_time_limits(ax, t)
        _time_axes(axes)
        fig.align_ylabels(axes)
        _figure_legend(fig, axes)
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


def fig_detection(df: pd.DataFrame, title: str | None = None) -> Figure:
    """Contact-detector statistics, thresholds and flags of one run.

    One panel per detector found in the log (columns ``det_<name>_stat``,
    ``det_<name>_threshold``, ``det_<name>_flag``, in column order): the
    statistic against time with its threshold dashed red, the steps it flags
    as a red rug along the bottom of the panel and the true contact spans
    (``true_contact``) shaded grey for comparison. The y axis is logarithmic
    when the positive values of the statistic span more than two decades.

    Parameters
    ----------
    df : pandas.DataFrame
        Run log (see :mod:`aerowrench.sim.schema`).
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        One axes per detector; a single axes with only the true contact spans
        (and a note) when the log has no detector columns.
    """
    t = _time(df)
    contact = _mask(df, "true_contact")
    spans = _spans(t, contact) if contact is not None else []
    names = _detector_names(df)

    with matplotlib.rc_context(_RC):
        fig = _new_figure((9.0, 1.0 + 2.2 * max(1, len(names))), title)
        if not names:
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
        gs = fig.add_gridspec(len(names), 1)
        axes: list[Axes] = []
        cycle = iter(_DET_CYCLE * (1 + len(names) // len(_DET_CYCLE)))
        for row, name in enumerate(names):
            ax = fig.add_subplot(gs[row, 0], sharex=axes[0] if axes else None)
            axes.append(ax)
            color = _DET_COLORS.get(name) or next(cycle)
            _shade_contact(ax, spans)
            stat = _col(df, f"det_{name}_stat")
            thr = _col(df, f"det_{name}_threshold")
            flag = _mask(df, f"det_{name}_flag")
            if stat is not None:
                ax.plot(t, stat, color=color, linewidth=1.2, label="statistic")
                if _spans_decades(stat):
                    ax.set_yscale("log")
            if thr is not None:
                ax.plot(t, thr, label="threshold", **_THRESH)
            if flag is not None:
                n_flag = int(flag.sum())
                _shade(ax, _spans(t, flag), _FLAG, label=f"flagged ({n_flag} steps)",
                       y=(0.0, 0.06))
            ax.set_title(f"detector '{name}'")
            ax.set_ylabel(_DET_LABELS.get(name, f"{name} statistic"))
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
            _set_time_limits(ax, t)
        _time_axes(axes)
        fig.align_ylabels(axes)
    return fig


def fig_path3d(df: pd.DataFrame, title: str | None = None) -> Figure:
    """3-D path of one run, actual against reference, drawn with altitude up.

    NED positions are drawn on a right-handed east/north/up frame: horizontal
    axes east (``y``) and north (``x``), vertical axis the altitude ``-z``, so
    a view from above reads like a map. The actual path (``true_p_W_*``, else
    ``meas_p_W_*``) is solid, the reference (``ref_p_W_*``) dashed; start and
    end of the actual path (or of the reference when it is alone) are marked.
    The three axes share one scale.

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
        return np.column_stack([a[:, 1], a[:, 0], -a[:, 2]])

    with matplotlib.rc_context(_RC):
        fig = _new_figure((6.5, 6.0), title)
        ax = fig.add_subplot(projection="3d")
        ax.set_xlabel("east, y (m)")
        ax.set_ylabel("north, x (m)")
        ax.set_zlabel("altitude, −z (m)")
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
    directories are created. The figure is closed afterwards (also on error):
    removed from pyplot's figure manager when pyplot manages it.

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
) -> dict[str, Path]:
    """Build and write the four figures of one run as PNG files.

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

    Returns
    -------
    dict of str to pathlib.Path
        ``{"tracking", "wrench", "detection", "path3d"}`` to the written files.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    for name, make in FIGURES.items():
        paths[name] = save_figure(make(df, title=title), out / f"{prefix}{name}.png", dpi=dpi)
    from .wind import fig_discrimination, has_discrimination

    if has_discrimination(df):
        paths["discrimination"] = save_figure(fig_discrimination(df, title=title),
                                              out / f"{prefix}discrimination.png", dpi=dpi)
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
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
