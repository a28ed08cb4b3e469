"""Actuator models of real logs: from what a log records to the equivalent rotor speed.

Conventions (SPEC §1-2): SI units; rotor thrust ``T_i = k_f·ϖ_i²`` along ``-z_B``. Every actuator
input a log may carry is turned, at the boundary, into the **equivalent rotor speed**
``ϖ_i = sqrt(T_i / k_f)`` of the vehicle's thrust model, the input the observer already consumes,
so the estimator chain is the same whatever the log records.

Inputs (table columns, :mod:`aerowrench.sim.schema`)
---------------------------------------------------
``meas_omega_i``      measured rotor speed (rad/s): ``T_i = trim_i·k_f·ϖ_i²``;
``meas_motor_cmd_i``  normalised motor signal ``x_i`` in [0, 1] (what the ESC is sent);
``meas_pwm_i``        PWM pulse width (µs) or raw command: ``x_i = (pwm - pwm_min)/(pwm_max - pwm_min)``;
``meas_thrust_sp``    collective thrust setpoint in [0, 1] (fraction of the vehicle's largest
                      collective thrust, thrust-linear): every rotor gets ``x_i = sp`` and the
                      curve ``rel = x``; no torque information (the torque estimate is not meaningful);
``meas_battery_v``    battery voltage (V): with ``v_ref`` set, the effective command is
                      ``x_i·V/v_ref`` (rotor speed scales with duty cycle × voltage).

Thrust curve
------------
The relative thrust of rotor ``i`` is ``rel(x) = c0 + c1·x + c2·x²`` (``curve``), 1 at full command
for a curve normalised that way, and

    T_i = trim_i · T_max · rel(x_i),   T_max = k_f·ϖ_max²,   so   ϖ_i = ϖ_max·sqrt(trim_i·rel(x_i)).

PX4's thrust model ``rel = THR_MDL_FAC·x² + (1 - THR_MDL_FAC)·x`` is the curve
``(0, 1 - f, f)`` (:meth:`ActuatorModel.px4`); PX4's ``actuator_motors`` topic is already relative
thrust (``THR_MDL_FAC`` is applied after it, by the output driver), so it is read with ``f = 0``.
A curve must increase over ``[x_min, 1]`` (checked). Negative thrust is clipped to 0.

Motor lag
---------
A command leads the rotor speed by the motor's time constant ``tau_motor`` (the rotor speed, to
which the command is proportional in steady state, follows it as a first-order lag): for command
inputs the command is filtered by the exact discretisation of that lag on the log's own clock,
``y_k = y_{k-1} + (1 - exp(-Δt_k/τ))·(x_{k-1} - y_{k-1})``, before the thrust curve (no filter for
measured speeds or ``tau_motor = 0``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import LogError, ParameterError

__all__ = ["ActuatorModel", "KINDS", "equivalent_omega", "relative_thrust", "first_order_lag",
           "curve_is_monotonic"]

#: Actuator inputs, in the order a log's columns are preferred.
KINDS = ("omega", "motor_cmd", "pwm", "thrust_sp")


def curve_is_monotonic(curve, x_min: float = 0.0, x_max: float = 1.0) -> tuple[bool, float]:
    """Whether ``rel(x) = c0 + c1 x + c2 x²`` increases on ``[x_min, x_max]``; the worst slope."""
    c0, c1, c2 = (float(v) for v in curve)
    xs = np.array([x_min, x_max])
    slope = c1 + 2.0 * c2 * xs
    worst = float(slope.min())
    return worst > 0.0, worst


@dataclass(frozen=True)
class ActuatorModel:
    """How a log's actuator signals become thrust (module docstring).

    Parameters
    ----------
    kind : {"omega", "motor_cmd", "pwm", "thrust_sp"}
        Which input the model converts.
    curve : (c0, c1, c2)
        Relative thrust ``rel(x)`` of the normalised command ``x`` (1; ``T = trim·T_max·rel``).
    pwm_min, pwm_max : float
        Command range of ``meas_pwm_*`` (µs, or the command's own units), ``pwm_max > pwm_min``.
    v_ref : float or None
        Battery voltage (V) at which ``curve`` holds; None: no battery compensation.
    trim : tuple of float or None
        Per-rotor thrust factor (1 = nominal), > 0; None: all 1.
    tau_motor : float
        Motor time constant (s), >= 0, applied to command inputs.
    x_min : float
        Smallest command where the curve is claimed (its monotonicity is checked on ``[x_min, 1]``).
    """

    kind: str = "omega"
    curve: tuple[float, float, float] = (0.0, 1.0, 0.0)
    pwm_min: float = 1000.0
    pwm_max: float = 2000.0
    v_ref: float | None = None
    trim: tuple[float, ...] | None = None
    tau_motor: float = 0.0
    x_min: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ParameterError("actuator.kind", f"must be one of {', '.join(KINDS)}, got {self.kind!r}")
        try:
            curve = tuple(float(v) for v in self.curve)
        except (TypeError, ValueError):
            raise ParameterError("actuator.curve", f"must be three numbers (c0, c1, c2), got "
                                 f"{self.curve!r:.80}") from None
        if len(curve) != 3 or not all(math.isfinite(v) for v in curve):
            raise ParameterError("actuator.curve", f"must be three finite numbers, got {self.curve!r:.80}")
        object.__setattr__(self, "curve", curve)
        for f in ("pwm_min", "pwm_max", "tau_motor", "x_min"):
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ParameterError(f"actuator.{f}", f"must be a finite number, got {v!r}")
            object.__setattr__(self, f, float(v))
        if not self.pwm_max > self.pwm_min:
            raise ParameterError("actuator.pwm_max", f"must exceed pwm_min = {self.pwm_min:g}, "
                                 f"got {self.pwm_max:g}")
        if self.tau_motor < 0 or self.tau_motor > 1.0:
            raise ParameterError("actuator.tau_motor", f"must be in [0, 1] s, got {self.tau_motor!r}")
        if not 0.0 <= self.x_min < 1.0:
            raise ParameterError("actuator.x_min", f"must be in [0, 1), got {self.x_min!r}")
        if self.v_ref is not None:
            if isinstance(self.v_ref, bool) or not (math.isfinite(float(self.v_ref)) and self.v_ref > 0):
                raise ParameterError("actuator.v_ref", f"must be a voltage > 0 (V), got {self.v_ref!r}")
            object.__setattr__(self, "v_ref", float(self.v_ref))
        if self.trim is not None:
            tr = tuple(float(v) for v in self.trim)
            if not tr or not all(math.isfinite(v) and 0.2 < v < 5.0 for v in tr):
                raise ParameterError("actuator.trim",
                                     f"must be per-rotor factors in (0.2, 5), got {self.trim!r:.80}")
            object.__setattr__(self, "trim", tr)
        if self.kind != "omega":
            ok, worst = curve_is_monotonic(curve, self.x_min, 1.0)
            if not ok:
                raise ParameterError(
                    "actuator.curve", f"thrust curve rel(x) = {curve[0]:.4g} + {curve[1]:.4g}·x + "
                    f"{curve[2]:.4g}·x² is not monotonic on [{self.x_min:g}, 1] (slope {worst:.3g}): "
                    "thrust must increase with the command")
            if curve[0] + curve[1] + curve[2] <= 0:
                raise ParameterError("actuator.curve", "thrust curve gives no thrust at full command")

    @classmethod
    def px4(cls, thr_mdl_fac: float = 0.0, **kw) -> ActuatorModel:
        """PX4's thrust model ``rel = f·x² + (1 - f)·x`` for normalised motor signals."""
        f = float(thr_mdl_fac)
        if not 0.0 <= f <= 1.0:
            raise ParameterError("THR_MDL_FAC", f"must be in [0, 1], got {thr_mdl_fac!r}")
        kw.setdefault("kind", "motor_cmd")
        return cls(curve=(0.0, 1.0 - f, f), **kw)

    def to_dict(self) -> dict:
        d = {"kind": self.kind, "curve": list(self.curve), "pwm_min": self.pwm_min, "pwm_max": self.pwm_max,
             "tau_motor": self.tau_motor, "x_min": self.x_min}
        if self.v_ref is not None:
            d["v_ref"] = self.v_ref
        if self.trim is not None:
            d["trim"] = list(self.trim)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ActuatorModel:
        known = {"kind", "curve", "pwm_min", "pwm_max", "v_ref", "trim", "tau_motor", "x_min", "thr_mdl_fac"}
        extra = sorted(set(d) - known)
        if extra:
            raise ParameterError(f"actuator.{extra[0]}", f"unknown field (known: {', '.join(sorted(known))})")
        d = dict(d)
        if "thr_mdl_fac" in d:
            if "curve" in d:
                raise ParameterError("actuator.thr_mdl_fac", "give either thr_mdl_fac or curve, not both")
            f = d.pop("thr_mdl_fac")
            if isinstance(f, bool) or not isinstance(f, int | float) or not 0.0 <= f <= 1.0:
                raise ParameterError("actuator.thr_mdl_fac", f"must be a number in [0, 1], got {f!r}")
            d["curve"] = (0.0, 1.0 - f, float(f))
        return cls(**d)


def relative_thrust(x: np.ndarray, curve) -> np.ndarray:
    """``rel(x) = c0 + c1 x + c2 x²`` clipped to >= 0 (thrust never pulls)."""
    c0, c1, c2 = curve
    x = np.asarray(x, dtype=float)
    return np.maximum(c0 + c1 * x + c2 * x * x, 0.0)


def first_order_lag(t: np.ndarray, u: np.ndarray, tau: float) -> np.ndarray:
    """Exact discretisation of ``τ dy/dt = u - y`` on the clock ``t`` (zero-order hold of ``u``)."""
    u = np.asarray(u, dtype=float)
    if tau <= 0 or len(u) < 2:
        return u.copy()
    a = 1.0 - np.exp(-np.diff(np.asarray(t, dtype=float)) / tau)
    y = np.empty_like(u)
    y[0] = u[0]
    for k in range(1, len(u)):
        y[k] = y[k - 1] + a[k - 1] * (u[k - 1] - y[k - 1]) if np.all(np.isfinite(y[k - 1])) else u[k]
    return y


def normalised_command(inputs: dict, model: ActuatorModel, n_rotors: int) -> np.ndarray:
    """The command ``x`` (N, n) of ``model.kind`` from a log's raw actuator arrays, battery-compensated."""
    kind = model.kind
    if kind not in inputs:
        raise LogError(f"the actuator model converts {kind!r} but the log has no such column "
                       f"(it has {', '.join(sorted(inputs)) or 'no actuator columns'})")
    a = np.asarray(inputs[kind], dtype=float)
    if kind == "motor_cmd":
        x = a
    elif kind == "pwm":
        x = (a - model.pwm_min) / (model.pwm_max - model.pwm_min)
    elif kind == "thrust_sp":
        x = np.repeat(a.reshape(-1, 1), n_rotors, axis=1)
    else:
        raise ParameterError("actuator.kind", f"{kind!r} is not a command")
    if model.v_ref is not None and "battery_v" in inputs:
        v = np.asarray(inputs["battery_v"], dtype=float)
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(v) & (v > 0)
        x = x * np.where(ok, v / model.v_ref, 1.0)[:, None]
    return np.clip(np.nan_to_num(x, nan=0.0), 0.0, 1.5)


def equivalent_omega(t: np.ndarray, inputs: dict, model: ActuatorModel, omega_max: float,
                     n_rotors: int, measured_omega: np.ndarray | None = None) -> np.ndarray:
    """Equivalent rotor speeds ``ϖ_i = ϖ_max·sqrt(trim_i·rel(x_i))`` (N, n), lagged by ``tau_motor``.

    For ``kind = "omega"`` the measured speeds times ``sqrt(trim_i)``.
    """
    trim = np.ones(n_rotors) if model.trim is None else np.asarray(model.trim)
    if len(trim) != n_rotors:
        raise ParameterError("actuator.trim", f"has {len(trim)} factors, the log has {n_rotors} rotors")
    if model.kind == "omega":
        if measured_omega is None:
            raise LogError("the actuator model reads measured rotor speeds but the log has no meas_omega_* "
                           "columns")
        return np.asarray(measured_omega, dtype=float) * np.sqrt(trim)
    x = first_order_lag(t, normalised_command(inputs, model, n_rotors), model.tau_motor)
    return omega_max * np.sqrt(trim * relative_thrust(x, model.curve))
