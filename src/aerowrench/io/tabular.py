"""Measurement logs in memory and as CSV / Parquet tables.

Conventions (SPEC §1): SI units; world frame NED, body frame FRD; attitude
quaternion ``q_WB`` scalar-first ``(w, x, y, z)`` mapping body to world;
rotor thrust along ``-z_B``.

:class:`MeasurementLog` holds every signal an estimator consumes as arrays
over time (time is the leading axis) and hands them out one sample at a time
as :class:`aerowrench.sensors.Measurement` records.

Table schema
------------
The column names are those of :mod:`aerowrench.sim.schema` (the ``meas_*``
columns plus ``t``), so a simulated run, a ROS bag export or motion-capture
data can be read the same way:

========================  ======  =============================================
column                    unit    meaning
========================  ======  =============================================
``t``                     s       time, strictly increasing (kept as written)
``meas_acc_B_{x,y,z}``    m/s²    accelerometer specific force, body FRD
``meas_gyro_B_{x,y,z}``   rad/s   body rates, body FRD
``meas_omega_{0..n-1}``   rad/s   rotor speeds (for command-only logs: the
                                  normalised equivalent speed, see
                                  :mod:`aerowrench.io.ulog`)
``meas_p_W_{x,y,z}``      m       state-estimate position, world NED
``meas_v_W_{x,y,z}``      m/s     state-estimate velocity, world NED
``meas_q_WB_{w,x,y,z}``   1       attitude body->world
``meas_power_{0..n-1}``   W       optional: electrical power per motor (an
                                  extension of the schema; ESC V·I)
``meas_motor_cmd_{i}``    1       optional: normalised motor signal 0..1
``meas_pwm_{i}``          µs      optional: PWM pulse width / raw command
``meas_thrust_sp``        1       optional: collective thrust setpoint 0..1
``meas_battery_v``        V       optional: battery voltage
any other column          —       kept as a comparison series (``series``),
                                  e.g. ``px4_landed``, ``true_f_ext_W_x``
========================  ======  =============================================

Required: ``t``, gyro, quaternion, one actuator input (``meas_omega_*``,
``meas_motor_cmd_*``, ``meas_pwm_*`` or ``meas_thrust_sp``), and position +
velocity (the momentum-based estimator needs the velocity; pass
``allow_missing_position=True`` to read a log without them, for the
acceleration-based and hybrid estimators, which do not). The accelerometer
is optional: a log without ``meas_acc_B_*`` (state estimate + motor commands,
as published flight data sets carry) has ``acc_B`` NaN and
``meta["has_accelerometer"] = False``; only the momentum-based estimator runs
on it. Rotor columns must be numbered ``0 .. n-1`` without gaps.

Motor commands, PWM and thrust setpoints are kept raw in
``MeasurementLog.actuators``; :func:`aerowrench.io.actuators.equivalent_omega`
(through :func:`apply_actuator_model`) turns them into the equivalent rotor
speeds of a vehicle's thrust model.

Declared conventions
--------------------
A log may be in NED/FRD (the default) or ENU/FLU, with quaternions w-first
(``wxyz``, the default) or w-last (``xyzw``). Quaternion columns named by
component (``meas_q_WB_w``, ``_x``, ``_y``, ``_z``) fix their own order; positional
columns ``meas_q_WB_0`` .. ``meas_q_WB_3`` are read in the declared order (a w-last
declaration with named columns is an error: it would be ambiguous). The
attitude maps body to world in either convention. The file declares it:

- CSV: a first line ``# aerowrench: frame=enu-flu quat=xyzw`` (either key may be
  left out; further ``#`` lines before the header are skipped);
- Parquet: the key-value metadata keys ``aerowrench.frame`` and
  ``aerowrench.quat_order``;

or the reader's ``frame`` / ``quat_order`` arguments (``--frame`` /
``--quat-order`` of ``aerowrench estimate`` and ``identify``) do. A file and an
argument that disagree are an error. Everything is converted at the boundary
to NED/FRD and (w, x, y, z) (``meta["declared_frame"]``, ``meta["declared_quat_order"]``
record what was read). The log's gravity direction must then agree with NED:
the accelerometer's specific force, rotated to the world, must not point
down (NED needs it up, ``-z``; a sideways one is noted in
``meta["gravity_check"]``); without an accelerometer, the vertical acceleration
(from the velocity) must fall when the collective command rises. A contradiction is a
:class:`LogError` saying so (an unconverted z-up log would otherwise read as
being pushed down with twice its weight).

Validation and policies
-----------------------
- empty file, header-only file, unreadable file -> :class:`LogError`;
- a CSV whose last line has fewer fields than the header (a truncated write)
  -> :class:`LogError`; a last line that merely lacks the final newline but
  has every field is accepted with a warning in ``meta["warnings"]``;
- a missing required column -> :class:`LogError` naming every missing column;
- non-numeric values in a required column -> :class:`LogError` naming it;
- **NaN / inf policy**: rows with a non-finite value in a required column are
  rejected (``nan_policy="raise"``, the default) with a :class:`LogError`
  naming each column, how many rows and the first one; with
  ``nan_policy="drop"`` those rows are dropped and the count recorded in
  ``meta["warnings"]``; with ``nan_policy="coast"`` (what ``estimate`` uses) the
  non-finite samples are kept for the observer's validity layer, which drops
  them channel by channel and coasts over them (only rows whose ``t`` is not
  finite are dropped), with the counts in ``meta["warnings"]``. Non-finite
  values in optional columns (power, comparison series) are kept;
- time must be strictly increasing (checked after dropping rows) ->
  otherwise :class:`LogError` naming ``t`` and the first offending row;
- quaternions are normalised when their norm is off by more than 1e-9 (count
  in ``meta``); a norm outside [0.9, 1.1] is a :class:`LogError`.

CSV is written with the shortest round-trip float representation and read
with a correctly rounding float parser (``float_precision="round_trip"`` on
pandas < 3, the default on pandas >= 3), so ``write_table`` then ``read_table``
gives back identical numbers. Parquet also stores ``meta`` (as JSON) in the
file's schema metadata. Writes are atomic: a temporary file in the target
directory, then ``os.replace``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .._choices import ESTIMATORS, FRAMES, NAN_POLICIES, QUAT_ORDERS
from ..atomic import atomic_path
from ..errors import LogError, ParameterError
from ..sensors import Measurement
from ..sim.schema import WXYZ, XYZ

__all__ = [
    "MeasurementLog",
    "read_table",
    "write_table",
    "log_from_frame",
    "log_to_frame",
    "ESTIMATORS",
    "FRAMES",
    "QUAT_ORDERS",
    "NAN_POLICIES",
    "apply_actuator_model",
    "check_gravity",
]

#: Optional actuator columns: kind -> (schema base, per rotor?).
_ACTUATOR_COLUMNS = {"motor_cmd": ("meas_motor_cmd", True), "pwm": ("meas_pwm", True),
                     "thrust_sp": ("meas_thrust_sp", False), "battery_v": ("meas_battery_v", False)}


_GROUPS: list[tuple[str, str, tuple[str, ...], str]] = [
    ("acc_B", "meas_acc_B", XYZ, "accelerometer specific force"),
    ("gyro_B", "meas_gyro_B", XYZ, "gyroscope body rates"),
    ("p_W", "meas_p_W", XYZ, "state-estimate position"),
    ("v_W", "meas_v_W", XYZ, "state-estimate velocity"),
    ("q_WB", "meas_q_WB", WXYZ, "attitude quaternion"),
]
_POSITION_GROUPS = ("p_W", "v_W")
_OPTIONAL_GROUPS = ("acc_B",)
_META_KEY = b"aerowrench_meta"
#: Limits of a log: file size (bytes; the table is held in memory), rows, and the plausible median
#: sample period (s, 10 kHz to 1 Hz): finer or coarser time columns are damaged or in other units.
MAX_LOG_BYTES = 4_000_000_000
MAX_LOG_ROWS = 50_000_000
MIN_MEDIAN_DT_S, MAX_MEDIAN_DT_S = 1e-4, 1.0
# pandas < 3 parses floats with a fast but not always correctly rounded parser by default;
# pandas >= 3 rounds correctly and deprecates the option.
_CSV_FLOAT = ({"float_precision": "round_trip"} if int(pd.__version__.split(".")[0]) < 3
              else {})


def _cols(base: str, comps: tuple[str, ...]) -> list[str]:
    return [f"{base}_{c}" for c in comps]


def _ro(a: np.ndarray | None, name: str, shape_tail: tuple[int, ...] | None, n: int):
    """Float64 read-only copy of ``a`` with ``n`` rows and the given trailing shape."""
    if a is None:
        return None
    a = np.array(a, dtype=float, copy=True)
    if a.ndim == 0 or a.shape[0] != n:
        raise LogError(f"MeasurementLog.{name}: expected {n} rows, got shape {a.shape}")
    if shape_tail is not None and a.shape[1:] != shape_tail:
        raise LogError(
            f"MeasurementLog.{name}: expected shape ({n}, {', '.join(map(str, shape_tail))}), "
            f"got {a.shape}"
        )
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class MeasurementLog:
    """A recorded flight: every estimator input as arrays over time.

    Frames and units (SPEC §1): SI, world NED, body FRD, ``q_WB`` (w, x, y, z)
    body to world. Arrays are stored as read-only float64 copies.

    Attributes
    ----------
    t : array (N,)
        Time (s), strictly increasing. For PX4 logs, 0 is the first IMU sample.
    acc_B : array (N, 3)
        Accelerometer specific force, body FRD (m/s²); about (0, 0, -g) at rest.
    gyro_B : array (N, 3)
        Body rates, body FRD (rad/s).
    omega : array (N, n) or None
        Rotor speeds (rad/s), or for command-only logs the normalised
        equivalent speed ``sqrt(T_i / k_f)`` (``meta["omega_units"]`` says
        which).
    p_W, v_W : array (N, 3)
        State-estimate position (m) and velocity (m/s), world NED; NaN where
        the log has none (``meta["has_position"]`` is False then).
    q_WB : array (N, 4)
        Unit attitude quaternions (w, x, y, z), body to world.
    power : array (N, n) or None
        Electrical power per motor (W), where logged.
    series : dict of str -> array (N,)
        Comparison signals on the same clock (e.g. ``px4_landed``,
        ``px4_hover_thrust``, ``true_f_ext_W_x``); never estimator inputs.
    meta : dict
        Provenance: source file, format, clock alignment, resampling policy,
        rotor-speed source and units, ``mass_normalised``, ``warnings`` (list).
    actuators : dict of str -> array
        Raw actuator inputs where logged: ``motor_cmd``, ``pwm`` (N, n),
        ``thrust_sp``, ``battery_v`` (N,); turned into ``omega`` by
        :func:`apply_actuator_model`.
    """

    t: np.ndarray
    acc_B: np.ndarray
    gyro_B: np.ndarray
    omega: np.ndarray | None
    p_W: np.ndarray
    v_W: np.ndarray
    q_WB: np.ndarray
    power: np.ndarray | None = None
    series: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    actuators: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = np.array(self.t, dtype=float, copy=True)
        if t.ndim != 1:
            raise LogError(f"MeasurementLog.t: expected shape (N,), got {t.shape}")
        n = t.shape[0]
        t.setflags(write=False)
        object.__setattr__(self, "t", t)
        for name, tail in (("acc_B", (3,)), ("gyro_B", (3,)), ("p_W", (3,)), ("v_W", (3,)),
                           ("q_WB", (4,))):
            object.__setattr__(self, name, _ro(getattr(self, name), name, tail, n))
        om = _ro(self.omega, "omega", None, n)
        if om is not None and om.ndim != 2:
            raise LogError(f"MeasurementLog.omega: expected shape (N, n), got {om.shape}")
        object.__setattr__(self, "omega", om)
        pw = _ro(self.power, "power", None, n)
        if pw is not None and (pw.ndim != 2 or (om is not None and pw.shape[1] != om.shape[1])):
            raise LogError(
                f"MeasurementLog.power: expected shape (N, n_rotors), got {pw.shape}"
            )
        object.__setattr__(self, "power", pw)
        series = {}
        for k, v in dict(self.series).items():
            if not isinstance(k, str) or k == "t" or k.startswith("meas_"):
                raise LogError(f"MeasurementLog.series: invalid series name {k!r}")
            a = np.array(v, copy=True)
            if a.shape != (n,):
                raise LogError(f"MeasurementLog.series[{k!r}]: expected shape ({n},), got {a.shape}")
            a.setflags(write=False)
            series[k] = a
        object.__setattr__(self, "series", series)
        meta = dict(self.meta)
        meta.setdefault("warnings", [])
        object.__setattr__(self, "meta", meta)
        acts = {}
        for k, v in dict(self.actuators).items():
            if k not in _ACTUATOR_COLUMNS:
                raise LogError(f"MeasurementLog.actuators: unknown input {k!r} "
                               f"(known: {', '.join(_ACTUATOR_COLUMNS)})")
            per_rotor = _ACTUATOR_COLUMNS[k][1]
            a = _ro(v, f"actuators[{k!r}]", None, n)
            if a.ndim != (2 if per_rotor else 1):
                raise LogError(f"MeasurementLog.actuators[{k!r}]: expected shape "
                               f"{'(N, n)' if per_rotor else '(N,)'}, got {a.shape}")
            acts[k] = a
        object.__setattr__(self, "actuators", acts)

    # ------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def n_rotors(self) -> int:
        """Number of rotors (rotor-speed or per-rotor command columns; 0 without them)."""
        if self.omega is not None:
            return int(self.omega.shape[1])
        for k in ("motor_cmd", "pwm"):
            if k in self.actuators:
                return int(self.actuators[k].shape[1])
        return 0

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` (s)."""
        return float(self.t[-1] - self.t[0]) if len(self) else 0.0

    @property
    def dt(self) -> np.ndarray:
        """Step to each sample from the previous one (s), shape (N,); ``dt[0]`` is the median."""
        if len(self) < 2:
            return np.zeros(len(self))
        d = np.diff(self.t)
        return np.concatenate([[float(np.median(d))], d])

    def measurement(self, k: int) -> Measurement:
        """Sample ``k`` as a :class:`Measurement` (arrays are read-only views)."""
        if self.omega is None:
            raise LogError(
                "this log has no rotor speeds or motor commands: no rotor model, "
                "no estimator can run"
            )
        k = int(k)
        return Measurement(
            float(self.t[k]),
            self.acc_B[k],
            self.gyro_B[k],
            self.omega[k],
            self.p_W[k],
            self.v_W[k],
            self.q_WB[k],
            None if self.power is None else self.power[k],
        )

    def iter_measurements(self) -> Iterator[Measurement]:
        """All samples in time order as :class:`Measurement` records."""
        for k in range(len(self)):
            yield self.measurement(k)

    def subset(self, index) -> MeasurementLog:
        """A new log with the samples selected by a slice, index array or boolean mask."""
        def pick(a):
            return None if a is None else a[index]

        t = self.t[index]
        if t.ndim != 1 or np.any(np.diff(t) <= 0):
            raise LogError("MeasurementLog.subset: the selection must keep time increasing")
        return MeasurementLog(
            t, pick(self.acc_B), pick(self.gyro_B), pick(self.omega), pick(self.p_W),
            pick(self.v_W), pick(self.q_WB), pick(self.power),
            {k: v[index] for k, v in self.series.items()}, dict(self.meta),
            {k: v[index] for k, v in self.actuators.items()},
        )

    def to_frame(self) -> pd.DataFrame:
        """The log as a DataFrame with the table schema's column names."""
        return log_to_frame(self)


