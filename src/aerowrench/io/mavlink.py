"""MAVLink streams in, :class:`~aerowrench.sensors.Measurement` samples out; PX4 ULogs replayed as MAVLink.

Conventions (SPEC §1): SI units, world NED, body FRD, quaternion ``(w, x, y, z)`` body to world.
PX4 and ArduPilot stream in the same frames (``HIGHRES_IMU`` specific force and rates in body FRD,
``ATTITUDE_QUATERNION`` q1..q4 = w, x, y, z body to NED, ``LOCAL_POSITION_NED`` in NED), so no
frame conversion happens here.

Assembling samples
------------------
:class:`MeasurementAssembler` is fed decoded MAVLink messages (pymavlink message objects: anything
with ``get_type()`` and the message's fields as attributes) one at a time. It keeps the latest
message of each stream and, **on each IMU sample** (the IMU is the clock, as in the ULog reader),
returns a :class:`Sample`: the :class:`Measurement`, its vehicle timestamp and a per-sample
:class:`SampleStatus`. Every time is the message's own timestamp on the autopilot's boot clock,
never the arrival time; the two messages without a timestamp (``ESC_TELEMETRY_*``,
``BATTERY_STATUS``) are stamped with the latest IMU time seen.

=========================  ==================================  ====================================
signal                     MAVLink message                     use
=========================  ==================================  ====================================
acc_B, gyro_B, clock       ``HIGHRES_IMU`` (``time_usec``);    native; ``SCALED_IMU`` (mG, mrad/s,
                           else ``SCALED_IMU``                 ``time_boot_ms``) only while no
                                                               ``HIGHRES_IMU`` has been seen
q_WB                       ``ATTITUDE_QUATERNION``             latest, normalised, propagated to the
                                                               IMU time with the gyro
                                                               (``attitude="gyro"``, default) or
                                                               held (``"hold"``)
p_W, v_W                   ``LOCAL_POSITION_NED``              latest (``position="hold"``) or
                                                               ``p + v·age`` (``"velocity"``)
omega (rotor_source        ``ACTUATOR_OUTPUT_STATUS``, else    PX4's thrust model, as the ULog
"actuators")               ``SERVO_OUTPUT_RAW`` (µs)           reader does for ``actuator_outputs``
                                                               (:class:`ActuatorModel`): the
                                                               normalised equivalent speed
                                                               ``sqrt(T_i/k_f)``
omega (rotor_source        ``ESC_TELEMETRY_1_TO_4`` / ``5_TO_  ``|rpm|·2π/60`` rad/s (a vehicle with
"esc")                     8`` (ardupilotmega), ``ESC_STATUS`` k_f in N/(rad/s)²)
power                      ESC voltage × current               per motor, W, once a non-zero current
                                                               has been seen and while fresh
battery voltage            ``BATTERY_STATUS``                  ``Sample.battery_v`` (not an
                                                               estimator input)
thrust-model parameters    ``PARAM_VALUE``                     ``CA_ROTOR*``, ``THR_MDL_FAC``,
                                                               ``<driver>_FUNC/MIN/MAX``, ...
=========================  ==================================  ====================================

Robustness: nothing raises on bad data, each case has a counter and a status:

- until every required stream (and the thrust-model parameters) has been seen, nothing is emitted
  and :attr:`MeasurementAssembler.status` says ``waiting for ATTITUDE_QUATERNION, ...``;
- a stream older than its limit (:data:`DEFAULT_STALE_S`: 0.2 s for attitude, position and
  actuator outputs) at an IMU sample makes the sample ``stale`` (still emitted, ``ok`` False);
  each stale period is counted;
- an IMU timestamp equal to the previous one (duplicate) or behind it by at most 1 s
  (out of order) is dropped and counted; the same for the other streams per stream;
- a timestamp that jumps back by more than :data:`REBOOT_JUMP_S` (1 s) is a **reboot**: the stream
  state is cleared, the event is ``reboot`` and the assembler waits for every stream again; the
  record clock ``t`` keeps increasing (the new boot starts :data:`REBOOT_GAP_S` after the last
  sample);
- a forward jump of the IMU clock by more than ``gap_s`` marks the sample ``gap``;
- an IMU message with a NaN/inf field gives a sample flagged ``nan:HIGHRES_IMU`` with
  ``usable`` False (never fed to an estimator); another stream's message with a non-finite field
  is rejected (counted) and the stream keeps its previous value, going stale if it persists;
- unknown message types are ignored (counted by type); messages from a system/component other
  than the one the assembler locked onto (the first that sent a stream message) are ignored.

Replay
------
:func:`ulog_to_mavlink` turns a PX4 ULog into the time-ordered MAVLink messages PX4 would stream
(``sensor_combined`` → ``HIGHRES_IMU``, ``vehicle_attitude`` → ``ATTITUDE_QUATERNION``,
``vehicle_local_position`` → ``LOCAL_POSITION_NED``, ``actuator_outputs`` →
``ACTUATOR_OUTPUT_STATUS``, ``esc_status`` → ``ESC_TELEMETRY_1_TO_4``, ``battery_status`` →
``BATTERY_STATUS``, a ``HEARTBEAT`` each second), preceded by ``PARAM_VALUE`` messages for the
parameters the thrust model needs, so a receiver can build the vehicle from the stream.
:func:`replay` sends them over a pymavlink connection paced by their timestamps.

MAVLink 2 and the ``ardupilotmega`` dialect (a superset of ``common``) are used: several of these
messages have ids above 255, and ``ESC_TELEMETRY_1_TO_4`` is not in ``common``. Every other message
used is a ``common`` message. :func:`connect` sets ``MAVLINK20=1`` in the environment before
pymavlink selects its dialect module (pymavlink reads it there).
"""

from __future__ import annotations

import math
import os
import re
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import LogError, ParameterError
from ..sensors import Measurement

__all__ = [
    "ActuatorModel",
    "MeasurementAssembler",
    "Sample",
    "SampleStatus",
    "ReplayStream",
    "ReplaySummary",
    "FAST_RATE",
    "ulog_to_mavlink",
    "replay",
    "connect",
    "enlarge_receive_buffer",
    "decode_param_value",
    "px4_param_names",
    "DEFAULT_STALE_S",
    "REBOOT_JUMP_S",
    "REBOOT_GAP_S",
    "DIALECT",
]

#: pymavlink dialect used for encoding and decoding (a superset of ``common``).
DIALECT = "ardupilotmega"
#: Age (s) beyond which a stream counts as stale at an IMU sample.
DEFAULT_STALE_S = {
    "ATTITUDE_QUATERNION": 0.2,
    "LOCAL_POSITION_NED": 0.2,
    "actuators": 0.2,
    "esc": 0.5,
    "battery": 5.0,
}
#: A timestamp jumping back by more than this (s) is a reboot of the vehicle.
REBOOT_JUMP_S = 1.0
#: After a reboot the record clock ``t`` resumes this long (s) after the last sample.
REBOOT_GAP_S = 1.0

_G0 = 9.80665  # SCALED_IMU mG -> m/s² (MAVLink's definition of 1 g)
_ACT = "actuators"
_ESC = "esc"
_BAT = "battery"
_ATT = "ATTITUDE_QUATERNION"
_POS = "LOCAL_POSITION_NED"
_STREAM_TYPES = frozenset({
    "HIGHRES_IMU", "SCALED_IMU", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED",
    "ACTUATOR_OUTPUT_STATUS", "SERVO_OUTPUT_RAW", "ESC_STATUS", "BATTERY_STATUS", "PARAM_VALUE",
    *(f"ESC_TELEMETRY_{a}_TO_{a + 3}" for a in range(1, 30, 4)),
})
_KNOWN_OTHER = frozenset({"HEARTBEAT", "BAD_DATA", "DEBUG_VECT", "NAMED_VALUE_FLOAT"})
_UINT32 = 1 << 32


