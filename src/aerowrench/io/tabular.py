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
any other column          —       kept as a comparison series (``series``),
                                  e.g. ``px4_landed``, ``true_f_ext_W_x``
========================  ======  =============================================

Required: ``t``, acc, gyro, at least ``meas_omega_0``, quaternion, and
position + velocity (the momentum-based estimator needs the velocity; pass
``allow_missing_position=True`` to read a log without them, for the
acceleration-based and hybrid estimators, which do not). Rotor columns must be
numbered ``0 .. n-1`` without gaps.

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
  ``meta["warnings"]``. Non-finite values in optional columns (power,
  comparison series) are kept;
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
]

#: Estimator names and what each needs beyond IMU, attitude and rotor speeds.
ESTIMATORS = ("momentum", "acceleration", "hybrid")

_GROUPS: list[tuple[str, str, tuple[str, ...], str]] = [
    ("acc_B", "meas_acc_B", XYZ, "accelerometer specific force"),
    ("gyro_B", "meas_gyro_B", XYZ, "gyroscope body rates"),
    ("p_W", "meas_p_W", XYZ, "state-estimate position"),
    ("v_W", "meas_v_W", XYZ, "state-estimate velocity"),
    ("q_WB", "meas_q_WB", WXYZ, "attitude quaternion"),
]
_POSITION_GROUPS = ("p_W", "v_W")
_META_KEY = b"aerowrench_meta"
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

    # ------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def n_rotors(self) -> int:
        """Number of rotor-speed columns (0 without rotor speeds)."""
        return 0 if self.omega is None else int(self.omega.shape[1])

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


def log_from_frame(
    df: pd.DataFrame,
    *,
    source: str = "<DataFrame>",
    nan_policy: str = "raise",
    allow_missing_position: bool = False,
    meta: dict | None = None,
    _line_offset: int | None = None,
) -> MeasurementLog:
    """Validate a DataFrame in the table schema and build a :class:`MeasurementLog`.

    See the module docstring for the required columns and the NaN policy.

    Raises
    ------
    LogError
        Missing column (all named), non-numeric or non-finite values (column,
        count and first row), time not strictly increasing, no rows.
    """
    if nan_policy not in ("raise", "drop"):
        raise ParameterError("nan_policy", f"must be 'raise' or 'drop', got {nan_policy!r}")
    where = str(source)
    meta = dict(meta or {})
    warnings: list[str] = list(meta.get("warnings", []))
    df = df.rename(columns=lambda c: str(c).strip())
    dup = df.columns[df.columns.duplicated()].tolist()
    if dup:
        raise LogError(f"{where}: duplicate column(s) {dup}")
    if len(df.columns) == 0:
        raise LogError(f"{where}: no columns (empty file?)")
    columns = list(df.columns)

    # required columns --------------------------------------------------
    missing: list[str] = []
    if "t" not in columns:
        missing.append("t")
    missing_pos: list[str] = []
    for attr, base, comps, _ in _GROUPS:
        for c in _cols(base, comps):
            if c not in columns:
                (missing_pos if attr in _POSITION_GROUPS else missing).append(c)
    om_idx = _rotor_indices(columns, "meas_omega")
    if not om_idx:
        missing.append("meas_omega_0")
    if missing:
        msg = f"{where}: missing required column(s) {', '.join(missing)}"
        if "meas_omega_0" in missing:
            msg += (" (no rotor speeds: no rotor model, no estimator can run;"
                    " columns meas_omega_0 .. meas_omega_{n-1})")
        if missing_pos:
            msg += f"; also missing {', '.join(missing_pos)}"
        err = LogError(msg)
        err.missing = missing + missing_pos
        raise err
    absent = {attr for attr, base, comps, _ in _GROUPS if attr in _POSITION_GROUPS
              and any(c in missing_pos for c in _cols(base, comps))}
    if missing_pos and not allow_missing_position:
        if "v_W" in absent:
            why = ("the momentum-based estimator needs the velocity and cannot run; the "
                   "acceleration-based and hybrid estimators can")
            runnable = ("acceleration", "hybrid")
        else:
            why = "the wrench estimators do not need the position, all three can run"
            runnable = ESTIMATORS
        err = LogError(
            f"{where}: missing column(s) {', '.join(missing_pos)}: {why} "
            "(read with allow_missing_position=True)"
        )
        err.missing = missing_pos
        err.runnable = runnable
        raise err
    if om_idx != list(range(len(om_idx))):
        raise LogError(
            f"{where}: rotor columns must be meas_omega_0 .. meas_omega_{{n-1}} without gaps, "
            f"got indices {om_idx}"
        )
    n_rot = len(om_idx)
    pw_idx = _rotor_indices(columns, "meas_power")
    if pw_idx and pw_idx != list(range(n_rot)):
        raise LogError(
            f"{where}: power columns must be meas_power_0 .. meas_power_{n_rot - 1} "
            f"(one per rotor), got indices {pw_idx}"
        )
    if len(df) == 0:
        raise LogError(f"{where}: no data rows (header only)")

    # numeric conversion ------------------------------------------------
    req_cols = ["t"] + [f"meas_omega_{i}" for i in range(n_rot)]
    for attr, base, comps, _ in _GROUPS:
        if attr in absent:
            continue
        req_cols += _cols(base, comps)
    data = {c: _numeric(df, c, where, _line_offset) for c in req_cols}

    # NaN policy ----------------------------------------------------------
    bad_rows = np.zeros(len(df), dtype=bool)
    reports = []
    for c in req_cols:
        nf = ~np.isfinite(data[c])
        if nf.any():
            i = int(np.flatnonzero(nf)[0])
            reports.append(f"{c}: {int(nf.sum())} row(s), first {_row_label(i, _line_offset)}")
            bad_rows |= nf
    if reports:
        if nan_policy == "raise":
            err = LogError(
                f"{where}: NaN/inf samples in required columns ({'; '.join(reports)}); "
                f"{int(bad_rows.sum())} of {len(df)} rows affected. Pass nan_policy='drop' "
                "to drop those rows"
            )
            err.columns = [r.split(":")[0] for r in reports]
            raise err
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

    def stack(cols):
        return np.stack([data[c][keep] for c in cols], axis=1)

    arrays = {}
    for attr, base, comps, _ in _GROUPS:
        if attr in absent:
            arrays[attr] = np.full((len(t), 3), np.nan)
        else:
            arrays[attr] = stack(_cols(base, comps))
    omega = stack([f"meas_omega_{i}" for i in range(n_rot)])

    q = arrays["q_WB"]
    nq = np.linalg.norm(q, axis=1)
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

    power = None
    if pw_idx:
        power = np.stack(
            [_numeric(df, f"meas_power_{i}", where, _line_offset)[keep] for i in range(n_rot)],
            axis=1,
        )
    known = set(req_cols) | {f"meas_power_{i}" for i in pw_idx}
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
    meta["runnable_estimators"] = (["acceleration", "hybrid"] if "v_W" in absent
                                   else list(ESTIMATORS))
    if absent:
        warnings.append(
            f"missing column(s) {', '.join(missing_pos)}: {' and '.join(sorted(absent))} "
            "filled with NaN" + ("; the momentum-based estimator cannot run"
                                 if "v_W" in absent else "")
        )
    meta.setdefault("omega_units", "rad/s")
    meta["warnings"] = warnings
    return MeasurementLog(t, arrays["acc_B"], arrays["gyro_B"], omega, arrays["p_W"],
                          arrays["v_W"], arrays["q_WB"], power, series, meta)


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


