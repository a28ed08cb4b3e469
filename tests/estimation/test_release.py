"""The release rule in turbulence: a contact's end seen in the horizontal force and the torque when a
vertical gust moves the force; the torque check that holds a contact a gust would release; the wind
restored at a flag's rise; a flag's own drop taken as a release.

Each rule is shown on the run it was measured on with the wind held during contact
(``track_during_contact = false``): the counterfactuals isolate the rule where the held wind needs
it (tracked, the wind the release rule re-acquires has mostly been followed already).
"""

import math

import pytest
from wind_runs import run_with_wind


def test_flag_drops_when_a_gust_hides_the_force_drop():
    """``mismatch_contact_1n``, run seed 1004: three 1 N contacts at off-centre points in light Dryden
    turbulence around 5-7 m/s. As the second ends (t = 17 s) a vertical gust adds 1.4 N of upward
    aerodynamic force within 0.8 s, so the external force does not drop as the contact's did: with
    the three-axis force test alone the flag stayed up for 4.9 s (until the third contact's release),
    the powers meanwhile pulling the held wind 3 m/s off. The horizontal force and the contact's
    torque (0.088 N·m) both drop cleanly, with no rotor at a limit, and the rule releases on them:
    measured releases 0.15, 0.14, 0.25 s, no false stretch."""
    m = _run("mismatch_contact_1n", 1004)
    print("release times (s):", m["contact_release_times_s"])
    assert len(m["contact_release_times_s"]) == 3
    assert max(m["contact_release_times_s"]) <= 0.3
    assert not m["contact_latched"] and m["contact_false_stretches"] == 0


def _run(name: str, seed: int, **wind) -> dict:
    """A scenario run's metrics, the ``[wind]`` fields ``wind`` changed (the wind held during
    contact unless ``track_during_contact`` is given)."""
    wind.setdefault("track_during_contact", False)
    return run_with_wind(name, seed, **wind).metrics


def test_a_force_drop_does_not_release_while_the_contact_torque_stays():
    """``sweep_contact_turbulence``, run seed 1045: a 0.76 N off-centre contact (8-12 s) in about
    10 m/s of light turbulence. At 9.7 s a vertical gust moves the external force by half the
    contact's within the release window, while the contact torque (0.095 N·m) stays: without the
    torque check the flag was released, the re-acquiring wind learnt the contact, and the flag
    latched to the end of the run; with it the contact is held and released 0.13 s after its end
    (measured), no false stretch."""
    m = _run("sweep_contact_turbulence", 1045)
    assert m["contact_release_times_s"] == [pytest.approx(0.13, abs=0.05)]
    assert not m["contact_latched"] and m["contact_false_stretches"] == 0
    assert _run("sweep_contact_turbulence", 1045, release_torque_veto=math.inf)["contact_latched"]


def test_the_wind_learnt_before_the_flag_rose_is_undone():
    """``mismatch_contact_1n``, run seed 1042 (about 11.5 m/s): the first 1 N contact's first samples,
    before the flag rose, pulled the wind 3 m/s off (the force gate let them through), so the
    contact estimate was a fifth of the contact's and the flag latched from the first contact to
    the end of the run. Put back at the flag's rise to its value 0.1 s before, the wind is right:
    the three contacts release in 0.15, 0.52, 0.54 s (measured), no false stretch."""
    m = _run("mismatch_contact_1n", 1042)
    assert len(m["contact_release_times_s"]) == 3 and max(m["contact_release_times_s"]) <= 0.65
    assert not m["contact_latched"] and m["contact_false_stretches"] == 0
    # without it (and without the onset confirmation, which holds those samples out as well) it latches
    assert _run("mismatch_contact_1n", 1042, restore_wind_onset=False, onset_confirm=0)["contact_latched"]


