"""Per-rotor momentum theory (Leishman), thrust with inflow, electrical power.

Conventions (SPEC §1, §5): SI units; body frame ``B`` is FRD, thrust along
``-z_B``. Each rotor ``k`` has a propeller frame ``P_k`` whose z axis is the
rotor axis with thrust along ``-z_P`` (for a rotor mounted flat on the body,
``R_BP = I`` and ``P`` is parallel to ``B``). All functions broadcast over
leading axes, so one call handles ``(batch..., n_rotors)``.

Freestream. ``v_inf_P`` is the velocity of the rotor hub **relative to the air**,
in ``P`` (SPEC §5): ``v_inf_P = R_BP^T (R_WB^T v_r_W + w_B x r_k)``. From it

* ``V_c = -v_inf_P[..., 2]``: axial (climb) speed, positive when the rotor moves
  along its thrust direction, i.e. the air comes at the disk from "above"
  (the side the thrust points to). The seed paper's ``v_z`` is ``-V_c``.
* ``V_xy = |v_inf_P[..., :2]|``: in-plane (edgewise) speed.

Momentum theory (Leishman, *Principles of Helicopter Aerodynamics*, 2nd ed.,
2006, §2.3-2.14; Glauert's forward-flight formula):

    v_h = sqrt(T / (2 rho A))                       hover induced velocity
    v_i = v_h^2 / sqrt(V_xy^2 + (V_c + v_i)^2)      induced velocity
    P_a = T (v_i + V_c),  P_h = T v_h               ideal (induced + climb) power

(the seed paper's ``v_h = T/sqrt(2 rho A)`` has the wrong units, SPEC §9).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "RHO_SEA_LEVEL",
    "ROTOR_RADIUS_DEFAULT",
    "ROTOR_AREA_DEFAULT",
    "K_F_DEFAULT",
    "SOLIDITY_DEFAULT",
    "LIFT_SLOPE_DEFAULT",
    "K_INFLOW_DEFAULT",
    "hover_induced_velocity",
    "hover_power",
    "rotor_freestream_P",
    "axial_and_inplane_speed",
    "solve_induced_velocity",
    "induced_velocity",
    "ideal_power",
    "inflow_thrust_gain",
    "thrust_with_inflow",
    "MotorPowerModel",
]

# --------------------------------------------------------------------------- defaults
#: ISA sea-level air density, kg/m^3.
RHO_SEA_LEVEL = 1.225
#: Rotor radius of the 0.5 kg Hummingbird-class preset, m (SPEC §2: 0.10 m; 8-inch props).
ROTOR_RADIUS_DEFAULT = 0.10
#: Rotor disk area pi R^2, m^2.
ROTOR_AREA_DEFAULT = math.pi * ROTOR_RADIUS_DEFAULT**2
#: Thrust coefficient T = k_f w^2 in hover, N/(rad/s)^2 (SPEC §2, Hummingbird).
K_F_DEFAULT = 5.57e-6
#: Rotor solidity sigma = N_b c / (pi R): two blades, mean chord ~16 mm at R = 0.10 m
#: (typical 8x4.5 in propellers) -> 2 * 0.016 / (pi * 0.10) = 0.10.
SOLIDITY_DEFAULT = 0.10
#: Blade-section lift-curve slope, 1/rad: ~0.88 * 2 pi, thin-aerofoil slope reduced for
#: the low Reynolds numbers (~5e4) of small propellers.
LIFT_SLOPE_DEFAULT = 5.5


def inflow_thrust_gain(
    rho: float | np.ndarray,
    radius: float | np.ndarray,
    solidity: float | np.ndarray,
    lift_slope: float | np.ndarray,
) -> np.ndarray:
    """Blade-element sensitivity of thrust to axial inflow, ``k_lambda = rho A R sigma a / 4``.

    From blade-element theory with uniform inflow (Leishman 2006 §3.3, linearly
    twisted blades, hover and axial flight): ``C_T = (sigma a / 2)(theta_75/3 - lambda/2)``
    with inflow ratio ``lambda = (V_c + v_i)/(w R)`` and ``T = rho A (w R)^2 C_T``, so at a
    fixed rotor speed ``w``: ``dT / d(V_c + v_i) = -k_lambda w``.

    Parameters
    ----------
    rho : float or array, kg/m^3
        Air density.
    radius : float or array, m
        Rotor radius R.
    solidity : float or array, dimensionless
        Blade area over disk area, ``N_b c / (pi R)``.
    lift_slope : float or array, 1/rad
        Section lift-curve slope ``a = dC_l/d alpha``.

    Returns
    -------
    ndarray (broadcast of the inputs), N / ((m/s) (rad/s))
    """
    rho, radius, solidity, lift_slope = (
        np.asarray(x, dtype=float) for x in (rho, radius, solidity, lift_slope)
    )
    return rho * np.pi * radius**2 * radius * solidity * lift_slope / 4.0


#: Default ``k_lambda`` for the Hummingbird-class rotor, N/((m/s)(rad/s)) (about 5.3e-4).
#: Check: at hover (w = 469 rad/s, T = 1.23 N, v_h = 4.0 m/s) thrust falls to zero at a
#: climb speed V_c ~ v_h + T/(k_lambda w) ~ 8.9 m/s, an advance ratio J = V/(n D) ~ 0.6,
#: which is where measured thrust curves of P/D ~ 0.55 propellers cross zero.
K_INFLOW_DEFAULT = float(
    inflow_thrust_gain(RHO_SEA_LEVEL, ROTOR_RADIUS_DEFAULT, SOLIDITY_DEFAULT, LIFT_SLOPE_DEFAULT)
)


# --------------------------------------------------------------------------- checks


def _positive(x: float | np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(a)) or np.any(a <= 0.0):
        raise ValueError(f"{name}: must be finite and > 0")
    return a


def _nonneg(x: float | np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if np.any(a < 0.0):
        raise ValueError(f"{name}: must be >= 0")
    return a


# --------------------------------------------------------------------------- momentum theory


def hover_induced_velocity(
    thrust: float | np.ndarray, rho: float | np.ndarray, area: float | np.ndarray
) -> np.ndarray:
    """Hover induced velocity ``v_h = sqrt(T / (2 rho A))`` (Leishman 2006 §2.3).

    Parameters
    ----------
    thrust : float or array, shape (...), N
        Rotor thrust, ``>= 0``.
    rho : float or array broadcastable to (...), kg/m^3
        Air density, ``> 0``.
    area : float or array broadcastable to (...), m^2
        Rotor disk area ``pi R^2``, ``> 0``.

    Returns
    -------
    ndarray, shape (...), m/s
    """
    thrust = _nonneg(thrust, "thrust")
    rho = _positive(rho, "rho")
    area = _positive(area, "area")
    return np.sqrt(thrust / (2.0 * rho * area))


def hover_power(thrust: float | np.ndarray, rho: float | np.ndarray, area: float | np.ndarray) -> np.ndarray:
    """Ideal hover power ``P_h = T v_h = T^1.5 / sqrt(2 rho A)``.

    Parameters
    ----------
    thrust : float or array, shape (...), N, ``>= 0``
    rho : float or array, kg/m^3, ``> 0``
    area : float or array, m^2, ``> 0``

    Returns
    -------
    ndarray, shape (...), W
    """
    thrust = _nonneg(thrust, "thrust")
    return thrust * hover_induced_velocity(thrust, rho, area)


def rotor_freestream_P(
    v_r_W: np.ndarray,
    R_WB: np.ndarray,
    w_B: np.ndarray,
    r_rotors_B: np.ndarray,
    R_BP: np.ndarray | None = None,
) -> np.ndarray:
    """Freestream of each rotor in its propeller frame, ``R_BP^T (R_WB^T v_r_W + w_B x r_k)``.

    The result is each hub's velocity relative to the air (SPEC §5).

    Parameters
    ----------
    v_r_W : array, shape (..., 3), m/s, world NED
        Airspeed of the vehicle, ``v_W - w_wind_W``.
    R_WB : array, shape (..., 3, 3)
        Attitude (maps B coordinates to W).
    w_B : array, shape (..., 3), rad/s, body FRD
        Body rates.
    r_rotors_B : array, shape (n, 3) or (..., n, 3), m, body FRD
        Rotor hub positions relative to the centre of mass.
    R_BP : array, shape (n, 3, 3) or (..., n, 3, 3), optional
        Mounting of each rotor (maps P_k to B). ``None``: all rotors parallel to
        the body, thrust along ``-z_B`` (``R_BP = I``).

    Returns
    -------
    ndarray, shape (..., n, 3), m/s, propeller frames P_k
    """
    v_r_W = np.asarray(v_r_W, dtype=float)
    R_WB = np.asarray(R_WB, dtype=float)
    w_B = np.asarray(w_B, dtype=float)
    r = np.asarray(r_rotors_B, dtype=float)
    v_r_B = np.einsum("...ji,...j->...i", R_WB, v_r_W)
    v_hub_B = v_r_B[..., None, :] + np.cross(w_B[..., None, :], r)
    if R_BP is None:
        return v_hub_B
    return np.einsum("...ji,...j->...i", np.asarray(R_BP, dtype=float), v_hub_B)


def axial_and_inplane_speed(v_inf_P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split a propeller-frame freestream into axial and in-plane speeds.

    Parameters
    ----------
    v_inf_P : array, shape (..., 3), m/s, propeller frame P (thrust along -z_P)
        Hub velocity relative to the air.

    Returns
    -------
    V_c : ndarray, shape (...), m/s
        ``-v_inf_P[..., 2]``: positive in climb (rotor moving along its thrust).
    V_xy : ndarray, shape (...), m/s
        ``hypot(v_inf_P[..., 0], v_inf_P[..., 1])``, ``>= 0``.
    """
    v = np.asarray(v_inf_P, dtype=float)
    return -v[..., 2], np.hypot(v[..., 0], v[..., 1])


