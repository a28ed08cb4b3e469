"""Tests of aerowrench.plots.figures on a synthetic 4-rotor run log."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure

from aerowrench.plots import (
    FIGURES,
    fig_detection,
    fig_path3d,
    fig_tracking,
    fig_wrench,
    save_figure,
    save_run_figures,
    write_index,
)
from aerowrench.sim import schema

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
N_ROWS = 500


def _quat_from_yaw(yaw: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of yaw about z then roll about x (small-angle test attitude)."""
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    return np.column_stack([cy * cr, cy * sr, sy * sr, sy * cr])


def make_log(n: int = N_ROWS, n_rotors: int = 4, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    cols: dict[str, np.ndarray] = {c: np.zeros(n) for c in schema.columns(n_rotors)}
    cols["t"] = t
    ref = np.column_stack([np.sin(t), np.sin(2 * t) / 2, -1.0 - 0.2 * t])
    true_p = ref + 0.03 * rng.standard_normal((n, 3))
    # yaw sweeps through ±180° so the unwrapping path is exercised
    yaw = np.pi * 0.9 + 0.5 * t
    q = _quat_from_yaw(yaw, 0.05 * np.sin(3 * t))
    contact = (t >= 2.0) & (t < 3.0)
    f_true = np.where(contact[:, None], [1.0, -0.5, 2.0], 0.0)
    m_true = np.where(contact[:, None], [0.05, 0.02, -0.01], 0.0)
    for i, c in enumerate(schema.XYZ):
        cols[f"ref_p_W_{c}"] = ref[:, i]
        cols[f"true_p_W_{c}"] = true_p[:, i]
        cols[f"meas_p_W_{c}"] = true_p[:, i] + 0.01 * rng.standard_normal(n)
        cols[f"true_f_ext_W_{c}"] = f_true[:, i]
        cols[f"true_m_ext_B_{c}"] = m_true[:, i]
        cols[f"est_f_ext_W_{c}"] = f_true[:, i] + 0.1 * rng.standard_normal(n)
        cols[f"est_m_ext_B_{c}"] = m_true[:, i] + 0.005 * rng.standard_normal(n)
    for i, c in enumerate(schema.WXYZ):
        cols[f"true_q_WB_{c}"] = q[:, i]
        cols[f"meas_q_WB_{c}"] = q[:, i]
    cols["ref_yaw"] = np.angle(np.exp(1j * yaw))
    cols["true_contact"] = contact
    cols["true_disturbed"] = contact
    for r in range(n_rotors):
        cols[f"true_omega_{r}"] = np.full(n, 600.0)
    # seed: spans > 2 decades -> log scale; chi2: within 1 decade -> linear
    seed_stat = np.where(contact, 0.5, 1e-4) + 1e-5 * rng.random(n)
    chi2_stat = np.where(contact, 30.0, 5.0) + rng.random(n)
    for name, stat, thr in (("seed", seed_stat, 0.05), ("chi2", chi2_stat, 16.0)):
        s, th, fl = schema.detector_columns(name)
        cols[s] = stat
        cols[th] = np.full(n, thr)
        cols[fl] = stat > thr
    df = pd.DataFrame(cols)
    assert set(schema.columns(n_rotors)) <= set(df.columns)
    return df


def real_log(df: pd.DataFrame) -> pd.DataFrame:
    """Same log as a real flight would give: no ground truth, no reference."""
    return df[[c for c in df.columns if not c.startswith(("true_", "ref_"))]]


@pytest.fixture(scope="module")
def log() -> pd.DataFrame:
    return make_log()


def test_fig_tracking_axes(log):
    fig = fig_tracking(log, title="synthetic")
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 7  # x, y, z, roll, pitch, yaw, error norm
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert "altitude, −z (m, up)" in labels
    assert "yaw (deg)" in labels
    assert fig.axes[-1].get_xlabel() == "time (s)"
    # the 5 cm guide line is on the error panel
    err_ax = fig.axes[-1]
    assert any(np.allclose(line.get_ydata(), 0.05) for line in err_ax.get_lines())
    # yaw is plotted unwrapped in degrees, near the unwrapped reference
    yaw_ax = next(ax for ax in fig.axes if ax.get_ylabel() == "yaw (deg)")
    actual, ref = (np.asarray(line.get_ydata()) for line in yaw_ax.get_lines()[:2])
    assert np.max(np.abs(np.diff(actual))) < 10.0
    np.testing.assert_allclose(actual, ref, atol=1e-6)


def test_fig_wrench_axes(log):
    fig = fig_wrench(log)
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 10  # f_x, f_y, f_z, ‖f‖, error; the same for the torque
    ax = fig.axes[0]
    styles = {line.get_label(): line.get_linestyle() for line in ax.get_lines()}
    assert styles == {"estimated": "-", "true": "--"}
    # true contact spans are shaded (one collection with one rectangle)
    shaded = [c for c in ax.collections if c.get_label() == "contact (true)"]
    assert len(shaded) == 1 and len(shaded[0].get_paths()) == 1


def test_fig_detection_axes_and_scale(log):
    fig = fig_detection(log)
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 2
    seed_ax, chi2_ax = fig.axes
    assert "seed" in seed_ax.get_title() and "chi2" in chi2_ax.get_title()
    assert seed_ax.get_yscale() == "log"
    assert chi2_ax.get_yscale() == "linear"
    labels = [c.get_label() for c in seed_ax.collections]
    assert "contact (true)" in labels
    assert any(lab.startswith("flagged") for lab in labels)


def test_fig_path3d_axes(log):
    fig = fig_path3d(log)
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    assert ax.name == "3d"
    assert "altitude" in ax.get_zlabel()
    # altitude is -z: the synthetic vehicle climbs (z more negative), so altitude grows
    actual = next(line for line in ax.get_lines() if line.get_label().startswith("actual"))
    z_plot = np.asarray(actual.get_data_3d()[2])
    assert z_plot[-1] > z_plot[0] > 0


def test_real_log_without_true_or_ref(log):
    df = real_log(log)
    assert not any(c.startswith(("true_", "ref_")) for c in df.columns)
    tracking = fig_tracking(df)
    assert len(tracking.axes) == 6  # no reference -> no error panel
    wrench = fig_wrench(df)
    assert len(wrench.axes) == 8
    assert {line.get_label() for line in wrench.axes[0].get_lines()} == {"estimated"}
    assert len(fig_detection(df).axes) == 2
    assert len(fig_path3d(df).axes) == 1


def test_minimal_logs_still_plot():
    t = np.arange(50) * 0.02
    only_t = pd.DataFrame({"t": t})
    for make in FIGURES.values():
        fig = make(only_t)
        assert isinstance(fig, Figure)
        assert len(fig.axes) == 1
    empty = make_log(n=0)
    for make in FIGURES.values():
        assert isinstance(make(empty), Figure)


def test_nan_and_flag_only_detector(log):
    df = log.copy()
    df.loc[df.index[:20], ["meas_q_WB_w", "est_f_ext_W_x", "det_seed_stat"]] = np.nan
    df = df.drop(columns=["det_chi2_stat", "det_chi2_threshold"])  # chi2: flag only
    fig = fig_detection(df)
    assert len(fig.axes) == 2
    assert isinstance(fig_tracking(real_log(df)), Figure)
    assert isinstance(fig_wrench(df), Figure)


def test_save_figure_png_pdf_atomic(log, tmp_path):
    png = save_figure(fig_wrench(log), tmp_path / "wrench.png")
    pdf = save_figure(fig_tracking(log), tmp_path / "sub" / "tracking.pdf")
    assert png.read_bytes()[:8] == PNG_MAGIC
    assert pdf.read_bytes()[:5] == b"%PDF-"
    files = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file())
    assert files == ["sub/tracking.pdf", "wrench.png"]  # no temporary file left behind


