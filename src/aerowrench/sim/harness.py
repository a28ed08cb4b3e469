"""The simulation harness: plant + sensors + estimator + detectors + controller.

The harness alone holds the truth: it samples the disturbances, asks the
plant for the true state and wrench, makes measurements from them, and hands
only the measurements to the estimator, detectors and controller. It logs
everything (see :mod:`aerowrench.sim.schema`) and computes the metrics.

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

from ..contact.detection import Chi2Detector, SeedDetector, calibrate_noise
from ..control.tracking import SEED_GAINS, ControllerGains, TrackingController
from ..errors import ParameterError
from ..estimation.wrench import ESTIMATORS, EstimatorGains, make_estimator
from ..plant.disturbances import DisturbanceSet
from ..plant.dynamics import RigidBodyPlant, hover_state
from ..sensors import REALISTIC, SensorModel, SensorParams
from ..vehicle import VehicleParams
from . import schema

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
    wind=None,
    aero=None,
    localiser=None,
    wind_estimator=None,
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
        Default :class:`~aerowrench.plant.dynamics.RigidBodyPlant`.
    progress : callable, optional
        Called with the fraction done (0-1) about 100 times per run.
    noise_covariance : (6, 6), optional
        Chi-square detector covariance; default from :func:`calibrate_noise`.
    wind : WindField, optional
        Anything with ``velocity_W(t) -> (..., 3)`` (m/s, world NED; :mod:`aerowrench.aero.wind`),
        sampled up front at every physics step and held over it (zero-order hold, like the
        disturbances). Needs a plant with aerodynamics.
    aero : AeroParams, optional
        Aerodynamics of the default plant (``plant`` not given). With ``wind`` and no
        ``aero``, the vehicle preset's own (:func:`aerowrench.aero.params.aero_preset` of
        ``vehicle.name``).
    wind_estimator : WindEstimator, optional
        Online wind estimation and discrimination (:mod:`aerowrench.estimation.wind`): its
        aerodynamic model becomes a known term of the wrench estimator, whose output is then
        the contact wrench; the detectors test that remainder, and the force-innovation test
        (``det_nis_*``) joins them in ``det_contact_*`` (chi2 or nis), which gates the filter's
        force measurement. The controller compensates the total (aero + contact).
    localiser : ContactLocaliser or True, optional
        Contact localisation (SPEC §6, :mod:`aerowrench.contact.localisation`) on the
        estimated wrench while the chi-square detector flags a contact; True
        builds one on the plant's hull (``plant.hull``, the MuJoCo plant) or the
        vehicle's default hull. Adds the localisation columns and metrics.

    Returns
    -------
    SimResult
    """
    from .metrics import compute_metrics

    cfg = config or SimConfig()
    model = estimator_vehicle or vehicle
    dist = disturbances if isinstance(disturbances, DisturbanceSet) else DisturbanceSet(disturbances)
    if plant is None:
        if aero is None and wind is not None:
            from ..aero.params import aero_preset

            aero = aero_preset(vehicle.name)
        plant = RigidBodyPlant(vehicle, cfg.dt_physics, aero=aero)
    elif aero is not None:
        raise ParameterError("aero", "give the aerodynamics to the plant itself when passing plant=")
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
    if wind is not None:
        if getattr(plant, "aero", True) is None:
            raise ParameterError("wind", "the plant has no aerodynamics (RigidBodyPlant(..., aero=...))")
        W = np.asarray(wind.velocity_W(t_phys), dtype=float)
        if W.shape != (K * S, 3) or not np.all(np.isfinite(W)):
            raise ParameterError("wind", f"velocity_W(t) must give finite (len(t), 3) values, got {W.shape}")
        W = W.reshape(K, S, 3)
    else:
        W = np.zeros((K, S, 3))
    wind_now = (lambda k: {}) if wind is None else (lambda k: {"wind_W": W[k, 0]})
    wind_step = (lambda k: {}) if wind is None else (lambda k: {"wind_W": W[k]})

    p0 = ref_p[0] if cfg.initial_position is None else np.asarray(cfg.initial_position, float)
    x0, om0 = hover_state(vehicle, p0, float(ref_yaw[0]))
    plant.reset(x0, om0)

    sensors = SensorModel(cfg.sensors, n, seed=cfg.seed)
    west = wind_estimator
    est = make_estimator(cfg.estimator, model, cfg.estimator_gains,
                         model_wrench=None if west is None else west.model_wrench)
    if west is not None:
        west.reset()
    ctrl = TrackingController(model, cfg.controller_gains)
    if noise_covariance is None:
        noise_covariance = calibrate_noise(cfg.estimator, model, cfg.sensors,
                                           cfg.estimator_gains, dtc)
    detectors = [
        SeedDetector(cfg.seed_threshold),
        Chi2Detector(noise_covariance, dtc, cfg.false_alarm_rate, cfg.min_force, cfg.min_torque),
    ]
    det_names = [d.name for d in detectors] + (["nis", "power", "contact"] if west is not None else [])

    loc = _make_localiser(localiser, plant, vehicle)
    tr0 = plant.observe(F_W[0, 0], F_B[0, 0], P_B, M_B[0, 0], dist.is_contact, M_c[0, 0], **wind_now(0))
    has_power = tr0.power is not None
    cols = (schema.columns(n, optional=has_power, localisation=loc is not None, wind=west is not None)
            + [c for d in det_names for c in schema.detector_columns(d)])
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
    any_dist |= np.abs(W).sum(2) > 0
    f_hat = np.zeros(3)
    m_hat = np.zeros(3)
    contact_prev = False
    if west is not None:
        wp = west.params
        thr_chi2 = detectors[1].threshold
        # a remainder of min_contact_force alone on one axis reaches the threshold
        floors = np.repeat([wp.min_contact_force**2, wp.min_contact_torque**2], 3)
        var0 = detectors[1].variances + floors / thr_chi2
        rel2 = wp.model_rel_force**2
        i_wind, i_det = idx["est_wind_W_x"], idx["det_seed_stat"]
        assert cols[i_wind + 14] == "est_m_contact_B_z" and cols[i_det + 14] == "det_contact_flag"
    report_every = max(1, K // 100)
    wall0 = time.perf_counter()
    for k in range(K):
        t = t_ctrl[k]
        tr = tr0 if k == 0 else plant.observe(F_W[k, 0], F_B[k, 0], P_B, M_B[k, 0], is_contact, M_c[k, 0],
                                              **wind_now(k))
        x = tr.x
        meas = sensors.measure(t, dtc, x[0:3], x[3:6], x[6:10], x[10:13], tr.acc_B, tr.omega, tr.power)
        if west is not None:
            w_hat = west.update(meas, contact_prev)
        f_hat, m_hat = est.update(meas, dtc)
        if west is not None:
            f_c, m_c = f_hat, m_hat  # the remainder is the contact wrench
            f_hat, m_hat = f_c + west.f_aero_W, m_c + west.m_aero_B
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
        if tr.f_aero_W is not None:
            put("true_f_aero_W_x", k, tr.f_aero_W)
            put("true_m_aero_B_x", k, tr.m_aero_B)
        put("true_wind_W_x", k, W[k, 0])
        if has_power:
            put("true_power_0", k, tr.power)
            put("true_aero_power_0", k, tr.aero_power)
            put("meas_power_0", k, meas.power)
        # the plant's own contacts and loads (MuJoCo) count too; for the built-in plant they add nothing
        f_other = tr.f_ext_W if tr.f_aero_W is None else tr.f_ext_W - tr.f_aero_W
        m_other = tr.m_ext_B if tr.m_aero_B is None else tr.m_ext_B - tr.m_aero_B
        L[k, idx["true_contact"]] = contact_on[k, 0] or _nonzero(tr.f_contact_W, tr.m_contact_B)
        L[k, idx["true_disturbed"]] = any_dist[k, 0] or _nonzero(f_other, m_other)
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
        if west is None:
            for d in detectors:
                stat, thr, flag = d.update(f_hat, m_hat, m_cmd)
                put(f"det_{d.name}_stat", k, [stat, thr, flag])
        else:
            fa, ma = west.f_aero_W, west.m_aero_B
            L[k, i_wind:i_wind + 15] = np.concatenate((w_hat, fa, ma, f_c, m_c))
            armed = t >= wp.arm_time
            # seed eq. 23-26 with the aerodynamic torque model: residual m_aero - m̂_ext = -m̂_contact
            s_stat = math.sqrt(m_c[0] ** 2 + m_c[1] ** 2 + m_c[2] ** 2)
            # remainder test: the estimator's noise plus the model's own error (diagonal form)
            e = np.concatenate((f_c, m_c))
            am = np.concatenate((fa, ma))
            d2 = float(np.sum(e * e / (var0 + rel2 * am * am)))
            c_flag = armed and d2 > thr_chi2
            n_flag = armed and west.nis_force > west.gate
            p_flag = armed and wp.power_test and west.nis_power_avg > west.power_gate
            contact_prev = c_flag or n_flag or p_flag
            L[k, i_det:i_det + 15] = (s_stat, cfg.seed_threshold, armed and s_stat > cfg.seed_threshold,
                                     d2, thr_chi2, c_flag, west.nis_force, west.gate, n_flag,
                                     west.nis_power_avg, west.power_gate, p_flag,
                                     float(contact_prev), 0.5, contact_prev)
        if loc is not None:
            _localise(loc, put, k, tr, meas, f_hat, m_hat, bool(L[k, idx["det_chi2_flag"]]), dtc,
                      F_W[k, 0], F_B[k, 0], P_B, is_contact)
        out = plant.step(om_cmd, F_W[k], F_B[k], P_B, M_B[k], record=cfg.log_physics, **wind_step(k))
        if phys is not None:
            phys.append(out)
        if progress is not None and (k % report_every == 0 or k == K - 1):
            progress((k + 1) / K)
    wall = time.perf_counter() - wall0

    log = pd.DataFrame(L, columns=cols)
    for c in ["true_contact", "true_disturbed"] + [f"det_{d}_flag" for d in det_names]:
        log[c] = log[c].astype(bool)
    physics = None
    if phys is not None:
        aero_plant = plant if getattr(plant, "aero", None) is not None else None
        physics = _physics_log(np.concatenate([p[0] for p in phys]), np.concatenate([p[1] for p in phys]),
                               t_phys, x0, om0, F_W, F_B, P_B, M_B, n, aero_plant, W)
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
        "discrimination": west is not None,
    }
    metrics = compute_metrics(log, cfg, info)
    if loc is not None:
        from ..contact.localisation import localisation_metrics

        metrics.update(localisation_metrics(log))
        info["hull_B"] = loc.hull.to_dict()
    return SimResult(log, metrics, physics, info)


