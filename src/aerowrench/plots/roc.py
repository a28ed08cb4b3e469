"""ROC figure of a sweep: detection rate vs false alarms per hour, one curve per detector."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

__all__ = ["fig_roc"]


def fig_roc(summary: dict) -> Figure:
    """ROC curves from :func:`aerowrench.experiments.sweep.run_sweep`'s summary; the design threshold
    is marked."""
    fig = Figure(figsize=(5.5, 4.2))
    ax = fig.add_subplot(1, 1, 1)
    for name, d in summary["detectors"].items():
        roc = d["roc"]
        s = np.asarray(roc["threshold_scale"])
        x = np.asarray(roc["false_alarms_per_hour"], dtype=float)
        y = np.asarray(roc["detection_rate"], dtype=float)
        (ln,) = ax.plot(np.maximum(x, 1e-2), y, label=name)
        k = int(np.argmin(np.abs(s - 1.0)))
        ax.plot(max(x[k], 1e-2), y[k], "o", color=ln.get_color())
    ax.set_xscale("log")
    ax.set_xlabel("false alarms per hour (contact-free flight; 0 drawn at 0.01)")
    ax.set_ylabel(f"detection rate within {summary['window_s']:g} s")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(True, alpha=0.3)
    ax.legend(title="detector (• design threshold)")
    ax.set_title(f"{summary['scenario']}: {summary['runs']} runs, "
                 f"{summary['contact_free_hours']:.2f} h contact-free")
    fig.tight_layout()
    return fig
