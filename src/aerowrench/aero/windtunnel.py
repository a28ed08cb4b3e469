"""Virtual wind tunnel: calibration data for the estimator's aerodynamic model (SPEC §5-6).

Conventions (SPEC §1): SI units, rad; world NED, body FRD; wind directions are
meteorological ("from", clockwise from north, :class:`aerowrench.aero.wind.ConstantWind`).

How a point is measured
-----------------------
The vehicle is held in **closed-loop position hold** (the library's own tracking
controller, estimator and sensors, through :func:`aerowrench.sim.harness.simulate`,
on the aerodynamic plant :class:`aerowrench.plant.dynamics.RigidBodyPlant` ``aero=``), not
trimmed analytically: it finds its own attitude and rotor speeds against the wind, as a
vehicle on a tunnel's test stand free to tilt would (hold gains :data:`HOLD_GAINS`). The wind
ramps up over ``ramp_s`` (from still air) and holds; after ``settle_s`` in all, the
measurements are averaged over ``record_s``. What is swept (:class:`TunnelConfig`):

- horizontal wind speed (default 0-12 m/s) and direction (``directions`` azimuths,
  evenly spaced; speed 0 once);
- vertical wind (up/down draughts: the rotors see climb or descent inflow);
- thrust level, by a known extra weight at the centre of mass (``loads``, a fraction of
  the vehicle's weight): the hover power at several thrusts separates the motor's idle
  loss from its efficiency.

Each row of the data set (:func:`run_tunnel`, :func:`write_dataset`) holds the set
conditions, what the vehicle measured (means over the record window: rotor speeds,
electrical powers, accelerometer, gyro, attitude, velocity, the estimator's external
force and torque, the commanded thrust) and, as reference, the true airspeed and the
true aerodynamic wrench. The plant's aerodynamic coefficients are *not* stored: only the
name of its preset, so that :func:`fit_aero` cannot read them.

:func:`fit_aero` identifies the estimator's model (:class:`aerowrench.aero.model.EstimatorAeroModel`)
from a data set; results and commands in ``docs/windtunnel.md``.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..control.tracking import ControllerGains
from ..errors import ParameterError
from ..sensors import REALISTIC, SensorParams
from ..vehicle import VehicleParams

__all__ = ["TunnelConfig", "TunnelPoint", "tunnel_points", "run_tunnel", "write_dataset", "read_dataset",
           "fit_aero", "compare_airspeed", "comparison_table", "DATASET_META_KEY"]

DATASET_META_KEY = b"aerowrench_windtunnel"
#: A point counts as settled when, over its record window, the position error stays below
#: SETTLED_POS_M (m), the mean velocity is below SETTLED_VEL_MPS (m/s) and no rotor saturates
#: (the fit uses the measured velocity in the airspeed, so a slow residual drift does not bias it).
SETTLED_POS_M = 0.15
SETTLED_VEL_MPS = 0.05
XYZ = ("x", "y", "z")
WXYZ = ("w", "x", "y", "z")


#: Hold controller of the tunnel: position loops critically damped with a double pole at -2 1/s
#: (vertical -3 1/s), so a point settles within ~5 s of the wind ramp (the seed's kp = 2, kv = 4 leave a
#: slow pole at -0.6 1/s); attitude loop as in the scenarios.
HOLD_GAINS = ControllerGains(kp=(4.0, 4.0, 9.0), kv=(4.0, 4.0, 6.0), kR=(400.0, 400.0, 100.0),
                             kw=(40.0, 40.0, 20.0))


def _floats(name: str, v, lo: float = -math.inf) -> tuple[float, ...]:
    try:
        t = tuple(float(x) for x in np.atleast_1d(np.asarray(v, dtype=float)))
    except (TypeError, ValueError):
        raise ParameterError(f"TunnelConfig.{name}", f"must be numbers, got {v!r}") from None
    if not t or not all(math.isfinite(x) and x >= lo for x in t):
        raise ParameterError(f"TunnelConfig.{name}", f"must be finite values >= {lo}, got {v!r}")
    return t


@dataclass(frozen=True)
class TunnelConfig:
    """What the wind tunnel sweeps and how long it holds each point (validated).

    Parameters
    ----------
    speeds : floats
        Horizontal wind speeds (m/s), >= 0.
    directions : int
        Number of wind azimuths, evenly spaced from 0 (wind from the north), >= 1.
    verticals : floats
        Vertical wind components (m/s, NED: positive = downdraft).
    loads : floats
        Extra weight at the centre of mass as a fraction of the vehicle's weight (>= 0):
        the thrust levels.
    yaw : float
        Vehicle heading during the sweep (rad).
    ramp_s, settle_s, record_s : float
        Wind ramp-up time, time before recording starts (includes the ramp), and
        averaging window (s).
    altitude : float
        Hold height above the origin (m, the hold point is ``(0, 0, -altitude)`` NED).
    sensors : SensorParams
        Sensor noise (default realistic).
    estimator : str
        Wrench estimator whose ``f̂_ext`` is recorded.
    gains : ControllerGains
        The hold controller (default :data:`HOLD_GAINS`: the steady state does not depend on
        them, only how fast it is reached).
    dt_physics, dt_control : float
        Plant and control steps (s).
    seed : int
        Base seed; point ``i`` runs with sensor seed ``seed + i``.
    """

    speeds: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0)
    directions: int = 12
    verticals: tuple[float, ...] = (-1.0, 0.0, 1.0)
    loads: tuple[float, ...] = (0.0, 0.3)
    yaw: float = 0.0
    ramp_s: float = 2.0
    settle_s: float = 6.0
    record_s: float = 2.0
    altitude: float = 5.0
    sensors: SensorParams = REALISTIC
    estimator: str = "hybrid"
    gains: ControllerGains = HOLD_GAINS
    dt_physics: float = 1e-3
    dt_control: float = 1e-2
    seed: int = 0

    def __post_init__(self):
        object.__setattr__(self, "speeds", _floats("speeds", self.speeds, 0.0))
        object.__setattr__(self, "verticals", _floats("verticals", self.verticals))
        object.__setattr__(self, "loads", _floats("loads", self.loads, 0.0))
        if isinstance(self.directions, bool) or not isinstance(self.directions, int) or self.directions < 1:
            raise ParameterError("TunnelConfig.directions", f"must be an int >= 1, got {self.directions!r}")
        for f in ("ramp_s", "settle_s", "record_s", "altitude"):
            v = getattr(self, f)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ParameterError(f"TunnelConfig.{f}", f"must be finite and >= 0, got {v!r}")
        if self.record_s < 10 * self.dt_control:
            raise ParameterError("TunnelConfig.record_s",
                                 f"must cover >= 10 control steps, got {self.record_s}")
        if self.settle_s < self.ramp_s:
            raise ParameterError("TunnelConfig.settle_s",
                                 f"must be >= ramp_s ({self.ramp_s}), got {self.settle_s}")

    def to_dict(self) -> dict:
        """JSON-friendly form (sensor noise by value)."""
        d = asdict(self)
        d["sensors"] = asdict(self.sensors)
        return json.loads(json.dumps(d))


@dataclass(frozen=True)
class _RampedWind:
    """Constant wind ``target_W`` reached linearly over ``ramp_s`` from still air."""

    target_W: tuple[float, float, float]
    ramp_s: float

    def velocity_W(self, t):
        t = np.asarray(t, dtype=float)
        g = np.ones_like(t) if self.ramp_s <= 0 else np.clip(t / self.ramp_s, 0.0, 1.0)
        return g[..., None] * np.asarray(self.target_W, dtype=float)


@dataclass(frozen=True)
class TunnelPoint:
    """One set condition: wind ``speed`` (m/s) from ``direction_from`` (rad), ``vertical`` (m/s, NED),
    extra weight ``load`` (fraction of the vehicle's weight)."""

    index: int
    speed: float
    direction_from: float
    vertical: float
    load: float

    @property
    def wind_W(self) -> np.ndarray:
        d = self.direction_from
        return np.array([-self.speed * math.cos(d), -self.speed * math.sin(d), self.vertical])


def tunnel_points(cfg: TunnelConfig) -> list[TunnelPoint]:
    """Every condition of a sweep (speed 0 once per vertical and load, whatever the directions)."""
    pts = []
    az = [2.0 * math.pi * k / cfg.directions for k in range(cfg.directions)]
    for load in cfg.loads:
        for vert in cfg.verticals:
            for sp in cfg.speeds:
                for d in (az if sp > 0 else az[:1]):
                    pts.append(TunnelPoint(len(pts), sp, d, vert, load))
    return pts


@dataclass
class _Job:
    vehicle: VehicleParams
    aero: object
    cfg: TunnelConfig
    point: TunnelPoint


def _run_point(job: _Job) -> dict:
    from ..control.trajectories import Hover
    from ..observer import ObserverConfig
    from ..plant.disturbances import Payload
    from ..plant.dynamics import RigidBodyPlant
    from ..rotations import quat_to_rotmat
    from ..sim.harness import SimConfig, simulate

    v, cfg, pt = job.vehicle, job.cfg, job.point
    dist = [Payload(pt.load * v.mass, (0.0, 0.0, 0.0), g=v.g)] if pt.load > 0 else []
    sim = SimConfig(duration=cfg.settle_s + cfg.record_s, dt_physics=cfg.dt_physics,
                    dt_control=cfg.dt_control, observer=ObserverConfig(estimator=cfg.estimator),
                    sensors=cfg.sensors,
                    controller_gains=cfg.gains, seed=cfg.seed + pt.index)
    wind = _RampedWind(tuple(pt.wind_W), cfg.ramp_s)
    res = simulate(v, Hover((0.0, 0.0, -cfg.altitude), cfg.yaw), dist, sim,
                   plant=RigidBodyPlant(v, cfg.dt_physics, aero=job.aero), wind=wind,
                   noise_covariance=np.eye(6))
    L = res.log
    rec = L[L["t"] >= cfg.settle_s - 1e-9]
    n = v.n_rotors
    row = {"point": pt.index, "speed": pt.speed, "direction_from": pt.direction_from, "vertical": pt.vertical,
           "load": pt.load, "load_N": pt.load * v.mass * v.g}
    for i, c in enumerate(XYZ):
        row[f"wind_W_{c}"] = pt.wind_W[i]
    mean = rec.mean(numeric_only=True)
    keep = (["meas_acc_B", "meas_gyro_B", "meas_v_W", "meas_p_W", "est_f_ext_W", "est_m_ext_B",
             "true_f_aero_W", "true_m_aero_B", "true_v_W"], ["meas_omega", "meas_power", "true_omega",
                                                             "true_power", "true_aero_power"])
    for base in keep[0]:
        for c in XYZ:
            row[f"{base}_{c}"] = float(mean[f"{base}_{c}"])
    for base in keep[1]:
        for i in range(n):
            row[f"{base}_{i}"] = float(mean[f"{base}_{i}"])
    # attitude: the mean rotation (chordal mean of the measured quaternions)
    for base in ("meas_q_WB", "true_q_WB"):
        q = rec[[f"{base}_{c}" for c in WXYZ]].to_numpy()
        q = q * np.sign(q @ q[0])[:, None]
        qm = q.mean(0)
        qm /= np.linalg.norm(qm)
        for j, c in enumerate(WXYZ):
            row[f"{base}_{c}"] = float(qm[j])
    row["cmd_thrust"] = float(mean["cmd_thrust"])
    # reference truth: the airspeed (vehicle velocity relative to the air) in world and body frames
    tv = rec[[f"true_v_W_{c}" for c in XYZ]].to_numpy() - rec[[f"true_wind_W_{c}" for c in XYZ]].to_numpy()
    R = quat_to_rotmat(rec[[f"true_q_WB_{c}" for c in WXYZ]].to_numpy())
    tvB = np.einsum("kji,kj->ki", R, tv)
    for j, c in enumerate(XYZ):
        row[f"true_airspeed_W_{c}"] = float(tv[:, j].mean())
        row[f"true_airspeed_B_{c}"] = float(tvB[:, j].mean())
    # settling: position error and velocity spread over the record window
    p_err = rec[[f"true_p_W_{c}" for c in XYZ]].to_numpy() - np.array([0.0, 0.0, -cfg.altitude])
    vel = rec[[f"true_v_W_{c}" for c in XYZ]].to_numpy()
    row["pos_err_max_m"] = float(np.max(np.linalg.norm(p_err, axis=1)))
    row["vel_rms_mps"] = float(np.sqrt(np.mean(np.sum(vel**2, axis=1))))
    row["vel_mean_mps"] = float(np.linalg.norm(vel.mean(0)))
    sat = (np.isclose(rec[[f"cmd_omega_{i}" for i in range(n)]].to_numpy(), v.omega_max)
           | np.isclose(rec[[f"cmd_omega_{i}" for i in range(n)]].to_numpy(), v.omega_min))
    row["saturated"] = bool(sat.any())
    row["settled"] = bool(row["pos_err_max_m"] < SETTLED_POS_M and row["vel_mean_mps"] < SETTLED_VEL_MPS
                          and not row["saturated"])
    row["n_samples"] = int(len(rec))
    return row


def run_tunnel(
    vehicle: VehicleParams,
    aero=None,
    config: TunnelConfig | None = None,
    *,
    workers: int | None = 1,
    progress: Callable[[float], None] | None = None,
) -> tuple[pd.DataFrame, dict]:
    """Hold the vehicle at every condition of the sweep; one row of steady measurements per point.

    Parameters
    ----------
    vehicle : VehicleParams
        The vehicle in the tunnel (plant and, as the estimator's and controller's model, itself).
    aero : AeroParams, optional
        The plant's aerodynamics; default the vehicle preset's (:func:`aerowrench.aero.params.aero_preset`).
    config : TunnelConfig
    workers : int or None
        Processes to run points in parallel (None: one per CPU; 1: in this process).
    progress : callable, optional
        Called with the fraction done after each point.

    Returns
    -------
    (DataFrame, dict)
        The data set (columns in the module doc) and its metadata (vehicle, sweep, sensors;
        the plant's aerodynamics by preset name only).
    """
    from .params import AeroParams, aero_preset

    cfg = config or TunnelConfig()
    if aero is None:
        aero = aero_preset(vehicle.name)
    if not isinstance(aero, AeroParams):
        raise ParameterError("aero", f"must be an AeroParams, got {type(aero).__name__}")
    pts = tunnel_points(cfg)
    jobs = [_Job(vehicle, aero, cfg, p) for p in pts]
    rows: list[dict] = []
    nw = (os.cpu_count() or 1) if workers is None else int(workers)
    if nw <= 1 or len(jobs) < 4:
        for j in jobs:
            rows.append(_run_point(j))
            if progress is not None:
                progress(len(rows) / len(jobs))
    else:
        with ProcessPoolExecutor(max_workers=min(nw, len(jobs))) as ex:
            for r in ex.map(_run_point, jobs, chunksize=max(1, len(jobs) // (8 * nw))):
                rows.append(r)
                if progress is not None:
                    progress(len(rows) / len(jobs))
    df = pd.DataFrame(rows).sort_values("point").reset_index(drop=True)
    meta = {
        "kind": "aerowrench wind-tunnel data set",
        "vehicle": vehicle.to_dict(),
        "plant_aero_preset": aero.name,
        "hold": "closed-loop position hold (tracking controller + wrench estimator + sensors)",
        "config": cfg.to_dict(),
        "n_points": len(df),
        "n_settled": int(df["settled"].sum()),
    }
    return df, meta


def write_dataset(path: str | Path, df: pd.DataFrame, meta: dict) -> Path:
    """Write a tunnel data set as Parquet (metadata as JSON in the schema), atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ..atomic import atomic_path

    table = pa.Table.from_pandas(df, preserve_index=False)
    md = dict(table.schema.metadata or {})
    md[DATASET_META_KEY] = json.dumps(meta).encode()
    table = table.replace_schema_metadata(md)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return Path(path)


def read_dataset(path: str | Path) -> tuple[pd.DataFrame, dict]:
    """Read a tunnel data set written by :func:`write_dataset`; a file without its metadata is an error."""
    import pyarrow.parquet as pq

    from ..errors import LogError

    try:
        table = pq.read_table(path)
    except (OSError, ValueError) as e:
        raise LogError(f"{path}: not a readable Parquet file ({e})") from None
    md = table.schema.metadata or {}
    if DATASET_META_KEY not in md:
        raise LogError(f"{path}: no wind-tunnel metadata (not written by 'aerowrench wind-tunnel')")
    return table.to_pandas(), json.loads(md[DATASET_META_KEY])



# ---------------------------------------------------------------------------------------------- fit

def _prepare(df: pd.DataFrame, n: int) -> dict:
    """What the fit may use of each row: measurements and the tunnel's set wind (no plant internals)."""
    from ..rotations import quat_to_rotmat

    q = df[[f"meas_q_WB_{c}" for c in WXYZ]].to_numpy()
    R = quat_to_rotmat(q)
    v_r_W = df[[f"meas_v_W_{c}" for c in XYZ]].to_numpy() - df[[f"wind_W_{c}" for c in XYZ]].to_numpy()
    load_W = np.zeros((len(df), 3))
    load_W[:, 2] = df["load_N"].to_numpy()
    f_W = df[[f"est_f_ext_W_{c}" for c in XYZ]].to_numpy() - load_W
    return {
        "q": q, "R": R, "v_r_W": v_r_W, "v_r_B": np.einsum("kji,kj->ki", R, v_r_W),
        "f_W": f_W, "f_B": np.einsum("kji,kj->ki", R, f_W),
        "omega": df[[f"meas_omega_{i}" for i in range(n)]].to_numpy(),
        "power": df[[f"meas_power_{i}" for i in range(n)]].to_numpy(),
    }


def _split(df: pd.DataFrame, holdout: float, seed: int) -> np.ndarray:
    """True for held-out rows: whole (speed, direction) conditions, drawn with ``seed``."""
    key = df["speed"].round(6).astype(str) + "/" + np.where(df["speed"] > 0, df["direction_from"].round(6), 0
                                                             ).astype(str)
    conds = np.array(sorted(set(key)))
    rng = np.random.default_rng(seed)
    m = int(round(holdout * len(conds)))
    test = set(rng.choice(conds, size=m, replace=False)) if m > 0 else set()
    return key.isin(test).to_numpy()


def fit_aero(
    dataset,
    vehicle: VehicleParams | None = None,
    *,
    holdout: float = 0.25,
    seed: int = 0,
    mlp: bool = True,
    hidden: int = 32,
):
    """Identify the estimator's aerodynamic model (:class:`aerowrench.aero.model.EstimatorAeroModel`).

    Uses only what the tunnel measured and the wind it set; never the plant's coefficients.

    1. **Force** (linear least squares with ``d, C_D A, k_λ >= 0``, scipy ``lsq_linear``) on the
       estimator's external force in the body frame (the known extra weight removed), against
       ``-(Σϖ) diag(d_xy, d_xy, d_z) v_r_B - ½ρ C_D A ‖v_r‖ v_r_B + (0, 0, -Σ ΔT_i)``,
       ``ΔT_i = k_λ ϖ_i (v_h0,i - v_i - V_c)``, ``v_i`` from Glauert's equation at that thrust
       (:meth:`~aerowrench.aero.model.EstimatorAeroModel.rotor_inflow`; four outer passes, as the
       regressor of ``k_λ`` depends on ``k_λ`` through ``v_i``), air density 1.225 kg/m³ (known,
       not fitted).
    2. **Power** (linear least squares) on the measured electrical powers against
       ``P_idle + T_i (v_i + V_c)/η`` with the thrust of step 1.
    3. **MLP** (SPEC §6 eq. 15; scikit-learn ``MLPRegressor``, one tanh hidden layer of ``hidden``
       units, L-BFGS, inputs and outputs standardised) from the features of
       :meth:`~aerowrench.aero.model.EstimatorAeroModel.mlp_features` to the airspeed in the body frame.

    All three are fitted on the training conditions only; ``holdout`` of the (speed, direction)
    conditions (whole, all their vertical winds and loads) are kept out and used for the
    comparison in ``model.report["comparison"]`` (:func:`compare_airspeed`). Points that did not
    settle are left out.

    Parameters
    ----------
    dataset : (DataFrame, dict) or path
        From :func:`run_tunnel` / :func:`read_dataset`.
    vehicle : VehicleParams, optional
        The estimator's vehicle model (k_f, rotor radius and positions); default from the metadata.
    holdout : float
        Fraction of conditions held out (0 <= holdout < 1).
    seed : int
        Seed of the split and of the MLP's initial weights.
    mlp : bool
        Train the MLP (needs scikit-learn).
    hidden : int
        Hidden units of the MLP.
    """
    from scipy.optimize import lsq_linear

    from .model import EstimatorAeroModel, MLPAirspeed
    from .rotor import RHO_SEA_LEVEL

    if isinstance(dataset, str | Path):
        dataset = read_dataset(dataset)
    df, meta = dataset
    if vehicle is None:
        vehicle = VehicleParams.from_dict(meta["vehicle"])
    if not (0.0 <= holdout < 1.0):
        raise ParameterError("holdout", f"must be in [0, 1), got {holdout!r}")
    df = df[df["settled"]].reset_index(drop=True)
    if len(df) < 8:
        raise ParameterError("dataset", f"only {len(df)} settled points: too few to fit")
    n = vehicle.n_rotors
    test = _split(df, holdout, seed)
    tr = ~test
    if tr.sum() < 6:
        raise ParameterError("holdout", "leaves fewer than 6 training points")
    model = EstimatorAeroModel(vehicle=vehicle.name, rho=RHO_SEA_LEVEL, k_f=vehicle.k_f,
                               rotor_area=vehicle.rotor_area, rotor_positions=vehicle.r_B.copy(),
                               d_xy=0.0, d_z=0.0, cd_area=0.0, k_inflow=0.0, eta=1.0, p_idle=0.0)
    d = _prepare(df, n)
    v, w, f = d["v_r_B"][tr], np.abs(d["omega"][tr]), d["f_B"][tr]
    Om = w.sum(1)
    sp = np.linalg.norm(v, axis=1)
    half_rho = 0.5 * model.rho
    K = len(v)
    # unknowns (d_xy, d_z, C_D A, k_λ); rows x, y, z of every point. The thrust-change regressor
    # depends on k_λ through v_i: a few outer passes, starting from v_i at the nominal thrust.
    A = np.zeros((3 * K, 4))
    A[0::3, 0] = -Om * v[:, 0]
    A[1::3, 0] = -Om * v[:, 1]
    A[2::3, 1] = -Om * v[:, 2]
    for j in range(3):
        A[j::3, 2] = -half_rho * sp * v[:, j]
    b = f.reshape(-1)
    k_l = 0.0
    for _ in range(4):
        _, vh0, vi, V_c = model.rotor_inflow(w, v, k_inflow=k_l)
        A[2::3, 3] = -np.sum(w * (vh0 - vi - V_c[:, None]), axis=1)
        scale = np.maximum(np.abs(A).max(0), 1e-30)
        sol = lsq_linear(A / scale, b, bounds=(0.0, np.inf))
        d_xy, d_z, cd_area, k_l = sol.x / scale
    model.d_xy, model.d_z, model.cd_area, model.k_inflow = float(d_xy), float(d_z), float(cd_area), float(k_l)
    f_res = f - model.force_B(w, v)
    # power: P = p_idle + (1/eta) P_a
    Pa = model.aero_power(w, v).reshape(-1)
    P = d["power"][tr].reshape(-1)
    coef, *_ = np.linalg.lstsq(np.column_stack([np.ones_like(Pa), Pa]), P, rcond=None)
    p_idle, inv_eta = float(coef[0]), float(coef[1])
    if not inv_eta > 0:
        raise ParameterError("dataset", "the power data do not determine a positive efficiency")
    model.p_idle, model.eta = p_idle, 1.0 / inv_eta
    p_res = P - model.power_el(w, v).reshape(-1)
    report = {
        "n_points": int(len(df)), "n_train": int(tr.sum()), "n_test": int(test.sum()),
        "holdout": holdout, "seed": seed,
        "force_residual_rms_N": [float(x) for x in np.sqrt(np.mean(f_res**2, axis=0))],
        "power_residual_rms_W": float(np.sqrt(np.mean(p_res**2))),
        "plant_aero_preset": meta.get("plant_aero_preset"),
        # the model is valid where it was fitted: the observer flags airspeeds beyond this
        "airspeed_max_m_s": float(np.linalg.norm(d["v_r_B"], axis=1).max()),
    }
    if mlp:
        try:
            from sklearn.neural_network import MLPRegressor
        except ImportError:  # pragma: no cover - optional dependency
            raise ParameterError("mlp", "needs scikit-learn: pip install 'aerowrench[ml]'") from None
        U = EstimatorAeroModel.mlp_features(d["omega"], d["power"], d["q"], d["f_W"])
        x_mean, x_scale = U[tr].mean(0), U[tr].std(0)
        x_scale = np.where(x_scale > 1e-12, x_scale, 1.0)
        y = d["v_r_B"]
        y_scale = np.maximum(y[tr].std(0), 1e-6)
        reg = MLPRegressor(hidden_layer_sizes=(hidden,), activation="tanh", solver="lbfgs", alpha=1e-4,
                           max_iter=5000, tol=1e-8, random_state=seed)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            reg.fit((U[tr] - x_mean) / x_scale, y[tr] / y_scale)
        names = ([f"meas_omega_{i}" for i in range(n)] + [f"meas_power_{i}" for i in range(n)]
                 + ["g_B_x", "g_B_y", "g_B_z", "f_ext_B_x", "f_ext_B_y", "f_ext_B_z"])
        model.mlp = MLPAirspeed(reg.coefs_[0].T.copy(), reg.intercepts_[0].copy(), reg.coefs_[1].T.copy(),
                                reg.intercepts_[1].copy(), x_mean, x_scale, y_scale, tuple(names))
        report["mlp"] = {"hidden": hidden, "activation": "tanh", "solver": "lbfgs", "alpha": 1e-4,
                         "iterations": int(reg.n_iter_),
                         "warnings": sorted({str(w.message).splitlines()[0] for w in caught})}
    model.report = report
    if test.any():
        report["comparison"] = compare_airspeed(model, df[test].reset_index(drop=True), n)
    return model


def compare_airspeed(model, df: pd.DataFrame, n: int, min_speed: float = 2.0) -> list[dict]:
    """Airspeed from each of the model's methods against the tunnel's, on the rows of ``df``.

    Methods: ``force`` (invert the force model on the estimated external force; SPEC §6 method A),
    ``force+power`` (force and rotor powers together, nonlinear least squares), ``mlp`` (eq. 15).
    Per method: RMSE of the airspeed vector (m/s), RMSE of the speed ``‖v_r‖`` (m/s), and the
    mean and largest error of the horizontal direction (rad) over points with horizontal
    airspeed above ``min_speed``.
    """
    d = _prepare(df, n)
    v_true = d["v_r_B"]
    est = {"force": model.airspeed_from_force(d["f_B"], d["omega"]),
           "force+power": model.airspeed_from_force(d["f_B"], d["omega"], d["power"])}
    if model.mlp is not None:
        est["mlp"] = model.airspeed_mlp(d["omega"], d["power"], d["q"], d["f_W"])
    R = d["R"]
    tw = np.einsum("kij,kj->ki", R, v_true)
    fast = np.hypot(tw[:, 0], tw[:, 1]) > min_speed
    rows = []
    for name, vB in est.items():
        ew = np.einsum("kij,kj->ki", R, vB)
        dang = np.angle(np.exp(1j * (np.arctan2(ew[:, 1], ew[:, 0]) - np.arctan2(tw[:, 1], tw[:, 0]))))
        rows.append({
            "method": name, "n": int(len(df)),
            "airspeed_rmse_mps": float(np.sqrt(np.mean(np.sum((vB - v_true) ** 2, axis=1)))),
            "speed_rmse_mps": float(np.sqrt(np.mean((np.linalg.norm(vB, axis=1)
                                                     - np.linalg.norm(v_true, axis=1)) ** 2))),
            "direction_err_mean_rad": float(np.mean(np.abs(dang[fast]))) if fast.any() else math.nan,
            "direction_err_max_rad": float(np.max(np.abs(dang[fast]))) if fast.any() else math.nan,
            "n_direction": int(fast.sum()),
        })
    return rows


def comparison_table(rows: list[dict]) -> str:
    """The held-out comparison as a Markdown table (directions in degrees for reading)."""
    out = ["| method | points | airspeed RMSE (m/s) | speed RMSE (m/s) | direction error mean / max (°) |",
           "|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['method']} | {r['n']} | {r['airspeed_rmse_mps']:.3f} | {r['speed_rmse_mps']:.3f} | "
                   f"{math.degrees(r['direction_err_mean_rad']):.1f} / "
                   f"{math.degrees(r['direction_err_max_rad']):.1f} |")
    return "\n".join(out)
