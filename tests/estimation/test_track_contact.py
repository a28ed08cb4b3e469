"""The wind tracked during a contact (``track_during_contact``): the contact taken as a known force
in the wind filter's force measurement, so the wind follows turbulence while a contact is flagged and
the contact estimate drops when the contact ends."""

import dataclasses
import math

import numpy as np
import pytest
from wind_runs import run_with_wind

from aerowrench.errors import ParameterError
from aerowrench.estimation.wind import WindEstimator, WindEstimatorParams
from aerowrench.observer import _load_aero_model
from aerowrench.rotations import quat_to_rotmat
from aerowrench.sensors import REALISTIC, Measurement
from aerowrench.vehicle import PRESETS


def test_a_known_contact_force_is_taken_out_of_the_force_measurement():
    """The filter step with a contact force ``c_W`` on the accelerometer and ``c_W`` given as known is
    the contact-free step: the same wind, covariance and model wrench (to rounding), the force used
    although the contact is flagged, at the process noise times ``q_track_factor`` (1 here; less
    with the default 0.1); ``hold`` is the contact's process noise with the force still used."""
    veh = PRESETS["seed"]
    we = WindEstimator(_load_aero_model("seed"), veh, REALISTIC,
                       WindEstimatorParams(adapt=True, track_during_contact=True, q_track_factor=1.0), 0.01)
    q = np.array([math.cos(0.05), 0.03, math.sin(0.05), 0.0])
    q /= np.linalg.norm(q)
    om = np.full(veh.n_rotors, veh.hover_omega) * np.array([1.01, 0.99, 1.0, 1.02])[:veh.n_rotors]
    base = Measurement(0.0, np.array([0.3, -0.2, -9.6]), np.zeros(3), om, np.zeros(3),
                       np.array([0.5, -0.3, 0.1]), q, np.full(veh.n_rotors, 40.0))
    c_W = np.array([0.7, -0.4, 0.3])
    pushed = dataclasses.replace(base, acc_B=base.acc_B + quat_to_rotmat(q).T @ c_W / veh.mass)
    s0 = we.initial_state()._replace(x=np.array([4.0, -2.0, 0.3, 0.01, -0.01, 0.0, 0.0]))
    free_s, free = we.step(s0, base, 0.01, False, adapt=False)
    known_s, known = we.step(s0, pushed, 0.01, True, adapt=False, f_contact_W=c_W)
    np.testing.assert_allclose(known_s.x, free_s.x, atol=1e-12)
    np.testing.assert_allclose(known_s.P, free_s.P, atol=1e-12)
    np.testing.assert_allclose(known.f_aero_W, free.f_aero_W, atol=1e-12)
    assert known.force_used and free.force_used
    np.testing.assert_allclose(known.f_meas_W - free.f_meas_W, c_W, atol=1e-12)
    held_s, held = we.step(s0, pushed, 0.01, True, adapt=False, f_contact_W=c_W, hold=True)
    assert held.force_used and np.trace(held_s.P[:3, :3]) < np.trace(known_s.P[:3, :3])
    slow = WindEstimator(_load_aero_model("seed"), veh, REALISTIC,
                         WindEstimatorParams(adapt=True, track_during_contact=True), 0.01)
    slow_s, _ = slow.step(s0, pushed, 0.01, True, adapt=False, f_contact_W=c_W)
    assert np.trace(held_s.P[:3, :3]) < np.trace(slow_s.P[:3, :3]) < np.trace(known_s.P[:3, :3])


def _run(seed: int, compiled: bool = True, **wind) -> dict:
    """``mismatch_contact_1n`` run ``seed``, the observer adapting, its ``[wind]`` fields ``wind`` changed."""
    return run_with_wind("mismatch_contact_1n", seed, compiled, **{"adapt": True, **wind})


def test_the_wind_tracked_during_a_contact_lets_the_flag_drop_when_it_ends():
    """Run seed 1005 (11-13 m/s, adapting): during the first 1 N contact (8-10 s) the turbulence moves
    the wind by about 2.5 m/s; held, the wind was 4.6 m/s off at the contact's end, the contact
    estimate turned into a phantom and the flag stayed up 2.63 s after it (latched). Tracked, the
    three contacts release in 0.18, 0.16, 0.26 s, nothing latches, the contact force RMSE goes from
    0.65 to 0.38 N and the wind RMSE from 1.31 to 0.70 m/s (measured; 0.18, 0.25, 0.43 s before the
    torque-led release also looked at the contact torque estimate; before the hubs' velocities were
    in the model's torque 0.24, 0.25, 0.46 s, 0.81 -> 0.44 N, 1.55 -> 0.82 m/s)."""
    res = _run(1005, compiled=False, track_during_contact=True)
    # the compiled chain runs the same rule: the same log to 1e-9
    fast = _run(1005, compiled=True, track_during_contact=True)
    assert fast.info.get("compiled") and "compiled_reason" not in fast.info
    cols = [c for c in res.log.columns if c.startswith(("est_", "det_"))]
    np.testing.assert_allclose(fast.log[cols].to_numpy(float), res.log[cols].to_numpy(float),
                               rtol=0, atol=1e-9)
    m = res.metrics
    assert m["contact_release_times_s"] == pytest.approx([0.18, 0.16, 0.26], abs=0.05)
    assert not m["contact_latched"] and m["contact_false_stretches"] == 0
    assert m["contact_force_rmse_N"] == pytest.approx(0.38, abs=0.05)
    assert m["wind_rmse_m_s"] == pytest.approx(0.70, abs=0.1)
    # the wind held (and without the release on the onset's step, which does part of what tracking
    # does here: "onset" below)
    off = _run(1005, compiled=False, track_during_contact=False, release_onset_step=False).metrics
    assert off["contact_latched"] and off["contact_release_times_s"][0] == pytest.approx(2.63, abs=0.05)
    assert off["contact_force_rmse_N"] == pytest.approx(0.65, abs=0.05)
    assert off["wind_rmse_m_s"] == pytest.approx(1.31, abs=0.1)
    # held, with the onset step: released (0.35, 0.12, 0.27 s), but the contact force and the wind
    # still as held (0.66 N, 1.08 m/s): what tracking adds is the wind during the contact
    onset = _run(1005, compiled=True, track_during_contact=False).metrics
    assert not onset["contact_latched"] and onset["contact_false_stretches"] == 0
    assert onset["contact_release_times_s"] == pytest.approx([0.35, 0.12, 0.27], abs=0.03)
    assert onset["contact_force_rmse_N"] == pytest.approx(0.66, abs=0.05)
    assert onset["wind_rmse_m_s"] == pytest.approx(1.08, abs=0.1)


