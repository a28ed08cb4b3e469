"""PX4 ULog reader: one clock, explicit resampling, PX4's own thrust model.

Conventions (SPEC §1): SI units, world NED, body FRD, quaternion
``(w, x, y, z)`` body to world, thrust along ``-z_B``. PX4 uses the same
frames, so no frame conversion happens here: ``sensor_combined`` is already
rotated into the body FRD frame (``accelerometer_m_s2`` is the specific force,
about (0, 0, -g) at rest; ``gyro_rad`` the body rates), ``vehicle_attitude.q``
is the Hamilton quaternion (w, x, y, z) "from the FRD body frame to the NED
earth frame" (PX4 ``VehicleAttitude.msg``), and ``vehicle_local_position``
gives x, y, z, vx, vy, vz in NED. The IMU is taken as being at the CoM
(lever arm ignored).

Clock and resampling
--------------------
Every signal is put on the IMU clock, the ``sensor_combined.timestamp``
samples. Time origin: the first IMU sample of the file is ``t = 0`` and
``t = (timestamp - first IMU timestamp) / 1e6`` s; ``meta["t0_us"]`` keeps
the PX4 boot time of ``t = 0``. Topics that carry ``timestamp_sample`` (the
time of the sensor data an estimate or command is based on) are placed at
that time, others at ``timestamp``. Samples with a zero timestamp are
dropped; out-of-order samples are sorted (a warning says so).

=============================  ===================  ==========================
signal                         topic (typical rate)  resampling
=============================  ===================  ==========================
acc_B, gyro_B                  sensor_combined       native (the clock itself);
                               (250 Hz)              acc linearly interpolated
                                                     only if
                                                     ``accelerometer_timestamp_
                                                     relative`` is non-zero
q_WB                           vehicle_attitude      slerp between neighbouring
                               (20-250 Hz)           samples (sign made
                                                     continuous first)
p_W, v_W                       vehicle_local_        linear interpolation
                               position (10-50 Hz)
omega from motor commands      actuator_motors /     linear interpolation of the
                               actuator_outputs      relative thrust, then
                               (10-400 Hz)           ``omega = sqrt(...)``
omega from ESC telemetry       esc_status (4-100 Hz) zero-order hold (previous
                                                     sample)
power (ESC V·I)                esc_status            zero-order hold
px4_landed, px4_maybe_landed,  vehicle_land_         zero-order hold (flags;
px4_ground_contact             detected (~1 Hz +     NaN before the first
                               on change)            sample)
px4_armed                      actuator_armed        zero-order hold
px4_hover_thrust(_valid)       hover_thrust_estimate zero-order hold
px4_thrust_sp_{x,y,z}          vehicle_thrust_       linear, NaN outside the
                               setpoint (50 Hz)      topic's span
px4_esc_omega_{i}              esc_status            zero-order hold (rad/s)
px4_p_valid, px4_v_valid       vehicle_local_        zero-order hold
                               position
=============================  ===================  ==========================

Linear interpolation and slerp reproduce a source sample exactly at its own
timestamp, and zero-order hold returns the latest sample at or before each
IMU time. The log is trimmed to the IMU samples where every required,
interpolated signal has data on both sides (no extrapolation): from the
latest first sample to the earliest last sample of attitude, local position
and linear-interpolated motor commands (a zero-order-held rotor source only
limits the start). ``meta["resampling"]`` and ``meta["trimmed"]`` record
this.

Rotor speeds and PX4's thrust model
-----------------------------------
``rotor_source="auto"`` chooses, in this order: ``esc_status`` rpm when it is
logged, non-zero, and at least 20 Hz (slower telemetry cannot follow the
rotor dynamics an estimator needs); else ``actuator_motors``; else
``actuator_outputs``; else slow ``esc_status`` rpm (with a warning).
``meta["rotor_source"]`` / ``meta["rotor_source_reason"]`` record the choice.

- **ESC telemetry**: ``omega_i = |esc[j].esc_rpm|·2π/60`` (rad/s), ESC ``j``
  mapped to motor ``i`` through ``esc[j].actuator_function = 101 + i`` when
  set; ``meta["omega_units"] = "rad/s"``. The vehicle's ``k_f`` in
  N/(rad/s)² is then unknown: use :func:`aerowrench.io.identify.identify`.
- **Motor commands**: PX4's allocator (``ActuatorEffectivenessRotors``) models
  rotor ``i`` as thrust ``T_i = CA_ROTOR{i}_CT · u_i`` along the rotor axis
  and torque ``CT·(r_i × axis) - CT·KM·axis``, where ``u_i`` is the
  *relative thrust* published in ``actuator_motors.control[i]`` (0..1).
  ``THR_MDL_FAC`` is applied only afterwards, by the output driver, to turn
  relative thrust into the motor signal, so for ``actuator_outputs`` (PWM,
  µs) the relative thrust is recovered as
  ``rel = THR_MDL_FAC·s² + (1 - THR_MDL_FAC)·s`` with
  ``s = (pwm - MIN) / (MAX - MIN)`` clipped to [0, 1], ``MIN``/``MAX`` from
  ``<driver>_MIN{ch}``/``<driver>_MAX{ch}`` (or legacy ``PWM_MAIN_MIN``/
  ``PWM_MAIN_MAX``), else 1000/2000 µs, and channels mapped to motors
  through ``<driver>_FUNC{ch} = 101 + i``. The equivalent rotor speed is
  ``omega_i = sqrt(T_i / k_f)`` with ``k_f = mean(CT)``, i.e.
  ``omega_i = sqrt(CT_i/mean(CT) · u_i)``: a **normalised equivalent speed**
  in [0, 1] (``meta["omega_units"] = "normalised"``), not rad/s, such that
  ``T_i = k_f·omega_i²`` for the vehicle of :func:`vehicle_from_px4_params`
  (``omega_max = 1``).

Errors
------
Every failure is a :class:`aerowrench.errors.LogError` with a message naming
the problem: not a ULog file, corrupt (a failed structural check of
:func:`scan_ulog`, a pyulog exception or its corruption flag), truncated (the last message is incomplete; pass
``allow_truncated=True`` to read what is complete), almost no data, or a
missing topic, with the estimators that can still run (the error carries
``missing`` and ``runnable`` attributes): without ``vehicle_local_position``
the momentum-based estimator (which needs the velocity) cannot run but the
acceleration-based and hybrid ones can (``allow_missing_position=True``);
without IMU, attitude or any rotor-speed/command topic nothing can run.
"""

from __future__ import annotations

import contextlib
import functools
import io
import math
import re
import struct
from pathlib import Path

import numpy as np

from ..errors import AerowrenchError, LogError, ParameterError
from ..vehicle import G, VehicleParams
from .actuators import ActuatorModel, equivalent_omega, relative_thrust
from .tabular import ESTIMATORS, MeasurementLog

__all__ = [
    "read_ulog",
    "vehicle_from_px4_params",
    "scan_ulog",
    "interp_linear",
    "hold_previous",
    "slerp",
    "MASS_NORMALISED_TAG",
]

ULOG_MAGIC = b"ULog\x01\x12\x35"
_KNOWN_TYPES = frozenset(b"BFIMPQADRLCSO")
#: Marker in the name of vehicles whose mass is not known (mass = 1, forces per kg).
MASS_NORMALISED_TAG = "mass-normalised"
#: ESC telemetry slower than this is not used as the rotor-speed source by "auto".
MIN_ESC_RATE_HZ = 20.0
_MIN_IMU_SAMPLES = 50
_MIN_IMU_SPAN_S = 1.0
_REL_TS_INVALID = 2147483647
#: Largest ULog file read (bytes): the whole file is held in memory.
MAX_ULOG_BYTES = 4_000_000_000
#: Plausible median IMU sample period (s): 10 kHz to 1 Hz.
MIN_MEDIAN_DT_S, MAX_MEDIAN_DT_S = 1e-4, 1.0

