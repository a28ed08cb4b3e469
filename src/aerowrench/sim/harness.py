"""The simulation harness: plant → sensors → observer → controller → recorder.

The harness alone holds the truth: it samples the disturbances and the wind, asks the plant for
the true state and wrench, makes measurements from them, and hands only the measurements to the
observer (:class:`~aerowrench.observer.Observer`: wrench and wind estimation, discrimination,
detection, localisation) and to the controller. It records one log row per control step
(:class:`~aerowrench.sim.schema.Recorder`, see :mod:`aerowrench.sim.schema`) and computes the
metrics; it estimates nothing itself.

Timing within one control period ``[t_k, t_k + dt_control)``: the truth and the measurements are
taken at ``t_k``; the observer and the controller run on them; the rotor command is then held over
the period's ``dt_control / dt_physics`` physics steps.

This loop is the readable reference; ``simulate(..., compiled=True)`` flies the same loop in one
compiled call (:mod:`aerowrench.sim.compiled`, which also flies many vehicles at once).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .._memo import Memo
from ..contact.localisation import disturbance_contact_point
from ..control import SEED_GAINS, ControllerGains, TrackingController
from ..errors import ParameterError
from ..observer import Observer, ObserverConfig
from ..plant.disturbances import DisturbanceSet
from ..plant.dynamics import RigidBodyPlant, hover_state
from ..sensors import REALISTIC, SensorFault, SensorModel, SensorParams, apply_faults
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
        Control, sensor and observer period (s), an integer multiple of ``dt_physics``; seed: 0.01 s.
    observer : ObserverConfig
        The observer's settings (estimator and gains, detectors, wind estimation, localisation).
        Its nominal ``dt`` and sensor noise default to this run's ``dt_control`` and ``sensors``.
    controller_gains : ControllerGains
    sensors : SensorParams
    seed : int
        Seed of the sensor noise (disturbance seeds live in the disturbances).
    initial_position : 3 floats or None
        Start position (m, NED); None starts on the reference.
    log_physics : bool
        Also keep the truth at every physics step (``SimResult.physics``).
    faults : tuple of SensorFault
        Sensor faults injected into the measurements (NaN, dropout, spike, stuck); the observer's
        validity layer sees them as a real vehicle's would.
    wind_metrics_from : float
        Time (s, >= 0) from which the wind estimate's figures (``wind_rmse_m_s``,
        ``wind_speed_rmse_m_s``, ``wind_direction_err_deg``) count samples, besides the settling
        window: e.g. the hover after a manoeuvre. 0: the whole flight.
    """

    duration: float = 20.0
    dt_physics: float = 1e-3
    dt_control: float = 1e-2
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    controller_gains: ControllerGains = SEED_GAINS
    sensors: SensorParams = REALISTIC
    seed: int = 0
    initial_position: tuple[float, float, float] | None = None
    log_physics: bool = False
    faults: tuple = ()
    wind_metrics_from: float = 0.0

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
        wf = self.wind_metrics_from
        if not (isinstance(wf, int | float) and not isinstance(wf, bool) and math.isfinite(wf)
                and 0 <= wf < self.duration):
            raise ParameterError("SimConfig.wind_metrics_from",
                                 f"must be >= 0 s and before the end of the flight ({self.duration:g} s), "
                                 f"got {self.wind_metrics_from!r}")
        if not all(isinstance(f, SensorFault) for f in self.faults):
            raise ParameterError("SimConfig.faults", "must be SensorFault objects")
        if not isinstance(self.observer, ObserverConfig):
            raise ParameterError("SimConfig.observer", "must be an ObserverConfig")
        self.controller_gains.check_rate(self.dt_control)

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return int(round(self.dt_control / self.dt_physics))

    @property
    def estimator(self) -> str:
        """The observer's wrench estimator."""
        return self.observer.estimator

    @property
    def estimator_gains(self):
        return self.observer.gains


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
    aero_model=None,
    compiled: bool = False,
) -> SimResult:
    """Run one closed-loop simulation.

    Parameters
    ----------
    vehicle : VehicleParams
        The true vehicle (the plant's).
    trajectory : object with ``sample(t) -> (p, v, a, yaw)``
    disturbances : DisturbanceSet or sequence of disturbances
    config : SimConfig
        ``config.observer`` says what the observer does: its ``wind`` section turns on wind
        estimation and discrimination (the controller then compensates the total, aerodynamic +
        contact), its ``localisation`` section contact localisation on the hull (on the MuJoCo
        plant, the plant's own collision hull).
    estimator_vehicle : VehicleParams, optional
        The model the observer and controller use (default: the true one).
    plant : Plant, optional
        Default :class:`~aerowrench.plant.dynamics.RigidBodyPlant`.
    progress : callable, optional
        Called with the fraction done (0-1) about 100 times per run.
    noise_covariance : (6, 6), optional
        Chi-square detector covariance; default calibrated on ``config.sensors``.
    wind : WindField, optional
        Anything with ``velocity_W(t) -> (..., 3)`` (m/s, world NED; :mod:`aerowrench.aero.wind`),
        sampled up front at every physics step and held over it (zero-order hold, like the
        disturbances). Needs a plant with aerodynamics.
    aero : AeroParams, optional
        Aerodynamics of the default plant (``plant`` not given). With ``wind`` and no ``aero``,
        the vehicle preset's own (:func:`aerowrench.aero.params.aero_preset` of ``vehicle.name``).
    aero_model : EstimatorAeroModel, optional
        The observer's aerodynamic model, replacing the file named in ``config.observer.wind``.
    compiled : bool
        Fly the run in one compiled call (:mod:`aerowrench.sim.compiled`): the same log and
        metrics, many times faster. Where the run does not compile (another plant, a physics
        log, contact localisation, a neural-network wind method) it flies here, and
        ``info["compiled_reason"]`` says why.

    Returns
    -------
    SimResult
    """
    from .metrics import compute_metrics

    if compiled:
        from .compiled import _prepare, _result, _run_group

        run = _prepare(vehicle, trajectory, disturbances, config, estimator_vehicle=estimator_vehicle,
                       plant=plant, noise_covariance=noise_covariance, wind=wind, aero=aero,
                       aero_model=aero_model, progress=progress)
        if not isinstance(run, str):
            a, out, wall = _run_group([run])
            return _result(run, out, a, 0, wall)
        res = simulate(vehicle, trajectory, disturbances, config, estimator_vehicle=estimator_vehicle,
                       plant=plant, progress=progress, noise_covariance=noise_covariance, wind=wind,
                       aero=aero, aero_model=aero_model)
        res.info["compiled_reason"] = run
        return res
    cfg = config or SimConfig()
    model = estimator_vehicle or vehicle
    r = sample_run(vehicle, trajectory, disturbances, cfg, plant, aero, wind)
    plant, dist, K, S, t_ctrl, t_phys = r.plant, r.dist, r.K, r.S, r.t_ctrl, r.t_phys
    ref_p, ref_v, ref_a, ref_yaw = r.ref
    F_W, F_B, M_B, M_c, W, x0, om0 = r.F_W, r.F_B, r.M_B, r.M_c, r.W, r.x0, r.om0
    n, dtc, P_B = vehicle.n_rotors, cfg.dt_control, dist.P_B
    wind_now = (lambda k: {}) if wind is None else (lambda k: {"wind_W": W[k, 0]})
    wind_step = (lambda k: {}) if wind is None else (lambda k: {"wind_W": W[k]})
    plant.reset(x0, om0)

    sensors = SensorModel(cfg.sensors, n, seed=cfg.seed)
    ocfg = cfg.observer
    observer = Observer(ocfg, model, dt=dtc, sensors=cfg.sensors, noise_covariance=noise_covariance,
                        aero_model=aero_model,
                        hull=getattr(plant, "hull", None) if ocfg.localisation is not None else None)
    ctrl = TrackingController(model, cfg.controller_gains)
    localise = observer.localiser is not None

    tr0 = plant.observe(F_W[0, 0], F_B[0, 0], P_B, M_B[0, 0], dist.is_contact, M_c[0, 0], **wind_now(0))
    has_power = tr0.power is not None
    cols = (schema.columns(n, optional=has_power, localisation=localise,
                           wind=observer.wind_estimator is not None,
                           adapt=observer.wind_estimator is not None and observer.wind_estimator.adapting)
            + [c for d in observer.detector_names for c in schema.detector_columns(d)])
    rec = schema.Recorder(cols, K, n)
    phys = [] if cfg.log_physics else None

    is_contact = dist.is_contact
    any_dist = (np.abs(F_W).sum((2, 3)) + np.abs(F_B).sum((2, 3)) + np.abs(M_B).sum(2)) > 0
    contact_on = (np.abs(F_W[:, :, is_contact]).sum((2, 3)) + np.abs(F_B[:, :, is_contact]).sum((2, 3))
                  + np.abs(M_c).sum(2)) > 0
    any_dist |= np.abs(W).sum(2) > 0
    z3 = np.zeros(3)
    stuck: dict = {}
    report_every = max(1, K // 100)
    wall0 = time.perf_counter()
    for k in range(K):
        t = t_ctrl[k]
        tr = tr0 if k == 0 else plant.observe(F_W[k, 0], F_B[k, 0], P_B, M_B[k, 0], is_contact, M_c[k, 0],
                                              **wind_now(k))
        x = tr.x
        meas = sensors.measure(t, dtc, x[0:3], x[3:6], x[6:10], x[10:13], tr.acc_B, tr.omega, tr.power)
        if cfg.faults:
            meas = apply_faults(meas, cfg.faults, dtc, stuck)
        est = observer.step(meas, dtc)
        # the controller flies on the observer's accepted measurements, and compensates only a valid estimate
        f_comp, m_comp = (est.f_ext_W, est.m_ext_B) if est.valid else (z3, z3)
        T, m_cmd, om_cmd = ctrl((ref_p[k], ref_v[k], ref_a[k], ref_yaw[k]), observer.held_measurement,
                                f_comp, m_comp)
        row = _truth_row(tr, W[k, 0], contact_on[k, 0], any_dist[k, 0], has_power)
        if localise:
            c_true = tr.contact_point_B
            if c_true is None:
                c_true = disturbance_contact_point(F_W[k, 0], F_B[k, 0], P_B, is_contact)
            row["true_contact_point_B"] = np.full(3, np.nan) if c_true is None else c_true
        row.update(t=t, ref_p_W=ref_p[k], ref_v_W=ref_v[k], ref_a_W=ref_a[k], ref_yaw=ref_yaw[k],
                   meas_acc_B=meas.acc_B, meas_gyro_B=meas.gyro_B, meas_omega=meas.omega, meas_p_W=meas.p_W,
                   meas_v_W=meas.v_W, meas_q_WB=meas.q_WB, cmd_thrust=T, cmd_m_B=m_cmd, cmd_omega=om_cmd,
                   cmd_compensating=est.valid)
        if has_power:
            row["meas_power"] = meas.power
        row.update(est.values())
        rec.write(k, row)
        out = plant.step(om_cmd, F_W[k], F_B[k], P_B, M_B[k], record=cfg.log_physics, **wind_step(k))
        if phys is not None:
            phys.append(out)
        if progress is not None and (k % report_every == 0 or k == K - 1):
            progress((k + 1) / K)
    wall = time.perf_counter() - wall0

    log = rec.frame()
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
        "estimator": ocfg.estimator,
        "vehicle": vehicle.name,
        "plant": getattr(plant, "name", type(plant).__name__),
        "chi2_threshold": observer.chi2_threshold,
        "discrimination": observer.wind_estimator is not None,
        "observer": observer.describe(),
        # the observer as a file would say it, with the run's noise: what re-estimates the log offline
        "observer_config": ocfg if ocfg.noise is not None else ocfg.updated(noise=_noise_spec(cfg.sensors)),
    }
    metrics = compute_metrics(log, cfg, info)
    metrics.update(observer.stats())
    if localise:
        from ..contact.localisation import localisation_metrics

        metrics.update(localisation_metrics(log))
        info["hull_B"] = observer.hull.to_dict()
    return SimResult(log, metrics, physics, info)