@pytest.mark.parametrize(("field", "value"), [("contact_hold_tau", 0.0), ("contact_hold_tau", -1.0),
                                              ("contact_hold_tau", math.nan), ("q_track_factor", 0.0),
                                              ("q_track_factor", math.inf), ("q_track_factor", math.nan)])
def test_tracking_settings_are_validated(field, value):
    with pytest.raises(ParameterError, match=f"wind.{field}"):
        WindEstimatorParams(**{field: value})
    with pytest.raises(ParameterError, match="wind.track_during_contact"):
        WindEstimatorParams(method="power", track_during_contact=True)
    WindEstimatorParams(contact_hold_tau=math.inf)  # inf: the known contact fixed after its first window


def test_tracking_is_the_default_where_the_force_is_in_the_filter():
    """Unset, ``track_during_contact`` is on for the methods that use the force measurement and off
    (not an error) for those that do not; False holds the wind."""
    assert WindEstimatorParams().tracks_contact
    assert WindEstimatorParams(method="force").tracks_contact
    assert not WindEstimatorParams(method="power").tracks_contact
    assert not WindEstimatorParams(method="mlp").tracks_contact
    assert not WindEstimatorParams(track_during_contact=False).tracks_contact
    assert WindEstimatorParams(method="fusion", track_during_contact=True).tracks_contact


def test_light_air_holds_the_wind_during_a_contact():
    """Below ``track_min_airspeed`` (5 m/s) the wind is held during a contact: ``calm_push`` (a 2 N
    push in calm air) gives the held rule's log exactly, and its wind moves 0.32 m/s during the push;
    tracked from zero airspeed the filter takes up model error at the pushed attitude and moves the
    wind 0.41 m/s (measured). Invalid settings name the field."""
    default = run_with_wind("calm_push")
    held = run_with_wind("calm_push", track_during_contact=False)
    low = run_with_wind("calm_push", track_min_airspeed=0.0)
    cols = [c for c in default.log.columns if c.startswith(("est_", "det_"))]
    np.testing.assert_array_equal(default.log[cols].to_numpy(float), held.log[cols].to_numpy(float))
    assert default.metrics["wind_shift_during_contact_m_s"] == pytest.approx(0.32, abs=0.03)
    assert low.metrics["wind_shift_during_contact_m_s"] == pytest.approx(0.41, abs=0.03)
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ParameterError, match="wind.track_min_airspeed"):
            WindEstimatorParams(track_min_airspeed=bad)


def test_the_end_of_a_known_contact_is_not_learnt_as_wind():
    """``mismatch_contact_1n`` seed 1005 on rotor drag ×0.7, adapting. Its second contact (1 N at
    15-17 s, 12-13 m/s of airspeed) carries a torque that takes two rotors to their limits, and the
    wind is tracked with the contact known. As the contact ends the measured force steps by the known
    contact, and the model's 15 % relative error of the aerodynamic force lets that step through the
    gate. Without the onset confirmation the tracked wind takes 2.4 m/s of it within 0.2 s, the
    contact estimate stays at 0.9 N and a phantom latches: released after 3.98 s (measured). With it,
    its lower level (11.3) holds such samples out while the contact is known, and the flag drops
    0.24 s after the contact ends (measured). The torque-led release sees this end too, now that the
    rotors at their limits during the contact do not veto it (only a limit in the window's later half
    does): without the onset confirmation 0.25 s; the 3.98 s and the latch come back with the
    torque-led test off as well. (On seed 2024 of the model's own plant, the case this
    was found on, the third contact now releases in 0.32 s either way: the hubs' velocities in the
    model's torque changed it.)"""
    def second_release(**wind):
        r = run_with_wind("mismatch_contact_1n", 1005, adapt=True, mismatch={"rotor_drag_scale": 0.7}, **wind)
        t, on = r.log.t.to_numpy(), r.log.true_contact.to_numpy(bool)
        fl = r.log.det_contact_flag.to_numpy(bool)
        end = np.flatnonzero(on[:-1] & ~on[1:])[1] + 1
        down = np.flatnonzero(~fl[end:])
        return (t[end + down[0]] - t[end] if len(down) else math.inf), r.metrics["contact_latched"]

    rel, latched = second_release()
    assert rel == pytest.approx(0.24, abs=0.05) and not latched
    rel, latched = second_release(onset_confirm=0)
    assert rel == pytest.approx(0.25, abs=0.05) and not latched
    rel, latched = second_release(onset_confirm=0, release_torque_drop=0.0)
    assert rel > 3.5 and latched