# ----------------------------------------------------------------------
# pymavlink access


def _mavutil():
    try:
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil
    except ImportError as e:  # pragma: no cover - optional dependency
        raise ParameterError("mavlink", "MAVLink needs the 'pymavlink' package "
                                        "(pip install 'aerowrench[live]')") from e
    return mavutil


def _dialect():
    """The MAVLink 2 ``ardupilotmega`` dialect module (message classes, constants)."""
    _mavutil()
    from pymavlink.dialects.v20 import ardupilotmega

    return ardupilotmega


def connect(url: str, *, source_system: int = 1, source_component: int = 191, **kwargs):
    """A pymavlink connection speaking MAVLink 2 with the :data:`DIALECT` messages.

    ``url`` is any pymavlink device string: ``udpin:0.0.0.0:14550`` (listen),
    ``udpout:192.168.1.10:14550`` (send to), ``tcp:host:5760``, ``/dev/ttyACM0`` (serial; with
    ``baud=57600`` in ``kwargs``), ...

    Raises
    ------
    ParameterError
        The URL cannot be opened (the message says why).
    """
    mavutil = _mavutil()
    if not isinstance(url, str) or not url.strip():
        raise ParameterError("mavlink", f"a MAVLink URL is needed (e.g. udpin:0.0.0.0:14550), got {url!r}")
    try:
        conn = mavutil.mavlink_connection(url, source_system=int(source_system),
                                          source_component=int(source_component), dialect=DIALECT,
                                          **kwargs)
    except ImportError as e:  # e.g. a serial link without pyserial
        raise ParameterError("mavlink", f"cannot open {url!r}: {e} (serial links need 'pyserial')") from e
    except (OSError, ValueError, IndexError) as e:
        raise ParameterError("mavlink", f"cannot open {url!r}: {e}") from e
    if getattr(conn, "mav", None) is None:  # pragma: no cover - pymavlink returned a stub
        raise ParameterError("mavlink", f"cannot open {url!r}")
    # MAVLink 2 out: messages with ids > 255 (ACTUATOR_OUTPUT_STATUS) need it.
    if hasattr(conn, "WIRE_PROTOCOL_VERSION"):
        conn.WIRE_PROTOCOL_VERSION = "2.0"
    enlarge_receive_buffer(conn)
    return conn


def enlarge_receive_buffer(conn, size: int = 4 << 20) -> int | None:
    """Ask for a ``size``-byte socket receive buffer (UDP/TCP; the OS may cap it). Returns the size
    granted, None for links without a socket.

    A 250 Hz stream is some 300 datagrams/s; the default Linux buffer (~200 KB) holds about 200
    of them, too few to ride out a pause of the receiver (building the observer, a slow disk).
    """
    import socket

    sock = getattr(conn, "port", None)
    if not isinstance(sock, socket.socket):
        return None
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, int(size))
        return int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))
    except OSError:  # pragma: no cover - not permitted: keep the default
        return None


# ----------------------------------------------------------------------
# parameters


_INT_TYPES = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}
_REAL32 = 9
_INT32 = 6


def decode_param_value(value: float, param_type: int):
    """The value of a ``PARAM_VALUE``: float for REAL32, int for the integer types.

    PX4 encodes integers bytewise in the float field; ArduPilot casts them. A non-zero integral
    float is taken as a cast value, anything else as bytewise (the two agree on 0).
    """
    v = float(value)
    fmt = _INT_TYPES.get(int(param_type))
    if fmt is None:
        return v
    if math.isfinite(v) and v != 0.0 and v == int(v):
        return int(v)
    raw = struct.pack("<f", v)
    return int(struct.unpack(fmt, raw[:struct.calcsize(fmt)])[0])


def px4_param_names(params: dict) -> list[str]:
    """The parameters the thrust model and :func:`vehicle_from_px4_params` read, of those present.

    ``CA_ROTOR*``, ``CA_R_REV``, ``THR_MDL_FAC``, ``MPC_THR_HOVER``, ``SYS_AUTOSTART``,
    ``PWM_MAIN_MIN``/``MAX`` and, for every output driver with a ``<driver>_FUNC{ch}`` parameter,
    its ``_FUNC``, ``_MIN`` and ``_MAX`` parameters.
    """
    drivers = {m.group(1) for k in params if (m := re.fullmatch(r"([A-Z0-9_]+)_FUNC\d+", k))}
    out = []
    for k in params:
        m = re.fullmatch(r"([A-Z0-9_]+)_(FUNC|MIN|MAX)\d+", k)
        if (k.startswith("CA_ROTOR") or k in ("CA_R_REV", "THR_MDL_FAC", "MPC_THR_HOVER",
                                                "SYS_AUTOSTART", "PWM_MAIN_MIN", "PWM_MAIN_MAX")
                or (m and m.group(1) in drivers)):
            out.append(k)
    return sorted(out)


# ----------------------------------------------------------------------
# thrust model


