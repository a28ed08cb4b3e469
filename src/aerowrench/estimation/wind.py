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

The model evaluations run in a compiled (numba) copy of
:meth:`aerowrench.aero.model.EstimatorAeroModel.wrench_B` / ``power_el`` (cross-checked in
tests/estimation/test_wind_estimation.py), so a step costs microseconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba as nb
import numpy as np
from scipy import stats

from ..aero.model import INFLOW_NEWTON, EstimatorAeroModel
from ..errors import ParameterError
from ..rotations import quat_to_rotmat
from ..sensors import Measurement, SensorParams
from ..vehicle import VehicleParams, rotor_wrench

__all__ = ["WIND_METHODS", "WindEstimatorParams", "WindEstimator", "WindState", "WindOutput", "model_eval"]

WIND_METHODS = ("power", "force", "mlp", "fusion")


@nb.njit(cache=True)
def _model(w, v, k_f, rho, area, rpos, d_xy, d_z, cd_area, k_inflow, eta, p_idle, nit, f, m, P):
    """Aerodynamic force/torque (body) and electrical powers; same maths as EstimatorAeroModel."""
    n = w.shape[0]
    c = 1.0 / (2.0 * rho * area)
    Vc = -v[2]
    V2 = v[0] * v[0] + v[1] * v[1]
    sp = math.sqrt(V2 + v[2] * v[2])
    f[0] = -0.5 * rho * cd_area * sp * v[0]
    f[1] = -0.5 * rho * cd_area * sp * v[1]
    f[2] = -0.5 * rho * cd_area * sp * v[2]
    m[0] = 0.0
    m[1] = 0.0
    m[2] = 0.0
    for i in range(n):
        wi = abs(w[i])
        T0 = k_f * wi * wi
        vh0 = math.sqrt(T0 * c)
        a = k_inflow * wi
        c0 = T0 + a * (vh0 - Vc)
        vi = vh0
        for _ in range(nit):
            u = Vc + vi
            S = math.sqrt(V2 + u * u)
            T = c0 - a * vi
            pos = T > 0.0
            g = vi * S - (T if pos else 0.0) * c
            dg = S + vi * u / max(S, 1e-12) + (a * c if pos else 0.0)
            vi = max(vi - g / max(dg, 1e-12), 0.0)
        T = max(c0 - a * vi, 0.0)
        fx = -wi * d_xy * v[0]
        fy = -wi * d_xy * v[1]
        fz = -wi * d_z * v[2] - (T - T0)
        f[0] += fx
        f[1] += fy
        f[2] += fz
        rx, ry, rz = rpos[i, 0], rpos[i, 1], rpos[i, 2]
        m[0] += ry * fz - rz * fy
        m[1] += rz * fx - rx * fz
        m[2] += rx * fy - ry * fx
        P[i] = p_idle + T * (vi + Vc) / eta