_TOPICS = [
    "sensor_combined",
    "vehicle_attitude",
    "vehicle_local_position",
    "esc_status",
    "actuator_motors",
    "actuator_outputs",
    "vehicle_thrust_setpoint",
    "hover_thrust_estimate",
    "vehicle_land_detected",
    "actuator_armed",
    "estimator_sensor_bias",
]


# ----------------------------------------------------------------------
# resampling primitives (times in any consistent unit, increasing)


def interp_linear(t_src: np.ndarray, y_src: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``y_src`` (M,) or (M, k) at ``t_dst``; ends held.

    Exact at the source timestamps.
    """
    t_src = np.asarray(t_src, dtype=float)
    y = np.asarray(y_src, dtype=float)
    t_dst = np.asarray(t_dst, dtype=float)
    if y.ndim == 1:
        return np.interp(t_dst, t_src, y)
    return np.stack([np.interp(t_dst, t_src, y[:, j]) for j in range(y.shape[1])], axis=1)


def hold_previous(t_src, y_src, t_dst, fill=np.nan) -> np.ndarray:
    """Zero-order hold: the latest source sample at or before each ``t_dst``.

    Before the first source sample the result is ``fill``.
    """
    t_src = np.asarray(t_src, dtype=float)
    y = np.asarray(y_src, dtype=float)
    idx = np.searchsorted(t_src, np.asarray(t_dst, dtype=float), side="right") - 1
    out = y[np.clip(idx, 0, None)].copy()
    out[idx < 0] = fill
    return out


def _continuous_sign(q: np.ndarray) -> np.ndarray:
    """Flip signs so neighbouring quaternions lie in the same hemisphere, first w >= 0."""
    if len(q) == 0:
        return q
    d = np.sum(q[1:] * q[:-1], axis=1)
    s = np.concatenate([[1.0], np.cumprod(np.where(d < 0, -1.0, 1.0))])
    if q[0, 0] < 0:
        s = -s
    return q * s[:, None]


def slerp(t_src, q_src, t_dst) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions (w, x, y, z); ends held.

    The source is normalised and made sign-continuous (``q`` and ``-q`` are
    the same rotation) first, so the result is continuous in time and equals
    the (normalised) source sample at its own timestamp, up to that sign.
    """
    t_src = np.asarray(t_src, dtype=float)
    q = np.asarray(q_src, dtype=float)
    q = _continuous_sign(q / np.linalg.norm(q, axis=1, keepdims=True))
    t_dst = np.asarray(t_dst, dtype=float)
    if len(q) == 1:
        return np.repeat(q, len(t_dst), axis=0)
    k = np.clip(np.searchsorted(t_src, t_dst, side="right") - 1, 0, len(q) - 2)
    f = np.clip((t_dst - t_src[k]) / (t_src[k + 1] - t_src[k]), 0.0, 1.0)[:, None]
    q0, q1 = q[k], q[k + 1]
    dot = np.clip(np.sum(q0 * q1, axis=1, keepdims=True), -1.0, 1.0)
    theta = np.arccos(dot)
    small = theta < 1e-6
    sin_t = np.where(small, 1.0, np.sin(theta))
    w0 = np.where(small, 1.0 - f, np.sin((1.0 - f) * theta) / sin_t)
    w1 = np.where(small, f, np.sin(f * theta) / sin_t)
    out = w0 * q0 + w1 * q1
    exact = (f[:, 0] == 0.0)
    out[exact] = q0[exact]
    nrm = np.linalg.norm(out, axis=1, keepdims=True)
    return np.where(exact[:, None], out, out / nrm)


# ----------------------------------------------------------------------
# file framing


_BASE_SIZES = {"int8_t": 1, "uint8_t": 1, "bool": 1, "char": 1, "int16_t": 2, "uint16_t": 2,
               "int32_t": 4, "uint32_t": 4, "float": 4, "int64_t": 8, "uint64_t": 8,
               "double": 8}
_IDENT = r"[A-Za-z_][A-Za-z0-9_]*"
_FIELD_RE = re.compile(rf"({_IDENT})(?:\[(\d+)\])? ({_IDENT})")
_KEY_RE = re.compile(rf"({_IDENT})(?:\[(\d+)\])? ({_IDENT})")
_SYNC_MAGIC = bytes([0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12])


class _Corrupt(Exception):
    pass


def _ascii(b: bytes, what: str) -> str:
    try:
        s = b.decode("ascii")
    except UnicodeDecodeError:
        raise _Corrupt(f"non-ASCII bytes in {what}") from None
    return s


def _check_key_value(p: bytes, off: int, what: str, types=None) -> str:
    if len(p) < off + 1:
        raise _Corrupt(f"{what} too short")
    kl = p[off]
    if len(p) < off + 1 + kl:
        raise _Corrupt(f"{what} key longer than the message")
    key = _ascii(p[off + 1:off + 1 + kl], f"{what} key")
    m = _KEY_RE.fullmatch(key)
    if not m or m.group(1) not in _BASE_SIZES or (types and m.group(1) not in types):
        raise _Corrupt(f"{what} key {key!r} is malformed")
    size = _BASE_SIZES[m.group(1)] * (int(m.group(2)) if m.group(2) else 1)
    if len(p) - off - 1 - kl != size:
        raise _Corrupt(f"{what} {key!r}: value of {len(p) - off - 1 - kl} bytes, "
                       f"its type needs {size}")
    return key


class _Formats:
    def __init__(self):
        self.fields: dict[str, list[tuple[str, int, str]]] = {}
        self.sizes: dict[str, tuple[int, int]] = {}

    def add(self, p: bytes) -> None:
        text = _ascii(p, "a format definition").rstrip("\x00")
        name, sep, body = text.partition(":")
        if not sep or not re.fullmatch(_IDENT, name):
            raise _Corrupt(f"format definition {text[:40]!r} is malformed")
        fields = []
        for f in body.split(";"):
            if not f:
                continue
            m = _FIELD_RE.fullmatch(f)
            if not m:
                raise _Corrupt(f"format {name}: field {f!r} is malformed")
            fields.append((m.group(1), int(m.group(2)) if m.group(2) else 1, m.group(3)))
        if not fields:
            raise _Corrupt(f"format {name} has no fields")
        self.fields[name] = fields

    def size(self, name: str, depth: int = 0) -> tuple[int, int]:
        """(full size, size without trailing padding fields) of a message, bytes."""
        if name in self.sizes:
            return self.sizes[name]
        if name not in self.fields or depth > 16:
            raise _Corrupt(f"unknown message type {name!r} in the format definitions")
        full = 0
        trailing = 0
        for typ, count, fname in self.fields[name]:
            sz = (_BASE_SIZES[typ] if typ in _BASE_SIZES else self.size(typ, depth + 1)[0]) * count
            full += sz
            trailing = trailing + sz if fname.startswith("_padding") else 0
        self.sizes[name] = (full, full - trailing)
        return self.sizes[name]


def scan_ulog(data: bytes) -> dict:
    """Walk and check the ULog message framing and the definitions.

    The file is a 16-byte header, then messages ``[uint16 size][uint8 type]
    [payload]``. Besides the framing, the check validates what has a fixed
    syntax: format definitions (``name:type field;...`` with known types),
    info / parameter keys (``type name``) and their value sizes, subscriptions
    (of a defined format), data messages (of a subscribed id, with the size of
    its format) and sync markers. ULog has no checksums, so corrupted
    *values* (a parameter's number, a sensor sample) cannot be detected.

    Returns a dict with ``status`` (``"complete"``; ``"truncated"``: the last
    message is cut; ``"corrupt"``: see ``reason``; ``"not_ulog"``), ``offset``
    (where the walk stopped), ``reason``, ``n_messages``, ``n_data`` (data
    messages) and ``data_offset`` (first subscription or data message: the
    end of the definitions section).
    """
    n = len(data)
    out = {"status": "complete", "offset": 16, "reason": "", "n_messages": 0, "n_data": 0,
           "data_offset": None}
    if n < 16 or data[:7] != ULOG_MAGIC:
        out.update(status="not_ulog", offset=0, reason="bad or missing 'ULog' header")
        return out
    pos = 16
    boundaries: list[int] = []
    n_msg = n_data = 0
    data_offset = None
    formats = _Formats()
    subs: dict[int, tuple[int, int]] = {}
    try:
        while pos < n:
            if boundaries and pos >= boundaries[0]:
                pos = boundaries.pop(0)
                continue
            if pos + 3 > n:
                out["status"] = "truncated"
                break
            size, typ = struct.unpack_from("<HB", data, pos)
            if typ not in _KNOWN_TYPES:
                raise _Corrupt(f"unknown message type 0x{typ:02x}")
            end = pos + 3 + size
            if end > n:
                out["status"] = "truncated"
                break
            p = data[pos + 3:end]
            t = chr(typ)
            if t == "D":
                n_data += 1
                if size < 2:
                    raise _Corrupt("data message too short")
                mid = p[0] | (p[1] << 8)
                if mid not in subs:
                    raise _Corrupt(f"data message for unsubscribed id {mid}")
                full, minimal = subs[mid]
                if not (minimal <= size - 2 <= full):
                    raise _Corrupt(f"data message for id {mid} has {size - 2} bytes, its format "
                                   f"needs {minimal}..{full}")
            elif t == "F":
                formats.add(p)
            elif t == "A":
                if size < 4:
                    raise _Corrupt("subscription message too short")
                name = _ascii(p[3:], "a subscription name").rstrip("\x00")
                subs[p[1] | (p[2] << 8)] = formats.size(name)
            elif t == "I":
                _check_key_value(p, 0, "info message")
            elif t == "M":
                if size < 1 or p[0] > 1:
                    raise _Corrupt("multi-info message malformed")
                _check_key_value(p, 1, "multi-info message")
            elif t == "P":
                _check_key_value(p, 0, "parameter", ("int32_t", "float"))
            elif t == "Q":
                if size < 1 or not (0 < p[0] < 4):
                    raise _Corrupt("default-parameter message malformed")
                _check_key_value(p, 1, "default parameter", ("int32_t", "float"))
            elif t == "S":
                if p != _SYNC_MAGIC:
                    raise _Corrupt("sync message with a wrong magic")
            elif t == "B":
                if n_msg != 0 or size < 40:
                    raise _Corrupt("flag-bits message malformed or not first")
                if p[8] & 1:
                    offs = struct.unpack_from("<3Q", p, 16)
                    boundaries = sorted(o for o in offs if 0 < o <= n)
            elif t in "RO" and size != 2:
                raise _Corrupt(f"message of type {t!r} has {size} bytes, needs 2")
            elif t == "L" and size < 9 or t == "C" and size < 11:
                raise _Corrupt(f"log message of type {t!r} too short")
            if data_offset is None and t in "AD":
                data_offset = pos
            n_msg += 1
            pos = end
    except _Corrupt as e:
        out["status"] = "corrupt"
        out["reason"] = str(e)
    out.update(offset=pos, n_messages=n_msg, n_data=n_data, data_offset=data_offset)
    return out


# ----------------------------------------------------------------------
# helpers


def _times(d: dict, prefer_sample: bool = True) -> tuple[np.ndarray, str]:
    """int64 µs times of a topic: ``timestamp_sample`` if present and non-zero, else ``timestamp``."""
    if prefer_sample and "timestamp_sample" in d:
        ts = d["timestamp_sample"].astype(np.int64)
        if np.all(ts > 0):
            return ts, "timestamp_sample"
    return d["timestamp"].astype(np.int64), "timestamp"


def _clean(ts: np.ndarray, cols: dict[str, np.ndarray], name: str, warnings: list[str]):
    """Drop zero timestamps, sort, drop duplicate times (keep the last)."""
    keep = ts > 0
    if not keep.all():
        warnings.append(f"{name}: dropped {int((~keep).sum())} sample(s) with zero timestamp")
    ts = ts[keep]
    cols = {k: v[keep] for k, v in cols.items()}
    if np.any(np.diff(ts) < 0):
        warnings.append(f"{name}: samples out of time order, sorted")
        o = np.argsort(ts, kind="stable")
        ts = ts[o]
        cols = {k: v[o] for k, v in cols.items()}
    if len(ts) > 1:
        last = np.concatenate([ts[1:] != ts[:-1], [True]])
        if not last.all():
            warnings.append(f"{name}: {int((~last).sum())} duplicate timestamp(s), kept the last")
            ts = ts[last]
            cols = {k: v[last] for k, v in cols.items()}
    return ts, cols


def _rate(ts: np.ndarray) -> float:
    if len(ts) < 2 or ts[-1] == ts[0]:
        return 0.0
    return float((len(ts) - 1) / ((ts[-1] - ts[0]) * 1e-6))


def _need_fields(d: dict, topic: str, fields: list[str]) -> None:
    miss = [f for f in fields if f not in d]
    if miss:
        raise LogError(
            f"topic {topic} lacks field(s) {', '.join(miss)} (unsupported PX4 version or "
            "corrupt definitions)"
        )


def _param(params: dict, key: str, default=None):
    v = params.get(key, default)
    return default if v is None else v


# ----------------------------------------------------------------------
# vehicle from parameters


def _rotor_geometry(params: dict) -> dict:
    n = int(_param(params, "CA_ROTOR_COUNT", 0))
    if n <= 0:
        raise ParameterError("CA_ROTOR_COUNT", "missing or 0: the log has no PX4 rotor geometry")
    pos, ct, km = [], [], []
    for i in range(n):
        keys = [f"CA_ROTOR{i}_{k}" for k in ("PX", "PY", "PZ", "CT", "KM")]
        miss = [k for k in keys if k not in params]
        if miss:
            raise ParameterError(miss[0], f"missing (needed for rotor {i} of {n})")
        ax = np.array([float(_param(params, f"CA_ROTOR{i}_A{c}", d))
                       for c, d in (("X", 0.0), ("Y", 0.0), ("Z", -1.0))])
        nrm = np.linalg.norm(ax)
        if nrm == 0 or not np.allclose(ax / nrm, (0.0, 0.0, -1.0), atol=1e-3):
            raise ParameterError(
                f"CA_ROTOR{i}_AX/AY/AZ",
                f"rotor axis {ax.tolist()} is not (0, 0, -1): tilted rotors are not supported "
                "(the rotor model has thrust along -z_B)",
            )
        pos.append(tuple(float(params[f"CA_ROTOR{i}_P{c}"]) for c in "XYZ"))
        ct.append(float(params[f"CA_ROTOR{i}_CT"]))
        km.append(float(params[f"CA_ROTOR{i}_KM"]))
    ct_a = np.array(ct)
    if np.any(ct_a <= 0):
        raise ParameterError("CA_ROTOR{i}_CT", f"must be > 0 for every rotor, got {ct}")
    km_a = np.array(km)
    if np.any(km_a == 0):
        raise ParameterError("CA_ROTOR{i}_KM", f"must be non-zero for every rotor, got {km}")
    return {"n": n, "positions": tuple(pos), "ct": ct_a, "km": km_a}


def vehicle_from_px4_params(
    params: dict,
    mass: float | None = None,
    *,
    hover_thrust: float | None = None,
    hover_thrust_source: str = "argument",
    inertia=None,
    rotor_radius: float | None = None,
    name: str | None = None,
) -> VehicleParams:
    """A :class:`VehicleParams` from PX4 control-allocation parameters.

    Geometry (SPEC §1-2: body FRD, m): rotor ``i`` at
    ``(CA_ROTOR{i}_PX, _PY, _PZ)`` (PX4's positions are FRD body metres, used
    as they are); spin ``s_i = sign(CA_ROTOR{i}_KM)``: PX4 defines
    ``Torque = KM·Thrust`` with KM > 0 for a rotor turning counter-clockwise
    seen from above, and its effectiveness matrix gives that rotor the yaw
    torque ``+CT·KM·u`` about ``+z_B``, which is this library's ``s = +1``.
    Only upward rotor axes ``(0, 0, -1)`` are supported.

    Thrust model and units: rotor speeds for command-only logs are the
    normalised equivalent speeds ``omega_i = sqrt(T_i / mean(CT))`` in [0, 1]
    (see :mod:`aerowrench.io.ulog`), so ``omega_max = 1``, ``omega_min = 0``
    and ``k_f`` is the thrust of one rotor at full command (N, or N/kg when
    mass-normalised); ``k_m = mean(|KM|)·k_f``.

    PX4 normalises its multirotor allocation, so the absolute value of
    ``CA_ROTOR{i}_CT`` (default 6.5) is never checked against a real thrust.
    ``k_f`` is therefore calibrated with the hover thrust ``h`` (the relative
    thrust that holds the weight): ``k_f = m·g / (n·h)``, with ``h`` from the
    ``hover_thrust`` argument (e.g. the median of the logged
    ``hover_thrust_estimate``), else ``MPC_THR_HOVER``; only if neither is
    known is ``k_f = mean(CT)`` used, flagged as uncalibrated in ``source``.
    :func:`aerowrench.io.identify.identify` refines it from the flight.

    Unknown mass (``mass=None``): the vehicle is **mass-normalised**: mass 1.0,
    ``k_f`` and the inertia per unit mass, so estimated forces come out per
    unit mass (N/kg = m/s²) and torques per unit mass; its ``name`` contains
    ``"mass-normalised"`` and :func:`read_ulog` sets
    ``meta["mass_normalised"] = True``.

    PX4 does not log the inertia: unless given, it is estimated from the rotor
    layout as ``m·r²·diag(0.32, 0.32, 0.60)`` with ``r² = mean(x_i² + y_i²)``
    (the ratio of the 3DR Iris preset :data:`aerowrench.vehicle.LARGE`), a
    rough figure that scales the torque estimates. ``rotor_radius`` defaults to
    0.4 × the smallest hub distance.

    Raises
    ------
    ParameterError
        Missing or unsupported CA_* parameters (named).
    """
    geo = _rotor_geometry(params)
    n = geo["n"]
    ct_mean = float(np.mean(geo["ct"]))
    m_norm = mass is None
    m = 1.0 if m_norm else float(mass)
    if not m_norm and not (math.isfinite(m) and m > 0):
        raise ParameterError("mass", f"must be a finite value > 0, got {mass!r}")
    h_src = hover_thrust_source
    h = hover_thrust
    if h is None and params.get("MPC_THR_HOVER") is not None:
        h, h_src = float(params["MPC_THR_HOVER"]), "MPC_THR_HOVER"
    if h is not None:
        h = float(h)
        if not (0.0 < h < 1.0):
            raise ParameterError("hover_thrust", f"must be in (0, 1), got {h!r}")
        k_f = m * G / (n * h)
        calib = f"k_f = m·g/(n·h) with hover thrust h = {h:.4g} ({h_src})"
    else:
        k_f = ct_mean
        calib = "k_f = mean(CA_ROTOR*_CT), UNCALIBRATED (PX4 uses only CT ratios)"
    km_abs = np.abs(geo["km"])
    k_m = float(np.mean(km_abs)) * k_f
    P = np.asarray(geo["positions"], dtype=float)
    if inertia is None:
        r2 = float(np.mean(P[:, 0] ** 2 + P[:, 1] ** 2))
        j = m * r2
        inertia = ((0.32 * j, 0.0, 0.0), (0.0, 0.32 * j, 0.0), (0.0, 0.0, 0.60 * j))
        inertia_src = f"inertia estimated as m·r²·diag(0.32, 0.32, 0.60), r² = {r2:.4g} m²"
    else:
        inertia = tuple(tuple(float(x) for x in row) for row in inertia)
        inertia_src = "inertia given"
    if rotor_radius is None:
        dmin = min(float(np.linalg.norm(P[a, :2] - P[b, :2]))
                   for a in range(n) for b in range(a + 1, n))
        rotor_radius = 0.4 * dmin
        radius_src = f"rotor radius 0.4 × smallest hub distance = {rotor_radius:.3g} m (assumed)"
    else:
        radius_src = "rotor radius given"
    autostart = params.get("SYS_AUTOSTART")
    if name is None:
        name = f"px4-{autostart}" if autostart is not None else "px4"
        if m_norm:
            name += f"-{MASS_NORMALISED_TAG}"
    notes = [
        f"PX4 CA_ROTOR* parameters ({n} rotors, CT {geo['ct'].tolist()}, KM "
        f"{geo['km'].tolist()}); omega is the normalised equivalent speed sqrt(T_i/mean(CT)), "
        f"omega_max = 1; {calib}",
        "MASS-NORMALISED: mass = 1, forces and torques per unit mass (N/kg)" if m_norm
        else f"mass {m:g} kg given",
        inertia_src,
        radius_src,
        "motor time constants unknown (0)",
    ]
    if np.ptp(km_abs) > 1e-6 * max(float(np.max(km_abs)), 1e-12):
        notes.append(f"|KM| differs between rotors ({km_abs.tolist()}); k_m uses the mean")
    return VehicleParams(
        name=name,
        mass=m,
        inertia=inertia,
        rotor_positions=geo["positions"],
        rotor_spin=tuple(int(np.sign(k)) for k in geo["km"]),
        k_f=k_f,
        k_m=k_m,
        rotor_radius=float(rotor_radius),
        omega_min=0.0,
        omega_max=1.0,
        g=G,
        source="; ".join(notes),
    )


# ----------------------------------------------------------------------
# reading


def _load(path: Path, allow_truncated: bool):
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    size = path.stat().st_size
    if size > MAX_ULOG_BYTES:
        raise LogError(f"{path}: {size:,} bytes is too large for a ULog file "
                       f"(limit {MAX_ULOG_BYTES:,} bytes)")
    data = path.read_bytes()
    if len(data) == 0:
        raise LogError(f"{path}: empty file")
    if len(data) < 16 or data[:7] != ULOG_MAGIC:
        raise LogError(f"{path}: not a ULog file (bad or missing 'ULog' header)")
    scan = scan_ulog(data)
    if scan["status"] == "corrupt":
        where = ("definitions" if scan["data_offset"] is None
                 or scan["offset"] < scan["data_offset"] else "data section")
        raise LogError(
            f"{path}: corrupt ULog file: {scan['reason']} at byte {scan['offset']} of "
            f"{len(data)} ({where})"
        )
    warnings = []
    if scan["status"] == "truncated":
        msg = (f"{path}: truncated ULog file: the last message is incomplete (the file ends "
               f"at byte {len(data)} inside a message that starts at byte {scan['offset']})")
        if not allow_truncated:
            raise LogError(msg + "; pass allow_truncated=True to read the complete part")
        warnings.append(msg + "; read up to the last complete message")
    try:
        import pyulog
    except ImportError as e:  # pragma: no cover - dependency
        raise LogError("reading ULog files needs the 'pyulog' package") from e
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):
            ulog = pyulog.ULog(io.BytesIO(data), message_name_filter_list=_TOPICS)
    except Exception as e:  # pyulog raises many types on corrupt input
        raise LogError(
            f"{path}: corrupt ULog file, the parser failed ({type(e).__name__}: {e})"
        ) from e
    parser_out = out.getvalue().strip()
    if ulog.file_corruption:
        raise LogError(
            f"{path}: corrupt ULog file (the parser detected corrupt data"
            + (f": {parser_out}" if parser_out else "") + ")"
        )
    if parser_out:
        warnings.append(f"pyulog: {parser_out}")
    if scan["n_data"] == 0 or not ulog.data_list:
        raise LogError(f"{path}: the ULog file has no data messages (definitions only)")
    return ulog, scan, warnings


