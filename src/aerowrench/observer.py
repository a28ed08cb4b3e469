"""The observer: one online chain from measurements to wrench, wind, contact and contact point.

Simulated runs (:func:`aerowrench.sim.simulate`), recorded flights (``aerowrench estimate``) and live
MAVLink streams (``aerowrench live``) all feed :class:`~aerowrench.sensors.Measurement` samples to
the same :class:`Observer`; nothing else in the package estimates, discriminates, detects or
localises.

One sample, in this order (:meth:`Observer.step`, the only place the order is written):

1. **wind** (only with an aerodynamic model): the wind EKF (:mod:`aerowrench.estimation.wind`)
   propagates and updates on the rotor powers and, unless the previous sample was flagged as a
   contact, on the instantaneous external force; it gives the wind ``w_W`` and the model's
   aerodynamic wrench at the estimated airspeed;
2. **wrench**: the external-wrench estimator (:mod:`aerowrench.estimation.wrench`) with that
   aerodynamic wrench as a known term, so its output is the *contact* remainder; the external
   wrench is remainder + aerodynamic part (without a model, everything is remainder);
3. **detectors** on the remainder: the seed's torque residual, the chi-square test at the stated
   false-alarm rate and, in wind, the wind filter's force-innovation test and the averaged power
   test; their OR (in wind) or the chi-square flag (without wind) is the fused contact flag;
4. **localisation** (with a hull): the particle filter on the contact part of the wrench, in the
   body frame, while the fused flag is up.

Each stage is a pure function of (state, inputs, parameters) -- :func:`estimator_update`,
:meth:`WindEstimator.step`, :func:`detect` -- except the particle filter, whose particle cloud
the observer owns. :class:`ObserverState` holds everything carried from one sample to the next.

:meth:`Observer.run` runs the same chain over a block of samples in one compiled call
(:func:`aerowrench.kernels.observer_run`, its parameters derived from this observer's fields; the
particle filter runs after it on its outputs, which it does not feed back), for long logs; ``step``
is the readable reference, and tests/test_observer_compiled.py checks that both agree to 1e-9.

Conventions: SI units, world NED, body FRD, quaternions (w, x, y, z) body to world.
"""

from __future__ import annotations

import json
import math
import tomllib
import typing
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Literal, NamedTuple

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    create_model,
    field_validator,
    model_validator,
)

from ._memo import IdentityMemo, Memo
from .errors import ParameterError, ScenarioError
from .estimation.wind import WindEstimator, WindEstimatorParams, WindState
from .estimation.wrench import EstimatorGains, EstimatorState, estimator_update, initial_state
from .kernels import window_nis
from .rotations import quat_exp, quat_mul, quat_rate, quat_to_rotmat
from .sensors import SENSOR_PRESETS, Measurement, SensorParams
from .vehicle import VehicleParams, rotor_wrench

__all__ = ["ObserverConfig", "Observer", "ObserverState", "Estimate", "DetectorOutput", "detect",
           "load_observer_config"]


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class _WindBase(_M):
    @model_validator(mode="after")
    def _check(self):
        try:
            self.params(1.0 / 3600.0)
        except ParameterError as e:
            raise ValueError(str(e)) from None
        return self

    def params(self, false_alarm_rate: float) -> WindEstimatorParams:
        """The wind estimator's parameters (``false_alarm_rate``: the observer's, unless set here)."""
        kw = self.model_dump(exclude={"model"})
        if kw["false_alarm_rate"] is None:
            kw["false_alarm_rate"] = false_alarm_rate
        return WindEstimatorParams(**kw)


def _wind_section():
    """``[wind]`` of an observer file: the aerodynamic model plus :class:`WindEstimatorParams`."""
    hints = typing.get_type_hints(WindEstimatorParams)
    spec = {f.name: (hints[f.name], f.default) for f in fields(WindEstimatorParams)}
    # None: the observer's own false-alarm rate
    spec["false_alarm_rate"] = (float | None, None)
    return create_model(
        "WindSection", __base__=_WindBase, __doc__=(
            "Online wind estimation and discrimination. ``model``: an aerodynamic model file from "
            "``aerowrench fit-aero`` (``.aero.npz``) or the name of a shipped one (a vehicle preset). "
            "The other fields are those of :class:`~aerowrench.estimation.wind.WindEstimatorParams`."),
        __module__=__name__, model=(str, Field(..., min_length=1)), **spec)


WindSection = _wind_section()


class LocalisationSection(_M):
    """Contact localisation on the vehicle's hull (particle filter, SPEC §6).

    ``hull``: ``"vehicle"`` (the convex hull of the vehicle's collision shape, from its
    parameters), ``"vehicle+guards"`` (with rotor guards), or a JSON file with ``vertices_B``
    (or ``points``): points in the body frame (m, FRD) whose convex hull is the contact surface.
    """

    hull: str = "vehicle"
    reset_after: float = Field(0.2, gt=0, description="s without a flag after which the filter forgets")
    n_particles: int = Field(256, ge=16, le=100_000)
    seed: int = Field(0, ge=0)


def _noise_spec():
    """Sensor noise figures of an observer file: the noise fields of :class:`SensorParams`."""
    spec = {f.name: (float, Field(f.default, ge=0)) for f in fields(SensorParams)
            if f.name not in ("name", "omega_rate_hz", "power_rate_hz")}
    return create_model("NoiseSpec", __base__=_M, __module__=__name__, __doc__=(
        "Sensor white-noise and bias figures that calibrate the detectors (the fields of "
        ":class:`~aerowrench.sensors.SensorParams`, same units)."), **spec)


NoiseSpec = _noise_spec()


class ValiditySection(_M):
    """The measurement validity layer: what a sample must satisfy to be used (per channel).

    A sample of a channel (``acc``, ``gyro``, ``omega``, ``pos``, ``vel``, ``att``, ``power``) is
    dropped when it is not finite, outside its sensor's plausible range, or (accelerometer and gyro)
    jumps from the last accepted sample by more than a physical vehicle can, or repeats its reading
    exactly, every axis, for longer than ``max_stuck`` (a stuck sensor: a noisy one never does; off
    where the sensor's stated noise is zero); the estimators coast
    over a dropped sample (they hold their estimate; the wind filter only predicts, its covariance
    growing). When a channel the observer uses has had no accepted sample for ``max_gap`` the
    estimate is marked invalid; the detectors neither fire nor latch on coasted or invalid
    estimates, nor for ``rearm_time`` after the estimate is valid again.

    Two more per-sample flags disarm the detectors (also for ``rearm_time`` after they clear)
    without dropping anything; the wind filter does not learn from the force meanwhile, and the
    contact flag it is gated by holds its last value:

    - **saturated** (disarms where ``saturation_disarms``): a rotor within ``saturation_margin`` ×
      omega_max of its upper limit, or, in flight (rotor thrust at least half the weight), of its
      lower limit: the vehicle cannot follow its commands, and
      a thrust taken from commands (not measured speeds) is wrong;
    - **model not valid**: a rotor speed above the vehicle's omega_max (the thrust model is
      extrapolated) or, with an aerodynamic model, an estimated airspeed beyond the fastest condition
      it was fitted on by more than ``airspeed_margin`` (a fraction).
    """

    max_acc: float = Field(160.0, gt=0, description="m/s²: |a| above it is not a reading (16 g full scale)")
    max_acc_step: float = Field(100.0, gt=0, description="m/s²: largest change between consecutive samples")
    max_gyro: float = Field(35.0, gt=0, description="rad/s: |w| above it is not a reading (2000 °/s)")
    max_gyro_step: float = Field(20.0, gt=0, description="rad/s: largest change between consecutive samples")
    max_speed: float = Field(100.0, gt=0, description="m/s: state-estimate speed")
    max_position: float = Field(1e5, gt=0, description="m: state-estimate distance from the origin")
    max_omega: float | None = Field(None, gt=0, description="rad/s per rotor; None: 2 × the vehicle's "
                                    "omega_max")
    max_power: float = Field(1e4, gt=0, description="W per motor")
    quat_norm_tol: float = Field(0.1, gt=0, lt=1, description="largest | |q| - 1 |")
    max_gap: float = Field(0.1, gt=0, le=10, description="s without an accepted sample of a channel the "
                           "observer uses before the estimate is invalid")
    max_stuck: float | None = Field(0.05, ge=0, le=10, description="s: an accelerometer or gyro reading "
                                    "repeated exactly (every axis) for longer is a stuck sensor, dropped "
                                    "until it changes; 0 (or None): off")
    rearm_time: float | None = Field(None, ge=0, le=60, description="s after the estimate is valid "
                                     "again before a detector may fire; None: 2/K (the estimator's "
                                     "recovery)")
    saturation_margin: float = Field(0.02, ge=0, lt=0.5, description="fraction of omega_max: a rotor "
                                     "this close to a speed limit is saturated")
    airspeed_margin: float = Field(0.4, ge=0, le=10, description="fraction: estimated airspeeds up to "
                                   "(1 + this) × the aerodynamic model's fitted range are in its domain")
    saturation_disarms: bool | None = Field(None, description="saturated samples switch the detectors off; "
                                            "None: where the rotor speeds come from motor commands (PX4 "
                                            "actuator outputs, command/PWM/thrust-setpoint columns), not "
                                            "where they are measured (simulations, ESC rpm)")


