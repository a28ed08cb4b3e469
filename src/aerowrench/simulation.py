"""The simulation harness: plant + sensors + estimator + detectors + controller.

The harness alone holds the truth: it samples the disturbances, asks the
plant for the true state and wrench, makes measurements from them, and hands
only the measurements to the estimator, detectors and controller. It logs
everything (see :mod:`aerowrench.schema`) and computes the metrics.

Timing within one control period ``[t_k, t_k + dt_control)``: the truth and
the measurements are taken at ``t_k``; the estimator, detectors and
controller run on them; the rotor command is then held over the period's
``dt_control / dt_physics`` physics steps.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from . import schema
from .control import SEED_GAINS, ControllerGains, TrackingController
from .detection import Chi2Detector, SeedDetector, calibrate_noise
from .disturbances import DisturbanceSet
from .dynamics import RigidBodyPlant, hover_state
from .errors import ParameterError
from .estimation import ESTIMATORS, EstimatorGains, make_estimator
from .sensors import REALISTIC, SensorModel, SensorParams
from .vehicle import VehicleParams

__all__ = ["SimConfig", "SimResult", "simulate"]


@dataclass(frozen=True)
class SimConfig:
    """Settings of one simulated run (validated on creation).

    Parameters
    ----------
    duration : float
        Simulated time (s).
    dt_physics : float
        Physics step (s), default 1 ms.
    dt_control : float
        Control, sensor and estimator period (s), an integer multiple of
        ``dt_physics``; seed: 0.01 s.
    estimator : {"momentum", "acceleration", "hybrid"}
    estimator_gains : EstimatorGains
    controller_gains : ControllerGains
    sensors : SensorParams
    seed : int
        Seed of the sensor noise (disturbance seeds live in the disturbances).
    false_alarm_rate : float
        Design false-alarm rate of the chi-square detector (1/s).
    min_force, min_torque : float
        Detection floors of the chi-square detector (N, N·m).
    seed_threshold : float
        Threshold of the seed detector (N·m).
    initial_position : 3 floats or None
        Start position (m, NED); None starts on the reference.
    log_physics : bool
        Also keep the truth at every physics step (``SimResult.physics``).
    """

    duration: float = 20.0
    dt_physics: float = 1e-3
    dt_control: float = 1e-2
    estimator: str = "hybrid"
    estimator_gains: EstimatorGains = field(default_factory=EstimatorGains)
    controller_gains: ControllerGains = SEED_GAINS
    sensors: SensorParams = REALISTIC
    seed: int = 0
    false_alarm_rate: float = 1.0 / 3600.0
    min_force: float = 0.05
    min_torque: float = 0.005
    seed_threshold: float = 0.2
    initial_position: tuple[float, float, float] | None = None
    log_physics: bool = False

    def __post_init__(self):
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ParameterError("SimConfig.duration", f"must be > 0 s, got {self.duration!r}")
        if not (math.isfinite(self.dt_physics) and 1e-5 <= self.dt_physics <= 0.01):
            raise ParameterError("SimConfig.dt_physics",
                                 f"must be within [1e-5, 0.01] s, got {self.dt_physics!r}")
        if not (math.isfinite(self.dt_control) and self.dt_physics <= self.dt_control <= 0.1):
            raise ParameterError("SimConfig.dt_control",
                                 f"must be within [dt_physics, 0.1] s, got {self.dt_control!r}")
        ratio = self.dt_control / self.dt_physics
        if abs(ratio - round(ratio)) > 1e-6:
            raise ParameterError("SimConfig.dt_control",
                                 f"must be an integer multiple of dt_physics ({self.dt_physics})")
        if self.estimator not in ESTIMATORS:
            raise ParameterError("SimConfig.estimator",
                                 f"unknown estimator {self.estimator!r}; known: {', '.join(ESTIMATORS)}")
        self.controller_gains.check_rate(self.dt_control)

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return int(round(self.dt_control / self.dt_physics))


@dataclass
class SimResult:
    """What a run produces: the log, the metrics, and (optionally) the 1 kHz truth."""

    log: pd.DataFrame
    metrics: dict
    physics: pd.DataFrame | None = None
    info: dict = field(default_factory=dict)


def simulate(
    vehicle: VehicleParams,
    trajectory,
    disturbances=(),
    config: SimConfig | None = None,
    *,
    estimator_vehicle: VehicleParams | None = None,
    plant=None,
    progress: Callable[[float], None] | None = None,
    noise_covariance: np.ndarray | None = None,
) -> SimResult:
    """Run one closed-loop simulation.

    Parameters
    ----------
    vehicle : VehicleParams
        The true vehicle (the plant's).
    trajectory : object with ``sample(t) -> (p, v, a, yaw)``
    disturbances : DisturbanceSet or sequence of disturbances
    config : SimConfig
    estimator_vehicle : VehicleParams, optional
        The model the estimator and controller use (default: the true one).
    plant : Plant, optional
        Default :class:`~aerowrench.dynamics.RigidBodyPlant`.
    progress : callable, optional
        Called with the fraction done (0-1) about 100 times per run.
    noise_covariance : (6, 6), optional
        Chi-square detector covariance; default from :func:`calibrate_noise`.

    Returns
    -------
    SimResult
    """
    from .metrics import compute_metrics

    cfg = config or SimConfig()
    model = estimator_vehicle or vehicle
    dist = disturbances if isinstance(disturbances, DisturbanceSet) else DisturbanceSet(disturbances)
    plant = plant or RigidBodyPlant(vehicle, cfg.dt_physics)
    n = vehicle.n_rotors
    dtc, S = cfg.dt_control, cfg.substeps
    K = int(round(cfg.duration / dtc))
    t_ctrl = np.arange(K) * dtc
    t_phys = np.arange(K * S) * cfg.dt_physics

    ref_p, ref_v, ref_a, ref_yaw = trajectory.sample(t_ctrl)
    F_W, F_B, M_B, M_c = dist.sample(t_phys)
    D = F_W.shape[1]
    F_W = F_W.reshape(K, S, D, 3)
    F_B = F_B.reshape(K, S, D, 3)
    M_B = M_B.reshape(K, S, 3)
    M_c = M_c.reshape(K, S, 3)
    P_B = dist.P_B

    p0 = ref_p[0] if cfg.initial_position is None else np.asarray(cfg.initial_position, float)
    x0, om0 = hover_state(vehicle, p0, float(ref_yaw[0]))
    plant.reset(x0, om0)

    sensors = SensorModel(cfg.sensors, n, seed=cfg.seed)
    est = make_estimator(cfg.estimator, model, cfg.estimator_gains)
    ctrl = TrackingController(model, cfg.controller_gains)
    if noise_covariance is None:
        noise_covariance = calibrate_noise(cfg.estimator, model, cfg.sensors,
                                           cfg.estimator_gains, dtc)
    detectors = [
        SeedDetector(cfg.seed_threshold),
        Chi2Detector(noise_covariance, dtc, cfg.false_alarm_rate, cfg.min_force, cfg.min_torque),
    ]

    cols = schema.columns(n) + [c for d in detectors for c in schema.detector_columns(d.name)]
    idx = {c: i for i, c in enumerate(cols)}
    L = np.zeros((K, len(cols)))
    phys = [] if cfg.log_physics else None

    def put(base, k, v):
        i = idx[base]
        v = np.atleast_1d(v)
        L[k, i:i + v.shape[0]] = v

    is_contact = dist.is_contact
    any_dist = (np.abs(F_W).sum((2, 3)) + np.abs(F_B).sum((2, 3)) + np.abs(M_B).sum(2)) > 0
    contact_on = (np.abs(F_W[:, :, is_contact]).sum((2, 3)) + np.abs(F_B[:, :, is_contact]).sum((2, 3))
                  + np.abs(M_c).sum(2)) > 0
    f_hat = np.zeros(3)
    m_hat = np.zeros(3)
    report_every = max(1, K // 100)
    wall0 = time.perf_counter()
    for k in range(K):
        t = t_ctrl[k]
        tr = plant.observe(F_W[k, 0], F_B[k, 0], P_B, M_B[k, 0], is_contact, M_c[k, 0])
        x = tr.x
        meas = sensors.measure(t, dtc, x[0:3], x[3:6], x[6:10], x[10:13], tr.acc_B, tr.omega)
        f_hat, m_hat = est.update(meas, dtc)
        T, m_cmd, om_cmd = ctrl((ref_p[k], ref_v[k], ref_a[k], ref_yaw[k]), meas, f_hat, m_hat)
        L[k, 0] = t
        put("true_p_W_x", k, x[0:3])
        put("true_v_W_x", k, x[3:6])
        put("true_q_WB_w", k, x[6:10])
        put("true_w_B_x", k, x[10:13])
        put("true_omega_0", k, tr.omega)
        put("true_f_ext_W_x", k, tr.f_ext_W)
        put("true_m_ext_B_x", k, tr.m_ext_B)
        put("true_f_contact_W_x", k, tr.f_contact_W)
        put("true_m_contact_B_x", k, tr.m_contact_B)
        L[k, idx["true_contact"]] = contact_on[k, 0]
        L[k, idx["true_disturbed"]] = any_dist[k, 0]
        put("ref_p_W_x", k, ref_p[k])
        put("ref_v_W_x", k, ref_v[k])
        put("ref_a_W_x", k, ref_a[k])
        L[k, idx["ref_yaw"]] = ref_yaw[k]
        put("meas_acc_B_x", k, meas.acc_B)
        put("meas_gyro_B_x", k, meas.gyro_B)
        put("meas_omega_0", k, meas.omega)
        put("meas_p_W_x", k, meas.p_W)
        put("meas_v_W_x", k, meas.v_W)
        put("meas_q_WB_w", k, meas.q_WB)
        L[k, idx["cmd_thrust"]] = T
        put("cmd_m_B_x", k, m_cmd)
        put("cmd_omega_0", k, om_cmd)
        put("est_f_ext_W_x", k, f_hat)
        put("est_m_ext_B_x", k, m_hat)
        for d in detectors:
            stat, thr, flag = d.update(f_hat, m_hat, m_cmd)
            put(f"det_{d.name}_stat", k, [stat, thr, flag])
        out = plant.step(om_cmd, F_W[k], F_B[k], P_B, M_B[k], record=cfg.log_physics)
        if phys is not None:
            phys.append(out)
        if progress is not None and (k % report_every == 0 or k == K - 1):
            progress((k + 1) / K)
    wall = time.perf_counter() - wall0

    log = pd.DataFrame(L, columns=cols)
    for c in ["true_contact", "true_disturbed"] + [f"det_{d.name}_flag" for d in detectors]:
        log[c] = log[c].astype(bool)
    physics = None
    if phys is not None:
        physics = _physics_log(np.concatenate([p[0] for p in phys]), np.concatenate([p[1] for p in phys]),
                               t_phys, x0, om0, F_W, F_B, P_B, M_B, n)
    info = {
        "wall_time_s": wall,
        "steps": K,
        "substeps": S,
        "onsets": dist.onsets(),
        "contact_onsets": dist.onsets("contact"),
        "estimator": cfg.estimator,
        "vehicle": vehicle.name,
        "plant": getattr(plant, "name", type(plant).__name__),
        "chi2_threshold": detectors[1].threshold,
    }
    metrics = compute_metrics(log, cfg, info)
    return SimResult(log, metrics, physics, info)


def _physics_log(X, OM, t, x0, om0, F_W, F_B, P_B, M_B, n):
    """Truth at every physics step: states recorded after each step, shifted to step starts."""
    from .dynamics import external_wrench

    X = np.concatenate([x0[None], X[:-1]])
    OM = np.concatenate([om0[None], OM[:-1]])
    S = F_W.shape[1]
    KS = X.shape[0]
    fW, mB = external_wrench(X[:, 6:10], F_W.reshape(KS, -1, 3), F_B.reshape(KS, -1, 3), P_B,
                             M_B.reshape(KS, 3))
    del S
    data = {"t": t}
    for j, c in enumerate(schema.expand("true_p_W", schema.XYZ, n)
                          + schema.expand("true_v_W", schema.XYZ, n)
                          + schema.expand("true_q_WB", schema.WXYZ, n)
                          + schema.expand("true_w_B", schema.XYZ, n)):
        data[c] = X[:, j]
    for i in range(n):
        data[f"true_omega_{i}"] = OM[:, i]
    for j, c in enumerate(schema.expand("true_f_ext_W", schema.XYZ, n)):
        data[c] = fW[:, j]
    for j, c in enumerate(schema.expand("true_m_ext_B", schema.XYZ, n)):
        data[c] = mB[:, j]
    return pd.DataFrame(data)