@dataclass(frozen=True)
class ActuatorModel:
    """Actuator outputs (µs) to the normalised equivalent rotor speed, PX4's thrust model.

    The same mapping as :func:`aerowrench.io.ulog.read_ulog` for ``actuator_outputs``: motor ``i``
    is output channel ``channels[i]`` (0-based, from ``<driver>_FUNC{ch} = 101 + i``),
    ``s = clip((out - lo)/(hi - lo), 0, 1)``, relative thrust
    ``rel = THR_MDL_FAC·s² + (1 - THR_MDL_FAC)·s``, and
    ``omega_i = sqrt(clip(rel, 0, 1)·CT_i/mean(CT))`` so that ``T_i = k_f·omega_i²`` for the
    vehicle of :func:`aerowrench.io.ulog.vehicle_from_px4_params`. NaN outputs count as 0 (motor
    stopped).
    """

    channels: tuple[int, ...]
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    thr_mdl_fac: float = 0.0
    ct_ratio: tuple[float, ...] = ()
    description: str = ""

    def __post_init__(self) -> None:
        n = len(self.channels)
        if n == 0:
            raise ParameterError("ActuatorModel.channels", "needs at least one motor")
        ct = self.ct_ratio or (1.0,) * n
        if not (len(self.lo) == len(self.hi) == len(ct) == n):
            raise ParameterError("ActuatorModel", "channels, lo, hi and ct_ratio must have one entry "
                                                  "per motor")
        if any(not (h > lo_) for lo_, h in zip(self.lo, self.hi, strict=True)):
            raise ParameterError("ActuatorModel.hi", f"must exceed lo for every motor, got lo {self.lo}, "
                                                     f"hi {self.hi}")
        object.__setattr__(self, "ct_ratio", tuple(float(x) for x in ct))
        object.__setattr__(self, "_ch", np.asarray(self.channels, dtype=np.intp))
        object.__setattr__(self, "_lo", np.asarray(self.lo, dtype=float))
        object.__setattr__(self, "_span", np.asarray(self.hi, dtype=float) - np.asarray(self.lo, dtype=float))
        object.__setattr__(self, "_ct", np.asarray(self.ct_ratio, dtype=float))

    @property
    def n(self) -> int:
        return len(self.channels)

    @classmethod
    def from_px4_params(cls, params: dict, n_rotors: int | None = None,
                        output_range: tuple[float, float] | None = None) -> ActuatorModel:
        """The mapping of :func:`aerowrench.io.ulog.read_ulog` from PX4 parameters.

        ``n_rotors`` defaults to ``CA_ROTOR_COUNT``. ``output_range`` overrides the MIN/MAX
        parameters (e.g. ``(0, 1)`` for normalised outputs). Missing parameters fall back as in
        the ULog reader: outputs in motor order, 1000-2000 µs, ``THR_MDL_FAC = 0``, equal CT.
        """
        from .ulog import _output_map, _param, _rotor_geometry  # the ULog reader's own helpers

        n = int(n_rotors if n_rotors is not None else (_param(params, "CA_ROTOR_COUNT", 0) or 0))
        if n <= 0:
            raise ParameterError("CA_ROTOR_COUNT", "missing or 0 and no vehicle given: the number of "
                                                   "rotors is unknown")
        notes = []
        prefix, chan = _output_map(params, n)
        if prefix is None:
            notes.append("no <driver>_FUNC{ch} parameters map outputs to motors: output[i] taken as "
                         "motor i")
            prefix = "PWM_MAIN"
        if output_range is not None:
            lo = [float(output_range[0])] * n
            hi = [float(output_range[1])] * n
        else:
            lo = [float(_param(params, f"{prefix}_MIN{c + 1}", _param(params, "PWM_MAIN_MIN", 1000.0)))
                  for c in chan]
            hi = [float(_param(params, f"{prefix}_MAX{c + 1}", _param(params, "PWM_MAIN_MAX", 2000.0)))
                  for c in chan]
        fac = float(_param(params, "THR_MDL_FAC", 0.0))
        try:
            geo = _rotor_geometry(params)
        except ParameterError as e:
            geo = None
            notes.append(f"no PX4 rotor geometry ({e}): equal CT")
        ct = geo["ct"] if (geo is not None and geo["n"] == n) else np.ones(n)
        ct_ratio = ct / float(np.mean(ct))
        desc = (f"s = (output - MIN)/(MAX - MIN) with {prefix} MIN {lo}, MAX {hi} on channels "
                f"{[c + 1 for c in chan]}; relative thrust = {fac:g}·s² + {1 - fac:g}·s (THR_MDL_FAC); "
                "omega_i = sqrt(CT_i/mean(CT)·rel)")
        if notes:
            desc += "; " + "; ".join(notes)
        return cls(tuple(int(c) for c in chan), tuple(lo), tuple(hi), fac, tuple(ct_ratio.tolist()), desc)

    def omega(self, outputs) -> np.ndarray:
        """Rotor speeds (normalised, 0..1) from the output vector (indexed by channel)."""
        out = np.asarray(outputs, dtype=float)
        if out.shape[-1] <= int(self._ch.max()):
            raise ParameterError("ActuatorModel", f"{out.shape[-1]} outputs, motor channel "
                                                  f"{int(self._ch.max()) + 1} needed")
        pwm = out[..., self._ch]
        s = np.clip((np.nan_to_num(pwm, nan=0.0) - self._lo) / self._span, 0.0, 1.0)
        rel = self.thr_mdl_fac * s**2 + (1.0 - self.thr_mdl_fac) * s
        return np.sqrt(np.clip(rel, 0.0, 1.0) * self._ct)


# ----------------------------------------------------------------------
# samples


@dataclass(frozen=True)
class SampleStatus:
    """What is known about one assembled sample.

    Attributes
    ----------
    usable : bool
        Every value is finite: the sample can be fed to an estimator.
    ok : bool
        Usable and every required stream fresh (no stale, gap or reboot flag).
    flags : tuple of str
        ``stale:<stream>``, ``nan:<message>``, ``gap``, ``reboot``, ``first`` (first sample after
        (re)starting).
    ages : dict
        Age (s) of each stream's latest message at this IMU time.
    """

    usable: bool
    ok: bool
    flags: tuple[str, ...] = ()
    ages: dict = field(default_factory=dict)

    @property
    def text(self) -> str:
        return "ok" if not self.flags else ", ".join(self.flags)


@dataclass(frozen=True)
class Sample:
    """One assembled sample.

    Attributes
    ----------
    time_usec : int
        IMU time on the vehicle's boot clock (µs).
    t : float
        Record clock (s): 0 at the first emitted sample, increasing across reboots.
    dt : float
        ``t`` minus that of the previous usable sample (s); NaN for the first one after a start
        or a reboot.
    meas : Measurement
        ``meas.t == t``.
    status : SampleStatus
    battery_v : float
        Battery voltage (V), NaN when unknown.
    boot : int
        Number of reboots seen before this sample.
    """

    time_usec: int
    t: float
    dt: float
    meas: Measurement
    status: SampleStatus
    battery_v: float = math.nan
    boot: int = 0


def _finite(*xs) -> bool:
    try:
        return all(math.isfinite(x) for x in xs)
    except TypeError:
        return False


class _Stream:
    __slots__ = ("time_us", "value", "count", "stale", "stale_since", "stale_periods", "stale_s",
                 "rejected", "out_of_order", "duplicates")

    def __init__(self):
        self.time_us = None
        self.value = None
        self.count = 0
        self.stale = False
        self.stale_since = None
        self.stale_periods = 0
        self.stale_s = 0.0
        self.rejected = 0
        self.out_of_order = 0
        self.duplicates = 0