class ObserverConfig(_M):
    """Everything the observer needs besides the vehicle (validated; loadable from TOML).

    Parameters
    ----------
    estimator : {"momentum", "acceleration", "hybrid"}
        External-wrench estimator (SPEC §4).
    k_f, k_m : float or 3 floats
        Estimator gains (1/s): 63 % of a force / torque step after ``1/K``.
    dt : float or None
        Nominal sample period (s) the thresholds are designed for; None: the source's own
        (the control period of a simulation, the median step of a log).
    noise : str, NoiseSpec or None
        Sensor noise that calibrates the chi-square detector: a sensor preset name
        (``"realistic"``, ``"perfect"``), explicit figures, ``"log"`` (estimated from a recorded
        log's own signals), or None: the source's (a simulation's sensor model; a log's own).
    calibration_runs : int
        Monte-Carlo vehicles of the noise calibration.
    false_alarm_rate : float
        Design false-alarm rate of every detector (1/s).
    min_force, min_torque : float
        Floors of the chi-square detector (N, N·m): what model error can produce alone.
    min_force_weight, min_torque_weight : float or None
        The same floors as fractions of the weight (N) and of weight × largest arm (N·m);
        given, they replace ``min_force`` / ``min_torque`` (a log of an unknown vehicle).
    seed_threshold : float
        Threshold of the seed's torque-residual detector (N·m).
    validity : ValiditySection
        What a measurement must satisfy to be used.
    wind : WindSection or None
        Online wind estimation and discrimination (needs rotor power for the power terms).
    localisation : LocalisationSection or None
        Contact localisation on the hull.
    """

    estimator: Literal["momentum", "acceleration", "hybrid"] = "hybrid"
    k_f: float | tuple[float, float, float] = 2.0
    k_m: float | tuple[float, float, float] = 6.0
    dt: float | None = Field(None, ge=1e-4, le=1.0)
    noise: str | NoiseSpec | None = None
    calibration_runs: int = Field(256, ge=8, le=4096)
    false_alarm_rate: float = Field(1.0 / 3600.0, gt=0, lt=1.0)
    min_force: float = Field(0.05, ge=0)
    min_torque: float = Field(0.005, ge=0)
    min_force_weight: float | None = Field(None, ge=0, le=10)
    min_torque_weight: float | None = Field(None, ge=0, le=10)
    seed_threshold: float = Field(0.2, gt=0)
    validity: ValiditySection = ValiditySection()
    wind: WindSection | None = None
    localisation: LocalisationSection | None = None

    @field_validator("k_f", "k_m", "min_force", "min_torque", "seed_threshold", "false_alarm_rate")
    @classmethod
    def _finite(cls, v):
        a = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(a)):
            raise ValueError("must be finite")
        if a.ndim and np.any(a <= 0) or (not a.ndim and a < 0):
            raise ValueError("must be > 0")
        return v

    @field_validator("noise")
    @classmethod
    def _noise_name(cls, v):
        if isinstance(v, str) and v != "log" and v not in SENSOR_PRESETS:
            raise ValueError(f"unknown sensor preset {v!r}; known: log, {', '.join(SENSOR_PRESETS)}")
        return v

    @model_validator(mode="after")
    def _gains(self):
        try:
            _ = self.gains
        except ParameterError as e:
            raise ValueError(str(e)) from None
        return self

    @property
    def gains(self) -> EstimatorGains:
        return EstimatorGains(self.k_f, self.k_m)

    def sensor_params(self) -> SensorParams | None:
        """The calibration's sensor figures, or None where the source must give them."""
        if self.noise is None or self.noise == "log":
            return None
        if isinstance(self.noise, str):
            return SENSOR_PRESETS[self.noise]
        return SensorParams(**self.noise.model_dump(), name="observer-file")

    def to_toml(self) -> str:
        """The configuration as an observer TOML file."""
        from .io.identify import _toml_table

        d = self.model_dump(exclude_none=True)
        lines = ["# aerowrench observer configuration", ""]
        lines += _toml_table(d, "")
        return "\n".join(lines) + "\n"

    @classmethod
    def load(cls, path) -> ObserverConfig:
        return load_observer_config(path)

    def updated(self, **changes) -> ObserverConfig:
        """A validated copy with some fields replaced (sections as dicts merge into the present ones).

        Raises :class:`~aerowrench.errors.ParameterError` naming the field on a bad value.
        """
        d = self.model_dump()
        for k, v in changes.items():
            if isinstance(v, dict) and isinstance(d.get(k), dict):
                d[k] = {**d[k], **v}
            else:
                d[k] = v
        try:
            return ObserverConfig.model_validate(d)
        except ValidationError as e:
            err = e.errors()[0]
            raise ParameterError("observer." + ".".join(str(x) for x in err["loc"]), err["msg"]) from None


def load_observer_config(path) -> ObserverConfig:
    """An :class:`ObserverConfig` from a TOML file (keys at top level or under ``[observer]``).

    Raises :class:`~aerowrench.errors.ScenarioError` naming the file and field on bad input.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise ScenarioError(f"{p}: cannot read observer file: {e.strerror or e}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ScenarioError(f"{p}: not a UTF-8 text file") from None
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{p}: not valid TOML: {e}") from None
    if set(data) == {"observer"}:
        data = data["observer"]
    try:
        return ObserverConfig.model_validate(data)
    except ValidationError as e:
        errs = "; ".join(f"{'.'.join(str(x) for x in err['loc']) or '(file)'}: {err['msg']}"
                         for err in e.errors())
        raise ScenarioError(f"{p}: invalid observer configuration: {errs}") from None


# ------------------------------------------------------------------------------------ validity
#: Measurement channels and the :class:`Measurement` field of each.
CHANNELS = {"acc": "acc_B", "gyro": "gyro_B", "omega": "omega", "pos": "p_W", "vel": "v_W", "att": "q_WB",
            "power": "power"}
#: The channels each wrench estimator reads (the wind filter reads omega, vel, att, acc and power).
ESTIMATOR_CHANNELS = {"momentum": ("gyro", "omega", "vel", "att"),
                      "acceleration": ("acc", "gyro", "omega", "att"),
                      "hybrid": ("acc", "gyro", "omega", "att")}
WIND_CHANNELS = ("omega", "vel", "att")


def check_measurement(meas: Measurement, last: dict, vc: ValiditySection, omega_max: float) -> dict:
    """Which channels of one sample are usable: ``{channel: bool}`` (absent: the channel is not measured).

    ``last`` maps a channel to ``(t, value)`` of its last accepted sample (for the step checks,
    applied only when that sample is recent, so a lasting change of level is accepted after
    ``max_gap``).
    """
    ok = {}
    with np.errstate(over="ignore", invalid="ignore"):
        for ch, fld in CHANNELS.items():
            _check_channel(ch, getattr(meas, fld), meas.t, last, vc, omega_max, ok)
    return ok


def _check_channel(ch: str, v, t: float, last: dict, vc: ValiditySection, omega_max: float, ok: dict) -> None:
    """One channel of :func:`check_measurement`: sets ``ok[ch]`` (nothing when not measured).

    Written on squared norms and min/max, so a NaN fails every comparison and an overflow to inf
    fails the range: no separate finiteness test is needed.
    """
    if v is None:
        return
    a = np.asarray(v, dtype=float)
    if ch == "omega" or ch == "power":
        lo, hi = float(a.min()), float(a.max())
        top = omega_max if ch == "omega" else vc.max_power
        bottom = 0.0 if ch == "omega" else -vc.max_power  # regenerating ESCs read slightly negative
        ok[ch] = bottom <= lo and hi <= top
        return
    s2 = float(a @ a)
    if ch == "acc" or ch == "gyro":
        lim, step = (vc.max_acc, vc.max_acc_step) if ch == "acc" else (vc.max_gyro, vc.max_gyro_step)
        good = s2 <= lim * lim
        prev = last.get(ch)
        if good and prev is not None and t - prev[0] <= vc.max_gap:
            d = a - prev[1]
            good = float(d @ d) <= step * step
    elif ch == "pos":
        good = s2 <= vc.max_position**2
    elif ch == "vel":
        good = s2 <= vc.max_speed**2
    else:
        good = abs(math.sqrt(s2) - 1.0) <= vc.quat_norm_tol if s2 == s2 else False
    ok[ch] = good


# ---------------------------------------------------------------------------------------- outputs
class DetectorOutput(NamedTuple):
    """One detector's verdict on one sample: statistic, threshold (its units), flag."""

    name: str
    stat: float
    threshold: float
    flag: bool