def _nonzero(*vs, tol: float = 1e-9) -> bool:
    return any(bool(np.any(np.abs(v) > tol)) for v in vs)


def _make_localiser(localiser, plant, vehicle):
    """The harness's contact localiser (see ``simulate(localiser=...)``), reset; None if not asked for."""
    if localiser is None or localiser is False:
        return None
    from ..contact.localisation import ContactLocaliser, vehicle_hull

    if localiser is True:
        hull = getattr(plant, "hull", None)
        localiser = ContactLocaliser(hull if hull is not None else vehicle_hull(vehicle))
    localiser.reset()
    return localiser


def _localise(loc, put, k, tr, meas, f_hat_W, m_hat_B, flag, dt, F_W, F_B, P_B, is_contact):
    """One localisation sample: the estimate from the measured attitude, the truth from the plant."""
    from ..contact.localisation import disturbance_contact_point
    from ..rotations import quat_to_rotmat

    c_true = tr.contact_point_B
    if c_true is None:
        c_true = disturbance_contact_point(F_W, F_B, P_B, is_contact)
    put("true_contact_point_B_x", k, np.full(3, np.nan) if c_true is None else c_true)
    c_est, c_std = loc.step(quat_to_rotmat(meas.q_WB).T @ f_hat_W, m_hat_B, flag, dt)
    put("est_contact_point_B_x", k, c_est)
    put("est_contact_point_std_B_x", k, c_std)


