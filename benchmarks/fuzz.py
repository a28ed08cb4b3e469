"""Seeded fuzzing of every file loader and of the command line: bad input must be a clean error.

Each case mutates a valid input (bit flips, byte runs, cuts, re-encodings, field values of the wrong
type or range, deleted or unknown fields, deep nesting, huge names, 1e-9 s time steps, ...) and
hands it to a loader in this process, or runs ``aerowrench.cli.main`` with fuzzed arguments and
output paths. A case is

* **ok**: accepted (the input was still valid);
* **clean error**: refused with one of the package's own errors (:class:`AerowrenchError`), or on the
  command line exit status 2 with one line ``aerowrench: error: ...``;
* **traceback**: any other exception (or a CLI exit with another message), with a reproducer;
* **hang**: still running after ``--timeout`` seconds (60);
* **partial output**: a command that failed but left files in its output folder (or left hidden
  temporary files after success);
* **files clobbered**: a command that removed files it did not write (the output folder's
  earlier content).

Classes: ``vehicle`` (vehicle TOML), ``scenario`` (scenario TOML, from the shipped ones), ``csv`` and
``parquet`` (logs written with the package's own writer), ``ulog`` (the shared PX4 sample, skipped if
absent), ``aero`` (fitted aerodynamic models, ``.npz``) and ``cli``. Case ``i`` of a class draws from
``numpy.random.default_rng([seed, class, i])``, so ``--only CLASS --case i`` replays one case.

Usage::

    python benchmarks/fuzz.py                 # 10,500 cases, table
    python benchmarks/fuzz.py --json out.json
    python benchmarks/fuzz.py --only ulog --case 17 --keep DIR   # replay one case, keep its input
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import io
import json
import math
import os
import shutil
import signal
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from aerowrench.atomic import MANIFEST

REPO = Path(__file__).resolve().parents[1]
SAMPLE_ULOG = REPO.parent / "shared" / "data" / "sample_px4_events.ulg"

#: Default number of cases per class (10,500 in all).
DEFAULT_CASES = {"vehicle": 2000, "scenario": 2500, "csv": 1500, "parquet": 1000, "ulog": 1200,
                 "aero": 1500, "cli": 800}
CLASSES = tuple(DEFAULT_CASES)


class Hang(BaseException):
    """Raised by the per-case alarm (a BaseException, so that no ``except Exception`` swallows it)."""


# ----------------------------------------------------------------------------------------- mutators
def _rint(rng, lo, hi) -> int:
    return int(rng.integers(lo, hi))


def mutate_bytes(data: bytes, rng, n_ops: int | None = None) -> bytes:
    """A seeded byte-level mutant of ``data``: bit flips, byte runs, cuts, splices, re-encodings."""
    b = bytearray(data)
    for _ in range(n_ops or _rint(rng, 1, 4)):
        if not b:
            b = bytearray(rng.integers(0, 256, _rint(rng, 1, 64), dtype=np.uint8).tobytes())
        op = _rint(rng, 0, 10)
        i = _rint(rng, 0, len(b))
        if op <= 2:  # bit flips
            for _ in range(_rint(rng, 1, 20)):
                j = _rint(rng, 0, len(b))
                b[j] ^= 1 << _rint(rng, 0, 8)
        elif op == 3:  # a run of random or special bytes
            run = rng.choice([b"\x00", b"\xff", b"\x80", b"[", b"{", b"\n", b'"', b"9"])
            n = _rint(rng, 1, 64)
            b[i:i + n] = (run * n if rng.random() < 0.5
                          else rng.integers(0, 256, n, dtype=np.uint8).tobytes())
        elif op == 4:  # truncate
            b = b[:i]
        elif op == 5:  # delete a range
            del b[i:i + _rint(rng, 1, max(2, len(b) // 8))]
        elif op == 6:  # duplicate a range
            j = _rint(rng, i, min(len(b), i + 4096) + 1)
            b[i:i] = b[i:j]
        elif op == 7:  # insert garbage
            b[i:i] = rng.integers(0, 256, _rint(rng, 1, 128), dtype=np.uint8).tobytes()
        elif op == 8:  # overwrite a little-endian integer with an extreme value
            v = int(rng.choice([0, 1, 2**15, 2**16 - 1, 2**31 - 1, 2**32 - 1, 2**63 - 1]))
            b[i:i + 8] = v.to_bytes(8, "little")
        else:  # swap two bytes
            j = _rint(rng, 0, len(b))
            b[i], b[j] = b[j], b[i]
    return bytes(b)


def reencode(text: str, rng) -> bytes:
    """The text in an encoding the loaders do not read (or with a BOM)."""
    enc = rng.choice(["utf-16", "utf-16-le", "utf-32", "latin-1", "cp1252", "utf-8-sig"])
    try:
        raw = (text + "\n# caf\u00e9 \u00b0 \u00b5\n").encode(str(enc), errors="replace")
    except LookupError:  # pragma: no cover
        raw = text.encode()
    return raw


def _deep(rng, kind: str | None = None):
    depth = int(rng.choice([20, 100, 1500, 3000]))
    kind = kind or rng.choice(["list", "dict"])
    v = 1.0
    for _ in range(depth):
        v = [v] if kind == "list" else {"a": v}
    return v


def value_pool(rng):
    """A value of a random type or range for a field mutation."""
    choices = [
        "abc", "5 N", "", " ", "x" * 300, "\u00e9\u00b5\u2603", "1e-9", "nan", "inf", "seed", "hover",
        0, 1, -1, 2, 7, 2**31, 2**63 - 1, -2**63, 10**6,
        0.0, -0.0, 1e-300, 1e-12, 1e-9, 0.5, 3.5, -2.5, 1e9, 1e300, -1e300, math.inf, -math.inf, math.nan,
        True, False, [], [1], [1, 2], [1.0, 2.0, 3.0], [1, 2, 3, 4], ["a", "b", "c"], [[1, 2], [3]],
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], [True, False, True], {}, {"a": 1},
        {"type": "box"}, {"type": "nosuch"},
    ]
    k = _rint(rng, 0, len(choices) + 2)
    if k == len(choices):
        return _deep(rng)
    if k == len(choices) + 1:
        return "n" * int(rng.choice([201, 5000, 200_000]))
    return choices[k]


def _leaves(d, prefix=()):
    """Paths to every value of a parsed TOML document (dict keys and list indices), 8 levels deep."""
    out = []
    if len(prefix) >= 8:
        return out
    if isinstance(d, dict):
        items = d.items()
    elif isinstance(d, list):
        items = enumerate(d)
    else:
        return out
    for k, v in items:
        out.append(prefix + (k,))
        out.extend(_leaves(v, prefix + (k,)))
    return out


def _get(d, path):
    for k in path:
        d = d[k]
    return d


def mutate_doc(doc: dict, rng, n_ops: int | None = None) -> dict:
    """A field-level mutant of a parsed TOML document (deep copy)."""
    doc = copy.deepcopy(doc)
    for _ in range(n_ops or _rint(rng, 1, 4)):
        paths = _leaves(doc)
        op = _rint(rng, 0, 8)
        if not paths or op == 0:  # an unknown field
            tgt = doc if not paths else _get(doc, paths[_rint(rng, 0, len(paths))][:-1])
            if isinstance(tgt, dict):
                tgt[str(rng.choice(["nosuch", "Mass", "mass ", "x" * 50]))] = value_pool(rng)
            continue
        path = paths[_rint(rng, 0, len(paths))]
        parent = _get(doc, path[:-1])
        key = path[-1]
        if op == 1:  # delete
            del parent[key]
        elif op == 2 and isinstance(parent[key], list) and parent[key]:  # ragged / longer / shorter
            lst = parent[key]
            r = rng.random()
            if r < 0.33:
                lst.append(lst[-1])
            elif r < 0.66:
                lst.pop()
            else:
                lst[0] = [lst[0], lst[0]] if not isinstance(lst[0], list) else lst[0][:-1]
        elif op == 3 and isinstance(parent[key], int | float) and not isinstance(parent[key], bool):
            parent[key] = parent[key] * float(rng.choice([-1.0, 0.0, 1e-9, 1e9, 1e300, math.inf, math.nan]))
        elif op == 4 and isinstance(parent[key], str):  # another known name or a near miss
            parent[key] = str(rng.choice(["hover", "helix", "waypoints", "force", "torque", "payload",
                                          "box", "random", "mujoco", "seed", "heavy", "nosuch",
                                          parent[key][:-1], parent[key] + "x", parent[key].upper()]))
        else:
            parent[key] = value_pool(rng)
    return doc


def _toml_key(k) -> str:
    return json.dumps(str(k), ensure_ascii=False)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    return json.dumps(str(v))


def to_toml(doc: dict) -> str:
    """A TOML document of ``doc`` (every table inline; enough for any parsed document)."""
    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, 20_000))  # deep values are part of the fuzz; the loaders keep
    try:  # the default limit
        return "".join(f"{_toml_key(k)} = {_toml_value(v)}\n" for k, v in doc.items())
    finally:
        sys.setrecursionlimit(old)


def mutate_toml(text: str, rng) -> bytes:
    """A mutant of a TOML file: field level, byte level, re-encoded, nested or oversized."""
    import tomllib

    r = rng.random()
    if r < 0.55:
        doc = tomllib.loads(text)
        try:
            return to_toml(mutate_doc(doc, rng)).encode()
        except RecursionError:
            return b"x = " + b"[" * 50_000 + b"]" * 50_000
    if r < 0.80:
        return mutate_bytes(text.encode(), rng)
    if r < 0.88:
        return reencode(text, rng)
    if r < 0.93:
        return (text + "\n" + to_toml({"zz": _deep(rng)})).encode() if rng.random() < 0.3 else (
            b"zz = " + b"[" * 5000 + b"]" * 5000 + b"\n" + text.encode())
    if r < 0.97:
        return text.encode().replace(b'name = "', b'name = "' + b"N" * int(rng.choice([250, 2_000_000])), 1)
    return bytes(rng.integers(0, 256, _rint(rng, 0, 4096), dtype=np.uint8))


# ------------------------------------------------------------------------------------------ sources
def synthetic_log(n: int = 600, dt: float = 0.01, seed: int = 0):
    """A hover log at rest (seed vehicle, 100 Hz) as a :class:`MeasurementLog`."""
    from aerowrench.io.tabular import MeasurementLog
    from aerowrench.vehicle import SEED

    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    acc = np.tile([0.0, 0.0, -9.81], (n, 1)) + 0.05 * rng.standard_normal((n, 3))
    gyro = 0.01 * rng.standard_normal((n, 3))
    om = np.full((n, 4), SEED.hover_omega) + rng.standard_normal((n, 4))
    p = np.tile([0.0, 0.0, -1.0], (n, 1))
    return MeasurementLog(t, acc, gyro, om, p, np.zeros((n, 3)), np.tile([1.0, 0, 0, 0], (n, 1)))


@dataclass
class Sources:
    """Valid inputs the mutants start from (written once into ``root``)."""

    root: Path
    vehicle_texts: list[str] = field(default_factory=list)
    scenario_texts: list[str] = field(default_factory=list)
    frame: object = None
    csv_bytes: bytes = b""
    parquet_bytes: bytes = b""
    ulog: bytes | None = None
    aero: list[bytes] = field(default_factory=list)
    tiny_scenario: Path | None = None
    csv_path: Path | None = None
    vehicle_path: Path | None = None

    @classmethod
    def build(cls, root: Path) -> Sources:
        from aerowrench.experiments.scenarios import list_scenarios, models_dir
        from aerowrench.io.identify import write_vehicle_file
        from aerowrench.io.tabular import log_to_frame, write_table
        from aerowrench.vehicle import PRESETS

        s = cls(root)
        for name, v in PRESETS.items():
            p = write_vehicle_file(v, root / f"{name}.vehicle.toml")
            text = p.read_text(encoding="utf-8")
            s.vehicle_texts.append(text)
            s.vehicle_texts.append("[vehicle]\n" + text.split("\n", 3)[-1])
        s.vehicle_path = root / "seed.vehicle.toml"
        try:  # a file with the [actuator] and [aero] tables too
            from aerowrench.io.actuators import ActuatorModel

            act = ActuatorModel(kind="pwm", v_ref=16.0, trim=(1.0, 1.0, 1.02, 0.98))
            p = write_vehicle_file(PRESETS["seed"], root / "tables.vehicle.toml", actuator=act,
                                   aero={"rho": 1.225, "d_xy": 0.02, "d_z": 0.01, "cd_area": 0.01,
                                         "k_inflow": 0.0, "eta": 1.0, "p_idle": 0.0})
            s.vehicle_texts.append(p.read_text(encoding="utf-8"))
        except (ImportError, TypeError):  # a version without those tables
            pass
        s.scenario_texts = [p.read_text(encoding="utf-8") for p in list_scenarios()]
        log = synthetic_log()
        s.frame = log_to_frame(log)
        s.csv_path = write_table(log, root / "log.csv")
        s.csv_bytes = s.csv_path.read_bytes()
        s.parquet_bytes = write_table(log, root / "log.parquet").read_bytes()
        s.ulog = SAMPLE_ULOG.read_bytes() if SAMPLE_ULOG.is_file() else None
        s.aero = [p.read_bytes() for p in sorted(models_dir().glob("*.aero.npz"))]
        s.tiny_scenario = root / "tiny.toml"
        s.tiny_scenario.write_text('name = "tiny"\n[sim]\nduration = 0.3\nsensors = "perfect"\n'
                                   '[trajectory]\ntype = "hover"\n', encoding="utf-8")
        return s


def mutate_frame(df, rng):
    """A DataFrame-level mutant of a log: cell values, columns, row order, time units."""
    df = df.copy()
    for _ in range(_rint(rng, 1, 4)):
        try:
            df = _frame_op(df, rng)
        except Exception:  # noqa: BLE001 - an edit pandas refuses (a list in a cell): skip it
            pass
    return df


def _frame_op(df, rng):
    """One edit of :func:`mutate_frame` (returns the edited frame)."""
    op = _rint(rng, 0, 10)
    cols = list(df.columns)
    c = cols[_rint(rng, 0, len(cols))]
    if op == 0:  # 1e-9 s steps or other time units
        df["t"] = df["t"] * float(rng.choice([1e-9, 1e-6, 1e-3, 1e3, 1e6, -1.0, 0.0]))
    elif op == 1:
        df = df.drop(columns=[c])
    elif op == 2:
        df = df.rename(columns={c: str(rng.choice(["t", "meas_omega_9", "meas_power_0", "x", ""]))})
    elif op == 3:
        i = _rint(rng, 0, len(df)) if len(df) else 0
        df[c] = df[c].astype(object)
        if len(df):
            df.iloc[i, cols.index(c)] = value_pool(rng) if rng.random() < 0.5 else str(rng.choice(
                ["abc", "", "nan", "inf", "1e400", "--1", "0x10"]))
    elif op == 4:
        df = df.iloc[rng.permutation(len(df))]
    elif op == 5:
        df = df.iloc[: _rint(rng, 0, max(1, len(df)))]
    elif op == 6:
        df[c] = float(rng.choice([math.nan, math.inf, 0.0, 1e300, -1e300]))
    elif op == 7:
        df[f"meas_omega_{_rint(rng, 4, 20)}"] = 1.0
    elif op == 8:
        df = df.iloc[np.repeat(np.arange(len(df)), 2)]
    else:
        df[c] = df[c].astype(str) if rng.random() < 0.5 else df[c] > 0
    return df


# -------------------------------------------------------------------------------------------- cases
@dataclass
class Case:
    """One input and the loader (or command line) it is given to."""

    cls: str
    index: int
    files: dict[str, bytes]  # name -> content, written into the case folder
    call: str  # loader name or "cli"
    kwargs: dict = field(default_factory=dict)
    argv: list[str] = field(default_factory=list)


def make_case(src: Sources, cls: str, i: int, seed: int) -> Case | None:
    rng = np.random.default_rng([seed, CLASSES.index(cls), i])
    if cls == "vehicle":
        text = src.vehicle_texts[_rint(rng, 0, len(src.vehicle_texts))]
        return Case(cls, i, {"v.toml": mutate_toml(text, rng)}, "read_vehicle_file")
    if cls == "scenario":
        text = src.scenario_texts[_rint(rng, 0, len(src.scenario_texts))]
        return Case(cls, i, {"s.toml": mutate_toml(text, rng)}, "load_scenario")
    if cls in ("csv", "parquet"):
        kw = {"nan_policy": str(rng.choice(["raise", "drop"])),
              "allow_missing_position": bool(rng.random() < 0.5)}
        name = f"log.{cls}"
        base = src.csv_bytes if cls == "csv" else src.parquet_bytes
        if rng.random() < 0.5:
            return Case(cls, i, {name: mutate_bytes(base, rng)}, "read_table", kw)
        df = mutate_frame(src.frame, rng)
        buf = io.BytesIO()
        try:
            if cls == "csv":
                df.to_csv(buf, index=False, lineterminator="\n")
            else:
                df.to_parquet(buf, index=False)
        except Exception:  # a frame pandas itself cannot write: mutate the bytes instead
            return Case(cls, i, {name: mutate_bytes(base, rng)}, "read_table", kw)
        return Case(cls, i, {name: buf.getvalue()}, "read_table", kw)
    if cls == "ulog":
        if src.ulog is None:
            return None
        kw = {"allow_truncated": bool(rng.random() < 0.5), "allow_missing_position": bool(rng.random() < 0.5),
              "imu_bias": str(rng.choice(["none", "ekf"]))}
        return Case(cls, i, {"log.ulg": mutate_bytes(src.ulog, rng, _rint(rng, 1, 3))}, "read_ulog", kw)
    if cls == "aero":
        base = src.aero[_rint(rng, 0, len(src.aero))]
        if rng.random() < 0.5:
            return Case(cls, i, {"m.aero.npz": mutate_bytes(base, rng)}, "load_aero")
        return Case(cls, i, {"m.aero.npz": _mutate_npz(base, rng)}, "load_aero")
    if cls == "cli":
        return _cli_case(src, rng, i)
    raise ValueError(cls)


def _mutate_npz(base: bytes, rng) -> bytes:
    """A structural mutant of a model archive: header values, array shapes and values."""
    with np.load(io.BytesIO(base), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(str(arrays["header"]))
    r = rng.random()
    if r < 0.5:
        header = mutate_doc(header, rng)
        try:
            arrays["header"] = np.array(json.dumps(header, allow_nan=True))
        except (RecursionError, ValueError):
            arrays["header"] = np.array("[" * 100_000)
    elif r < 0.6:
        arrays["header"] = np.array(str(rng.choice(["", "null", "[]", "{", "1e999", '"x"'])))
    else:
        keys = [k for k in arrays if k != "header"] or ["header"]
        k = keys[_rint(rng, 0, len(keys))]
        a = arrays[k]
        op = _rint(rng, 0, 5)
        if op == 0:
            arrays[k] = a.ravel()[: max(0, a.size - 1)]
        elif op == 1:
            arrays[k] = np.full_like(a, float(rng.choice([math.nan, math.inf, 0.0, 1e300])), dtype=float)
        elif op == 2:
            arrays[k] = a.astype(str)
        elif op == 3:
            del arrays[k]
        else:
            arrays[k] = np.zeros((3, 3, 3))
    buf = io.BytesIO()
    if rng.random() < 0.3:
        np.savez_compressed(buf, **arrays)
        return mutate_bytes(buf.getvalue(), rng, 1) if rng.random() < 0.5 else buf.getvalue()
    np.savez(buf, **arrays)
    return buf.getvalue()


_BAD_INTS = ["-1", "0", "-3", "-5", "abc", "1.5", "2", "1", "99999999999999999999", "", "1e3", "nan"]
_BAD_FLOATS = ["nan", "inf", "-inf", "-1", "0", "1e-12", "1e300", "abc", "0.1", "", "-0"]


def _cli_case(src: Sources, rng, i: int) -> Case:
    """Arguments of one command line (out-paths: see :func:`run_cli`)."""
    files: dict[str, bytes] = {"exists.txt": b"keep me\n"}
    pick = lambda xs: str(rng.choice(xs))  # noqa: E731
    out = "OUT/run" if rng.random() < 0.5 else pick(["OUT/exists.txt", "/dev/null", "OUT/" + "n" * 300,
                                                     "OUT/sub/dir/x", "OUT/ro/x", "OUT", "OUT/run.csv"])
    kind = _rint(rng, 0, 10)
    if kind == 0:
        argv = ["run", str(src.tiny_scenario), "--no-figures", "--out", out, "--seed", pick(_BAD_INTS)]
    elif kind == 1:
        argv = ["sweep", str(src.tiny_scenario), "--runs", pick(_BAD_INTS[:6] + ["nan"]),
                "--workers", pick(["-1", "0", "abc", "1"]), "--window", pick(_BAD_FLOATS),
                "--base-seed", pick(_BAD_INTS), "--out", out]
    elif kind == 2:
        argv = ["wind-table", "--vehicle", pick(["nosuch", "seed ", "", "heavy"]), "--duration",
                pick(_BAD_FLOATS[:8]), "--workers", pick(["-1", "0", "abc"]), "--speeds", pick(_BAD_FLOATS)]
    elif kind in (3, 4):
        files["log.csv"] = src.csv_bytes if rng.random() < 0.3 else (
            mutate_bytes(src.csv_bytes, rng) if rng.random() < 0.5 else _frame_csv(src, rng))
        argv = ["estimate", "CASE/log.csv", "--vehicle", pick(["seed", "nosuch", "CASE/v.toml", "large"]),
                "--out", out, "--no-figures", "--format", pick(["csv", "parquet"])]
        if "CASE/v.toml" in argv:
            files["v.toml"] = mutate_toml(src.vehicle_texts[0], rng)
    elif kind == 5:
        files["log.csv"] = src.csv_bytes
        argv = ["identify", "CASE/log.csv", "--out",
                pick(["OUT", "OUT/v.toml", "/dev/null", "OUT/exists.txt"])]
    elif kind == 6:
        # a mutant of the 0.3 s scenario, so that a mutant that is still valid runs briefly
        files["s.toml"] = mutate_toml(src.tiny_scenario.read_text(encoding="utf-8"), rng)
        argv = ["run", "CASE/s.toml", "--no-figures", "--out", out, "--estimator",
                pick(["hybrid", "momentum", "nosuch"]), "--seed", pick(_BAD_INTS[:5])]
    elif kind == 7:
        cmd = pick(["fit-aero", "wind-tunnel", "replay", "live"])
        if cmd == "wind-tunnel":  # never a valid (long) sweep: no azimuths
            argv = [cmd, "--directions", pick(["-1", "0", "abc"])]
        else:  # no --mavlink: replay and live refuse before connecting
            argv = [cmd, pick(["nosuch.parquet", "CASE/exists.txt"])]
        argv += [pick(["--holdout", "--seed", "--hidden"]), pick(_BAD_INTS + _BAD_FLOATS)]
    elif kind == 8:
        argv = [pick(["list", "--version", "nosuch", "run", "-h", "sweep", "estimate"]),
                pick(["", "--nosuch", "nosuch_scenario", "exp1_wind_hove", "--json", "x" * 300])]
    else:
        toks = ["run", "sweep", "estimate", "--out", "--seed", "--runs", "--workers", "-1", "nan", "OUT",
                "exp1_wind_hover", "--window", "--format", "xml", "--vehicle", "\u00e9", "\x00x"]
        argv = [pick(toks) for _ in range(_rint(rng, 1, 6))]
    return Case("cli", i, files, "cli", argv=[a for a in argv if a != ""] if kind != 8 else argv)


def _frame_csv(src: Sources, rng) -> bytes:
    buf = io.BytesIO()
    try:
        mutate_frame(src.frame, rng).to_csv(buf, index=False, lineterminator="\n")
    except Exception:
        return src.csv_bytes
    return buf.getvalue()


# -------------------------------------------------------------------------------------------- runner
@dataclass
class Result:
    outcome: str  # ok / clean / traceback / hang / partial
    seconds: float
    detail: str = ""


def _loader(name: str):
    if name == "read_vehicle_file":
        from aerowrench.io.identify import read_vehicle_file
        return read_vehicle_file
    if name == "load_scenario":
        from aerowrench.experiments.scenarios import load_scenario
        return load_scenario
    if name == "read_table":
        from aerowrench.io.tabular import read_table
        return read_table
    if name == "read_ulog":
        from aerowrench.io.ulog import read_ulog
        return read_ulog
    if name == "load_aero":
        from aerowrench.aero.model import EstimatorAeroModel
        return EstimatorAeroModel.load
    raise ValueError(name)


@contextlib.contextmanager
def _alarm(seconds: float):
    def on_alarm(signum, frame):
        raise Hang()

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def run_case(case: Case, workdir: Path, timeout: float = 60.0) -> Result:
    """Write the case's files into a fresh ``workdir`` and run it."""
    from aerowrench.errors import AerowrenchError

    shutil.rmtree(workdir, ignore_errors=True)
    workdir.mkdir(parents=True)
    for name, data in case.files.items():
        (workdir / name).write_bytes(data)
    t0 = time.perf_counter()
    if case.call == "cli":
        return run_cli(case, workdir, timeout)
    target = workdir / next(iter(case.files))
    try:
        with _alarm(timeout), warnings_off():
            _loader(case.call)(target, **case.kwargs)
        return Result("ok", time.perf_counter() - t0)
    except AerowrenchError as e:
        msg = str(e)
        if str(target) not in msg and target.name not in msg:
            return Result("traceback", time.perf_counter() - t0,
                          f"message does not name the file: {msg[:200]}")
        return Result("clean", time.perf_counter() - t0, msg[:200])
    except Hang:
        return Result("hang", time.perf_counter() - t0, f"over {timeout:g} s")
    except Exception as e:  # noqa: BLE001 - that is what is counted
        tb = traceback.extract_tb(e.__traceback__)[-1]
        return Result("traceback", time.perf_counter() - t0,
                      f"{type(e).__name__}: {str(e)[:150]} at {Path(tb.filename).name}:{tb.lineno}")


