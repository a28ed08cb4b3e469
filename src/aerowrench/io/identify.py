"""Vehicle identification from a flight log (ULog, CSV, Parquet), and TOML vehicle files.

Conventions (SPEC §1): SI units, world NED, body FRD, thrust along -z_B,
rotor thrust ``T_i = k_f·omega_i²`` (SPEC §2). ``omega`` is in the log's
units (``log.meta["omega_units"]``: rad/s from ESC telemetry, the normalised
equivalent speed of :mod:`aerowrench.io.ulog` for PX4 command logs, or the
equivalent speed of the vehicle's thrust curve for command logs,
:mod:`aerowrench.io.actuators`); every identified coefficient is in those units.
Every parameter comes with a 95 % interval and a warning where the flight does
not excite it; every fit is outlier-robust (bin medians, soft-L1/Huber least
squares, leverage glitches dropped), so one glitch sample moves nothing.

Specific force
--------------
The accelerometer; for a log without one, ``a_B = R_WBᵀ(dv_W/dt - g e3)`` from the
velocity (smoothed over 0.1 s; the thrust-curve and lag fits filter their
prediction the same way).

Thrust model
------------
Along ``z_B`` the rotors produce ``-(Σ T_i)/m`` and, near hover, aerodynamic forces
along ``z_B`` are small, so

    a_B,z = -c · Σ omega_i²,   c = k_f / m

is fitted on **hover segments**: samples that are airborne (PX4's ``px4_landed``
series is 0 where it exists, and the collective ``Σ omega²`` is above half its
airborne median, which excludes spool-up and touchdown while the vehicle still sits
on the ground), whose velocity is small (``|v_W| < v_max``) and whose specific
force, averaged over ``bin_s``, is close to hover (``|a_B + g·e3| < acc_dev_max``).
The samples are grouped into ``bin_s`` bins; bins whose ratio of medians
``-a_z/Σ omega²`` is an outlier (more than 4 scaled MADs, or 1 %, from the median)
are rejected - this catches ground contact that PX4's land detector has not
flagged yet - and ``c`` is a Huber fit over the samples of the remaining bins; its
standard error comes from the scatter of the bins. A log without hover is refused.

The implied equal-rotor hover speed is ``omega_h = sqrt(g / (n·c))``; for
normalised command units ``omega_h²`` is the relative hover thrust, which is
what PX4's ``hover_thrust_estimate`` estimates: both are reported, with their
difference.

Thrust curve and motor lag (command logs)
-----------------------------------------
For motor commands, PWM or a thrust setpoint the relative thrust
``rel(x) = c0 + c1 x + c2 x²`` of the normalised command ``x`` (battery-compensated
with ``meas_battery_v``) is fitted on all airborne bins (ground contact, where the
specific force stays at 1 g below the hover command, excluded), together with the
motor time constant (a grid of first-order lags, the least robust cost wins).
When the flight spans less than ``min_command_spread`` of the command range the
declared shape (PX4's ``THR_MDL_FAC``, or linear) is kept and only its scale is
fitted. A curve that does not increase over the flown range is refused.

Drag
----
Rotor drag ``-(Σ omega)·d·v_B`` and body drag ``-k_body·|v|·v_B`` (SPEC §5) are
fitted on the horizontal specific force of airborne samples, assuming calm air
(airspeed = ground velocity), once there is ``min_fwd_time`` of flight faster
than ``v_fwd_min``; body drag separates from rotor drag only over a range of
speeds (else it is 0, with a warning). The residuals against horizontal speed
(binned medians) are the fit report. The vehicle file's ``[aero]`` table carries
them for the estimator's aerodynamic model.

Torque bias, CoM offset, inertia
--------------------------------
In hover the rotors' model torque balances what the model does not know: its
median over the hover bins is the torque bias, and ``(x, y) = (m_y, -m_x)/T`` the
centre-of-mass offset it implies (per-rotor trims are not separable from it).
The diagonal inertia is fitted per axis from ``m_B - bias = J dw/dt + w × J w``
and replaces the vehicle's only when every axis is known within 20 %.

Mass
----
A log alone cannot separate ``k_f`` from ``m``. With a known mass (the
``mass`` argument, or a ``vehicle`` whose name does not contain
``"mass-normalised"``) the
identified vehicle keeps it and ``k_f = c·m``. With an unknown mass (a
mass-normalised vehicle, e.g. from :func:`aerowrench.io.vehicle_from_px4_params`
without ``mass``) the identified vehicle has **mass 1.0 and k_f = c**: forces
estimated with it are per unit mass (N/kg = m/s²), and its inertia is per
unit mass; its name contains ``"mass-normalised"`` and the result says so.

The vehicle file format is documented in docs/vehicle-file.md.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import LogError, ParameterError
from ..vehicle import VehicleParams, read_vehicle_toml
from .actuators import (
    ActuatorModel,
    curve_is_monotonic,
    first_order_lag,
    normalised_command,
    relative_thrust,
)
from .tabular import MeasurementLog, apply_actuator_model, atomic_write_bytes
from .ulog import MASS_NORMALISED_TAG

__all__ = [
    "IdentificationResult",
    "VehicleFile",
    "aero_table",
    "find_hover_segments",
    "fit_figure",
    "identify",
    "read_vehicle_bundle",
    "specific_force",
    "write_vehicle_file",
    "read_vehicle_file",
]


def _moving_mean(x: np.ndarray, k: int) -> np.ndarray:
    """Centred moving average over ``k`` samples along axis 0 (shrinking at the ends)."""
    if k <= 1:
        return x.astype(float)
    x = np.asarray(x, dtype=float)
    c = np.cumsum(np.concatenate([np.zeros((1,) + x.shape[1:]), x]), axis=0)
    n = len(x)
    lo = np.clip(np.arange(n) - k // 2, 0, n)
    hi = np.clip(np.arange(n) - k // 2 + k, 0, n)
    cnt = (hi - lo).reshape((-1,) + (1,) * (x.ndim - 1))
    return (c[hi] - c[lo]) / cnt


def _segments(mask: np.ndarray, t: np.ndarray, min_duration: float) -> list[tuple[int, int]]:
    """Index ranges ``[a, b)`` of runs of True lasting at least ``min_duration`` s."""
    out = []
    m = np.concatenate([[False], mask, [False]])
    d = np.diff(m.astype(np.int8))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    for a, b in zip(starts, ends, strict=True):
        if t[b - 1] - t[a] >= min_duration:
            out.append((int(a), int(b)))
    return out


G_STD = 9.81
#: A parameter whose 95 % interval is wider than this fraction of its value is "not excited".
EXCITATION_REL_CI = 0.5
#: Motor time constants tried by the lag fit (s).
LAG_GRID = tuple(float(x) for x in np.round(np.arange(0.0, 0.1501, 0.005), 4))


def _airborne(log: MeasurementLog) -> tuple[np.ndarray, str]:
    with np.errstate(over="ignore", invalid="ignore"):
        s2 = np.sum(np.square(log.omega), axis=1)
    s2 = np.where(np.isfinite(s2), s2, 0.0)
    if "px4_landed" in log.series:
        land = np.asarray(log.series["px4_landed"], dtype=float)
        air = np.isfinite(land) & (land < 0.5)
        how = "px4_landed == 0"
    else:
        air = np.ones(len(log), dtype=bool)
        how = "no landed series"
    if air.any():
        floor = 0.5 * float(np.median(s2[air]))
        air &= s2 > floor
        how += f" and Σomega² > {floor:.4g} (half the airborne median)"
    return air, how


def specific_force(log: MeasurementLog, smooth_s: float = 0.1) -> tuple[np.ndarray, str]:
    """The specific force in the body frame (N, 3), m/s²: the accelerometer, or from the velocity.

    A log without an accelerometer gives ``a_B = R_WBᵀ (dv_W/dt - g e3)``, ``dv_W/dt`` by central
    differences of the velocity smoothed over ``smooth_s`` (what the state estimator saw).
    """
    acc = np.asarray(log.acc_B, dtype=float)
    if np.isfinite(acc).any():
        return acc, "accelerometer"
    from ..rotations import quat_to_rotmat

    v = np.asarray(log.v_W, dtype=float)
    if not np.isfinite(v).any():
        raise LogError("the log has neither an accelerometer nor a velocity: no specific force to fit")
    k = _velocity_smoothing(log, smooth_s)
    vs = _moving_mean(np.nan_to_num(v), k)
    a_W = np.gradient(vs, log.t, axis=0) - np.array([0.0, 0.0, G_STD])
    R = quat_to_rotmat(log.q_WB)
    return np.einsum("nji,nj->ni", R, a_W), f"velocity derivative (smoothed over {k} samples)"


def _velocity_smoothing(log: MeasurementLog, smooth_s: float = 0.1) -> int:
    """Samples of the centred moving mean :func:`specific_force` applies to the velocity."""
    return max(1, int(round(smooth_s / float(np.median(np.diff(log.t))))))


def find_hover_segments(
    log: MeasurementLog,
    *,
    v_max: float = 1.0,
    acc_dev_max: float = 1.0,
    bin_s: float = 0.25,
    min_duration: float = 0.5,
) -> tuple[np.ndarray, list[tuple[float, float]], dict]:
    """Samples of near-hover flight (see the module docstring for the criteria).

    Returns
    -------
    mask : array of bool (N,)
    segments : list of (t_start, t_end) in s
    counts : dict
        How many samples pass each criterion (for error messages and reports).
    """
    if log.omega is None:
        raise LogError("the log has no rotor speeds: nothing to identify")
    if len(log) < 3:
        raise LogError("the log has fewer than 3 samples")
    dt = float(np.median(np.diff(log.t)))
    k = max(1, int(round(bin_s / dt)))
    air, how = _airborne(log)
    acc, _ = specific_force(log)
    with np.errstate(over="ignore", invalid="ignore"):
        acc_s = _moving_mean(np.where(np.isfinite(acc), acc, 1e9), k)
        dev = np.linalg.norm(acc_s + np.array([0.0, 0.0, G_STD]), axis=1)
    still_acc = dev < acc_dev_max
    speed = np.linalg.norm(log.v_W, axis=1)
    slow = np.where(np.isfinite(speed), speed < v_max, True)
    mask = air & still_acc & slow
    segs = _segments(mask, log.t, min_duration)
    final = np.zeros(len(log), dtype=bool)
    for a, b in segs:
        final[a:b] = True
    counts = {
        "samples": len(log),
        "airborne": int(air.sum()),
        "airborne_rule": how,
        f"|v_W| < {v_max:g} m/s": int(slow.sum()),
        f"|a_B + g e3| < {acc_dev_max:g} m/s² ({bin_s:g} s mean)": int(still_acc.sum()),
        "all criteria": int(mask.sum()),
        f"in segments >= {min_duration:g} s": int(final.sum()),
    }
    return final, [(float(log.t[a]), float(log.t[b - 1])) for a, b in segs], counts


@dataclass(frozen=True)
class IdentificationResult:
    """What :func:`identify` found. Units: SI; ``omega`` in ``omega_units``.

    Every identified parameter comes with a 95 % confidence interval (``*_ci``: half-width,
    same units) and a warning in ``warnings`` where the flight does not excite it.

    Attributes
    ----------
    vehicle : VehicleParams
        The identified vehicle (mass 1.0 and ``k_f = c`` when mass-normalised).
    mass_normalised : bool
        True when the mass is unknown: forces from ``vehicle`` are per unit mass.
    c, c_std : float
        ``k_f / m`` (m/s² per omega-unit²) and its standard error (robust fit over hover bins).
    k_f, k_f_ci : float
        Identified thrust coefficient (N per omega-unit², or N/kg when mass-normalised).
    omega_units : str
        ``"rad/s"``, ``"rad/s-equivalent"`` (commands through the thrust curve) or ``"normalised"``.
    hover_omega : float
        Equal-rotor hover speed ``sqrt(g/(n·c))``.
    hover_thrust : float or None
        Relative hover thrust ``hover_omega²`` (normalised units only).
    hover_thrust_px4, hover_thrust_diff : float or None
        Median of PX4's valid ``hover_thrust_estimate`` and ``hover_thrust - hover_thrust_px4``.
    hover_samples, hover_time : int, float
        Samples (and seconds) used in the fit.
    hover_segments : tuple of (t_start, t_end)
    bins_used, bins_rejected : int
    residual_rms : float
        Robust RMS (1.4826·MAD) of ``a_B,z + c·Σomega²`` over the samples used (m/s²).
    drag : dict or None
        Rotor drag ``d_x``, ``d_y`` (N per (omega-unit·m/s); per unit mass when mass-normalised),
        body drag ``k_body`` (N/(m/s)², ``f = -k_body·|v|·v``), with ``*_std``/``*_ci``,
        ``samples``, ``time``; None when not identifiable.
    drag_status : str
    actuator : ActuatorModel or None
        The thrust curve, trims and motor lag for command inputs (None: measured rotor speeds).
    thrust_curve : dict or None
        The curve fit: coefficients per unit mass, their intervals, the command range, residuals.
    motor_lag : dict or None
        ``tau`` (s) and its interval from the lag fit, or why it was not identified.
    torque_bias : dict or None
        Median rotor-model torque in hover ``m_B`` (N·m, per unit mass when mass-normalised) with
        intervals, and the CoM offset ``(x, y)`` (m) it implies.
    inertia : dict or None
        Diagonal inertia per axis with intervals, and whether it replaced the vehicle's.
    report : dict
        Residuals against horizontal speed (binned medians), for the fit report and figure.
    specific_force_source : str
    warnings : tuple of str
        Parameters the flight does not excite, and other caveats (printed by ``identify``).
    criteria : dict
        Thresholds and per-criterion sample counts.
    notes : tuple of str
    """

    vehicle: VehicleParams
    mass_normalised: bool
    c: float
    c_std: float
    k_f: float
    omega_units: str
    hover_omega: float
    hover_thrust: float | None
    hover_thrust_px4: float | None
    hover_thrust_diff: float | None
    hover_samples: int
    hover_time: float
    hover_segments: tuple[tuple[float, float], ...]
    bins_used: int
    bins_rejected: int
    residual_rms: float
    drag: dict | None
    drag_status: str
    criteria: dict = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    k_f_ci: float = math.nan
    actuator: ActuatorModel | None = None
    thrust_curve: dict | None = None
    motor_lag: dict | None = None
    torque_bias: dict | None = None
    inertia: dict | None = None
    report: dict = field(default_factory=dict)
    specific_force_source: str = "accelerometer"
    warnings: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        """Plain dict (TOML/JSON friendly; None values dropped; vehicle and actuator excluded)."""
        d = {
            "mass_normalised": self.mass_normalised,
            "c": self.c,
            "c_std": self.c_std,
            "k_f": self.k_f,
            "k_f_ci": self.k_f_ci,
            "omega_units": self.omega_units,
            "hover_omega": self.hover_omega,
            "hover_thrust": self.hover_thrust,
            "hover_thrust_px4": self.hover_thrust_px4,
            "hover_thrust_diff": self.hover_thrust_diff,
            "hover_samples": self.hover_samples,
            "hover_time": self.hover_time,
            "hover_segments": [list(s) for s in self.hover_segments],
            "bins_used": self.bins_used,
            "bins_rejected": self.bins_rejected,
            "residual_rms": self.residual_rms,
            "specific_force_source": self.specific_force_source,
            "drag_status": self.drag_status,
            "drag": self.drag,
            "thrust_curve": self.thrust_curve,
            "motor_lag": self.motor_lag,
            "torque_bias": self.torque_bias,
            "inertia": self.inertia,
            "residuals_vs_speed": _columns(self.report.get("residuals_vs_speed")),
            "warnings": list(self.warnings),
            "notes": list(self.notes),
        }
        return {k: v for k, v in d.items() if v is not None}

    def summary(self) -> str:
        """A few human-readable lines."""
        u = "omega-unit" if self.omega_units == "normalised" else "(rad/s)"
        lines = [
            f"thrust model: c = k_f/m = {self.c:.5g} ± {1.96 * self.c_std:.2g} (95 %) m/s² per {u}² "
            f"from {self.hover_samples} samples ({self.hover_time:.2f} s) in "
            f"{len(self.hover_segments)} hover segment(s); residual RMS "
            f"{self.residual_rms:.3g} m/s²",
            f"hover: omega_h = {self.hover_omega:.4g} ({self.omega_units})",
        ]
        if self.hover_thrust is not None:
            s = f"relative hover thrust {self.hover_thrust:.4f}"
            if self.hover_thrust_px4 is not None:
                s += (f"; PX4 hover_thrust_estimate {self.hover_thrust_px4:.4f} "
                      f"(difference {self.hover_thrust_diff:+.4f}, "
                      f"{100 * self.hover_thrust_diff / self.hover_thrust_px4:+.2f} %)")
            lines.append(s)
        if self.thrust_curve is not None:
            tc = self.thrust_curve
            c0, c1, c2 = tc["curve"]
            lines.append(f"thrust curve ({tc['input']}): rel(x) = {c0:.4g} + {c1:.4g}·x + {c2:.4g}·x² "
                         f"over x in [{tc['x_range'][0]:.3f}, {tc['x_range'][1]:.3f}]"
                         + ("" if tc["shape_identified"] else " (shape fixed, scale fitted)"))
        if self.motor_lag is not None:
            ml = self.motor_lag
            lines.append(f"motor lag: {ml['status']}")
        lines.append(f"drag: {self.drag_status}")
        if self.torque_bias is not None:
            tb = self.torque_bias
            lines.append("hover torque bias m_B = ({:+.3g}, {:+.3g}, {:+.3g}) ± ({:.2g}, {:.2g}, {:.2g}) "
                         "N·m{}; CoM offset (x, y) = ({:+.4f}, {:+.4f}) ± ({:.2g}, {:.2g}) m".format(
                             *tb["m_B"], *tb["m_B_ci"], " per kg" if self.mass_normalised else "",
                             *tb["com_offset_xy"], *tb["com_offset_xy_ci"]))
        if self.inertia is not None:
            lines.append(f"inertia: {self.inertia['status']}")
        if self.mass_normalised:
            lines.append("mass unknown: vehicle is mass-normalised (mass 1, k_f = c); "
                         "forces are per unit mass (N/kg)")
        return "\n".join(lines)


def _columns(rows: list[dict] | None) -> dict | None:
    """Rows of equal keys → a table of columns (TOML-friendly)."""
    if not rows:
        return None
    return {k: [r[k] for r in rows] for k in rows[0]}


def _is_mass_normalised(vehicle: VehicleParams) -> bool:
    return MASS_NORMALISED_TAG in vehicle.name


def _robust_linear(X: np.ndarray, y: np.ndarray, loss: str = "soft_l1"):
    """Outlier-robust linear fit ``y ≈ X b`` (scipy least_squares, ``loss``): (b, cov, scale).

    The residual scale is 1.4826·MAD of the least-squares residuals (so ``f_scale`` is in the
    noise's units); the covariance is ``σ²(JᵀJ)⁻¹`` over the samples the loss keeps at full weight.
    Rows with a value more than 20 times a column's 1-99 % range from its median (a glitch in a
    regressor, which no robust loss tames) are dropped first.
    """
    from scipy.optimize import least_squares

    X = np.asarray(X, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.all(np.isfinite(X), axis=1) & np.isfinite(y)
    # a glitch in a regressor (a leverage point) is not tamed by a robust loss: rows far outside the
    # bulk of any column (20x its 1-99 % range from its median) are dropped
    if ok.sum() > 20:
        for A in [X[ok][:, j] for j in range(X.shape[1])] + [y[ok]]:
            lo, med, hi = np.percentile(A, [1, 50, 99])
            bad = np.abs(A - med) > 20.0 * (hi - lo) + 1e-300
            if bad.any():
                idx = np.flatnonzero(ok)
                ok[idx[bad]] = False
    X, y = X[ok], y[ok]
    if len(y) <= X.shape[1]:
        raise LogError(f"robust fit: {len(y)} usable samples for {X.shape[1]} parameters")
    # start from the least-squares fit on samples within 5 MADs of the median (a 1e6x spike
    # would otherwise pull the starting point far off)
    med = np.median(y)
    mad = 1.4826 * np.median(np.abs(y - med)) or (np.std(y) or 1.0)
    core = np.abs(y - med) <= 10 * mad
    b0 = np.linalg.lstsq(X[core], y[core], rcond=None)[0] if core.sum() > X.shape[1] else np.zeros(X.shape[1])
    r0 = y - X @ b0
    scale = 1.4826 * float(np.median(np.abs(r0 - np.median(r0))))
    if not scale > 0:
        scale = float(np.std(r0)) or 1e-12
    sol = least_squares(lambda b: X @ b - y, b0, loss=loss, f_scale=scale, method="trf",
                        x_scale="jac")
    b = sol.x
    r = y - X @ b
    scale = 1.4826 * float(np.median(np.abs(r - np.median(r)))) or scale
    inl = np.abs(r) <= 3 * scale
    Xi = X[inl] if inl.sum() > X.shape[1] else X
    try:
        cov = scale**2 * np.linalg.inv(Xi.T @ Xi)
    except np.linalg.LinAlgError:
        cov = np.full((X.shape[1], X.shape[1]), np.inf)
    return b, cov, scale


def _bins_of(mask: np.ndarray, t: np.ndarray, kb: int, min_duration: float) -> list[tuple[int, int]]:
    bins = []
    for a, b in _segments(mask, t, min_duration):
        for s in range(a, b, kb):
            if min(s + kb, b) - s >= max(1, kb // 2):  # drop a short remainder
                bins.append((s, min(s + kb, b)))
    return bins


def _command_model(log: MeasurementLog, actuator: ActuatorModel | None) -> ActuatorModel | None:
    """The base actuator model of a command log (None for measured rotor speeds)."""
    if actuator is not None:
        return None if actuator.kind == "omega" else actuator
    if log.meta.get("rotor_source") in ("esc",) or not log.actuators:
        return None
    stored = log.meta.get("actuator_model")
    if isinstance(stored, dict):
        return ActuatorModel.from_dict(stored)
    if log.omega is not None:
        return None
    for kind in ("motor_cmd", "pwm", "thrust_sp"):
        if kind in log.actuators:
            return ActuatorModel(kind=kind)
    return None


def _velocity_kernel(A: np.ndarray, k: int) -> np.ndarray:
    """What :func:`specific_force` does to an acceleration it takes from the velocity: the centred
    moving mean over ``k`` samples, then central differences of the (trapezoid) integral."""
    A = _moving_mean(A, k)
    out = A.copy()
    out[1:-1] = 0.25 * A[:-2] + 0.5 * A[1:-1] + 0.25 * A[2:]
    return out


def _fit_thrust_curve(log, base: ActuatorModel, acc_z, air, hover, n, min_spread, bin_s, warnings,
                      smooth_k: int | None = None):
    """Thrust curve and motor lag of a command log (module docstring): (model, curve report, lag report).

    ``-a_z = Σ_i trim_i·(b0 + b1 x_i + b2 x_i²)`` (m/s², per unit mass) on airborne samples, robust
    (soft-L1), for every motor time constant of :data:`LAG_GRID`; the lag with the least robust cost
    wins, its 95 % interval is where the cost stays within the chi-square(1) 3.84 of the minimum (the
    residual variance counted per bin: neighbouring samples are correlated). The curve is then
    fitted on the bin medians. ``smooth_k``: the specific force comes from the velocity smoothed
    over that many samples; the model's prediction is filtered the same way (no bias of the lag).
    """
    inputs = dict(log.actuators)
    if base.kind == "pwm" and "battery_v" in inputs and base.v_ref is None:
        v = np.asarray(inputs["battery_v"], dtype=float)
        okv = np.isfinite(v) & (v > 0) & air
        if okv.any():
            base = ActuatorModel(**{**base.to_dict(), "v_ref": float(np.median(v[okv]))})
    x0 = normalised_command(inputs, base, n)
    trim = np.ones(n) if base.trim is None else np.asarray(base.trim)
    sel = air & np.isfinite(acc_z) & np.all(np.isfinite(x0), axis=1)
    if sel.sum() < 20:
        raise LogError(f"thrust curve: {int(sel.sum())} airborne samples with commands (need 20)")
    y = -acc_z
    dt = float(np.median(np.diff(log.t)))
    kb = max(2, int(round(bin_s / dt)))
    bins = _bins_of(sel, log.t, kb, 2 * kb * dt)
    if len(bins) < 4:
        raise LogError(f"thrust curve: {len(bins)} airborne bins of {bin_s:g} s (need 4)")

    yb = np.array([np.median(y[a:b]) for a, b in bins])
    xm = np.array([np.median(np.mean(x0[a:b], axis=1)) for a, b in bins])
    # on the ground the specific force stays at g whatever the command: bins at 1 g with a command
    # clearly below hover are ground contact the land detector has not flagged (spool-up, touchdown)
    x_h = float(np.median(np.mean(x0[hover], axis=1))) if hover.any() else float(np.median(xm))
    ground = (np.abs(yb - G_STD) < 0.3) & (xm < 0.95 * x_h)
    keepb = ~ground
    if keepb.sum() < 4:
        raise LogError(f"thrust curve: {int(keepb.sum())} airborne bins off the ground (need 4)")
    bins = [bn for bn, k in zip(bins, keepb, strict=True) if k]
    yb, xm = yb[keepb], xm[keepb]
    spread = float(np.percentile(xm, 95) - np.percentile(xm, 5))
    shape_free = spread >= min_spread

    def features(x):
        """Per-sample design columns (Σtrim, Σtrim·x, Σtrim·x²), or the declared shape's Σtrim·rel(x)."""
        with np.errstate(over="ignore", invalid="ignore"):
            if shape_free:
                F = np.stack([np.full(len(x), trim.sum()), x @ trim, (x * x) @ trim], axis=1)
            else:
                F = (relative_thrust(x, base.curve) @ trim)[:, None]
        return _velocity_kernel(F, smooth_k) if smooth_k else F

    def bin_design(F):
        return np.array([np.median(F[a:b], axis=0) for a, b in bins])

    def design(F, rows):
        return F[rows]

    # bins the curve does not explain (ground contact the land detector missed, a glitch): residuals
    # of a robust fit beyond 4 robust standard deviations (or 1 % of the thrust)
    Db = bin_design(features(x0))
    bb, _, _ = _robust_linear(Db, yb)
    res = yb - Db @ bb
    sd = 1.4826 * float(np.median(np.abs(res - np.median(res))))
    good = np.abs(res) <= max(4.0 * sd, 0.01 * float(np.median(np.abs(yb))))
    if good.sum() < 4:
        raise LogError(f"thrust curve: only {int(good.sum())} of {len(bins)} airborne bins agree with one "
                       "curve")
    lo, hi = (float(v) for v in np.percentile(xm[good], [1, 99]))
    idx = np.concatenate([np.arange(a, b) for (a, b), ok in zip(bins, good, strict=True) if ok])
    idx = idx[:: max(1, len(idx) // 20000)]

    results = []
    for tau in LAG_GRID:
        D = design(features(first_order_lag(log.t, x0, tau)), idx)
        b, cov, scale = _robust_linear(D, y[idx])
        r = y[idx] - D @ b
        cost = float(np.sum(np.minimum(r * r, (3 * scale) ** 2)))
        results.append((cost, tau, b, cov, scale))
    costs = np.array([r[0] for r in results])
    best = int(np.argmin(costs))
    cost, tau, _, _, scale = results[best]
    # neighbouring samples are correlated (filters, resampling): count bins, not samples
    sig2 = cost / max(len(idx) - 3, 1) * len(idx) / max(int(good.sum()), 1)
    inside = [r[1] for r in results if r[0] - cost <= 3.84 * sig2]
    tau_lo, tau_hi = min(inside), max(inside)
    # the curve itself from the bin medians at the chosen lag (medians: one glitch moves nothing)
    Db = bin_design(features(first_order_lag(log.t, x0, tau)))
    rows = np.flatnonzero(good)
    b, cov, _ = _robust_linear(Db[rows], yb[rows])
    if shape_free:
        B = float(b.sum())
        curve = tuple(float(v) / B for v in b)
        coef_ci = [1.96 * math.sqrt(max(cov[i, i], 0.0)) / B for i in range(3)]
    else:
        B = float(b[0]) * float(sum(base.curve))
        curve = tuple(float(v) / float(sum(base.curve)) for v in base.curve)
        coef_ci = [0.0, 0.0, 0.0]
        warnings.append(f"thrust curve: the flight spans only {spread:.3f} of the command range (5-95 %), "
                        f"below {min_spread:g}: its shape is not excited, kept the declared one "
                        f"(rel = {curve[0]:.3g} + {curve[1]:.3g}·x + {curve[2]:.3g}·x²) and fitted its scale")
    if not (math.isfinite(B) and B > 0):
        raise LogError(f"thrust curve: the fit gives no thrust at full command (scale {B!r}): the commands "
                       "and the vertical specific force do not match (wrong frame or columns?)")
    ok, worst = curve_is_monotonic(curve, max(lo, 0.0), 1.0)
    if not ok:
        raise LogError(
            f"thrust curve: the identified curve rel(x) = {curve[0]:.4g} + {curve[1]:.4g}·x + "
            f"{curve[2]:.4g}·x² is not monotonic on the flown range [{lo:.3f}, 1] (slope {worst:.3g}): "
            "thrust must increase with the command; the commands are not the rotor input (wrong column or "
            "pwm range?)")
    model = ActuatorModel(**{**base.to_dict(), "curve": curve, "tau_motor": float(tau),
                             "x_min": float(min(max(lo, 0.0), 0.99))})
    curve_rep = {"input": base.kind, "curve": list(curve), "curve_ci": coef_ci, "max_thrust_per_rotor": B,
                 "max_thrust_units": "m/s² per rotor (per unit mass)", "x_range": [lo, hi], "spread": spread,
                 "shape_identified": bool(shape_free), "residual_scale": scale, "samples": int(len(idx)),
                 "bins_used": int(good.sum()), "bins_rejected": int((~good).sum()),
                 "bins_on_ground": int(ground.sum())}
    width = tau_hi - tau_lo
    lag_ok = width < 0.5 * (LAG_GRID[-1] - LAG_GRID[0]) and tau_hi < LAG_GRID[-1]
    lag_rep = {"tau": float(tau), "tau_ci": [float(tau_lo), float(tau_hi)], "identified": bool(lag_ok),
               "status": (f"tau = {tau * 1e3:.0f} ms (95 % interval {tau_lo * 1e3:.0f}-"
                          f"{tau_hi * 1e3:.0f} ms) from the lag between commands and the vertical specific "
                          "force")}
    if not lag_ok:
        warnings.append(f"motor lag: the flight does not excite it (95 % interval {tau_lo * 1e3:.0f}-"
                        f"{tau_hi * 1e3:.0f} ms): thrust changes too slowly; tau = {tau * 1e3:.0f} ms is "
                        "a guess")
    return model, curve_rep, lag_rep


def identify(
    log: MeasurementLog,
    vehicle: VehicleParams,
    *,
    mass: float | None = None,
    actuator: ActuatorModel | None = None,
    v_max: float = 1.0,
    acc_dev_max: float = 1.0,
    bin_s: float = 0.25,
    min_duration: float = 0.5,
    v_fwd_min: float = 1.0,
    min_fwd_time: float = 2.0,
    min_command_spread: float = 0.15,
) -> IdentificationResult:
    """Identify the thrust model, actuator, drag, torque bias and inertia from a log.

    Parameters
    ----------
    log : MeasurementLog
        Measured rotor speeds, or motor commands / PWM / a thrust setpoint
        (``log.actuators``); an accelerometer, or else the velocity (differentiated).
    vehicle : VehicleParams
        Geometry, spins, ``k_m/k_f`` ratio, speed limits and inertia are kept;
        ``k_f`` is replaced. Its rotor count must match the log.
    mass : float, optional
        Known mass (kg). Otherwise the vehicle's mass is used, unless the
        vehicle is mass-normalised (its name contains ``"mass-normalised"``):
        then mass 1.0.
    actuator : ActuatorModel, optional
        The input and the declared thrust-curve shape (e.g. ``ActuatorModel.px4(THR_MDL_FAC)``),
        PWM range and trims of a command log; default from the log.
    v_max, acc_dev_max, bin_s, min_duration : float
        Hover criteria (m/s, m/s², s, s); see the module docstring.
    v_fwd_min, min_fwd_time : float
        Forward-flight criteria for the drag fit (m/s, s).
    min_command_spread : float
        Smallest 5-95 % spread of the collective command that identifies the curve's shape.

    Raises
    ------
    LogError
        No hover segment (the message gives the sample count that passed each
        criterion), a thrust curve that is not monotonic, or an identified thrust
        that cannot lift the vehicle at its ``omega_max`` (log and vehicle speed units disagree).
    """
    n = log.n_rotors
    if n == 0:
        raise LogError("the log has no rotor speeds or motor commands: nothing to identify")
    if vehicle.n_rotors != n:
        raise LogError(f"the log has {n} rotors, vehicle {vehicle.name!r} has {vehicle.n_rotors}")
    g = vehicle.g
    warnings: list[str] = []
    notes: list[str] = []
    acc, acc_src = specific_force(log)
    if acc_src != "accelerometer":
        notes.append(f"no accelerometer: the specific force is the {acc_src}")

    # command logs: a provisional rotor speed with the declared curve, then the curve fit --------
    base = _command_model(log, actuator)
    thrust_curve = motor_lag = None
    act_model = None
    if base is not None:
        prov = apply_actuator_model(log, vehicle, base)
        air0, _ = _airborne(prov)
        mask0, _, counts0 = find_hover_segments(prov, v_max=v_max, acc_dev_max=acc_dev_max, bin_s=bin_s,
                                                min_duration=min_duration)
        if not mask0.any():
            raise LogError("no hover segment found: " + ", ".join(f"{k}: {v}" for k, v in counts0.items())
                           + " (identification needs hover; relax v_max / acc_dev_max?)")
        act_model, thrust_curve, motor_lag = _fit_thrust_curve(
            prov, base, acc[:, 2], air0, mask0, n, min_command_spread, bin_s, warnings,
            smooth_k=None if acc_src == "accelerometer" else _velocity_smoothing(log))
        log = apply_actuator_model(log, vehicle, act_model)
    elif log.omega is None:
        raise LogError("the log has no rotor speeds: nothing to identify")
    mask, segs, counts = find_hover_segments(log, v_max=v_max, acc_dev_max=acc_dev_max,
                                             bin_s=bin_s, min_duration=min_duration)
    criteria = {"v_max": v_max, "acc_dev_max": acc_dev_max, "bin_s": bin_s,
                "min_duration": min_duration, "counts": counts}
    if not mask.any():
        raise LogError(
            "no hover segment found: "
            + ", ".join(f"{k}: {v}" for k, v in counts.items())
            + " (identification needs hover; relax v_max / acc_dev_max?)"
        )
    dt = float(np.median(np.diff(log.t)))
    kb = max(1, int(round(bin_s / dt)))
    az = acc[:, 2]
    with np.errstate(over="ignore", invalid="ignore"):
        s2 = np.sum(np.square(log.omega), axis=1)
    bins = _bins_of(mask, log.t, kb, min_duration)
    if not bins:
        raise LogError("hover segments are shorter than one bin")
    # bin medians: a glitch sample does not move them
    bz = np.array([np.median(az[a:b]) for a, b in bins])
    bs = np.array([np.median(s2[a:b]) for a, b in bins])
    ratio = -bz / bs
    med = float(np.median(ratio))
    mad = 1.4826 * float(np.median(np.abs(ratio - med)))
    tol = max(4.0 * mad, 0.01 * abs(med))
    good = np.abs(ratio - med) <= tol
    if good.sum() < 2:
        raise LogError(f"hover fit: only {int(good.sum())} consistent bin(s) of {len(bins)}")
    sel = np.zeros(len(log), dtype=bool)
    for (a, b), ok in zip(bins, good, strict=True):
        if ok:
            sel[a:b] = True
    sel &= np.isfinite(az) & np.isfinite(s2)
    cb, _, scale = _robust_linear(s2[sel][:, None], -az[sel], loss="huber")
    c = float(cb[0])
    residual_rms = scale
    rb = -bz[good] - c * bs[good]
    nb = int(good.sum())
    c_std = float(1.4826 * np.median(np.abs(rb - np.median(rb))) * math.sqrt(nb / max(nb - 1, 1))
                  / math.sqrt(np.dot(bs[good], bs[good])))
    if not (math.isfinite(c) and c > 0):
        raise LogError(f"hover fit gave a non-positive thrust coefficient c = {c!r}")
    units = str(log.meta.get("omega_units", "rad/s"))
    hover_omega = math.sqrt(g / (n * c))
    hover_thrust = hover_omega**2 if units == "normalised" else None
    h_px4 = None
    if "px4_hover_thrust" in log.series:
        h = np.asarray(log.series["px4_hover_thrust"], dtype=float)
        v = np.asarray(log.series.get("px4_hover_thrust_valid", np.ones(len(log))), dtype=float)
        ok = np.isfinite(h) & (v > 0.5)
        if ok.any():
            h_px4 = float(np.median(h[ok]))
    diff = (hover_thrust - h_px4) if (hover_thrust is not None and h_px4 is not None) else None

    # mass and the identified vehicle ----------------------------------------
    veh_norm = _is_mass_normalised(vehicle)
    if mass is not None:
        m = float(mass)
        if not (math.isfinite(m) and m > 0):
            raise ParameterError("mass", f"must be a finite value > 0, got {mass!r}")
        m_norm = False
    elif veh_norm:
        m, m_norm = 1.0, True
    else:
        m, m_norm = vehicle.mass, False
    J = vehicle.J
    if m_norm and not veh_norm:
        J = J / vehicle.mass
    elif not m_norm and veh_norm:
        J = J * m
    k_f = c * m
    k_m = vehicle.k_m / vehicle.k_f * k_f
    if n * c * vehicle.omega_max**2 <= g:
        raise LogError(
            f"identified c = {c:.4g} gives a maximum thrust of {n * c * vehicle.omega_max**2:.3g} "
            f"m/s² per unit mass at omega_max = {vehicle.omega_max:g}, below g: the log's rotor "
            f"speeds ({units}) and vehicle {vehicle.name!r} use different units"
        )
    base_name = vehicle.name.replace(f"-{MASS_NORMALISED_TAG}", "").replace("-identified", "")
    name = f"{base_name}-identified" + (f"-{MASS_NORMALISED_TAG}" if m_norm else "")
    src_file = log.meta.get("source", "<log>")
    tau_up, tau_down = vehicle.tau_motor_up, vehicle.tau_motor_down
    if motor_lag is not None and motor_lag["identified"]:
        tau_up = tau_down = motor_lag["tau"]

    def make(J_, src_extra=""):
        return VehicleParams(
            name=name, mass=m, inertia=tuple(tuple(float(x) for x in r) for r in J_),
            rotor_positions=vehicle.rotor_positions, rotor_spin=vehicle.rotor_spin, k_f=k_f,
            k_m=k_m, rotor_radius=vehicle.rotor_radius, omega_min=vehicle.omega_min,
            omega_max=vehicle.omega_max, tau_motor_up=tau_up, tau_motor_down=tau_down, g=g,
            source=(f"identified from {src_file}: c = k_f/m = {c:.6g} ± {c_std:.2g} from "
                    f"{int(sel.sum())} hover samples; "
                    + ("MASS-NORMALISED: mass = 1, k_f = c, forces per unit mass (N/kg); "
                       if m_norm else f"mass {m:g} kg; ")
                    + f"geometry, spins, k_m/k_f, limits from {vehicle.name!r}" + src_extra))

    new = make(J)

    # torque bias / CoM offset, inertia, drag ------------------------------------------------------
    torque_bias = _fit_torque_bias(log, new, bins, good, warnings)
    inertia = _fit_inertia(log, new, torque_bias, warnings)
    if inertia is not None and inertia["replaced"]:
        try:
            new = make(np.diag(inertia["J_diag"]), "; inertia identified (diagonal)")
        except ParameterError as e:
            inertia["replaced"] = False
            inertia["status"] += f"; not used: {e.reason}"
    drag, drag_status, report = _fit_drag(log, acc, m, v_fwd_min, min_fwd_time, warnings)
    if drag is not None:
        lift = _fit_inflow(log, acc, new, drag, m_norm, v_fwd_min, warnings)
        if lift is not None:
            drag.update(lift)
            drag_status += (f"; axial rotor drag d_z = {lift['d_z']:.4g} ± {lift['d_z_ci']:.2g}, "
                            f"translational lift k_inflow = {lift['k_inflow']:.4g} ± "
                            f"{lift['k_inflow_ci']:.2g}")
    report["hover_residual_scale"] = residual_rms
    if m_norm:
        notes.append("mass unknown: the identified vehicle has mass 1.0 and k_f = c, so "
                     "estimated forces are per unit mass (N/kg = m/s²)")
    if int((~good).sum()):
        notes.append(f"{int((~good).sum())} of {len(bins)} hover bins rejected as outliers "
                     "(e.g. ground contact not yet flagged by the land detector)")
    if units == "normalised":
        notes.append("omega is the normalised equivalent speed sqrt(T_i/mean(CT)); "
                     "omega² is PX4's relative thrust")
    if act_model is not None and act_model.trim is None:
        notes.append("per-rotor trims are not separable from a CoM offset in hover: all 1 (the torque "
                     "balance is reported as a CoM offset); set [actuator] trim by hand if known")
    return IdentificationResult(
        vehicle=new, mass_normalised=m_norm, c=c, c_std=c_std, k_f=k_f, omega_units=units,
        hover_omega=hover_omega, hover_thrust=hover_thrust, hover_thrust_px4=h_px4,
        hover_thrust_diff=diff, hover_samples=int(sel.sum()),
        hover_time=float(sel.sum() * dt), hover_segments=tuple(segs), bins_used=nb,
        bins_rejected=int((~good).sum()), residual_rms=residual_rms, drag=drag,
        drag_status=drag_status, criteria=criteria, notes=tuple(notes), k_f_ci=1.96 * c_std * m,
        actuator=act_model, thrust_curve=thrust_curve, motor_lag=motor_lag, torque_bias=torque_bias,
        inertia=inertia, report=report, specific_force_source=acc_src, warnings=tuple(warnings),
    )


def _fit_torque_bias(log, vehicle, bins, good, warnings) -> dict | None:
    """Median rotor-model torque over the hover bins, and the CoM offset it implies (module doc)."""
    from ..vehicle import rotor_wrench

    with np.errstate(over="ignore", invalid="ignore"):
        f_B, m_B = rotor_wrench(np.asarray(log.omega, dtype=float), vehicle)
    used = [(a, b) for (a, b), ok in zip(bins, good, strict=True) if ok]
    mb = np.array([np.median(m_B[a:b], axis=0) for a, b in used])
    T = float(np.median([np.median(-f_B[a:b, 2]) for a, b in used]))
    med = np.median(mb, axis=0)
    sig = 1.4826 * np.median(np.abs(mb - med), axis=0)
    ci = 1.96 * 1.2533 * sig / math.sqrt(len(mb))
    com = np.array([med[1] / T, -med[0] / T])
    com_ci = np.array([ci[1] / T, ci[0] / T])
    if len(mb) < 4:
        warnings.append(f"torque bias / CoM offset: only {len(mb)} hover bin(s); the interval is unreliable")
    return {"m_B": med.tolist(), "m_B_ci": ci.tolist(), "com_offset_xy": com.tolist(),
            "com_offset_xy_ci": com_ci.tolist(), "hover_thrust": T, "bins": int(len(mb))}


def _fit_inertia(log, vehicle, torque_bias, warnings) -> dict | None:
    """Diagonal inertia from ``m_B - bias = J dw/dt + w × J w`` on airborne samples, robust per axis."""
    from ..vehicle import rotor_wrench

    air, _ = _airborne(log)
    gyro = np.asarray(log.gyro_B, dtype=float)
    if air.sum() < 50 or not np.isfinite(gyro).any():
        warnings.append("inertia: too few airborne samples; kept the vehicle's")
        return None
    dt = float(np.median(np.diff(log.t)))
    k = max(1, int(round(0.02 / dt)))
    ws = _moving_mean(np.nan_to_num(gyro), k)
    dw = np.gradient(ws, log.t, axis=0)
    with np.errstate(over="ignore", invalid="ignore"):
        _, m_B = rotor_wrench(np.asarray(log.omega, dtype=float), vehicle)
    m_B = _moving_mean(np.where(np.isfinite(m_B), m_B, np.nan), k) - np.asarray(torque_bias["m_B"])
    J0 = vehicle.J
    gyro_t = np.cross(ws, ws @ J0.T)
    out = {"J_diag": [], "J_diag_ci": [], "excitation_rad_s2": []}
    ok_all = True
    for i in range(3):
        sel = air & np.isfinite(m_B[:, i]) & np.isfinite(dw[:, i])
        y = m_B[sel, i] - gyro_t[sel, i]
        x = dw[sel, i]
        exc = float(1.4826 * np.median(np.abs(x - np.median(x)))) if sel.any() else 0.0
        try:
            b, cov, _ = _robust_linear(x[:, None], y)
            Ji, ci = float(b[0]), 1.96 * math.sqrt(max(cov[0, 0], 0.0))
        except LogError:
            Ji, ci = math.nan, math.inf
        out["J_diag"].append(Ji)
        out["J_diag_ci"].append(ci)
        out["excitation_rad_s2"].append(exc)
        if not (math.isfinite(Ji) and Ji > 0 and ci < 0.2 * Ji):
            ok_all = False
    out["replaced"] = bool(ok_all)
    if ok_all:
        out["status"] = ("identified (diagonal): J = ({:.4g}, {:.4g}, {:.4g}) ± ({:.2g}, {:.2g}, {:.2g})"
                         .format(*out["J_diag"], *out["J_diag_ci"]))
    else:
        out["status"] = ("not excited (angular accelerations too small for a 20 % interval): kept the "
                         "vehicle's; fit J = ({:.3g}, {:.3g}, {:.3g}) ± ({:.2g}, {:.2g}, {:.2g})"
                         .format(*out["J_diag"], *out["J_diag_ci"]))
        warnings.append("inertia: the flight does not excite it; kept the vehicle's inertia")
    return out


def _fit_drag(log: MeasurementLog, acc, m: float, v_fwd_min: float, min_fwd_time: float, warnings):
    """Rotor and body drag from calm-air flight (airspeed = ground velocity), robust per axis.

    ``a_B,j = -(d_j/m)·(Σ omega)·v_B,j - (k_body/m)·|v|·v_B,j`` for j = x, y. Returns
    (drag dict or None, status, report with residuals against horizontal speed).
    """
    from ..rotations import quat_to_rotmat

    finite = np.all(np.isfinite(log.v_W), axis=1)
    report: dict = {}
    if not finite.any():
        warnings.append("drag: the log has no velocity; not identified")
        return None, "not identifiable: the log has no velocity", report
    air, _ = _airborne(log)
    R = quat_to_rotmat(log.q_WB)
    v_B = np.einsum("nji,nj->ni", R, np.where(finite[:, None], log.v_W, 0.0))
    vh = np.linalg.norm(v_B[:, :2], axis=1)
    sp = np.linalg.norm(v_B, axis=1)
    with np.errstate(over="ignore", invalid="ignore"):
        s1 = np.sum(log.omega, axis=1)
    dt = float(np.median(np.diff(log.t)))
    usable = air & finite & np.isfinite(s1) & np.all(np.isfinite(acc[:, :2]), axis=1)
    sel = usable & (vh > v_fwd_min)
    t_fwd = float(sel.sum() * dt)
    vmax = float(vh[air & finite].max()) if (air & finite).any() else 0.0
    if t_fwd < min_fwd_time:
        warnings.append(f"drag: the flight does not excite it ({t_fwd:.2f} s above {v_fwd_min:g} m/s, "
                        f"largest horizontal speed {vmax:.2f} m/s); rotor and body drag not identified")
        _speed_report(report, vh[usable], acc[usable, :2], np.zeros((int(usable.sum()), 2)))
        return None, (f"not identifiable: {t_fwd:.2f} s of forward flight with horizontal speed "
                      f"> {v_fwd_min:g} m/s (need {min_fwd_time:g} s; the largest airborne "
                      f"horizontal speed is {vmax:.2f} m/s)"), report
    fit = usable & np.isfinite(vh)
    out = {"samples": int(sel.sum()), "time": t_fwd, "v_fwd_min": v_fwd_min,
           "units": ("per unit mass: d in (m/s²)/(omega-unit·m/s), k_body in 1/m" if m == 1.0
                     else "d in N/(omega-unit·m/s), k_body in N/(m/s)²")}
    # both axes share the body drag: stack them
    X = np.concatenate([np.stack([-s1[fit] * v_B[fit, 0], np.zeros(fit.sum()), -sp[fit] * v_B[fit, 0]], 1),
                        np.stack([np.zeros(fit.sum()), -s1[fit] * v_B[fit, 1], -sp[fit] * v_B[fit, 1]], 1)])
    y = np.concatenate([acc[fit, 0], acc[fit, 1]])
    # rotor drag ∝ Σomega·v and body drag ∝ |v|·v separate only over a range of speeds
    u, w = X[:, 0] + X[:, 1], X[:, 2]
    corr = float(abs(np.dot(u, w)) / max(np.linalg.norm(u) * np.linalg.norm(w), 1e-300))
    keys = ("d_x", "d_y", "k_body")
    if corr > 0.995:
        b2, cov2, scale = _robust_linear(X[:, :2], y)
        b = np.array([b2[0], b2[1], 0.0])
        cov = np.zeros((3, 3))
        cov[:2, :2] = cov2
        keys = ("d_x", "d_y")
        out["k_body"] = out["k_body_std"] = out["k_body_ci"] = 0.0
        warnings.append(f"drag: body drag is not separable from rotor drag (the flight holds one speed, "
                        f"{float(np.percentile(vh[fit], 5)):.1f}-"
                        f"{float(np.percentile(vh[fit], 95)):.1f} m/s; "
                        f"correlation of the two terms {corr:.4f}): set to 0, rotor drag carries both")
    else:
        b, cov, scale = _robust_linear(X, y)
    ci = 1.96 * np.sqrt(np.clip(np.diag(cov), 0, None))
    for j, key in enumerate(keys):
        out[key] = float(b[j]) * m
        out[f"{key}_std"] = float(ci[j] / 1.96) * m
        out[f"{key}_ci"] = float(ci[j]) * m
        if not (abs(b[j]) > 0 and ci[j] < EXCITATION_REL_CI * abs(b[j])):
            warnings.append(f"drag: {key} is not excited by the flight (95 % interval ±{ci[j] * m:.3g} for "
                            f"{b[j] * m:.3g}); speed range {float(np.percentile(vh[fit], 5)):.1f}-"
                            f"{float(np.percentile(vh[fit], 95)):.1f} m/s")
    out["residual_scale"] = scale
    pred = np.stack([X[: fit.sum()] @ b, X[fit.sum():] @ b], axis=1)
    # per axis: the norm of the two axes' medians over sqrt(2)
    out["residual_xy_N"] = _binned_rms(vh[fit], acc[fit, :2] - pred) * m / math.sqrt(2.0)
    # ... and relative to the in-plane force the fit explains (the same bins)
    f_xy = _binned_rms(vh[fit], pred) * m
    out["relative_residual_xy"] = out["residual_xy_N"] * math.sqrt(2.0) / f_xy if f_xy > 0 else math.inf
    _speed_report(report, vh[fit], acc[fit, :2], pred)
    return out, (f"identified from {t_fwd:.2f} s of forward flight: d_x = {out['d_x']:.4g} ± "
                 f"{out['d_x_ci']:.2g}, "
                 f"d_y = {out['d_y']:.4g} ± {out['d_y_ci']:.2g}, body k = {out['k_body']:.4g} ± "
                 f"{out['k_body_ci']:.2g}"), report


#: The inflow fit uses at most this many samples (evenly spread over the usable ones).
INFLOW_FIT_ROWS = 20_000


def _fit_inflow(log: MeasurementLog, acc, vehicle: VehicleParams, drag: dict, m_norm: bool,
                v_fwd_min: float, warnings, rho: float = 1.225) -> dict | None:
    """Axial rotor drag and translational lift from calm-air flight: ``d_z`` and ``k_inflow`` (robust).

    In calm air the airspeed is the ground velocity. Along the body z axis the specific force
    beyond the nominal thrust, ``m a_z + k_f Σϖ²`` (N), is the model's aerodynamic z force
    (:class:`~aerowrench.aero.model.EstimatorAeroModel`): axial rotor drag ``-Σ|ϖ_i| d_z v_z`` (in
    forward flight the tilted rotors meet the air from below), the thrust change ``-(T_i - k_f
    ϖ_i²)`` with ``T_i`` from momentum theory (the induced velocity drops in forward flight: the
    thrust at a given rotor speed rises) and the body drag just fitted. ``d_z, k_inflow >= 0``
    are fitted on it by robust least squares (scipy, soft L1); the 95 % intervals come from the
    Jacobian at the solution. Needs the mass (the induced velocity depends on the thrust in N) and
    both hover and forward flight; returns the fit's keys for the drag dict (``d_z``,
    ``k_inflow``, each with ``_std`` and ``_ci``, ``inflow_samples``, ``inflow_residual_scale``)
    or None.
    """
    from dataclasses import replace

    from scipy.optimize import least_squares

    from ..aero.model import EstimatorAeroModel
    from ..rotations import quat_to_rotmat

    if m_norm:
        warnings.append("axial drag and translational lift: not identified without the mass (momentum "
                        "theory needs the thrust in N); give --mass")
        return None
    finite = np.all(np.isfinite(log.v_W), axis=1) & np.all(np.isfinite(log.q_WB), axis=1)
    air, _ = _airborne(log)
    with np.errstate(over="ignore", invalid="ignore"):
        s2 = np.sum(np.square(log.omega), axis=1)
    use = air & finite & np.isfinite(s2) & np.isfinite(acc[:, 2])
    idx = np.flatnonzero(use)
    if len(idx) > INFLOW_FIT_ROWS:
        idx = idx[np.linspace(0, len(idx) - 1, INFLOW_FIT_ROWS).astype(int)]
    R = quat_to_rotmat(log.q_WB[idx])
    v_B = np.einsum("nji,nj->ni", R, log.v_W[idx])
    vh = np.linalg.norm(v_B[:, :2], axis=1)
    if (vh > v_fwd_min).sum() < 20 or (vh <= v_fwd_min).sum() < 20:
        warnings.append("axial drag and translational lift: the flight needs both hover and forward flight; "
                        "not identified")
        return None
    d_xy, cd_area = _drag_terms(drag, rho)
    model = EstimatorAeroModel(
        vehicle=vehicle.name, rho=rho, k_f=vehicle.k_f, rotor_area=vehicle.rotor_area,
        rotor_positions=vehicle.r_B, d_xy=d_xy, d_z=0.0, cd_area=cd_area, k_inflow=0.0, eta=1.0, p_idle=0.0)
    om = np.abs(log.omega[idx])
    y = vehicle.mass * acc[idx, 2] + vehicle.k_f * s2[idx]
    # each parameter in units of its natural size, so that the fit works near 1: d_z against the
    # in-plane rotor drag, k_inflow against k_f·ϖ_h/v_h0 (its size when the inflow term matters)
    w_h = float(np.median(np.sqrt(s2[idx] / vehicle.n_rotors)))
    v_h0 = math.sqrt(vehicle.k_f * w_h**2 / (2.0 * rho * vehicle.rotor_area))
    units = np.array([d_xy if d_xy > 0 else vehicle.k_f * w_h / 10.0, vehicle.k_f * w_h / max(v_h0, 1e-9)])

    def res(x):
        m = replace(model, d_z=float(x[0] * units[0]))
        return m._evaluate(om, v_B, k_inflow=float(x[1] * units[1]))["force_B"][:, 2] - y

    r0 = res([0.0, 0.0])
    scale = 1.4826 * float(np.median(np.abs(r0 - np.median(r0)))) or 1e-6
    sol = least_squares(res, [0.5, 0.1], bounds=([0.0, 0.0], [100.0, 10.0]), loss="soft_l1", f_scale=scale,
                        method="trf")
    r = sol.fun
    scale = 1.4826 * float(np.median(np.abs(r - np.median(r)))) or scale
    try:
        cov = scale**2 * np.linalg.inv(sol.jac.T @ sol.jac)
    except np.linalg.LinAlgError:
        cov = np.full((2, 2), np.inf)
    out = {"inflow_samples": int(len(idx)), "inflow_residual_scale": scale,
           "residual_z_N": _binned_rms(vh, r)}
    for j, key in enumerate(("d_z", "k_inflow")):
        val = float(sol.x[j] * units[j])
        std = float(math.sqrt(max(cov[j, j], 0.0)) * units[j])
        out[key], out[f"{key}_std"], out[f"{key}_ci"] = val, std, 1.96 * std
        if not (val > 0 and 1.96 * std < EXCITATION_REL_CI * val):
            warnings.append(f"{key}: not excited by the flight (95 % interval ±{1.96 * std:.3g} for "
                            f"{val:.3g}); largest horizontal speed {float(vh.max()):.1f} m/s")
    return out


def _binned_rms(speed: np.ndarray, r: np.ndarray, width: float = 1.0, min_samples: int = 5) -> float:
    """The model's steady error: RMS over ``width``-wide speed bins of the residuals' medians
    (``r`` (N,) or (N, k): the norm of the per-column medians), bins of at least ``min_samples``."""
    r = np.asarray(r, dtype=float).reshape(len(speed), -1)
    meds = []
    for lo in np.arange(0.0, float(np.nanmax(speed)) + width, width):
        s = (speed >= lo) & (speed < lo + width)
        if s.sum() >= min_samples:
            meds.append(float(np.linalg.norm(np.median(r[s], axis=0))))
    return float(np.sqrt(np.mean(np.square(meds)))) if meds else 0.0


def _speed_report(report: dict, vh, a_xy, pred_xy, width: float = 1.0) -> None:
    """Binned medians of the horizontal residuals against horizontal speed (the fit report)."""
    if len(vh) == 0:
        return
    r = a_xy - pred_xy
    edges = np.arange(0.0, float(np.nanmax(vh)) + width, width)
    rows = []
    for lo in edges:
        s = (vh >= lo) & (vh < lo + width)
        if s.sum() >= 5:
            rows.append({"speed_m_s": float(np.median(vh[s])), "samples": int(s.sum()),
                         "median_residual_x": float(np.median(r[s, 0])),
                         "median_residual_y": float(np.median(r[s, 1])),
                         "mad_residual": float(1.4826 * np.median(np.abs(r[s] - np.median(r[s], axis=0))))})
    report["residuals_vs_speed"] = rows
    report["_raw"] = (np.asarray(vh), np.asarray(r))


def fit_figure(result: IdentificationResult, path) -> Path:
    """The fit report as a PNG: residuals against horizontal speed, and the thrust curve (atomic)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    ax = axes[0]
    raw = result.report.get("_raw")
    if raw is not None and len(raw[0]):
        vh, r = raw
        step = max(1, len(vh) // 5000)
        ax.plot(vh[::step], r[::step, 0], ".", ms=2, alpha=0.3, label="x residual")
        ax.plot(vh[::step], r[::step, 1], ".", ms=2, alpha=0.3, label="y residual")
        rows = result.report.get("residuals_vs_speed") or []
        if rows:
            sp = [q["speed_m_s"] for q in rows]
            ax.plot(sp, [q["median_residual_x"] for q in rows], "o-", label="median x")
            ax.plot(sp, [q["median_residual_y"] for q in rows], "s-", label="median y")
        ax.legend(fontsize=8)
    ax.set_xlabel("horizontal speed (m/s)")
    ax.set_ylabel("specific-force residual (m/s²)")
    ax.set_title("drag fit residuals" if result.drag else "horizontal specific force (no drag fit)")
    ax = axes[1]
    if result.thrust_curve is not None:
        tc = result.thrust_curve
        x = np.linspace(0, 1, 101)
        ax.plot(x, relative_thrust(x, tc["curve"]), label="rel(x)")
        ax.axvspan(*tc["x_range"], alpha=0.15, label="flown range")
        ax.set_xlabel(f"normalised command x ({tc['input']})")
        ax.set_ylabel("relative thrust")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, f"c = k_f/m = {result.c:.4g} ± {1.96 * result.c_std:.2g}\n"
                f"hover residual {result.residual_rms:.3g} m/s²", ha="center", va="center",
                transform=ax.transAxes)
        ax.set_axis_off()
    ax.set_title("thrust model")
    fig.tight_layout()
    from ..atomic import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)
    return path


# ----------------------------------------------------------------------
# TOML vehicle files


def _toml_str(s: str) -> str:
    out = ['"']
    for ch in s:
        o = ord(ch)
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif o < 0x20 or o == 0x7F:
            out.append({"\n": "\\n", "\t": "\\t", "\r": "\\r"}.get(ch, f"\\u{o:04X}"))
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_value(v) -> str:
    if isinstance(v, bool | np.bool_):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        v = float(v)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, list | tuple | np.ndarray):
        return "[" + ", ".join(_toml_value(x) for x in v if x is not None) + "]"
    raise ParameterError("vehicle file", f"cannot write a value of type {type(v).__name__}")


def _toml_key(k: str) -> str:
    return k if k and all(c.isalnum() or c in "-_" for c in k) else _toml_str(k)


def _toml_table(d: dict, prefix: str) -> list[str]:
    lines, sub = [], []
    for k, v in d.items():
        if v is None:
            continue
        if isinstance(v, dict):
            sub.append((k, v))
        else:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    for k, v in sub:
        name = f"{prefix}.{_toml_key(k)}" if prefix else _toml_key(k)
        lines += ["", f"[{name}]"] + _toml_table(v, name)
    return lines


def _drag_terms(drag: dict, rho: float) -> tuple[float, float]:
    """The estimator model's ``(d_xy, cd_area)`` from the fit's ``d_x``, ``d_y`` and ``k_body``: the mean
    rotor drag of the two axes, ``C_D·A = 2·k_body/rho`` (each clipped at 0)."""
    return max(0.5 * (drag["d_x"] + drag["d_y"]), 0.0), 2.0 * max(drag["k_body"], 0.0) / rho


def aero_table(result: IdentificationResult, rho: float = 1.225) -> dict | None:
    """The ``[aero]`` table of an identification: rotor and body drag as the estimator's model reads them.

    ``d_xy`` is the mean of ``d_x`` and ``d_y`` (rotor drag per rotor speed and airspeed), ``cd_area``
    ``= 2·k_body/rho``, ``d_z`` (axial rotor drag) and ``k_inflow`` (thrust change with inflow:
    translational lift) where identified, else 0; the power terms are not identified (power
    unused). None when the drag was not identified.
    """
    d = result.drag
    if d is None:
        return None
    d_xy, cd_area = _drag_terms(d, rho)
    return {"rho": float(rho), "d_xy": float(d_xy),
            "d_xy_ci": 0.5 * float(math.hypot(d["d_x_ci"], d["d_y_ci"])),
            "d_z": float(d.get("d_z", 0.0)), "d_z_ci": float(d.get("d_z_ci", 0.0)),
            "cd_area": cd_area, "cd_area_ci": 2.0 * float(d["k_body_ci"]) / rho,
            "k_inflow": float(d.get("k_inflow", 0.0)), "k_inflow_ci": float(d.get("k_inflow_ci", 0.0)),
            "eta": 1.0, "p_idle": 0.0, "power_identified": False,
            # the model's steady error along body x, y, z (N, 1-sigma), which the contact test adds
            # to its variance
            "residual_force_N": [float(d.get("residual_xy_N", 0.0))] * 2
                                + [float(d.get("residual_z_N", 0.0))],
            # ... and in the plane, relative to the force (the wind filter's relative model error)
            **({"relative_residual_force": float(d["relative_residual_xy"])}
               if math.isfinite(d.get("relative_residual_xy", math.inf)) else {}),
            "source": "identified from calm-air flight (airspeed = ground velocity)"}


def write_vehicle_file(vehicle: VehicleParams, path, identification=None, *, actuator=None,
                       aero: dict | None = None) -> Path:
    """Write ``vehicle`` as a TOML file (atomic: temporary file, then ``os.replace``).

    The vehicle's fields (:meth:`VehicleParams.to_dict`, SI units, body FRD)
    are top-level keys; ``actuator`` (an :class:`ActuatorModel`) goes to an ``[actuator]`` table,
    ``aero`` (:func:`aero_table`) to ``[aero]``, and ``identification`` (an
    :class:`IdentificationResult` or a dict) to an ``[identification]`` table that
    :func:`read_vehicle_file` returns separately. An :class:`IdentificationResult` supplies its
    own actuator model and aerodynamic table unless they are given. See docs/vehicle-file.md.
    """
    path = Path(path)
    if isinstance(identification, IdentificationResult):
        if actuator is None:
            actuator = identification.actuator
        if aero is None:
            aero = aero_table(identification)
        identification = identification.to_dict()
    lines = [
        "# aerowrench vehicle file (TOML). SI units; body frame FRD (x forward, y right, z down),",
        "# rotor thrust T_i = k_f*omega_i^2 along -z_B; rotor_spin +1 = counter-clockwise seen",
        "# from above (reaction torque about +z_B).",
    ]
    if MASS_NORMALISED_TAG in vehicle.name:
        lines.append("# MASS-NORMALISED: mass = 1, forces and torques per unit mass (N/kg).")
    lines += _toml_table(vehicle.to_dict(), "")
    if actuator is not None:
        lines += ["", "# how the log's actuator signals become thrust (docs/vehicle-file.md)", "[actuator]"]
        lines += _toml_table(actuator.to_dict(), "actuator")
    if aero:
        lines += ["", "# the estimator's aerodynamic model (rotor and body drag)", "[aero]"]
        lines += _toml_table(dict(aero), "aero")
    if identification:
        lines += ["", "[identification]"] + _toml_table(dict(identification), "identification")
    text = "\n".join(lines) + "\n"
    # check that what we wrote reads back as the same vehicle before replacing the file
    back = VehicleParams.from_dict({k: v for k, v in tomllib.loads(text).items()
                                    if k not in _TABLES})
    if back != vehicle:
        raise ParameterError("vehicle file", "internal error: TOML round trip mismatch")

    def write(tmp):
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)

    atomic_write_bytes(path, write)
    return path


_TABLES = ("identification", "actuator", "aero")


@dataclass(frozen=True)
class VehicleFile:
    """Everything a vehicle file holds: the vehicle, its actuator model, its aerodynamic table."""

    vehicle: VehicleParams
    actuator: ActuatorModel | None = None
    aero: dict | None = None
    identification: dict = field(default_factory=dict)

    def aero_model(self):
        """The ``[aero]`` table as the estimator's :class:`~aerowrench.aero.model.EstimatorAeroModel`."""
        if not self.aero:
            return None
        from ..aero.model import EstimatorAeroModel

        a = self.aero
        need = ("rho", "d_xy", "d_z", "cd_area", "k_inflow", "eta", "p_idle")
        report = {"source": str(a.get("source", ""))}
        if "residual_force_N" in a:
            r = a["residual_force_N"]
            ok = (isinstance(r, list) and len(r) == 3
                  and all(isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
                          and x >= 0 for x in r))
            if not ok:
                raise ParameterError("aero.residual_force_N", "must be 3 finite numbers >= 0 (N, body x, y, "
                                     f"z), got {r!r}")
            report["residual_force_N"] = [float(x) for x in r]
        if "relative_residual_force" in a:
            r = a["relative_residual_force"]
            if isinstance(r, bool) or not isinstance(r, int | float) or not (math.isfinite(r) and r >= 0):
                raise ParameterError("aero.relative_residual_force",
                                     f"must be a finite number >= 0, got {r!r}")
            report["relative_residual_force"] = float(r)
        miss = [k for k in need if k not in a]
        if miss:
            raise ParameterError("aero", f"missing {', '.join(miss)}")
        return EstimatorAeroModel(
            vehicle=self.vehicle.name, k_f=self.vehicle.k_f, rotor_area=self.vehicle.rotor_area,
            rotor_positions=self.vehicle.r_B, report=report,
            **{k: float(a[k]) for k in need})


def read_vehicle_bundle(path) -> VehicleFile:
    """Read a vehicle file with its ``[actuator]`` and ``[aero]`` tables (validated, errors name the file)."""
    path = Path(path)
    d = read_vehicle_toml(path)  # size, encoding, syntax and nesting checked, errors name the file
    ident = d.pop("identification", {})
    act = d.pop("actuator", None)
    aero = d.pop("aero", None)
    if "vehicle" in d and isinstance(d["vehicle"], dict):
        d = d["vehicle"]
    try:
        vehicle = VehicleParams.from_dict(d)
    except ParameterError as e:
        raise ParameterError(f"{path}: {e.field}", e.reason) from None
    model = None
    if act is not None:
        if not isinstance(act, dict):
            raise ParameterError(f"{path}: actuator", "must be a table")
        try:
            model = ActuatorModel.from_dict(act)
        except ParameterError as e:
            raise ParameterError(f"{path}: {e.field}", e.reason) from None
        except (TypeError, ValueError) as e:  # a value of the wrong type (a table for a number)
            raise ParameterError(f"{path}: actuator", f"malformed value: {e}") from None
        if model.trim is not None and len(model.trim) != vehicle.n_rotors:
            raise ParameterError(f"{path}: actuator.trim", f"has {len(model.trim)} factors for "
                                 f"{vehicle.n_rotors} rotors")
    if aero is not None and not isinstance(aero, dict):
        raise ParameterError(f"{path}: aero", "must be a table")
    out = VehicleFile(vehicle, model, aero, ident)
    if aero:
        try:
            out.aero_model()
        except (ParameterError, TypeError, ValueError) as e:
            raise ParameterError(f"{path}: aero", str(e)) from None
    return out


def read_vehicle_file(path, *, with_identification: bool = False):
    """Read a TOML vehicle file written by :func:`write_vehicle_file` (or by hand).

    Vehicle fields may be top-level keys or a ``[vehicle]`` table; the ``[actuator]`` and
    ``[aero]`` tables are validated and read by :func:`read_vehicle_bundle`.

    Returns
    -------
    VehicleParams, or (VehicleParams, dict) with ``with_identification=True``.

    Raises
    ------
    ParameterError
        Unreadable file, invalid TOML, or invalid/unknown vehicle fields (named).
    """
    b = read_vehicle_bundle(path)
    return (b.vehicle, b.identification) if with_identification else b.vehicle