class MeasurementAssembler:
    """Keeps the latest message of each MAVLink stream and emits a :class:`Sample` per IMU sample.

    Parameters
    ----------
    n_rotors : int, optional
        Rotor count (the vehicle's); else ``CA_ROTOR_COUNT`` from the stream's parameters.
    actuator_model : ActuatorModel, optional
        The output → rotor-speed mapping; else built from the stream's ``PARAM_VALUE`` messages (or
        ``params``) once they are complete, or after ``param_timeout_s`` of IMU time with the ULog
        reader's defaults for what is missing.
    params : dict, optional
        PX4 parameters known in advance (stream parameters override them).
    rotor_source : {"actuators", "esc"}
        Rotor speeds from the actuator outputs through PX4's thrust model (normalised equivalent
        speed, for a vehicle from :func:`vehicle_from_px4_params` or ``aerowrench identify``), or
        from ESC rpm (rad/s).
    require_position : bool
        Wait for ``LOCAL_POSITION_NED`` (the momentum-based estimator needs the velocity); without
        it ``p_W``, ``v_W`` are NaN.
    attitude : {"gyro", "hold"}
        Attitude at the IMU time: the latest ``ATTITUDE_QUATERNION`` propagated with the gyro
        samples since its timestamp, or held.
    position : {"hold", "velocity"}
        Position at the IMU time: held, or extrapolated with the streamed velocity.
    stale_s : dict, optional
        Overrides of :data:`DEFAULT_STALE_S` (keys ``ATTITUDE_QUATERNION``, ``LOCAL_POSITION_NED``,
        ``actuators``, ``esc``, ``battery``).
    gap_s : float
        An IMU step longer than this flags the sample ``gap``.
    param_timeout_s : float
        How long (IMU time) to wait for an incomplete parameter list.
    output_range : (lo, hi), optional
        Actuator output range overriding the MIN/MAX parameters (e.g. ``(0, 1)``).
    system_id, component_id : int, optional
        Accept only this source; default: lock onto the first source of a stream message.
    imu_id : int
        ``HIGHRES_IMU.id`` to use (0: the primary IMU).
    """

    def __init__(self, n_rotors: int | None = None, *, actuator_model: ActuatorModel | None = None,
                 params: dict | None = None, rotor_source: str = "actuators",
                 require_position: bool = True, attitude: str = "gyro", position: str = "hold",
                 stale_s: dict | None = None, gap_s: float = 0.1, param_timeout_s: float = 2.0,
                 output_range: tuple[float, float] | None = None, system_id: int | None = None,
                 component_id: int | None = None, imu_id: int = 0):
        if rotor_source not in ("actuators", "esc"):
            raise ParameterError("rotor_source", f"must be 'actuators' or 'esc', got {rotor_source!r}")
        if attitude not in ("gyro", "hold"):
            raise ParameterError("attitude", f"must be 'gyro' or 'hold', got {attitude!r}")
        if position not in ("hold", "velocity"):
            raise ParameterError("position", f"must be 'hold' or 'velocity', got {position!r}")
        lim = dict(DEFAULT_STALE_S)
        for k, v in (stale_s or {}).items():
            if k not in lim:
                raise ParameterError(f"stale_s.{k}", f"unknown stream (known: {', '.join(lim)})")
            if not (isinstance(v, int | float) and v > 0):
                raise ParameterError(f"stale_s.{k}", f"must be > 0 s, got {v!r}")
            lim[k] = float(v)
        if actuator_model is not None and n_rotors is not None and actuator_model.n != n_rotors:
            raise ParameterError("actuator_model", f"maps {actuator_model.n} motors, the vehicle has "
                                                   f"{n_rotors}")
        self.n_rotors = None if n_rotors is None else int(n_rotors)
        self.rotor_source = rotor_source
        self.require_position = bool(require_position)
        self.attitude_mode = attitude
        self.position_mode = position
        self.stale_limits = lim
        self.gap_s = float(gap_s)
        self.param_timeout_s = float(param_timeout_s)
        self.output_range = output_range
        self.system_id = system_id
        self.component_id = component_id
        self.imu_id = int(imu_id)
        self.params: dict = dict(params or {})
        self._param_count = None
        self._param_idx: set[int] = set()
        self._given_model = actuator_model
        self.actuator_model: ActuatorModel | None = actuator_model
        self.actuator_note = "" if actuator_model is None else "given"
        self.counters: dict = {"messages": 0, "imu": 0, "samples": 0, "unusable": 0,
                               "duplicates": 0, "out_of_order": 0, "reboots": 0, "gaps": 0,
                               "waiting": 0, "rejected": 0, "foreign": 0, "ignored": {}}
        self.events: list[tuple[float, str]] = []
        self._t_offset = 0.0
        self._t_last = None
        self._boot = 0
        self._reboot_flag = False
        self._reset_streams()
        self.status = "waiting for HIGHRES_IMU"

    # ------------------------------------------------------------------
    def _reset_streams(self) -> None:
        self.streams: dict[str, _Stream] = {k: _Stream() for k in
                                            ("imu", _ATT, _POS, _ACT, _ESC, _BAT)}
        self._imu_type = None
        self._imu_last = None
        self._imu_first = None
        self._t0_us = None
        self._t_prev_usable = None
        self._q_prop = None
        self._q_prop_us = None
        self._act_kind = None
        self._esc_rpm: dict[int, float] = {}
        self._esc_power: dict[int, float] = {}
        self._esc_current_seen = False
        self._first_pending = True

    def reset(self) -> None:
        """Forget every stream (as after a reboot); parameters, counters and the model are kept."""
        self._reset_streams()

    @property
    def boot(self) -> int:
        return self._boot

    # ------------------------------------------------------------------
    def _accept_source(self, msg) -> bool:
        try:
            sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        except AttributeError:
            return True
        if self.system_id is None:
            self.system_id = sysid
            if self.component_id is None:
                self.component_id = compid
        if sysid != self.system_id or (self.component_id is not None and compid != self.component_id):
            self.counters["foreign"] += 1
            return False
        return True

    def _unwrap_ms(self, ms) -> int:
        """µs on the boot clock from a uint32 ms field, unwrapped against the IMU time."""
        us = int(ms) * 1000
        ref = self._imu_last
        if ref is not None and abs(us - ref) > (_UINT32 * 1000) // 2:
            k = round((ref - us) / (_UINT32 * 1000))
            us += k * _UINT32 * 1000
        return us

    def _unwrap_us32(self, us32) -> int:
        us = int(us32)
        ref = self._imu_last
        if ref is not None and ref >= _UINT32:
            k = round((ref - us) / _UINT32)
            us += k * _UINT32
        return us

    def _time_check(self, key: str, t_us: int, name: str) -> _Stream | None:
        """The stream to update, or None if the message is a duplicate or out of order (counted).

        A jump back by more than :data:`REBOOT_JUMP_S` is a reboot: every stream is cleared and the
        message starts the new boot.
        """
        st = self.streams[key]
        if st.time_us is None:
            return st
        if t_us < st.time_us - REBOOT_JUMP_S * 1e6:
            self._reboot(name, st.time_us, t_us)
            return self.streams[key]
        if t_us == st.time_us:
            st.duplicates += 1
            return None
        if t_us < st.time_us:
            st.out_of_order += 1
            return None
        return st

    def _reboot(self, name: str, old_us: int, new_us: int) -> None:
        self.counters["reboots"] += 1
        self._boot += 1
        t = self._t_last if self._t_last is not None else 0.0
        self.events.append((t, f"reboot: {name} time went from {old_us * 1e-6:.3f} s to "
                               f"{new_us * 1e-6:.3f} s"))
        if self._t_last is not None:
            self._t_offset = self._t_last + REBOOT_GAP_S
        self._reset_streams()
        self._reboot_flag = True

    # ------------------------------------------------------------------
    def feed(self, msg) -> Sample | None:
        """Take one decoded message; return the sample it completes (IMU messages only) or None."""
        self.counters["messages"] += 1
        try:
            typ = msg.get_type()
        except AttributeError:
            self._ignore("<no type>")
            return None
        if typ not in _STREAM_TYPES:
            self._ignore(typ)
            return None
        if not self._accept_source(msg):
            return None
        try:
            if typ == "HIGHRES_IMU":
                return self._imu(msg, hr=True)
            if typ == "SCALED_IMU":
                return self._imu(msg, hr=False)
            if typ == "ATTITUDE_QUATERNION":
                self._attitude(msg)
            elif typ == "LOCAL_POSITION_NED":
                self._position(msg)
            elif typ == "ACTUATOR_OUTPUT_STATUS":
                self._actuators(msg, "ACTUATOR_OUTPUT_STATUS")
            elif typ == "SERVO_OUTPUT_RAW":
                self._actuators(msg, "SERVO_OUTPUT_RAW")
            elif typ.startswith("ESC_"):
                self._esc(msg, typ)
            elif typ == "BATTERY_STATUS":
                self._battery(msg)
            elif typ == "PARAM_VALUE":
                self._param(msg)
        except (AttributeError, TypeError, ValueError, IndexError, OverflowError) as e:
            # a message without the fields its type should have: rejected, never raised
            self.counters["rejected"] += 1
            self.events.append((self._t_last or 0.0, f"{typ} rejected: {type(e).__name__}: {e}"))
        return None

    def _ignore(self, typ: str) -> None:
        ign = self.counters["ignored"]
        ign[typ] = ign.get(typ, 0) + 1

    def _reject(self, st: _Stream) -> None:
        st.rejected += 1
        self.counters["rejected"] += 1

    # streams -----------------------------------------------------------
    def _attitude(self, msg) -> None:
        t_us = self._unwrap_ms(msg.time_boot_ms)
        q = (float(msg.q1), float(msg.q2), float(msg.q3), float(msg.q4))
        nq = math.sqrt(sum(x * x for x in q)) if _finite(*q) else math.nan
        if not (math.isfinite(nq) and abs(nq - 1.0) <= 0.1):
            self._reject(self.streams[_ATT])
            return
        st = self._time_check(_ATT, t_us, _ATT)
        if st is None:
            return
        q = tuple(x / nq for x in q)
        st.time_us, st.value = t_us, q
        st.count += 1
        self._q_prop, self._q_prop_us = q, t_us

    def _position(self, msg) -> None:
        t_us = self._unwrap_ms(msg.time_boot_ms)
        v = (float(msg.x), float(msg.y), float(msg.z), float(msg.vx), float(msg.vy), float(msg.vz))
        if not _finite(*v):
            self._reject(self.streams[_POS])
            return
        st = self._time_check(_POS, t_us, _POS)
        if st is None:
            return
        st.time_us, st.value = t_us, v
        st.count += 1

    def _actuators(self, msg, kind: str) -> None:
        if kind == "SERVO_OUTPUT_RAW":
            if self._act_kind == "ACTUATOR_OUTPUT_STATUS" or int(getattr(msg, "port", 0) or 0) != 0:
                self._ignore("SERVO_OUTPUT_RAW" if self._act_kind == "ACTUATOR_OUTPUT_STATUS"
                             else "SERVO_OUTPUT_RAW (port != 0)")
                return
            t_us = self._unwrap_us32(msg.time_usec)
            outs = [float(getattr(msg, f"servo{i}_raw", 0) or 0) for i in range(1, 17)]
        else:
            t_us = int(msg.time_usec)
            outs = [float(x) for x in msg.actuator]
            if self._act_kind == "SERVO_OUTPUT_RAW":  # switch to the richer stream
                self.streams[_ACT].time_us = None
        st = self._time_check(_ACT, t_us, kind)
        if st is None:
            return
        self._act_kind = kind
        om = None
        model = self._model()
        if model is not None:
            if len(outs) <= max(model.channels):
                self._reject(st)
                return
            om = model.omega(outs)
        st.time_us, st.value = t_us, (om, outs)
        st.count += 1

    def _esc(self, msg, typ: str) -> None:
        st = self.streams[_ESC]
        if typ == "ESC_STATUS":
            base = int(getattr(msg, "index", 0) or 0)
            t_us = int(msg.time_usec)
            rpm = list(msg.rpm)
            volt = [float(x) for x in msg.voltage]
            curr = [float(x) for x in msg.current]
        else:
            m = re.fullmatch(r"ESC_TELEMETRY_(\d+)_TO_\d+", typ)
            base = int(m.group(1)) - 1
            if self._imu_last is None:
                return
            t_us = self._imu_last
            rpm = list(msg.rpm)
            volt = [float(x) * 0.01 for x in msg.voltage]
            curr = [float(x) * 0.01 for x in msg.current]
        for j, (r, v, c) in enumerate(zip(rpm, volt, curr, strict=False)):
            i = base + j
            if _finite(float(r)):
                self._esc_rpm[i] = abs(float(r)) * (2.0 * math.pi / 60.0)
            pw = v * c
            self._esc_power[i] = pw if math.isfinite(pw) else math.nan
            if c != 0 and math.isfinite(c):
                self._esc_current_seen = True
        if st.time_us is None or t_us >= st.time_us:
            st.time_us = t_us
        st.value = True
        st.count += 1

    def _battery(self, msg) -> None:
        st = self.streams[_BAT]
        mv = [int(x) for x in msg.voltages if int(x) != 65535]
        ext = [int(x) for x in (getattr(msg, "voltages_ext", None) or []) if 0 < int(x) < 65535]
        if not mv:
            self._reject(st)
            return
        st.time_us = self._imu_last if self._imu_last is not None else st.time_us
        st.value = (sum(mv) + sum(ext)) * 1e-3
        st.count += 1

    def _param(self, msg) -> None:
        name = msg.param_id
        if isinstance(name, bytes):
            name = name.decode("ascii", errors="replace")
        name = str(name).split("\x00", 1)[0].strip()
        if not name:
            return
        self.params[name] = decode_param_value(msg.param_value, msg.param_type)
        cnt, idx = int(msg.param_count), int(msg.param_index)
        if 0 < cnt < 65535:
            self._param_count = cnt
        if 0 <= idx < 65535:
            self._param_idx.add(idx)
        if self._given_model is None and self.actuator_model is not None and self._params_complete():
            self.actuator_model = None  # rebuild with the complete list at the next sample

    def _params_complete(self) -> bool:
        return self._param_count is not None and len(self._param_idx) >= self._param_count

    @property
    def params_complete(self) -> bool:
        """Every parameter of the announced list (``PARAM_VALUE.param_count``) has arrived."""
        return self._params_complete()

    @property
    def params_status(self) -> str:
        if self._param_count is None:
            return f"{len(self.params)} parameters" if self.params else "no parameters"
        return f"{len(self._param_idx)} of {self._param_count} parameters"

    def _model(self) -> ActuatorModel | None:
        """The actuator model, built once the parameters are complete (or timed out)."""
        if self.actuator_model is not None or self.rotor_source != "actuators":
            return self.actuator_model
        timed_out = (self._imu_first is not None and self._imu_last is not None
                     and self._imu_last - self._imu_first >= self.param_timeout_s * 1e6)
        if not (self._params_complete() or timed_out):
            return None
        try:
            self.actuator_model = ActuatorModel.from_px4_params(self.params, self.n_rotors,
                                                                self.output_range)
        except ParameterError as e:
            self.actuator_note = str(e)
            return None
        self.actuator_note = ("from the stream's parameters" if self._params_complete()
                              else f"parameters incomplete after {self.param_timeout_s:g} s "
                                   f"({self.params_status}): defaults used where missing")
        # outputs received before the model existed
        st = self.streams[_ACT]
        if st.value is not None and st.value[0] is None:
            outs = st.value[1]
            if len(outs) > max(self.actuator_model.channels):
                st.value = (self.actuator_model.omega(outs), outs)
        return self.actuator_model

    # the clock -----------------------------------------------------------
    def _imu(self, msg, hr: bool) -> Sample | None:
        if hr:
            if self.imu_id is not None and int(getattr(msg, "id", 0) or 0) != self.imu_id:
                self._ignore("HIGHRES_IMU (other id)")
                return None
            if self._imu_type == "SCALED_IMU":
                self._imu_type = None  # switch to HIGHRES_IMU, the better stream
                self.streams["imu"].time_us = None
                self._imu_last = None
            t_us = int(msg.time_usec)
            acc = (float(msg.xacc), float(msg.yacc), float(msg.zacc))
            gyr = (float(msg.xgyro), float(msg.ygyro), float(msg.zgyro))
            name = "HIGHRES_IMU"
        else:
            if self._imu_type == "HIGHRES_IMU":
                self._ignore("SCALED_IMU")
                return None
            t_us = self._unwrap_ms(msg.time_boot_ms)
            acc = tuple(float(x) * (_G0 * 1e-3) for x in (msg.xacc, msg.yacc, msg.zacc))
            gyr = tuple(float(x) * 1e-3 for x in (msg.xgyro, msg.ygyro, msg.zgyro))
            name = "SCALED_IMU"
        self.counters["imu"] += 1
        st = self.streams["imu"]
        if st.time_us is not None:
            if t_us < st.time_us - REBOOT_JUMP_S * 1e6:
                self._reboot(name, st.time_us, t_us)
                st = self.streams["imu"]
            elif t_us == st.time_us:
                self.counters["duplicates"] += 1
                return None
            elif t_us < st.time_us:
                self.counters["out_of_order"] += 1
                return None
        reboot = self._reboot_flag
        self._imu_type = name
        prev_us = st.time_us
        st.time_us = t_us
        st.count += 1
        self._imu_last = t_us
        if self._imu_first is None:
            self._imu_first = t_us
        finite = _finite(*acc, *gyr)
        # attitude propagation with the gyro (needs a finite rate)
        if finite and self._q_prop is not None and self.attitude_mode == "gyro" and t_us > self._q_prop_us:
            self._q_prop = _quat_step(self._q_prop, gyr, (t_us - self._q_prop_us) * 1e-6)
            self._q_prop_us = t_us

        missing = self._missing()
        if missing:
            self.counters["waiting"] += 1
            self.status = "waiting for " + ", ".join(missing)
            return None

        flags = []
        if self._first_pending:
            flags.append("first")
        if reboot:
            flags.append("reboot")
        if prev_us is not None and not self._first_pending and (t_us - prev_us) > self.gap_s * 1e6:
            flags.append("gap")
            self.counters["gaps"] += 1
        if self._t0_us is None:
            self._t0_us = t_us
        t = self._t_offset + (t_us - self._t0_us) * 1e-6
        if self._t_last is not None and not t > self._t_last:  # clock reset without a big jump
            self._t_offset += self._t_last - t + REBOOT_GAP_S
            t = self._t_offset + (t_us - self._t0_us) * 1e-6

        ages = {}
        stale_any = False
        for key in self._required_streams():
            s = self.streams[key]
            age = (t_us - s.time_us) * 1e-6
            ages[key] = age
            is_stale = age > self.stale_limits[key]
            if is_stale and not s.stale:
                s.stale_periods += 1
                s.stale_since = t
            elif not is_stale and s.stale and s.stale_since is not None:
                s.stale_s += t - s.stale_since
                s.stale_since = None
            s.stale = is_stale
            if is_stale:
                stale_any = True
                flags.append(f"stale:{self._stream_label(key)}")

        att = self._q_prop if self.attitude_mode == "gyro" else self.streams[_ATT].value
        q = np.array(att)
        if self.require_position:
            pv = self.streams[_POS].value
            p = np.array(pv[:3])
            v = np.array(pv[3:])
            if self.position_mode == "velocity":
                p = p + v * ((t_us - self.streams[_POS].time_us) * 1e-6)
        else:
            pv = self.streams[_POS].value
            if pv is not None and self.streams[_POS].time_us is not None:
                p, v = np.array(pv[:3]), np.array(pv[3:])
            else:
                p = np.full(3, np.nan)
                v = np.full(3, np.nan)
        if self.rotor_source == "actuators":
            omega = np.array(self.streams[_ACT].value[0], dtype=float)
        else:
            n = self._n()
            omega = np.array([self._esc_rpm.get(i, math.nan) for i in range(n)])
        power = None
        esc = self.streams[_ESC]
        n = len(omega)
        if (self._esc_current_seen and esc.time_us is not None
                and (t_us - esc.time_us) * 1e-6 <= self.stale_limits[_ESC]
                and all(i in self._esc_power for i in range(n))):
            power = np.array([self._esc_power[i] for i in range(n)])
        bat = self.streams[_BAT]
        battery_v = (float(bat.value) if bat.value is not None and bat.time_us is not None
                     and (t_us - bat.time_us) * 1e-6 <= self.stale_limits[_BAT] else math.nan)
        if not finite:
            flags.append(f"nan:{name}")
        if not np.all(np.isfinite(omega)):
            finite = False
            flags.append("nan:rotor speeds")
        meas = Measurement(t, np.array(acc), np.array(gyr), omega, p, v, q, power)
        usable = finite
        if usable:
            dt = t - self._t_prev_usable if self._t_prev_usable is not None else math.nan
            self._t_prev_usable = t
            self._first_pending = False
            self._reboot_flag = False
            self.counters["samples"] += 1
        else:
            dt = math.nan
            self.counters["unusable"] += 1
        self._t_last = t
        ok = usable and not stale_any and "gap" not in flags and "reboot" not in flags
        status = SampleStatus(usable, ok, tuple(flags), ages)
        self.status = status.text
        return Sample(t_us, t, dt, meas, status, battery_v, self._boot)

    def _n(self) -> int:
        if self.n_rotors is not None:
            return self.n_rotors
        if self.actuator_model is not None:
            return self.actuator_model.n
        return int(self.params.get("CA_ROTOR_COUNT", 0) or 0)

    def _required_streams(self) -> list[str]:
        req = [_ATT, _ESC if self.rotor_source == "esc" else _ACT]
        if self.require_position:
            req.append(_POS)
        return req

    @staticmethod
    def _stream_label(key: str) -> str:
        return {_ACT: "actuator outputs", _ESC: "ESC telemetry", _BAT: "BATTERY_STATUS"}.get(key, key)

    def _missing(self) -> list[str]:
        out = []
        if self.streams[_ATT].time_us is None:
            out.append(_ATT)
        if self.require_position and self.streams[_POS].time_us is None:
            out.append(_POS)
        if self.rotor_source == "actuators":
            if self.streams[_ACT].time_us is None:
                out.append("ACTUATOR_OUTPUT_STATUS or SERVO_OUTPUT_RAW")
            if self._model() is None:
                out.append(f"thrust-model parameters ({self.params_status}"
                           + (f"; {self.actuator_note}" if self.actuator_note else "") + ")")
            elif self.streams[_ACT].value is not None and self.streams[_ACT].value[0] is None:
                out.append("actuator outputs covering every motor channel")
        else:
            n = self._n()
            if n <= 0:
                out.append("the rotor count (a vehicle or CA_ROTOR_COUNT)")
            elif self.streams[_ESC].time_us is None or any(i not in self._esc_rpm for i in range(n)):
                out.append("ESC telemetry for every motor")
        return out

    # ------------------------------------------------------------------
    def stream_table(self) -> list[tuple[str, str, str]]:
        """(stream, messages, age/state) rows for a status view."""
        rows = []
        ref = self._imu_last
        labels = {"imu": self._imu_type or "HIGHRES_IMU", _ATT: _ATT, _POS: _POS,
                  _ACT: self._act_kind or "ACTUATOR_OUTPUT_STATUS", _ESC: "ESC telemetry",
                  _BAT: "BATTERY_STATUS"}
        for key, st in self.streams.items():
            if st.time_us is None or ref is None:
                state = "not seen"
            else:
                age = (ref - st.time_us) * 1e-6
                state = "stale" if st.stale else "ok"
                state = f"{state}, {age * 1e3:.0f} ms old"
            rows.append((labels[key], str(st.count), state))
        return rows

    def stale_summary(self) -> dict:
        """Per stream: number of stale periods and their total duration (s, record clock)."""
        out = {}
        for key, st in self.streams.items():
            if key == "imu":
                continue
            extra = (self._t_last - st.stale_since) if (st.stale and st.stale_since is not None
                                                         and self._t_last is not None) else 0.0
            out[self._stream_label(key)] = {"periods": st.stale_periods, "seconds": st.stale_s + extra,
                                            "rejected": st.rejected, "out_of_order": st.out_of_order,
                                            "duplicates": st.duplicates}
        return out