_WINDMILL_C = -1.7  # below -1.755 v_h some equations have three roots; see solve_induced_velocity


def solve_induced_velocity(
    v_h: float | np.ndarray,
    V_c: float | np.ndarray,
    V_xy: float | np.ndarray,
    *,
    max_iter: int = 100,
    rtol: float = 1e-14,
) -> np.ndarray:
    """Induced velocity from Glauert's equation ``v_i = v_h^2 / sqrt(V_xy^2 + (V_c + v_i)^2)``.

    Parameters
    ----------
    v_h : float or array, shape (...), m/s
        Hover induced velocity of the rotor's current thrust, ``>= 0``
        (:func:`hover_induced_velocity`).
    V_c : float or array, shape (...), m/s
        Axial speed, positive in climb (see module doc).
    V_xy : float or array, shape (...), m/s
        In-plane speed (its sign is ignored).
    max_iter : int, default 100
        Iteration cap (the loop stops earlier once every element has converged).
    rtol : float, default 1e-14
        Step tolerance on the normalised flow ``u = (V_c + v_i)/v_h``.

    Returns
    -------
    ndarray, shape (...), m/s, ``>= 0`` (zero where ``v_h == 0``).

    Notes
    -----
    Normalised by ``v_h`` (``c = V_c/v_h``, ``mu = V_xy/v_h``) and written for the
    normalised flow through the disk ``u = c + x`` (``x = v_i/v_h``), the equation
    is ``f(u) = u - c - 1/sqrt(mu^2 + u^2) = 0``: every root gives ``x > 0``.
    It has one root, except in steep, fast descent (``c < -1.755`` and
    ``mu^2 < c^2/8`` at least), where it has three. Branch choice:

    * **Normal working state / helicopter branch** (``u > 0``: air goes down through
      the disk): the root is bracketed in ``[max(c, 0), c + min(x_axial(c), 1/mu)]``
      and found by Newton's method safeguarded with bisection (so convergence is
      guaranteed). This covers hover, climb, forward flight and mild descent.
    * **Vortex-ring state** (roughly ``-2 v_h < V_c < 0`` at low ``V_xy``): momentum
      theory has no valid slipstream there. We return the same, unique, root,
      i.e. the helicopter branch continued smoothly into descent. Down to
      ``c ~ -1.5`` it stays within ~5 % of Leishman's empirical fit to measured
      axial-descent data (Leishman 2006 §2.14, divided by its induced-power
      factor 1.15: ``v_i/v_h ~ 1.7`` at ``c = -1``, ``~1.9`` at ``c = -1.5``); it
      ignores the large unsteadiness of the real flow.
    * **Windmill-brake state** (air goes up through the whole stream tube,
      ``V_c + 2 v_i < 0``): where the equation has three roots we return the
      smallest, which is the windmill-brake solution (in axial flight
      ``v_i = -V_c/2 - sqrt(V_c^2/4 - v_h^2)``, ``V_c <= -2 v_h``); it is found by
      Newton's method from ``u = c``, which converges monotonically because
      ``f`` is increasing and concave there. When the root is unique and
      ``u < 0`` (fast descent with enough edgewise speed), that root is itself the
      windmill-brake solution. Consequence: ``v_i`` jumps where the three roots
      appear (at ``V_c = -2 v_h`` in axial flight, from ``(1+sqrt 2) v_h`` to
      ``v_h``), a sharpened version of the steep drop measured through the
      turbulent-wake state. Ideal power ``T (v_i + V_c)`` is negative there: the
      rotor extracts energy from the air.

    Everything is vectorised (no Python loop over elements); the iteration
    loop stops as soon as all elements meet ``rtol``. The result satisfies the
    equation to ~1e-13 relative.
    """
    v_h = np.asarray(v_h, dtype=float)
    V_c = np.asarray(V_c, dtype=float)
    V_xy = np.asarray(V_xy, dtype=float)
    v_h, V_c, V_xy = np.broadcast_arrays(v_h, V_c, V_xy)
    if np.any(v_h < 0.0):
        raise ValueError("v_h: must be >= 0")
    pos = v_h > 0.0
    vh = np.where(pos, v_h, 1.0)
    c = np.where(pos, V_c / vh, 0.0)
    mu = np.where(pos, np.abs(V_xy) / vh, 0.0)
    mu2 = mu * mu

    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # Case A: f(0) >= 0 (all roots are at u <= 0; only with mu > 0 and -c*mu >= 1).
        case_a = (mu > 0.0) & (-c * mu >= 1.0)
        sq = np.sqrt(0.25 * c * c + 1.0)
        x_ax = np.where(c >= 0.0, 1.0 / (0.5 * c + sq), sq - 0.5 * c)  # axial closed form
        inv_mu = np.where(mu > 0.0, 1.0 / mu, np.inf)
        hi_b = c + np.minimum(x_ax, inv_mu)
        lo = np.where(case_a, c, np.maximum(c, 0.0))
        hi = np.where(case_a, 0.0, hi_b)
        u = np.where(case_a, c, hi_b)

        for _ in range(max_iter):
            h = 1.0 / np.sqrt(mu2 + u * u)
            f = u - c - h
            df = 1.0 + u * h**3
            neg = f < 0.0
            lo = np.where(neg, u, lo)
            hi = np.where(neg, hi, u)
            un = u - f / df
            ok = (un >= lo) & (un <= hi)  # False for nan
            un = np.where(ok, un, 0.5 * (lo + hi))
            done = np.abs(un - u) <= rtol * (1.0 + np.abs(u))
            u = un
            if np.all(done):
                break

        # Windmill-brake root where three roots may exist (needs c < -1.755, f(0) < 0).
        wm = pos & ~case_a & (c < _WINDMILL_C)
        if np.any(wm):
            uw = np.where(wm, c, -1.0)
            cw = np.where(wm, c, -2.0)
            valid = wm.copy()
            lim = -mu / math.sqrt(2.0)  # f is concave left of this
            for _ in range(max_iter):
                h = 1.0 / np.sqrt(mu2 + uw * uw)
                f = uw - cw - h
                df = 1.0 + uw * h**3
                un = uw - f / df
                valid &= (df > 0.0) & (un < lim) & np.isfinite(un)
                done = np.abs(un - uw) <= rtol * (1.0 + np.abs(uw))
                uw = np.where(valid, un, uw)
                if np.all(done | ~valid):
                    break
            h = 1.0 / np.sqrt(mu2 + uw * uw)
            valid &= np.abs(uw - cw - h) <= 1e-10 * (1.0 + np.abs(uw))
            u = np.where(valid, uw, u)

        x = 1.0 / np.sqrt(mu2 + u * u)
    return np.where(pos, v_h * x, 0.0)