def _esc_map(d: dict, n: int) -> list[int | None]:
    """ESC index for each motor 0..n-1 (None where no ESC reports that motor)."""
    count = int(np.max(d["esc_count"])) if "esc_count" in d else 0
    avail = [j for j in range(max(count, 0)) if f"esc[{j}].esc_rpm" in d]
    mapping: list[int | None] = [None] * n
    used = False
    for j in avail:
        key = f"esc[{j}].actuator_function"
        if key in d:
            f = int(np.max(d[key]))
            if 101 <= f < 101 + n:
                mapping[f - 101] = j
                used = True
    if not used:
        for i in range(n):
            mapping[i] = i if i in avail else None
    return mapping


def _output_map(params: dict, n: int) -> tuple[str | None, list[int]]:
    """(driver prefix, output index for each motor) from ``<prefix>_FUNC{ch}`` params."""
    found: dict[str, dict[int, int]] = {}
    for k, v in params.items():
        m = re.fullmatch(r"([A-Z0-9_]+)_FUNC(\d+)", k)
        if m and v is not None and 101 <= int(v) < 101 + n:
            found.setdefault(m.group(1), {})[int(v) - 101] = int(m.group(2)) - 1
    for prefix in ["PWM_MAIN"] + sorted(found):
        if prefix in found and len(found[prefix]) == n:
            return prefix, [found[prefix][i] for i in range(n)]
    return None, list(range(n))