# ----------------------------------------------------------------------
# DataFrame conversion


def log_to_frame(log: MeasurementLog) -> pd.DataFrame:
    """DataFrame with ``t``, the ``meas_*`` columns, ``meas_power_*`` and the series."""
    cols: dict[str, np.ndarray] = {"t": log.t}
    for attr, base, comps, _ in _GROUPS[:2]:
        a = getattr(log, attr)
        for j, c in enumerate(_cols(base, comps)):
            cols[c] = a[:, j]
    if log.omega is not None:
        for i in range(log.n_rotors):
            cols[f"meas_omega_{i}"] = log.omega[:, i]
    for attr, base, comps, _ in _GROUPS[2:]:
        a = getattr(log, attr)
        for j, c in enumerate(_cols(base, comps)):
            cols[c] = a[:, j]
    if log.power is not None:
        for i in range(log.power.shape[1]):
            cols[f"meas_power_{i}"] = log.power[:, i]
    for k, v in log.actuators.items():
        base, per_rotor = _ACTUATOR_COLUMNS[k]
        if per_rotor:
            for i in range(v.shape[1]):
                cols[f"{base}_{i}"] = v[:, i]
        else:
            cols[base] = v
    for k, v in log.series.items():
        cols[k] = v
    return pd.DataFrame(cols)