def induced_velocity(
    thrust: float | np.ndarray,
    v_inf_P: np.ndarray,
    rho: float | np.ndarray,
    area: float | np.ndarray,
) -> np.ndarray:
    """Induced velocity of a rotor at thrust ``T`` in freestream ``v_inf_P`` (momentum theory).

    Solves ``v_i = v_h^2 / sqrt(V_xy^2 + (V_c + v_i)^2)`` with ``v_h = sqrt(T/(2 rho A))``;
    see :func:`solve_induced_velocity` for the method and the descent branches.

    Parameters
    ----------
    thrust : float or array, shape (...), N
        Rotor thrust, ``>= 0``.
    v_inf_P : array, shape (..., 3), m/s, propeller frame P (thrust along -z_P)
        Hub velocity relative to the air (:func:`rotor_freestream_P`).
    rho : float or array broadcastable to (...), kg/m^3, ``> 0``
    area : float or array broadcastable to (...), m^2, ``> 0``

    Returns
    -------
    ndarray, shape (...), m/s, ``>= 0``

    Examples
    --------
    Level forward flight, ``v_h = 4`` m/s: ``V_xy = 2, 4, 8`` m/s give
    ``v_i/v_h = 0.940, 0.786, 0.486`` (SPEC §5).
    """
    V_c, V_xy = axial_and_inplane_speed(v_inf_P)
    return solve_induced_velocity(hover_induced_velocity(thrust, rho, area), V_c, V_xy)