@dataclass(frozen=True)
class RunSamples:
    """What one run flies, sampled up front: the plant, the clock, the reference, the disturbances,
    the wind and the initial state (shapes: ``K`` control steps of ``S`` physics steps, ``D``
    disturbance points)."""

    plant: object
    dist: DisturbanceSet
    K: int
    S: int
    t_ctrl: np.ndarray  # (K,) s
    t_phys: np.ndarray  # (K*S,) s
    ref: tuple  # (p (K, 3) m, v (K, 3) m/s, a (K, 3) m/s², yaw (K,) rad), world NED
    F_W: np.ndarray  # (K, S, D, 3) N, world
    F_B: np.ndarray  # (K, S, D, 3) N, body
    M_B: np.ndarray  # (K, S, 3) N·m, body
    M_c: np.ndarray  # (K, S, 3) N·m, the contact part of M_B
    W: np.ndarray  # (K, S, 3) m/s, wind, world NED (zeros without wind)
    x0: np.ndarray  # (13,) initial state
    om0: np.ndarray  # (n,) rad/s, initial rotor speeds


def sample_run(vehicle: VehicleParams, trajectory, disturbances, cfg: SimConfig, plant=None, aero=None,
               wind=None) -> RunSamples:
    """The inputs of one run, sampled as both the Python loop (:func:`simulate`) and the compiled one
    (:mod:`aerowrench.sim.compiled`) fly them (one implementation: the same run, the same numbers).

    ``plant`` None builds the built-in plant (with ``aero``, or the vehicle preset's aerodynamics when
    there is ``wind``); ``wind`` is sampled at every physics step (zero-order hold).
    """
    dist = disturbances if isinstance(disturbances, DisturbanceSet) else DisturbanceSet(disturbances)
    if plant is None:
        if aero is None and wind is not None:
            from ..aero.params import aero_preset

            aero = aero_preset(vehicle.name)
        plant = RigidBodyPlant(vehicle, cfg.dt_physics, aero=aero)
    elif aero is not None:
        raise ParameterError("aero", "give the aerodynamics to the plant itself when passing plant=")
    dtc, S = cfg.dt_control, cfg.substeps
    K = int(round(cfg.duration / dtc))
    t_ctrl = np.arange(K) * dtc
    t_phys = np.arange(K * S) * cfg.dt_physics
    ref = trajectory.sample(t_ctrl)
    F_W, F_B, M_B, M_c = dist.sample(t_phys)
    D = F_W.shape[1]
    if wind is not None:
        if getattr(plant, "aero", True) is None:
            raise ParameterError("wind", "the plant has no aerodynamics (RigidBodyPlant(..., aero=...))")
        W = np.asarray(wind.velocity_W(t_phys), dtype=float)
        if W.shape != (K * S, 3) or not np.all(np.isfinite(W)):
            raise ParameterError("wind", f"velocity_W(t) must give finite (len(t), 3) values, got {W.shape}")
        W = W.reshape(K, S, 3)
    else:
        W = np.zeros((K, S, 3))
    p0 = ref[0][0] if cfg.initial_position is None else np.asarray(cfg.initial_position, float)
    _share_derived(vehicle)
    x0, om0 = hover_state(vehicle, p0, float(ref[3][0]))
    return RunSamples(plant, dist, K, S, t_ctrl, t_phys, tuple(ref), F_W.reshape(K, S, D, 3),
                      F_B.reshape(K, S, D, 3), M_B.reshape(K, S, 3), M_c.reshape(K, S, 3), W, x0, om0)