def _row_label(i: int, line_offset: int | None) -> str:
    return f"row {i}" if line_offset is None else f"row {i} (line {i + line_offset})"


def _numeric(df: pd.DataFrame, col: str, where: str, line_offset: int | None) -> np.ndarray:
    s = df[col]
    if pd.api.types.is_bool_dtype(s) or not pd.api.types.is_numeric_dtype(s):
        conv = pd.to_numeric(s, errors="coerce")
        bad = conv.isna() & s.notna()
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            raise LogError(
                f"{where}: column {col} has {int(bad.sum())} non-numeric value(s), first at "
                f"{_row_label(i, line_offset)}: {s.iloc[i]!r}"
            )
        s = conv
    return s.to_numpy(dtype=float)


def _rotor_indices(columns, base: str) -> list[int]:
    idx = []
    for c in columns:
        if c.startswith(base + "_"):
            suffix = c[len(base) + 1:]
            if suffix.isdigit():
                idx.append(int(suffix))
    return sorted(idx)


def _norm_convention(value, allowed, what):
    if value is None:
        return None
    v = str(value).strip().lower().replace("_", "-").replace("/", "-")
    if what == "quat_order":
        v = v.replace("-", "")
    if v not in allowed:
        raise LogError(f"{what}: {value!r} is not a known convention (expected one of {', '.join(allowed)})")
    return v


def _resolve_convention(file_value, arg_value, allowed, what, where):
    f = _norm_convention(file_value, allowed, what)
    a = _norm_convention(arg_value, allowed, what)
    if f is not None and a is not None and f != a:
        raise LogError(f"{where}: the file declares {what} {f} but {a} was given: remove one")
    return a or f or allowed[0], ("argument" if a else "file" if f else "default")


