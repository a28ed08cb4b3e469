"""Estimation on recorded logs (issue 4): the real PX4 sample log, CSV round trip, bad logs."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from aerowrench.experiments.runner import run_scenario
from aerowrench.io.offline import estimate_log

SAMPLE = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "sample_px4_events.ulg"
RUN = [sys.executable, "-m", "aerowrench.cli"]

needs_sample = pytest.mark.skipif(not SAMPLE.exists(), reason="../shared/data sample log not present")


@pytest.fixture(scope="module")
def px4():
    return estimate_log(SAMPLE)


@needs_sample
def test_steady_flight_force_below_5_percent_of_weight(px4):
    m = px4.metrics
    assert m["steady_flight_s"] > 4.0, "the log has ~7 s of flight"
    assert m["steady_flight_max_force_frac_weight"] < 0.05


@needs_sample
def test_ground_reaction_close_to_weight_and_contact_on_ground(px4):
    m = px4.metrics
    assert math.isclose(m["ground_idle_force_frac_weight"], 1.0, abs_tol=0.05)
    assert m["ground_idle_contact_fraction"] > 0.99
    df = px4.log
    air = df[(df.t > 20.5) & (df.t < 25.5)]
    assert not air.det_chi2_flag.any(), "no contact in the air"


@needs_sample
def test_agrees_with_px4_land_detector(px4):
    m = px4.metrics
    assert m["px4_agreement"] >= 0.95
    states = [tr["px4_state"] for tr in m["transitions"]]
    assert states == ["airborne", "landed"]
    for tr in m["transitions"]:
        assert abs(tr["delay_s"]) < 2.0, tr


def test_csv_round_trip_matches_online_estimates(tmp_path):
    """A simulated run written as CSV and read back gives the online estimates to 1e-9."""
    o = run_scenario("exp6_impulse_hover", tmp_path / "run", fmt="csv", figures=False)
    off = estimate_log(tmp_path / "run" / "log.csv", vehicle="seed",
                       observer=o.result.info["observer_config"], figures=False)
    on = o.result.log
    for c in [c for c in on.columns if c.startswith(("est_", "det_"))]:
        if c.endswith("_flag"):
            assert (off.log[c].to_numpy() == on[c].to_numpy()).all(), c
        else:
            np.testing.assert_allclose(off.log[c].to_numpy(), on[c].to_numpy(), rtol=0, atol=1e-9, err_msg=c)


@needs_sample
def test_truncated_log_exits_nonzero(tmp_path):
    bad = tmp_path / "trunc.ulg"
    bad.write_bytes(SAMPLE.read_bytes()[: int(0.6 * SAMPLE.stat().st_size)])
    r = subprocess.run(RUN + ["estimate", str(bad), "--out", str(tmp_path / "o")], capture_output=True,
                       text=True)
    assert r.returncode == 2 and "error" in r.stderr
    assert not (tmp_path / "o" / "metrics.json").exists()


def test_log_without_needed_columns_exits_nonzero(tmp_path):
    bad = tmp_path / "x.csv"
    bad.write_text("t,meas_acc_B_x\n0.0,1.0\n0.01,1.0\n")
    r = subprocess.run(RUN + ["estimate", str(bad), "--vehicle", "seed"], capture_output=True, text=True)
    assert r.returncode == 2 and "meas_" in r.stderr


def test_unknown_log_format_exits_nonzero(tmp_path):
    bad = tmp_path / "x.bag"
    bad.write_text("nothing")
    r = subprocess.run(RUN + ["estimate", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and ".bag" in r.stderr


@needs_sample
def test_identify_writes_a_vehicle_file_that_estimate_reads(tmp_path):
    veh = tmp_path / "veh.toml"
    r = subprocess.run(RUN + ["identify", str(SAMPLE), "--out", str(veh)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    res = estimate_log(SAMPLE, vehicle=str(veh), figures=False)
    assert res.metrics["steady_flight_max_force_frac_weight"] < 0.05


@needs_sample
def test_wrong_vehicle_is_reported(tmp_path):
    """The PX4 sample estimated with the seed preset: the thrust-model mismatch is printed."""
    r = subprocess.run(RUN + ["estimate", str(SAMPLE), "--vehicle", "seed", "--out",
                              str(tmp_path / "o"), "--no-figures"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "aerowrench: warning: vehicle 'seed': its thrust model gives" in r.stderr
    import json

    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert any("thrust model" in w for w in m["warnings"])
    assert not m["mass_normalised"]