@contextlib.contextmanager
def warnings_off():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def _snapshot(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def run_cli(case: Case, workdir: Path, timeout: float) -> Result:
    from aerowrench.cli import main

    outdir = workdir / "out"
    outdir.mkdir()
    (outdir / "exists.txt").write_bytes(b"keep me\n")
    ro = outdir / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    argv = [a.replace("CASE/", f"{workdir}/").replace("OUT", str(outdir)) for a in case.argv]
    before = _snapshot(outdir)
    err, out = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    rc = None
    crash = None
    try:
        with (_alarm(timeout), warnings_off(), contextlib.redirect_stderr(err),
              contextlib.redirect_stdout(out)):
            rc = main(argv)
    except Hang:
        return Result("hang", time.perf_counter() - t0,
                      f"over {timeout:g} s: aerowrench {' '.join(case.argv)}")
    except SystemExit as e:
        rc = e.code if isinstance(e.code, int) else 2
    except Exception as e:  # noqa: BLE001
        crash = f"{type(e).__name__}: {str(e)[:150]}"
    finally:
        if ro.is_dir():
            ro.chmod(0o755)
    dt = time.perf_counter() - t0
    shown = "aerowrench " + " ".join(case.argv)[:200]
    if crash:
        return Result("traceback", dt, f"{crash}: {shown}")
    text = err.getvalue()
    if "Traceback (most recent call last)" in text:
        return Result("traceback", dt, f"traceback printed (status {rc}): {shown}")
    after = _snapshot(outdir) if outdir.is_dir() else set()
    new = after - before
    lost = sorted(p for p in before - after if p.split("/")[0] in ("exists.txt", "ro"))
    if lost:
        return Result("clobbered", dt, f"removed the existing {lost[:3]} (status {rc}): {shown}")
    if rc not in (0, 3):
        lines = [ln for ln in text.strip().splitlines() if ln.strip()]
        argparse_usage = rc == 2 and any(ln.startswith("usage:") for ln in lines)
        one_line = len(lines) == 1 and lines[0].startswith("aerowrench: error: ")
        if rc != 2 or not (argparse_usage or one_line):
            return Result("traceback", dt, f"status {rc} with {len(lines)} line(s) "
                          f"{text.strip()[:150]!r}: {shown}")
        if new:
            return Result("partial", dt, f"left {sorted(new)[:3]} after an error: {shown}")
        return Result("clean", dt, lines[-1][:200] if lines else "")
    # an output folder's manifest (what the tool wrote there) is not a temporary
    hidden = [p for p in new if any(part.startswith(".") for part in Path(p).parts)
              and Path(p).name != MANIFEST]
    if hidden:
        return Result("partial", dt, f"left hidden temporaries {hidden[:3]}: {shown}")
    return Result("ok", dt)


# ------------------------------------------------------------------------------------------------ main
def run(counts: dict[str, int], seed: int, timeout: float, only_case: int | None = None,
        keep: Path | None = None, progress: bool = True) -> dict:
    """Run the cases; returns the summary (per class and the failures with reproducers)."""
    tmp = Path(tempfile.mkdtemp(prefix="aerowrench-fuzz-"))
    try:
        src = Sources.build(tmp / "src")
        summary = {}
        failures = []
        for cls, n in counts.items():
            row = {"cases": 0, "ok": 0, "clean": 0, "traceback": 0, "hang": 0, "partial": 0,
                   "clobbered": 0, "max_s": 0.0, "seconds": 0.0}
            idx = range(n) if only_case is None else [only_case]
            t_cls = time.perf_counter()
            for i in idx:
                case = make_case(src, cls, i, seed)
                if case is None:
                    row["skipped"] = "no sample ULog"
                    break
                work = (keep or tmp) / f"{cls}_{i}"
                res = run_case(case, work, timeout)
                row["cases"] += 1
                row[res.outcome] += 1
                row["max_s"] = max(row["max_s"], res.seconds)
                if res.outcome in ("traceback", "hang", "partial", "clobbered"):
                    failures.append({"class": cls, "case": i, "outcome": res.outcome, "detail": res.detail,
                                     "reproduce": f"python benchmarks/fuzz.py --seed {seed} --only {cls} "
                                                  f"--case {i} --keep DIR"})
                if keep is None:
                    shutil.rmtree(work, ignore_errors=True)
                if progress and row["cases"] % 500 == 0:
                    print(f"  {cls}: {row['cases']}/{n} ({time.perf_counter() - t_cls:.0f} s)",
                          file=sys.stderr)
            row["seconds"] = time.perf_counter() - t_cls
            summary[cls] = row
        return {"seed": seed, "timeout_s": timeout, "classes": summary, "failures": failures}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def print_table(res: dict) -> None:
    cols = ["cases", "ok", "clean", "traceback", "hang", "partial", "clobbered", "max_s", "seconds"]
    head = ["class", "cases", "ok", "clean errors", "tracebacks", f"hangs>{res['timeout_s']:g}s",
            "partial outputs", "files clobbered", "slowest (s)", "total (s)"]
    rows = []
    tot = dict.fromkeys(cols, 0.0)
    for cls, r in res["classes"].items():
        rows.append([cls] + [f"{r[c]:.2f}" if c in ("max_s", "seconds") else str(r[c]) for c in cols])
        for c in cols:
            tot[c] = max(tot[c], r[c]) if c == "max_s" else tot[c] + r[c]
    rows.append(["all"] + [f"{tot[c]:.2f}" if c in ("max_s", "seconds") else str(int(tot[c])) for c in cols])
    w = [max(len(h), *(len(r[k]) for r in rows)) for k, h in enumerate(head)]
    print("  ".join(h.rjust(w[k]) if k else h.ljust(w[k]) for k, h in enumerate(head)))
    for j, r in enumerate(rows):
        if j == len(rows) - 1:
            print("  ".join("-" * x for x in w))
        print("  ".join(v.rjust(w[k]) if k else v.ljust(w[k]) for k, v in enumerate(r)))
    if res["failures"]:
        print(f"\n{len(res['failures'])} failure(s):")
        for f in res["failures"][:60]:
            print(f"  [{f['outcome']}] {f['class']} #{f['case']}: {f['detail']}\n      {f['reproduce']}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0, help="base seed of every case (default 0)")
    ap.add_argument("--scale", type=float, default=1.0, help="multiply every class's case count")
    ap.add_argument("--only", choices=CLASSES, nargs="+", default=None, help="classes to run")
    ap.add_argument("--case", type=int, default=None, help="run only this case index (with --only)")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds before a case counts as a hang")
    ap.add_argument("--keep", default=None, help="folder to keep each case's input files in")
    ap.add_argument("--json", default=None, metavar="PATH", help="also write the summary as JSON")
    a = ap.parse_args()
    counts = {c: max(1, round(n * a.scale)) for c, n in DEFAULT_CASES.items()
              if a.only is None or c in a.only}
    keep = Path(a.keep) if a.keep else None
    if keep:
        keep.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("MPLBACKEND", "Agg")
    t0 = time.perf_counter()
    res = run(counts, a.seed, a.timeout, a.case, keep)
    res["wall_s"] = time.perf_counter() - t0
    print_table(res)
    print(f"\nwall time {res['wall_s']:.0f} s; seed {a.seed}")
    if a.json:
        from aerowrench.atomic import write_json

        write_json(a.json, res)


if __name__ == "__main__":
    main()
