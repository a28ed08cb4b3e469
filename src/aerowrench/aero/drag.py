"""Rotor drag (blade flapping + induced drag, lumped) and parasitic body drag.

Conventions (SPEC §1, §5): SI units; body frame ``B`` is FRD (thrust along
``-z_B``), world frame ``W`` is NED. Airspeed ``v_r = v - w_wind`` (the
vehicle's velocity relative to the air). Everything broadcasts over leading
axes: a 3-vector is ``(..., 3)``, per-rotor data ``(..., n)`` / ``(..., n, 3)``.

Rotor drag (SPEC §5, seed eq. 14 corrected): each rotor spinning at ``w_i``
whose hub moves through the air at ``v_hub_i`` feels

    f_i = -w_i A_d v_hub_i,      A_d = diag(d_x, d_y, d_z)   [N/((m/s)(rad/s))]

(blade flapping tilts the thrust vector against the in-plane airspeed and the
advancing blade's induced/profile drag adds an H-force; both are, to first
order, proportional to rotor speed times in-plane airspeed; Mahony, Kumar &
Corke, IEEE RAM 2012; Martin & Salaun, ICRA 2010). Summed with the body's own
airspeed at every hub, ``f = -(sum_i w_i) A_d v_r_B``, the lumped form. Applied at
the hubs it also produces a torque about the centre of mass.

Parasitic drag of the fuselage: ``f = -1/2 rho C_D A |v_r| v_r``.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "D_XY_ROTOR_DEFAULT",
    "D_Z_ROTOR_DEFAULT",
    "A_D_DEFAULT",
    "CD_AREA_BODY_DEFAULT",
    "rotor_drag_B",
    "rotor_hub_velocity_B",
    "rotor_drag_per_rotor_B",
    "rotor_drag_wrench_B",
    "body_drag_W",
]

# --------------------------------------------------------------------------- coefficients
#: In-plane rotor drag coefficient per rotor, N/((m/s)(rad/s)), for a ~0.5-0.7 kg quadrotor
#: with R = 0.10 m rotors. Source: RotorS (ETH Zurich, Furrer et al. 2016), Hummingbird model
#: (0.68 kg, R = 0.1 m, rotors_description/urdf/hummingbird.xacro):
#: ``rotor_drag_coefficient = 8.06428e-05``, applied exactly as here, per rotor, to the
#: in-plane hub airspeed (PX4's SITL Iris uses the same value). Cross-checks: (i) a
#: blade-element estimate for the R = 0.1 m, sigma = 0.1 rotor of
#: :mod:`aerowrench.aero.rotor` (flapping tilt ~ 2 mu (4 theta/3 - lambda) plus H-force)
#: gives ~5e-5; (ii) at hover (4 x 469 rad/s) it gives 0.15 N/(m/s), i.e. 0.30 1/s
#: per unit mass for 0.5 kg, the order of the mass-normalised lumped drag identified in
#: flight on quadrotors of this size (~0.3-0.5 1/s).
D_XY_ROTOR_DEFAULT = 8.06428e-5
#: Axial rotor drag coefficient, N/((m/s)(rad/s)). Zero: the axial inflow effect is modelled
#: physically by :func:`aerowrench.aero.rotor.thrust_with_inflow` (momentum theory), so a
#: lumped d_z would count it twice (RotorS also applies rotor drag in-plane only). If the
#: plant uses a constant ``T = k_f w^2`` thrust instead, d_z ~ 2e-4 reproduces that model's
#: hover heave damping (dT/dV_c = -k_inflow w / (2 (1 + g)), loop gain g ~ 0.4).
D_Z_ROTOR_DEFAULT = 0.0
#: ``(d_x, d_y, d_z)``, N/((m/s)(rad/s)), the diagonal of A_d (read-only).
A_D_DEFAULT = np.array([D_XY_ROTOR_DEFAULT, D_XY_ROTOR_DEFAULT, D_Z_ROTOR_DEFAULT])
A_D_DEFAULT.setflags(write=False)
#: Body (fuselage) drag area C_D A_ref, m^2: central hub, electronics and battery of a
#: Hummingbird-class vehicle present ~0.10 m x 0.10 m frontal area (RotorS body_width 0.1 m,
#: body_height 0.12 m) with C_D ~ 1 for a bluff body -> ~0.01 m^2. At 10 m/s this gives
#: 0.6 N, against 1.5 N of rotor drag: rotor drag dominates at low speed (SPEC §5).
CD_AREA_BODY_DEFAULT = 0.01


def _drag_diag(A_d: np.ndarray) -> np.ndarray:
    A_d = np.asarray(A_d, dtype=float)
    if A_d.shape[-1:] != (3,):
        raise ValueError(f"A_d: must be the diagonal (d_x, d_y, d_z), shape (..., 3), got {A_d.shape}")
    if np.any(A_d < 0.0):
        raise ValueError("A_d: drag coefficients must be >= 0 (drag must dissipate energy)")
    return A_d


def rotor_drag_B(omega: np.ndarray, v_r_B: np.ndarray, A_d: np.ndarray = A_D_DEFAULT) -> np.ndarray:
    """Lumped rotor drag ``f_drag_B = -(sum_i |w_i|) A_d v_r_B`` (SPEC §5, seed eq. 14 corrected).

    Parameters
    ----------
    omega : array, shape (..., n), rad/s
        Rotor speeds (the sign, i.e. spin direction, is ignored).
    v_r_B : array, shape (..., 3), m/s, body FRD
        Airspeed of the centre of mass, ``R_WB^T (v_W - w_wind_W)``.
    A_d : array, shape (..., 3), N/((m/s)(rad/s)), default :data:`A_D_DEFAULT`
        Diagonal ``(d_x, d_y, d_z)`` of the drag matrix, ``>= 0``.

    Returns
    -------
    ndarray, shape (..., 3), N, body FRD
        Acts at the centre of mass in this lumped form; see
        :func:`rotor_drag_wrench_B` for the hub-applied version with its torque.
    """
    A_d = _drag_diag(A_d)
    w_sum = np.sum(np.abs(np.asarray(omega, dtype=float)), axis=-1)
    return -w_sum[..., None] * A_d * np.asarray(v_r_B, dtype=float)


def rotor_hub_velocity_B(v_r_B: np.ndarray, w_B: np.ndarray, r_hubs_B: np.ndarray) -> np.ndarray:
    """Airspeed of each rotor hub, ``v_hub_i = v_r_B + w_B x r_i``.

    Parameters
    ----------
    v_r_B : array, shape (..., 3), m/s, body FRD
        Airspeed of the centre of mass.
    w_B : array, shape (..., 3), rad/s, body FRD
        Body rates.
    r_hubs_B : array, shape (n, 3) or (..., n, 3), m, body FRD
        Hub positions relative to the centre of mass.

    Returns
    -------
    ndarray, shape (..., n, 3), m/s, body FRD
    """
    v_r_B = np.asarray(v_r_B, dtype=float)
    w_B = np.asarray(w_B, dtype=float)
    r = np.asarray(r_hubs_B, dtype=float)
    return v_r_B[..., None, :] + np.cross(w_B[..., None, :], r)


def rotor_drag_per_rotor_B(
    omega: np.ndarray, v_hub_B: np.ndarray, A_d: np.ndarray = A_D_DEFAULT
) -> np.ndarray:
    """Each rotor's drag share ``f_i = -|w_i| A_d v_hub_i``, acting at its hub.

    Parameters
    ----------
    omega : array, shape (..., n), rad/s
        Rotor speeds (sign ignored).
    v_hub_B : array, shape (..., n, 3), m/s, body FRD
        Hub airspeeds (:func:`rotor_hub_velocity_B`).
    A_d : array, shape (3,) or (..., n, 3), N/((m/s)(rad/s)), default :data:`A_D_DEFAULT`
        Diagonal drag coefficients, common or per rotor, ``>= 0``.

    Returns
    -------
    ndarray, shape (..., n, 3), N, body FRD
    """
    A_d = _drag_diag(A_d)
    w = np.abs(np.asarray(omega, dtype=float))
    return -w[..., None] * A_d * np.asarray(v_hub_B, dtype=float)


def rotor_drag_wrench_B(
    omega: np.ndarray,
    v_r_B: np.ndarray,
    w_B: np.ndarray,
    r_hubs_B: np.ndarray,
    A_d: np.ndarray = A_D_DEFAULT,
) -> tuple[np.ndarray, np.ndarray]:
    """Rotor drag applied at the hubs: total force and torque about the centre of mass.

    ``f_B = sum_i f_i``, ``m_B = sum_i r_i x f_i`` with ``f_i = -|w_i| A_d (v_r_B + w_B x r_i)``.
    With ``w_B = 0`` the force equals the lumped :func:`rotor_drag_B`. The wrench is
    dissipative: ``f_B . v_r_B + m_B . w_B = sum_i f_i . v_hub_i <= 0``.

    Parameters
    ----------
    omega : array, shape (..., n), rad/s
        Rotor speeds (sign ignored).
    v_r_B : array, shape (..., 3), m/s, body FRD
        Airspeed of the centre of mass.
    w_B : array, shape (..., 3), rad/s, body FRD
        Body rates.
    r_hubs_B : array, shape (n, 3) or (..., n, 3), m, body FRD
        Hub positions relative to the centre of mass (hubs above the CoM have z < 0).
    A_d : array, shape (3,) or (..., n, 3), N/((m/s)(rad/s)), default :data:`A_D_DEFAULT`

    Returns
    -------
    f_B : ndarray, shape (..., 3), N, body FRD
    m_B : ndarray, shape (..., 3), N m, body FRD, about the centre of mass
    """
    r = np.asarray(r_hubs_B, dtype=float)
    f_i = rotor_drag_per_rotor_B(omega, rotor_hub_velocity_B(v_r_B, w_B, r), A_d)
    return f_i.sum(axis=-2), np.cross(r, f_i).sum(axis=-2)


def body_drag_W(
    v_r_W: np.ndarray,
    rho: float | np.ndarray = 1.225,
    cd_area: float | np.ndarray = CD_AREA_BODY_DEFAULT,
) -> np.ndarray:
    """Parasitic (fuselage) drag ``f = -1/2 rho C_D A |v_r| v_r``, opposite the airspeed.

    The formula is frame-independent (isotropic); it is named for the world frame
    in which the plant applies it.

    Parameters
    ----------
    v_r_W : array, shape (..., 3), m/s, world NED
        Airspeed ``v_W - w_wind_W``.
    rho : float or array broadcastable to (...), kg/m^3, default 1.225
        Air density, ``> 0``.
    cd_area : float or array broadcastable to (...), m^2, default :data:`CD_AREA_BODY_DEFAULT`
        Drag area ``C_D A_ref``, ``>= 0``.

    Returns
    -------
    ndarray, shape (..., 3), N, world NED
    """
    v = np.asarray(v_r_W, dtype=float)
    rho = np.asarray(rho, dtype=float)
    cd_area = np.asarray(cd_area, dtype=float)
    if np.any(rho <= 0.0):
        raise ValueError("rho: must be > 0")
    if np.any(cd_area < 0.0):
        raise ValueError("cd_area: must be >= 0")
    speed = np.linalg.norm(v, axis=-1, keepdims=True)
    return -0.5 * rho[..., None] * cd_area[..., None] * speed * v
