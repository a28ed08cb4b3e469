"""The estimator's aerodynamic model, identified in the virtual wind tunnel (SPEC §5-6).

Conventions (SPEC §1): SI units; body FRD, thrust along ``-z_B``; world NED.
Airspeed ``v_r = v - w_wind`` (the vehicle's velocity relative to the air).

This is deliberately cheaper than the plant (:mod:`aerowrench.plant.dynamics`, module doc):

- rotor drag: the plant applies ``-ϖ_i A_d (v_r_B + w_B × r_i)`` at each hub (the body's
  rotation included); the model, lumped ``-(Σϖ) diag(d_xy, d_xy, d_z) v_r_B`` at the hubs
  (no ``w × r``), ``d_xy`` and ``d_z`` fitted;
- body drag: both ``-½ρ C_D A ‖v_r‖ v_r``, ``C_D A`` fitted;
- thrust with inflow: both blade element + momentum theory,
  ``T_i = k_f ϖ² - k_λ ϖ (V_c + v_i - v_h0)``; the plant per rotor at its hub airspeed,
  the model with every rotor at the airspeed of the CoM, ``k_λ`` fitted;
- reaction torque with inflow (``ΔQ = ΔP_a/ϖ``): plant only;
- electrical power: plant ``max(P_a, 0)/(FM·η_motor) + P_idle`` at its true thrust; model
  ``P_idle + T_i (v_i + V_c)/η`` at the model's thrust, ``η`` and ``P_idle`` fitted;
- coefficients: the plant's in :class:`aerowrench.aero.params.AeroParams`; the model's
  identified by :func:`aerowrench.aero.windtunnel.fit_aero` from what the tunnel measured.

plus the seed's data-driven airspeed model (SPEC §6, eq. 15), a one-hidden-layer
perceptron ``v_r_B = W2 tanh(W1 u + b1) + b2`` on standardised inputs ``u``
(:meth:`EstimatorAeroModel.mlp_features`): the rotor speeds (n, rad/s), the
electrical powers (n, W), the gravity direction in the body frame ``R_WBᵀ e3``
(3, from the attitude estimate) and the estimated external force in the body frame
``R_WBᵀ f̂_ext_W`` (3, N). Its output is the airspeed in the body frame (yaw-free);
the world airspeed is ``R_WB v_r_B`` and the wind ``v_W - R_WB v_r_B``.

The model is saved as one ``.npz`` (arrays plus a JSON header; no pickle) that
:meth:`EstimatorAeroModel.load` reads back; evaluating it needs numpy and scipy only.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import LogError, ParameterError

__all__ = ["MLPAirspeed", "EstimatorAeroModel", "FORMAT", "INFLOW_NEWTON"]

FORMAT = "aerowrench-aero-model-1"
#: Newton steps of :meth:`EstimatorAeroModel.rotor_inflow` (from the hover value; converged to
#: ~1e-10 relative in the normal working state within 6).
INFLOW_NEWTON = 8


@dataclass(frozen=True, eq=False)
class MLPAirspeed:
    """``y = W2 tanh(W1 (u - mean)/scale + b1) + b2``, then ``y·y_scale`` (SPEC §6 eq. 15).

    Arrays: ``W1`` (h, m), ``b1`` (h,), ``W2`` (3, h), ``b2`` (3,), ``x_mean``/``x_scale`` (m,),
    ``y_scale`` (3,). ``inputs``: the names of the m inputs, in order.
    """

    W1: np.ndarray
    b1: np.ndarray
    W2: np.ndarray
    b2: np.ndarray
    x_mean: np.ndarray
    x_scale: np.ndarray
    y_scale: np.ndarray
    inputs: tuple[str, ...] = ()

    def __call__(self, u: np.ndarray) -> np.ndarray:
        """Airspeed in the body frame (..., 3) m/s from inputs ``u`` (..., m)."""
        z = (np.asarray(u, dtype=float) - self.x_mean) / self.x_scale
        h = np.tanh(z @ self.W1.T + self.b1)
        return (h @ self.W2.T + self.b2) * self.y_scale


@dataclass(eq=False)
class EstimatorAeroModel:
    """Aerodynamic model of one vehicle for the estimators (module doc), fitted from wind-tunnel data.

    Parameters
    ----------
    vehicle : str
        Name of the vehicle it was identified on.
    rho : float
        Air density assumed (kg/m³): known (barometer), not identified.
    k_f : float
        Nominal thrust coefficient of the estimator's rotor model (N/(rad/s)²).
    rotor_area : float
        Disc area of one rotor (m²).
    rotor_positions : (n, 3) array
        Hub positions (m, body FRD).
    d_xy, d_z : float
        Lumped rotor drag per rotor (N/((m/s)(rad/s))), in-plane and axial.
    cd_area : float
        Body drag area ``C_D A`` (m²).
    k_inflow : float
        First-order thrust change with inflow (N/((m/s)(rad/s))).
    eta : float
        Ideal aerodynamic power over (electrical power - idle).
    p_idle : float
        Electrical power per rotor at zero aerodynamic power (W).
    mlp : MLPAirspeed or None
    report : dict
        What the fit reported (residuals, held-out comparison).
    """

    vehicle: str
    rho: float
    k_f: float
    rotor_area: float
    rotor_positions: np.ndarray
    d_xy: float
    d_z: float
    cd_area: float
    k_inflow: float
    eta: float
    p_idle: float
    mlp: MLPAirspeed | None = None
    report: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ physics
    @property
    def n_rotors(self) -> int:
        """Number of rotors."""
        return int(np.asarray(self.rotor_positions).shape[0])

    def rotor_inflow(self, omega: np.ndarray, v_r_B: np.ndarray, k_inflow: float | None = None):
        """Per-rotor thrust and induced velocity in this airspeed (momentum theory, lumped at the CoM).

        ``T = max(0, k_f ϖ² - k_λ ϖ (V_c + v_i - v_h0))`` with ``v_i`` from Glauert's equation
        ``v_i sqrt(V_xy² + (V_c + v_i)²) = T/(2ρA)`` at that thrust: ``T`` eliminated, Newton's
        method on ``v_i`` from its hover value, :data:`INFLOW_NEWTON` steps, vectorised (every
        rotor sees the airspeed of the CoM: no ``w_B × r``; normal working state only).

        Parameters
        ----------
        omega : (..., n) rad/s
        v_r_B : (..., 3) m/s, body FRD
        k_inflow : float, optional
            Override of :attr:`k_inflow` (used while fitting).

        Returns
        -------
        T : (..., n) thrust (N); v_h0 : (..., n) hover induced velocity of ``k_f ϖ²`` (m/s);
        v_i : (..., n) induced velocity (m/s); V_c : (...,) axial speed (m/s, + in climb)
        """
        k = self.k_inflow if k_inflow is None else k_inflow
        w = np.abs(np.asarray(omega, dtype=float))
        v = np.asarray(v_r_B, dtype=float)
        c = 1.0 / (2.0 * self.rho * self.rotor_area)
        T0 = self.k_f * w * w
        vh0 = np.sqrt(T0 * c)
        V_c = -v[..., 2]
        Vc = V_c[..., None]
        V2 = (v[..., 0] ** 2 + v[..., 1] ** 2)[..., None]
        a = k * w
        c0 = T0 + a * (vh0 - Vc)
        vi = vh0.copy()
        for _ in range(INFLOW_NEWTON):
            u = Vc + vi
            S = np.sqrt(V2 + u * u)
            T = c0 - a * vi
            pos = T > 0.0
            g = vi * S - np.where(pos, T, 0.0) * c
            dg = S + vi * u / np.maximum(S, 1e-12) + np.where(pos, a * c, 0.0)
            vi = np.maximum(vi - g / np.maximum(dg, 1e-12), 0.0)
        return np.maximum(c0 - a * vi, 0.0), vh0, vi, V_c

    def thrust(self, omega: np.ndarray, v_r_B: np.ndarray) -> np.ndarray:
        """Rotor thrusts in this airspeed (..., n) N (:meth:`rotor_inflow`)."""
        return self.rotor_inflow(omega, v_r_B)[0]

    def force_B(self, omega: np.ndarray, v_r_B: np.ndarray) -> np.ndarray:
        """Aerodynamic force beyond the nominal thrust, body frame (..., 3) N."""
        return self.wrench_B(omega, v_r_B)[0]

    def wrench_B(self, omega: np.ndarray, v_r_B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Aerodynamic force (..., 3) N and torque about the CoM (..., 3) N·m, body frame.

        Rotor drag and the thrust change act at the hubs (``Σ r_i × f_i``); body drag at the CoM.
        """
        w = np.abs(np.asarray(omega, dtype=float))
        v = np.asarray(v_r_B, dtype=float)
        T, vh0, vi, V_c = self.rotor_inflow(w, v)
        A = np.array([self.d_xy, self.d_xy, self.d_z])
        f_i = -w[..., None] * A * v[..., None, :]  # (..., n, 3)
        f_i[..., 2] -= T - self.k_f * w * w
        r = np.asarray(self.rotor_positions, dtype=float)
        sp = np.linalg.norm(v, axis=-1, keepdims=True)
        f = f_i.sum(-2) - 0.5 * self.rho * self.cd_area * sp * v
        m = np.cross(r, f_i).sum(-2)
        return f, m

    def aero_power(self, omega: np.ndarray, v_r_B: np.ndarray) -> np.ndarray:
        """Ideal aerodynamic power per rotor ``T_i (v_i + V_c)`` (..., n) W."""
        T, vh0, vi, V_c = self.rotor_inflow(omega, v_r_B)
        return T * (vi + V_c[..., None])

    def power_el(self, omega: np.ndarray, v_r_B: np.ndarray) -> np.ndarray:
        """Electrical power per rotor (..., n) W: ``P_idle + P_a/η``."""
        return self.p_idle + self.aero_power(omega, v_r_B) / self.eta

    # ------------------------------------------------------------------ airspeed from measurements
    def airspeed_from_force(self, f_ext_B, omega, power=None, sigma_f=None,
                            sigma_p: float | None = None, v0=None) -> np.ndarray:
        """Airspeed in the body frame (m/s) whose model force (and power) best explain the measurement.

        Nonlinear least squares (scipy.optimize.least_squares) per sample, on the force
        residual ``(f_model_B(ϖ, v) - f̂_ext_B)/sigma_f`` and, if ``power`` is given, the power
        residuals ``(P_model,i - P_i)/sigma_p``. Defaults: the fit's own residuals (force per
        body axis, N; power, W), so each is weighted by how well the model explains it.

        Parameters
        ----------
        f_ext_B : (K, 3) N, the aerodynamic part of the estimated external force, body frame
        omega : (K, n) rad/s; power : (K, n) W, optional
        v0 : (K, 3), optional, starting points (default zero airspeed)

        Returns
        -------
        (K, 3) m/s
        """
        from scipy.optimize import least_squares

        F = np.atleast_2d(np.asarray(f_ext_B, dtype=float))
        W = np.atleast_2d(np.asarray(omega, dtype=float))
        P = None if power is None else np.atleast_2d(np.asarray(power, dtype=float))
        if sigma_p is None:
            sigma_p = max(float(self.report.get("power_residual_rms_W", 0.1)), 1e-6)
        if sigma_f is None:
            sigma_f = np.maximum(np.asarray(self.report.get("force_residual_rms_N", 0.02), dtype=float), 1e-6)
        out = np.zeros((F.shape[0], 3))
        for k in range(F.shape[0]):
            def res(v, k=k):
                r = (self.force_B(W[k], v) - F[k]) / sigma_f
                if P is not None:
                    r = np.concatenate([r, (self.power_el(W[k], v) - P[k]) / sigma_p])
                return r

            x0 = np.zeros(3) if v0 is None else np.asarray(v0, dtype=float)[k]
            out[k] = least_squares(res, x0, method="lm", x_scale=1.0).x
        return out

    @staticmethod
    def mlp_features(omega, power, q_WB, f_ext_W) -> np.ndarray:
        """MLP inputs ``u`` (..., 2n + 6): rotor speeds, powers, ``R_WBᵀ e3``, ``R_WBᵀ f̂_ext_W``."""
        from ..rotations import quat_to_rotmat

        R = quat_to_rotmat(np.asarray(q_WB, dtype=float))
        g_B = R[..., 2, :]  # R^T e3 = third row of R
        f_B = np.einsum("...ji,...j->...i", R, np.asarray(f_ext_W, dtype=float))
        return np.concatenate([np.asarray(omega, dtype=float), np.asarray(power, dtype=float), g_B, f_B],
                              axis=-1)

    def airspeed_mlp(self, omega, power, q_WB, f_ext_W) -> np.ndarray:
        """Airspeed in the body frame (..., 3) m/s from the MLP (SPEC §6 eq. 15)."""
        if self.mlp is None:
            raise ParameterError("EstimatorAeroModel.mlp", "this model has no trained MLP")
        return self.mlp(self.mlp_features(omega, power, q_WB, f_ext_W))

    # ------------------------------------------------------------------ file
    def to_header(self) -> dict:
        """The scalar parameters and the report (JSON-ready)."""
        return {
            "format": FORMAT, "vehicle": self.vehicle, "rho": self.rho, "k_f": self.k_f,
            "rotor_area": self.rotor_area, "rotor_positions": np.asarray(self.rotor_positions).tolist(),
            "d_xy": self.d_xy, "d_z": self.d_z, "cd_area": self.cd_area, "k_inflow": self.k_inflow,
            "eta": self.eta, "p_idle": self.p_idle,
            "mlp_inputs": list(self.mlp.inputs) if self.mlp is not None else None,
            "report": self.report,
        }

    def save(self, path: str | Path) -> Path:
        """Write the model to one ``.npz`` file (arrays + JSON header, no pickle), atomically."""
        from ..atomic import _clean, atomic_path

        arrays = {"header": np.array(json.dumps(_clean(self.to_header())))}
        if self.mlp is not None:
            for k in ("W1", "b1", "W2", "b2", "x_mean", "x_scale", "y_scale"):
                arrays[f"mlp_{k}"] = np.asarray(getattr(self.mlp, k), dtype=float)
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
        return Path(path)

    @classmethod
    def load(cls, path: str | Path) -> EstimatorAeroModel:
        """Read a model written by :meth:`save`; a foreign or damaged file is a LogError naming it."""
        try:
            with np.load(path, allow_pickle=False) as z:
                header = json.loads(str(z["header"]))
                arrs = {k: z[k] for k in z.files if k.startswith("mlp_")}
        except (OSError, ValueError, KeyError) as e:
            raise LogError(f"{path}: not an aerowrench aerodynamic model ({e})") from None
        if header.get("format") != FORMAT:
            raise LogError(f"{path}: unknown model format {header.get('format')!r} (expected {FORMAT})")
        mlp = None
        if arrs:
            mlp = MLPAirspeed(*(arrs[f"mlp_{k}"] for k in ("W1", "b1", "W2", "b2", "x_mean", "x_scale",
                                                          "y_scale")),
                              inputs=tuple(header.get("mlp_inputs") or ()))
        try:
            return cls(vehicle=header["vehicle"], rho=float(header["rho"]), k_f=float(header["k_f"]),
                       rotor_area=float(header["rotor_area"]),
                       rotor_positions=np.asarray(header["rotor_positions"], dtype=float),
                       d_xy=float(header["d_xy"]), d_z=float(header["d_z"]), cd_area=float(header["cd_area"]),
                       k_inflow=float(header["k_inflow"]), eta=float(header["eta"]),
                       p_idle=float(header["p_idle"]), mlp=mlp, report=header.get("report", {}))
        except (KeyError, TypeError, ValueError) as e:
            raise LogError(f"{path}: incomplete aerodynamic model ({e})") from None

