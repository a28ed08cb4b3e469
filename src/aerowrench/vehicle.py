"""Vehicle parameters, presets, rotor model and control allocation (SPEC §2).

Frames: body FRD, origin at the centre of mass. Rotor ``i`` sits at
``rotor_positions[i]`` (m, body frame), makes thrust ``T_i = k_f·ϖ_i²`` along
``-z_B`` and a reaction torque ``s_i·k_m·ϖ_i²`` about ``+z_B``, where
``s_i = rotor_spin[i]``. ``s_i = +1`` is a rotor turning counter-clockwise
seen from above (its drag torque on the body is clockwise seen from above,
i.e. about +z_B in FRD).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from ._files import read_toml_file
from .errors import ParameterError

__all__ = [
    "VehicleParams",
    "quad_geometry",
    "hexa_geometry",
    "rotor_wrench",
    "allocate",
    "SEED",
    "SMALL",
    "LARGE",
    "HEAVY",
    "PRESETS",
    "get_preset",
    "replace",
    "read_vehicle_toml",
]

G = 9.81
#: Most rotors a vehicle may have (larger counts are refused as implausible).
MAX_ROTORS = 64
#: Longest vehicle name (characters).
MAX_NAME_CHARS = 200


def _finite(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParameterError(name, f"must be a number (SI units), got {value!r:.80}")
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(name, f"must be finite, got {value!r}")
    return value


#: Inertias that break the triangle inequality of the principal moments by less than this
#: fraction get a warning, not a refusal (RotorPy's Crazyflie does, by 1 %: rounded figures).
TRIANGLE_TOLERANCE = 0.02


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of a multirotor, validated on creation.

    Parameters
    ----------
    name : str
        Preset or file name, for logs.
    mass : float
        Total mass (kg), > 0.
    inertia : tuple of 3 tuples of 3 floats
        Inertia about the CoM in the body frame (kg·m²), symmetric positive
        definite and physically realisable (triangle inequality of the
        principal moments).
    rotor_positions : tuple of (x, y, z) tuples
        Hub positions in the body frame (m), at least 4 rotors.
    rotor_spin : tuple of int
        ``+1`` or ``-1`` per rotor: sign of the reaction torque about ``+z_B``.
    k_f : float
        Thrust coefficient (N/(rad/s)²), > 0.
    k_m : float
        Reaction-torque coefficient (N·m/(rad/s)²), > 0.
    rotor_radius : float
        Propeller radius (m), > 0.
    omega_min, omega_max : float
        Rotor speed limits (rad/s), ``0 <= omega_min < omega_max``.
    tau_motor_up, tau_motor_down : float
        First-order motor time constants when speeding up / slowing down (s),
        ``>= 0``; 0 means an ideal motor.
    g : float
        Gravitational acceleration (m/s²).
    source : str
        Where the numbers come from.
    """

    name: str
    mass: float
    inertia: tuple[tuple[float, float, float], ...]
    rotor_positions: tuple[tuple[float, float, float], ...]
    rotor_spin: tuple[int, ...]
    k_f: float
    k_m: float
    rotor_radius: float
    omega_min: float
    omega_max: float
    tau_motor_up: float = 0.0
    tau_motor_down: float = 0.0
    g: float = G
    source: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        c = "VehicleParams"
        if not isinstance(self.name, str):
            raise ParameterError(f"{c}.name", f"must be a string, got {self.name!r:.80}")
        if len(self.name) > MAX_NAME_CHARS:
            raise ParameterError(f"{c}.name", f"longer than {MAX_NAME_CHARS} characters ({len(self.name)})")
        if not isinstance(self.source, str):
            raise ParameterError(f"{c}.source", f"must be a string, got {self.source!r:.80}")
        for f in ("mass", "k_f", "k_m", "rotor_radius", "omega_max", "g"):
            v = _finite(f"{c}.{f}", getattr(self, f))
            if v <= 0:
                raise ParameterError(f"{c}.{f}", f"must be > 0, got {v!r}")
        for f in ("omega_min", "tau_motor_up", "tau_motor_down"):
            v = _finite(f"{c}.{f}", getattr(self, f))
            if v < 0:
                raise ParameterError(f"{c}.{f}", f"must be >= 0, got {v!r}")
        if self.omega_min >= self.omega_max:
            raise ParameterError(
                f"{c}.omega_min",
                f"must be below omega_max ({self.omega_max}), got {self.omega_min}",
            )
        J = _matrix(f"{c}.inertia", self.inertia)
        if J.shape != (3, 3) or not np.all(np.isfinite(J)):
            raise ParameterError(f"{c}.inertia", f"must be a finite 3x3 matrix, got shape {J.shape}")
        if not np.allclose(J, J.T, rtol=1e-9, atol=1e-12):
            raise ParameterError(f"{c}.inertia", "must be symmetric")
        eig = np.linalg.eigvalsh(J)
        if eig[0] <= 0:
            raise ParameterError(
                f"{c}.inertia", f"must be positive definite, eigenvalues {eig.tolist()}"
            )
        if eig[0] + eig[1] < eig[2] * (1 - TRIANGLE_TOLERANCE):
            raise ParameterError(
                f"{c}.inertia",
                f"principal moments {eig.tolist()} violate the triangle inequality by "
                f"{100 * (1 - (eig[0] + eig[1]) / eig[2]):.2g} % (no rigid body has them; "
                f"up to {100 * TRIANGLE_TOLERANCE:g} % is accepted with a warning, as published "
                "vehicles' rounded figures do)",
            )
        if eig[0] + eig[1] < eig[2] * (1 - 1e-9):
            import warnings

            warnings.warn(
                f"{c}.inertia: principal moments {eig.tolist()} violate the triangle inequality by "
                f"{100 * (1 - (eig[0] + eig[1]) / eig[2]):.2g} % (below {100 * TRIANGLE_TOLERANCE:g} %: "
                "accepted, e.g. rounded published figures)", UserWarning, stacklevel=3)
        P = _matrix(f"{c}.rotor_positions", self.rotor_positions)
        if P.ndim != 2 or P.shape[1] != 3 or not 4 <= P.shape[0] <= MAX_ROTORS or not np.all(np.isfinite(P)):
            raise ParameterError(
                f"{c}.rotor_positions",
                f"must be 4 to {MAX_ROTORS} finite (x, y, z) rows, got shape {P.shape}",
            )
        if not isinstance(self.rotor_spin, tuple | list):
            raise ParameterError(f"{c}.rotor_spin", f"must be a list of +1/-1, got {self.rotor_spin!r:.80}")
        if len(self.rotor_spin) != P.shape[0]:
            raise ParameterError(
                f"{c}.rotor_spin",
                f"needs one entry per rotor ({P.shape[0]}), got {len(self.rotor_spin)}",
            )
        if any(isinstance(s, bool) or not isinstance(s, numbers.Real) or s not in (1, -1)
               for s in self.rotor_spin):
            raise ParameterError(f"{c}.rotor_spin", f"entries must be +1 or -1, got {self.rotor_spin}")
        if np.linalg.matrix_rank(self.allocation_matrix) < 4:
            raise ParameterError(
                f"{c}.rotor_positions",
                "rotor layout and spins cannot produce independent thrust, roll, pitch and yaw",
            )
        t_max = self.n_rotors * self.k_f * self.omega_max**2
        if t_max <= self.mass * self.g:
            raise ParameterError(
                f"{c}.omega_max",
                f"maximum thrust {t_max:.3g} N cannot lift the weight {self.mass * self.g:.3g} N",
            )

    # derived quantities -------------------------------------------------
    @property
    def n_rotors(self) -> int:
        """Number of rotors."""
        return len(self.rotor_spin)

    @cached_property
    def J(self) -> np.ndarray:
        """Inertia matrix (kg·m²), shape (3, 3), body frame."""
        return np.asarray(self.inertia, dtype=float)

    @cached_property
    def J_inv(self) -> np.ndarray:
        """Inverse inertia (1/(kg·m²)), shape (3, 3)."""
        return np.linalg.inv(self.J)

    @cached_property
    def r_B(self) -> np.ndarray:
        """Rotor hub positions (m), shape (n, 3), body frame."""
        return np.asarray(self.rotor_positions, dtype=float)

    @cached_property
    def spin(self) -> np.ndarray:
        """Spin signs, shape (n,)."""
        return np.asarray(self.rotor_spin, dtype=float)

    @cached_property
    def allocation_matrix(self) -> np.ndarray:
        """Matrix ``A`` (4, n) with ``(T, m_x, m_y, m_z) = A @ ϖ²`` (N, N·m)."""
        P = np.asarray(self.rotor_positions, dtype=float)
        s = np.asarray(self.rotor_spin, dtype=float)
        return np.vstack(
            [
                np.full(len(s), self.k_f),
                -P[:, 1] * self.k_f,
                P[:, 0] * self.k_f,
                s * self.k_m,
            ]
        )

    @cached_property
    def allocation_pinv(self) -> np.ndarray:
        """Minimum-norm inverse of :attr:`allocation_matrix`, shape (n, 4)."""
        return np.linalg.pinv(self.allocation_matrix)

    @property
    def hover_thrust(self) -> float:
        """Collective thrust at hover, ``m·g`` (N)."""
        return self.mass * self.g

    @property
    def hover_omega(self) -> float:
        """Rotor speed at hover with equal rotors (rad/s)."""
        return math.sqrt(self.hover_thrust / (self.n_rotors * self.k_f))

    @property
    def max_thrust(self) -> float:
        """Collective thrust with every rotor at ``omega_max`` (N)."""
        return self.n_rotors * self.k_f * self.omega_max**2

    @property
    def rotor_area(self) -> float:
        """Disc area of one rotor (m²)."""
        return math.pi * self.rotor_radius**2

    def to_dict(self) -> dict:
        """Plain-dict form (TOML/JSON friendly)."""
        return {
            "name": self.name,
            "mass": self.mass,
            "inertia": [list(r) for r in self.inertia],
            "rotor_positions": [list(r) for r in self.rotor_positions],
            "rotor_spin": list(self.rotor_spin),
            "k_f": self.k_f,
            "k_m": self.k_m,
            "rotor_radius": self.rotor_radius,
            "omega_min": self.omega_min,
            "omega_max": self.omega_max,
            "tau_motor_up": self.tau_motor_up,
            "tau_motor_down": self.tau_motor_down,
            "g": self.g,
            "source": self.source,
        }

    @classmethod
    def from_dict(cls, d: dict) -> VehicleParams:
        """Inverse of :meth:`to_dict`; unknown keys, missing keys and values of the wrong type
        are a :class:`ParameterError` naming the field."""
        if not isinstance(d, dict):
            raise ParameterError("VehicleParams", f"must be a table of fields, got {type(d).__name__}")
        known = {f for f in cls.__dataclass_fields__}
        unknown = set(d) - known
        if unknown:
            raise ParameterError("VehicleParams", f"unknown field(s) {sorted(map(str, unknown))[:10]}")
        required = [f.name for f in cls.__dataclass_fields__.values()
                    if f.default is f.default_factory is dataclasses.MISSING]
        missing = [f for f in required if f not in d]
        if missing:
            raise ParameterError(f"VehicleParams.{missing[0]}", "is required")
        d = dict(d)
        for key, n_cols in (("inertia", 3), ("rotor_positions", 3)):
            rows = d[key]
            if not isinstance(rows, list | tuple) or not all(
                    isinstance(r, list | tuple) and len(r) == n_cols for r in rows):
                raise ParameterError(f"VehicleParams.{key}", f"must be a list of [x, y, z] rows of numbers, "
                                     f"got {rows!r:.80}")
            for r in rows:
                for x in r:
                    _finite(f"VehicleParams.{key}", x)
            d[key] = tuple(tuple(float(x) for x in r) for r in rows)
        spins = d["rotor_spin"]
        if not isinstance(spins, list | tuple) or any(
                isinstance(s, bool) or not isinstance(s, numbers.Real) or s not in (1, -1) for s in spins):
            raise ParameterError("VehicleParams.rotor_spin", f"entries must be +1 or -1, got {spins!r:.80}")
        d["rotor_spin"] = tuple(int(s) for s in spins)
        return cls(**d)