def ideal_power(thrust: float | np.ndarray, v_i: float | np.ndarray, V_c: float | np.ndarray) -> np.ndarray:
    """Ideal aerodynamic power ``P_a = T (v_i + V_c)`` (induced + climb; Leishman 2006 §2.4-2.5).

    Parameters
    ----------
    thrust : float or array, shape (...), N
    v_i : float or array, shape (...), m/s
        Induced velocity.
    V_c : float or array, shape (...), m/s
        Axial speed, positive in climb.

    Returns
    -------
    ndarray, shape (...), W (negative in the windmill-brake state: power extracted)
    """
    return np.asarray(thrust, dtype=float) * (np.asarray(v_i, dtype=float) + np.asarray(V_c, dtype=float))


def thrust_with_inflow(
    omega: float | np.ndarray,
    v_inf_P: np.ndarray,
    k_f: float | np.ndarray = K_F_DEFAULT,
    k_inflow: float | np.ndarray = K_INFLOW_DEFAULT,
    rho: float | np.ndarray = RHO_SEA_LEVEL,
    area: float | np.ndarray = ROTOR_AREA_DEFAULT,
    *,
    max_iter: int = 100,
    rtol: float = 1e-13,
) -> tuple[np.ndarray, np.ndarray]:
    """Thrust at a fixed rotor speed in a freestream: blade-element + momentum theory.

    Model (Leishman 2006 §3.3; the same blade-element/momentum combination is used for
    quadrotors by Bangura & Mahony, "Thrust control for multirotor aerial vehicles",
    IEEE T-RO 2017): with uniform inflow, blade-element theory gives
    ``C_T = (sigma a/2)(theta_75/3 - lambda/2)``, linear in the inflow ratio
    ``lambda = (V_c + v_i)/(w R)``. Eliminating the blade pitch with the hover
    calibration ``T = k_f w^2`` (where ``V_c = 0``, ``v_i = v_h0``) gives

        T = k_f w^2 - k_inflow w (V_c + v_i - v_h0),      v_h0 = w sqrt(k_f / (2 rho A))

    equivalently ``T = k_f w^2 (1 - kappa (V_c + v_i - v_h0)/(w R))`` with
    ``kappa = k_inflow R / k_f``, and ``v_i`` the momentum-theory induced velocity
    *at this thrust* (:func:`solve_induced_velocity`): the pair ``(T, v_i)`` is
    solved self-consistently (Newton on ``T`` safeguarded by bisection, bracketed
    in ``[0, k_f w^2 + k_inflow w (v_h0 - V_c)]``). In descent through the
    vortex-ring / windmill-brake transition, ``v_i(T)`` jumps (see
    :func:`solve_induced_velocity`) and may jump over the self-consistent value;
    the thrust returned is then the switching thrust (to ``rtol``), where the
    blade-element/momentum mismatch changes sign, and ``v_i`` is that of one of
    the two branches there.

    Effects captured: thrust falls in climb and rises in descent (more or less
    axial inflow) and rises with edgewise speed ("translational lift", through
    the fall of ``v_i``). Neglected: the blade-element ``(1 + 3/2 mu^2)`` pitch
    term (a few percent for ``mu = V_xy/(w R) < 0.15``), tip losses, non-uniform
    inflow, blade flapping (its in-plane force is the rotor drag of
    :mod:`aerowrench.aero.drag`). Thrust is clipped at zero (no reverse thrust):
    in a fast climb beyond ``V_c ~ v_h0 + k_f w / k_inflow`` the rotor windmills.
    In hover (``v_inf_P = 0``) it returns ``k_f w^2`` and ``v_h0`` (to rounding).

    Parameters
    ----------
    omega : float or array, shape (...), rad/s
        Rotor speed (its sign, the spin direction, is ignored).
    v_inf_P : array, shape (..., 3), m/s, propeller frame P (thrust along -z_P)
        Hub velocity relative to the air.
    k_f : float or array, N/(rad/s)^2, default :data:`K_F_DEFAULT`
        Hover thrust coefficient, ``> 0``.
    k_inflow : float or array, N/((m/s)(rad/s)), default :data:`K_INFLOW_DEFAULT`
        ``rho A R sigma a / 4`` (:func:`inflow_thrust_gain`), ``>= 0``; 0 gives ``T = k_f w^2``.
    rho : float or array, kg/m^3, default 1.225
    area : float or array, m^2, default :data:`ROTOR_AREA_DEFAULT`
    max_iter : int, default 100
    rtol : float, default 1e-13
        Tolerance, relative to the thrust scale, on the residual and on the bracket.

    Returns
    -------
    thrust : ndarray, shape (...), N, ``>= 0``
    v_i : ndarray, shape (...), m/s
        Induced velocity at that thrust.
    """
    w = np.abs(np.asarray(omega, dtype=float))
    k_f = _positive(k_f, "k_f")
    k_l = _nonneg(k_inflow, "k_inflow")
    rho = _positive(rho, "rho")
    area = _positive(area, "area")
    V_c, V_xy = axial_and_inplane_speed(v_inf_P)
    w, V_c, V_xy, k_f, k_l, rho, area = np.broadcast_arrays(w, V_c, V_xy, k_f, k_l, rho, area)
    two_rho_a = 2.0 * rho * area
    T0 = k_f * w * w
    v_h0 = w * np.sqrt(k_f / two_rho_a)
    kw = k_l * w
    hi = np.maximum(T0 + kw * (v_h0 - V_c), 0.0)
    lo = np.zeros_like(hi)
    T = np.clip(T0, lo, hi)
    scale = np.maximum(np.maximum(T0, hi), 1e-300)
    prev = np.full_like(T, np.inf)  # |phi| of the previous iterate
    for _ in range(max_iter):
        v = solve_induced_velocity(np.sqrt(T / two_rho_a), V_c, V_xy)
        phi = T - (T0 - kw * (V_c + v - v_h0))  # non-decreasing in T
        S = np.sqrt(V_xy * V_xy + (V_c + v) ** 2)
        with np.errstate(divide="ignore", invalid="ignore"):
            dv_dT = (1.0 / two_rho_a) / (S + v * (V_c + v) / S)
            Tn = T - phi / (1.0 + kw * dv_dT)
        neg = phi < 0.0
        lo = np.where(neg, T, lo)
        hi = np.where(neg, hi, T)
        a_phi = np.abs(phi)
        # Newton inside the bracket while it at least halves |phi|; bisection otherwise
        # (near the branch switch dv/dT is huge and Newton steps would stall).
        ok = (Tn >= lo) & (Tn <= hi) & (a_phi <= 0.5 * prev)
        Tn = np.where(ok, Tn, 0.5 * (lo + hi))
        prev = a_phi
        done = (a_phi <= rtol * scale) | (hi - lo <= rtol * scale)
        T = np.where(done, T, Tn)
        if np.all(done):
            break
    return T, solve_induced_velocity(np.sqrt(T / two_rho_a), V_c, V_xy)