@dataclass(frozen=True, slots=True)
class Estimate:
    """What the observer says about one sample.

    Attributes
    ----------
    t : float, s
    f_ext_W : (3,) external force at the CoM, world NED (N)
    m_ext_B : (3,) external torque about the CoM, body FRD (N·m)
    wind_W : (3,) or None, estimated wind, world NED (m/s); None without an aerodynamic model
    f_aero_W, m_aero_B : (3,) or None, the model's aerodynamic wrench at the estimated airspeed
    f_contact_W, m_contact_B : (3,) contact part: the external wrench less the aerodynamic one
    detectors : tuple of DetectorOutput
    contact : bool, the fused contact flag
    contact_point_B, contact_point_std_B : (3,) or None, contact point on the hull and its spread
        (m, body FRD; NaN while no contact is flagged; None without localisation)
    valid : bool, every channel the observer uses had an accepted sample within the validity gap
    coasting : bool, the wrench estimate was held over this sample (a channel it reads was dropped)
    dropped : the channels of this sample the validity layer rejected
    saturated : bool, a rotor at a speed limit (:class:`ValiditySection`)
    model_valid : bool, the rotor speeds and the estimated airspeed lie where the vehicle's and the
        aerodynamic model hold (:class:`ValiditySection`)
    model_scale : (5,) or None, with online adaptation: the model's learnt terms as factors on it
        (g_T, g_P, s_R, s_B, g_λ; dimensionless, 1: as fitted)
    drag_learnt_s : float or None, with online adaptation: s of samples the drag and the inflow term
        have been learnt from (0 unless ``adapt_drag``)
    model_scale_std : (5,) or None, with online adaptation: the 1-sigma of the logarithms of
        ``model_scale`` (their relative uncertainty; a prior's where nothing was learnt)
    """

    t: float
    f_ext_W: np.ndarray
    m_ext_B: np.ndarray
    wind_W: np.ndarray | None
    f_aero_W: np.ndarray | None
    m_aero_B: np.ndarray | None
    f_contact_W: np.ndarray
    m_contact_B: np.ndarray
    detectors: tuple[DetectorOutput, ...]
    contact: bool
    contact_point_B: np.ndarray | None = None
    contact_point_std_B: np.ndarray | None = None
    valid: bool = True
    coasting: bool = False
    dropped: tuple[str, ...] = ()
    saturated: bool = False
    model_valid: bool = True
    model_scale: np.ndarray | None = None
    drag_learnt_s: float | None = None
    model_scale_std: np.ndarray | None = None

    def values(self) -> dict[str, object]:
        """Schema base name → value (vectors as arrays): what a recorder writes."""
        out: dict[str, object] = {"est_f_ext_W": self.f_ext_W, "est_m_ext_B": self.m_ext_B,
                                  "est_valid": self.valid, "est_saturated": self.saturated,
                                  "est_model_valid": self.model_valid}
        if self.wind_W is not None:
            out.update(est_wind_W=self.wind_W, est_f_aero_W=self.f_aero_W, est_m_aero_B=self.m_aero_B,
                       est_f_contact_W=self.f_contact_W, est_m_contact_B=self.m_contact_B)
        if self.model_scale is not None:
            out.update(est_model_scale=self.model_scale, est_drag_learnt=self.drag_learnt_s,
                       est_model_scale_std=self.model_scale_std)
        if self.contact_point_B is not None:
            out.update(est_contact_point_B=self.contact_point_B,
                       est_contact_point_std_B=self.contact_point_std_B)
        for d in self.detectors:
            out[f"det_{d.name}"] = (d.stat, d.threshold, d.flag)
        return out

    def row(self) -> dict[str, float | bool]:
        """Log column → scalar, in the log schema's names (``est_*``, ``det_*``)."""
        from .sim.schema import flatten

        return flatten(self.values())


class ObserverState(NamedTuple):
    """What the observer carries from one sample to the next.

    Attributes
    ----------
    wrench : EstimatorState
    wind : WindState or None
    contact : bool, the fused flag of the previous sample, held over samples outside the domain
        (saturated or out of the model's range): it gates the wind filter's force update
    t0 : float or None, time of the first sample (s): the start-up (arming) clock
    t_prev : float or None, time of the previous sample with a usable clock (s)
    last : dict, channel -> (t, value) of its last accepted sample
    pending, wind_pending : float, s coasted by the wrench estimator / wind filter since their
        last update (the next update spans them)
    aero : the model's wrench of the last wind update ``(f_W, m_B, f_gain_W)`` (held while the wind
        filter coasts); ``f_gain_W`` is the force-balance gain's correction ``f_W`` includes (adaptation)
    valid : bool, the previous estimate was valid, not saturated and in the model's domain
    rearm_until : float, s: no detector fires before (recovery after an invalid, saturated or
        out-of-model stretch)
    history : tuple of (f_ext_W, f_contact_W, m_ext_B, m_contact_B, saturated, previous flag, wind_W)
        of the last ``2/K`` of samples (wind mode): the release rule's memory
    flagged_run : int, consecutive samples (this one included) on which the gating flag was up
    reacquire_until : float, s: the wind filter re-acquires from the force until then (after a
        release), the detectors off
    restore_pending : bool, the wind was put back at a flag's rise; the contact estimate follows the
        model's change at the next wind update
    c_hold_W : (3,) array or None, N, world: the contact force the wind filter takes as known while
        a contact is flagged (``track_during_contact``): the mean of the instantaneous remainder over
        the flag's first window, then following it
    c_n : int, samples that mean has taken since the flag (for the wind filter) rose; 0 while down
    c_gated : bool, the last sample's force, less that known contact, was gated out: the wind is
        held again (the contact may have ended or changed) until the force is back in the gate
    repeat : dict, channel -> (t, value): since when the accelerometer / gyro has read this value
        exactly (the stuck-sensor test)
    onset_n : int, samples in a row whose force NIS exceeded the onset confirmation's lower level
        (``onset_confirm``; 0 while off): a run starts with no contact flagged and, once it has
        confirmed, goes on through the contact it raised
    inn_ring : tuple of (9,) arrays, the force innovations (and covariances) of the last samples the
        windowed onset test took (``onset_window``; oldest first), () where it restarts
    onset_step : tuple or None, the release rule's onset step (``release_onset_step``): the external
        force and torque ``(f_ext_W, m_ext_B)`` (6,) of the last sample before a flag rose, and
        their step (6,) to the end of the flag's first window (None until then)
    """

    wrench: EstimatorState
    wind: WindState | None
    contact: bool
    t0: float | None
    t_prev: float | None = None
    last: dict | None = None
    pending: float = 0.0
    wind_pending: float = 0.0
    aero: tuple | None = None
    valid: bool = True
    rearm_until: float = -math.inf
    history: tuple = ()
    reacquire_until: float = -math.inf
    flagged_run: int = 0
    restore_pending: bool = False
    c_hold_W: np.ndarray | None = None
    c_n: int = 0
    c_gated: bool = False
    repeat: dict | None = None
    onset_n: int = 0
    inn_ring: tuple = ()
    onset_step: tuple | None = None


def model_scale(x, P) -> tuple[np.ndarray, np.ndarray]:
    """The model's learnt terms (g_T, g_P, s_R, s_B, g_λ) (5,) and the 1-sigma of their logarithms
    (5,) (their relative uncertainty) from the wind filter's state ``x`` (7,) or (9,) and its
    covariance ``P`` (:class:`~aerowrench.estimation.wind.WindState`; the logarithms of the terms
    at 3-5 and 7-8): s_B is s_R and g_λ is 1 (its sigma 0) where the drag is not learnt."""
    x, d = np.asarray(x, dtype=float), np.sqrt(np.maximum(np.diag(np.asarray(P, dtype=float)), 0.0))
    sR = math.exp(x[5])
    full = x.size >= 9
    scale = np.array([math.exp(x[3]), math.exp(x[4]), sR, math.exp(x[7]) if full else sR,
                      math.exp(x[8]) if full else 1.0])
    return scale, np.array([d[3], d[4], d[5], d[7] if full else d[5], d[8] if full else 0.0])


# ------------------------------------------------------------------------------------- detection
@dataclass(frozen=True)
class _DetectorModel:
    """Fixed parameters of the detectors, built once by the observer."""

    chi2_info: np.ndarray  # (6, 6) inverse covariance (no wind)
    chi2_threshold: float
    var0: np.ndarray  # (6,) per-axis variances + wind floors (wind)
    rel2: float  # squared relative model error (wind)
    seed_threshold: float
    nis_gate: float
    power_gate: float
    power_test: bool
    arm_time: float


def detect(dm: _DetectorModel, f_c_W, m_c_B, m_B_rotor, aero, nis_force: float, nis_power: float,
           armed: bool, onset: bool = False,
           window_fired: bool = False, window_stat: float = 0.0,
           window_gate: float = math.inf) -> tuple[tuple[DetectorOutput, ...], bool]:
    """Every detector on one sample of the contact remainder; returns (outputs, fused flag).

    Parameters
    ----------
    dm : the detectors' parameters
    f_c_W, m_c_B : (3,) the remainder (N world, N·m body): the external wrench less the model's
        aerodynamic one (the whole external wrench without a model)
    m_B_rotor : (3,) body torque of the measured rotor speeds through the rotor model (N·m)
    aero : ((3,), (3,)) or None, the model's aerodynamic wrench (wind mode)
    nis_force, nis_power : wind filter's force NIS and averaged power NIS (wind mode)
    armed : bool, the detectors may fire: the estimate is valid and not coasting, and past the
        start-up time (wind mode) and the re-arm time after an invalid stretch
    onset : bool, the onset confirmation (``onset_confirm``) holds: the ``nis`` detector fires as at
        the gate (its statistic, this sample's force NIS, may be below the gate)
    window_fired : bool, the windowed onset test (``onset_window``) is above its gate: the ``nis``
        detector fires too
    window_stat, window_gate : the windowed test's statistic (0 where it did not run) and its gate,
        reported as the ``window`` detector (wind mode; its flag is ``window_fired``, armed)
    """
    e = np.concatenate((f_c_W, m_c_B))
    if aero is None:
        s_stat = float(np.linalg.norm(m_B_rotor - m_c_B))
        d2 = float(e @ dm.chi2_info @ e)
        c_flag = bool(armed and d2 > dm.chi2_threshold)
        outs = (DetectorOutput("seed", s_stat, dm.seed_threshold, bool(armed and s_stat > dm.seed_threshold)),
                DetectorOutput("chi2", d2, dm.chi2_threshold, c_flag))
        return outs, c_flag
    # seed eq. 23-26 with the aerodynamic torque model: residual m_aero - m̂_ext = -m̂_contact
    s_stat = math.sqrt(float(m_c_B @ m_c_B))
    am = np.concatenate(aero)
    # remainder test: the estimator's noise plus the model's own error (diagonal form)
    d2 = float(np.sum(e * e / (dm.var0 + dm.rel2 * am * am)))
    c_flag = armed and d2 > dm.chi2_threshold
    n_flag = armed and (nis_force > dm.nis_gate or onset or window_fired)
    p_flag = armed and dm.power_test and nis_power > dm.power_gate
    fused = bool(c_flag or n_flag or p_flag)
    outs = (DetectorOutput("seed", s_stat, dm.seed_threshold, bool(armed and s_stat > dm.seed_threshold)),
            DetectorOutput("chi2", d2, dm.chi2_threshold, bool(c_flag)),
            DetectorOutput("nis", nis_force, dm.nis_gate, bool(n_flag)),
            DetectorOutput("window", float(window_stat), float(window_gate), bool(armed and window_fired)),
            DetectorOutput("power", nis_power, dm.power_gate, bool(p_flag)),
            DetectorOutput("contact", float(fused), 0.5, fused))
    return outs, fused