def _matrix(name: str, rows) -> np.ndarray:
    """``rows`` as a float array; ragged rows or non-numbers are a ParameterError naming ``name``."""
    if isinstance(rows, str | bytes) or not isinstance(rows, list | tuple | np.ndarray):
        raise ParameterError(name, f"must be a list of rows of numbers, got {rows!r:.80}")
    try:
        a = np.asarray(rows, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(name, f"must be a list of equal-length rows of numbers, "
                             f"got {rows!r:.80}") from None
    return a


def read_vehicle_toml(path) -> dict:
    """The parsed content of the vehicle TOML file ``path`` (size, encoding and syntax checked).

    Raises
    ------
    ParameterError
        Named after the file: unreadable, over 1 MB, not UTF-8, invalid TOML or nested too deeply.
    """
    def error(msg: str) -> ParameterError:
        reason = msg.removeprefix(f"{path}: ").replace("not valid TOML", "invalid TOML")
        return ParameterError(str(path), reason)

    return read_toml_file(path, "a vehicle file", error)


def diag3(a: float, b: float, c: float) -> tuple[tuple[float, float, float], ...]:
    """A diagonal inertia as nested tuples."""
    return ((a, 0.0, 0.0), (0.0, b, 0.0), (0.0, 0.0, c))


def quad_geometry(arm: float, config: str = "x", height: float = 0.0):
    """Rotor positions and spins of a quadrotor.

    Parameters
    ----------
    arm : float
        Distance hub-to-CoM in the rotor plane (m).
    config : {"x", "+"}
        ``"+"``: rotors front, right, back, left; ``"x"``: front-right,
        back-right, back-left, front-left (PX4's order is different; this is
        simply going round clockwise seen from above).
    height : float
        Hub offset along z_B (m); negative is above the CoM (FRD).

    Returns
    -------
    positions : tuple of (x, y, z) tuples, m, body frame
    spins : tuple of int
    """
    if config == "+":
        angles = [0.0, 90.0, 180.0, 270.0]
    elif config == "x":
        angles = [45.0, 135.0, 225.0, 315.0]
    else:
        raise ParameterError("quad_geometry.config", f"must be 'x' or '+', got {config!r}")
    # going round clockwise (seen from above), spins alternate
    pos = tuple(
        (arm * math.cos(math.radians(a)), arm * math.sin(math.radians(a)), height) for a in angles
    )
    return pos, (1, -1, 1, -1)


def hexa_geometry(arm: float, height: float = 0.0):
    """Rotor positions and alternating spins of an X-hexacopter (rotors at 30° + k·60°)."""
    angles = [30.0 + 60.0 * k for k in range(6)]
    pos = tuple(
        (arm * math.cos(math.radians(a)), arm * math.sin(math.radians(a)), height) for a in angles
    )
    return pos, (1, -1, 1, -1, 1, -1)


def rotor_wrench(omega: np.ndarray, vehicle: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """Control force and torque of the rotors (SPEC §2).

    Parameters
    ----------
    omega : array, shape (..., n)
        Rotor speeds (rad/s).
    vehicle : VehicleParams

    Returns
    -------
    f_B : array, shape (..., 3)
        Rotor force in the body frame (N): ``(0, 0, -Σ k_f ϖ²)``.
    m_B : array, shape (..., 3)
        Rotor torque about the CoM in the body frame (N·m).
    """
    w2 = np.square(omega)
    tm = w2 @ vehicle.allocation_matrix.T  # (..., 4): T, mx, my, mz
    f_B = np.zeros(tm.shape[:-1] + (3,))
    f_B[..., 2] = -tm[..., 0]
    return f_B, tm[..., 1:]


def allocate(
    thrust: np.ndarray, m_B: np.ndarray, vehicle: VehicleParams
) -> tuple[np.ndarray, np.ndarray]:
    """Rotor speed commands for a collective thrust and a body torque, with saturation.

    Saturation keeps thrust, roll and pitch first: when a command leaves
    ``[omega_min², omega_max²]`` the yaw torque is scaled down (to zero if
    needed), and what is still out of range is clipped.

    Parameters
    ----------
    thrust : array, shape (...)
        Collective thrust (N).
    m_B : array, shape (..., 3)
        Body torque (N·m).
    vehicle : VehicleParams

    Returns
    -------
    omega_cmd : array, shape (..., n)
        Rotor speed commands (rad/s), within the limits.
    saturated : array of bool, shape (...)
        Whether any limit was hit.
    """
    thrust = np.asarray(thrust, dtype=float)
    m_B = np.asarray(m_B, dtype=float)
    Ainv = vehicle.allocation_pinv
    lo, hi = vehicle.omega_min**2, vehicle.omega_max**2
    base = thrust[..., None] * Ainv[:, 0] + m_B[..., :2] @ Ainv[:, 1:3].T  # (..., n)
    yaw = m_B[..., 2:3] * Ainv[:, 3]  # (..., n)
    w2 = base + yaw
    out = (w2 < lo) | (w2 > hi)
    saturated = out.any(axis=-1)
    if np.any(saturated):
        # largest yaw scale in [0, 1] keeping every rotor inside the limits
        with np.errstate(divide="ignore", invalid="ignore"):
            up = np.where(yaw > 0, (hi - base) / yaw, np.where(yaw < 0, (lo - base) / yaw, np.inf))
        scale = np.clip(np.min(up, axis=-1, keepdims=True), 0.0, 1.0)
        w2 = np.where(saturated[..., None], base + scale * yaw, w2)
    return np.sqrt(np.clip(w2, lo, hi)), saturated


# presets ----------------------------------------------------------------

_seed_pos, _seed_spin = quad_geometry(0.25, "+")
SEED = VehicleParams(
    name="seed",
    mass=0.5,
    inertia=diag3(0.0019, 0.0019, 0.0033),
    rotor_positions=_seed_pos,
    rotor_spin=_seed_spin,
    k_f=5.57e-6,
    k_m=1.36e-7,
    rotor_radius=0.10,
    omega_min=125.0,
    omega_max=838.0,
    tau_motor_up=0.02,
    tau_motor_down=0.02,
    source=(
        "mass, 0.25 m arm and inertia from the seed paper's code; k_f, k_m and rotor "
        "radius: published AscTec Hummingbird figures (SPEC §2); speed limits 1200-8000 rpm "
        "of the Hummingbird motors; motor time constant 0.02 s assumed (typical of small "
        "brushless motors). '+' layout like the Hummingbird."
    ),
)

_cf_pos, _cf_spin = quad_geometry(0.046, "x")
SMALL = VehicleParams(
    name="small",
    mass=0.027,
    inertia=diag3(1.395e-5, 1.436e-5, 2.173e-5),
    rotor_positions=_cf_pos,
    rotor_spin=_cf_spin,
    k_f=2.88e-8,
    k_m=7.24e-10,
    rotor_radius=0.0231,
    omega_min=0.0,
    omega_max=2618.0,
    tau_motor_up=0.015,
    tau_motor_down=0.015,
    source=(
        "Crazyflie 2.x: mass, inertia, k_f = 3.16e-10 N/rpm², k_m = 7.94e-12 N·m/rpm² "
        "(Förster 2015, converted to rad/s), 46 mm arm, 25000 rpm limit; motor time "
        "constant assumed."
    ),
)

LARGE = VehicleParams(
    name="large",
    mass=1.5,
    inertia=diag3(0.029125, 0.029125, 0.055225),
    # PX4 SITL iris.sdf rotor poses (FLU) converted to FRD
    rotor_positions=((0.13, 0.22, -0.023), (-0.13, -0.20, -0.023),
                     (0.13, -0.22, -0.023), (-0.13, 0.20, -0.023)),
    rotor_spin=(1, 1, -1, -1),
    k_f=5.84e-6,
    k_m=5.84e-6 * 0.06,
    rotor_radius=0.12,
    omega_min=100.0,
    omega_max=1100.0,
    tau_motor_up=0.0125,
    tau_motor_down=0.025,
    source=(
        "3DR Iris as in PX4's Gazebo model (iris.sdf): mass, inertia, motorConstant 5.84e-6, "
        "momentConstant 0.06, maxRotVelocity 1100, timeConstantUp/Down 0.0125/0.025 s, "
        "rotor poses; 10-inch propellers."
    ),
)

_hx_pos, _hx_spin = hexa_geometry(0.34)
HEAVY = VehicleParams(
    name="heavy",
    mass=2.5,
    inertia=diag3(0.06, 0.06, 0.11),
    rotor_positions=_hx_pos,
    rotor_spin=_hx_spin,
    k_f=1.6e-5,
    k_m=1.6e-5 * 0.016,
    rotor_radius=0.19,
    omega_min=80.0,
    omega_max=900.0,
    tau_motor_up=0.04,
    tau_motor_down=0.04,
    source=(
        "representative 680 mm X-hexacopter with 15-inch propellers (not one airframe): "
        "thrust-to-weight about 3, so it can hold the seed's experiment 5 (15 N push plus "
        "an offset payload), which the seed's 0.5 kg vehicle cannot."
    ),
)

PRESETS: dict[str, VehicleParams] = {v.name: v for v in (SEED, SMALL, LARGE, HEAVY)}


def get_preset(name: str) -> VehicleParams:
    """A preset by name; an unknown name is an error listing the known ones."""
    try:
        return PRESETS[name]
    except KeyError:
        from .errors import did_you_mean

        raise ParameterError(
            "vehicle", f"unknown preset {name!r}{did_you_mean(name, PRESETS)} (known: {', '.join(PRESETS)})"
        ) from None