def test_save_figure_default_dpi(tmp_path):
    fig = Figure(figsize=(2.0, 1.0))
    fig.add_subplot().plot([0, 1])
    data = save_figure(fig, tmp_path / "f.png").read_bytes()
    width = int.from_bytes(data[16:20], "big")
    height = int.from_bytes(data[20:24], "big")
    assert (width, height) == (300, 150)


def test_save_figure_failure_keeps_old_file(tmp_path, monkeypatch):
    target = tmp_path / "fig.png"
    target.write_bytes(b"old")
    fig = Figure()
    fig.add_subplot()

    def broken_savefig(fname, **kwargs):
        with open(fname, "wb") as fh:
            fh.write(b"partial")
        raise RuntimeError("disk full")

    monkeypatch.setattr(fig, "savefig", broken_savefig)
    with pytest.raises(RuntimeError, match="disk full"):
        save_figure(fig, target)
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["fig.png"]
    with pytest.raises(ValueError, match="unsupported"):
        save_figure(Figure(), tmp_path / "fig.svg")
    assert [p.name for p in tmp_path.iterdir()] == ["fig.png"]


def test_save_run_figures(log, tmp_path):
    paths = save_run_figures(log, tmp_path / "out", prefix="run1_")
    assert set(paths) == {"tracking", "wrench", "detection", "path3d"}
    for name, p in paths.items():
        assert p.name == f"run1_{name}.png"
        data = p.read_bytes()
        assert len(data) > 1000 and data[:8] == PNG_MAGIC
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted(
        p.name for p in paths.values()
    )


def test_write_index(tmp_path):
    entries = [
        {
            "name": "hover_contact",
            "metrics": {"rmse_f": 0.123456, "n_steps": 500, "detected": True, "mode": "sim",
                        "only_here": 7},
            "figures": {"tracking": "hover_contact/tracking.png",
                        "wrench": "hover_contact/wrench.png"},
        },
        {
            "name": "real|flight 2",
            "metrics": {"rmse_f": 2.5, "n_steps": 1200, "detected": False, "mode": "real"},
            "figures": {"tracking": tmp_path / "real 2" / "tracking.png"},
        },
    ]
    out = write_index(entries, tmp_path / "index.md")
    text = out.read_text(encoding="utf-8")
    assert [p.name for p in tmp_path.iterdir()] == ["index.md"]
    header = next(line for line in text.splitlines() if line.startswith("| run"))
    for key in ("rmse_f", "n_steps", "detected", "mode"):
        assert key in header
    assert "only_here" not in header and "- only_here: 7" in text
    assert "hover_contact" in text and "real\\|flight 2" in text
    for value in ("0.1235", "500", "yes", "sim", "2.5", "1200", "no", "real"):
        assert value in text
    assert "![hover_contact — tracking](hover_contact/tracking.png)" in text
    assert "![hover_contact — wrench](hover_contact/wrench.png)" in text
    assert "(<real 2/tracking.png>)" in text  # absolute path made relative, spaces escaped


def test_write_index_empty(tmp_path):
    text = write_index([], tmp_path / "index.md", title="none").read_text(encoding="utf-8")
    assert text.startswith("# none")