# -------------------------------------------------------------------------------------- observer
def _load_hull(spec: str, vehicle: VehicleParams):
    from .contact.localisation import Hull, vehicle_hull

    if spec in ("vehicle", "vehicle+guards"):
        return vehicle_hull(vehicle, guards=spec.endswith("guards"))
    p = Path(spec)
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
        pts = np.asarray(d.get("vertices_B", d.get("points")) if isinstance(d, dict) else d, dtype=float)
    except (OSError, ValueError, TypeError, AttributeError) as e:
        raise ParameterError("localisation.hull", f"{spec!r}: not a readable hull JSON file ({e})") from None
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4 or not np.all(np.isfinite(pts)):
        raise ParameterError("localisation.hull", f"{spec!r}: needs >= 4 finite 3-D points")
    try:
        return Hull(pts)
    except Exception as e:  # scipy's QhullError: flat or degenerate
        raise ParameterError("localisation.hull", f"{spec!r}: points span no volume ({e})") from None


def _load_aero_model(spec: str):
    from .aero.model import EstimatorAeroModel

    p = Path(spec)
    if not p.exists() and not p.suffix:
        from .experiments.scenarios import models_dir

        p = models_dir() / f"{spec}.aero.npz"
    if not p.exists():
        raise ParameterError("wind.model", f"no aerodynamic model {spec!r} (a file, or a shipped model "
                             "name; make one with 'aerowrench wind-tunnel' and 'aerowrench fit-aero')")
    return EstimatorAeroModel.load(p)


#: the estimator gains of an observer configuration (frozen), by the configuration
_GAINS = IdentityMemo()
#: the chi-square detectors' fixed figures (threshold, information, variances), by their inputs
_CHI2 = Memo()
#: the longest rotor arm (m) of a rotor layout, by the layout (the vehicles' own tuple)
_ARMS = IdentityMemo()


def _config_gains(config) -> EstimatorGains:
    """``config.gains`` (immutable), made once per configuration object."""
    return _GAINS.get((config,), lambda: config.gains)


def _arm(vehicle: VehicleParams) -> float:
    """The longest rotor arm of ``vehicle`` (m), once per rotor layout object."""
    rp = vehicle.rotor_positions

    def arm() -> float:
        return float(np.max(np.linalg.norm(vehicle.r_B, axis=1)))

    # a tuple is immutable: the same layout while it lives
    return _ARMS.get((rp,), arm) if isinstance(rp, tuple) else arm()


def _chi2_detector(cls, cov: np.ndarray, dt: float, rate: float, min_force: float, min_torque: float):
    """``cls(cov, dt, rate, min_force, min_torque)`` (a :class:`Chi2Detector`), made once per inputs;
    its arrays are read-only (shared by the observers made with the same inputs)."""
    def make():
        det = cls(cov, dt, rate, min_force, min_torque)
        for a in (det.covariance, det.info, det.variances):
            a.flags.writeable = False
        return det

    return _CHI2.get((cov.shape, cov.tobytes(), float(dt), float(rate), float(min_force), float(min_torque)),
                     make)