#: a vehicle's matrices derived from others (``allocation_pinv`` from ``allocation_matrix``,
#: ``J_inv`` from ``J``), read-only, by the matrix they are derived from: vehicles that differ
#: elsewhere (a mass) share them rather than invert the same matrix again
_DERIVED = Memo()


def _share_derived(vehicle) -> None:
    """Give ``vehicle`` the derived matrices of an earlier vehicle with the same source matrix
    (the same numbers its own cached properties would compute)."""
    cache = getattr(vehicle, "__dict__", None)
    if not isinstance(vehicle, VehicleParams) or cache is None:
        return
    for name, source in (("allocation_pinv", "allocation_matrix"), ("J_inv", "J")):
        if name in cache:
            continue
        src = np.asarray(getattr(vehicle, source))
        key = (name, src.dtype.str, src.shape, src.tobytes())
        hit = _DERIVED.peek(key)
        if hit is None:
            hit = np.array(getattr(vehicle, name))  # computed (and kept) by the vehicle itself
            hit.flags.writeable = False
            _DERIVED.put(key, hit)
        else:
            cache[name] = hit


def _noise_spec(s: SensorParams) -> dict:
    """A sensor model's figures as an observer ``noise`` entry."""
    from ..observer import NoiseSpec

    return {f: getattr(s, f) for f in NoiseSpec.model_fields}


