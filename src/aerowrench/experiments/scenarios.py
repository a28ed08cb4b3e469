"""Scenario files (TOML), validated on load: a wrong field, unit or value is an error naming it.

A scenario holds the vehicle, the simulation settings, the reference
trajectory, the disturbances and the checks its run must pass. Units are SI
and fixed per field (documented in ``docs/scenarios.md``); a field given as a
string with a unit, such as ``"5 N"``, is rejected with the field's unit.
Random draws (band-limited profiles, random directions) take their seed from
the disturbance's own ``seed`` combined with ``[sim].seed``, so ``--seed``
varies every random element of a run reproducibly.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .._files import read_toml_file
from ..control import trajectories as traj
from ..control.tracking import ControllerGains
from ..errors import ParameterError, ScenarioError
from ..estimation.wrench import ESTIMATORS, MIN_GAIN
from ..observer import ObserverConfig, _load_aero_model
from ..plant import disturbances as dist
from ..sensors import FAULT_CHANNELS, FAULT_KINDS, SENSOR_PRESETS, SensorFault
from ..sim.harness import SimConfig
from ..vehicle import PRESETS, VehicleParams, get_preset, replace

__all__ = ["Scenario", "MismatchSpec", "load_scenario", "scenario_dir", "models_dir", "list_scenarios",
           "find_scenario"]

Vec3 = tuple[float, float, float]

#: Longest scenario name (characters): it names run folders and figure titles.
MAX_NAME_CHARS = 200
#: Most physics steps of one run (``duration / dt_physics``).
MAX_STEPS = 100_000_000


def _find_bad(value, bools_ok: bool) -> str | None:
    """Why a raw scenario value is refused (a boolean for a number, NaN or infinity), or None."""
    if isinstance(value, bool):
        return None if bools_ok else f"a boolean ({str(value).lower()}) where a number is expected"
    if isinstance(value, float) and not math.isfinite(value):
        return f"must be finite, got {value}"
    if isinstance(value, list | tuple):
        for v in value:
            if isinstance(v, dict):
                continue  # a table of its own: checked by its own model
            bad = _find_bad(v, bools_ok)
            if bad:
                return bad
    return None


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    @model_validator(mode="before")
    @classmethod
    def _strict_values(cls, data):
        """No boolean where a number belongs (pydantic would read ``true`` as 1), nothing non-finite."""
        if not isinstance(data, dict):
            return data
        for name, value in data.items():
            f = cls.model_fields.get(name)
            if f is None:
                continue
            wants_bool = "bool" in str(f.annotation)
            bad = _find_bad(value, wants_bool)
            if bad:
                raise ValueError(f"{name}: {bad}")
        return data


class VehicleSpec(_M):
    preset: str = "seed"
    file: str | None = None
    mass: float | None = Field(None, gt=0, description="kg")
    note: str = ""

    @field_validator("preset")
    @classmethod
    def _known(cls, v):
        if v not in PRESETS:
            raise ValueError(f"unknown preset {v!r}; known: {', '.join(PRESETS)}")
        return v


class SimSpec(_M):
    duration: float = Field(20.0, gt=0, le=3600, description="s")
    dt_physics: float = Field(1e-3, ge=1e-5, le=0.01, description="s")
    dt_control: float = Field(1e-2, ge=1e-4, le=0.1, description="s")
    estimator: str = "hybrid"
    sensors: str = "realistic"
    seed: int = 0
    compensate: bool = True
    k_f: float = Field(2.0, ge=MIN_GAIN, description="1/s (settling time 2/K at most 200 s)")
    k_m: float = Field(6.0, ge=MIN_GAIN, description="1/s (settling time 2/K at most 200 s)")
    initial_position: Vec3 | None = None
    false_alarm_rate: float = Field(1.0 / 3600.0, gt=0, description="1/s")
    wind_metrics_from: float = Field(0.0, ge=0, description="s: the wind estimate's figures (wind "
                                     "RMSE, speed RMSE, direction error) count samples from this time "
                                     "on, e.g. the hover after a manoeuvre (0: the whole flight, less "
                                     "the settling window)")

    @model_validator(mode="after")
    def _step_count(self):
        if self.wind_metrics_from >= self.duration:
            raise ValueError(f"wind_metrics_from = {self.wind_metrics_from:g} s is not before the end of "
                             f"the flight (duration = {self.duration:g} s)")
        steps = self.duration / self.dt_physics
        if steps > MAX_STEPS:
            raise ValueError(f"duration / dt_physics = {steps:.3g} physics steps; at most {MAX_STEPS:.0e} "
                             "(shorten the run or raise dt_physics)")
        return self

    @field_validator("estimator")
    @classmethod
    def _est(cls, v):
        if v not in ESTIMATORS:
            raise ValueError(f"unknown estimator {v!r}; known: {', '.join(ESTIMATORS)}")
        return v

    @field_validator("sensors")
    @classmethod
    def _sens(cls, v):
        if v not in SENSOR_PRESETS:
            raise ValueError(f"unknown sensor preset {v!r}; known: {', '.join(SENSOR_PRESETS)}")
        return v


class ControllerSpec(_M):
    kp: tuple[float, float, float] | float = Field((2.0, 2.0, 4.0), description="1/s²")
    kv: tuple[float, float, float] | float = Field((4.0, 4.0, 8.0), description="1/s")
    kR: tuple[float, float, float] | float = Field(100.0, description="1/s² per unit inertia")
    kw: tuple[float, float, float] | float = Field(60.0, description="1/s per unit inertia")
    max_tilt: float = Field(1.0471975511965976, gt=0, lt=1.5707963267948966, description="rad")
    note: str = ""


class HoverSpec(_M):
    type: Literal["hover"]
    position: Vec3 = (0.0, 0.0, -1.0)
    yaw: float = 0.0


class HelixSpec(_M):
    type: Literal["helix"]
    radius: float = Field(1.0, ge=0)
    omega: float = 1.0
    z0: float = 0.2
    climb_rate: float = 0.2
    yaw: float = 0.0


class LemniscateSpec(_M):
    type: Literal["lemniscate"]
    a: float = Field(1.0, gt=0)
    period: float = Field(10.0, gt=0)
    altitude: float = 1.0
    yaw: float = 0.0


class WaypointsSpec(_M):
    type: Literal["waypoints"]
    times: list[float] = Field(min_length=1, description="s")
    points: list[Vec3] = Field(min_length=1, description="m, NED")
    yaw: float = 0.0


class CircleSpec(_M):
    type: Literal["circle"]
    radius: float = Field(2.0, ge=0, description="m")
    omega: float = Field(1.0, description="rad/s: the phase rate once spun up (positive: clockwise "
                         "seen from above, north towards east)")
    duration: float = Field(10.0, gt=0, description="s: the circling, ramps included; then the point "
                            "reached is held")
    ramp: float = Field(1.0, gt=0, description="s: the phase rate's smooth rise from 0 at the start "
                        "and fall to 0 at the end (at most half the duration)")
    start: Vec3 = Field((0.0, 0.0, -1.0), description="m, NED: where the circle starts (its centre "
                        "is `radius` south of it)")
    yaw: float = Field(0.0, description="rad, heading")


TrajectorySpec = Annotated[HoverSpec | HelixSpec | LemniscateSpec | WaypointsSpec | CircleSpec,
                           Field(discriminator="type")]


class ConstantP(_M):
    type: Literal["constant"]
    value: float = 1.0


class BoxP(_M):
    type: Literal["box"]
    start: float = Field(0.0, ge=0)
    end: float = math.inf


class PulseP(_M):
    type: Literal["pulse"]
    start: float = Field(0.0, ge=0)
    width: float = Field(0.1, gt=0, le=2.0)


class PiecewiseP(_M):
    type: Literal["piecewise"]
    times: list[float] = Field(min_length=2)
    values: list[float] = Field(min_length=2)


class RandomP(_M):
    type: Literal["random"]
    start: float = Field(0.0, ge=0)
    end: float = math.inf
    mean: float = 0.0
    std: float = Field(1.0, ge=0)
    cutoff_hz: float = Field(1.0, gt=0, le=100)
    seed: int = 0
    clip: tuple[float, float] = (-math.inf, math.inf)


ProfileSpec = Annotated[ConstantP | BoxP | PulseP | PiecewiseP | RandomP, Field(discriminator="type")]


class RandomDirection(_M):
    seed: int = 0
    magnitude: float | tuple[float, float] = Field(1.0, description="N; [lo, hi]: drawn uniformly")
    horizontal: bool = False


class RandomPoint(_M):
    seed: int = 0
    low: Vec3 = Field(description="m, body FRD: lower corner of the box the point is drawn from")
    high: Vec3 = Field(description="m, body FRD: upper corner")


class WindSpec(_M):
    """Physical wind (needs the plant's aerodynamics). Ranges [lo, hi] are drawn with the seed."""

    type: Literal["constant", "dryden", "gust", "sinusoid"] = "constant"
    speed: float | tuple[float, float] = Field(0.0, description="m/s, horizontal mean wind")
    direction_from: float | tuple[float, float] = Field(0.0, description="rad, meteorological (from)")
    vertical: float = Field(0.0, description="m/s, NED (positive = downdraft)")
    intensity: str | float = "light"
    altitude: float = Field(10.0, gt=0, description="m, for the Dryden length scales")
    gust_start: float = Field(0.0, ge=0, description="s")
    gust_duration: float = Field(2.0, gt=0, description="s")
    gust_amplitude: Vec3 = Field((0.0, 0.0, 0.0), description="m/s, world NED peak of the 1-cos gust")
    frequency_hz: float = Field(0.2, gt=0, description="Hz (sinusoid)")
    amplitude: Vec3 = Field((0.0, 0.0, 0.0), description="m/s (sinusoid)")
    seed: int = 0


class WindEstimationSpec(_M):
    """Online wind estimation and discrimination (:mod:`aerowrench.estimation.wind`)."""

    method: Literal["power", "force", "mlp", "fusion"] = "fusion"
    model: str | None = Field(None, description="aero model file (.npz from fit-aero); default "
                              "aerowrench/aero/models/<vehicle preset>.aero.npz of the package")
    q_wind: float = Field(2.0, gt=0, description="m²/s³")
    model_rel_force: float | None = Field(None, gt=0, description="default: the model's stated figure, "
                                          "else 0.15")
    power_test: bool = False
    adapt: bool = Field(False, description="online adaptation of the model's force-balance and power "
                        "gains in contact-free flight")
    adapt_drag: bool = Field(False, description="with adapt: also a drag scale (needs manoeuvres)")
    track_during_contact: bool | None = Field(None, description="keep tracking the wind during a flagged "
                                              "contact, the contact taken as a known force (default: on "
                                              "for the methods force and fusion; false: the wind held)")
    track_min_airspeed: float | None = Field(None, ge=0, description="m/s: the estimated airspeed from "
                                             "which the wind is tracked during a contact (held below "
                                             "it); default 5")
    onset_confirm: int | None = Field(None, ge=0, description="onset confirmation: force samples in a row "
                                      "above the lower level that raise the nis detector (0: off); "
                                      "default 3")
    onset_level: float | None = Field(None, gt=0, lt=1, description="the lower level, as a per-sample "
                                      "chi-squared (3 dof) tail probability; default 0.01")
    onset_window: int | None = Field(None, ge=0, le=16, description="windowed onset test: the in-plane "
                                     "force innovations of this many samples summed against their gate "
                                     "(0: off); default 5")
    release_onset_step: bool | None = Field(None, description="the release rule also ends a contact whose "
                                            "external force and torque undid the steps they rose with; "
                                            "default true")
    adapt_sigma0_inflow: float | None = Field(None, ge=0, description="with adapt_drag: prior 1-sigma of "
                                              "the learnt inflow gain (ln k_inflow; 0: taken as "
                                              "known); default 0.3")


class ForceSpec(_M):
    type: Literal["force"]
    kind: Literal["contact", "wind"] = "contact"
    vector: Vec3 | None = Field(None, description="N at profile gain 1")
    random_direction: RandomDirection | None = None
    point: Vec3 = Field((0.0, 0.0, 0.0), description="m, body FRD")
    random_point: RandomPoint | None = None
    frame: Literal["W", "B"] = "W"
    profile: list[ProfileSpec] = Field(min_length=1)
    note: str = ""


class TorqueSpec(_M):
    type: Literal["torque"]
    kind: Literal["contact", "wind"] = "wind"
    vector: Vec3 = Field(description="N·m at profile gain 1, body frame")
    profile: list[ProfileSpec] = Field(min_length=1)
    note: str = ""


class PayloadSpec(_M):
    type: Literal["payload"]
    mass: float = Field(gt=0, le=50, description="kg")
    point: Vec3 = Field(description="m, body FRD")
    start: float = Field(0.0, ge=0)
    end: float = math.inf
    note: str = ""


DisturbanceSpec = Annotated[ForceSpec | TorqueSpec | PayloadSpec, Field(discriminator="type")]


class FaultSpec(_M):
    """A sensor fault injected into the measurements (``[[fault]]``;
    :class:`~aerowrench.sensors.SensorFault`)."""

    channel: str = Field(description=f"one of {', '.join(FAULT_CHANNELS)}")
    kind: str = Field(description="nan: one NaN sample; dropout: no data for `duration`; spike: one "
                      "sample × `factor`; stuck: the value at `start` repeated for `duration`")
    start: float = Field(ge=0, description="s")
    duration: float = Field(0.0, ge=0, description="s (dropout, stuck)")
    factor: float = Field(1e6, description="spike: the sample multiplied by this")
    note: str = ""

    @field_validator("channel", "kind")
    @classmethod
    def _known(cls, v, info):
        known = FAULT_CHANNELS if info.field_name == "channel" else FAULT_KINDS
        if v not in known:
            raise ValueError(f"unknown {info.field_name} {v!r}; known: {', '.join(known)}")
        return v


class ChecksSpec(_M):
    recover_by: float | None = Field(None, gt=0, description="s: back within 5 cm and staying")
    detect_within: float | None = Field(None, gt=0, description="s after each contact onset")
    no_detection_before_onset: bool = True
    max_wind_rmse: float | None = Field(None, gt=0, description="m/s")
    max_contact_force_rmse: float | None = Field(None, gt=0, description="N")
    max_false_alarms: int | None = Field(None, ge=0)


class WallSpec(_M):
    point: Vec3 = Field(description="m, NED: a point of the face")
    normal: Vec3 = Field(description="NED: the face's normal, towards free space")
    half_size: float = Field(3.0, gt=0, description="m")
    half_thickness: float = Field(0.05, gt=0, description="m")
    friction: float = Field(0.5, gt=0)


class PoleSpec(_M):
    start: Vec3 = Field(description="m, NED")
    end: Vec3 = Field(description="m, NED")
    radius: float = Field(0.03, gt=0, description="m")
    friction: float = Field(0.5, gt=0)


class RodSpec(_M):
    times: list[float] = Field(min_length=1, description="s")
    positions: list[Vec3] = Field(min_length=1, description="m, NED: the rod's centre")
    axis: Vec3 = (0.0, 0.0, 1.0)
    half_length: float = Field(0.5, gt=0, description="m")
    radius: float = Field(0.02, gt=0, description="m")
    friction: float = Field(0.5, gt=0)


class CableSpec(_M):
    length: float = Field(0.6, gt=0, description="m")
    payload_mass: float = Field(0.1, gt=0, le=50, description="kg")
    payload_radius: float = Field(0.03, gt=0, description="m")
    attach: Vec3 = Field((0.0, 0.0, 0.03), description="m, body FRD")
    initial_angle: float = Field(0.0, description="rad from the vertical")
    initial_azimuth: float = Field(0.0, description="rad from north towards east")


class WorldSpec(_M):
    """Environment of the MuJoCo plant (``[world]``; needs ``--plant mujoco``, the default with it)."""

    wall: list[WallSpec] = []
    pole: list[PoleSpec] = []
    rod: list[RodSpec] = []
    cable: CableSpec | None = None
    contact_timeconst: float = Field(0.02, gt=0, description="s")
    integrator: Literal["RK4", "Euler", "implicitfast"] = "RK4"
    guards: bool = False
    localise: bool = True
    note: str = ""


Scale = float | tuple[float, float]


class MismatchSpec(_M):
    """The plant against the estimator's model (``[mismatch]``).

    The plant flies the perturbed vehicle and aerodynamics; the observer and the controller keep
    the nominal ones (the ``[vehicle]`` and the aerodynamic model of ``[wind_estimation]``). A
    value ``[lo, hi]`` is drawn uniformly per run from ``seed`` combined with ``[sim].seed``, so a
    sweep samples it run by run.
    """

    rotor_drag_scale: Scale = Field(1.0, description="dimensionless: the plant's rotor drag "
                                    "coefficients (AeroParams.rotor_drag) times this")
    body_drag_scale: Scale = Field(1.0, description="dimensionless: the plant's body drag area C_D·A "
                                   "(AeroParams.cd_area) times this")
    inflow_scale: Scale = Field(1.0, description="dimensionless: the plant's inflow thrust gain "
                                "k_inflow times this")
    mass_scale: Scale = Field(1.0, description="dimensionless: the plant's mass times this (inertia "
                              "unchanged)")
    mass_offset: Scale = Field(0.0, description="kg added to the plant's mass after the scale")
    motor_efficiency_scale: Scale = Field(1.0, description="dimensionless: the plant's motor + ESC "
                                          "efficiency eta_motor times this (more electrical power for "
                                          "the same shaft power below 1)")
    com_offset: Vec3 = Field((0.0, 0.0, 0.0), description="m, body FRD: the plant's centre of mass "
                             "relative to the model's (the rotor hubs move by minus this; inertia "
                             "unchanged)")
    seed: int = 0
    note: str = ""

    @field_validator("rotor_drag_scale", "body_drag_scale", "inflow_scale", "mass_scale",
                     "motor_efficiency_scale")
    @classmethod
    def _scale(cls, v):
        lo, hi = v if isinstance(v, tuple) else (v, v)
        if not (0 <= lo <= hi):
            raise ValueError(f"must be >= 0 (a range [lo, hi] with 0 <= lo <= hi), got {v}")
        return v

    @field_validator("mass_offset")
    @classmethod
    def _offset(cls, v):
        if isinstance(v, tuple) and not v[0] <= v[1]:
            raise ValueError(f"a range [lo, hi] needs lo <= hi, got {list(v)}")
        return v

    def touches_aero(self) -> bool:
        """Whether a field perturbs the plant's aerodynamics (which needs a ``[wind]`` section)."""
        return any(getattr(self, f) != 1.0 for f in ("rotor_drag_scale", "body_drag_scale",
                                                      "inflow_scale", "motor_efficiency_scale"))


class Scenario(_M):
    """A validated scenario (the TOML file's content)."""

    name: str = Field(min_length=1, max_length=MAX_NAME_CHARS)
    description: str = ""
    paper: str = ""
    tags: list[str] = []
    vehicle: VehicleSpec = VehicleSpec()
    sim: SimSpec = SimSpec()
    controller: ControllerSpec = ControllerSpec()
    trajectory: TrajectorySpec = HoverSpec(type="hover")
    disturbance: list[DisturbanceSpec] = []
    fault: list[FaultSpec] = []
    wind: WindSpec | None = None
    wind_estimation: WindEstimationSpec | None = None
    checks: ChecksSpec = ChecksSpec()
    world: WorldSpec | None = None
    mismatch: MismatchSpec | None = None

    # builders ---------------------------------------------------------------
    def build_vehicle(self) -> VehicleParams:
        v = self.vehicle
        if v.file:
            from ..io.identify import read_vehicle_file

            veh = read_vehicle_file(v.file)
        else:
            veh = get_preset(v.preset)
        if v.mass is not None:
            veh = replace(veh, mass=v.mass)
        return veh

    def draw_mismatch(self) -> dict:
        """The run's ``[mismatch]`` values (ranges drawn with the seed); {} without the section.

        Keys: the :class:`MismatchSpec` fields (floats, ``com_offset`` a 3-tuple in m, body FRD).
        """
        mm = self.mismatch
        if mm is None:
            return {}
        rng = np.random.default_rng(self._seed(mm.seed))
        out = {f: self._draw(getattr(mm, f), rng) for f in (
            "rotor_drag_scale", "body_drag_scale", "inflow_scale", "mass_scale", "mass_offset",
            "motor_efficiency_scale")}
        out["com_offset"] = tuple(float(x) for x in mm.com_offset)
        return out

    def build_plant_vehicle(self) -> VehicleParams:
        """The vehicle the plant flies: :meth:`build_vehicle` perturbed by ``[mismatch]``."""
        veh = self.build_vehicle()
        d = self.draw_mismatch()
        if not d:
            return veh
        mass = veh.mass * d["mass_scale"] + d["mass_offset"]
        if not mass > 0:
            raise ScenarioError(f"{self.name}: mismatch: the plant's mass {veh.mass:g} kg × "
                                f"{d['mass_scale']:g} + {d['mass_offset']:g} kg = {mass:g} kg is not > 0")
        c = np.asarray(d["com_offset"])
        hubs = tuple(tuple(float(x) for x in np.asarray(r) - c) for r in veh.rotor_positions)
        try:
            return replace(veh, mass=mass, rotor_positions=hubs)
        except ParameterError as e:
            raise ScenarioError(f"{self.name}: mismatch: {e}") from None

    def build_plant_aero(self):
        """The plant's :class:`~aerowrench.aero.params.AeroParams`: the vehicle preset's, perturbed
        by ``[mismatch]``; None without a ``[wind]`` section (no plant aerodynamics)."""
        import dataclasses

        from ..aero.params import aero_preset

        if self.wind is None:
            return None
        aero = aero_preset(self.vehicle.preset)
        d = self.draw_mismatch()
        if not d:
            return aero
        try:
            motor = dataclasses.replace(aero.motor,
                                        eta_motor=aero.motor.eta_motor * d["motor_efficiency_scale"])
        except ValueError as e:
            raise ScenarioError(f"{self.name}: mismatch.motor_efficiency_scale: {e}") from None
        return dataclasses.replace(
            aero, name=f"{aero.name}+mismatch",
            rotor_drag=tuple(x * d["rotor_drag_scale"] for x in aero.rotor_drag),
            cd_area=aero.cd_area * d["body_drag_scale"], k_inflow=aero.k_inflow * d["inflow_scale"],
            motor=motor)

    def model_kwargs(self, plant=None) -> dict:
        """What :func:`~aerowrench.sim.harness.simulate` needs besides the plant vehicle: the nominal
        vehicle as the observer's and controller's model and, for the built-in plant (``plant``
        None), the plant's aerodynamics."""
        kw = {"estimator_vehicle": self.build_vehicle()}
        if plant is None and self.mismatch is not None and self.wind is not None:
            kw["aero"] = self.build_plant_aero()
        return kw

    def build_trajectory(self):
        t = self.trajectory
        d = t.model_dump(exclude={"type"})
        if t.type == "waypoints":
            return traj.Waypoints(tuple(t.times), tuple(t.points), t.yaw)
        try:
            return {"hover": traj.Hover, "helix": traj.Helix, "lemniscate": traj.Lemniscate,
                    "circle": traj.Circle}[t.type](**d)
        except ParameterError as e:
            raise ScenarioError(f"{self.name}: trajectory: {e}") from None

    @staticmethod
    def _draw(v, rng) -> float:
        return float(rng.uniform(v[0], v[1])) if isinstance(v, tuple) else float(v)

    def build_wind(self):
        """The wind field (:mod:`aerowrench.aero.wind`), or None."""
        from ..aero import wind as aw

        w = self.wind
        if w is None:
            return None
        rng = np.random.default_rng(self._seed(w.seed))
        speed = self._draw(w.speed, rng)
        dirn = self._draw(w.direction_from, rng)
        try:
            if w.type == "constant":
                return aw.ConstantWind(speed, dirn, w.vertical)
            mean = np.asarray(aw.ConstantWind(speed, dirn, w.vertical).velocity_W(np.zeros(1))[0])
            if w.type == "dryden":
                return aw.DrydenTurbulence(tuple(mean), intensity=w.intensity, altitude_m=w.altitude,
                                           seed=self._seed(w.seed + 1))
            if w.type == "gust":
                return aw.SumWind((aw.ConstantWind(speed, dirn, w.vertical),
                                   aw.OneMinusCosineGust(w.gust_start, w.gust_duration, w.gust_amplitude)))
            return aw.SinusoidalWind(tuple(mean), w.amplitude, w.frequency_hz)
        except ValueError as e:
            raise ScenarioError(f"{self.name}: wind: {e}") from None

    def build_observer(self, estimator: str | None = None, estimator_gains=None,
                       localise: bool = False) -> ObserverConfig:
        """The observer of a run: ``[sim]``'s estimator and detector settings, ``[wind_estimation]``
        as its wind section, localisation when asked for (MuJoCo worlds with contacts)."""
        s = self.sim
        kw = dict(estimator=estimator or s.estimator, k_f=s.k_f, k_m=s.k_m,
                  false_alarm_rate=s.false_alarm_rate)
        if estimator_gains is not None:
            kw.update(k_f=estimator_gains.k_f, k_m=estimator_gains.k_m)
        we = self.wind_estimation
        if we is not None:
            kw["wind"] = dict(model=we.model or self.vehicle.preset, method=we.method, q_wind=we.q_wind,
                              model_rel_force=we.model_rel_force, power_test=we.power_test,
                              adapt=we.adapt, adapt_drag=we.adapt_drag,
                              track_during_contact=we.track_during_contact)
            # None: the filter's default
            for f in ("track_min_airspeed", "onset_confirm", "onset_level", "onset_window",
                      "release_onset_step", "adapt_sigma0_inflow"):
                if getattr(we, f) is not None:
                    kw["wind"][f] = getattr(we, f)
        if localise:
            guards = bool(self.world and self.world.guards)
            kw["localisation"] = dict(hull="vehicle+guards" if guards else "vehicle")
        try:
            oc = ObserverConfig.model_validate(kw)
        except ValidationError as e:
            raise ScenarioError(_fmt_error(f"{self.name}: observer", e)) from None
        if we is not None:
            try:
                _load_aero_model(oc.wind.model)
            except ParameterError as e:
                raise ScenarioError(f"{self.name}: wind_estimation.model: {e}") from None
        return oc

    def _seed(self, s: int) -> int:
        return int(np.random.SeedSequence([s, self.sim.seed]).generate_state(1)[0])

    def _profile(self, specs) -> dist.Profile:
        out = []
        for p in specs:
            if p.type == "constant":
                out.append(dist.Constant(p.value))
            elif p.type == "box":
                out.append(dist.Box(p.start, p.end))
            elif p.type == "pulse":
                out.append(dist.HalfSinePulse(p.start, p.width))
            elif p.type == "piecewise":
                out.append(dist.PiecewiseLinear(tuple(p.times), tuple(p.values)))
            elif p.type == "random":
                out.append(dist.BandLimitedRandom(p.start, p.end, p.mean, p.std, p.cutoff_hz,
                                                  self._seed(p.seed), clip=tuple(p.clip)))
        return out[0] if len(out) == 1 else dist.Product(tuple(out))

    def build_disturbances(self) -> list:
        items = []
        for i, d in enumerate(self.disturbance):
            where = f"disturbance[{i}]"
            try:
                if d.type == "force":
                    if (d.vector is None) == (d.random_direction is None):
                        raise ParameterError(where, "give exactly one of 'vector' and 'random_direction'")
                    if d.vector is not None:
                        vec = d.vector
                    else:
                        rd = d.random_direction
                        rng = np.random.default_rng(self._seed(rd.seed))
                        u = rng.standard_normal(3)
                        if rd.horizontal:
                            u[2] = 0.0
                        mag = self._draw(rd.magnitude, rng)
                        vec = tuple(mag * u / np.linalg.norm(u))
                    point = d.point
                    if d.random_point is not None:
                        rp = d.random_point
                        rng = np.random.default_rng(self._seed(rp.seed))
                        point = tuple(rng.uniform(rp.low, rp.high))
                    items.append(dist.PointForce(vec, point, self._profile(d.profile), d.frame, d.kind))
                elif d.type == "torque":
                    items.append(dist.Torque(d.vector, self._profile(d.profile), d.kind))
                else:
                    items.append(dist.Payload(d.mass, d.point, d.start, d.end))
            except ParameterError as e:
                raise ScenarioError(f"{self.name}: {where}: {e}") from None
        return items

    def build_config(self, estimator: str | None = None, seed: int | None = None,
                     localise: bool = False, **overrides) -> SimConfig:
        """The run's :class:`SimConfig` (``overrides``: its fields; ``estimator_gains`` replaces the
        observer's gains)."""
        s = self.sim
        c = self.controller
        try:
            cg = ControllerGains(kp=c.kp, kv=c.kv, kR=c.kR, kw=c.kw, max_tilt=c.max_tilt,
                                 compensate_force=s.compensate, compensate_torque=s.compensate)
        except ParameterError as e:
            raise ScenarioError(f"{self.name}: controller: {e}") from None
        obs = self.build_observer(estimator, overrides.pop("estimator_gains", None), localise)
        kw = dict(
            duration=s.duration, dt_physics=s.dt_physics, dt_control=s.dt_control, observer=obs,
            controller_gains=cg, sensors=SENSOR_PRESETS[s.sensors],
            seed=s.seed if seed is None else seed, initial_position=s.initial_position,
            faults=tuple(SensorFault(f.channel, f.kind, f.start, f.duration, f.factor) for f in self.fault),
            wind_metrics_from=s.wind_metrics_from,
        )
        kw.update(overrides)
        try:
            return SimConfig(**kw)
        except ParameterError as e:
            raise ScenarioError(f"{self.name}: sim: {e}") from None

    def build_world(self):
        """The MuJoCo :class:`~aerowrench.plant.mujoco.World` of ``[world]``, or None."""
        from ..plant import mujoco as mp

        w = self.world
        if w is None:
            return None
        try:
            return mp.World(
                walls=tuple(mp.Wall(x.point, x.normal, x.half_size, x.half_thickness, x.friction)
                            for x in w.wall),
                poles=tuple(mp.Pole(x.start, x.end, x.radius, x.friction) for x in w.pole),
                rods=tuple(mp.Rod(tuple(x.times), tuple(x.positions), x.axis, x.half_length, x.radius,
                                  x.friction) for x in w.rod),
                cable=None if w.cable is None else mp.Cable(
                    w.cable.length, w.cable.payload_mass, w.cable.payload_radius, w.cable.attach,
                    w.cable.initial_angle, w.cable.initial_azimuth),
                contact_timeconst=w.contact_timeconst,
            )
        except ParameterError as e:
            raise ScenarioError(f"{self.name}: world: {e}") from None

    def plant_kind(self, plant: str | None = None) -> str:
        """``plant`` if given, else ``"mujoco"`` with a ``[world]`` and ``"builtin"`` without."""
        kind = plant or ("mujoco" if self.world is not None else "builtin")
        if kind not in ("builtin", "mujoco"):
            raise ScenarioError(f"{self.name}: plant: must be 'builtin' or 'mujoco', got {kind!r}")
        if kind == "builtin" and self.world is not None:
            raise ScenarioError(f"{self.name}: world: walls, poles, rods and cables need the MuJoCo plant "
                                "(--plant mujoco)")
        return kind

    def build_plant(self, plant: str | None = None, dt_physics: float | None = None):
        """The plant of a run: a :class:`~aerowrench.plant.mujoco.MujocoPlant` (with the world) or
        None for the built-in one (which :func:`~aerowrench.sim.harness.simulate` then builds)."""
        if self.plant_kind(plant) == "builtin":
            return None
        from ..plant.mujoco import MujocoPlant

        w = self.world
        # the same aerodynamics as the built-in plant's, through xfrc_applied
        aero = self.build_plant_aero()
        return MujocoPlant(self.build_plant_vehicle(), dt_physics or self.sim.dt_physics, self.build_world(),
                           guards=bool(w and w.guards), integrator=w.integrator if w else "RK4", aero=aero)

    def with_seed(self, seed: int) -> Scenario:
        """The same scenario with ``[sim].seed`` replaced (every random draw changes)."""
        return self.model_copy(update={"sim": self.sim.model_copy(update={"seed": seed})})


def _fmt_error(path: str, e: ValidationError) -> str:
    lines = [f"{path}: invalid scenario ({e.error_count()} error(s))"]
    for err in e.errors():
        loc = ".".join(str(x) for x in err["loc"] if not (isinstance(x, str) and x in (
            "hover", "helix", "lemniscate", "constant", "box", "pulse", "piecewise", "random",
            "force", "torque", "payload", "waypoints", "circle")))
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown field"
        elif isinstance(err.get("input"), str) and err["type"].startswith(("float", "int")):
            desc = ""
            msg += f" (give a plain number in SI units{desc}, got {err['input']!r:.80})"
        lines.append(f"  {loc}: {msg}")
    return "\n".join(lines)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; every problem is a :class:`ScenarioError` naming the field."""
    path = Path(path)
    # size (MAX_TOML_BYTES), UTF-8, syntax and nesting depth checked; errors name the file
    data = read_toml_file(path, "a scenario file", ScenarioError)
    if not data:
        raise ScenarioError(f"{path}: the file is empty: a scenario needs at least a [trajectory] (see "
                            "the shipped scenarios, 'aerowrench list')")
    data.setdefault("name", path.stem)
    try:
        sc = Scenario.model_validate(data)
    except ValidationError as e:
        raise ScenarioError(_fmt_error(str(path), e)) from None
    # build once so that value errors inside the physics objects surface at load time
    try:
        sc.build_vehicle()
        sc.build_trajectory()
        sc.build_disturbances()
        sc.build_config()
        sc.build_wind()
        if sc.mismatch is not None and sc.mismatch.touches_aero() and sc.wind is None:
            raise ScenarioError(f"{path}: mismatch: drag, inflow and motor-efficiency scales perturb the "
                                "plant's aerodynamics, which need a [wind] section (speed = 0 for calm air)")
        sc.build_plant_vehicle()
        sc.build_plant_aero()
        if sc.wind_estimation is not None and sc.wind is None:
            raise ScenarioError(f"{path}: wind_estimation needs a [wind] section (use speed = 0 for calm "
                                "air): the estimator's model needs the plant's aerodynamics")
        sc.build_world()
    except ParameterError as e:
        raise ScenarioError(f"{path}: {e}") from None
    except ScenarioError as e:
        if str(path) in str(e):
            raise
        raise ScenarioError(f"{path}: {e}") from None
    except (ArithmeticError, ValueError) as e:  # e.g. a random range too wide to draw from
        raise ScenarioError(f"{path}: a value is out of range ({type(e).__name__}: {e})") from None
    return sc


def _package_dir(package: str, name: str) -> Path:
    """Folder ``name`` of package data shipped inside ``package`` (an installed, unzipped package)."""
    from importlib.resources import files

    return Path(str(files(package) / name))


def models_dir() -> Path:
    """The fitted aerodynamic models shipped with the package (``aerowrench/aero/models/``)."""
    return _package_dir("aerowrench.aero", "models")


def scenario_dir() -> Path:
    """The scenarios shipped with the package (``aerowrench/experiments/scenarios/``;
    ``AEROWRENCH_SCENARIOS`` overrides)."""
    import os

    env = os.environ.get("AEROWRENCH_SCENARIOS")
    if env:
        return Path(env)
    return _package_dir("aerowrench.experiments", "scenarios")


def list_scenarios() -> list[Path]:
    """Scenario files shipped with the package, sorted by name."""
    return sorted(scenario_dir().glob("*.toml"))


def find_scenario(name_or_path: str) -> Path:
    """A scenario by file path or by name (``exp1_wind_hover``)."""
    p = Path(name_or_path)

    def exists(q: Path) -> bool:
        try:
            return q.exists()
        except (OSError, ValueError):  # a name too long for the file system, a NUL byte
            return False

    if p.suffix == ".toml" or exists(p):
        return p
    cand = scenario_dir() / f"{name_or_path}.toml"
    if exists(cand):
        return cand
    from ..errors import did_you_mean

    stems = [q.stem for q in list_scenarios()]
    raise ScenarioError(f"no scenario {name_or_path!r}{did_you_mean(name_or_path, stems)} "
                        f"(known: {', '.join(stems)})")
