"""Online wind / airspeed estimation, discrimination of aerodynamic and contact wrench (SPEC §6).

Methods (``method=``), all run every control step on measurements only:

``"power"``   momentum theory on each rotor's measured speed and electrical power
              (s-CAFE "method B"). Works during contact. Observes the axial speed ``V_c`` and
              the *magnitude* of the in-plane airspeed ``|V_xy|`` only: with parallel rotors
              and ``w_B ≈ 0`` the horizontal direction is not observable (the gradient of the
              powers with respect to it is zero), so alone it cannot start from calm air.
``"force"``   inverts the aerodynamic force model on the instantaneous external force
              ``m a_B - f_B`` (accelerometer) while no contact is flagged ("method A").
              Observes the full airspeed, but any contact force is taken for wind.
``"mlp"``     the seed's data-driven model (eq. 15) trained in the virtual wind tunnel:
              airspeed from rotor speeds, powers, attitude and the external force, low-pass
              filtered (τ = 0.3 s).
``"fusion"``  (default) one extended Kalman filter on the wind ``w_W`` (random walk) with
              both measurement sets: powers always, the force where its innovation is
              consistent with the powers (gate) and no contact is flagged -- or, during a
              contact (``track_during_contact``, on by default for ``"force"`` and
              ``"fusion"``), the force less the contact taken as a known force. With the
              wind held during contact (``track_during_contact=False``) the horizontal
              direction comes from the force and is held, with the magnitude still tracked
              by power, during contact.

The filter's force innovation is also the force-side contact test: a push through the
centre of mass makes no torque, but the airspeed it implies disagrees with the powers.
Its normalised innovation squared (3 degrees of freedom) is compared with a chi-square
threshold at the stated false-alarm rate.

Discrimination: the aerodynamic wrench is the model at the estimated airspeed; the wrench
estimator is given it as a known term (``model_wrench``), so its output *is* the contact
wrench (SPEC §4, last paragraph; §6).

The filter and the model evaluations run compiled (numba: :func:`aerowrench.kernels.wind_ekf_step`
on :func:`aerowrench.kernels.est_model`, the one implementation of the estimator's model, which
:class:`~aerowrench.aero.model.EstimatorAeroModel` also evaluates; checked against a numpy
transcription in tests/estimation/test_wind_estimation.py), so a step costs microseconds (about
2.5 µs: the filter solves the model's inflow at its seven airspeeds side by side, with
est_model's own steps and numbers; the step is checked against a numpy transcription in
tests/estimation/test_wind_filter_kernel.py).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
from scipy import stats

from .._choices import WIND_METHODS
from ..aero.model import INFLOW_NEWTON, EstimatorAeroModel
from ..errors import ParameterError
from ..kernels import ONSET_WINDOW_MAX, est_model, ident_restart, take_identified, wind_ekf_step, wind_prep
from ..rotations import quat_to_rotmat
from ..sensors import Measurement, SensorParams
from ..vehicle import VehicleParams, rotor_wrench

__all__ = ["WIND_METHODS", "WindEstimatorParams", "WindEstimator", "WindState", "WindOutput", "model_eval"]



def model_eval(model: EstimatorAeroModel, omega, v_r_B):
    """Compiled model: ``(f_B (3,), m_B (3,), P_el (n,))`` at one sample (tests compare it with numpy)."""
    n = model.n_rotors
    f, m, P = np.empty(3), np.empty(3), np.empty(n)
    est_model(np.asarray(omega, float), np.asarray(v_r_B, float), model.k_f, model.rho, model.rotor_area,
              np.ascontiguousarray(model.rotor_positions, float), model.d_xy, model.d_z, model.cd_area,
              model.k_inflow, model.eta, model.p_idle, INFLOW_NEWTON, f, m, P, None)
    return f, m, P


@functools.lru_cache(maxsize=256)
def _chi2_isf(p: float, dof: float) -> float:
    """``scipy.stats.chi2.isf(p, dof)``, once per arguments (each observer of a sweep asks again)."""
    return float(stats.chi2.isf(p, dof))


#: the relative force error of a model that states none (the presets' fitted models; fraction)
MODEL_REL_FORCE_DEFAULT = 0.15
#: the least relative force error taken from a model's own statement: a fit on steady (calm-air)
#: flight does not show the unsteady error of gusts and lag (fraction)
MODEL_REL_FORCE_FLOOR = 0.05


def resolve_params(params: WindEstimatorParams, model: EstimatorAeroModel) -> WindEstimatorParams:
    """``params`` with ``model_rel_force`` set: as given, or from the model's statement
    (``relative_residual_force`` of its report, at least :data:`MODEL_REL_FORCE_FLOOR`), or
    :data:`MODEL_REL_FORCE_DEFAULT`."""
    if params.model_rel_force is not None:
        return params
    rep = model.report if isinstance(getattr(model, "report", None), dict) else {}
    stated = rep.get("relative_residual_force")
    rel = (max(float(stated), MODEL_REL_FORCE_FLOOR) if stated is not None and math.isfinite(stated)
           else MODEL_REL_FORCE_DEFAULT)
    return replace(params, model_rel_force=rel)


@dataclass(frozen=True)
class WindEstimatorParams:
    """Tuning of the online wind estimator (validated).

    Parameters
    ----------
    method : {"power", "force", "mlp", "fusion"}
    q_wind : float
        Wind random-walk intensity (m²/s³): how fast the filter lets the wind change.
    sigma_p0 : float
        Initial wind uncertainty (m/s, 1-sigma per axis).
    model_rel_force : float or None
        Relative error of the aerodynamic force model (fraction of the predicted force, 1-sigma),
        in the filter's force noise and the contact test. None (default): the figure the model
        states, ``relative_residual_force`` of its report (an identified vehicle file's ``[aero]``
        table: the fit's in-plane residual relative to the in-plane force), but at least
        :data:`MODEL_REL_FORCE_FLOOR` (what a steady fit cannot show: gusts, lag); a model that
        states none (the presets' fitted models), :data:`MODEL_REL_FORCE_DEFAULT`.
    power_model_W : float
        Power model error per rotor (W, 1-sigma), added to the sensor noise.
    false_alarm_rate : float
        Design false-alarm rate of the force-innovation test (1/s).
    mlp_tau : float
        Low-pass time constant of the MLP output (s).
    q_contact_factor : float
        Factor on ``q_wind`` while contact is flagged: the wind is taken as steady during a
        contact (powers alone would otherwise let the unobservable direction wander; letting the
        wind move along the airspeed only, where the powers see it, was measured worse: a push
        changes the powers too).
    arm_time : float
        Start-up time (s) during which no contact is declared while the filters converge; the
        force is not gated in it (an unconverged filter would take its own error for a contact).
    power_window : float
        Time constant (s) of the averaged power-innovation test, which catches a contact that
        grows too slowly for the per-sample force gate (the filter would take it for wind, and
        the powers then disagree).
    power_test : bool
        Use the averaged power-innovation test in detection. Off by default: in moderate
        turbulence the filter's wind lags the powers and the test false-alarms (measured in
        ``dryden_hover``); on in steady wind it catches slowly growing contacts (``tether_wind``).
    min_contact_force, min_contact_torque : float
        Floors of the contact-wrench test in wind (N, N·m): what the aerodynamic model's
        unsteady error (turbulence, lag) can produce alone.
    model_residual_force : float or None
        The aerodynamic model's own steady error (N, 1-sigma on every axis), added to the
        variance of the contact-wrench test: what the model leaves unexplained in steady flight.
        None: the figures the model states (``residual_force_N`` of its report, body x, y, z; an
        identified vehicle file's ``[aero]`` table gives, per axis, the RMS over speed bins of the
        fit's median residuals), 0 where it states none.
    release_fraction : float
        The release rule (in :class:`~aerowrench.observer.Observer`): while a contact is flagged
        the wind is held, so after the contact ends the wind's change meanwhile would keep the
        flag up. A contact is taken as ended when, over the estimator's settling time ``2/K``,
        the external force, or the contact estimate itself, has dropped by at least this fraction
        of the contact force estimated at its start; the contact estimate then restarts from zero
        and the wind filter re-acquires from the force.
    release_torque_veto : float
        The release rule's torque check (N·m): a force drop does not release while the contact
        torque estimated at the window's start exceeded this and has not dropped by
        ``release_fraction`` too (a gust moved the force; the contact still holds). inf: no check.
    release_torque_drop : float
        The release rule's torque-led test (fraction, 0 to < 1; 0: off): a contact whose torque at the
        window's start exceeded ``release_torque_veto`` is also taken as ended when that torque has
        dropped by at least this fraction over the window (in the external torque, or in the contact
        torque estimate itself: as rotors leave a limit the model's torque moves with their speeds)
        while the contact estimate fell to at most ``release_torque_force_keep`` of the contact force
        estimated then, with no rotor at a limit in the window's later half (a contact that
        saturates a rotor does so until it ends): a gust as a contact ends may keep the force from
        the full drop, but hardly moves the torque.
    release_torque_force_keep : float
        That test's force condition (fraction, > 0 and <= 1): the contact estimate's share of the
        window start's contact force left at most this. A steady push keeps it near 1 while an inertia
        error's phantom torque rises and falls (measured: 0.8 and 0.9 both keep a 2 N push on a 10 %
        heavier vehicle flagged; 0.9 released more of the latched contacts).
    release_onset_step : bool
        The release rule also ends a contact whose external force and torque both undid, over the
        window, the steps they rose with (each to ``release_fraction``; the steps taken from before
        the flag rose to the end of its first window, the torque's above ``release_torque_veto``),
        where the contact estimate has drifted from the contact meanwhile: the wind held while it
        changed (measured in the mismatch benchmark's contact sweeps, four seed sets: latched runs
        6 → 5, release p90 0.01-0.03 s shorter, false stretches and late contacts unchanged). A
        gust undoes a force step within a contact, not its torque, so a contact without a torque
        step above the veto level (a push through the centre of mass) is left to the other tests.
    release_on_drop : bool
        A flag that was up throughout the release window and drops with the detectors armed ends
        the contact as a release does (re-acquisition, estimate restarted): without it the held wind
        lets the flag flicker back up.
    restore_wind_onset : bool
        When a flag rises after a flag-free window of ``2/K``, the wind goes back to its value
        ``restore_wind_lookback`` before (what the filter learnt from the contact's first samples,
        before the flag rose, is undone); the contact estimate follows the model's change.
    restore_wind_lookback : float
        How far back (s) that wind is taken (at most the release window ``2/K``): a flag rises
        within a few samples of a contact's onset, and farther back the wind itself has moved
        (measured: 0.1 s gave fewer false stretches in the contact sweeps than 0.2 or 0.4 s).
    reacquire_time : float
        Seconds of that re-acquisition (force not gated, wind uncertainty reset to ``sigma_p0``;
        the detectors are off meanwhile).
    adapt : bool
        Online adaptation of the model's uncertain terms (methods ``"force"`` and ``"fusion"``):
        the filter's state gains three log-gains, random walks, learnt only from samples whose force
        enters the update (no contact flagged, not re-acquiring after a release, the sample in the
        model's domain, the force innovation within the gate), held otherwise: ``g_T`` on the force
        balance (measured force ``g_T f_aero + (g_T - 1) f_rotors``: a mass error is exactly such a
        gain, ``m_model/m_true``; a thrust-coefficient error nearly), ``g_P`` on the electrical power
        above idle (motor and ESC efficiency); with ``adapt_drag`` three more: ``s_R`` on the
        in-plane rotor drag, ``s_B`` on the body drag and ``g_λ`` on the inflow term ``k_inflow``.
    adapt_sigma0 : float
        Prior 1-sigma of ``ln g_T`` and ``ln g_P`` (dimensionless; 0.03: about 3 %).
    adapt_sigma0_drag : float
        Prior 1-sigma of ``ln s_R`` and ``ln s_B``.
    adapt_q, adapt_q_drag : float
        Random-walk intensities of ``ln g_T``, ``ln g_P`` and of ``ln s_R``, ``ln s_B``, ``ln g_λ``
        (1/s): how fast the learnt model may drift once it has converged.
    adapt_bound, adapt_bound_drag : float
        Bounds on ``|ln g_T|``, ``|ln g_P|`` (0.3: ×0.74 to ×1.35) and on ``|ln s_R|``, ``|ln s_B|``,
        ``|ln g_λ|`` (1.0: ×0.37 to ×2.7; a plant with twice the model's body drag needed ×2.15).
    adapt_vertical_window, adapt_vertical_sigma : float
        In hover a steady vertical wind and the thrust and power gains are not told apart (two
        measurements for three unknowns). While the gains learn, the vertical wind's running mean
        over ``adapt_vertical_window`` (s) is taken as zero within ``adapt_vertical_sigma`` (m/s):
        what persists is the model's error, gusts are wind (a pseudo-measurement on a seventh
        state, the running mean; see :func:`~aerowrench.kernels.wind_ekf_step`).
    adapt_drag : bool
        Let the drag scales ``s_R``, ``s_B`` and the inflow gain ``g_λ`` learn too (off by default:
        in hover in steady wind a drag scale
        and the airspeed trade off, the powers' dependence on the in-plane airspeed being too weak
        and itself scaled by ``g_P``; measured, a learning scale drifted to ×1.7 at 4.8 m/s and took
        1.9 m/s off the wind). Where the flight manoeuvres (ground-speed changes in steady wind)
        the scales are observable, the rotor drag (linear in the airspeed) told from the body drag
        (quadratic) and the inflow term (the vertical force's change with the airspeed); they are
        held while the ground speed is under ``adapt_drag_ground_speed``.
    adapt_drag_airspeed : float
        Airspeed (m/s) from which the drag scales and the inflow gain learn (below it the drag
        force is too small to tell a scale from an airspeed error).
    adapt_max_airspeed : float
        Airspeed (m/s) above which the gains do not learn (default inf: no limit). The model's own
        error grows with the airspeed (on the model's own plant, gains learnt at 4.6 m/s in
        turbulence went to ×1.036 / ×0.974); a limit of 3 m/s was measured, and was not better on
        balance (docs/wind.md).
    track_during_contact : bool or None
        Keep using the force in the wind filter while a contact is flagged (in
        :class:`~aerowrench.observer.Observer`). None (the default): on for the methods ``"force"``
        and ``"fusion"``, off for ``"power"`` and ``"mlp"`` (no force measurement in the filter;
        :attr:`tracks_contact` is the resolved setting); False: the wind held during a contact
        (the rule before tracking). Once the flag has been up for the
        release window ``2/K``, the contact is taken as a known, slowly varying force ``c_W`` (N,
        world): the mean over that window of the instantaneous remainder ``m a − f_rotors − f_aero``
        (the wind held meanwhile), then following it with ``contact_hold_tau``. The filter is fed
        the force measurement less ``c_W`` (body frame at each sample), at ``q_wind ×
        q_track_factor`` and through the force gate, so the wind keeps tracking turbulence during a
        long contact; when the contact ends the measured force steps by ``−c_W``, which the gate
        keeps out (the wind is held again while it does: the contact may have ended) and the
        release rule sees. The detectors' force test takes the smaller of the NIS with ``c_W``
        taken out and with it left in (a force that either the wind with the known contact or the
        wind alone explains is no sign of a contact), so a contact the release rule misses drops
        with its remainder as with the wind held, not only once ``c_W`` has decayed. The model's
        gains do not learn meanwhile. The compiled observer
        (:func:`aerowrench.kernels.observer_run`) runs the same rule.
    contact_hold_tau : float
        Time constant (s, > 0) with which that known contact force follows the remainder after its
        first window (inf: fixed at the window's mean). 1 s: in the 1 N contact sweeps of the nine
        model-mismatch cases 3 of 306 runs latched, against 5 with it fixed (15 with the wind held).
    q_track_factor : float
        Factor (> 0) on ``q_wind`` while the wind is tracked during a contact (0.1: the wind's
        random walk at a tenth of its intensity). Near zero airspeed the force hardly sees the wind,
        and at the full process noise the filter's own noise moved the wind by 0.35-0.42 m/s during
        the push of ``calm_push`` (0.18-0.29 m/s at 0.1).
    track_min_airspeed : float
        Airspeed (m/s, ≥ 0; the estimated one, ``|v_W - w_W|``) from which the wind is tracked
        during a contact (below it, held). In light air the force hardly sees the wind and what the
        tracking takes up is mostly a changing contact: a press that grows against a wall at 3 m/s
        went into the wind (contact force 0.83 N of 1.45 N), and in ``calm_push`` the wind drifted
        0.41 m/s (0.32 m/s held). 5 m/s: the turbulence that moves the wind during a contact grows
        with it (the latched runs of the 1 N contact sweep were at 10-12 m/s).
    onset_confirm : int
        Onset confirmation of a contact (method ``"fusion"``; 0: off; 3, the default, measured best:
        docs/wind.md). A step of contact force whose first sample's force NIS stays below the gate
        is otherwise taken as wind, and the wind estimate, moving towards it, hides the contact.
        With this rule a force sample whose NIS exceeds the lower level ``onset_level`` is held out
        of the filter's update as at the gate (the wind predicted only, nothing learnt from it), and
        where ``onset_confirm`` samples in a row do so (against the wind so held) the ``nis``
        detector fires as at the gate; a shorter run of such samples is simply not learnt. A run
        starts only while no contact is flagged, past the start-up and re-acquisition; once it has
        confirmed, it goes on through the contact it raised, the ``nis`` flag up while the samples
        stay above the level. Their NIS is then taken against the wind alone: with the wind tracked
        during the contact, the contact taken as known is left in the measurement, since the wind
        and the known contact explaining the force is no sign that the contact has ended. The
        rule runs in :class:`~aerowrench.observer.Observer`, and the compiled observer runs the
        same.
    onset_level : float
        The lower level as a per-sample tail probability of the force NIS (chi-squared, 3 dof;
        0.01: 11.34, against the gate's 28.6 at 1/h and 100 Hz). Under the model, ``n`` samples in a
        row above it have probability about ``onset_level ** n`` per sample (the innovations of a
        consistent filter are white; a held sample's successor shares the held wind's error, which
        makes it larger: docs/wind.md).
    onset_window : int
        The windowed onset test (method ``"fusion"``; samples, 0: off, at most 16): the in-plane
        force innovations (body x, y) of the last ``onset_window`` samples, summed, against their
        summed covariance, ``(Σ y)ᵀ (Σ S)⁻¹ (Σ y)``; above its gate (chi-squared, 2 dof, at the
        force gate's per-sample false-alarm probability: 25.6 at 1/h and 100 Hz) the ``nis``
        detector fires, and the onset run counts as confirmed (it goes on through the contact
        while the samples stay above ``onset_level``). Without a contact it is chi-squared with
        2 dof like one sample's in-plane NIS (white innovations); a step of contact force adds up
        over the window, so a contact whose first samples stay under the gates, and whose later
        ones the wind takes up, is seen all the same. In the rotor plane only: a thrust or inflow
        model error acts along the thrust and makes successive axial innovations correlated. It
        runs only while no contact is flagged, past the start-up and re-acquisition; the window
        restarts wherever a sample's force is not tested.
    adapt_drag_ground_speed : float
        With ``adapt_drag``: the drag scale is held (its uncertainty still in the innovations) while
        the horizontal ground speed is under this (m/s, >= 0; 0: never held). In steady wind the
        airspeed changes only where the ground velocity does: hovering, the force fixes only the
        product of the scale and the airspeed, and a learning scale drifts along it. 0.5: about
        twice what station keeping moves the vehicle in steady wind (at most 0.23 m/s in the
        benchmark's flights); 1 and 1.5 m/s were measured alike (docs/wind.md).
    adapt_sigma0_inflow : float
        With ``adapt_drag``: prior 1-sigma of ``ln g_λ``, the gain on the model's inflow term
        ``k_inflow`` (the thrust's change with the airspeed; >= 0, 0: taken as known). Known, an
        inflow error, a thrust change with the airspeed, is taken for an airspeed on a manoeuvre
        and the drag scales learnt to match it (docs/wind.md, "Steady wind after a manoeuvre").
    hub_velocities : bool
        The model's torque includes the hubs' own velocities ``w_B × r_i`` (the body rates, from the
        gyro; methods ``"power"``, ``"force"`` and ``"fusion"``, not ``"mlp"``), which damp a
        rotation through each rotor's inflow and drag (to first order in them:
        :func:`~aerowrench.kernels._est_rotation_torque`); the model otherwise lumps every rotor at
        the airspeed of the CoM. Off, decelerating at the end of a circle at up to 2.3 rad/s of roll
        rate the remainder test flagged 17-25 false contacts in 20 runs (docs/wind.md).
    adapt_drag_window : float
        With ``adapt_drag``: seconds of samples (s, > 0; inf: no end) the drag scales and the
        inflow gain learn from; then they are held, their uncertainty still in the innovations. An
        identification manoeuvre at the start of a flight: the learnt drag then serves the rest of
        it, in which the wind moves freely. The window closes at the sample nearest its end (a log's
        steps, the differences of its clock, do not add up to it exactly; a flight and its log end
        it on the same sample).
    adapt_drag_q_factor : float
        With ``adapt_drag``: factor (>= 0) on the identifying filter's wind process noise ``q_wind``
        while it learns the drag (0.01: a nearly steady wind; 0: steady). At the full process noise
        the wind estimate follows the force's oscillation around a circle (its period 6 s), which
        is what tells the rotor drag (linear in the airspeed) from the body drag (quadratic) and the
        inflow term, and the scales drift with the model's structural error; held steady (0), its
        scales take up the gusts of turbulent air: measured in docs/wind.md.
    adapt_drag_noise_factor : float
        With ``adapt_drag``: factor (>= 1) on the identifying filter's measurement noise (force and
        power 1-sigmas and the model's relative force error; 3). The model's error is correlated
        over a manoeuvre, and a filter that takes it for white noise at 100 Hz takes each sample for
        new evidence: at 1 its scales ran to their bounds at high airspeed (docs/wind.md).
    """

    method: str = "fusion"
    q_wind: float = 2.0
    sigma_p0: float = 3.0
    model_rel_force: float | None = None
    power_model_W: float = 0.5
    false_alarm_rate: float = 1.0 / 3600.0
    mlp_tau: float = 0.3
    q_contact_factor: float = 0.001
    arm_time: float = 1.5
    power_window: float = 0.5
    power_test: bool = False
    min_contact_force: float = 0.25
    min_contact_torque: float = 0.02
    model_residual_force: float | None = None
    release_fraction: float = 0.5
    release_torque_veto: float = 0.04
    release_torque_drop: float = 0.5
    release_torque_force_keep: float = 0.9
    release_on_drop: bool = True
    restore_wind_onset: bool = True
    restore_wind_lookback: float = 0.1
    reacquire_time: float = 0.3
    adapt: bool = False
    adapt_sigma0: float = 0.03
    adapt_sigma0_drag: float = 0.3
    adapt_q: float = 1e-6
    adapt_q_drag: float = 1e-6
    adapt_bound: float = 0.3
    adapt_vertical_window: float = 3.0
    adapt_vertical_sigma: float = 0.05
    adapt_drag: bool = False
    adapt_drag_airspeed: float = 1.5
    adapt_max_airspeed: float = math.inf
    adapt_bound_drag: float = 1.0
    track_during_contact: bool | None = None
    contact_hold_tau: float = 1.0
    q_track_factor: float = 0.1
    track_min_airspeed: float = 5.0
    onset_confirm: int = 3
    onset_level: float = 0.01
    onset_window: int = 5
    release_onset_step: bool = True
    adapt_drag_ground_speed: float = 0.5
    adapt_sigma0_inflow: float = 0.3
    adapt_drag_window: float = 15.0
    adapt_drag_q_factor: float = 0.01
    adapt_drag_noise_factor: float = 3.0
    hub_velocities: bool = True

    def __post_init__(self):
        if self.method not in WIND_METHODS:
            raise ParameterError("wind.method", f"unknown method {self.method!r}; known: "
                                 f"{', '.join(WIND_METHODS)}")
        if self.model_rel_force is not None and not (math.isfinite(self.model_rel_force)
                                                     and self.model_rel_force > 0):
            raise ParameterError("wind.model_rel_force", f"must be finite and > 0 (or unset: the model's "
                                 f"figure), got {self.model_rel_force!r}")
        for f in ("q_wind", "sigma_p0", "power_model_W", "false_alarm_rate", "mlp_tau",
                  "q_contact_factor", "arm_time", "power_window", "min_contact_force", "min_contact_torque",
                  "release_fraction", "reacquire_time", "restore_wind_lookback", "adapt_sigma0",
                  "adapt_sigma0_drag", "adapt_q", "adapt_q_drag", "adapt_bound", "adapt_bound_drag",
                  "adapt_vertical_window", "adapt_vertical_sigma", "adapt_drag_airspeed", "q_track_factor"):
            v = getattr(self, f)
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(f"wind.{f}", f"must be finite and > 0, got {v!r}")
        r = self.model_residual_force
        if r is not None and not (math.isfinite(r) and r >= 0):
            raise ParameterError("wind.model_residual_force", f"must be finite and >= 0, got {r!r}")
        if not (self.release_torque_veto > 0):  # inf: no torque check
            raise ParameterError("wind.release_torque_veto", f"must be > 0 (inf: off), got "
                                 f"{self.release_torque_veto!r}")
        if not (self.adapt_max_airspeed > 0):  # inf: no limit
            raise ParameterError("wind.adapt_max_airspeed", f"must be > 0, got {self.adapt_max_airspeed!r}")
        if not (0.0 <= self.release_torque_drop < 1.0):
            raise ParameterError("wind.release_torque_drop", f"must be in [0, 1) (0: off), got "
                                 f"{self.release_torque_drop!r}")
        if not (0.0 < self.release_torque_force_keep <= 1.0):
            raise ParameterError("wind.release_torque_force_keep", f"must be in (0, 1], got "
                                 f"{self.release_torque_force_keep!r}")
        if not (self.contact_hold_tau > 0):  # inf: fixed after its first window
            raise ParameterError("wind.contact_hold_tau", f"must be > 0 (inf: fixed), got "
                                 f"{self.contact_hold_tau!r}")
        if self.track_during_contact is True and self.method not in ("force", "fusion"):
            raise ParameterError("wind.track_during_contact", f"needs the method 'force' or 'fusion' (the "
                                 f"force measurement in the filter), got {self.method!r}")
        if isinstance(self.onset_confirm, bool) or not isinstance(self.onset_confirm, int) \
                or self.onset_confirm < 0:
            raise ParameterError("wind.onset_confirm", f"must be an integer >= 0 (0: off), got "
                                 f"{self.onset_confirm!r}")
        if isinstance(self.onset_window, bool) or not isinstance(self.onset_window, int) \
                or not 0 <= self.onset_window <= ONSET_WINDOW_MAX:
            raise ParameterError("wind.onset_window", f"must be an integer in [0, {ONSET_WINDOW_MAX}] "
                                 f"(samples; 0: off), got {self.onset_window!r}")
        if not (0.0 < self.onset_level < 1.0):
            raise ParameterError("wind.onset_level", f"must be in (0, 1) (a per-sample probability), got "
                                 f"{self.onset_level!r}")
        if not (math.isfinite(self.adapt_drag_noise_factor) and self.adapt_drag_noise_factor >= 1):
            raise ParameterError("wind.adapt_drag_noise_factor", f"must be finite and >= 1, got "
                                 f"{self.adapt_drag_noise_factor!r}")
        if not (self.adapt_drag_window > 0):  # inf: no end
            raise ParameterError("wind.adapt_drag_window", f"must be > 0 (inf: no end), got "
                                 f"{self.adapt_drag_window!r}")
        for f in ("track_min_airspeed", "adapt_drag_ground_speed", "adapt_sigma0_inflow",
                  "adapt_drag_q_factor"):
            v = getattr(self, f)
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(f"wind.{f}", f"must be finite and >= 0, got {v!r}")
        if self.release_fraction >= 1.0:
            raise ParameterError("wind.release_fraction", f"must be < 1, got {self.release_fraction!r}")

    @property
    def tracks_contact(self) -> bool:
        """Whether the wind is tracked during a contact: ``track_during_contact``, its default (None)
        resolved by the method (on for ``"force"`` and ``"fusion"``)."""
        if self.track_during_contact is None:
            return self.method in ("force", "fusion")
        return self.track_during_contact


class WindState(NamedTuple):
    """State of the wind estimator between samples.

    Attributes
    ----------
    x : (3,) wind estimate, world NED (m/s); with online adaptation (7,): the wind, the log-gains
        ``ln g_T``, ``ln g_P``, ``ln s_R`` (:class:`WindEstimatorParams`) and the vertical wind's
        running mean (m/s); with ``adapt_drag`` (9,): and ``ln s_B``, ``ln g_λ``
    P : (3, 3), (7, 7) or (9, 9) its covariance
    nis_power_avg : float, exponential average of the power innovations' NIS
    started : bool, whether a sample has been seen (the MLP's low-pass starts on its first output)
    drag_time : float, s of samples the drag scales and the inflow gain have learnt from (their
        learning window, ``adapt_drag_window``)
    xs : (9,) or None, with ``adapt_drag``: the identifying filter's state (the same entries as
        ``x``; its wind taken as steady over the learning window), whose drag scales and inflow gain
        ``x`` takes at each sample of the window
    Ps : (9, 9) or None, its covariance
    """

    x: np.ndarray
    P: np.ndarray
    nis_power_avg: float
    started: bool
    drag_time: float = 0.0
    xs: np.ndarray | None = None
    Ps: np.ndarray | None = None


class WindOutput(NamedTuple):
    """What one wind step gives: the wind, the model's aerodynamic wrench, and the force-side test.

    Attributes
    ----------
    wind_W : (3,) m/s, world NED
    f_aero_W : (3,) N, world; m_aero_B : (3,) N·m, body -- the model at the estimated airspeed
    nis_force : float, normalised innovation squared of the force measurement (3 dof); with a
        contact force taken as known, the smaller of the NIS with it taken out and with it left in
        (what the detectors test: a force that neither the wind with the known contact nor the
        wind alone explains)
    force_used : bool, whether the force measurement entered the update (not gated out)
    f_gain_W : (3,) N, world -- the force-balance gain's correction included in ``f_aero_W`` (zero without
        adaptation): not aerodynamic, so the detectors' relative model error leaves it out
    f_meas_W : (3,) N, world -- the instantaneous external force measured, ``R (m a_B - f_rotors)``
        (any known contact force not taken out); only where the wind is tracked during contact
        (:attr:`WindEstimatorParams.tracks_contact`; else None)
    nis_force_alone : float, the force NIS against the wind alone, any known contact left in the
        measurement (``nis_force`` where none is known): the onset confirmation's statistic
    innovation : (9,) array or None, the force innovation before the update (N, body; the gate's,
        any known contact taken out) and its covariance (xx, xy, xz, yy, yz, zz; N²): the windowed
        onset test's sample
    """

    wind_W: np.ndarray
    f_aero_W: np.ndarray
    m_aero_B: np.ndarray
    nis_force: float
    force_used: bool
    f_gain_W: np.ndarray | None = None
    f_meas_W: np.ndarray | None = None
    nis_force_alone: float = 0.0
    innovation: np.ndarray | None = None


class WindEstimator:
    """Online wind estimate, aerodynamic wrench prediction and the force-side contact test.

    :meth:`step` is a pure function of (state, measurement, dt, contact flag); the object holds
    only the fixed model, noise figures and gates (and scratch buffers of the compiled kernels).

    Parameters
    ----------
    model : EstimatorAeroModel
        The estimator's own aerodynamic model (from ``aerowrench fit-aero``), not the plant's.
    vehicle : VehicleParams
        The estimator's vehicle model (mass, rotor model).
    sensors : SensorParams
        Sensor noise figures (datasheet values; used for the measurement covariances).
    params : WindEstimatorParams
    dt : float
        Nominal sample period (s): the gates' design rate.
    """

    def __init__(self, model: EstimatorAeroModel, vehicle: VehicleParams, sensors: SensorParams,
                 params: WindEstimatorParams | None = None, dt: float = 0.01):
        self.model = model
        self.vehicle = vehicle
        self.params = resolve_params(params or WindEstimatorParams(), model)
        self.dt = dt
        if model.n_rotors != vehicle.n_rotors:
            raise ParameterError("aero_model", f"has {model.n_rotors} rotors, vehicle {vehicle.n_rotors}")
        if self.params.method == "mlp" and model.mlp is None:
            raise ParameterError("wind.method", "'mlp' needs a model file with a trained MLP")
        if model.mlp is not None:
            n = vehicle.n_rotors
            q0 = np.array([1.0, 0.0, 0.0, 0.0])
            m = model.mlp_features(np.zeros(n), np.zeros(n), q0, np.zeros(3)).shape[-1]
            if model.mlp.W1.shape[1] != m:
                raise ParameterError("aero_model.mlp", f"takes {model.mlp.W1.shape[1]} inputs; this vehicle "
                                     f"gives {m}")
        s = sensors.sample_std(dt)
        m = vehicle.mass
        sig_om_T = 2 * vehicle.k_f * vehicle.hover_omega * s["omega"] * math.sqrt(vehicle.n_rotors)
        self.sig_f = np.array([m * s["acc"], m * s["acc"], math.hypot(m * s["acc"], sig_om_T)]) + 0.005
        self.gate = _chi2_isf(self.params.false_alarm_rate * dt, 3)
        # onset confirmation: the lower level (inf: off; only with the force gated, method fusion)
        pa = self.params
        self.onset_gate = (min(self.gate, _chi2_isf(pa.onset_level, 3))
                           if pa.onset_confirm > 0 and pa.method == "fusion" else math.inf)
        # the windowed onset test's length (samples; 0: off; only with the force gated, method fusion)
        self.onset_window = pa.onset_window if pa.method == "fusion" else 0
        # its gate: the in-plane (2 dof) level of the force gate's per-sample false-alarm probability
        self.window_gate = _chi2_isf(self.params.false_alarm_rate * dt, 2)
        # power consistency: an exponential average (τ) of the power NIS; ~2τ/dt samples' worth
        N = 2.0 * self.params.power_window / dt
        self.power_gate = _chi2_isf(self.params.false_alarm_rate * dt, N * vehicle.n_rotors) / N
        self.rpos = np.ascontiguousarray(model.rotor_positions, float)
        self._sensors = sensors
        n = vehicle.n_rotors
        self._R, self._fm, self._sigp, self._out = np.empty((3, 3)), np.empty(3), np.empty(n), np.zeros(15)
        self._inn = np.zeros(9)
        pa = self.params
        self.adapting = pa.adapt and pa.method in ("force", "fusion")  # the gains learn from the force
        self._qg = np.array([pa.adapt_q, pa.adapt_q, pa.adapt_q_drag])
        self._gbound = np.array([pa.adapt_bound, pa.adapt_bound, pa.adapt_bound_drag])
        self._zeros_n, self._zeros3 = np.zeros(n), np.zeros(3)
        self.reset()
        # the identifying filter (adapt_drag): its prior variances and its force noise
        self._ident_prior = None if self.state.Ps is None else np.diag(self.state.Ps).copy()
        self._sig_f_ident = self.sig_f * self.params.adapt_drag_noise_factor

    def initial_state(self) -> WindState:
        """Calm air, with the prior uncertainty ``sigma_p0`` per axis (and, adapting, the nominal model
        with its prior uncertainty)."""
        p = self.params
        if not self.adapting:
            return WindState(np.zeros(3), np.eye(3) * p.sigma_p0**2, float(self.vehicle.n_rotors), False)
        d = [p.sigma_p0**2] * 3 + [p.adapt_sigma0**2] * 2 + [p.adapt_sigma0_drag**2] + [1e-6]
        if not p.adapt_drag:
            return WindState(np.zeros(len(d)), np.diag(d), float(self.vehicle.n_rotors), False)
        d += [p.adapt_sigma0_drag**2, p.adapt_sigma0_inflow**2]  # the body drag scale, the inflow gain
        return WindState(np.zeros(len(d)), np.diag(d), float(self.vehicle.n_rotors), False, 0.0,
                         np.zeros(len(d)), np.diag(d))

    def step(self, state: WindState, meas: Measurement, dt: float, contact: bool,
             use_force: bool = True, use_power: bool = True,
             converging: bool = False, adapt: bool = True,
             f_contact_W=None, hold: bool = False) -> tuple[WindState, WindOutput]:
        """One sample: returns the new state and its :class:`WindOutput`.

        Parameters
        ----------
        state : WindState
        meas : Measurement
        dt : float, s since the previous sample
        contact : bool, a contact was flagged on the previous sample (the force is then not used
            and the wind is held nearly steady)
        use_force, use_power : bool
            False where the sample's accelerometer / power reading was rejected: that measurement
            is left out (with neither, the filter only predicts and its covariance grows).
        converging : bool
            Start-up (before ``arm_time``): every force sample is used, none gated out.
        adapt : bool
            The model's gains may learn from this sample (with online adaptation; the observer
            passes False while it re-acquires after a release). They learn only where the force
            enters the update.
        f_contact_W : (3,) array, optional
            A contact force taken as known (N, world; ``track_during_contact``): it is taken out of
            the force measurement, which is then used although ``contact`` is set, at the process
            noise × ``q_track_factor`` (still through the gate).
        hold : bool
            With ``f_contact_W``: the wind is held as during contact (process noise ×
            ``q_contact_factor``), the force still used where it passes the gate.
        """
        p = self.params
        if p.method == "mlp" and not (use_force and use_power):
            f_a, m_a = self._model_wrench(meas, state.x)
            return state, WindOutput(state.x.copy(), f_a, m_a, 0.0, False, np.zeros(3))
        if p.method == "mlp":
            R = quat_to_rotmat(meas.q_WB)
            if meas.power is None:
                raise ParameterError("wind.method", "'mlp' needs motor power measurements")
            f_B, _ = rotor_wrench(meas.omega, self.vehicle)
            fW = R @ (self.vehicle.mass * meas.acc_B - f_B)
            v_B = self.model.airspeed_mlp(meas.omega, meas.power, meas.q_WB, fW)
            w = meas.v_W - R @ v_B
            a = -math.expm1(-dt / p.mlp_tau)
            x = w if not state.started else state.x + a * (w - state.x)
            new = state._replace(x=x, started=True)
            f_a, m_a = self._model_wrench(meas, x)
            return new, WindOutput(x.copy(), f_a, m_a, 0.0, False, np.zeros(3))
        use_p = use_power and p.method in ("power", "fusion") and meas.power is not None
        known = f_contact_W is not None
        use_f = use_force and p.method in ("force", "fusion") and (known or not contact)
        Pm = self._zeros_n if meas.power is None else np.asarray(meas.power, float)
        w = np.asarray(meas.omega, float)
        R, fm, sig_p, out = self._R, self._fm, self._sigp, self._out
        sp = self._sensors
        wind_prep(np.asarray(meas.q_WB, float), w, np.asarray(meas.acc_B, float), self.vehicle.mass,
                  self.vehicle.k_f, Pm, sp.power_noise_rel, sp.power_noise_abs, p.power_model_W, R, fm, sig_p)
        f_meas_W = R @ fm if p.tracks_contact else None
        fk = R.T @ np.asarray(f_contact_W, float) if known else self._zeros3
        mo = self.model
        x, P = state.x.copy(), state.P.copy()  # the kernel updates in place
        xs, Ps, drag_time = state.xs, state.Ps, state.drag_time
        # (the window closes at the sample nearest its end: a log's steps, diffs of its clock, do not
        # sum to it exactly, and a flight and its log must end the window on the same sample)
        if xs is not None and drag_time + 0.5 * dt < p.adapt_drag_window:
            # the identifying filter: the drag scales and the inflow gain learnt with the wind taken as
            # steady (q_wind x adapt_drag_q_factor), every force sample of no contact used (its wind
            # does not follow the gusts, so a gate would keep most of them out); this filter takes its
            # scales and their variances, and holds them
            xs, Ps = xs.copy(), Ps.copy()
            if drag_time == 0.0:  # until it first learns: restarted from this filter's estimate
                ident_restart(xs, Ps, x, self._ident_prior)
            k = p.adapt_drag_noise_factor
            wind_ekf_step(xs, Ps, p.q_wind, dt, R, np.asarray(meas.v_W, float), w, Pm, use_p, fm,
                          self._zeros3, use_f and not contact, sig_p * k, self._sig_f_ident,
                          p.model_rel_force * k, np.inf,
                          mo.k_f, mo.rho, mo.rotor_area, self.rpos, mo.d_xy, mo.d_z, mo.cd_area, mo.k_inflow,
                          mo.eta, mo.p_idle, INFLOW_NEWTON, self.vehicle.k_f, self._qg, self._gbound, adapt,
                          p.adapt_vertical_window, p.adapt_vertical_sigma, p.adapt_drag_airspeed,
                          p.adapt_max_airspeed, out, None, p.adapt_drag_ground_speed, p.adapt_drag_q_factor,
                          True)
            if out[14] > 0.5:
                drag_time += dt
            take_identified(x, P, xs, Ps)
        q = p.q_wind * (p.q_contact_factor if contact and (hold or not known) else
                        p.q_track_factor if known else 1.0)
        gate = self.gate if (p.method == "fusion" and not converging) else np.inf
        # onset confirmation: a sample above the lower level is held out; also with a contact taken as
        # known (its end is a step of the measured force that the tracked wind must not learn)
        if not converging:
            gate = min(gate, self.onset_gate)
        wind_ekf_step(x, P, q, dt, R, np.asarray(meas.v_W, float), w, Pm, use_p, fm, fk, use_f, sig_p,
                      self.sig_f, p.model_rel_force, gate,
                      mo.k_f, mo.rho, mo.rotor_area, self.rpos, mo.d_xy, mo.d_z, mo.cd_area, mo.k_inflow,
                      mo.eta, mo.p_idle, INFLOW_NEWTON, self.vehicle.k_f, self._qg, self._gbound, adapt,
                      p.adapt_vertical_window, p.adapt_vertical_sigma,
                      p.adapt_drag_airspeed if p.adapt_drag else math.inf, p.adapt_max_airspeed, out, None,
                      p.adapt_drag_ground_speed, 1.0, False,
                      np.asarray(meas.gyro_B, float) if p.hub_velocities else self._zeros3, self._inn)
        nis_p = state.nis_power_avg
        if use_p:
            nis_p += -math.expm1(-dt / p.power_window) * (float(out[9]) - nis_p)
        return (WindState(x, P, nis_p, True, drag_time, xs, Ps),
                WindOutput(x[:3].copy(), out[3:6].copy(), out[6:9].copy(), float(out[13]), bool(out[2]),
                           out[10:13].copy(), f_meas_W, float(out[0]), self._inn.copy()))

    # ------------------------------------------------------------ stateful wrapper
    def reset(self) -> None:
        """Forget every sample (the wrapper's state)."""
        self.state = self.initial_state()

    def update(self, meas: Measurement, contact: bool, dt: float | None = None) -> WindOutput:
        """One step (``dt`` default: the nominal one) on the wrapper's own state."""
        self.state, out = self.step(self.state, meas, self.dt if dt is None else dt, contact)
        return out

    def _model_wrench(self, meas: Measurement, wind_W) -> tuple[np.ndarray, np.ndarray]:
        R = quat_to_rotmat(meas.q_WB)
        f, m, _ = model_eval(self.model, meas.omega, R.T @ (meas.v_W - wind_W))
        return R @ f, m
