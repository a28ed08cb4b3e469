"""The schema-driven recorder: rows are written by column name, whole, once."""

import numpy as np
import pytest

from aerowrench.sim import schema


def _cols():
    return ["t", "true_p_W_x", "true_p_W_y", "true_p_W_z", "meas_omega_0", "meas_omega_1",
            "true_contact", "det_chi2_stat", "det_chi2_threshold", "det_chi2_flag"]


def test_rows_by_name_and_types():
    rec = schema.Recorder(_cols(), 2, 2)
    for k in range(2):
        rec.write(k, {"t": 0.1 * k, "true_p_W": [1.0, 2.0, 3.0 + k], "meas_omega": np.array([5.0, 6.0]),
                      "true_contact": k == 1, "det_chi2": (4.0, 5.0, False)})
    df = rec.frame()
    assert df["true_p_W_z"].tolist() == [3.0, 4.0]
    assert df["true_contact"].dtype == bool and df["det_chi2_flag"].dtype == bool
    assert df["true_contact"].tolist() == [False, True]
    assert df["det_chi2_threshold"].tolist() == [5.0, 5.0]


def test_a_missing_or_unknown_value_is_refused():
    rec = schema.Recorder(_cols(), 1, 2)
    row = {"t": 0.0, "true_p_W": [1.0, 2.0, 3.0], "meas_omega": [5.0, 6.0], "true_contact": False}
    with pytest.raises(ValueError, match="columns written"):
        rec.write(0, row)  # the detector is missing
    with pytest.raises(KeyError):
        rec.write(0, {**row, "det_chi2": (1.0, 2.0, True), "est_wind_W": [0.0, 0.0, 0.0]})
    with pytest.raises(ValueError):
        rec.write(0, {**row, "true_p_W": [1.0, 2.0], "det_chi2": (1.0, 2.0, True)})  # wrong width


def test_flatten_matches_the_recorder_columns():
    v = {"est_f_ext_W": np.array([1.0, 2.0, 3.0]), "det_seed": (0.1, 0.2, True)}
    assert schema.flatten(v) == {"est_f_ext_W_x": 1.0, "est_f_ext_W_y": 2.0, "est_f_ext_W_z": 3.0,
                                 "det_seed_stat": 0.1, "det_seed_threshold": 0.2, "det_seed_flag": True}


def test_log_schema_doc_is_generated_from_the_schema():
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "log-schema.md").read_text(encoding="utf-8")
    assert schema.markdown_table() in doc