def _physics_log(X, OM, t, x0, om0, F_W, F_B, P_B, M_B, n, aero_plant=None, W=None):
    """Truth at every physics step: states recorded after each step, shifted to step starts.

    With an aerodynamic built-in plant the aerodynamic wrench (included in the external
    one), the wind and the rotor powers are added (solved again along the states).
    """
    from ..plant.dynamics import aero_truth, external_wrench

    X = np.concatenate([x0[None], X[:-1]])
    OM = np.concatenate([om0[None], OM[:-1]])
    KS = X.shape[0]
    fW, mB = external_wrench(X[:, 6:10], F_W.reshape(KS, -1, 3), F_B.reshape(KS, -1, 3), P_B,
                             M_B.reshape(KS, 3))
    extra = {}
    if aero_plant is not None:
        W = W.reshape(KS, 3)
        a = aero_truth(aero_plant.params, aero_plant.aero, X, OM, W)
        fW = fW + a["f_aero_W"]
        mB = mB + a["m_aero_B"]
        for base, arr in (("true_f_aero_W", a["f_aero_W"]), ("true_m_aero_B", a["m_aero_B"]),
                          ("true_wind_W", W)):
            for j, c in enumerate(schema.expand(base, schema.XYZ, n)):
                extra[c] = arr[:, j]
        for base, arr in (("true_power", a["power"]), ("true_aero_power", a["aero_power"])):
            for i in range(n):
                extra[f"{base}_{i}"] = arr[:, i]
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
    data.update(extra)
    return pd.DataFrame(data)