# --------------------------------------------------------------------------- electrical power


@dataclass(frozen=True)
class MotorPowerModel:
    """Electrical power of one rotor from its ideal aerodynamic power.

        P_el = max(P_a, 0) / (eta_prop * eta_motor) + p_idle

    Parameters
    ----------
    eta_prop : float, default 0.55
        Propeller efficiency in the sense ideal power / shaft power, i.e. the hover
        figure of merit. Small propellers (R ~ 0.1 m, Re ~ 5e4) reach FM ~ 0.45-0.65
        (Leishman 2006 on small-scale rotors; UIUC propeller database static tests):
        0.55 is mid-range.
    eta_motor : float, default 0.75
        Motor + ESC efficiency, shaft power / electrical power. Small outrunner BLDC
        motors with their ESCs run at ~70-85 % near hover load (manufacturer test
        sheets); 0.75 is a conservative mid value.
    p_idle : float, default 0.5
        Constant loss per rotor, W: ESC quiescent draw plus motor no-load (iron and
        friction) loss at hover speed, ~0.3-1 W for these motors.

    Notes
    -----
    With the defaults a 0.5 kg quadrotor in hover (``P_a = 4.9`` W per rotor)
    draws ~12.4 W per rotor, ~50 W in all, in line with ~20 min flight on a
    ~20 Wh 3S pack for vehicles of this class. These are order-of-magnitude
    defaults to be identified per vehicle; the estimator may deliberately use
    different ones (SPEC §5). Negative aerodynamic power (windmilling) is
    clipped to zero shaft power: ordinary ESCs do not regenerate.
    """

    eta_prop: float = 0.55
    eta_motor: float = 0.75
    p_idle: float = 0.5

    def __post_init__(self) -> None:
        for name in ("eta_prop", "eta_motor"):
            v = getattr(self, name)
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise ValueError(f"{name}: must be a real number, got {v!r}") from None
            if not (0.0 < v <= 1.0):
                raise ValueError(f"{name}: efficiency must be in (0, 1], got {v}")
            object.__setattr__(self, name, v)
        try:
            p = float(self.p_idle)
        except (TypeError, ValueError):
            raise ValueError(f"p_idle: must be a real number, got {self.p_idle!r}") from None
        if not math.isfinite(p) or p < 0.0:
            raise ValueError(f"p_idle: must be finite and >= 0 W, got {p}")
        object.__setattr__(self, "p_idle", p)

    @property
    def eta(self) -> float:
        """Overall efficiency ``eta_prop * eta_motor``: ideal power / (electrical power - idle)."""
        return self.eta_prop * self.eta_motor

    def electrical_power(self, P_a: float | np.ndarray) -> np.ndarray:
        """Electrical power drawn for ideal aerodynamic power ``P_a``.

        Parameters
        ----------
        P_a : float or array, shape (...), W
            Ideal aerodynamic power per rotor (:func:`ideal_power`).

        Returns
        -------
        ndarray, shape (...), W, ``>= p_idle``
        """
        P_a = np.asarray(P_a, dtype=float)
        return np.maximum(P_a, 0.0) / self.eta + self.p_idle

    def aerodynamic_power(self, P_el: float | np.ndarray) -> np.ndarray:
        """Inverse of :meth:`electrical_power` on ``P_a >= 0``: ``(P_el - p_idle) * eta``.

        Not clipped, so that zero-mean measurement noise on ``P_el`` stays zero-mean.

        Parameters
        ----------
        P_el : float or array, shape (...), W

        Returns
        -------
        ndarray, shape (...), W
        """
        return (np.asarray(P_el, dtype=float) - self.p_idle) * self.eta
