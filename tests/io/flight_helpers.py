"""Synthetic real-log flights with a known actuator model (tests/io).

A level quadrotor (attitude identity, NED/FRD) whose total thrust follows a prescribed profile
``T(t) = m g (1 + a1 sin(2π f1 t) + a2 sin(2π f2 t))`` between hover phases; the rotor command is
the inverse of the actuator model (curve, lag, battery voltage), so the command -> thrust chain is
exactly the one identified. The vertical velocity and position integrate ``g - T/m`` (trapezoid).
"""

from __future__ import annotations

import numpy as np

from aerowrench.io import MeasurementLog
from aerowrench.vehicle import LARGE

G = 9.81
CURVE = (-0.02, 0.35, 0.67)  # rel(x), sums to 1, increasing on [0, 1]
TAU = 0.03
PER_ROTOR_MAX = 7.6  # T_max / m per rotor (m/s²)


def _inverse_curve(rel, curve=CURVE):
    c0, c1, c2 = curve
    return (-c1 + np.sqrt(c1 * c1 - 4 * c2 * (c0 - rel))) / (2 * c2)


def pwm_flight(*, dt=0.01, duration=40.0, seed=0, curve=CURVE, tau=TAU, battery=True, acc=True,
               noise=0.05, excite=(0.5, 0.15)):
    """(MeasurementLog with pwm/battery actuators, truth dict). Hover 0-8 s and after 30 s."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, dt)
    n = len(t)
    win = ((t > 8) & (t < 30)).astype(float)
    win = np.convolve(win, np.ones(51) / 51, mode="same")  # soft edges
    frac = 1 + win * (excite[0] * np.sin(2 * np.pi * 0.25 * t) + excite[1] * np.sin(2 * np.pi * 1.3 * t))
    a_thrust = G * frac  # total thrust per unit mass (m/s²)
    rel = a_thrust / (4 * PER_ROTOR_MAX)
    x_lag = _inverse_curve(rel, curve)
    # command whose first-order lag is x_lag (exact inverse of the discrete lag used by the model)
    alpha = 1 - np.exp(-dt / tau) if tau > 0 else 1.0
    x_eff = np.empty(n)
    x_eff[:-1] = x_lag[:-1] + (x_lag[1:] - x_lag[:-1]) / alpha
    x_eff[-1] = x_lag[-1]
    V = np.linspace(16.4, 15.2, n) if battery else np.full(n, 16.0)
    v_ref = float(np.median(V[(t > 0.5)]))
    x_cmd = x_eff * v_ref / V if battery else x_eff
    pwm = 1000.0 + 1000.0 * x_cmd
    az = G - a_thrust  # NED vertical acceleration
    vz = np.concatenate([[0.0], np.cumsum(0.5 * (az[1:] + az[:-1]) * dt)])
    pz = np.concatenate([[0.0], np.cumsum(0.5 * (vz[1:] + vz[:-1]) * dt)]) - 5.0
    acc_B = np.zeros((n, 3))
    acc_B[:, 2] = -a_thrust
    acc_B += rng.normal(0, noise, size=(n, 3))
    v_W = np.zeros((n, 3))
    v_W[:, 2] = vz
    p_W = np.zeros((n, 3))
    p_W[:, 2] = pz
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    gyro = rng.normal(0, 0.002, size=(n, 3))
    acts = {"pwm": np.repeat(pwm[:, None], 4, axis=1)}
    if battery:
        acts["battery_v"] = V
    log = MeasurementLog(t, acc_B if acc else np.full((n, 3), np.nan), gyro, None, p_W, v_W, q,
                         meta={"source": "synthetic-pwm", "has_accelerometer": acc}, actuators=acts)
    truth = {"curve": curve, "tau": tau, "v_ref": v_ref, "thrust_per_mass": a_thrust,
             "per_rotor_max": PER_ROTOR_MAX, "x_lag": x_lag}
    return log, truth


def to_frame_declared(log: MeasurementLog, frame: str = "ned-frd", quat_order: str = "wxyz"):
    """The log as a table in the given convention (the inverse of the reader's conversion)."""
    df = log.to_frame()
    if frame == "enu-flu":
        for b in ("meas_p_W", "meas_v_W"):
            x, y, z = (df[f"{b}_{c}"].to_numpy().copy() for c in "xyz")
            df[f"{b}_x"], df[f"{b}_y"], df[f"{b}_z"] = y, x, -z
        for b in ("meas_acc_B", "meas_gyro_B"):
            if f"{b}_y" in df:
                df[f"{b}_y"], df[f"{b}_z"] = -df[f"{b}_y"], -df[f"{b}_z"]
        from aerowrench.rotations import quat_to_rotmat, rotmat_to_quat

        T_EN = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
        T_FLU = np.diag([1.0, -1.0, -1.0])
        q = df[[f"meas_q_WB_{c}" for c in "wxyz"]].to_numpy()
        R = T_EN.T @ quat_to_rotmat(q) @ T_FLU.T
        q2 = rotmat_to_quat(R)
        for j, c in enumerate("wxyz"):
            df[f"meas_q_WB_{c}"] = q2[:, j]
    if quat_order == "xyzw":  # positional columns, w last
        cols = [f"meas_q_WB_{c}" for c in "wxyz"]
        q = df[cols].to_numpy()
        df = df.drop(columns=cols)
        for i, j in enumerate((1, 2, 3, 0)):
            df[f"meas_q_WB_{i}"] = q[:, j]
    return df


def hover_vehicle():
    """LARGE's geometry with omega_max set so that k_f·omega_max² = PER_ROTOR_MAX·m."""
    return LARGE