_T_ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_T_FLU_FRD = np.diag([1.0, -1.0, -1.0])


def to_ned_frd(arrays: dict, frame: str, quat_order: str) -> dict:
    """Arrays (``acc_B``, ``gyro_B``, ``p_W``, ``v_W``, ``q_WB``) in a declared convention → NED/FRD, wxyz."""
    from ..rotations import quat_to_rotmat, rotmat_to_quat

    out = dict(arrays)
    q = np.asarray(out["q_WB"], dtype=float)
    if quat_order == "xyzw":  # positional components (x, y, z, w)
        q = q[:, [3, 0, 1, 2]]
    if frame == "enu-flu":
        for k in ("p_W", "v_W"):
            out[k] = np.asarray(out[k]) @ _T_ENU_TO_NED.T
        for k in ("acc_B", "gyro_B"):
            out[k] = np.asarray(out[k]) @ _T_FLU_FRD.T
        R = quat_to_rotmat(q / np.linalg.norm(q, axis=1, keepdims=True))
        R = _T_ENU_TO_NED @ R @ _T_FLU_FRD
        q = rotmat_to_quat(R)
        q = np.where(q[:, :1] < 0, -q, q)
    out["q_WB"] = q
    return out


def check_gravity(acc_B, q_WB, v_W=None, t=None, drive=None, *, where: str = "log",
                  frame: str = "ned-frd", g: float = 9.81) -> str | None:
    """Refuse a log whose gravity direction contradicts NED/FRD (after conversion).

    With an accelerometer: the median of ``(R_WB a_B)_z`` over samples with ``|a_B|`` within
    50 % of g must not exceed ``+g/2`` (the specific force points down: a z-up log); between
    ``-g/2`` and ``+g/2`` a note is returned (attitude or quaternion order doubtful). Without one:
    the vertical acceleration ``dv_z/dt`` must fall as the collective command ``drive`` rises (NED:
    more thrust accelerates up, ``-z``). Returns a note when the check could not be made; raises otherwise.
    """
    from ..rotations import quat_to_rotmat

    acc_B = None if acc_B is None else np.asarray(acc_B, dtype=float)
    hint = (" (declare the log's convention: a CSV first line '# aerowrench: frame=enu-flu quat=xyzw', "
            "Parquet metadata aerowrench.frame / aerowrench.quat_order, or --frame / --quat-order)")
    if acc_B is not None and np.isfinite(acc_B).any():
        with np.errstate(invalid="ignore", over="ignore"):  # a 1e300 glitch is not near 1 g either
            n = np.linalg.norm(acc_B, axis=1)
            ok = np.isfinite(n) & (np.abs(n - g) < 0.5 * g) & np.all(np.isfinite(q_WB), axis=1)
        if ok.sum() < 10:
            return "gravity direction not checked: fewer than 10 accelerometer samples near 1 g"
        R = quat_to_rotmat(np.asarray(q_WB)[ok])
        fz = float(np.median(np.einsum("nj,nj->n", R[:, 2, :], acc_B[ok])))
        if fz > 0.5 * g:
            raise LogError(
                f"{where}: the log's gravity contradicts its declared frame {frame}: the accelerometer's "
                f"specific force, rotated to the world frame, has a median vertical component of "
                f"{fz:+.2f} m/s², where NED/FRD needs about -{g:.2f} (pointing up){hint}")
        if fz > -0.5 * g:
            return (f"the accelerometer's specific force, rotated to the world frame, is not vertical "
                    f"(median vertical component {fz:+.2f} m/s², expected about -{g:.2f}): check the "
                    "attitude and its quaternion order")
        return None
    if v_W is None or drive is None or t is None:
        return "gravity direction not checked: no accelerometer and no velocity/commands"
    v = np.asarray(v_W, dtype=float)[:, 2]
    d = np.asarray(drive, dtype=float)
    t = np.asarray(t, dtype=float)
    if len(t) < 20 or not np.isfinite(v).any():
        return "gravity direction not checked: no accelerometer and no usable velocity"
    dt = float(np.median(np.diff(t)))
    k = max(1, int(round(0.2 / dt)))
    vs = np.convolve(np.nan_to_num(v), np.ones(k) / k, mode="same")
    az = np.gradient(vs, t)
    ds = np.convolve(np.nan_to_num(d), np.ones(k) / k, mode="same")
    air = ds > 0.5 * np.median(ds[ds > 0]) if (ds > 0).any() else np.zeros(len(t), bool)
    air[:k] = air[-k:] = False
    if air.sum() < 20 or np.std(ds[air]) <= 0 or np.std(az[air]) <= 0:
        return "gravity direction not checked: no accelerometer and too little thrust variation in flight"
    r = float(np.corrcoef(ds[air], az[air])[0, 1])
    if r > 0.3:
        raise LogError(
            f"{where}: the log's gravity contradicts its declared frame {frame}: without an accelerometer, "
            f"the vertical acceleration from the velocity rises with the collective command (correlation "
            f"{r:+.2f}), where NED (z down) needs it to fall{hint}")
    return None if r < -0.3 else (f"gravity direction not checked: commands and vertical acceleration "
                                  f"barely correlate ({r:+.2f})")


