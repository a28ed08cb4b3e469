"""A MuJoCo plant: the same vehicle in an independent simulator, with real contact (the Plant interface).

Conventions (SPEC §1) are the project's at every public boundary: SI units,
world NED, body FRD, quaternions ``(w, x, y, z)`` body->world. MuJoCo is
z-up; inside the model the world frame is **NWU** (x north, y west, z up)
and the body frame **FLU** (forward, left, up). Both are the project's
frames turned by π about the x axis, so one constant matrix
``C = diag(1, -1, -1)`` (a proper rotation, ``C = Cᵀ = C⁻¹``) converts world
and body vectors alike, ``q ↦ (w, x, -y, -z)`` converts quaternions, and
``J ↦ C J C`` the inertia. Conversion happens once, in :func:`ned_to_mj`,
:func:`mj_to_ned`, :func:`quat_ned_to_mj`, :func:`quat_mj_to_ned` and
:func:`inertia_frd_to_flu`, and nowhere else.

The model (:func:`build_mjcf`), generated from :class:`VehicleParams`:

- one free body ``vehicle`` whose frame origin is the CoM (``<inertial
  pos="0 0 0">``, mass and the full inertia tensor, ``inertiafromgeom`` off so
  the collision geoms add no mass); MuJoCo's free joint then has the
  project's state: position and linear velocity of the CoM in the world, the
  angular velocity in the body frame;
- collision geoms from :class:`~aerowrench.contact.localisation.VehicleGeometry`: a
  central box, a capsule per arm and, optionally, a disc per rotor guard;
  :attr:`MujocoPlant.hull` is the convex hull of exactly these shapes (in
  body FRD) for contact localisation;
- a site per rotor hub and one ``<motor>`` actuator per rotor on it with
  gear ``(0, 0, 1, 0, 0, -s_i k_m/k_f)``: the control is the rotor thrust
  ``T_i = k_f ϖ_i²``, applied by MuJoCo's site transmission as a force along
  the rotor axis (+z_FLU = -z_FRD) at the hub plus the reaction torque
  ``s_i k_m ϖ_i²`` about +z_FRD. Rotor thrust and torque go through
  actuators; external wrenches (the project's disturbances and the optional
  aerodynamic model) go through ``xfrc_applied`` at the CoM, evaluated each
  physics step at the attitude predicted half a step ahead (a second-order
  hold, like the built-in RK4's per-stage evaluation);
- an ``imu`` site at the CoM with MuJoCo ``accelerometer`` and ``gyro``
  sensors: :meth:`MujocoPlant.observe` returns their noise-free readings
  converted to FRD (the harness's :class:`~aerowrench.sensors.SensorModel`
  adds noise and bias as for the built-in plant);
- the environment of a :class:`World`: walls (boxes), poles (capsules),
  rods carried by mocap bodies along prescribed paths, and a payload hanging
  from a site below the CoM on a length-limited spatial tendon (a cable:
  it pulls when taut, is slack otherwise).

Rotor speeds follow the built-in plant's first-order motor model in closed
form (time constant ``τ_up`` when speeding up, ``τ_down`` when slowing, the
command held over the control period), evaluated by the same compiled kernel
(:func:`aerowrench.kernels.motor_lag`) at every half step of the period. Over
each physics step the actuator control is the step's Simpson average of
``k_f ϖ(t)²`` (ϖ at the start, the middle and the end of the step: what the
built-in RK4 samples), so both plants see the same rotor impulse per step.

Ground truth, in the project's frames: external wrench = the harness's
disturbances + MuJoCo contacts (:func:`mujoco.mj_contactForce` on every
contact involving a vehicle geom, as the force on the vehicle at the contact
point) + cable tension (the tendon limit's constraint force along the cable
at its attachment) + the aerodynamic model. The contact part and the contact
point (normal-force-weighted mean of the contact positions, body FRD) are
reported in :class:`~aerowrench.plant.PlantTruth`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..contact.localisation import Hull, VehicleGeometry
from ..errors import ParameterError
from ..kernels import motor_lag_series, quat_mul_nb, quat_to_rotmat_nb
from ..vehicle import VehicleParams
from .base import PlantTruth

__all__ = [
    "MujocoPlant",
    "World",
    "Wall",
    "Pole",
    "Rod",
    "Cable",
    "build_mjcf",
    "ned_to_mj",
    "mj_to_ned",
    "quat_ned_to_mj",
    "quat_mj_to_ned",
    "inertia_frd_to_flu",
    "INTEGRATORS",
]

INTEGRATORS = ("Euler", "RK4", "implicitfast")
_C = np.array([1.0, -1.0, -1.0])
_CQ = np.array([1.0, 1.0, -1.0, -1.0])


# --------------------------------------------------------------------------- frames


def ned_to_mj(v) -> np.ndarray:
    """World NED (or body FRD) vectors (..., 3) to MuJoCo's NWU (or FLU): ``C v``."""
    return np.asarray(v, dtype=float) * _C


