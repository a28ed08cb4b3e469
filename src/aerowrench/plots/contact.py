"""Contact-localisation figure: the vehicle's hull with the estimated and true contact points.

Conventions (SPEC §1): body frame FRD (x forward, y right, z down), metres.
The 3-D view is drawn with ``-z_B`` up so that the vehicle appears the right
way up. Like :mod:`aerowrench.plots.figures`, no pyplot, no backend choice;
save with :func:`aerowrench.plots.figures.save_figure`.
"""

from __future__ import annotations

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from .figures import _RC, _new_figure

__all__ = ["fig_contact_location"]


def _xyz(df: pd.DataFrame, base: str) -> np.ndarray | None:
    cols = [f"{base}_{c}" for c in "xyz"]
    if not all(c in df.columns for c in cols):
        return None
    return df[cols].to_numpy(dtype=float)


def fig_contact_location(df: pd.DataFrame, hull_vertices, hull_faces, title: str | None = None,
                         tol: float = 0.03) -> Figure:
    """Hull, estimated and true contact points (3-D, body frame), and the error and uncertainty in time.

    Parameters
    ----------
    df : pandas.DataFrame
        Run log with ``est_contact_point_B_*`` (and, for simulated runs,
        ``true_contact_point_B_*``, ``est_contact_point_std_B_*``).
    hull_vertices : (V, 3) m, body FRD
    hull_faces : (F, 3) vertex indices of the hull's triangles
    title : str, optional
    tol : float
        Error guide line (m), the 3 cm of the localisation requirement.

    Returns
    -------
    matplotlib.figure.Figure
        Left: the hull (translucent), the true contact points (black crosses)
        and the estimates (coloured by time). Right: ``‖ĉ - c‖`` and the
        estimate's standard deviation ``sqrt(σx² + σy² + σz²)`` against time,
        true contact spans shaded.
    """
    V = np.asarray(hull_vertices, dtype=float)
    Fc = np.asarray(hull_faces, dtype=int)
    t = df["t"].to_numpy(dtype=float) if "t" in df.columns else np.arange(len(df), dtype=float)
    est = _xyz(df, "est_contact_point_B")
    tru = _xyz(df, "true_contact_point_B")
    std = _xyz(df, "est_contact_point_std_B")

    def up(a):  # FRD -> plotted (x forward, y right, -z up)
        return np.column_stack([a[:, 0], a[:, 1], -a[:, 2]])

    with matplotlib.rc_context(_RC):
        fig = _new_figure((11.0, 5.0), title)
        gs = fig.add_gridspec(2, 2, width_ratios=(1.2, 1.0))
        ax = fig.add_subplot(gs[:, 0], projection="3d")
        Vu = up(V)
        ax.add_collection3d(Poly3DCollection(Vu[Fc], facecolor=(0.55, 0.65, 0.85, 0.18),
                                             edgecolor=(0.3, 0.35, 0.5, 0.35), linewidth=0.4))
        if tru is not None:
            ok = np.isfinite(tru).all(1)
            if ok.any():
                tp = up(tru[ok])
                ax.scatter(tp[:, 0], tp[:, 1], tp[:, 2], marker="x", s=30, color="0.05",
                           depthshade=False, label="true contact point")
        if est is not None:
            ok = np.isfinite(est).all(1)
            if ok.any():
                ep = up(est[ok])
                sc = ax.scatter(ep[:, 0], ep[:, 1], ep[:, 2], c=t[ok], cmap="viridis", s=8,
                                depthshade=False, label="estimate (colour: time)")
                fig.colorbar(sc, ax=ax, shrink=0.6, pad=0.08, label="time (s)")
        lo, hi = Vu.min(0), Vu.max(0)
        c, half = 0.5 * (lo + hi), 0.55 * float((hi - lo).max())
        ax.set_xlim(c[0] - half, c[0] + half)
        ax.set_ylim(c[1] - half, c[1] + half)
        ax.set_zlim(c[2] - half, c[2] + half)
        ax.set_box_aspect((1.0, 1.0, 1.0))
        ax.set_xlabel("x_B forward (m)")
        ax.set_ylabel("y_B right (m)")
        ax.set_zlabel("−z_B up (m)")
        ax.legend(loc="upper left")

        a1 = fig.add_subplot(gs[0, 1])
        a2 = fig.add_subplot(gs[1, 1], sharex=a1)
        contact = df["true_contact"].to_numpy(dtype=bool) if "true_contact" in df.columns else None
        for a in (a1, a2):
            if contact is not None and contact.any():
                a.fill_between(t, 0, 1, where=contact, transform=a.get_xaxis_transform(),
                               facecolor="0.55", alpha=0.22, edgecolor="none", step="mid")
        if est is not None and tru is not None:
            a1.plot(t, np.linalg.norm(est - tru, axis=1), color="tab:blue", lw=1.2, label="‖ĉ − c‖")
        a1.axhline(tol, color="tab:red", ls="--", lw=1.0, label=f"{100 * tol:.0f} cm")
        a1.set_ylabel("location error (m)")
        a1.legend(loc="upper right")
        if std is not None:
            a2.plot(t, np.sqrt(np.sum(std**2, axis=1)), color="tab:green", lw=1.2, label="estimate std")
        a2.set_ylabel("uncertainty (m)")
        a2.set_xlabel("time (s)")
        a2.legend(loc="upper right")
    return fig