def _truth_row(tr, wind_W, contact_on: bool, disturbed: bool, has_power: bool) -> dict:
    """The truth columns of one log row, from the plant's :class:`~aerowrench.plant.base.PlantTruth`."""
    x = tr.x
    z3 = np.zeros(3)
    row = {"true_p_W": x[0:3], "true_v_W": x[3:6], "true_q_WB": x[6:10], "true_w_B": x[10:13],
           "true_omega": tr.omega, "true_f_ext_W": tr.f_ext_W, "true_m_ext_B": tr.m_ext_B,
           "true_f_contact_W": tr.f_contact_W, "true_m_contact_B": tr.m_contact_B,
           "true_f_aero_W": z3 if tr.f_aero_W is None else tr.f_aero_W,
           "true_m_aero_B": z3 if tr.m_aero_B is None else tr.m_aero_B,
           "true_wind_W": wind_W}
    if has_power:
        row["true_power"] = tr.power
        row["true_aero_power"] = tr.aero_power
    # the plant's own contacts and loads (MuJoCo) count too; for the built-in plant they add nothing
    f_other = tr.f_ext_W if tr.f_aero_W is None else tr.f_ext_W - tr.f_aero_W
    m_other = tr.m_ext_B if tr.m_aero_B is None else tr.m_ext_B - tr.m_aero_B
    row["true_contact"] = bool(contact_on) or _nonzero(tr.f_contact_W, tr.m_contact_B)
    row["true_disturbed"] = bool(disturbed) or _nonzero(f_other, m_other)
    return row


def _nonzero(*vs, tol: float = 1e-9) -> bool:
    return any(bool(np.any(np.abs(v) > tol)) for v in vs)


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