def mj_to_ned(v) -> np.ndarray:
    """MuJoCo NWU (or FLU) vectors (..., 3) to NED (or FRD): ``C v`` (C is its own inverse)."""
    return np.asarray(v, dtype=float) * _C


def quat_ned_to_mj(q) -> np.ndarray:
    """``q_WB`` (w, x, y, z), NED/FRD, to MuJoCo's NWU/FLU body quaternion: ``(w, x, -y, -z)``.

    ``R_mj = C R_WB C``: conjugation by the rotation π about x, which keeps
    ``w`` and ``x`` and negates ``y`` and ``z``. MuJoCo is also w-first.
    """
    return np.asarray(q, dtype=float) * _CQ


def quat_mj_to_ned(q) -> np.ndarray:
    """MuJoCo body quaternion (w, x, y, z) NWU/FLU to ``q_WB`` NED/FRD (the same map)."""
    return np.asarray(q, dtype=float) * _CQ


def inertia_frd_to_flu(J) -> np.ndarray:
    """Inertia (3, 3) from body FRD to FLU: ``C J C`` (J_xy and J_xz change sign)."""
    J = np.asarray(J, dtype=float)
    return J * np.outer(_C, _C)


# --------------------------------------------------------------------------- world


def _vec3(name, v) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ParameterError(name, f"must be 3 finite numbers, got {v!r}")
    return tuple(float(x) for x in a)


def _pos(name, v) -> float:
    v = float(v)
    if not (math.isfinite(v) and v > 0):
        raise ParameterError(name, f"must be > 0, got {v!r}")
    return v


@dataclass(frozen=True)
class Wall:
    """A flat wall: a box whose face passes through ``point_W`` with outward normal ``normal_W``.

    Parameters
    ----------
    point_W : 3 floats, m, NED -- a point of the face the vehicle can touch
    normal_W : 3 floats, NED -- the face's normal, pointing into free space (normalised here)
    half_size : float, m -- half extent of the (square) face
    half_thickness : float, m
    friction : float -- sliding friction coefficient against the vehicle
    """

    point_W: tuple[float, float, float]
    normal_W: tuple[float, float, float]
    half_size: float = 3.0
    half_thickness: float = 0.05
    friction: float = 0.5

    def __post_init__(self):
        object.__setattr__(self, "point_W", _vec3("Wall.point_W", self.point_W))
        n = np.asarray(_vec3("Wall.normal_W", self.normal_W))
        if np.linalg.norm(n) == 0:
            raise ParameterError("Wall.normal_W", "must be non-zero")
        object.__setattr__(self, "normal_W", tuple(float(x) for x in n / np.linalg.norm(n)))
        for f in ("half_size", "half_thickness", "friction"):
            _pos(f"Wall.{f}", getattr(self, f))


@dataclass(frozen=True)
class Pole:
    """A fixed pole: a capsule from ``start_W`` to ``end_W`` (m, NED) of ``radius`` (m)."""

    start_W: tuple[float, float, float]
    end_W: tuple[float, float, float]
    radius: float = 0.03
    friction: float = 0.5

    def __post_init__(self):
        object.__setattr__(self, "start_W", _vec3("Pole.start_W", self.start_W))
        object.__setattr__(self, "end_W", _vec3("Pole.end_W", self.end_W))
        if np.allclose(self.start_W, self.end_W):
            raise ParameterError("Pole.end_W", "must differ from start_W")
        _pos("Pole.radius", self.radius)
        _pos("Pole.friction", self.friction)


@dataclass(frozen=True)
class Rod:
    """A moving rod (a capsule on a mocap body, infinitely stiff): it pushes whatever is in its way.

    Parameters
    ----------
    times : K floats, s, increasing
    positions_W : K × 3 floats, m, NED -- the rod's centre at those times; linear in
        between, held before the first and after the last
    axis_W : 3 floats, NED -- the rod's direction
    half_length, radius : float, m
    friction : float
    """

    times: tuple[float, ...]
    positions_W: tuple[tuple[float, float, float], ...]
    axis_W: tuple[float, float, float] = (0.0, 0.0, 1.0)
    half_length: float = 0.5
    radius: float = 0.02
    friction: float = 0.5

    def __post_init__(self):
        t = np.asarray(self.times, dtype=float)
        P = np.asarray(self.positions_W, dtype=float)
        if t.ndim != 1 or len(t) < 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ParameterError("Rod.times",
                                 f"must be >= 1 finite, strictly increasing times, got {self.times}")
        if P.shape != (len(t), 3) or not np.all(np.isfinite(P)):
            raise ParameterError("Rod.positions_W",
                                 f"must be one finite (x, y, z) per time, got shape {P.shape}")
        object.__setattr__(self, "times", tuple(float(x) for x in t))
        object.__setattr__(self, "positions_W", tuple(tuple(float(x) for x in p) for p in P))
        a = np.asarray(_vec3("Rod.axis_W", self.axis_W))
        if np.linalg.norm(a) == 0:
            raise ParameterError("Rod.axis_W", "must be non-zero")
        object.__setattr__(self, "axis_W", tuple(float(x) for x in a / np.linalg.norm(a)))
        for f in ("half_length", "radius", "friction"):
            _pos(f"Rod.{f}", getattr(self, f))

    def position_W(self, t) -> np.ndarray:
        """Centre of the rod (..., 3), m NED, at times ``t`` (...)."""
        t = np.asarray(t, dtype=float)
        P = np.asarray(self.positions_W)
        return np.stack([np.interp(t, self.times, P[:, i]) for i in range(3)], axis=-1)


