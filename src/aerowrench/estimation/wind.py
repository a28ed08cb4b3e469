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
              both measurement sets: powers always, the force only while no contact is
              flagged *and* its innovation is consistent with the powers (gate). The
              horizontal direction then comes from the force and is held, with the
              magnitude still tracked by power, during contact.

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
transcription in tests/estimation/test_wind_estimation.py), so a step costs microseconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy import stats

from .._choices import WIND_METHODS
from ..aero.model import INFLOW_NEWTON, EstimatorAeroModel
from ..errors import ParameterError
from ..kernels import est_model, wind_ekf_step, wind_prep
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
    model_rel_force : float
        Relative error of the aerodynamic force model (fraction of the predicted force).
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
    release_fraction : float
        The release rule (in :class:`~aerowrench.observer.Observer`): while a contact is flagged
        the wind is held, so after the contact ends the wind's change meanwhile would keep the
        flag up. A contact is taken as ended when, over the estimator's settling time ``2/K``,
        the external force has dropped by at least this fraction of the contact force estimated
        at its start; the contact estimate then restarts from zero and the wind filter re-acquires
        from the force.
    reacquire_time : float
        Seconds of that re-acquisition (force not gated, wind uncertainty reset to ``sigma_p0``;
        the detectors are off meanwhile).
    """

    method: str = "fusion"
    q_wind: float = 2.0
    sigma_p0: float = 3.0
    model_rel_force: float = 0.15
    power_model_W: float = 0.5
    false_alarm_rate: float = 1.0 / 3600.0
    mlp_tau: float = 0.3
    q_contact_factor: float = 0.001
    arm_time: float = 1.5
    power_window: float = 0.5
    power_test: bool = False
    min_contact_force: float = 0.25
    min_contact_torque: float = 0.02
    release_fraction: float = 0.5
    reacquire_time: float = 0.3

    def __post_init__(self):
        if self.method not in WIND_METHODS:
            raise ParameterError("wind.method", f"unknown method {self.method!r}; known: "
                                 f"{', '.join(WIND_METHODS)}")
        for f in ("q_wind", "sigma_p0", "model_rel_force", "power_model_W", "false_alarm_rate", "mlp_tau",
                  "q_contact_factor", "arm_time", "power_window", "min_contact_force", "min_contact_torque",
                  "release_fraction", "reacquire_time"):
            v = getattr(self, f)
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(f"wind.{f}", f"must be finite and > 0, got {v!r}")
        if self.release_fraction >= 1.0:
            raise ParameterError("wind.release_fraction", f"must be < 1, got {self.release_fraction!r}")


class WindState(NamedTuple):
    """State of the wind estimator between samples.

    Attributes
    ----------
    x : (3,) wind estimate, world NED (m/s)
    P : (3, 3) its covariance (m²/s²)
    nis_power_avg : float, exponential average of the power innovations' NIS
    started : bool, whether a sample has been seen (the MLP's low-pass starts on its first output)
    """

    x: np.ndarray
    P: np.ndarray
    nis_power_avg: float
    started: bool


class WindOutput(NamedTuple):
    """What one wind step gives: the wind, the model's aerodynamic wrench, and the force-side test.

    Attributes
    ----------
    wind_W : (3,) m/s, world NED
    f_aero_W : (3,) N, world; m_aero_B : (3,) N·m, body -- the model at the estimated airspeed
    nis_force : float, normalised innovation squared of the force measurement (3 dof)
    force_used : bool, whether the force measurement entered the update (not gated out)
    """

    wind_W: np.ndarray
    f_aero_W: np.ndarray
    m_aero_B: np.ndarray
    nis_force: float
    force_used: bool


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
        self.params = params or WindEstimatorParams()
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
        self.gate = float(stats.chi2.isf(self.params.false_alarm_rate * dt, 3))
        # power consistency: an exponential average (τ) of the power NIS; ~2τ/dt samples' worth
        N = 2.0 * self.params.power_window / dt
        self.power_gate = float(stats.chi2.isf(self.params.false_alarm_rate * dt, N * vehicle.n_rotors) / N)
        self.rpos = np.ascontiguousarray(model.rotor_positions, float)
        self._sensors = sensors
        n = vehicle.n_rotors
        self._R, self._fm, self._sigp, self._out = np.empty((3, 3)), np.empty(3), np.empty(n), np.zeros(10)
        self._zeros_n = np.zeros(n)
        self.reset()

    def initial_state(self) -> WindState:
        """Calm air, with the prior uncertainty ``sigma_p0`` per axis."""
        P0 = np.eye(3) * self.params.sigma_p0**2
        return WindState(np.zeros(3), P0, float(self.vehicle.n_rotors), False)

    def step(self, state: WindState, meas: Measurement, dt: float, contact: bool,
             use_force: bool = True, use_power: bool = True,
             converging: bool = False) -> tuple[WindState, WindOutput]:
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
        """
        p = self.params
        if p.method == "mlp" and not (use_force and use_power):
            f_a, m_a = self._model_wrench(meas, state.x)
            return state, WindOutput(state.x.copy(), f_a, m_a, 0.0, False)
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
            new = WindState(x, state.P, state.nis_power_avg, True)
            f_a, m_a = self._model_wrench(meas, x)
            return new, WindOutput(x.copy(), f_a, m_a, 0.0, False)
        use_p = use_power and p.method in ("power", "fusion") and meas.power is not None
        use_f = use_force and p.method in ("force", "fusion") and not contact
        Pm = self._zeros_n if meas.power is None else np.asarray(meas.power, float)
        w = np.asarray(meas.omega, float)
        R, fm, sig_p, out = self._R, self._fm, self._sigp, self._out
        sp = self._sensors
        wind_prep(np.asarray(meas.q_WB, float), w, np.asarray(meas.acc_B, float), self.vehicle.mass,
                  self.vehicle.k_f, Pm, sp.power_noise_rel, sp.power_noise_abs, p.power_model_W, R, fm, sig_p)
        mo = self.model
        x, P = state.x.copy(), state.P.copy()  # the kernel updates in place
        q = p.q_wind * (p.q_contact_factor if contact else 1.0)
        gate = self.gate if (p.method == "fusion" and not converging) else np.inf
        wind_ekf_step(x, P, q, dt, R, np.asarray(meas.v_W, float), w, Pm, use_p, fm, use_f, sig_p,
                      self.sig_f, p.model_rel_force, gate,
                      mo.k_f, mo.rho, mo.rotor_area, self.rpos, mo.d_xy, mo.d_z, mo.cd_area, mo.k_inflow,
                      mo.eta, mo.p_idle, INFLOW_NEWTON, out)
        nis_p = state.nis_power_avg
        if use_p:
            nis_p += -math.expm1(-dt / p.power_window) * (float(out[9]) - nis_p)
        return (WindState(x, P, nis_p, True),
                WindOutput(x.copy(), out[3:6].copy(), out[6:9].copy(), float(out[0]), bool(out[2])))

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