def test_a_flag_that_drops_by_itself_reacquires_the_wind():
    """``mismatch_contact_1n``, run seed 1005 (11-13 m/s, rotors at a limit in the contacts): after
    the first contact the flag comes down by itself (the release rule never fired: the held wind had
    drifted), and with the wind still held it flickered back up 5 times (false stretches). Taken as
    a release, the drop re-acquires the wind: no false stretch (measured). The release on the onset's
    step ends that contact too (no false stretch without this rule either); without both, 5."""
    m = _run("mismatch_contact_1n", 1005)
    assert m["contact_false_stretches"] == 0 and not m["contact_latched"]
    assert _run("mismatch_contact_1n", 1005, release_on_drop=False)["contact_false_stretches"] == 0
    assert _run("mismatch_contact_1n", 1005, release_on_drop=False,
                release_onset_step=False)["contact_false_stretches"] == 5


def test_a_torque_drop_releases_when_a_gust_keeps_the_force_up():
    """``mismatch_contact_1n``, run seed 1018 (about 8 m/s): as the second 1 N off-centre contact ends
    (t = 17 s) a gust moves the aerodynamic force, so over the release window what is left of the
    contact force stays above half of it (vertically too, so the horizontal test does not fire
    either), while the contact's torque (0.16 N·m) drops clean and the contact estimate falls below
    0.9 of the contact's. With the torque-led test the releases are 0.60, 0.12, 0.12 s (measured),
    against 0.60, 1.59, 0.27 s without it and without the release on the onset's step (which alone
    releases the second in 0.24 s); no false stretch either way."""
    m = _run("mismatch_contact_1n", 1018)
    assert m["contact_release_times_s"] == pytest.approx([0.60, 0.12, 0.12], abs=0.03)
    assert not m["contact_latched"] and m["contact_false_stretches"] == 0
    off = _run("mismatch_contact_1n", 1018, release_torque_drop=0.0, release_onset_step=False)
    assert off["contact_release_times_s"][1] == pytest.approx(1.59, abs=0.05)
    step = _run("mismatch_contact_1n", 1018, release_torque_drop=0.0)
    assert step["contact_release_times_s"][1] == pytest.approx(0.24, abs=0.03)


@pytest.mark.parametrize(("label", "seed", "mismatch", "releases", "before"), [
    ("inflow ×1.3", 1002, {"inflow_scale": 1.3}, [0.13, 0.28, 0.13], "latched from 15 to 24.1 s"),
    ("body drag ×2", 2024, {"body_drag_scale": 2.0}, [0.16, 0.12, 0.31], "2.71 s"),
])
def test_a_contact_that_saturated_a_rotor_is_released_on_its_torque(label, seed, mismatch, releases, before):
    """``mismatch_contact_1n`` adapting, on a plant that is not the model: an off-centre 1 N contact
    drives a rotor to its lower limit while it lasts (0.1-0.25 N·m of torque), and as it ends the
    wind's error (a vertical gust during the held contact, or the wind tracked against a model off
    by ×2) keeps the force from dropping by half. Its torque drops clean: the torque tests release,
    now that only a rotor at a limit in the window's later half (after the drop) vetoes them, not
    the saturation of the contact itself within the window, and that the torque-led test also
    reads the drop on the contact torque estimate (as the rotors leave their limit the model's
    torque moves with their speeds, which hides the drop of the external torque). Measured
    releases as listed, before:
    ``before`` (the second contact of seed 1002, the third of 2024); no false stretch, nothing
    latched. Tolerance 0.05 s."""
    m = run_with_wind("mismatch_contact_1n", seed, mismatch=mismatch, adapt=True).metrics
    assert m["contact_release_times_s"] == pytest.approx(releases, abs=0.05), label
    assert not m["contact_latched"] and m["contact_false_stretches"] == 0


@pytest.mark.parametrize(("field", "value"), [("release_torque_veto", 0.0), ("release_torque_veto", math.nan),
                                              ("restore_wind_lookback", 0.0),
                                              ("restore_wind_lookback", math.inf),
                                              ("release_torque_drop", -0.1), ("release_torque_drop", 1.0),
                                              ("release_torque_drop", math.nan),
                                              ("release_torque_force_keep", 0.0),
                                              ("release_torque_force_keep", 1.5)])
def test_release_settings_are_validated(field, value):
    from aerowrench.errors import ParameterError
    from aerowrench.estimation.wind import WindEstimatorParams

    with pytest.raises(ParameterError, match=f"wind.{field}"):
        WindEstimatorParams(**{field: value})
    WindEstimatorParams(release_torque_veto=math.inf)  # inf: the torque check off