@dataclass(frozen=True)
class Cable:
    """A payload on a cable: a sphere hanging from ``attach_B`` on a tendon of at most ``length``.

    Parameters
    ----------
    length : float, m -- the cable is taut at this distance and slack below it
    payload_mass : float, kg
    payload_radius : float, m (its geom does not collide)
    attach_B : 3 floats, m, body FRD -- attachment point (default 3 cm below the CoM)
    initial_angle : float, rad -- the cable's angle from the vertical at t = 0 (taut)
    initial_azimuth : float, rad -- direction of that swing, from north towards east
    """

    length: float = 0.6
    payload_mass: float = 0.1
    payload_radius: float = 0.03
    attach_B: tuple[float, float, float] = (0.0, 0.0, 0.03)
    initial_angle: float = 0.0
    initial_azimuth: float = 0.0

    def __post_init__(self):
        _pos("Cable.length", self.length)
        _pos("Cable.payload_mass", self.payload_mass)
        _pos("Cable.payload_radius", self.payload_radius)
        object.__setattr__(self, "attach_B", _vec3("Cable.attach_B", self.attach_B))
        if not (math.isfinite(self.initial_angle) and abs(self.initial_angle) < math.pi / 2):
            raise ParameterError("Cable.initial_angle",
                                 f"must be within (-π/2, π/2) rad, got {self.initial_angle}")
        if not math.isfinite(self.initial_azimuth):
            raise ParameterError("Cable.initial_azimuth", "must be finite")

    def initial_offset_W(self) -> np.ndarray:
        """Payload position relative to the attachment point at t = 0 (3,), m NED."""
        a, z = self.initial_angle, self.initial_azimuth
        return self.length * np.array([math.sin(a) * math.cos(z), math.sin(a) * math.sin(z), math.cos(a)])


@dataclass(frozen=True)
class World:
    """The environment around the vehicle (all optional; an empty world is free flight).

    Parameters
    ----------
    walls, poles, rods : tuples of :class:`Wall`, :class:`Pole`, :class:`Rod`
    cable : :class:`Cable` or None
    contact_timeconst : float, s -- MuJoCo ``solref`` time constant of contacts
        (softness; critically damped). Must exceed 2 physics steps.
    """

    walls: tuple[Wall, ...] = ()
    poles: tuple[Pole, ...] = ()
    rods: tuple[Rod, ...] = ()
    cable: Cable | None = None
    contact_timeconst: float = 0.02

    def __post_init__(self):
        _pos("World.contact_timeconst", self.contact_timeconst)

    @property
    def has_contacts(self) -> bool:
        return bool(self.walls or self.poles or self.rods)


# --------------------------------------------------------------------------- MJCF


def _s(a) -> str:
    return " ".join(f"{float(x):.12g}" for x in np.atleast_1d(a))