def read_table(
    path,
    *,
    nan_policy: str = "raise",
    allow_missing_position: bool = False,
) -> MeasurementLog:
    """Read a CSV or Parquet log in the table schema (see the module docstring).

    Parameters
    ----------
    path : str or Path
        ``.csv`` or ``.parquet`` / ``.pq`` file.
    nan_policy : {"raise", "drop"}
        What to do with rows that have NaN/inf in a required column.
    allow_missing_position : bool
        Accept a log without position/velocity columns (p_W, v_W become NaN;
        only the acceleration-based and hybrid estimators can run).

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
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise LogError(f"{path}: empty file")
    meta: dict = {"source": str(path), "format": fmt, "warnings": []}
    line_offset = None
    if fmt == "csv":
        with open(path, newline="", encoding="utf-8", errors="replace") as fh:
            header_line = fh.readline()
        if not header_line.strip():
            raise LogError(f"{path}: empty file (no header line)")
        header = next(csv.reader(io.StringIO(header_line)))
        w = _csv_tail_check(path, len(header))
        if w:
            meta["warnings"].append(w)
        try:
            df = pd.read_csv(path, low_memory=False, **_CSV_FLOAT)
        except pd.errors.EmptyDataError as e:
            raise LogError(f"{path}: empty file ({e})") from e
        except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as e:
            raise LogError(f"{path}: malformed CSV: {e}") from e
        line_offset = 2
    else:
        try:
            import pyarrow.parquet as pq

            table = pq.read_table(path)
        except Exception as e:  # pyarrow raises ArrowInvalid, OSError, ...
            raise LogError(f"{path}: cannot read Parquet file ({type(e).__name__}: {e})") from e
        md = table.schema.metadata or {}
        if _META_KEY in md:
            try:
                stored = json.loads(md[_META_KEY].decode("utf-8"))
                if isinstance(stored, dict):
                    stored.pop("warnings", None)
                    meta["stored_meta"] = stored
            except (ValueError, UnicodeDecodeError):
                meta["warnings"].append("unreadable aerowrench metadata in the Parquet file")
        df = table.to_pandas()
    return log_from_frame(df, source=str(path), nan_policy=nan_policy,
                          allow_missing_position=allow_missing_position, meta=meta,
                          _line_offset=line_offset)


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
            pq.write_table(table, tmp)
    atomic_write_bytes(path, write)
    return path
