"""CSV / Parquet measurement logs (tests/io)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from aerowrench.errors import LogError, ParameterError
from aerowrench.io import MeasurementLog, read_log, read_table, write_table
from aerowrench.sensors import Measurement
from aerowrench.sim.schema import columns


def _synthetic(n=50, n_rot=4, seed=0, power=True):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return MeasurementLog(
        t=np.arange(n) * 0.01 + rng.uniform(0, 1e-3),
        acc_B=rng.normal(size=(n, 3)) + [0, 0, -9.81],
        gyro_B=rng.normal(size=(n, 3)) * 0.1,
        omega=rng.uniform(300, 600, size=(n, n_rot)),
        p_W=rng.normal(size=(n, 3)),
        v_W=rng.normal(size=(n, 3)),
        q_WB=q,
        power=rng.uniform(50, 150, size=(n, n_rot)) if power else None,
        series={"true_f_ext_W_x": rng.normal(size=n), "true_contact": rng.random(n) > 0.5},
        meta={"source": "synthetic"},
    )


def _assert_same(a: MeasurementLog, b: MeasurementLog):
    for f in ("t", "acc_B", "gyro_B", "omega", "p_W", "v_W", "q_WB", "power"):
        x, y = getattr(a, f), getattr(b, f)
        if x is None:
            assert y is None
        else:
            np.testing.assert_array_equal(x, y, err_msg=f)
    assert set(a.series) == set(b.series)
    for k in a.series:
        np.testing.assert_array_equal(a.series[k], b.series[k], err_msg=k)


def _csv(tmp_path, df, name="log.csv"):
    p = tmp_path / name
    df.to_csv(p, index=False)
    return p


def test_schema_columns_match():
    log = _synthetic(power=False)
    sim_cols = set(columns(4, prefixes=("meas_",)))
    assert sim_cols <= set(log.to_frame().columns)


@pytest.mark.parametrize("ext", ["csv", "parquet"])
def test_round_trip_synthetic_is_exact(tmp_path, ext):
    log = _synthetic()
    p = write_table(log, tmp_path / f"x.{ext}")
    back = read_table(p)
    _assert_same(log, back)
    assert back.series["true_contact"].dtype == bool
    if ext == "parquet":
        assert back.meta["stored_meta"]["source"] == "synthetic"
    assert [f.name for f in tmp_path.iterdir()] == [f"x.{ext}"]  # no temporary left


def test_round_trip_of_the_px4_log_is_exact(tmp_path, sample):
    log, _ = sample
    back = read_table(write_table(log, tmp_path / "px4.csv"))
    _assert_same(log, back)
    back2, info = read_log(tmp_path / "px4.csv")
    assert info == {} and len(back2) == len(log)


def test_measurement_records():
    log = _synthetic()
    m = log.measurement(3)
    assert isinstance(m, Measurement)
    assert m.t == log.t[3]
    np.testing.assert_array_equal(m.omega, log.omega[3])
    np.testing.assert_array_equal(m.power, log.power[3])
    assert not m.acc_B.flags.writeable
    assert len(list(log.iter_measurements())) == len(log) == 50
    sub = log.subset(slice(10, 20))
    assert len(sub) == 10 and sub.t[0] == log.t[10]


def test_missing_column_is_named(tmp_path):
    df = _synthetic().to_frame().drop(columns=["meas_acc_B_y", "meas_q_WB_w"])
    with pytest.raises(LogError, match="meas_acc_B_y, meas_q_WB_w"):
        read_table(_csv(tmp_path, df))
    df = _synthetic().to_frame().drop(columns=[f"meas_omega_{i}" for i in range(4)])
    with pytest.raises(LogError, match="meas_omega_0.*no estimator can run"):
        read_table(_csv(tmp_path, df))
    df = _synthetic().to_frame().drop(columns=["meas_omega_2"])
    with pytest.raises(LogError, match="without gaps"):
        read_table(_csv(tmp_path, df))


def test_missing_velocity(tmp_path):
    df = _synthetic().to_frame().drop(columns=["meas_v_W_x", "meas_v_W_y", "meas_v_W_z"])
    p = _csv(tmp_path, df)
    with pytest.raises(LogError, match="meas_v_W_x.*momentum") as e:
        read_table(p)
    assert e.value.runnable == ("acceleration", "hybrid")
    log = read_table(p, allow_missing_position=True)
    assert np.all(np.isnan(log.v_W)) and np.all(np.isfinite(log.p_W))
    assert log.meta["runnable_estimators"] == ["acceleration", "hybrid"]


def test_nan_rows(tmp_path):
    df = _synthetic().to_frame()
    df.loc[[5, 9, 12], "meas_gyro_B_z"] = np.nan
    df.loc[7, "t"] = np.nan
    df.loc[20, "true_f_ext_W_x"] = np.nan  # optional column: kept
    p = _csv(tmp_path, df)
    with pytest.raises(LogError, match=r"meas_gyro_B_z: 3 row\(s\), first row 5 \(line 7\)") as e:
        read_table(p)
    assert "t: 1 row(s)" in str(e.value) and "'drop'" in str(e.value) and "--nan-policy" in str(e.value)
    assert e.value.columns == ["t", "meas_gyro_B_z"]
    log = read_table(p, nan_policy="drop")
    assert len(log) == 46
    assert any("dropped 4 of 50 rows" in w for w in log.meta["warnings"])
    assert np.isnan(log.series["true_f_ext_W_x"]).sum() == 1
    # coast: only the row without a time goes; the NaN gyro samples stay for the observer to drop
    log = read_table(p, nan_policy="coast")
    assert len(log) == 49 and np.isnan(log.gyro_B[:, 2]).sum() == 3
    assert any("4 of 50 rows" in w and "1 row(s) without a finite t dropped" in w
               for w in log.meta["warnings"])
    with pytest.raises(ParameterError, match="nan_policy"):
        read_table(p, nan_policy="ignore")


def test_non_monotonic_time(tmp_path):
    df = _synthetic().to_frame()
    df.loc[30, "t"] = df.loc[28, "t"]
    with pytest.raises(LogError, match=r"column t is not strictly increasing: row 30 \(line 32\)"):
        read_table(_csv(tmp_path, df))


def test_non_numeric_value(tmp_path):
    df = _synthetic().to_frame().astype({"meas_p_W_x": object})
    df.loc[4, "meas_p_W_x"] = "oops"
    with pytest.raises(LogError, match="meas_p_W_x has 1 non-numeric"):
        read_table(_csv(tmp_path, df))


def test_empty_header_only_and_truncated(tmp_path):
    p = tmp_path / "empty.csv"
    p.write_text("")
    with pytest.raises(LogError, match="empty"):
        read_table(p)
    p = tmp_path / "header.csv"
    p.write_text(",".join(_synthetic().to_frame().columns) + "\n")
    with pytest.raises(LogError, match="no data rows"):
        read_table(p)
    full = write_table(_synthetic(), tmp_path / "full.csv").read_text()
    p = tmp_path / "trunc.csv"
    p.write_text(full[: len(full) - 40])  # cut inside the last line
    with pytest.raises(LogError, match="truncated CSV"):
        read_table(p)
    p.write_text(full.rstrip("\n"))  # complete, only the final newline missing: accepted
    log = read_table(p)
    assert len(log) == 50 and any("newline" in w for w in log.meta["warnings"])


def test_unit_quaternion_check(tmp_path):
    df = _synthetic().to_frame()
    df.loc[3, ["meas_q_WB_w", "meas_q_WB_x", "meas_q_WB_y", "meas_q_WB_z"]] = [2.0, 0, 0, 0]
    with pytest.raises(LogError, match="not a unit quaternion.*row 3"):
        read_table(_csv(tmp_path, df))


def test_atomic_write_keeps_old_file_on_failure(tmp_path):
    p = write_table(_synthetic(), tmp_path / "x.parquet")
    before = p.read_bytes()
    bad = pd.DataFrame({"t": [0.0, 1.0], "weird": [object(), object()]})
    with pytest.raises(Exception):  # noqa: B017 - pyarrow's own error type
        write_table(bad, p)
    assert p.read_bytes() == before
    assert [f.name for f in tmp_path.iterdir()] == ["x.parquet"]


def test_unknown_extension(tmp_path):
    with pytest.raises(LogError, match="unknown"):
        read_table(tmp_path / "x.txt")
    with pytest.raises(LogError, match="unknown log format"):
        read_log(tmp_path / "x.bag")