def build_mjcf(params: VehicleParams, dt: float = 1e-3, world: World | None = None,
               geometry: VehicleGeometry | None = None, integrator: str = "RK4") -> str:
    """The MJCF text of a vehicle (and its world); see the module docstring for the design.

    Every coordinate written is already converted to MuJoCo's NWU/FLU.
    """
    if integrator not in INTEGRATORS:
        raise ParameterError("MujocoPlant.integrator", f"must be one of {INTEGRATORS}, got {integrator!r}")
    world = world or World()
    geometry = geometry or VehicleGeometry.from_params(params)
    J = inertia_frd_to_flu(params.J)
    tc = world.contact_timeconst
    if tc < 2 * dt:
        raise ParameterError("World.contact_timeconst", f"must be >= 2 physics steps ({2 * dt} s), got {tc}")
    L = []
    a = L.append
    a(f'<mujoco model="aerowrench_{params.name}">')
    a('  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>')
    a(f'  <option timestep="{dt:.12g}" gravity="0 0 {-params.g:.12g}" integrator="{integrator}" '
      'density="0" viscosity="0"/>')
    a("  <default>")
    a(f'    <geom solref="{tc:.6g} 1" condim="3"/>')
    a('    <default class="vehicle"><geom contype="1" conaffinity="2" rgba="0.2 0.4 0.9 1"/></default>')
    a('    <default class="world"><geom contype="2" conaffinity="1" rgba="0.6 0.6 0.6 1"/></default>')
    a("  </default>")
    a("  <worldbody>")
    a('    <body name="vehicle" pos="0 0 0">')
    a('      <freejoint name="vehicle_root"/>')
    a(f'      <inertial pos="0 0 0" mass="{params.mass:.12g}" '
      f'fullinertia="{_s([J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]])}"/>')
    for p in geometry.primitives():
        nm = f"vehicle_{p['name']}"
        if p["type"] == "box":
            a(f'      <geom name="{nm}" class="vehicle" type="box" pos="{_s(ned_to_mj(p["center"]))}" '
              f'size="{_s(p["half"])}"/>')
        elif p["type"] == "capsule":
            a(f'      <geom name="{nm}" class="vehicle" type="capsule" '
              f'fromto="{_s(ned_to_mj(p["p0"]))} {_s(ned_to_mj(p["p1"]))}" size="{p["radius"]:.12g}"/>')
        else:
            c, ax, hh = p["center"], p["axis"], p["half_height"]
            a(f'      <geom name="{nm}" class="vehicle" type="cylinder" '
              f'fromto="{_s(ned_to_mj(c - hh * ax))} {_s(ned_to_mj(c + hh * ax))}" '
              f'size="{p["radius"]:.12g}"/>')
    a('      <site name="imu" pos="0 0 0"/>')
    for i, r in enumerate(params.r_B):
        a(f'      <site name="rotor{i}" pos="{_s(ned_to_mj(r))}" size="{params.rotor_radius:.6g}" '
          'type="cylinder"/>')
    if world.cable is not None:
        a(f'      <site name="cable_attach" pos="{_s(ned_to_mj(world.cable.attach_B))}"/>')
    a("    </body>")
    for k, w in enumerate(world.walls):
        n = np.asarray(w.normal_W)
        c = np.asarray(w.point_W) - w.half_thickness * n
        a(f'    <geom name="wall{k}" class="world" type="box" pos="{_s(ned_to_mj(c))}" '
          f'zaxis="{_s(ned_to_mj(n))}" size="{_s([w.half_size, w.half_size, w.half_thickness])}" '
          f'friction="{w.friction:.6g} 0.005 0.0001"/>')
    for k, p in enumerate(world.poles):
        a(f'    <geom name="pole{k}" class="world" type="capsule" '
          f'fromto="{_s(ned_to_mj(p.start_W))} {_s(ned_to_mj(p.end_W))}" size="{p.radius:.12g}" '
          f'friction="{p.friction:.6g} 0.005 0.0001"/>')
    for k, r in enumerate(world.rods):
        ax = ned_to_mj(np.asarray(r.axis_W)) * r.half_length
        a(f'    <body name="rod{k}" mocap="true" pos="{_s(ned_to_mj(r.position_W(0.0)))}">')
        a(f'      <geom name="rod{k}" class="world" type="capsule" fromto="{_s(-ax)} {_s(ax)}" '
          f'size="{r.radius:.12g}" friction="{r.friction:.6g} 0.005 0.0001" rgba="0.8 0.3 0.2 1"/>')
        a("    </body>")
    if world.cable is not None:
        cb = world.cable
        i_p = 0.4 * cb.payload_mass * cb.payload_radius**2
        a('    <body name="payload" pos="0 0 -1">')
        a('      <freejoint name="payload_root"/>')
        a(f'      <inertial pos="0 0 0" mass="{cb.payload_mass:.12g}" diaginertia="{_s([i_p] * 3)}"/>')
        a(f'      <geom name="payload" type="sphere" size="{cb.payload_radius:.12g}" contype="0" '
          'conaffinity="0" rgba="0.9 0.6 0.1 1"/>')
        a('      <site name="payload_attach" pos="0 0 0"/>')
        a("    </body>")
    a("  </worldbody>")
    if world.cable is not None:
        a("  <tendon>")
        a(f'    <spatial name="cable" limited="true" range="0 {world.cable.length:.12g}" width="0.003">')
        a('      <site site="cable_attach"/>')
        a('      <site site="payload_attach"/>')
        a("    </spatial>")
        a("  </tendon>")
    a("  <actuator>")
    ratio = params.k_m / params.k_f
    for i, s in enumerate(params.spin):
        a(f'    <motor name="rotor{i}" site="rotor{i}" gear="0 0 1 0 0 {-s * ratio:.12g}"/>')
    a("  </actuator>")
    a("  <sensor>")
    a('    <accelerometer name="imu_acc" site="imu"/>')
    a('    <gyro name="imu_gyro" site="imu"/>')
    a("  </sensor>")
    a("</mujoco>")
    return "\n".join(L) + "\n"