class Observer:
    """The online chain on a stream of measurements (see the module docstring for the order).

    Parameters
    ----------
    config : ObserverConfig
    vehicle : VehicleParams
        The observer's own model of the vehicle (mass, inertia, rotor model).
    dt : float, optional
        Nominal sample period (s) when ``config.dt`` is None (default 0.01).
    sensors : SensorParams, optional
        Noise figures for the calibration when ``config.noise`` leaves it to the source.
    noise_covariance : (6, 6) array, optional
        A ready estimate covariance under noise (skips the calibration).
    aero_model : EstimatorAeroModel, optional
        Replaces ``config.wind.model`` (which must still say which wind settings apply).
    hull : Hull, optional
        Replaces ``config.localisation.hull`` (e.g. a MuJoCo plant's own collision hull).
    commanded_rotors : bool
        The rotor speeds are derived from motor commands, not measured: saturation then disarms the
        detectors (unless ``config.validity.saturation_disarms`` says otherwise).
    """

    def __init__(self, config: ObserverConfig, vehicle: VehicleParams, *, dt: float | None = None,
                 sensors: SensorParams | None = None, noise_covariance=None, aero_model=None, hull=None,
                 commanded_rotors: bool = False):
        from .contact.detection import Chi2Detector, calibrate_noise

        self.config = config
        self.vehicle = vehicle
        self.dt = float(config.dt or dt or 0.01)
        self.gains = _config_gains(config)
        sens = config.sensor_params() or sensors
        if noise_covariance is None:
            if sens is None:
                raise ParameterError("observer.noise", "no sensor noise figures to calibrate the detectors: "
                                     "give a sensor preset or figures, or run on a log ('log')")
            noise_covariance = calibrate_noise(config.estimator, vehicle, sens, self.gains, self.dt,
                                               n_runs=config.calibration_runs)
        self.noise_covariance = np.asarray(noise_covariance, dtype=float)
        self.sensors = sens
        # a noise-free (ideal) sensor may repeat its reading: no stuck test on it. The figures of the
        # sensors that measure (``sensors``, where given) decide, not the detectors' calibration noise
        ms, meas_sens = config.validity.max_stuck, sensors if sensors is not None else sens
        self._max_stuck = {ch: (math.inf if not ms or (meas_sens is not None and density <= 0) else ms)
                           for ch, density in (("acc", meas_sens.accel_noise_density if meas_sens else 1.0),
                                               ("gyro", meas_sens.gyro_noise_density if meas_sens else 1.0))}
        self._stuck_checked = any(v < math.inf for v in self._max_stuck.values())
        W = vehicle.mass * vehicle.g
        arm = _arm(vehicle)
        self.min_force = (config.min_force if config.min_force_weight is None
                          else config.min_force_weight * W)
        self.min_torque = (config.min_torque if config.min_torque_weight is None
                           else config.min_torque_weight * W * arm)
        chi2 = _chi2_detector(Chi2Detector, self.noise_covariance, self.dt, config.false_alarm_rate,
                              self.min_force, self.min_torque)
        self.chi2_threshold = chi2.threshold
        self.wind_estimator: WindEstimator | None = None
        var0, rel2, gate, pgate, ptest, arm_time = np.zeros(6), 0.0, math.inf, math.inf, False, 0.0
        if config.wind is not None:
            if sens is None:
                raise ParameterError("observer.noise", "wind estimation needs the sensor noise figures")
            wp = config.wind.params(config.false_alarm_rate)
            model = aero_model if aero_model is not None else _load_aero_model(config.wind.model)
            self.wind_estimator = WindEstimator(model, vehicle, sens, wp, self.dt)
            res = wp.model_residual_force
            if res is None:
                rep = model.report if isinstance(model.report, dict) else {}
                res = rep.get("residual_force_N", 0.0)
            res = np.broadcast_to(np.asarray(res, dtype=float), (3,))
            #: the aerodynamic model's steady error (N, 1-sigma, body x, y, z) in the contact-wrench test
            self.model_residual_force = np.where(np.isfinite(res) & (res > 0), res, 0.0)
            # a remainder of min_contact_force alone on one axis reaches the threshold
            floors = np.repeat([wp.min_contact_force**2, wp.min_contact_torque**2], 3)
            var0 = chi2.variances + floors / chi2.threshold
            # and the model's own steady error, stated by its fit (or given); along the body axes,
            # taken on the world axes the remainder is tested in (near hover they coincide)
            var0[:3] += self.model_residual_force**2
            wp = self.wind_estimator.params  # the model's relative error resolved
            rel2 = wp.model_rel_force**2
            gate, pgate = self.wind_estimator.gate, self.wind_estimator.power_gate
            ptest, arm_time = wp.power_test, wp.arm_time
        vcfg = config.validity
        self._omega_max = vcfg.max_omega or 2.0 * vehicle.omega_max
        m = vcfg.saturation_margin * vehicle.omega_max
        self._sat_hi, self._sat_lo = vehicle.omega_max - m, vehicle.omega_min + m
        self._model_omega_max = vehicle.omega_max + m
        self._flying_omega2 = 0.5 * vehicle.mass * vehicle.g / vehicle.k_f
        self._saturation_disarms = (bool(commanded_rotors) if vcfg.saturation_disarms is None
                                    else vcfg.saturation_disarms)
        self._airspeed_max = (math.inf if self.wind_estimator is None else
                              self.wind_estimator.model.airspeed_max * (1.0 + vcfg.airspeed_margin))
        # the release rule's window: the estimator's settling time 2/K, in samples
        self._release_n = max(1, round(2.0 / min(self.gains.k_f) / self.dt))
        if self.wind_estimator is not None:
            wp = self.wind_estimator.params
            self._release_floor2 = wp.min_contact_force**2
            self._release_floor_m2 = wp.min_contact_torque**2
            self._release_keep2 = (1.0 - wp.release_fraction) ** 2
            self._release_veto2 = wp.release_torque_veto**2
            # the torque-led release: the torque's share left at most this (squared); 0: off
            self._release_torque_keep2 = ((1.0 - wp.release_torque_drop) ** 2
                                          if wp.release_torque_drop > 0 else -1.0)
            self._release_torque_fkeep2 = wp.release_torque_force_keep**2
            # the wind restored at a flag's rise: this many samples back (within the release window)
            self._restore_n = min(self._release_n, max(1, round(wp.restore_wind_lookback / self.dt)))
        self._needs = ESTIMATOR_CHANNELS[config.estimator]
        self._needs_all = tuple(dict.fromkeys(self._needs + (WIND_CHANNELS if config.wind else ())))
        self._rearm_time = (vcfg.rearm_time if vcfg.rearm_time is not None
                            else 2.0 / min(min(self.gains.k_f), min(self.gains.k_m)))
        self._det = _DetectorModel(chi2.info, chi2.threshold, var0, rel2, config.seed_threshold, gate, pgate,
                                   ptest, arm_time)
        self._track_v2 = (math.inf if self.wind_estimator is None
                          else self.wind_estimator.params.track_min_airspeed ** 2)
        self.localiser = None
        if config.localisation is not None or hull is not None:
            from .contact.localisation import ContactLocaliser

            loc = config.localisation or LocalisationSection()
            self.localiser = ContactLocaliser(hull if hull is not None else _load_hull(loc.hull, vehicle),
                                              reset_after=loc.reset_after, n_particles=loc.n_particles,
                                              seed=loc.seed)
        self.reset()

    # ---------------------------------------------------------------------------- description
    @property
    def detector_names(self) -> tuple[str, ...]:
        return (("seed", "chi2", "nis", "window", "power", "contact") if self.wind_estimator
                else ("seed", "chi2"))

    def _thresholds(self) -> dict[str, float]:
        """Each detector's threshold by name (the compiled paths' ``det_<name>_threshold`` columns;
        the windowed onset test's gate inf without a wind filter)."""
        dm, we = self._det, self.wind_estimator
        return {"seed": dm.seed_threshold, "chi2": dm.chi2_threshold, "nis": dm.nis_gate,
                "power": dm.power_gate, "window": math.inf if we is None else float(we.window_gate)}

    @property
    def columns(self) -> list[str]:
        """The ``est_*`` and ``det_*`` log columns :meth:`Estimate.row` gives, in schema order."""
        from .sim import schema

        we = self.wind_estimator
        cols = [c for c in schema.columns(0, prefixes=("est_",), wind=we is not None,
                                          adapt=we is not None and we.adapting,
                                          localisation=self.localiser is not None) if c != "t"]
        return cols + [c for d in self.detector_names for c in schema.detector_columns(d)]

    @property
    def hull(self):
        return None if self.localiser is None else self.localiser.hull

    def describe(self) -> dict:
        """Resolved settings (JSON-ready), for metrics files."""
        return {"estimator": self.config.estimator, "k_f": list(self.gains.k_f), "k_m": list(self.gains.k_m),
                "dt": self.dt, "false_alarm_rate_per_s": self.config.false_alarm_rate,
                "chi2_threshold": self.chi2_threshold, "min_force_N": self.min_force,
                "min_torque_Nm": self.min_torque, "wind": self.wind_estimator is not None,
                "localisation": self.localiser is not None, "detectors": list(self.detector_names),
                **({"model_residual_force_N": self.model_residual_force.tolist()} if self.wind_estimator
                   else {})}

    # ---------------------------------------------------------------------------------- state
    def reset(self) -> None:
        """Forget every sample (and the counts of dropped ones)."""
        we = self.wind_estimator
        self.state = ObserverState(initial_state(), None if we is None else we.initial_state(), False, None)
        self.dropped = {ch: 0 for ch in (*CHANNELS, "time")}
        self.coasted_samples = 0
        self.invalid_samples = 0
        self.saturated_samples = 0
        self.model_invalid_samples = 0
        self.held_measurement = None
        if self.localiser is not None:
            self.localiser.reset()

    def step(self, meas: Measurement, dt: float) -> Estimate:
        """Feed one sample (``dt``: seconds since the previous one); returns its :class:`Estimate`."""
        st = self.state
        vc = self.config.validity
        t = float(meas.t)
        # 0. validity: drop what no sensor can read; the stages below coast over it
        time_ok = math.isfinite(t) and math.isfinite(dt) and dt > 0 and (st.t_prev is None or t > st.t_prev)
        if not time_ok:
            self.dropped["time"] += 1
            ok = {ch: False for ch in CHANNELS if getattr(meas, CHANNELS[ch]) is not None}
            t, dt = (st.t_prev if st.t_prev is not None else 0.0), 0.0
        else:
            ok = check_measurement(meas, st.last or {}, vc, self._omega_max)
        repeat = st.repeat
        if time_ok and self._stuck_checked:
            repeat = self._stuck(meas, t, ok, dict(repeat or {}))
        last = dict(st.last or {})
        for ch, good in ok.items():
            if good:
                last[ch] = (t, np.array(getattr(meas, CHANNELS[ch]), dtype=float))
            else:
                self.dropped[ch] += time_ok
        held = self._held(meas, ok, last)
        t0 = t if st.t0 is None else st.t0
        we = self.wind_estimator
        # the sample's domain: rotors at a limit, the models outside their range (airspeed from the
        # wind estimated so far)
        om = held.omega if held is not None else np.zeros(self.vehicle.n_rotors)
        saturated, rotors_in_model, model_valid = self._domain(
            om, held, None if st.wind is None else st.wind.x[:3])
        unsaturated = not (saturated and self._saturation_disarms)  # (where saturation disarms)
        in_domain = model_valid and unsaturated
        # 1. wind and the model's aerodynamic wrench (the filter only predicts over dropped samples;
        #    outside the domain the force says nothing about the air)
        aero, wrench, restore_pending = st.aero, st.wrench, st.restore_pending
        wind_state, nis_f, nis_p, wind_W, wind_pending = st.wind, 0.0, 0.0, None, st.wind_pending + dt
        reacquiring = t < st.reacquire_until
        # start-up and re-acquisition: every force sample is used, none gated out
        converging = t - t0 < self._det.arm_time or reacquiring
        c_hold, c_n, c_gated = st.c_hold_W, st.c_n, st.c_gated
        onset_n = 0
        inn_ring, window_fired, window_stat = (), False, 0.0
        if we is not None:
            wind_gate = st.contact and not reacquiring  # the flag gates the wind filter's force
            if not wind_gate:
                c_hold, c_n, c_gated = None, 0, False
            if held is not None and all(ok.get(ch, False) for ch in WIND_CHANNELS):
                # converging, the estimated airspeed says nothing yet: beyond the model's range it
                # would keep the force out, and the filter, on the powers alone, out of range for good
                use_force = ok.get("acc", False) and (in_domain or (converging and rotors_in_model
                                                                   and unsaturated))
                # tracking during contact (from track_min_airspeed on): past the flag's first window
                # the contact is a known force
                track = we.params.tracks_contact and wind_gate and use_force
                if track:
                    v_r = np.asarray(held.v_W, dtype=float) - st.wind.x[:3]
                    track = float(v_r @ v_r) >= self._track_v2
                known = c_hold if track and c_n >= self._release_n else None
                wind_state, wo = we.step(st.wind, held, wind_pending, wind_gate, hold=c_gated,
                                         use_force=use_force,
                                         # a rotor beyond the model's speeds: its power says nothing either
                                         use_power=ok.get("power", True) and rotors_in_model,
                                         converging=converging,
                                         adapt=(t - t0 >= self._det.arm_time and not saturated
                                                and t >= st.reacquire_until + self._det.arm_time
                                                and known is None),
                                         f_contact_W=known)
                c_gated = known is not None and not wo.force_used
                if track and wo.f_meas_W is not None:
                    # the known contact: the mean of the instantaneous remainder over the flag's first
                    # window (the wind held), then following it with contact_hold_tau
                    r = wo.f_meas_W - wo.f_aero_W
                    c_n += 1
                    a = 1.0 / c_n if c_n <= self._release_n else -math.expm1(
                        -wind_pending / we.params.contact_hold_tau)
                    c_hold = r.copy() if c_hold is None else c_hold + a * (r - c_hold)
                # the model's wrench, and the force-balance gain's correction it includes (adaptation)
                aero, nis_f, nis_p, wind_pending = (wo.f_aero_W, wo.m_aero_B, wo.f_gain_W), wo.nis_force, \
                    wind_state.nis_power_avg, 0.0
                # onset confirmation: the samples in a row above the lower level, from a sample with no
                # contact flagged (a run that has confirmed goes on through the contact it raised)
                # (against the wind alone: a confirmed contact, once known, is still one)
                if ((not wind_gate or st.onset_n >= we.params.onset_confirm) and use_force
                        and not converging and wo.nis_force_alone > we.onset_gate):
                    onset_n = st.onset_n + 1
                m_win = we.onset_window
                if m_win > 0 and use_force and not converging and not wind_gate:
                    # the windowed onset test: this sample's innovation into the last m_win (the
                    # window restarts wherever a sample is not tested)
                    inn_ring = (st.inn_ring + (wo.innovation,))[-m_win:]
                    if len(inn_ring) == m_win:
                        window_stat = float(window_nis(np.array(inn_ring), m_win, 0))
                    window_fired = window_stat > we.window_gate
                    if window_fired:
                        # an onset run that has confirmed (it goes on through the contact while the
                        # samples stay above the lower level)
                        onset_n = max(onset_n, we.params.onset_confirm)
                if restore_pending and st.aero is not None:
                    # the wind was put back at the flag's rise: the contact estimate (and the known
                    # terms it was integrated against) follow the model's change, the external wrench
                    # (the momentum's) stays
                    df, dm = aero[0] - st.aero[0], aero[1] - st.aero[1]
                    wrench = wrench._replace(f_W=wrench.f_W - df, m_B=wrench.m_B - dm,
                                             kf_W=wrench.kf_W + df, km_B=wrench.km_B + dm)
                    restore_pending = False
            elif aero is None:
                aero = (np.zeros(3), np.zeros(3), np.zeros(3))
            wind_W = wind_state.x[:3].copy()
        # 2. the external wrench; with a model, the estimator's output is the contact remainder
        pending = st.pending + dt
        coasting = held is None or not all(ok.get(ch, False) for ch in self._needs)
        if not coasting:
            span = pending
            if pending > self.config.validity.max_gap:
                # back from a gap: the momentum balance across it would rest on what was not measured,
                # so the estimate (held over the gap) restarts its differences from this sample
                wrench, span = wrench._replace(started=False), dt
            wrench = estimator_update(self.config.estimator, wrench, held, span, self.vehicle, self.gains,
                                      known_wrench=None if aero is None else aero[:2])
            pending = 0.0
        f_c, m_c = wrench.f_W, wrench.m_B
        f_ext, m_ext = (f_c, m_c) if aero is None else (f_c + aero[0], m_c + aero[1])
        # 3. detectors on the remainder, never on a coasted or invalid estimate
        valid = all(ch in last and t - last[ch][0] <= vc.max_gap for ch in self._needs_all)
        # what the estimator integrated while invalid or outside the domain decays over 2/K
        usable = valid and in_domain
        rearm_until = st.rearm_until
        if usable and not st.valid:
            rearm_until = t + self._rearm_time
        history, reacquire_until = st.history, st.reacquire_until
        flagged_run = st.flagged_run + 1 if st.contact else 0
        onset_step = st.onset_step
        if we is not None:
            history, release, onset_step = self._release(
                history, (f_ext, f_c, m_ext, m_c, saturated, st.contact, wind_state.x[:3].copy()),
                flagged_run, onset_step)
            if release:
                onset_step = None if onset_step is None else (onset_step[0], None)
                # the contact has ended: its estimate restarts from zero (instead of decaying over
                # 1/K) and the wind filter re-acquires, from the force, what changed meanwhile
                c_hold, c_n = None, 0
                reacquire_until = t + we.params.reacquire_time
                wind_state = wind_state._replace(P=self._wind_p_reset(wind_state.P))
                wrench = wrench._replace(f_W=np.zeros(3), m_B=np.zeros(3))
                f_c, m_c = wrench.f_W, wrench.m_B
                f_ext, m_ext = aero[0].copy(), aero[1].copy()
        armed = ((aero is None or t - t0 >= self._det.arm_time) and usable and not coasting
                 and t >= rearm_until and t >= reacquire_until)
        _, m_rotor = rotor_wrench(om, self.vehicle)
        # the relative model error of the remainder test applies to the aerodynamic part only
        aero_only = None if we is None else (aero[0] - aero[2], aero[1])
        onset = we is not None and 0 < we.params.onset_confirm <= onset_n
        dets, contact = detect(self._det, f_c, m_c, m_rotor, aero_only, nis_f, nis_p, armed, onset,
                               window_fired, window_stat,
                               math.inf if we is None else we.window_gate)
        # outside the domain the detectors are off, but for the wind filter what they said last holds
        # (otherwise a contact that saturates the rotors would be learnt as wind)
        gate = contact if in_domain else st.contact
        if we is not None and in_domain:
            wp = we.params
            if (wp.release_on_drop and armed and st.contact and not contact and t >= reacquire_until
                    and flagged_run > self._release_n):
                # the flag, up throughout the release window, drops with the detectors armed: the
                # contact has ended as for a release (the wind re-acquires, the estimate restarts)
                c_hold, c_n = None, 0
                reacquire_until = t + wp.reacquire_time
                wind_state = wind_state._replace(P=self._wind_p_reset(wind_state.P))
                wrench = wrench._replace(f_W=np.zeros(3), m_B=np.zeros(3))
            elif (wp.restore_wind_onset and not st.contact and contact and t >= reacquire_until
                  and len(history) == self._release_n + 1 and not any(h[5] for h in history)):
                # a flag rises, down throughout the window before: the wind goes back to its value
                # restore_wind_lookback before (what the filter learnt from the contact's first
                # samples, before the flag rose, is undone)
                x = wind_state.x.copy()
                x[:3] = history[-1 - self._restore_n][6]
                wind_state = wind_state._replace(x=x)
                restore_pending = True
        # 4. the contact point, from the contact part in the body frame
        c_pt = c_std = None
        if self.localiser is not None:
            R = quat_to_rotmat(held.q_WB if held is not None else np.array([1.0, 0.0, 0.0, 0.0]))
            c_pt, c_std = self.localiser.step(R.T @ f_c, m_c, contact, dt)
        self.state = ObserverState(wrench, wind_state, gate, t0, t, last, pending, wind_pending, aero,
                                   usable, rearm_until, history, reacquire_until, flagged_run,
                                   restore_pending, c_hold, c_n, c_gated, repeat, onset_n, inn_ring,
                                   onset_step)
        self.held_measurement = held if held is not None else meas
        if not valid:
            self.invalid_samples += 1
        self.coasted_samples += coasting
        self.saturated_samples += saturated
        self.model_invalid_samples += not model_valid
        scale = scale_std = learnt = None
        if we is not None and we.adapting:
            (scale, scale_std), learnt = model_scale(wind_state.x, wind_state.P), wind_state.drag_time
        return Estimate(t, f_ext, m_ext, wind_W,
                        None if we is None else aero[0], None if we is None else aero[1],
                        f_c, m_c, dets, contact, c_pt, c_std, valid, coasting,
                        tuple(ch for ch, g in ok.items() if not g), saturated, model_valid, scale, learnt,
                        scale_std)

    def _wind_p_reset(self, P):
        """The wind filter's covariance with the wind's uncertainty reset to ``sigma_p0`` (the learnt
        model's kept): the re-acquisition after a release."""
        P = P.copy()
        P[:3, :] = 0.0
        P[:, :3] = 0.0
        P[:3, :3] = np.eye(3) * self.wind_estimator.params.sigma_p0**2
        return P

    def _release(self, history: tuple, sample: tuple, flagged_run: int,
                 onset: tuple | None = None) -> tuple[tuple, bool, tuple | None]:
        """The release rule (wind mode): the history with this ``sample`` ``(f_ext_W, f_contact_W,
        m_ext_B, m_contact_B, saturated, previous flag, wind_W)``, whether a flagged contact has
        ended, and the onset step (``onset``: :class:`ObserverState`'s ``onset_step``): flagged
        throughout the last ``2/K``, over which the external force, or the contact estimate itself,
        dropped by at least ``release_fraction`` of the contact force estimated at
        its start (a contact ends in a step; wind changes slowly; what the model explains of the
        manoeuvre after a contact is no contact), or (``release_onset_step``) the external force and
        torque both undid the steps they rose with to ``release_fraction``, the torque's above
        ``release_torque_veto`` -- unless the contact's torque, above
        ``release_torque_veto``, stayed (a gust moved the force). In turbulence a vertical gust (the
        inflow) moves the vertical aerodynamic force by up to a newton within a second, and may hide
        the drop: then the horizontal force and the torque having both dropped so, with no rotor at
        a limit over the window's later half (its transients move the torque estimate while a
        contact lasts; a contact that saturates a rotor does so until it ends, so the earlier half
        may be at a limit), release too; and so does a torque above ``release_torque_veto`` that
        dropped by ``release_torque_drop`` while the contact estimate fell to
        ``release_torque_force_keep`` of the contact's (a gust kept the force from the full drop)."""
        n = self._release_n
        history = (history + (sample,))[-(n + 1):]
        f_ext, f_c, m_ext = sample[0], sample[1], sample[2]
        on_step = self.wind_estimator.params.release_onset_step
        if on_step and not sample[5]:  # no flag yet: the last external wrench before a rise
            onset = (np.concatenate((f_ext, m_ext)), None)
        if flagged_run <= n:  # flagged throughout the window (n + 1 samples), not a flicker
            return history, False, onset
        if on_step and (onset is None or onset[1] is None):
            # the flag's first window has passed: the external wrench's step since before it rose
            pre = np.zeros(6) if onset is None else onset[0]
            onset = (pre, np.concatenate((f_ext, m_ext)) - pre)
        f_old, c_old, m_old, cm_old = history[0][:4]

        def dropped(now, old, c, floor2):
            c2 = float(c @ c)
            d = now - old + c  # what the drop leaves of the old contact force (torque)
            return c2 > floor2 and float(d @ d) <= self._release_keep2 * c2

        c2 = float(c_old @ c_old)
        # (or the onset's step undone, where the contact estimate drifted from it: the wind held
        # while it changed; a gust undoes a force step, not its torque)
        if dropped(f_ext, f_old, c_old, self._release_floor2) or (
                c2 > self._release_floor2 and float(f_c @ f_c) <= self._release_keep2 * c2) or (
                on_step and dropped(f_ext, f_old, onset[1][:3], self._release_floor2)
                and dropped(m_ext, m_old, onset[1][3:], self._release_veto2)):
            cm2 = float(cm_old @ cm_old)
            dm = m_ext - m_old + cm_old
            if not (cm2 > self._release_veto2 and float(dm @ dm) > self._release_keep2 * cm2):
                return history, True, onset
            # the contact's torque stayed (a gust moved the force): only the tests below may release
        # (a rotor at a limit in the window's later half vetoes the torque's tests below)
        late_sat = any(h[4] for h in history[len(history) - len(history) // 2:])
        if (dropped(f_ext[:2], f_old[:2], c_old[:2], self._release_floor2)
                and dropped(m_ext, m_old, cm_old, self._release_floor_m2)
                and not late_sat):
            return history, True, onset
        # the contact's torque, clear of the model's error, dropped by release_torque_drop and the
        # contact estimate fell to release_torque_force_keep (a gust keeps the force from the full
        # drop), no rotor at a limit in the window's later half
        # (the torque's drop on the external torque, or on the contact torque estimate itself: the
        # model's torque moves with the rotor speeds as a saturation ends)
        cm2, dm, m_c = float(cm_old @ cm_old), m_ext - m_old + cm_old, sample[3]
        keep = self._release_torque_keep2 * cm2
        return history, (c2 > self._release_floor2 and float(f_c @ f_c) <= self._release_torque_fkeep2 * c2
                         and cm2 > self._release_veto2
                         and (float(dm @ dm) <= keep or float(m_c @ m_c) <= keep)
                         and not late_sat), onset

    def _stuck(self, meas: Measurement, t: float, ok: dict, repeat: dict) -> dict:
        """The stuck-sensor test: an accelerometer or gyro whose reading has been exactly the same,
        every axis, for longer than its limit is marked unusable in ``ok``; returns ``repeat``
        (channel -> (since, value)) updated with this sample."""
        for ch, lim in self._max_stuck.items():
            v = getattr(meas, CHANNELS[ch])
            if v is None or lim == math.inf:
                continue
            a = np.asarray(v, dtype=float)
            prev = repeat.get(ch)
            if prev is None or not np.array_equal(a, prev[1]):  # NaN never equals: a new run
                repeat[ch] = (t, a.copy())
            elif t - prev[0] > lim + 1e-9 and ok.get(ch, False):
                ok[ch] = False
        return repeat

    def _domain(self, omega, held: Measurement | None, wind_W) -> tuple[bool, bool, bool]:
        """(saturated, rotors within the model's speeds, model_valid: those and the estimated airspeed
        within its range) of one sample's accepted rotor speeds and estimated airspeed."""
        om = np.abs(np.asarray(omega, dtype=float))
        hi, lo = float(om.max()), float(om.min())
        # a rotor at its lowest speed is an allocation at its limit only in flight (the rotors carry
        # half the weight or more); on the ground the rotors idle unevenly
        saturated = hi >= self._sat_hi or (lo <= self._sat_lo and float(om @ om) >= self._flying_omega2)
        rotors_in_model = model_valid = hi <= self._model_omega_max
        if model_valid and wind_W is not None and held is not None and held.v_W is not None:
            v_r = np.asarray(held.v_W, dtype=float) - wind_W
            model_valid = float(v_r @ v_r) <= self._airspeed_max ** 2
        return saturated, rotors_in_model, model_valid

    def _held(self, meas: Measurement, ok: dict, last: dict) -> Measurement | None:
        """The sample with each rejected channel replaced by its last accepted value (zero-order hold,
        the attitude propagated with the gyro); None until every channel the observer reads has been
        accepted once."""
        if all(ok.values()) and (meas.power is None or "power" in ok):
            return meas
        vals = {}
        for ch, fld in CHANNELS.items():
            if ch not in ok:
                vals[fld] = None
            elif ok[ch]:
                vals[fld] = getattr(meas, fld)
            elif ch in last:
                vals[fld] = last[ch][1]
            elif ch == "power":
                vals[fld] = None  # never read yet: as if not measured
            elif ch in self._needs_all:
                return None
            else:
                vals[fld] = getattr(meas, fld)  # not read by any stage
        prev = self.held_measurement
        if not ok.get("gyro", True) and ok.get("att", False) and prev is not None:
            # the body rates from the attitude's change: the controller keeps its damping over a gyro
            # dropout (a held rate is no rate feedback at all)
            dt = meas.t - prev.t
            if 0.0 < dt <= self.config.validity.max_gap:
                vals["gyro_B"] = quat_rate(np.asarray(prev.q_WB, dtype=float),
                                           np.asarray(meas.q_WB, dtype=float), dt)
        if not ok.get("att", True) and prev is not None and "gyro" in last:
            # the attitude coasts on the gyro (body rates, FRD): q <- q ⊗ exp(w dt)
            dt = meas.t - prev.t
            if 0.0 < dt <= 1.0:
                q = quat_mul(np.asarray(prev.q_WB, dtype=float), quat_exp(vals["gyro_B"] * dt))
                vals["q_WB"] = q / np.linalg.norm(q)
        return Measurement(meas.t, **vals)

    def stats(self) -> dict:
        """Counts since the last reset (JSON-ready): dropped samples per channel, coasted, invalid."""
        return {"dropped_samples": dict(self.dropped), "coasted_samples": int(self.coasted_samples),
                "invalid_samples": int(self.invalid_samples),
                "saturated_samples": int(self.saturated_samples),
                "model_invalid_samples": int(self.model_invalid_samples)}

    # ------------------------------------------------------------------------ compiled blocks
    #: the measurement arrays :meth:`run` reads (``power`` optional)
    RUN_INPUTS = ("t", "dt", "acc_B", "gyro_B", "omega", "p_W", "v_W", "q_WB", "power")

    @property
    def compiled_reason(self) -> str | None:
        """Why :meth:`run` takes the Python path (:meth:`step` sample by sample); None: it runs compiled."""
        we = self.wind_estimator
        if we is not None and we.params.method == "mlp":
            return "the wind method 'mlp' (a neural network) is evaluated in Python"
        return None

    def _kernel_config(self) -> dict:
        """The compiled chain's parameters, derived from this observer's own fields (one configuration)."""
        from .kernels import OBS_CHANNELS, OBS_FPARAMS

        vc, dm, veh, we = self.config.validity, self._det, self.vehicle, self.wind_estimator
        fp = dict(max_acc=vc.max_acc, max_acc_step=vc.max_acc_step, max_gyro=vc.max_gyro,
                  max_gyro_step=vc.max_gyro_step, max_speed=vc.max_speed, max_position=vc.max_position,
                  omega_limit=self._omega_max, max_power=vc.max_power, quat_norm_tol=vc.quat_norm_tol,
                  max_gap=vc.max_gap, rearm_time=self._rearm_time, mass=veh.mass, g=veh.g,
                  chi2_threshold=dm.chi2_threshold, rel2=dm.rel2, seed_threshold=dm.seed_threshold,
                  nis_gate=dm.nis_gate, power_gate=dm.power_gate, arm_time=dm.arm_time,
                  sat_hi=self._sat_hi, sat_lo=self._sat_lo, model_omega_max=self._model_omega_max,
                  airspeed_max=self._airspeed_max, flying_omega2=self._flying_omega2,
                  saturation_disarms=float(self._saturation_disarms),
                  max_stuck_acc=self._max_stuck["acc"], max_stuck_gyro=self._max_stuck["gyro"])
        for i, a in enumerate("xyz"):
            fp[f"k_f_{a}"], fp[f"k_m_{a}"] = self.gains.k_f[i], self.gains.k_m[i]
        n = veh.n_rotors
        sig_f, rpos, method = np.zeros(3), np.zeros((n, 3)), 0
        if we is not None:
            wp, mo, sp = we.params, we.model, we._sensors
            method = ("power", "force", "fusion").index(wp.method)
            fp.update(veh_k_f=we.vehicle.k_f, power_noise_rel=sp.power_noise_rel,
                      power_noise_abs=sp.power_noise_abs, power_model_W=wp.power_model_W, q_wind=wp.q_wind,
                      q_contact_factor=wp.q_contact_factor, model_rel_force=wp.model_rel_force,
                      gate_f=we.gate if wp.method == "fusion" else math.inf, aero_k_f=mo.k_f, rho=mo.rho,
                      rotor_area=mo.rotor_area, d_xy=mo.d_xy, d_z=mo.d_z, cd_area=mo.cd_area,
                      k_inflow=mo.k_inflow, eta=mo.eta, p_idle=mo.p_idle, power_window=wp.power_window,
                      release_floor2=self._release_floor2, release_keep2=self._release_keep2,
                      release_floor_m2=self._release_floor_m2,
                      reacquire_time=wp.reacquire_time, sigma_p0=wp.sigma_p0, adapt_q=wp.adapt_q,
                      adapt_q_drag=wp.adapt_q_drag, adapt_bound=wp.adapt_bound,
                      adapt_bound_drag=wp.adapt_bound_drag, adapt_vertical_window=wp.adapt_vertical_window,
                      adapt_vertical_sigma=wp.adapt_vertical_sigma,
                      adapt_drag_airspeed=wp.adapt_drag_airspeed if wp.adapt_drag else math.inf,
                      adapt_max_airspeed=wp.adapt_max_airspeed)
            fp.update(release_torque_veto2=self._release_veto2, release_on_drop=float(wp.release_on_drop),
                      restore_wind_onset=float(wp.restore_wind_onset),
                      restore_wind_lookback=float(self._restore_n),
                      release_torque_keep2=self._release_torque_keep2,
                      release_torque_force_keep2=self._release_torque_fkeep2,
                      track_during_contact=float(wp.tracks_contact), q_track_factor=wp.q_track_factor,
                      contact_hold_tau=wp.contact_hold_tau, track_min_airspeed=wp.track_min_airspeed,
                      onset_gate=we.onset_gate, onset_confirm=float(wp.onset_confirm),
                      onset_window=float(we.onset_window), onset_window_gate=we.window_gate,
                      release_onset_step=float(wp.release_onset_step),
                      adapt_drag_ground_speed=wp.adapt_drag_ground_speed,
                      adapt_drag_window=wp.adapt_drag_window, adapt_drag_q_factor=wp.adapt_drag_q_factor,
                      adapt_drag_noise_factor=wp.adapt_drag_noise_factor,
                      hub_velocities=float(wp.hub_velocities))
            if we._ident_prior is not None:  # the identifying filter's prior, as the Python path's
                fp.update({f"ident_prior_{j}": float(v) for j, v in enumerate(we._ident_prior)})
            sig_f, rpos = np.asarray(we.sig_f, float), we.rpos
        from .aero.model import INFLOW_NEWTON

        return {"kind": ("momentum", "acceleration", "hybrid").index(self.config.estimator),
                "wind_mode": we is not None, "method": method, "power_test": bool(dm.power_test),
                "needs": np.array([c in self._needs for c in OBS_CHANNELS]),
                "needs_all": np.array([c in self._needs_all for c in OBS_CHANNELS]),
                "fp": np.array([float(fp.get(k, 0.0)) for k in OBS_FPARAMS]),
                "J": np.ascontiguousarray(veh.J, float),
                "A": np.ascontiguousarray(veh.allocation_matrix, float),
                "info": np.ascontiguousarray(dm.chi2_info, float), "var0": np.asarray(dm.var0, float),
                "sig_f": sig_f, "rpos": np.ascontiguousarray(rpos, float), "nit": INFLOW_NEWTON}

    def _add_counts(self, counts) -> None:
        """Add the compiled observer's ``counts`` (12,) (:func:`aerowrench.kernels.observer_run`:
        dropped per channel and clock, coasted, invalid, saturated, model-invalid samples)."""
        from .kernels import OBS_CHANNELS

        for i, ch in enumerate(OBS_CHANNELS):
            self.dropped[ch] += int(counts[i])
        self.dropped["time"] += int(counts[7])
        self.coasted_samples += int(counts[8])
        self.invalid_samples += int(counts[9])
        self.saturated_samples += int(counts[10])
        self.model_invalid_samples += int(counts[11])

    def _kernel_state(self) -> dict:
        """The compiled chain's state, fresh after :meth:`reset` (kept between :meth:`run` calls)."""
        from .kernels import OBS_STATE, OBS_STATE_SIZE

        ks = getattr(self, "_run_state", None)
        if ks is not None and ks["owner"] is self.dropped:
            return ks
        if self.state.t0 is not None:
            raise ParameterError("Observer.run", "the observer has taken samples through step(): "
                                 "call reset() first (run and step keep separate states)")
        we = self.wind_estimator
        S = np.zeros(OBS_STATE_SIZE)
        S[OBS_STATE["t0"]] = S[OBS_STATE["t_prev"]] = math.nan
        S[OBS_STATE["valid"]] = 1.0
        S[OBS_STATE["rearm_until"]] = S[OBS_STATE["reacquire_until"]] = -math.inf
        ws = None if we is None else we.initial_state()
        S[OBS_STATE["nis_power_avg"]] = 0.0 if ws is None else ws.nis_power_avg
        ks = {"owner": self.dropped, "S": S,
              # with adapt_drag the identifying filter's state after the wind filter's (observer_run)
              "WX": (np.zeros(3) if ws is None
                     else np.concatenate([ws.x] + ([] if ws.xs is None else [ws.xs]))),
              "WP": np.eye(3) if ws is None else np.vstack([ws.P] + ([] if ws.Ps is None else [ws.Ps])),
              "last_has": np.zeros(7, bool), "last_t": np.zeros(7),
              "last_val": np.zeros((7, max(4, self.vehicle.n_rotors))),
              "HIST": np.zeros((1 if we is None else self._release_n + 1, 17))}
        self._run_state = ks
        return ks

    def run(self, arrays, compiled: bool = True) -> dict[str, np.ndarray]:
        """A block of ``N`` samples through the chain in one call: the same outputs as :meth:`step`.

        Parameters
        ----------
        arrays : mapping
            ``t`` (N,) s, ``dt`` (N,) s (each sample's step, as given to :meth:`step`), ``acc_B``,
            ``gyro_B`` (N, 3) body FRD (m/s², rad/s), ``omega`` (N, n) rad/s, ``p_W``, ``v_W``
            (N, 3) world NED (m, m/s), ``q_WB`` (N, 4) (w, x, y, z), ``power`` (N, n) W or absent.
        compiled : bool
            Run the compiled chain (:func:`aerowrench.kernels.observer_run`); False, or where
            :attr:`compiled_reason` says why not: :meth:`step` sample by sample.

        Returns
        -------
        dict
            :attr:`columns` → (N,) arrays (flags as bool). Consecutive calls continue one another
            (a long log in blocks gives the blocks of one call); :meth:`reset` starts afresh. The
            compiled chain keeps its own state: after :meth:`step`, :meth:`reset` before :meth:`run`.
            The dropped-sample counts (:meth:`stats`) add up over both.
        """
        a = {k: (None if arrays.get(k) is None else np.ascontiguousarray(arrays[k], dtype=float))
             for k in self.RUN_INPUTS}
        N = 0 if a["t"] is None else len(a["t"])
        n = self.vehicle.n_rotors
        shapes = {"t": (N,), "dt": (N,), "acc_B": (N, 3), "gyro_B": (N, 3), "omega": (N, n), "p_W": (N, 3),
                  "v_W": (N, 3), "q_WB": (N, 4), "power": (N, n)}
        for k, shape in shapes.items():
            if (a[k] is None and k != "power") or (a[k] is not None and a[k].shape != shape):
                got = "missing" if a[k] is None else f"shape {a[k].shape}"
                raise ParameterError(f"Observer.run.{k}", f"expected shape {shape}, got {got}")
        if not compiled or self.compiled_reason is not None:
            return self._run_steps(a, N)
        from .kernels import OBS_OUT, OBS_OUT_SIZE, observer_run
        from .sim.schema import MODEL_TERMS

        kc, ks = self._kernel_config(), self._kernel_state()
        has_pw = a["power"] is not None
        out = np.empty((OBS_OUT_SIZE, N))  # one contiguous row per quantity
        counts = np.zeros(12, np.int64)
        args = (a["t"], a["dt"], a["acc_B"], a["gyro_B"], a["omega"], a["p_W"], a["v_W"], a["q_WB"],
                a["power"] if has_pw else np.zeros((0, n)), has_pw, kc["kind"], kc["wind_mode"],
                kc["method"], kc["power_test"], kc["needs"], kc["needs_all"], kc["fp"], kc["J"], kc["A"],
                kc["info"], kc["var0"], kc["sig_f"], kc["rpos"], kc["nit"], ks["S"], ks["WX"], ks["WP"],
                ks["last_has"], ks["last_t"], ks["last_val"], ks["HIST"], counts, out)
        # writable C arrays throughout, as the closed loop passes them: the kernel compiles once per
        # argument type, and a read-only array (a log's column, a frozen parameter) is a type of its own
        observer_run(*(np.require(x, requirements=("C", "W")) if isinstance(x, np.ndarray) else x
                       for x in args))
        self._add_counts(counts)
        res = {}
        vec = ("f_ext_W", "m_ext_B", "wind_W", "f_aero_W", "m_aero_B", "f_contact_W", "m_contact_B")
        for base in vec:
            for j, c in enumerate("xyz"):
                res[f"est_{base}_{c}"] = out[OBS_OUT[base] + j]
        for base in ("valid", "saturated", "model_valid"):
            res[f"est_{base}"] = out[OBS_OUT[base]] > 0.5
        for j, c in enumerate(MODEL_TERMS):
            res[f"est_model_scale_{c}"] = out[OBS_OUT["model_scale"] + j]
            res[f"est_model_scale_std_{c}"] = out[OBS_OUT["model_scale_std"] + j]
        res["est_drag_learnt"] = out[OBS_OUT["drag_learnt"]]
        contact = out[OBS_OUT["contact"]] > 0.5
        thr = self._thresholds()
        for d in self.detector_names:
            if d == "contact":
                res["det_contact_stat"], res["det_contact_flag"] = contact.astype(float), contact
                res["det_contact_threshold"] = np.full(N, 0.5)
                continue
            res[f"det_{d}_stat"] = out[OBS_OUT[f"{d}_stat"]]
            res[f"det_{d}_threshold"] = np.full(N, float(thr[d]))
            res[f"det_{d}_flag"] = out[OBS_OUT[f"{d}_flag"]] > 0.5
        if self.localiser is not None:
            # the particle filter only consumes the chain's outputs (nothing feeds back): a pass after
            fB = out[OBS_OUT["f_contact_B"]:OBS_OUT["f_contact_B"] + 3].T
            mc = out[OBS_OUT["m_contact_B"]:OBS_OUT["m_contact_B"] + 3].T
            dts = out[OBS_OUT["dt"]]
            cp, cs = np.full((N, 3), np.nan), np.full((N, 3), np.nan)
            for k in range(N):
                cp[k], cs[k] = self.localiser.step(fB[k], mc[k], bool(contact[k]), float(dts[k]))
            for j, c in enumerate("xyz"):
                res[f"est_contact_point_B_{c}"], res[f"est_contact_point_std_B_{c}"] = cp[:, j], cs[:, j]
        return {c: res[c] for c in self.columns}

    def _run_steps(self, a: dict, N: int) -> dict[str, np.ndarray]:
        """:meth:`run` through :meth:`step`, sample by sample (the reference, and the MLP's path)."""
        cols = self.columns
        out = np.empty((N, len(cols)))
        pw = a["power"]
        for k in range(N):
            m = Measurement(float(a["t"][k]), a["acc_B"][k], a["gyro_B"][k], a["omega"][k], a["p_W"][k],
                            a["v_W"][k], a["q_WB"][k], None if pw is None else pw[k])
            row = self.step(m, float(a["dt"][k])).row()
            out[k] = [row[c] for c in cols]
        return {c: (out[:, i] > 0.5 if c.endswith("_flag") or c in _BOOL_COLUMNS else out[:, i])
                for i, c in enumerate(cols)}


#: the ``est_*`` columns that are flags
_BOOL_COLUMNS = ("est_valid", "est_saturated", "est_model_valid")