def log_from_frame(
    df: pd.DataFrame,
    *,
    source: str = "<DataFrame>",
    nan_policy: str = "raise",
    allow_missing_position: bool = False,
    meta: dict | None = None,
    frame: str | None = None,
    quat_order: str | None = None,
    _line_offset: int | None = None,
) -> MeasurementLog:
    """Validate a DataFrame in the table schema and build a :class:`MeasurementLog`.

    See the module docstring for the required columns, the declared conventions and the NaN
    policy. ``frame`` / ``quat_order`` declare the convention (:data:`FRAMES`,
    :data:`QUAT_ORDERS`); ``meta["file_frame"]`` / ``meta["file_quat_order"]`` hold what the file
    itself declares (they must agree).

    Raises
    ------
    LogError
        Missing column (all named), non-numeric or non-finite values (column,
        count and first row), time not strictly increasing, no rows, a gravity
        direction that contradicts the declared frame.
    """
    if nan_policy not in NAN_POLICIES:
        raise ParameterError("nan_policy", f"must be one of {', '.join(NAN_POLICIES)}, got {nan_policy!r}")
    where = str(source)
    meta = dict(meta or {})
    warnings: list[str] = list(meta.get("warnings", []))
    frame, frame_src = _resolve_convention(meta.pop("file_frame", None), frame, FRAMES, "frame", where)
    quat_order, quat_src = _resolve_convention(meta.pop("file_quat_order", None), quat_order, QUAT_ORDERS,
                                               "quat_order", where)
    df = df.rename(columns=lambda c: str(c).strip())
    dup = df.columns[df.columns.duplicated()].tolist()
    if dup:
        raise LogError(f"{where}: duplicate column(s) {dup}")
    # quaternion columns: named by component (meas_q_WB_w..z), or positional (meas_q_WB_0..3) in the
    # declared order
    named = [f"meas_q_WB_{c}" for c in WXYZ]
    positional = [f"meas_q_WB_{i}" for i in range(4)]
    if all(c in df.columns for c in positional):
        if any(c in df.columns for c in named):
            raise LogError(f"{where}: both named (meas_q_WB_w..z) and positional (meas_q_WB_0..3) "
                           "quaternion columns: keep one")
        order = "wxyz" if quat_order == "wxyz" else "xyzw"
        df = df.rename(columns={positional[i]: f"meas_q_WB_{order[i]}" for i in range(4)})
    elif quat_order != "wxyz" and quat_src != "default":
        raise LogError(f"{where}: quat_order {quat_order} is declared but the quaternion columns are "
                       "named by component (meas_q_WB_w, _x, _y, _z), which fixes their order: name them "
                       "meas_q_WB_0 .. meas_q_WB_3 (in the declared order) or drop the declaration")
    conv_quat = "wxyz"  # columns now named by component
    if len(df.columns) == 0:
        raise LogError(f"{where}: no columns (empty file?)")
    columns = list(df.columns)

    # required columns --------------------------------------------------
    missing: list[str] = []
    if "t" not in columns:
        missing.append("t")
    missing_pos: list[str] = []
    absent: set[str] = set()
    for attr, base, comps, _ in _GROUPS:
        cs = _cols(base, comps)
        if attr in _OPTIONAL_GROUPS:
            have = [c for c in cs if c in columns]
            if not have:
                absent.add(attr)
            elif len(have) != len(cs):
                missing += [c for c in cs if c not in columns]
            continue
        for c in cs:
            if c not in columns:
                (missing_pos if attr in _POSITION_GROUPS else missing).append(c)
    om_idx = _rotor_indices(columns, "meas_omega")
    act_idx = {k: _rotor_indices(columns, base) for k, (base, per) in _ACTUATOR_COLUMNS.items() if per}
    has_sp = "meas_thrust_sp" in columns
    if not om_idx and not any(act_idx.values()) and not has_sp:
        missing.append("meas_omega_0")
    if missing:
        msg = f"{where}: missing required column(s) {', '.join(missing)}"
        if "meas_omega_0" in missing:
            msg += (" (no rotor speeds or motor commands: no rotor model, no estimator can run; give "
                    "meas_omega_0 .. meas_omega_{n-1}, meas_motor_cmd_*, meas_pwm_* or meas_thrust_sp)")
        if missing_pos:
            msg += f"; also missing {', '.join(missing_pos)}"
        err = LogError(msg)
        err.missing = missing + missing_pos
        raise err
    absent |= {attr for attr, base, comps, _ in _GROUPS if attr in _POSITION_GROUPS
               and any(c in missing_pos for c in _cols(base, comps))}
    runnable = [e for e in ESTIMATORS
                if not ("v_W" in absent and e == "momentum") and not ("acc_B" in absent and e != "momentum")]
    if not runnable:
        err = LogError(f"{where}: the log has neither an accelerometer (meas_acc_B_*) nor a velocity "
                       f"({', '.join(c for c in missing_pos if 'v_W' in c)}): no estimator can run "
                       "(momentum needs the velocity, acceleration/hybrid the accelerometer)")
        err.missing = missing_pos
        err.runnable = ()
        raise err
    if missing_pos and not allow_missing_position:
        if "v_W" in absent:
            why = ("the momentum-based estimator needs the velocity and cannot run; the "
                   "acceleration-based and hybrid estimators can")
        else:
            why = "the wrench estimators do not need the position, all three can run"
            if "acc_B" in absent:
                why = "the momentum-based estimator does not need the position and can run"
        err = LogError(
            f"{where}: missing column(s) {', '.join(missing_pos)}: {why} "
            "(read with allow_missing_position=True)"
        )
        err.missing = missing_pos
        err.runnable = tuple(runnable)
        raise err
    if om_idx and om_idx != list(range(len(om_idx))):
        raise LogError(
            f"{where}: rotor columns must be meas_omega_0 .. meas_omega_{{n-1}} without gaps, "
            f"got indices {om_idx}"
        )
    n_rot = len(om_idx) or max((len(v) for v in act_idx.values()), default=0)
    for k, idx in act_idx.items():
        base = _ACTUATOR_COLUMNS[k][0]
        if idx and idx != list(range(n_rot)):
            raise LogError(f"{where}: {base} columns must be {base}_0 .. {base}_{n_rot - 1} (one per "
                           f"rotor), got indices {idx}")
    if n_rot == 0:
        raise LogError(f"{where}: meas_thrust_sp alone does not give the rotor count: add per-rotor "
                       "columns (meas_omega_*, meas_motor_cmd_* or meas_pwm_*)")
    pw_idx = _rotor_indices(columns, "meas_power")
    if pw_idx and pw_idx != list(range(n_rot)):
        raise LogError(
            f"{where}: power columns must be meas_power_0 .. meas_power_{n_rot - 1} "
            f"(one per rotor), got indices {pw_idx}"
        )
    if len(df) == 0:
        raise LogError(f"{where}: no data rows (header only)")
    if len(df) > MAX_LOG_ROWS:
        raise LogError(f"{where}: {len(df):,} rows; at most {MAX_LOG_ROWS:,} (split the log)")

    # numeric conversion ------------------------------------------------
    req_cols = ["t"] + [f"meas_omega_{i}" for i in om_idx]
    for attr, base, comps, _ in _GROUPS:
        if attr in absent:
            continue
        req_cols += _cols(base, comps)
    act_cols = [f"{_ACTUATOR_COLUMNS[k][0]}_{i}" for k, idx in act_idx.items() for i in idx]
    if has_sp:
        act_cols.append("meas_thrust_sp")
    if not om_idx:  # commands are the rotor input: they are required
        req_cols += act_cols
    data = {c: _numeric(df, c, where, _line_offset) for c in req_cols}

    # NaN policy ----------------------------------------------------------
    bad_rows = np.zeros(len(df), dtype=bool)
    found: dict[tuple, list[str]] = {}  # (count, first row) -> columns
    for c in req_cols:
        nf = ~np.isfinite(data[c])
        if nf.any():
            found.setdefault((int(nf.sum()), int(np.flatnonzero(nf)[0])), []).append(c)
            bad_rows |= nf
    # one entry per sensor where its columns agree (a dropout takes every column of a row)
    reports = []
    for (n_bad, i), cols in found.items():
        groups: dict[str, list[str]] = {}
        for c in cols:
            groups.setdefault(c.rsplit("_", 1)[0] if c.startswith("meas_") else c, []).append(c)
        names = [f"{b}_*" if len(g) > 1 else g[0] for b, g in groups.items()]
        reports.append(f"{', '.join(names)}: {n_bad} row(s), first {_row_label(i, _line_offset)}")
    if reports:
        if nan_policy == "raise":
            err = LogError(
                f"{where}: NaN/inf samples in required columns ({'; '.join(reports)}); "
                f"{int(bad_rows.sum())} of {len(df)} rows affected. Pass nan_policy='coast' "
                "(the observer drops them channel by channel) or 'drop' (whole rows); on the command "
                "line --nan-policy"
            )
            err.columns = [c for cols in found.values() for c in cols]
            raise err
        if nan_policy == "coast":
            bad_t = ~np.isfinite(data["t"])
            warnings.append(
                f"{int(bad_rows.sum())} of {len(df)} rows with NaN/inf in required columns "
                f"({'; '.join(reports)}): the observer drops those samples and coasts"
                + (f"; {int(bad_t.sum())} row(s) without a finite t dropped" if bad_t.any() else "")
            )
            bad_rows = bad_t
        else:
            warnings.append(
                f"dropped {int(bad_rows.sum())} of {len(df)} rows with NaN/inf in required columns "
                f"({'; '.join(reports)})"
            )
    keep = ~bad_rows
    if not keep.any():
        raise LogError(f"{where}: no rows left after dropping NaN/inf rows")
    orig_rows = np.flatnonzero(keep)

    t = data["t"][keep]
    d = np.diff(t)
    if np.any(d <= 0):
        k = int(np.flatnonzero(d <= 0)[0]) + 1
        raise LogError(
            f"{where}: column t is not strictly increasing: {_row_label(int(orig_rows[k]), _line_offset)} "
            f"has t={t[k]!r} after t={t[k - 1]!r}; {int(np.sum(d <= 0))} such step(s)"
        )
    if len(d) and not MIN_MEDIAN_DT_S * (1 - 1e-9) <= float(np.median(d)) <= MAX_MEDIAN_DT_S * (1 + 1e-9):
        raise LogError(
            f"{where}: column t has a median step of {float(np.median(d)):.3g} s; a log samples every "
            f"{MIN_MEDIAN_DT_S:g} to {MAX_MEDIAN_DT_S:g} s (t must be in seconds)"
        )

    def stack(cols):
        return np.stack([data[c][keep] for c in cols], axis=1)

    arrays = {}
    for attr, base, comps, _ in _GROUPS:
        if attr in absent:
            arrays[attr] = np.full((len(t), len(comps)), np.nan)
        else:
            arrays[attr] = stack(_cols(base, comps))
    omega = stack([f"meas_omega_{i}" for i in om_idx]) if om_idx else None

    q = arrays["q_WB"]
    nq = np.linalg.norm(q, axis=1)  # a non-finite row (nan_policy "coast") passes as it is
    far = np.abs(nq - 1.0) > 0.1
    if far.any():
        i = int(np.flatnonzero(far)[0])
        raise LogError(
            f"{where}: meas_q_WB_* is not a unit quaternion in {int(far.sum())} row(s), first "
            f"{_row_label(int(orig_rows[i]), _line_offset)} with norm {nq[i]:.6g}"
        )
    off = np.abs(nq - 1.0) > 1e-9
    if off.any():
        q = q.copy()
        q[off] /= nq[off, None]
        arrays["q_WB"] = q
        meta["quaternions_normalised"] = int(off.sum())
    if frame != "ned-frd":
        arrays = to_ned_frd(arrays, frame, conv_quat)
        meta["converted"] = f"{frame} -> ned-frd"
    meta["declared_frame"] = f"{frame} ({frame_src})"
    meta["declared_quat_order"] = f"{quat_order} ({quat_src})"

    power = None
    if pw_idx:
        power = np.stack(
            [_numeric(df, f"meas_power_{i}", where, _line_offset)[keep] for i in range(n_rot)],
            axis=1,
        )
    actuators = {}
    for k, idx in act_idx.items():
        if idx:
            actuators[k] = np.stack([_numeric(df, f"{_ACTUATOR_COLUMNS[k][0]}_{i}", where,
                                              _line_offset)[keep] for i in idx], axis=1)
    for k in ("thrust_sp", "battery_v"):
        base = _ACTUATOR_COLUMNS[k][0]
        if base in columns:
            actuators[k] = _numeric(df, base, where, _line_offset)[keep]
    with np.errstate(over="ignore", invalid="ignore"):
        drive = (np.sum(np.square(omega), axis=1) if omega is not None else
                 np.sum(actuators["motor_cmd"], axis=1) if "motor_cmd" in actuators else
                 np.sum(actuators["pwm"], axis=1) if "pwm" in actuators else actuators.get("thrust_sp"))
    note = check_gravity(None if "acc_B" in absent else arrays["acc_B"], arrays["q_WB"],
                         None if "v_W" in absent else arrays["v_W"], t, drive, where=where, frame=frame)
    if note:
        meta["gravity_check"] = note
    known = set(req_cols) | {f"meas_power_{i}" for i in pw_idx} | set(act_cols) | {"meas_battery_v"}
    series = {}
    for c in columns:
        if c in known:
            continue
        if c.startswith("meas_"):
            if c in {cc for _, b, comps, _ in _GROUPS for cc in _cols(b, comps)}:
                continue
            warnings.append(f"unknown measurement column {c} kept as a comparison series")
        s = df[c]
        if pd.api.types.is_bool_dtype(s) or pd.api.types.is_numeric_dtype(s):
            series[c] = s.to_numpy()[keep]
        else:
            warnings.append(f"non-numeric column {c} ignored")
    meta.setdefault("source", where)
    meta["has_position"] = "p_W" not in absent
    meta["has_velocity"] = "v_W" not in absent
    meta["has_accelerometer"] = "acc_B" not in absent
    meta["runnable_estimators"] = runnable
    meta["rotor_inputs"] = ((["omega"] if omega is not None else [])
                            + [k for k in actuators if k != "battery_v"])
    pos_absent = absent & set(_POSITION_GROUPS)
    if pos_absent:
        warnings.append(
            f"missing column(s) {', '.join(missing_pos)}: {' and '.join(sorted(pos_absent))} "
            "filled with NaN" + ("; the momentum-based estimator cannot run"
                                 if "v_W" in absent else "")
        )
    if omega is not None:
        meta.setdefault("omega_units", "rad/s")
    meta["warnings"] = warnings
    return MeasurementLog(t, arrays["acc_B"], arrays["gyro_B"], omega, arrays["p_W"],
                          arrays["v_W"], arrays["q_WB"], power, series, meta, actuators)