# --------------------------------------------------------------------------- plant


@dataclass
class _Contact:
    f_W: np.ndarray = field(default_factory=lambda: np.zeros(3))
    m_B: np.ndarray = field(default_factory=lambda: np.zeros(3))
    point_B: np.ndarray | None = None
    normal_force: float = 0.0


class MujocoPlant:
    """The vehicle simulated by MuJoCo (the :class:`~aerowrench.plant.Plant` interface).

    Parameters
    ----------
    params : VehicleParams
        The true vehicle.
    dt : float
        Physics step (s), 1e-5 ≤ dt ≤ 0.01; default 1 ms.
    world : World, optional
        Walls, poles, moving rods, a cable payload. None: free flight.
    geometry : VehicleGeometry, optional
        Collision shape; default :meth:`VehicleGeometry.from_params` (with ``guards``).
    guards : bool
        Rotor guards in the default geometry (off by default).
    integrator : {"RK4", "Euler", "implicitfast"}
        MuJoCo integrator. RK4 (default) matches the built-in plant's
        integration order for free flight; Euler (semi-implicit) is MuJoCo's
        default; contacts work with all three at 1 ms.
    aero : callable or AeroParams, optional
        Aerodynamic model, applied as an external force every physics step
        (evaluated at the step's start state, mid-step rotor speeds and wind,
        held over the step) and reported as part of the external wrench and
        in ``PlantTruth.f_aero_W`` / ``m_aero_B``. Either a callable
        ``aero(x, omega, wind_W) -> (f_B, m_B)``: ``x`` the state (13,) as in
        :mod:`aerowrench.plant.dynamics`, ``omega`` (n,) rotor speeds (rad/s),
        ``wind_W`` (3,) wind velocity (m/s, NED); returning the force (N, body
        FRD, at the CoM) and the torque (N·m, body FRD, about the CoM) -- or an
        :class:`aerowrench.aero.params.AeroParams`, evaluated with the built-in
        plant's own model (:meth:`RigidBodyPlant.aero_truth`: rotor and body
        drag, inflow, rotor power), so that ``PlantTruth.power`` etc. are
        reported too. Default None: no aerodynamics (wind is then refused,
        as by the built-in plant). The wind comes from the harness
        (``simulate(..., wind=...)`` passes ``wind_W`` to :meth:`observe` and
        :meth:`step`).

    Attributes
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
    xml : str -- the generated MJCF
    hull : :class:`~aerowrench.contact.localisation.Hull` -- convex hull of the collision geoms, body FRD
    geometry : VehicleGeometry
    time : float -- simulated time since :meth:`reset` (s)
    """

    name = "mujoco"

    def __init__(self, params: VehicleParams, dt: float = 1e-3, world: World | None = None, *,
                 geometry: VehicleGeometry | None = None, guards: bool = False, integrator: str = "RK4",
                 aero=None):
        try:
            import mujoco
        except ImportError as e:  # pragma: no cover - the extra is installed by the README's commands
            raise ImportError("the MuJoCo plant needs the 'mujoco' extra: pip install -e '.[mujoco]'") from e
        if not (math.isfinite(dt) and 1e-5 <= dt <= 0.01):
            raise ParameterError("dt_physics", f"must be within [1e-5, 0.01] s, got {dt!r}")
        self._mj = mujoco
        self.params = params
        self.dt = float(dt)
        self.world = world or World()
        self.geometry = geometry or VehicleGeometry.from_params(params, guards=guards)
        self.hull = Hull(self.geometry.hull_points())
        self.integrator = integrator
        self.xml = build_mjcf(params, dt, self.world, self.geometry, integrator)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self.aero = aero
        self._aero_fn, self._aero_helper = self._make_aero(aero)
        self._aero_info = None
        m = self.model
        obj = mujoco.mjtObj
        self._vid = mujoco.mj_name2id(m, obj.mjOBJ_BODY, "vehicle")
        self._vgeoms = np.array([m.geom_bodyid[g] == self._vid for g in range(m.ngeom)])
        self._acc_adr = int(m.sensor_adr[mujoco.mj_name2id(m, obj.mjOBJ_SENSOR, "imu_acc")])
        self._gyr_adr = int(m.sensor_adr[mujoco.mj_name2id(m, obj.mjOBJ_SENSOR, "imu_gyro")])
        self._rods = [(int(m.body_mocapid[mujoco.mj_name2id(m, obj.mjOBJ_BODY, f"rod{k}")]), r)
                      for k, r in enumerate(self.world.rods)]
        if self.world.cable is not None:
            self._tendon = mujoco.mj_name2id(m, obj.mjOBJ_TENDON, "cable")
            self._site_v = mujoco.mj_name2id(m, obj.mjOBJ_SITE, "cable_attach")
            self._site_p = mujoco.mj_name2id(m, obj.mjOBJ_SITE, "payload_attach")
            j = mujoco.mj_name2id(m, obj.mjOBJ_JOINT, "payload_root")
            self._pq, self._pv = int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])
        self._ltendon = int(mujoco.mjtConstraint.mjCNSTR_LIMIT_TENDON)
        self._buf6 = np.zeros(6)
        self.omega = np.zeros(params.n_rotors)
        self.time = 0.0
        self._nstep = 0
        self._kf = params.k_f

    # ------------------------------------------------------------------ state
    def reset(self, x0: np.ndarray, omega0: np.ndarray) -> None:
        """Start from state ``x0`` (13,) ``(p_W, v_W, q_WB, w_B)`` (NED/FRD) with rotor speeds ``omega0``."""
        mj = self._mj
        x0 = np.asarray(x0, dtype=float)
        mj.mj_resetData(self.model, self.data)
        d = self.data
        d.qpos[0:3] = ned_to_mj(x0[0:3])
        q = x0[6:10] / np.linalg.norm(x0[6:10])
        d.qpos[3:7] = quat_ned_to_mj(q)
        d.qvel[0:3] = ned_to_mj(x0[3:6])
        d.qvel[3:6] = ned_to_mj(x0[10:13])
        if self.world.cable is not None:
            cb = self.world.cable
            attach_W = x0[0:3] + quat_to_rotmat_nb(q) @ np.asarray(cb.attach_B)
            d.qpos[self._pq:self._pq + 3] = ned_to_mj(attach_W + cb.initial_offset_W())
            d.qpos[self._pq + 3:self._pq + 7] = (1.0, 0.0, 0.0, 0.0)
            d.qvel[self._pv:self._pv + 6] = 0.0
        self.omega = np.asarray(omega0, dtype=float).copy()
        if self._aero_helper is not None:
            self._aero_helper.reset(x0, self.omega)
        self.time = 0.0
        self._nstep = 0
        self._set_mocap(0.0)
        mj.mj_forward(self.model, self.data)

    @property
    def state(self) -> np.ndarray:
        """Current state (13,) in the project's frames."""
        d = self.data
        x = np.empty(13)
        x[0:3] = d.qpos[0:3] * _C
        x[3:6] = d.qvel[0:3] * _C
        x[6:10] = d.qpos[3:7] * _CQ
        x[10:13] = d.qvel[3:6] * _C
        return x

    @property
    def rotor_speeds(self) -> np.ndarray:
        """Current rotor speeds (n,) rad/s."""
        return self.omega.copy()

    def payload_position_W(self) -> np.ndarray | None:
        """Payload centre (3,), m NED, or None without a cable."""
        if self.world.cable is None:
            return None
        return mj_to_ned(self.data.qpos[self._pq:self._pq + 3])

    # ------------------------------------------------------------------ forces
    def _set_mocap(self, t: float) -> None:
        for mid, rod in self._rods:
            self.data.mocap_pos[mid] = ned_to_mj(rod.position_W(t))

    def _make_aero(self, aero):
        if aero is None:
            return None, None
        if callable(aero):
            return aero, None
        from ..aero.params import AeroParams
        from .dynamics import RigidBodyPlant

        if not isinstance(aero, AeroParams):
            raise ParameterError("aero",
                                 f"must be a callable, an AeroParams or None, got {type(aero).__name__}")
        helper = RigidBodyPlant(self.params, self.dt, aero=aero)

        def fn(x, omega, wind_W):
            a = helper.aero_truth(x, omega, wind_W)
            helper.v_induced[0] = a["v_induced"]  # warm start of the next Newton solve
            self._aero_info = a
            return quat_to_rotmat_nb(x[6:10]).T @ a["f_aero_W"], a["m_aero_B"]

        return fn, helper

    def _check_wind(self, wind_W):
        if wind_W is not None and self.aero is None:
            raise ParameterError("wind", "the plant has no aerodynamics: use MujocoPlant(..., aero=...)")

    def _midstep_state(self, dt: float) -> np.ndarray:
        """The state half a step ahead, predicted from the current rates (p + v dt/2, q ⊗ exp(w dt/2)).

        External wrenches are held over a physics step in MuJoCo (``xfrc_applied``
        is a world-frame wrench); evaluating them at the mid-step attitude makes
        that hold second-order accurate for forces fixed in the body or at body
        points, as the built-in RK4 (which re-evaluates them at every stage) is.
        """
        x = self.state
        w = x[10:13]
        a = 0.25 * dt * float(np.linalg.norm(w))  # half the rotation angle of half a step
        if a > 0:
            e = np.concatenate([[math.cos(a)], math.sin(a) * w / np.linalg.norm(w)])
            x[6:10] = quat_mul_nb(x[6:10], e)
        x[0:3] += 0.5 * dt * x[3:6]
        return x

    def _external(self, x, F_W, F_B, P_B, M_B, omega, wind_W):
        """Applied (non-contact) external wrench now: disturbances + aero; (f_W, m_B, f_aero_W, m_aero_B)."""
        R = quat_to_rotmat_nb(x[6:10])
        if F_W.shape[0]:
            F_in_B = F_W @ R + F_B
            f_W = F_W.sum(0) + R @ F_B.sum(0)
            m_B = np.cross(P_B, F_in_B).sum(0) + M_B
        else:
            f_W = np.zeros(3)
            m_B = np.array(M_B, dtype=float)
        fa_W = np.zeros(3)
        ma_B = np.zeros(3)
        if self._aero_fn is not None:
            fa_B, ma_B = self._aero_fn(x, omega, np.zeros(3) if wind_W is None else wind_W)
            fa_W = R @ np.asarray(fa_B, dtype=float)
            ma_B = np.asarray(ma_B, dtype=float)
        return f_W, m_B, fa_W, ma_B, R

    def _apply(self, f_W, m_B, R) -> None:
        """xfrc_applied on the vehicle: force (NED) at the CoM, torque (FRD) about it."""
        xf = self.data.xfrc_applied[self._vid]
        xf[0:3] = f_W * _C
        xf[3:6] = (R @ m_B) * _C

    def _contacts(self, R) -> _Contact:
        """MuJoCo contacts on the vehicle: force (NED), torque about the CoM (FRD), contact point (FRD)."""
        d, m = self.data, self.model
        out = _Contact()
        n = d.ncon
        if n == 0:
            return out
        geom = np.asarray(d.contact.geom[:n])
        on1 = self._vgeoms[geom[:, 0]]
        on2 = self._vgeoms[geom[:, 1]]
        sel = np.flatnonzero(on1 ^ on2)
        if sel.size == 0:
            return out
        com = d.xipos[self._vid]
        F = np.zeros(3)
        T = np.zeros(3)
        P = np.zeros(3)
        wsum = 0.0
        for i in sel:
            self._mj.mj_contactForce(m, d, int(i), self._buf6)
            fr = np.asarray(d.contact.frame[i]).reshape(3, 3)
            f = fr.T @ self._buf6[0:3]  # on geom2, world (NWU)
            tq = fr.T @ self._buf6[3:6]
            if on1[i]:
                f, tq = -f, -tq
            pos = np.asarray(d.contact.pos[i])
            F += f
            T += np.cross(pos - com, f) + tq
            wn = abs(self._buf6[0])
            P += wn * (pos - com)
            wsum += wn
        out.f_W = F * _C
        out.m_B = R.T @ (T * _C)
        out.normal_force = wsum
        if wsum > 1e-9:
            out.point_B = R.T @ ((P / wsum) * _C)
        return out

    def _cable(self, R):
        """Cable tension on the vehicle: force (NED) and torque about the CoM (FRD); tension (N)."""
        d = self.data
        ne = d.nefc
        rows = np.flatnonzero((np.asarray(d.efc_type[:ne]) == self._ltendon)
                              & (np.asarray(d.efc_id[:ne]) == self._tendon))
        if rows.size == 0:
            return np.zeros(3), np.zeros(3), 0.0
        T = float(np.sum(d.efc_force[rows]))
        a = d.site_xpos[self._site_v]
        u = d.site_xpos[self._site_p] - a
        u = u / np.linalg.norm(u)
        f = T * u
        tq = np.cross(a - d.xipos[self._vid], f)
        return f * _C, R.T @ (tq * _C), T

    # ------------------------------------------------------------------ Plant interface
    def observe(self, F_W, F_B, P_B, M_B, contact_mask, M_contact_B, wind_W=None) -> PlantTruth:
        """Truth now, with the disturbance sample of this instant ((D, 3), (D, 3), (3,)) and wind (3,) m/s.

        Sets the rotor thrusts ``k_f ϖ²`` of this instant and the applied
        wrench, runs ``mj_forward`` and reads the state, MuJoCo's
        accelerometer and gyro (converted to FRD), the contacts and the cable.
        """
        self._check_wind(wind_W)
        mj = self._mj
        d = self.data
        x = self.state
        om = self.omega.copy()
        F_W = np.asarray(F_W, dtype=float)
        F_B = np.asarray(F_B, dtype=float)
        f_d, m_d, f_a, m_a, R = self._external(x, F_W, F_B, np.asarray(P_B, dtype=float),
                                               np.asarray(M_B, dtype=float), om, wind_W)
        self._apply(f_d + f_a, m_d + m_a, R)
        d.ctrl[:] = self._kf * om * om
        self._set_mocap(self.time)
        mj.mj_forward(self.model, d)
        acc_B = d.sensordata[self._acc_adr:self._acc_adr + 3] * _C
        con = self._contacts(R)
        f_ext = f_d + f_a + con.f_W
        m_ext = m_d + m_a + con.m_B
        if self.world.cable is not None:
            f_c, m_c, _ = self._cable(R)
            f_ext = f_ext + f_c
            m_ext = m_ext + m_c
        mask = np.asarray(contact_mask, dtype=bool)
        if mask.any():
            from .dynamics import external_wrench

            c = mask[:, None]
            fcd, mcd = external_wrench(x[6:10], np.where(c, F_W, 0.0), np.where(c, F_B, 0.0),
                                       np.asarray(P_B, dtype=float), M_contact_B)
        else:
            fcd, mcd = np.zeros(3), np.asarray(M_contact_B, dtype=float).copy()
        extra = {}
        if self._aero_fn is not None:
            extra = {"f_aero_W": f_a, "m_aero_B": m_a,
                     "wind_W": np.zeros(3) if wind_W is None else np.array(wind_W, dtype=float)}
            if self._aero_helper is not None and self._aero_info is not None:
                a = self._aero_info
                extra.update(thrust=a["thrust"], v_induced=a["v_induced"], aero_power=a["aero_power"],
                             power=a["power"])
        return PlantTruth(x, om, acc_B, f_ext, m_ext, fcd + con.f_W, mcd + con.m_B,
                          contact_point_B=con.point_B, **extra)

    def cable_tension(self) -> float:
        """Cable tension (N) at the last :meth:`observe` (0 without a cable or when slack)."""
        if self.world.cable is None:
            return 0.0
        return self._cable(np.eye(3))[2]

    def gyro(self) -> np.ndarray:
        """MuJoCo's gyro at the last :meth:`observe` (3,), rad/s, body FRD."""
        return self.data.sensordata[self._gyr_adr:self._gyr_adr + 3] * _C

    def step(self, omega_cmd, F_W, F_B, P_B, M_B, record: bool = False, wind_W=None):
        """Advance one control period (S = len(F_W) physics steps) holding ``omega_cmd`` (n,) rad/s.

        ``F_W``, ``F_B`` (S, D, 3) N at ``P_B`` (D, 3) m, ``M_B`` (S, 3) N·m and
        ``wind_W`` (S, 3) m/s NED (or None: still air), one sample per physics
        step (held over it). Returns ``(x (S, 13), omega (S, n))`` after each
        step if ``record``.
        """
        self._check_wind(wind_W)
        mj = self._mj
        p = self.params
        m, d = self.model, self.data
        dt = self.dt
        F_W = np.asarray(F_W, dtype=float)
        F_B = np.asarray(F_B, dtype=float)
        M_B = np.asarray(M_B, dtype=float)
        P_B = np.asarray(P_B, dtype=float)
        S = F_W.shape[0]
        cmd = np.clip(np.asarray(omega_cmd, dtype=float).reshape(-1), p.omega_min, p.omega_max)
        om = np.empty((2 * S + 1, cmd.shape[0]))  # at half steps
        half_steps = (0.5 * dt) * np.arange(2 * S + 1.0)
        motor_lag_series(np.ascontiguousarray(self.omega, dtype=float), cmd, half_steps, p.tau_motor_up,
                         p.tau_motor_down, om)
        Tq = self._kf * om * om
        ctrl = (Tq[0:-1:2] + 4.0 * Tq[1::2] + Tq[2::2]) / 6.0  # Simpson average per step (S, n)
        active = bool(np.any(F_W) or np.any(F_B) or np.any(M_B)) or self._aero_fn is not None
        W = None if wind_W is None else np.asarray(wind_W, dtype=float)
        if not active:
            d.xfrc_applied[self._vid] = 0.0
        rods = bool(self._rods)
        if record:
            X = np.empty((S, 13))
            OM = om[2::2].copy()
        if not (active or rods or record):  # free flight: nothing but the rotor thrust changes per step
            step = mj.mj_step
            for j in range(S):
                d.ctrl = ctrl[j]
                step(m, d)
            self._nstep += S
            self.time = self._nstep * dt
            self.omega = om[-1].copy()
            return None
        if rods:  # mocap positions at the middle of each step, for the whole period at once
            tm = self.time + (np.arange(S) + 0.5) * dt
            rod_pos = [(mid, ned_to_mj(rod.position_W(tm))) for mid, rod in self._rods]
        for j in range(S):
            d.ctrl[:] = ctrl[j]
            if active:
                x = self._midstep_state(dt)
                f_d, m_d, f_a, m_a, R = self._external(x, F_W[j], F_B[j], P_B, M_B[j], om[2 * j + 1],
                                                       None if W is None else W[j])
                self._apply(f_d + f_a, m_d + m_a, R)
            if rods:
                for mid, P in rod_pos:
                    d.mocap_pos[mid] = P[j]
            mj.mj_step(m, d)
            self._nstep += 1
            self.time = self._nstep * dt
            if record:
                X[j] = self.state
        self.omega = om[-1].copy()
        if record:
            return X, OM
        return None