def _quat_step(q, w, dt):
    """q ⊗ exp(w·dt/2): body-rate propagation of a (w, x, y, z) quaternion, normalised."""
    wx, wy, wz = w
    ang = math.sqrt(wx * wx + wy * wy + wz * wz) * dt
    if ang < 1e-12:
        return q
    half = 0.5 * ang
    s = math.sin(half) / (ang / dt)
    c = math.cos(half)
    bx, by, bz = wx * s, wy * s, wz * s
    aw, ax, ay, az = q
    rw = aw * c - ax * bx - ay * by - az * bz
    rx = aw * bx + ax * c + ay * bz - az * by
    ry = aw * by - ax * bz + ay * c + az * bx
    rz = aw * bz + ax * by - ay * bx + az * c
    n = math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
    return (rw / n, rx / n, ry / n, rz / n)


# ----------------------------------------------------------------------
# replay


@dataclass
class ReplayStream:
    """MAVLink messages from a ULog, in send order.

    Attributes
    ----------
    messages : list of (int, message)
        (send time on the replayed boot clock in µs, pymavlink message); sorted.
    origin_us : int
        Subtracted from the log's timestamps (0 unless they would overflow the uint32
        millisecond fields); ``log timestamp = stream time + origin_us``.
    params : dict
        The parameters sent as ``PARAM_VALUE``.
    counts : dict
        Messages per type.
    source : str
    warnings : list of str
        Topics the log lacks (a receiver will wait for those streams).
    """

    messages: list
    origin_us: int
    params: dict
    counts: dict
    source: str = ""
    warnings: list = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.messages)

    @property
    def duration_s(self) -> float:
        return (self.messages[-1][0] - self.messages[0][0]) * 1e-6 if self.messages else 0.0