def apply_actuator_model(log: MeasurementLog, vehicle, model=None) -> MeasurementLog:
    """The log with ``omega`` = the equivalent rotor speeds of ``vehicle`` under ``model``.

    ``model`` (:class:`aerowrench.io.actuators.ActuatorModel`) defaults to the measured rotor
    speeds when the log has them, else PX4's thrust model with ``THR_MDL_FAC = 0`` for
    ``meas_motor_cmd_*`` or a thrust-linear collective setpoint; ``meas_pwm_*`` needs a model
    with an identified thrust curve (from ``aerowrench identify``). Units: ``meta["omega_units"]``
    becomes ``"rad/s-equivalent"`` for command inputs (the speed at which ``k_f·ϖ²`` is the thrust).
    """
    from .actuators import ActuatorModel, equivalent_omega

    if model is None:
        if log.omega is not None:
            return log
        if "motor_cmd" in log.actuators:
            model = ActuatorModel.px4(0.0)
        elif "pwm" in log.actuators:
            raise LogError(f"{log.meta.get('source', 'log')}: meas_pwm_* needs a thrust curve: identify "
                           "one with 'aerowrench identify' and estimate with that vehicle file")
        elif "thrust_sp" in log.actuators:
            model = ActuatorModel(kind="thrust_sp")
        else:
            raise LogError("the log has no rotor speeds or motor commands: no rotor model, no estimator "
                           "can run")
    if model.kind == "omega" and log.omega is None:
        raise LogError(f"{log.meta.get('source', 'log')}: the vehicle's actuator model reads measured rotor "
                       "speeds but the log has no meas_omega_* columns")
    n = log.n_rotors
    if vehicle.n_rotors != n:
        raise LogError(f"{log.meta.get('source', 'log')}: the log has {n} rotors, vehicle {vehicle.name!r} "
                       f"has {vehicle.n_rotors}")
    om = equivalent_omega(log.t, log.actuators, model, vehicle.omega_max, n, log.omega)
    meta = dict(log.meta)
    if model.kind != "omega":
        meta["omega_units"] = ("normalised" if vehicle.omega_max <= 10.0 else "rad/s-equivalent")
        meta["rotor_source"] = model.kind
    meta["actuator_model"] = model.to_dict()
    if model.kind == "thrust_sp":
        meta["warnings"] = list(meta.get("warnings", [])) + [
            "rotor input is the collective thrust setpoint: every rotor gets the same thrust, so the "
            "torque estimate carries the whole control torque (not meaningful)"]
    return MeasurementLog(log.t, log.acc_B, log.gyro_B, om, log.p_W, log.v_W, log.q_WB, log.power,
                          log.series, meta, log.actuators)


