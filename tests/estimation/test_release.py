"""The release rule in turbulence: a contact's end seen in the horizontal force and the torque when a
vertical gust moves the force."""

from aerowrench.experiments.runner import scenario_run
from aerowrench.experiments.scenarios import find_scenario, load_scenario
from aerowrench.sim import simulate


def test_flag_drops_when_a_gust_hides_the_force_drop():
    """``mismatch_contact_1n``, run seed 1004: three 1 N contacts at off-centre points in light Dryden
    turbulence around 5-7 m/s. As the second ends (t = 17 s) a vertical gust adds 1.4 N of upward
    aerodynamic force within 0.8 s, so the external force does not drop as the contact's did: with
    the three-axis force test alone the flag stayed up for 4.9 s (until the third contact's release),
    the powers meanwhile pulling the held wind 3 m/s off. The horizontal force and the contact's
    torque (0.088 N·m) both drop cleanly, with no rotor at a limit, and the rule releases on them:
    measured releases 0.15, 0.14, 0.25 s, no false stretch."""
    sc, run = scenario_run(load_scenario(find_scenario("mismatch_contact_1n")), seed=1004)
    m = simulate(**run, compiled=True).metrics
    print("release times (s):", m["contact_release_times_s"])
    assert len(m["contact_release_times_s"]) == 3
    assert max(m["contact_release_times_s"]) <= 0.3
    assert not m["contact_latched"] and m["contact_false_stretches"] == 0
