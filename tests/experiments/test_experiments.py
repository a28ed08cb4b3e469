"""The seed paper's experiments, full length, with realistic sensor noise (issue 2).

Each must be back within 5 cm of its reference by its ``recover_by`` time (t = 20 s, or 5 s after a
disturbance that lasts to t = 20 s), detect each contact within 0.1 s of its onset, and detect
nothing before the first disturbance starts.
"""

import math

import pytest

from aerowrench.experiments.runner import paper_scenarios, run_scenario

PAPER = {p.stem: p for p in paper_scenarios()}


def test_all_six_experiments_present():
    assert set(PAPER) == {"exp1_wind_hover", "exp2_contact_hover", "exp3_wind_contact_hover",
                          "exp4_helix_wind", "exp5_payload_wind", "exp6_impulse_hover"}


@pytest.fixture(scope="module")
def runs():
    return {name: run_scenario(p, None, figures=False) for name, p in PAPER.items()}


@pytest.mark.parametrize("name", sorted(PAPER))
def test_recovers_within_5cm(runs, name):
    o = runs[name]
    m = o.result.metrics
    limit = o.scenario.checks.recover_by
    assert limit <= max(20.0, m["disturbance_end_s"] + 5.0) + 1e-9, "check no looser than the issue's"
    assert m["recovery_time_s"] <= limit, f"{name}: within 5 cm only from {m['recovery_time_s']} s"


@pytest.mark.parametrize("name", ["exp2_contact_hover", "exp3_wind_contact_hover", "exp6_impulse_hover"])
def test_contacts_detected_within_100ms(runs, name):
    m = runs[name].result.metrics
    lat = m["chi2_detection_latencies_s"]
    assert lat, "the scenario has a contact"
    assert max(lat) <= 0.1, f"latencies {lat} s"


@pytest.mark.parametrize("name", sorted(PAPER))
def test_nothing_detected_before_onset(runs, name):
    m = runs[name].result.metrics
    assert not m["chi2_detected_before_onset"]
    # the seed detector (‖m_B - m̂‖ > 0.2) uses the control torque, so manoeuvres trip it: it fires
    # at the helix's start (exp4) -- the weakness the chi2 detector removes
    if name != "exp4_helix_wind":
        assert not m["seed_detected_before_onset"]


def test_payload_torque_remains_after_wind(runs):
    """Experiment 5: after the wind, the estimate shows the payload's ~1.47 N·m pitch torque (±3 %)."""
    log = runs["exp5_payload_wind"].result.log
    late = log[log.t > 15.0]
    assert math.isclose(late.est_m_ext_B_y.mean(), 0.5 * 9.81 * 0.30, rel_tol=0.03)


def test_exp3_total_force_peaks_near_6N(runs):
    """Experiment 3: the estimated total force peaks near the paper's 6 N (true peak within ±1.5 N)."""
    import numpy as np

    log = runs["exp3_wind_contact_hover"].result.log
    f = np.linalg.norm(log[["est_f_ext_W_x", "est_f_ext_W_y", "est_f_ext_W_z"]].to_numpy(), axis=1)
    assert 4.5 <= f.max() <= 7.5