# ----------------------------------------------------------------------
# files


def _fmt(path: Path) -> str:
    suf = path.suffix.lower()
    if suf == ".csv":
        return "csv"
    if suf in (".parquet", ".pq"):
        return "parquet"
    raise LogError(f"{path}: unknown table format {suf!r} (expected .csv or .parquet)")


def _csv_tail_check(path: Path, n_header_fields: int) -> str | None:
    """Detect a truncated last line. Returns a warning, raises LogError if truncated."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        fh.seek(max(0, size - 65536))
        tail = fh.read()
    if tail.endswith(b"\n"):
        return None
    last = tail.rsplit(b"\n", 1)[-1].decode("utf-8", errors="replace").rstrip("\r")
    if not last.strip():
        return None
    try:
        fields = next(csv.reader(io.StringIO(last)))
    except (csv.Error, StopIteration):
        fields = []
    if len(fields) < n_header_fields:
        raise LogError(
            f"{path}: truncated CSV: the last line is incomplete ({len(fields)} of "
            f"{n_header_fields} fields and no final newline)"
        )
    return "the last line has no final newline (possibly cut); kept because every field is present"


def read_parquet_meta(md: dict, meta: dict) -> None:
    """What a Parquet file's key-value metadata ``md`` says, into ``meta``: the metadata the package
    stored when writing it, and the declared frame and quaternion order."""
    if _META_KEY in md:
        try:
            stored = json.loads(md[_META_KEY].decode("utf-8"))
            if isinstance(stored, dict):
                stored.pop("warnings", None)
                meta["stored_meta"] = stored
        except (ValueError, UnicodeDecodeError):
            meta["warnings"].append("unreadable aerowrench metadata in the Parquet file")
    for key, name in ((b"aerowrench.frame", "file_frame"), (b"aerowrench.quat_order", "file_quat_order")):
        if key in md:
            meta[name] = md[key].decode("utf-8", errors="replace")


def read_table(
    path,
    *,
    nan_policy: str = "raise",
    allow_missing_position: bool = False,
    frame: str | None = None,
    quat_order: str | None = None,
) -> MeasurementLog:
    """Read a CSV or Parquet log in the table schema (see the module docstring).

    Parameters
    ----------
    path : str or Path
        ``.csv`` or ``.parquet`` / ``.pq`` file.
    nan_policy : {"raise", "drop", "coast"}
        What to do with rows that have NaN/inf in a required column (:data:`NAN_POLICIES`).
    allow_missing_position : bool
        Accept a log without position/velocity columns (p_W, v_W become NaN;
        only the acceleration-based and hybrid estimators can run).
    frame, quat_order : str, optional
        Declared convention (:data:`FRAMES`, :data:`QUAT_ORDERS`) when the file does not declare
        it (or the same as the file's); default NED/FRD, (w, x, y, z).

    Returns
    -------
    MeasurementLog
        ``t`` exactly as in the file (not shifted).

    Raises
    ------
    LogError
        Unreadable, empty or truncated file, missing columns, NaN rows, time
        not strictly increasing.
    """
    path = Path(path)
    fmt = _fmt(path)
    try:
        is_file = path.is_file()
    except OSError as e:  # a name too long for the file system
        raise LogError(f"{path}: cannot read: {e.strerror or e}") from None
    if not is_file:
        raise LogError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise LogError(f"{path}: empty file")
    if path.stat().st_size > MAX_LOG_BYTES:
        raise LogError(f"{path}: {path.stat().st_size:,} bytes is too large for a log (limit "
                       f"{MAX_LOG_BYTES:,} bytes)")
    meta: dict = {"source": str(path), "format": fmt, "warnings": []}
    line_offset = None
    if fmt == "csv":
        n_comments = 0
        with open(path, newline="", encoding="utf-8", errors="replace") as fh:
            header_line = fh.readline()
            while header_line.startswith("#"):
                if n_comments == 0:
                    meta.update(_csv_declaration(header_line, path))
                n_comments += 1
                header_line = fh.readline()
        if not header_line.strip():
            raise LogError(f"{path}: empty file (no header line)")
        header = next(csv.reader(io.StringIO(header_line)))
        w = _csv_tail_check(path, len(header))
        if w:
            meta["warnings"].append(w)
        try:
            df = pd.read_csv(path, low_memory=False, skiprows=n_comments, **_CSV_FLOAT)
        except pd.errors.EmptyDataError as e:
            raise LogError(f"{path}: empty file ({e})") from e
        except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as e:
            raise LogError(f"{path}: malformed CSV: {e}") from e
        line_offset = 2 + n_comments
    else:
        try:
            import pyarrow.parquet as pq

            table = pq.read_table(path)
        except Exception as e:  # pyarrow raises ArrowInvalid, OSError, ...
            raise LogError(f"{path}: cannot read Parquet file ({type(e).__name__}: {e})") from e
        read_parquet_meta(table.schema.metadata or {}, meta)
        try:
            df = table.to_pandas()
        except Exception as e:  # damaged pandas metadata: KeyError, UnicodeDecodeError, JSONDecodeError
            raise LogError(f"{path}: damaged Parquet metadata ({type(e).__name__}: {str(e)[:200]})") from e
    return log_from_frame(df, source=str(path), nan_policy=nan_policy,
                          allow_missing_position=allow_missing_position, meta=meta,
                          frame=frame, quat_order=quat_order, _line_offset=line_offset)


def _csv_declaration(line: str, path) -> dict:
    """``# aerowrench: frame=enu-flu quat=xyzw`` → ``{"file_frame": ..., "file_quat_order": ...}``."""
    body = line.lstrip("#").strip()
    if not body.lower().startswith("aerowrench:"):
        return {}
    out = {}
    for item in body.split(":", 1)[1].replace(",", " ").split():
        key, sep, val = item.partition("=")
        key = key.strip().lower()
        if not sep:
            raise LogError(f"{path}: line 1: {item!r} in the aerowrench declaration is not key=value")
        if key == "frame":
            out["file_frame"] = val.strip()
        elif key in ("quat", "quat_order", "quat-order"):
            out["file_quat_order"] = val.strip()
        else:
            raise LogError(f"{path}: line 1: unknown key {key!r} in the aerowrench declaration "
                           "(known: frame, quat)")
    return out


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return str(o)
    return str(o)


def atomic_write_bytes(path, write) -> None:
    """Call ``write(tmp_path)`` on a temporary file next to ``path``, then ``os.replace``.

    Uses :func:`aerowrench.atomic.atomic_path`; the temporary file is removed on failure.
    """
    with atomic_path(path) as tmp:
        write(str(tmp))


def write_table(log_or_df, path) -> Path:
    """Write a :class:`MeasurementLog` (or a DataFrame as is) to ``.csv`` / ``.parquet``.

    The write is atomic (temporary file in the same directory, then
    ``os.replace``). CSV uses the shortest round-trip float representation, so
    :func:`read_table` gives back identical numbers; Parquet stores the log's
    ``meta`` as JSON under the schema metadata key ``aerowrench_meta``.

    Returns
    -------
    Path
        The written file.
    """
    path = Path(path)
    fmt = _fmt(path)
    if isinstance(log_or_df, MeasurementLog):
        df = log_to_frame(log_or_df)
        meta = log_or_df.meta
    elif isinstance(log_or_df, pd.DataFrame):
        df = log_or_df
        meta = None
    else:
        raise ParameterError(
            "write_table.log_or_df",
            f"must be a MeasurementLog or a pandas DataFrame, got {type(log_or_df).__name__}",
        )
    if fmt == "csv":
        def write(tmp):
            df.to_csv(tmp, index=False, lineterminator="\n")
    else:
        def write(tmp):
            import pyarrow as pa
            import pyarrow.parquet as pq

            table = pa.Table.from_pandas(df, preserve_index=False)
            if meta is not None:
                md = dict(table.schema.metadata or {})
                md[_META_KEY] = json.dumps(meta, default=_json_default).encode("utf-8")
                table = table.replace_schema_metadata(md)
            # row groups of 65,536 rows: a reader streams them (one row group is decoded whole)
            pq.write_table(table, tmp, row_group_size=65_536)
    atomic_write_bytes(path, write)
    return path