@nb.njit(cache=True)
def _ekf_step(x, Pc, q, dt, R, v_W, w, Pm, use_p, fm, use_f, sig_p, sig_f, rel_f, gate_f,
              k_f, rho, area, rpos, d_xy, d_z, cd_area, k_inflow, eta, p_idle, nit, out):
    """Predict + update of the wind EKF; returns NIS of force and power innovations in ``out``."""
    n = w.shape[0]
    for i in range(3):
        Pc[i, i] += q * dt
    vr = np.empty(3)
    for i in range(3):
        vr[i] = (R[0, i] * (v_W[0] - x[0]) + R[1, i] * (v_W[1] - x[1]) + R[2, i] * (v_W[2] - x[2]))
    f0 = np.empty(3)
    m0 = np.empty(3)
    P0 = np.empty(n)
    _model(w, vr, k_f, rho, area, rpos, d_xy, d_z, cd_area, k_inflow, eta, p_idle, nit, f0, m0, P0)
    # Jacobian of (f, P) w.r.t. v_r_B by central differences, then w.r.t. w_W: dv_r/dw = -R^T
    Jv = np.empty((3 + n, 3))
    fp = np.empty(3)
    fmn = np.empty(3)
    mp = np.empty(3)
    Pp = np.empty(n)
    Pn = np.empty(n)
    h = 0.05
    for j in range(3):
        vv = vr.copy()
        vv[j] += h
        _model(w, vv, k_f, rho, area, rpos, d_xy, d_z, cd_area, k_inflow, eta, p_idle, nit, fp, mp, Pp)
        vv[j] -= 2 * h
        _model(w, vv, k_f, rho, area, rpos, d_xy, d_z, cd_area, k_inflow, eta, p_idle, nit, fmn, mp, Pn)
        for i in range(3):
            Jv[i, j] = (fp[i] - fmn[i]) / (2 * h)
        for i in range(n):
            Jv[3 + i, j] = (Pp[i] - Pn[i]) / (2 * h)
    H = np.zeros((3 + n, 3))
    for i in range(3 + n):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s -= Jv[i, k] * R[j, k]
            H[i, j] = s
    y = np.empty(3 + n)
    Rn = np.empty(3 + n)
    for i in range(3):
        y[i] = fm[i] - f0[i]
        Rn[i] = sig_f[i] ** 2 + (rel_f * abs(f0[i])) ** 2 + 1e-6
    for i in range(n):
        y[3 + i] = Pm[i] - P0[i]
        Rn[3 + i] = sig_p[i] ** 2
    # force NIS (before update)
    Hf = H[:3]
    Sf = Hf @ Pc @ Hf.T
    for i in range(3):
        Sf[i, i] += Rn[i]
    yf = y[:3].copy()
    nis_f = yf @ np.linalg.solve(Sf, yf)
    out[0] = nis_f
    # power NIS (before update)
    Hp = H[3:]
    Sp = Hp @ Pc @ Hp.T
    for i in range(n):
        Sp[i, i] += Rn[3 + i]
    yp = y[3:].copy()
    out[9] = yp @ np.linalg.solve(Sp, yp)
    sel = np.zeros(3 + n, dtype=np.bool_)
    if use_f and nis_f < gate_f:
        sel[:3] = True
    if use_p:
        sel[3:] = True
    out[1] = 0.0
    if sel.any():
        r = np.flatnonzero(sel)
        Hs = H[r]
        S = Hs @ Pc @ Hs.T
        for a in range(r.shape[0]):
            S[a, a] += Rn[r[a]]
        ys = y[r]
        K = Pc @ Hs.T @ np.linalg.inv(S)
        x += K @ ys
        Pc[:, :] = (np.eye(3) - K @ Hs) @ Pc
        Pc[:, :] = 0.5 * (Pc + Pc.T)
        out[1] = ys @ np.linalg.solve(S, ys)
    out[2] = 1.0 if (use_f and nis_f < gate_f) else 0.0
    # the model at the updated airspeed: the aerodynamic wrench the estimator subtracts
    for i in range(3):
        vr[i] = (R[0, i] * (v_W[0] - x[0]) + R[1, i] * (v_W[1] - x[1]) + R[2, i] * (v_W[2] - x[2]))
    _model(w, vr, k_f, rho, area, rpos, d_xy, d_z, cd_area, k_inflow, eta, p_idle, nit, f0, m0, P0)
    for i in range(3):
        out[3 + i] = R[i, 0] * f0[0] + R[i, 1] * f0[1] + R[i, 2] * f0[2]
        out[6 + i] = m0[i]


@nb.njit(cache=True)
def _prep(q, w, acc, mass, k_f, Pm, rel, abs_, model_W, R, fm, sig_p):
    """Attitude matrix, instantaneous external force ``m a_B - f_B`` and power sigmas, compiled."""
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    R[0, 0] = 1 - 2 * (qy * qy + qz * qz)
    R[0, 1] = 2 * (qx * qy - qw * qz)
    R[0, 2] = 2 * (qx * qz + qw * qy)
    R[1, 0] = 2 * (qx * qy + qw * qz)
    R[1, 1] = 1 - 2 * (qx * qx + qz * qz)
    R[1, 2] = 2 * (qy * qz - qw * qx)
    R[2, 0] = 2 * (qx * qz - qw * qy)
    R[2, 1] = 2 * (qy * qz + qw * qx)
    R[2, 2] = 1 - 2 * (qx * qx + qy * qy)
    T = 0.0
    for i in range(w.shape[0]):
        T += k_f * w[i] * w[i]
        sig_p[i] = math.sqrt((rel * Pm[i]) ** 2 + abs_ * abs_ + model_W * model_W)
    fm[0] = mass * acc[0]
    fm[1] = mass * acc[1]
    fm[2] = mass * acc[2] + T