def _log_errors(read):
    """``read`` with every failure that is not already the package's own error turned into a
    :class:`LogError` naming the file: a damaged log can break pyulog or the topic tables in ways
    (``KeyError``, ``IndexError``, ``struct.error``, ...) that no check above foresees."""

    @functools.wraps(read)
    def wrapper(path, *args, **kwargs):
        try:
            return read(path, *args, **kwargs)
        except AerowrenchError:
            raise
        except MemoryError:
            raise LogError(f"{path}: not enough memory to read this ULog file") from None
        except Exception as e:  # a corrupt log: name the file and what failed
            raise LogError(f"{path}: corrupt or unsupported ULog content ({type(e).__name__}: "
                           f"{str(e)[:200]})") from e

    return wrapper


@_log_errors
def read_ulog(
    path,
    vehicle: VehicleParams | None = None,
    *,
    mass: float | None = None,
    rotor_source: str = "auto",
    allow_missing_position: bool = False,
    allow_truncated: bool = False,
    imu_bias: str = "none",
) -> tuple[MeasurementLog, dict]:
    """Read a PX4 ULog file into a :class:`MeasurementLog` on the IMU clock.

    See the module docstring for frames, the clock, the resampling policy and
    the thrust model.

    Parameters
    ----------
    path : str or Path
    vehicle : VehicleParams, optional
        The vehicle the log will be estimated with; checked against the log
        (rotor count must match; a warning if its speed units do not match
        ``meta["omega_units"]``). It does not change the data read.
    mass : float, optional
        Vehicle mass (kg) for ``px4_info["vehicle"]``; without it that
        vehicle is mass-normalised (mass 1, forces per unit mass).
    rotor_source : {"auto", "esc", "actuator_motors", "actuator_outputs"}
    allow_missing_position : bool
        Read a log without ``vehicle_local_position`` (p_W, v_W NaN; the
        momentum-based estimator cannot run).
    allow_truncated : bool
        Read a truncated file up to its last complete message (warning in meta).
    imu_bias : {"none", "ekf"}
        ``"ekf"`` subtracts PX4's EKF accelerometer and gyro bias estimates
        (``estimator_sensor_bias``, zero-order hold) from the IMU data.

    Returns
    -------
    log : MeasurementLog
    px4_info : dict
        ``params`` (initial parameters), ``changed_params``, ``info``
        (``sys_name``, ``ver_hw``, ...), ``messages`` ((t, text) pairs),
        ``topics`` (samples, rate in Hz, instances), ``vehicle`` (from
        :func:`vehicle_from_px4_params`, or None with ``vehicle_note``),
        ``hover_thrust_px4`` (median of valid ``hover_thrust_estimate``
        samples, or None), ``landed_transitions`` ((t, landed) pairs),
        ``rotor_source``, ``mass_normalised``.

    Raises
    ------
    LogError
        Corrupt, truncated or nearly empty file, or missing topics (the
        message says which estimators can still run).
    """
    path = Path(path)
    if rotor_source not in ("auto", "esc", "actuator_motors", "actuator_outputs"):
        raise ParameterError(
            "rotor_source",
            f"must be 'auto', 'esc', 'actuator_motors' or 'actuator_outputs', got {rotor_source!r}",
        )
    if imu_bias not in ("none", "ekf"):
        raise ParameterError("imu_bias", f"must be 'none' or 'ekf', got {imu_bias!r}")
    ulog, scan, warnings = _load(path, allow_truncated)
    params = dict(ulog.initial_parameters)
    topics: dict[str, dict] = {}
    instances: dict[str, int] = {}
    for ds in ulog.data_list:
        instances[ds.name] = instances.get(ds.name, 0) + 1
        if ds.multi_id == 0:
            topics[ds.name] = ds.data
    for name, k in instances.items():
        if k > 1 and name in ("sensor_combined", "vehicle_attitude", "vehicle_local_position",
                              "esc_status", "actuator_outputs"):
            warnings.append(f"{name}: {k} instances logged, instance 0 used")

    # --- IMU and the clock ------------------------------------------------
    if "sensor_combined" not in topics:
        err = LogError(
            f"{path}: topic sensor_combined (IMU) is not in the log: no estimator can run"
        )
        err.missing, err.runnable = ["sensor_combined"], ()
        raise err
    sc = topics["sensor_combined"]
    _need_fields(sc, "sensor_combined",
                 [f"gyro_rad[{i}]" for i in range(3)] + [f"accelerometer_m_s2[{i}]" for i in range(3)])
    imu_cols = {f"g{i}": sc[f"gyro_rad[{i}]"].astype(float) for i in range(3)}
    imu_cols.update({f"a{i}": sc[f"accelerometer_m_s2[{i}]"].astype(float) for i in range(3)})
    if "accelerometer_timestamp_relative" in sc:
        imu_cols["arel"] = sc["accelerometer_timestamp_relative"].astype(np.int64)
    ts_imu, imu_cols = _clean(sc["timestamp"].astype(np.int64), imu_cols, "sensor_combined",
                              warnings)
    if len(ts_imu) < _MIN_IMU_SAMPLES or (ts_imu[-1] - ts_imu[0]) * 1e-6 < _MIN_IMU_SPAN_S:
        span = (ts_imu[-1] - ts_imu[0]) * 1e-6 if len(ts_imu) else 0.0
        raise LogError(
            f"{path}: the log has almost no data: {len(ts_imu)} IMU samples over {span:.3g} s "
            f"(need >= {_MIN_IMU_SAMPLES} samples and {_MIN_IMU_SPAN_S} s)"
        )
    t0 = int(ts_imu[0])

    def rel(ts):  # µs since t0 as float (exact for integers)
        return (np.asarray(ts, dtype=np.int64) - t0).astype(float)

    tu = rel(ts_imu)
    gyro = np.stack([imu_cols[f"g{i}"] for i in range(3)], axis=1)
    acc = np.stack([imu_cols[f"a{i}"] for i in range(3)], axis=1)
    resampling = {"acc_B": "native (sensor_combined.timestamp is the clock)",
                  "gyro_B": "native (sensor_combined.timestamp is the clock)"}
    if "arel" in imu_cols:
        ar = imu_cols["arel"]
        valid = ar != _REL_TS_INVALID
        if np.any(ar[valid] != 0):
            ta = tu + np.where(valid, ar, 0).astype(float)
            o = np.argsort(ta, kind="stable")
            acc = interp_linear(ta[o], acc[o], tu)
            resampling["acc_B"] = ("linear from timestamp + accelerometer_timestamp_relative "
                                   "to the gyro timestamps")
    bad = ~np.all(np.isfinite(acc), axis=1) | ~np.all(np.isfinite(gyro), axis=1)
    if bad.any():
        if bad.mean() > 0.01:
            raise LogError(
                f"{path}: sensor_combined has non-finite values in {int(bad.sum())} of "
                f"{len(bad)} samples (corrupt?)"
            )
        warnings.append(f"sensor_combined: dropped {int(bad.sum())} sample(s) with NaN/inf")
    time_fields = {"sensor_combined": "timestamp"}
    topic_info = {
        name: {"samples": int(len(d["timestamp"])), "instances": instances.get(name, 1),
               "rate_hz": round(_rate(np.sort(d["timestamp"].astype(np.int64))), 3)}
        for name, d in topics.items()
    }

    # --- availability -------------------------------------------------------
    n_param = int(_param(params, "CA_ROTOR_COUNT", 0) or 0)
    am = topics.get("actuator_motors")
    ao = topics.get("actuator_outputs")
    esc = topics.get("esc_status")
    n = n_param
    if n <= 0:
        if am is not None:
            n = sum(1 for i in range(16) if f"control[{i}]" in am
                    and np.any(np.isfinite(am[f"control[{i}]"])))
        elif esc is not None and "esc_count" in esc:
            n = int(np.max(esc["esc_count"]))
        if n > 0:
            warnings.append(f"CA_ROTOR_COUNT not in the parameters; {n} rotors assumed from data")
    esc_map = _esc_map(esc, n) if (esc is not None and n > 0) else []
    esc_ok = bool(esc_map) and all(j is not None for j in esc_map) and any(
        np.any(esc[f"esc[{j}].esc_rpm"] != 0) for j in esc_map)
    am_ok = am is not None and n > 0 and all(f"control[{i}]" in am for i in range(n))
    ao_ok = ao is not None and n > 0
    esc_rate = _rate(np.sort(esc["timestamp"].astype(np.int64))) if esc is not None else 0.0
    have = {
        "imu": True,
        "attitude": "vehicle_attitude" in topics,
        "rotors": esc_ok or am_ok or ao_ok,
        "velocity": "vehicle_local_position" in topics,
    }
    needs = {"momentum": ("imu", "attitude", "rotors", "velocity"),
             "acceleration": ("imu", "attitude", "rotors"),
             "hybrid": ("imu", "attitude", "rotors")}
    runnable = tuple(e for e in ESTIMATORS if all(have[x] for x in needs[e]))
    missing = []
    if not have["attitude"]:
        missing.append("vehicle_attitude (attitude)")
    if not have["rotors"]:
        missing.append("esc_status rpm / actuator_motors / actuator_outputs (rotor speeds or "
                       "motor commands: no rotor model)")
    if not have["velocity"]:
        missing.append("vehicle_local_position (position/velocity)")
    if missing and (not runnable or not allow_missing_position):
        if runnable:
            tail = (f"the momentum-based estimator needs the velocity and cannot run; "
                    f"{' and '.join(runnable)} can (read with allow_missing_position=True)")
        else:
            tail = "no estimator can run"
        err = LogError(f"{path}: missing topic(s) {'; '.join(missing)}: {tail}")
        err.missing = [m.split(" ")[0] for m in missing]
        err.runnable = runnable
        raise err
    if missing:
        warnings.append(f"missing {'; '.join(missing)}: p_W and v_W are NaN; "
                        "the momentum-based estimator cannot run")

    # --- rotor source -------------------------------------------------------
    if rotor_source == "auto":
        if esc_ok and esc_rate >= MIN_ESC_RATE_HZ:
            src = "esc"
            reason = f"esc_status rpm logged at {esc_rate:.3g} Hz (>= {MIN_ESC_RATE_HZ:g} Hz)"
        elif am_ok:
            src = "actuator_motors"
            reason = (f"actuator_motors ({topic_info['actuator_motors']['rate_hz']:.3g} Hz) "
                      "through PX4's thrust model")
        elif ao_ok:
            src = "actuator_outputs"
            reason = (f"actuator_outputs ({topic_info['actuator_outputs']['rate_hz']:.3g} Hz) "
                      "through PX4's thrust model (no actuator_motors)")
        else:
            src = "esc"
            reason = f"only esc_status rpm is logged, at {esc_rate:.3g} Hz"
            warnings.append(f"rotor speeds from ESC telemetry at only {esc_rate:.3g} Hz "
                            "(zero-order hold)")
        if src != "esc" and esc_ok:
            reason += (f"; esc_status rpm is logged at only {esc_rate:.3g} Hz "
                       f"(< {MIN_ESC_RATE_HZ:g} Hz, too slow to follow the rotor dynamics): "
                       "kept as px4_esc_omega_*")
        elif src != "esc" and esc is not None:
            reason += "; esc_status has no rpm"
    else:
        src = rotor_source
        reason = "requested"
        ok = {"esc": esc_ok, "actuator_motors": am_ok, "actuator_outputs": ao_ok}[src]
        if not ok:
            raise LogError(f"{path}: rotor_source={src!r} requested but the log has no usable "
                           f"{'esc_status rpm' if src == 'esc' else src}")

    # --- trimming window ----------------------------------------------------
    lin_spans = []
    start_only = []
    att = topics.get("vehicle_attitude")
    if att is not None:
        _need_fields(att, "vehicle_attitude", [f"q[{i}]" for i in range(4)])
        ts_att, fld = _times(att)
        time_fields["vehicle_attitude"] = fld
        ts_att, att_c = _clean(ts_att, {"q": np.stack([att[f"q[{i}]"] for i in range(4)],
                                                      axis=1).astype(float)},
                               "vehicle_attitude", warnings)
        qn = np.linalg.norm(att_c["q"], axis=1)
        okq = np.isfinite(qn) & (np.abs(qn - 1.0) < 0.01)
        if okq.mean() < 0.99:
            raise LogError(f"{path}: vehicle_attitude.q is not a unit quaternion in "
                           f"{int((~okq).sum())} of {len(qn)} samples (corrupt?)")
        if not okq.all():
            warnings.append(f"vehicle_attitude: dropped {int((~okq).sum())} non-unit quaternion(s)")
            ts_att, att_c = ts_att[okq], {"q": att_c["q"][okq]}
        lin_spans.append((ts_att[0], ts_att[-1], "vehicle_attitude"))
    lpos = topics.get("vehicle_local_position")
    if lpos is not None:
        _need_fields(lpos, "vehicle_local_position", ["x", "y", "z", "vx", "vy", "vz"])
        ts_lp, fld = _times(lpos)
        time_fields["vehicle_local_position"] = fld
        cols = {"p": np.stack([lpos[k] for k in ("x", "y", "z")], axis=1).astype(float),
                "v": np.stack([lpos[k] for k in ("vx", "vy", "vz")], axis=1).astype(float)}
        for k in ("xy_valid", "z_valid", "v_xy_valid", "v_z_valid"):
            if k in lpos:
                cols[k] = lpos[k].astype(float)
        ts_lp, lp_c = _clean(ts_lp, cols, "vehicle_local_position", warnings)
        lin_spans.append((ts_lp[0], ts_lp[-1], "vehicle_local_position"))

    if src == "esc":
        ts_esc, _ = _times(esc, prefer_sample=False)
        time_fields["esc_status"] = "timestamp"
        ecols = {f"rpm{i}": esc[f"esc[{j}].esc_rpm"].astype(float) for i, j in enumerate(esc_map)}
        ts_esc, e_c = _clean(ts_esc, ecols, "esc_status", warnings)
        start_only.append((ts_esc[0], "esc_status"))
    else:
        topic = am if src == "actuator_motors" else ao
        ts_cmd, fld = _times(topic)
        time_fields[src] = fld
        if src == "actuator_motors":
            u = np.stack([am[f"control[{i}]"] for i in range(n)], axis=1).astype(float)
            rev = int(np.max(am["reversible_flags"])) if "reversible_flags" in am else 0
            rev |= int(_param(params, "CA_R_REV", 0) or 0)
            if rev & ((1 << n) - 1):
                warnings.append("reversible motors configured: negative thrust clipped to 0")
            n_nan = int(np.sum(~np.isfinite(u)))
            if n_nan:
                warnings.append(f"actuator_motors: {n_nan} NaN command(s) (motor stopped) "
                                "taken as 0")
            rel_thrust = np.clip(np.nan_to_num(u, nan=0.0), 0.0, 1.0)
            model = "relative thrust u_i = actuator_motors.control[i]; T_i = CT_i·u_i"
        else:
            prefix, chan = _output_map(params, n)
            if prefix is None:
                warnings.append("no <driver>_FUNC{ch} parameters map outputs to motors: "
                                "output[i] taken as motor i")
                prefix = "PWM_MAIN"
            miss = [c for c in chan if f"output[{c}]" not in ao]
            if miss:
                raise LogError(f"{path}: actuator_outputs lacks output[{miss[0]}] for a motor")
            pwm = np.stack([ao[f"output[{c}]"] for c in chan], axis=1).astype(float)
            lo = np.array([float(_param(params, f"{prefix}_MIN{c + 1}",
                                        _param(params, "PWM_MAIN_MIN", 1000.0))) for c in chan])
            hi = np.array([float(_param(params, f"{prefix}_MAX{c + 1}",
                                        _param(params, "PWM_MAIN_MAX", 2000.0))) for c in chan])
            fac = float(_param(params, "THR_MDL_FAC", 0.0))
            s = np.clip((np.nan_to_num(pwm, nan=0.0) - lo) / (hi - lo), 0.0, 1.0)
            rel_thrust = relative_thrust(s, ActuatorModel.px4(min(max(fac, 0.0), 1.0)).curve)
            model = (f"s = (output - MIN)/(MAX - MIN) with {prefix} MIN {lo.tolist()}, MAX "
                     f"{hi.tolist()} µs on channels {[c + 1 for c in chan]}; relative thrust "
                     f"= {fac:g}·s² + {1 - fac:g}·s (THR_MDL_FAC); T_i = CT_i·rel_i")
            if not prefix.startswith("PWM"):
                warnings.append(f"actuator_outputs mapped with {prefix}_* parameters; "
                                "check the output range")
        ts_cmd, c_c = _clean(ts_cmd, {"u": rel_thrust}, src, warnings)
        lin_spans.append((ts_cmd[0], ts_cmd[-1], src))

    lo_us = max([s[0] for s in lin_spans] + [s[0] for s in start_only] + [ts_imu[0]])
    hi_us = min([s[1] for s in lin_spans] + [ts_imu[-1]])
    keep = (ts_imu >= lo_us) & (ts_imu <= hi_us) & ~bad
    if keep.sum() < _MIN_IMU_SAMPLES:
        raise LogError(
            f"{path}: only {int(keep.sum())} IMU samples lie where all required topics have "
            f"data ({', '.join(s[2] for s in lin_spans)}): the log has almost no usable data"
        )
    trimmed = {"t_first": float(rel(ts_imu[keep][0]) * 1e-6),
               "t_last": float(rel(ts_imu[keep][-1]) * 1e-6),
               "dropped_start": int(np.sum(ts_imu < lo_us)),
               "dropped_end": int(np.sum(ts_imu > hi_us)),
               "limited_by": [s[2] for s in lin_spans] + [s[1] for s in start_only]}
    ts_k = ts_imu[keep]
    tk = rel(ts_k)
    N = len(tk)
    acc, gyro = acc[keep], gyro[keep]
    if len(ts_k) > 2:
        dts = np.diff(ts_k)
        med = float(np.median(dts))
        if not MIN_MEDIAN_DT_S * (1 - 1e-9) <= med * 1e-6 <= MAX_MEDIAN_DT_S * (1 + 1e-9):
            raise LogError(f"{path}: sensor_combined has a median sample period of {med * 1e-6:.3g} s; "
                           f"an IMU samples every {MIN_MEDIAN_DT_S:g} to {MAX_MEDIAN_DT_S:g} s "
                           "(damaged timestamps?)")
        gaps = np.flatnonzero(dts > 5 * med)
        if len(gaps):
            warnings.append(
                f"sensor_combined: {len(gaps)} gap(s) longer than 5 samples, the longest "
                f"{dts.max() * 1e-6:.3g} s at t = {tk[gaps[0]] * 1e-6:.3f} s"
            )

    # --- resample ------------------------------------------------------------
    if att is not None:
        q = slerp(rel(ts_att), att_c["q"], tk)
        resampling["q_WB"] = "slerp (sign made continuous), vehicle_attitude." + \
            time_fields["vehicle_attitude"]
    else:  # pragma: no cover - attitude is required above
        q = np.tile([1.0, 0.0, 0.0, 0.0], (N, 1))
    if lpos is not None:
        p_W = interp_linear(rel(ts_lp), lp_c["p"], tk)
        v_W = interp_linear(rel(ts_lp), lp_c["v"], tk)
        resampling["p_W"] = resampling["v_W"] = (
            "linear, vehicle_local_position." + time_fields["vehicle_local_position"])
    else:
        p_W = np.full((N, 3), np.nan)
        v_W = np.full((N, 3), np.nan)
        resampling["p_W"] = resampling["v_W"] = "absent (NaN)"

    geo = None
    try:
        geo = _rotor_geometry(params)
    except ParameterError as e:
        warnings.append(f"no PX4 rotor geometry: {e}")
    if src == "esc":
        rpm = hold_previous(rel(ts_esc), np.stack([e_c[f"rpm{i}"] for i in range(n)], axis=1),
                            tk)
        omega = np.abs(rpm) * (2.0 * math.pi / 60.0)
        omega_units = "rad/s"
        resampling["omega"] = "zero-order hold, esc_status.timestamp"
        thrust_model = "omega_i = |esc[j].esc_rpm|·2π/60 (rad/s)"
    else:
        u_k = np.clip(interp_linear(rel(ts_cmd), c_c["u"], tk), 0.0, 1.0)
        ct = geo["ct"] if (geo is not None and geo["n"] == n) else np.ones(n)
        act_model = ActuatorModel(kind="motor_cmd", trim=tuple(ct / float(np.mean(ct))))
        actuators = {"motor_cmd": u_k}
        omega = equivalent_omega(tk, actuators, act_model, 1.0, n)
        omega_units = "normalised"
        resampling["omega"] = (f"linear interpolation of the relative thrust, {src}."
                               f"{time_fields[src]}, then omega = sqrt(CT_i/mean(CT)·rel)")
        thrust_model = model + "; omega_i = sqrt(T_i/mean(CT)) (normalised equivalent speed)"

    power = None
    series: dict[str, np.ndarray] = {}
    if esc is not None and esc_map and all(j is not None for j in esc_map):
        ts_e, _ = _times(esc, prefer_sample=False)
        cols = {}
        for i, j in enumerate(esc_map):
            cols[f"rpm{i}"] = esc[f"esc[{j}].esc_rpm"].astype(float)
            if f"esc[{j}].esc_voltage" in esc and f"esc[{j}].esc_current" in esc:
                cols[f"p{i}"] = (esc[f"esc[{j}].esc_voltage"].astype(float)
                                 * esc[f"esc[{j}].esc_current"].astype(float))
        ts_e, ec = _clean(ts_e, cols, "esc_status", warnings)
        if all(f"p{i}" in ec for i in range(n)) and any(np.any(ec[f"p{i}"] != 0)
                                                         for i in range(n)):
            power = hold_previous(rel(ts_e), np.stack([ec[f"p{i}"] for i in range(n)], axis=1),
                                  tk)
            power[~np.isfinite(power)] = np.nan
            resampling["power"] = "zero-order hold, esc_status esc_voltage·esc_current"
        if esc_ok and src != "esc":
            for i in range(n):
                series[f"px4_esc_omega_{i}"] = np.abs(hold_previous(rel(ts_e), ec[f"rpm{i}"], tk)
                                                      ) * (2.0 * math.pi / 60.0)
            resampling["px4_esc_omega_*"] = "zero-order hold, esc_status.timestamp (rad/s)"

    if imu_bias == "ekf":
        eb = topics.get("estimator_sensor_bias")
        if eb is None:
            warnings.append("imu_bias='ekf' but estimator_sensor_bias is not logged: no correction")
        else:
            ts_b, _ = _times(eb)
            cols = {f"a{i}": eb[f"accel_bias[{i}]"].astype(float) for i in range(3)}
            cols.update({f"g{i}": eb[f"gyro_bias[{i}]"].astype(float) for i in range(3)})
            ts_b, bc = _clean(ts_b, cols, "estimator_sensor_bias", warnings)
            ab = np.nan_to_num(hold_previous(rel(ts_b), np.stack([bc[f"a{i}"] for i in range(3)],
                                                                  axis=1), tk, fill=0.0))
            gb = np.nan_to_num(hold_previous(rel(ts_b), np.stack([bc[f"g{i}"] for i in range(3)],
                                                                  axis=1), tk, fill=0.0))
            acc = acc - ab
            gyro = gyro - gb
            resampling["imu_bias"] = "EKF biases subtracted, zero-order hold"

    # --- comparison series ------------------------------------------------------
    landed_transitions = []
    ld = topics.get("vehicle_land_detected")
    if ld is not None:
        ts_l, fld = _times(ld, prefer_sample=False)
        cols = {k: ld[k].astype(float) for k in ("landed", "maybe_landed", "ground_contact")
                if k in ld}
        ts_l, lc = _clean(ts_l, cols, "vehicle_land_detected", warnings)
        for k, v in lc.items():
            series[f"px4_{k}"] = hold_previous(rel(ts_l), v, tk)
        if "landed" in lc:
            ch = np.flatnonzero(np.diff(lc["landed"]) != 0) + 1
            landed_transitions = [(float(rel(ts_l[i]) * 1e-6), bool(lc["landed"][i])) for i in ch]
        resampling["px4_landed"] = "zero-order hold, vehicle_land_detected.timestamp"
    arm = topics.get("actuator_armed")
    if arm is not None and "armed" in arm:
        ts_a, ac = _clean(arm["timestamp"].astype(np.int64), {"armed": arm["armed"].astype(float)},
                          "actuator_armed", warnings)
        series["px4_armed"] = hold_previous(rel(ts_a), ac["armed"], tk)
    hte = topics.get("hover_thrust_estimate")
    hover_px4 = None
    if hte is not None and "hover_thrust" in hte:
        ts_h, fld = _times(hte)
        cols = {"h": hte["hover_thrust"].astype(float)}
        cols["valid"] = hte["valid"].astype(float) if "valid" in hte else np.ones(len(ts_h))
        ts_h, hc = _clean(ts_h, cols, "hover_thrust_estimate", warnings)
        series["px4_hover_thrust"] = hold_previous(rel(ts_h), hc["h"], tk)
        series["px4_hover_thrust_valid"] = np.nan_to_num(
            hold_previous(rel(ts_h), hc["valid"], tk, fill=0.0))
        good = (hc["valid"] > 0.5) & np.isfinite(hc["h"])
        if good.any():
            hover_px4 = float(np.median(hc["h"][good]))
        resampling["px4_hover_thrust"] = f"zero-order hold, hover_thrust_estimate.{fld}"
    tsp = topics.get("vehicle_thrust_setpoint")
    if tsp is not None and all(f"xyz[{i}]" in tsp for i in range(3)):
        ts_t, fld = _times(tsp)
        ts_t, tc = _clean(ts_t, {"xyz": np.stack([tsp[f"xyz[{i}]"] for i in range(3)],
                                                 axis=1).astype(float)},
                          "vehicle_thrust_setpoint", warnings)
        y = interp_linear(rel(ts_t), tc["xyz"], tk)
        outside = (tk < rel(ts_t[0])) | (tk > rel(ts_t[-1]))
        y[outside] = np.nan
        for j, c in enumerate("xyz"):
            series[f"px4_thrust_sp_{c}"] = y[:, j]
        resampling["px4_thrust_sp_*"] = f"linear, vehicle_thrust_setpoint.{fld}, NaN outside"
    if lpos is not None:
        if "xy_valid" in lp_c and "z_valid" in lp_c:
            series["px4_p_valid"] = hold_previous(rel(ts_lp), lp_c["xy_valid"] * lp_c["z_valid"],
                                                  tk, fill=0.0)
        if "v_xy_valid" in lp_c and "v_z_valid" in lp_c:
            series["px4_v_valid"] = hold_previous(rel(ts_lp),
                                                  lp_c["v_xy_valid"] * lp_c["v_z_valid"], tk,
                                                  fill=0.0)
            if np.any(series["px4_v_valid"] < 0.5):
                warnings.append(
                    "vehicle_local_position velocity is flagged invalid in "
                    f"{float(np.mean(series['px4_v_valid'] < 0.5)) * 100:.1f} % of the samples "
                    "(series px4_v_valid)")

    # --- vehicle -------------------------------------------------------------
    vehicle_px4 = None
    vehicle_note = ""
    h_for_kf = hover_px4
    if src == "esc":
        vehicle_note = ("rotor speeds are ESC rpm in rad/s; PX4's parameters give no k_f in "
                        "N/(rad/s)²: use identify()")
    else:
        try:
            vehicle_px4 = vehicle_from_px4_params(
                params, mass=mass, hover_thrust=h_for_kf,
                hover_thrust_source="median of the logged hover_thrust_estimate")
            vehicle_note = ("k_f from the logged hover_thrust_estimate" if h_for_kf is not None
                            else "k_f from MPC_THR_HOVER" if "MPC_THR_HOVER" in params
                            else "k_f uncalibrated (mean CT)")
        except ParameterError as e:
            vehicle_note = f"no vehicle from the PX4 parameters: {e}"
            warnings.append(vehicle_note)
    mass_normalised = mass is None
    if vehicle is not None:
        if vehicle.n_rotors != n:
            raise LogError(f"{path}: the log has {n} rotors, vehicle {vehicle.name!r} has "
                           f"{vehicle.n_rotors}")
        if omega_units == "normalised" and vehicle.omega_max > 10.0:
            warnings.append(
                f"vehicle {vehicle.name!r} has omega_max = {vehicle.omega_max:g} rad/s but this "
                "log's omega is the normalised equivalent speed (0..1): use the PX4 vehicle "
                "(px4_info['vehicle']) or an identified vehicle file")
        if omega_units == "rad/s" and vehicle.omega_max <= 10.0:
            warnings.append(f"vehicle {vehicle.name!r} has omega_max = {vehicle.omega_max:g} "
                            "(normalised units?) but this log's omega is in rad/s")
        mass_normalised = MASS_NORMALISED_TAG in vehicle.name

    info = {k: (v if isinstance(v, str | int | float) else str(v))
            for k, v in ulog.msg_info_dict.items()}
    messages = [(round((int(m.timestamp) - t0) * 1e-6, 6), m.message)
                for m in ulog.logged_messages]
    meta = {
        "source": str(path),
        "format": "ulog",
        "px4": {k: info.get(k) for k in ("sys_name", "ver_hw", "ver_sw", "ver_sw_release")
                if k in info},
        "clock": ("IMU: sensor_combined.timestamp; t = (timestamp - first IMU timestamp)/1e6 s"),
        "t0_us": t0,
        "time_fields": time_fields,
        "resampling": resampling,
        "trimmed": trimmed,
        "rotor_source": src,
        "rotor_source_reason": reason,
        "thrust_model": thrust_model,
        **({"actuator_model": act_model.to_dict()} if src != "esc" else {}),
        "omega_units": omega_units,
        "mass_normalised": mass_normalised,
        "has_position": lpos is not None,
        "has_velocity": lpos is not None,
        "runnable_estimators": list(runnable),
        "imu_bias": imu_bias,
        "file_scan": scan["status"],
        "topic_rates_hz": {k: v["rate_hz"] for k, v in topic_info.items()},
        "warnings": warnings,
    }
    log = MeasurementLog(tk * 1e-6, acc, gyro, omega, p_W, v_W, q, power, series, meta,
                         actuators if src != "esc" else {})
    px4_info = {
        "params": params,
        "changed_params": list(ulog.changed_parameters),
        "info": info,
        "messages": messages,
        "topics": topic_info,
        "vehicle": vehicle_px4,
        "vehicle_note": vehicle_note,
        "hover_thrust_px4": hover_px4,
        "landed_transitions": landed_transitions,
        "rotor_source": src,
        "mass_normalised": mass_normalised,
        "dropouts": [(round((int(d.timestamp) - t0) * 1e-6, 6), d.duration * 1e-3)
                     for d in ulog.dropouts],
    }
    return log, px4_info
