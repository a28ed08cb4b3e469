"""The reference paper's experiments, full length, with realistic sensor noise.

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
    assert limit <= max(20.0, m["disturbance_end_s"] + 5.0) + 1e-9, "check no looser than required"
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


def test_exp3_total_force_peak_follows_the_drawn_forces(runs):
    """Experiment 3: the estimated total force peaks where the true one does.

    The paper reports a peak near 6 N. Its wind (1-3 N) and contact (1-4 N) forces are band-limited
    random draws in random directions, so the peak of their sum belongs to the draw: this scenario's
    seeds give a true peak of 4.650 N at t = 19.06 s. Measured estimate: 4.617 N at 19.05 s (0.033 N,
    0.7 % low, one sample early, the estimator's lag); tolerances 0.06 N and 0.05 s. The reproduction
    report states the difference from the paper's 6 N.
    """
    import numpy as np

    log = runs["exp3_wind_contact_hover"].result.log
    f = np.linalg.norm(log[["est_f_ext_W_x", "est_f_ext_W_y", "est_f_ext_W_z"]].to_numpy(), axis=1)
    ft = np.linalg.norm(log[["true_f_ext_W_x", "true_f_ext_W_y", "true_f_ext_W_z"]].to_numpy(), axis=1)
    assert ft.max() == pytest.approx(4.650, abs=0.002)  # the draw (seeds in the scenario file)
    assert f.max() == pytest.approx(ft.max(), abs=0.06)
    assert abs(log.t[f.argmax()] - log.t[ft.argmax()]) <= 0.05


def test_reproduction_doc_rows_are_these_runs(runs):
    """docs/reproduction.md holds the side-by-side rows these runs give (regenerate it with
    ``python -m aerowrench.experiments.report docs/reproduction.md`` when they change)."""
    from pathlib import Path

    from aerowrench.experiments.report import EXPLANATIONS, _headline_rows

    doc = (Path(__file__).resolve().parents[2] / "docs" / "reproduction.md").read_text(encoding="utf-8")
    for row in _headline_rows([runs[n] for n in sorted(PAPER)], {}):
        assert row in doc, row[:80]
    assert EXPLANATIONS in doc


def test_runs_fly_the_compiled_loop_unless_asked_and_agree():
    """``run_scenario`` (and ``aerowrench run``) flies the compiled loop where it covers the run; the
    Python loop (``compiled=False``, ``--python-loop``) gives the same log to 1e-9."""
    import numpy as np

    fast = run_scenario("calm_push", None, figures=False, duration=4.0)
    ref = run_scenario("calm_push", None, figures=False, duration=4.0, compiled=False)
    assert fast.result.info.get("compiled") is True and not ref.result.info.get("compiled")
    a, b = fast.result.log, ref.result.log
    assert list(a.columns) == list(b.columns)
    num = [c for c in a.columns if a[c].dtype.kind == "f"]
    np.testing.assert_allclose(a[num].to_numpy(), b[num].to_numpy(), rtol=0, atol=1e-9)
    assert fast.checks == ref.checks