def model_eval(model: EstimatorAeroModel, omega, v_r_B):
    """Compiled model: ``(f_B (3,), m_B (3,), P_el (n,))`` at one sample (tests compare it with numpy)."""
    n = model.n_rotors
    f, m, P = np.empty(3), np.empty(3), np.empty(n)
    _model(np.asarray(omega, float), np.asarray(v_r_B, float), model.k_f, model.rho, model.rotor_area,
           np.ascontiguousarray(model.rotor_positions, float), model.d_xy, model.d_z, model.cd_area,
           model.k_inflow, model.eta, model.p_idle, INFLOW_NEWTON, f, m, P)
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
        contact (powers alone would otherwise let the unobservable direction wander).
    arm_time : float
        Start-up time (s) during which no contact is declared while the filters converge.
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

    def __post_init__(self):
        if self.method not in WIND_METHODS:
            raise ParameterError("wind.method", f"unknown method {self.method!r}; known: "
                                 f"{', '.join(WIND_METHODS)}")
        for f in ("q_wind", "sigma_p0", "model_rel_force", "power_model_W", "false_alarm_rate", "mlp_tau",
                  "q_contact_factor", "arm_time", "power_window", "min_contact_force", "min_contact_torque"):
            v = getattr(self, f)
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(f"wind.{f}", f"must be finite and > 0, got {v!r}")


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

    def step(self, state: WindState, meas: Measurement, dt: float,
             contact: bool) -> tuple[WindState, WindOutput]:
        """One sample: returns the new state and its :class:`WindOutput`.

        Parameters
        ----------
        state : WindState
        meas : Measurement
        dt : float, s since the previous sample
        contact : bool, a contact was flagged on the previous sample (the force is then not used
            and the wind is held nearly steady)
        """
        p = self.params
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
        use_p = p.method in ("power", "fusion") and meas.power is not None
        use_f = p.method in ("force", "fusion") and not contact
        Pm = self._zeros_n if meas.power is None else np.asarray(meas.power, float)
        w = np.asarray(meas.omega, float)
        R, fm, sig_p, out = self._R, self._fm, self._sigp, self._out
        sp = self._sensors
        _prep(np.asarray(meas.q_WB, float), w, np.asarray(meas.acc_B, float), self.vehicle.mass,
              self.vehicle.k_f, Pm, sp.power_noise_rel, sp.power_noise_abs, p.power_model_W, R, fm, sig_p)
        mo = self.model
        q = p.q_wind * (p.q_contact_factor if contact else 1.0)
        x, P = state.x.copy(), state.P.copy()  # the kernel updates in place
        _ekf_step(x, P, q, dt, R, np.asarray(meas.v_W, float), w, Pm, use_p, fm, use_f, sig_p,
                  self.sig_f, p.model_rel_force, self.gate if p.method == "fusion" else np.inf,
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
        self.last = WindOutput(np.zeros(3), np.zeros(3), np.zeros(3), 0.0, False)

    def update(self, meas: Measurement, contact: bool) -> np.ndarray:
        """One step at the nominal ``dt``; returns the wind estimate ``w_W`` (3,) m/s."""
        self.state, self.last = self.step(self.state, meas, self.dt, contact)
        return self.last.wind_W.copy()

    @property
    def x(self) -> np.ndarray:
        return self.state.x

    @property
    def f_aero_W(self) -> np.ndarray:
        return self.last.f_aero_W

    @property
    def m_aero_B(self) -> np.ndarray:
        return self.last.m_aero_B

    @property
    def nis_force(self) -> float:
        return self.last.nis_force

    @property
    def nis_power_avg(self) -> float:
        return self.state.nis_power_avg

    def _model_wrench(self, meas: Measurement, wind_W) -> tuple[np.ndarray, np.ndarray]:
        R = quat_to_rotmat(meas.q_WB)
        f, m, _ = model_eval(self.model, meas.omega, R.T @ (meas.v_W - wind_W))
        return R @ f, m

    def airspeed_B(self, meas: Measurement) -> np.ndarray:
        """Estimated airspeed in the body frame (3,) m/s."""
        R = quat_to_rotmat(meas.q_WB)
        return R.T @ (meas.v_W - self.state.x)

    def aero_wrench(self, meas: Measurement) -> tuple[np.ndarray, np.ndarray]:
        """Model aerodynamic force (world, N) and torque (body, N·m) at the estimated airspeed."""
        return self._model_wrench(meas, self.state.x)
