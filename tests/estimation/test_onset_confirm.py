"""The onset confirmation (``onset_confirm``, ``onset_level``): a force sample above a lower level
than the gate is held out of the wind filter, and a run of them raises the ``nis`` detector, so a
step of contact force is not taken as wind before it can show."""

import math

import numpy as np
import pytest
from wind_runs import run_with_wind

from aerowrench.errors import ParameterError
from aerowrench.estimation.wind import WindEstimator, WindEstimatorParams
from aerowrench.observer import _load_aero_model
from aerowrench.sensors import REALISTIC, Measurement
from aerowrench.vehicle import PRESETS


def _run(seed: int, compiled: bool = True, **wind):
    """``mismatch_contact_1n`` run ``seed``, the observer adapting, its ``[wind]`` fields ``wind`` changed."""
    return run_with_wind("mismatch_contact_1n", seed, compiled, **{"adapt": True, **wind})


def _first_flag(log, t_on: float) -> float:
    """Seconds from ``t_on`` to the fused contact flag's first sample at or after it."""
    t = log.t.to_numpy()
    k = np.flatnonzero((t >= t_on - 1e-9) & log["det_contact_flag"].to_numpy(bool))
    return float(t[k[0]] - t_on) if len(k) else math.inf


def test_a_contact_taken_for_wind_is_confirmed_within_a_tenth_of_a_second():
    """Run seed 1029 (about 11 m/s, adapting), third contact (1 N at 22 s): its first sample's force
    NIS is 17.1, below the gate (28.6); taken as wind, the wind estimate moves 2.5 m/s within 0.1 s,
    the NIS falls to 11, 3, 1 and the contact is flagged 1.77 s late. With three samples in a row above
    p = 0.01 (11.3) confirming, the wind is held over them (NIS 17.2, 15.7, 17.1) and the flag rises
    at the third, 0.02 s in (measured; compiled path: tests/test_observer_compiled.py checks it
    against ``Observer.step`` with the rule on). Without the rule the windowed onset test alone
    flags it at 0.03 s."""
    on = _run(1029, onset_confirm=3, onset_level=0.01)
    assert on.info.get("compiled") and "compiled_reason" not in on.info
    log = on.log
    k = np.flatnonzero(np.abs(log.t.to_numpy() - 22.0) < 5e-3)[0]
    nis = log["det_nis_stat"].to_numpy()[k:k + 3]
    np.testing.assert_allclose(nis, [17.19, 15.67, 17.11], atol=0.1)
    assert log["det_nis_flag"].to_numpy(bool)[k + 2] and not log["det_nis_flag"].to_numpy(bool)[k:k + 2].any()
    assert _first_flag(log, 22.0) == pytest.approx(0.02, abs=1e-6)
    off = _run(1029, onset_confirm=0, onset_window=0).log
    assert _first_flag(off, 22.0) == pytest.approx(1.77, abs=0.02)
    # the windowed onset test alone (the default's 5 samples) sees it too, 0.03 s in
    window = _run(1029, onset_confirm=0).log
    assert _first_flag(window, 22.0) == pytest.approx(0.03, abs=1e-6)


def test_off_is_the_gate_alone_and_the_lower_level_holds_the_wind():
    """One filter step: a force innovation between the lower level and the gate is used without the
    rule, held out with it (the wind then moves by the powers alone); ``onset_confirm = 0`` gives the
    step of the gate alone bit for bit whatever ``onset_level``."""
    veh = PRESETS["seed"]
    model = _load_aero_model("seed")
    base = WindEstimator(model, veh, REALISTIC, WindEstimatorParams(onset_confirm=0), 0.01)
    off = WindEstimator(model, veh, REALISTIC, WindEstimatorParams(onset_confirm=0, onset_level=0.3), 0.01)
    assert WindEstimatorParams().onset_confirm == 3  # the default: on
    on = WindEstimator(model, veh, REALISTIC, WindEstimatorParams(onset_confirm=2, onset_level=1e-3), 0.01)
    assert math.isinf(off.onset_gate) and on.onset_gate == pytest.approx(16.27, abs=0.01)
    assert base.gate == pytest.approx(28.55, abs=0.01)  # 1 per hour at 100 Hz
    om = np.full(veh.n_rotors, veh.hover_omega)
    s0 = base.initial_state()._replace(P=np.eye(3) * 0.05)
    a_hover = np.array([0.0, 0.0, -veh.k_f * veh.hover_omega**2 * veh.n_rotors / veh.mass])
    for push, used_on in ((0.1, True), (0.2, False)):  # N along x: NIS 5.5 / 22.0 (measured)
        m = Measurement(0.0, a_hover + np.array([push / veh.mass, 0.0, 0.0]), np.zeros(3), om, np.zeros(3),
                        np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.full(veh.n_rotors, 40.0))
        sb, ob = base.step(s0, m, 0.01, False)
        so, oo = off.step(s0, m, 0.01, False)
        sn, on_ = on.step(s0, m, 0.01, False)
        assert np.array_equal(sb.x, so.x) and np.array_equal(sb.P, so.P) and ob.nis_force == oo.nis_force
        assert ob.force_used and on_.force_used == used_on
        assert (on.onset_gate < ob.nis_force < base.gate) != used_on


@pytest.mark.parametrize(("field", "value"), [("onset_confirm", -1), ("onset_confirm", 1.5),
                                              ("onset_confirm", True), ("onset_level", 0.0),
                                              ("onset_level", 1.0), ("onset_level", math.nan)])
def test_onset_settings_are_validated(field, value):
    with pytest.raises(ParameterError, match=f"wind.{field}"):
        WindEstimatorParams(**{field: value})