_REPLAY_TOPICS = ["sensor_combined", "vehicle_attitude", "vehicle_local_position", "actuator_outputs",
                  "esc_status", "battery_status"]
# send order at equal times: parameters, streams, then the IMU sample that uses them
_PRIO = {"PARAM_VALUE": 0, "HEARTBEAT": 1, "ATTITUDE_QUATERNION": 2, "LOCAL_POSITION_NED": 2,
         "ACTUATOR_OUTPUT_STATUS": 2, "BATTERY_STATUS": 2, "HIGHRES_IMU": 9}


def _times_topic(d: dict) -> tuple[np.ndarray, np.ndarray]:
    """(stamp, send) µs: the data's time (``timestamp_sample`` when set, as the ULog reader) and the
    publication time (``timestamp``, when PX4 would send it)."""
    pub = d["timestamp"].astype(np.int64)
    if "timestamp_sample" in d:
        ts = d["timestamp_sample"].astype(np.int64)
        if np.all(ts > 0):
            return ts, np.maximum(pub, ts)
    return pub, pub


def ulog_to_mavlink(path, *, heartbeat_hz: float = 1.0, params: bool = True) -> ReplayStream:
    """The MAVLink messages PX4 would have streamed during a ULog, in time order.

    ``sensor_combined`` → ``HIGHRES_IMU`` (``time_usec``), ``vehicle_attitude`` →
    ``ATTITUDE_QUATERNION``, ``vehicle_local_position`` → ``LOCAL_POSITION_NED`` (``time_boot_ms``),
    ``actuator_outputs`` → ``ACTUATOR_OUTPUT_STATUS`` (``time_usec``), ``esc_status`` →
    ``ESC_TELEMETRY_1_TO_4`` (and ``5_TO_8``; no timestamp field), ``battery_status`` →
    ``BATTERY_STATUS``, and a ``HEARTBEAT`` at ``heartbeat_hz``. Each message carries the time of
    its data (``timestamp_sample`` where logged, as the ULog reader uses) and is sent at its
    publication time; at equal times the other streams go before the IMU sample. With ``params``,
    the stream starts with one ``PARAM_VALUE`` per parameter of :func:`px4_param_names` (integers
    bytewise, as PX4 sends them).

    Raises
    ------
    LogError
        Not a ULog, corrupt or truncated file, or no ``sensor_combined``.
    """
    from .ulog import scan_ulog

    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    data = path.read_bytes()
    scan = scan_ulog(data)
    if scan["status"] != "complete":
        raise LogError(f"{path}: cannot replay a {scan['status'].replace('_', ' ')} ULog file"
                       + (f" ({scan['reason']})" if scan["reason"] else ""))
    import contextlib
    import io

    import pyulog

    try:
        with contextlib.redirect_stdout(io.StringIO()):
            ulog = pyulog.ULog(io.BytesIO(data), message_name_filter_list=_REPLAY_TOPICS)
    except Exception as e:  # pyulog raises many types on corrupt input
        raise LogError(f"{path}: corrupt ULog file, the parser failed ({type(e).__name__}: {e})") from e
    topics = {ds.name: ds.data for ds in ulog.data_list if ds.multi_id == 0}
    if "sensor_combined" not in topics:
        raise LogError(f"{path}: topic sensor_combined (IMU) is not in the log: nothing to replay")
    m = _dialect()
    stamps = [d["timestamp"][d["timestamp"] > 0] for d in topics.values()]
    stamps = [x for x in stamps if len(x)]
    if not stamps:
        raise LogError(f"{path}: no sample with a non-zero timestamp: nothing to replay")
    last = max(int(np.max(x)) for x in stamps)
    first = min(int(np.min(x)) for x in stamps)
    warnings = [f"no {t} in the log: the stream will lack {m}" for t, m in (
        ("vehicle_attitude", "ATTITUDE_QUATERNION"), ("vehicle_local_position", "LOCAL_POSITION_NED"),
        ("actuator_outputs", "ACTUATOR_OUTPUT_STATUS (no rotor data for a receiver)")) if t not in topics]
    origin = 0 if last // 1000 < _UINT32 else (first // 1_000_000) * 1_000_000
    msgs: list[tuple[int, int, int, object]] = []  # (send, prio, seq, msg)
    seq = 0

    def add(send_us, msg):
        nonlocal seq
        msgs.append((int(send_us) - origin, _PRIO.get(msg.get_type(), 2), seq, msg))
        seq += 1

    def rel(ts):
        return int(ts) - origin

    sc = topics["sensor_combined"]
    for k in range(len(sc["timestamp"])):
        ts = int(sc["timestamp"][k])
        if ts <= 0:
            continue
        add(ts, m.MAVLink_highres_imu_message(
            rel(ts), *(float(sc[f"accelerometer_m_s2[{i}]"][k]) for i in range(3)),
            *(float(sc[f"gyro_rad[{i}]"][k]) for i in range(3)), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            0b111111, 0))
    att = topics.get("vehicle_attitude")
    if att is not None:
        ts_s, ts_p = _times_topic(att)
        for k in range(len(ts_s)):
            if ts_s[k] <= 0:
                continue
            add(ts_p[k], m.MAVLink_attitude_quaternion_message(
                (rel(ts_s[k]) // 1000) % _UINT32, *(float(att[f"q[{i}]"][k]) for i in range(4)),
                0.0, 0.0, 0.0, [0.0, 0.0, 0.0, 0.0]))
    lp = topics.get("vehicle_local_position")
    if lp is not None:
        ts_s, ts_p = _times_topic(lp)
        for k in range(len(ts_s)):
            if ts_s[k] <= 0:
                continue
            add(ts_p[k], m.MAVLink_local_position_ned_message(
                (rel(ts_s[k]) // 1000) % _UINT32,
                *(float(lp[c][k]) for c in ("x", "y", "z", "vx", "vy", "vz"))))
    ao = topics.get("actuator_outputs")
    if ao is not None:
        ts_s, ts_p = _times_topic(ao)
        nch = sum(1 for i in range(32) if f"output[{i}]" in ao)
        for k in range(len(ts_s)):
            if ts_s[k] <= 0:
                continue
            outs = [float(ao[f"output[{i}]"][k]) for i in range(nch)] + [0.0] * (32 - nch)
            active = int(ao["noutputs"][k]) if "noutputs" in ao else nch
            add(ts_p[k], m.MAVLink_actuator_output_status_message(rel(ts_s[k]), active, outs))
    esc = topics.get("esc_status")
    if esc is not None and "esc_count" in esc:
        ts_s, ts_p = _times_topic(esc)
        count = int(np.max(esc["esc_count"]))
        for base in range(0, min(count, 8), 4):
            cls = (m.MAVLink_esc_telemetry_1_to_4_message if base == 0
                   else m.MAVLink_esc_telemetry_5_to_8_message)
            js = [j for j in range(base, base + 4)]
            if not all(f"esc[{j}].esc_rpm" in esc for j in js if j < count):
                continue
            for k in range(len(ts_s)):
                if ts_s[k] <= 0:
                    continue

                def fld(name, j, k=k):
                    key = f"esc[{j}].{name}"
                    return float(esc[key][k]) if (j < count and key in esc) else 0.0

                temp = [int(np.clip(fld("esc_temperature", j), 0, 255)) for j in js]
                volt = [int(np.clip(round(fld("esc_voltage", j) * 100), 0, 65535)) for j in js]
                curr = [int(np.clip(round(fld("esc_current", j) * 100), 0, 65535)) for j in js]
                rpm = [int(np.clip(abs(fld("esc_rpm", j)), 0, 65535)) for j in js]
                add(ts_p[k], cls(temp, volt, curr, [0] * 4, rpm, [0] * 4))
    bs = topics.get("battery_status")
    if bs is not None and "voltage_v" in bs:
        ts_s, ts_p = _times_topic(bs)
        for k in range(len(ts_s)):
            if ts_s[k] <= 0:
                continue
            mv = float(bs["voltage_v"][k]) * 1000.0
            cells = [65535] * 10
            if math.isfinite(mv) and mv > 0:
                i = 0
                while mv > 0 and i < 10:
                    c = min(mv, 65534.0)
                    cells[i] = int(round(c))
                    mv -= c
                    i += 1
            cur = float(bs["current_a"][k]) if "current_a" in bs else -0.01
            cur_ca = int(np.clip(round(cur * 100), -32768, 32767)) if math.isfinite(cur) else -1
            rem = float(bs["remaining"][k]) if "remaining" in bs else -1.0
            rem_pc = int(np.clip(round(rem * 100), -1, 100)) if math.isfinite(rem) else -1
            add(ts_p[k], m.MAVLink_battery_status_message(
                0, m.MAV_BATTERY_FUNCTION_ALL, m.MAV_BATTERY_TYPE_LIPO, 32767, cells, cur_ca, -1, -1,
                rem_pc, 0, 0, [0, 0, 0, 0], 0, 0))
    t_first = min(x[0] for x in msgs) + origin
    t_last = max(x[0] for x in msgs) + origin
    if heartbeat_hz > 0:
        step = int(1e6 / heartbeat_hz)
        for ts in range(t_first, t_last + 1, step):
            add(ts, m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, 0, 0,
                                                m.MAV_STATE_ACTIVE, 3))
    sent_params = {}
    if params:
        all_params = dict(ulog.initial_parameters)
        names = px4_param_names(all_params)
        for i, name in enumerate(names):
            v = all_params[name]
            if isinstance(v, int | np.integer) and not isinstance(v, bool):
                val = struct.unpack("<f", struct.pack("<i", int(v)))[0]
                typ = m.MAV_PARAM_TYPE_INT32
            else:
                val = float(v)
                typ = m.MAV_PARAM_TYPE_REAL32
            sent_params[name] = v
            add(t_first, m.MAVLink_param_value_message(name.encode("ascii"), val, typ, len(names), i))
    msgs.sort(key=lambda x: (x[0], x[1], x[2]))
    counts: dict[str, int] = {}
    for *_, msg in msgs:
        counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
    return ReplayStream([(x[0], x[3]) for x in msgs], origin, sent_params, counts, str(path), warnings)


@dataclass
class ReplaySummary:
    """What :func:`replay` sent."""

    messages: int
    wall_s: float
    stream_s: float
    speed: float
    url: str
    warnings: list = field(default_factory=list)

    def lines(self) -> list[str]:
        return [f"replayed {self.messages} MAVLink messages ({self.stream_s:.1f} s of log) to {self.url} "
                f"in {self.wall_s:.2f} s", *(f"  warning: {w}" for w in self.warnings)]


#: Messages/s of ``replay`` at ``speed`` 0 or inf: the sender sleeps whenever it is 0.5 ms ahead of
#: this rate (about 16 000 IMU samples/s for PX4's mix), so a UDP receiver is not handed the whole log
#: at once; ``max_rate`` changes it.
FAST_RATE = 20_000.0


def replay(path_or_stream, url: str, speed: float = 1.0, *, source_system: int = 1,
           source_component: int = 1, max_rate: float | None = None, stop=None,
           connection=None) -> ReplaySummary:
    """Send a ULog's MAVLink messages (:func:`ulog_to_mavlink`) to ``url``, paced by their timestamps.

    Parameters
    ----------
    path_or_stream : path or ReplayStream
    url : str
        pymavlink URL, e.g. ``udpout:127.0.0.1:14550``.
    speed : float
        1: real time; 10: ten times faster; 0 or inf: as fast as allowed by ``max_rate``.
    max_rate : float, optional
        Upper bound on messages per second (any speed); at ``speed`` 0/inf the default is
        :data:`FAST_RATE`.
    stop : threading.Event, optional
        Set it to stop early.
    connection : pymavlink connection, optional
        Send on this one instead of opening ``url``.
    """
    if not (isinstance(speed, int | float) and speed >= 0 and not math.isnan(speed)):
        raise ParameterError("speed", f"must be >= 0 (0 or inf: as fast as possible), got {speed!r}")
    if max_rate is not None and not max_rate > 0:
        raise ParameterError("max_rate", f"must be > 0 messages/s, got {max_rate!r}")
    stream = path_or_stream if isinstance(path_or_stream, ReplayStream) else ulog_to_mavlink(path_or_stream)
    own = connection is None
    conn = connect(url, source_system=source_system, source_component=source_component) if own else connection
    fast = speed == 0 or math.isinf(speed)
    if fast and max_rate is None:
        max_rate = FAST_RATE
    min_gap = 0.0 if max_rate is None else 1.0 / max_rate
    w0 = time.perf_counter()
    t_first = stream.messages[0][0] if stream.messages else 0
    sent = 0
    next_free = w0
    try:
        for t_us, msg in stream.messages:
            if stop is not None and stop.is_set():
                break
            due = w0 if fast else w0 + (t_us - t_first) * 1e-6 / speed
            due = max(due, next_free)
            now = time.perf_counter()
            if due - now > 0.0005:  # sleep when worth it, else send (batches near-simultaneous ones)
                time.sleep(due - now)
            conn.mav.send(msg)
            sent += 1
            if min_gap:
                next_free = due + min_gap
    finally:
        if own:
            conn.close()
    return ReplaySummary(sent, time.perf_counter() - w0,
                         (stream.messages[-1][0] - t_first) * 1e-6 if stream.messages else 0.0,
                         float(speed), url, list(stream.warnings))
