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
:meth:`EstimatorAeroModel.load` reads back. It is evaluated by one compiled kernel,
:func:`aerowrench.kernels.est_model` (numba), here (:meth:`EstimatorAeroModel._evaluate`) as in the
online wind filter (:mod:`aerowrench.estimation.wind`); tests/estimation/test_wind_estimation.py
checks it against a numpy transcription of the equations.
"""

from __future__ import annotations

import copy
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._memo import Memo
from ..errors import AerowrenchError, LogError, ParameterError

__all__ = ["MLPAirspeed", "EstimatorAeroModel", "FORMAT", "INFLOW_NEWTON"]

FORMAT = "aerowrench-aero-model-1"
#: Largest decompressed size of a model file (bytes): the shipped ones are a few kB.
MAX_MODEL_BYTES = 20_000_000
#: Newton steps of the inflow solve at most (:meth:`EstimatorAeroModel._evaluate`, from the hover
#: value; converged to ~1e-10 relative in the normal working state within 6, and the solve stops
#: once converged: :data:`aerowrench.kernels.INFLOW_STEP_STOP`).
INFLOW_NEWTON = 8
#: models read by :meth:`EstimatorAeroModel.load`, by the file's content (files of at most
#: ``_CACHE_BYTES``); :meth:`~EstimatorAeroModel.load` hands out copies
_LOADED = Memo(16)
_CACHE_BYTES = 1_000_000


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

    def __post_init__(self):
        arrs = {k: np.asarray(getattr(self, k), dtype=float) for k in
                ("W1", "b1", "W2", "b2", "x_mean", "x_scale", "y_scale")}
        h, m = arrs["W1"].shape if arrs["W1"].ndim == 2 else (-1, -1)
        want = {"W1": (h, m), "b1": (h,), "W2": (3, h), "b2": (3,), "x_mean": (m,), "x_scale": (m,),
                "y_scale": (3,)}
        for k, a in arrs.items():
            if h < 1 or a.shape != want[k]:
                raise ParameterError(f"mlp.{k}", f"shape {a.shape} does not fit W1 {arrs['W1'].shape}")
            if not np.all(np.isfinite(a)):
                raise ParameterError(f"mlp.{k}", "has non-finite values")
            object.__setattr__(self, k, a)
        if np.any(arrs["x_scale"] == 0):
            raise ParameterError("mlp.x_scale", "has zeros (division by zero)")
        if self.inputs and len(self.inputs) != m:
            raise ParameterError("mlp.inputs", f"names {len(self.inputs)} inputs, W1 takes {m}")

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

    def __post_init__(self):
        for f, lo in (("rho", 0.0), ("k_f", 0.0), ("rotor_area", 0.0), ("eta", 0.0)):
            v = getattr(self, f)
            if not (np.isfinite(v) and v > lo):
                raise ParameterError(f"aero_model.{f}", f"must be finite and > 0, got {v!r}")
        for f in ("d_xy", "d_z", "cd_area", "p_idle"):
            v = getattr(self, f)
            if not (np.isfinite(v) and v >= 0):
                raise ParameterError(f"aero_model.{f}", f"must be finite and >= 0, got {v!r}")
        if not np.isfinite(self.k_inflow):
            raise ParameterError("aero_model.k_inflow", f"must be finite, got {self.k_inflow!r}")
        P = np.asarray(self.rotor_positions, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or not 3 <= P.shape[0] <= 16 or not np.all(np.isfinite(P)):
            raise ParameterError("aero_model.rotor_positions",
                                 f"must be 3..16 finite (x, y, z) rows, got {P.shape}")
        object.__setattr__(self, "rotor_positions", P)

    # ------------------------------------------------------------------ physics
    @property
    def airspeed_max(self) -> float:
        """Largest airspeed (m/s) of the conditions the model was fitted on (inf where not stated):
        beyond it the model extrapolates, and the observer marks its estimates "model not valid"."""
        v = self.report.get("airspeed_max_m_s") if isinstance(self.report, dict) else None
        try:
            v = float(v)
        except (TypeError, ValueError):
            return float("inf")
        return v if v > 0 and np.isfinite(v) else float("inf")

    @property
    def n_rotors(self) -> int:
        """Number of rotors."""
        return int(np.asarray(self.rotor_positions).shape[0])

    def _evaluate(self, omega: np.ndarray, v_r_B: np.ndarray, k_inflow: float | None = None):
        """The whole model at every sample, in one compiled call (:func:`aerowrench.kernels.est_model`).

        Every rotor sees the airspeed of the CoM (no ``w_B × r``). Per rotor,
        ``T = max(0, k_f ϖ² - k_λ ϖ (V_c + v_i - v_h0))`` with ``v_i`` from Glauert's equation
        ``v_i sqrt(V_xy² + (V_c + v_i)²) = T/(2ρA)`` at that thrust: ``T`` eliminated, Newton's
        method on ``v_i`` from its hover value, at most :data:`INFLOW_NEWTON` steps, stopping once
        converged (:data:`aerowrench.kernels.INFLOW_STEP_STOP`; normal working state only); rotor
        drag ``-|ϖ_i| diag(d_xy, d_xy, d_z) v_r_B`` and the thrust change ``T_i - k_f ϖ²`` (along
        ``-z_B``) at the hubs, body drag ``-½ρ C_D A ‖v_r‖ v_r`` at the CoM; electrical power
        ``P_idle + P_a/η``, ``P_a = T (v_i + V_c)``.

        Parameters
        ----------
        omega : (..., n) rad/s
        v_r_B : (..., 3) m/s, body FRD (broadcast against ``omega``'s leading axes)
        k_inflow : float, optional
            Override of :attr:`k_inflow` (used while fitting).

        Returns
        -------
        dict of arrays: ``force_B`` (..., 3) N and ``torque_B`` (..., 3) N·m (about the CoM, body
        frame), ``power_el`` (..., n) W, ``thrust`` (..., n) N, ``v_h0`` (..., n) hover induced
        velocity of ``k_f ϖ²`` (m/s), ``v_i`` (..., n) induced velocity (m/s), ``aero_power``
        (..., n) W.
        """
        from ..kernels import est_model_batch

        w = np.asarray(omega, dtype=float)
        v = np.asarray(v_r_B, dtype=float)
        n = w.shape[-1]
        lead = np.broadcast_shapes(w.shape[:-1], v.shape[:-1])
        W, V = np.empty(lead + (n,)), np.empty(lead + (3,))
        W[...] = w
        V[...] = v
        W, V = W.reshape(-1, n), V.reshape(-1, 3)
        K = W.shape[0]
        f, m, P, rot = np.empty((K, 3)), np.empty((K, 3)), np.empty((K, n)), np.empty((K, n, 4))
        k = self.k_inflow if k_inflow is None else k_inflow
        est_model_batch(W, V, float(self.k_f), float(self.rho), float(self.rotor_area),
                        np.ascontiguousarray(self.rotor_positions, dtype=float), float(self.d_xy),
                        float(self.d_z), float(self.cd_area), float(k), float(self.eta), float(self.p_idle),
                        INFLOW_NEWTON, f, m, P, rot)
        rot = rot.reshape(lead + (n, 4))
        return {"force_B": f.reshape(lead + (3,)), "torque_B": m.reshape(lead + (3,)),
                "power_el": P.reshape(lead + (n,)), "thrust": rot[..., 0], "v_h0": rot[..., 1],
                "v_i": rot[..., 2], "aero_power": rot[..., 3]}

    def rotor_inflow(self, omega: np.ndarray, v_r_B: np.ndarray, k_inflow: float | None = None):
        """Per-rotor thrust and induced velocity in this airspeed (momentum theory, lumped at the CoM).

        See :meth:`_evaluate` for the model and the parameters.

        Returns
        -------
        T : (..., n) thrust (N); v_h0 : (..., n) hover induced velocity of ``k_f ϖ²`` (m/s);
        v_i : (..., n) induced velocity (m/s); V_c : (...,) axial speed (m/s, + in climb)
        """
        e = self._evaluate(omega, v_r_B, k_inflow)
        return e["thrust"], e["v_h0"], e["v_i"], -np.asarray(v_r_B, dtype=float)[..., 2]

    def thrust(self, omega: np.ndarray, v_r_B: np.ndarray) -> np.ndarray:
        """Rotor thrusts in this airspeed (..., n) N (:meth:`_evaluate`)."""
        return self._evaluate(omega, v_r_B)["thrust"]

    def force_B(self, omega: np.ndarray, v_r_B: np.ndarray) -> np.ndarray:
        """Aerodynamic force beyond the nominal thrust, body frame (..., 3) N."""
        return self._evaluate(omega, v_r_B)["force_B"]

    def wrench_B(self, omega: np.ndarray, v_r_B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Aerodynamic force (..., 3) N and torque about the CoM (..., 3) N·m, body frame.

        Rotor drag and the thrust change act at the hubs (``Σ r_i × f_i``); body drag at the CoM.
        """
        e = self._evaluate(omega, v_r_B)
        return e["force_B"], e["torque_B"]

    def aero_power(self, omega: np.ndarray, v_r_B: np.ndarray) -> np.ndarray:
        """Ideal aerodynamic power per rotor ``T_i (v_i + V_c)`` (..., n) W."""
        return self._evaluate(omega, v_r_B)["aero_power"]

    def power_el(self, omega: np.ndarray, v_r_B: np.ndarray) -> np.ndarray:
        """Electrical power per rotor (..., n) W: ``P_idle + P_a/η``."""
        return self._evaluate(omega, v_r_B)["power_el"]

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
        """Read a model written by :meth:`save`; a foreign or damaged file is a LogError naming it.

        The archive's sizes are checked before anything is decompressed (at most
        :data:`MAX_MODEL_BYTES` in all), and every value before the model is used.
        """
        try:
            if not Path(path).is_file():  # missing, a folder, or a FIFO (which would block)
                raise LogError(f"{path}: no such file (an aerodynamic model is a .npz file)")
            try:
                data = Path(path).read_bytes() if Path(path).stat().st_size <= _CACHE_BYTES else None
            except OSError:
                data = None
            if data is None:  # large, or unreadable (which _load reports)
                return cls._load(path)
            # a file whose bytes were read before: a copy of the model made from them
            hit = _LOADED.get((cls, hashlib.sha1(data).hexdigest()), lambda: cls._load(path))
            return copy.deepcopy(hit)
        except AerowrenchError:
            raise
        except Exception as e:  # zlib.error, EOFError, RecursionError, ...: a damaged archive
            raise LogError(f"{path}: damaged aerodynamic model ({type(e).__name__}: "
                           f"{str(e)[:200]})") from None

    @classmethod
    def _load(cls, path: str | Path) -> EstimatorAeroModel:
        import zipfile

        try:
            with zipfile.ZipFile(path) as zf:
                total = sum(i.file_size for i in zf.infolist())
        except (OSError, zipfile.BadZipFile, ValueError) as e:
            raise LogError(f"{path}: not an aerowrench aerodynamic model ({e})") from None
        if total > MAX_MODEL_BYTES:
            raise LogError(f"{path}: the model would decompress to {total / 1e6:.0f} MB; an aerodynamic "
                           f"model is a few kB (limit {MAX_MODEL_BYTES / 1e6:.0f} MB)")
        try:
            with np.load(path, allow_pickle=False) as z:
                header = json.loads(str(z["header"]))
                arrs = {k: z[k] for k in z.files if k.startswith("mlp_")}
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as e:
            raise LogError(f"{path}: not an aerowrench aerodynamic model ({e})") from None
        if not isinstance(header, dict):
            raise LogError(f"{path}: not an aerowrench aerodynamic model (no header table)")
        if header.get("format") != FORMAT:
            raise LogError(f"{path}: unknown model format {header.get('format')!r} (expected {FORMAT})")
        mlp = None
        try:
            if arrs:
                mlp = MLPAirspeed(*(arrs[f"mlp_{k}"] for k in ("W1", "b1", "W2", "b2", "x_mean", "x_scale",
                                                              "y_scale")),
                                  inputs=tuple(header.get("mlp_inputs") or ()))
        except (KeyError, TypeError, ValueError) as e:
            raise LogError(f"{path}: damaged MLP in the aerodynamic model ({e})") from None
        try:
            return cls(vehicle=header["vehicle"], rho=float(header["rho"]), k_f=float(header["k_f"]),
                       rotor_area=float(header["rotor_area"]),
                       rotor_positions=np.asarray(header["rotor_positions"], dtype=float),
                       d_xy=float(header["d_xy"]), d_z=float(header["d_z"]), cd_area=float(header["cd_area"]),
                       k_inflow=float(header["k_inflow"]), eta=float(header["eta"]),
                       p_idle=float(header["p_idle"]), mlp=mlp, report=header.get("report", {}))
        except ParameterError as e:
            raise LogError(f"{path}: invalid aerodynamic model: {e}") from None
        except (KeyError, TypeError, ValueError) as e:
            raise LogError(f"{path}: incomplete aerodynamic model ({e})") from None

