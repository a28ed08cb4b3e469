"""Live estimation from a MAVLink stream: the observer online, its estimates published back.

Conventions (SPEC §1): SI units, world NED, body FRD, quaternions ``(w, x, y, z)`` body to world.

:func:`run_live` connects with pymavlink, feeds every message to a
:class:`~aerowrench.io.mavlink.MeasurementAssembler`, runs :meth:`aerowrench.observer.Observer.step`
on each assembled sample with ``dt`` from the samples' own timestamps, and publishes the estimate
over the same connection:

=================  =====================  ======================================================
MAVLink message    name                   content
=================  =====================  ======================================================
``DEBUG_VECT``     ``AW_F``               external force ``f_ext_W`` x, y, z (N, world NED)
``DEBUG_VECT``     ``AW_M``               external torque ``m_ext_B`` x, y, z (N·m, body FRD)
``DEBUG_VECT``     ``AW_WIND``            estimated wind ``wind_W`` (m/s, world NED); only with
                                          an aerodynamic model
``NAMED_VALUE_     ``AW_CONT``            fused contact flag, 1.0 / 0.0
FLOAT``
``NAMED_VALUE_     ``AW_VALID``           1.0 when the estimate is valid and the sample was
FLOAT``                                   complete and fresh (no stale stream, gap or reboot)
=================  =====================  ======================================================

``DEBUG_VECT.time_usec`` is the IMU timestamp of the sample (the vehicle's boot clock);
``NAMED_VALUE_FLOAT.time_boot_ms`` the same in ms. With a mass-normalised vehicle (no
``--vehicle``: built from the stream's PX4 parameters) forces are per unit mass (N/kg).

Timing: ``dt`` of a sample is its ``t`` minus that of the previous estimated sample, exactly as
:meth:`Observer.run` on the recorded log; the first sample after a start or reset is held until the
second arrives so that it, too, gets the offline step ``t[1] - t[0]``. The observer is reset on a
reboot of the vehicle and after an IMU gap longer than ``gap_reset_s`` (column ``live_reset``).

Record (``record=``, ``.csv`` or ``.parquet``, written at the end to a temporary name and renamed,
also after Ctrl-C): the assembled samples in the log schema (``t`` + ``meas_*``, readable by
:func:`aerowrench.io.read_log`, so ``aerowrench estimate`` re-estimates them), the estimates
(``est_*`` / ``det_*`` columns of :meth:`Estimate.row`) and ``live_*`` columns: ``live_time_usec``
(vehicle clock), ``live_ok``, ``live_reset``, ``live_latency_s``, ``live_update_s``,
``live_battery_v``, ``live_boot``. Beside it, ``<name>.vehicle.toml`` (the vehicle used) and
``<name>.observer.toml`` (the observer configuration with the step and the noise figures actually
used), so that the offline chain re-estimates the record to the same numbers.

Latency: from reading the IMU message that completes a sample (the ``recv`` call that returned it)
to the return of the last publish call of its estimate; time a datagram spends queued in the
operating system before that read is not included (``benchmarks/bench_live.py`` also measures it
end to end on loopback).
"""

from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import LogError, ParameterError

__all__ = ["run_live", "LiveSummary", "add_commands", "cmd_live", "cmd_replay", "PUBLISHED",
           "live_observer_config", "resolved_config", "observer_toml"]

#: Names and contents of the published messages.
PUBLISHED = {
    "AW_F": "DEBUG_VECT: external force f_ext_W x, y, z (N, world NED)",
    "AW_M": "DEBUG_VECT: external torque m_ext_B x, y, z (N·m, body FRD)",
    "AW_WIND": "DEBUG_VECT: estimated wind wind_W x, y, z (m/s, world NED), with an aerodynamic model",
    "AW_CONT": "NAMED_VALUE_FLOAT: fused contact flag (1.0 / 0.0)",
    "AW_VALID": "NAMED_VALUE_FLOAT: 1.0 when the estimate is valid and its sample complete and fresh",
}
_NOMINAL_DT_SAMPLES = 25


def live_observer_config():
    """The observer configuration used without an observer file: that of recorded logs.

    :data:`aerowrench.io.offline.LOG_DEFAULTS`: hybrid estimator, seed gains, detector floors of
    10 % of the weight and 2 % of weight × arm (what an identified or PX4-parameter thrust model can
    be wrong by), the sensor noise from the data (live: the first ``noise_warmup_s`` of the stream).
    """
    try:
        from .offline import LOG_DEFAULTS

        return LOG_DEFAULTS
    except ImportError:  # pragma: no cover - an offline module without it
        from ..observer import ObserverConfig

        return ObserverConfig(noise="log", min_force_weight=0.10, min_torque_weight=0.02)


def _resolve_vehicle(spec):
    from .offline import resolve_vehicle

    return resolve_vehicle(spec, {})


def _sensor_noise(log):
    from .offline import sensor_noise_from_log

    return sensor_noise_from_log(log)


# ----------------------------------------------------------------------
# summary


@dataclass
class LiveSummary:
    """What a live session saw and did.

    Counts are of IMU samples unless said otherwise; times in seconds.
    """

    url: str
    reason: str = ""
    messages: int = 0
    samples: int = 0
    estimated: int = 0
    published: int = 0
    waiting: int = 0
    duplicates: int = 0
    out_of_order: int = 0
    unusable: int = 0
    rejected: int = 0
    reboots: int = 0
    gaps: int = 0
    resets: int = 0
    not_ok: int = 0
    stale: dict = field(default_factory=dict)
    latency_median_s: float = math.nan
    latency_p99_s: float = math.nan
    latency_max_s: float = math.nan
    update_median_s: float = math.nan
    update_p99_s: float = math.nan
    samples_per_s: float = math.nan
    wall_s: float = 0.0
    mav_loss: int = 0
    record: Path | None = None
    files: dict = field(default_factory=dict)
    vehicle: str = ""
    noise: dict = field(default_factory=dict)
    status: str = ""
    interrupted: bool = False
    events: list = field(default_factory=list)
    ignored: dict = field(default_factory=dict)
    #: what the observer's validity layer did (:meth:`aerowrench.observer.Observer.stats`, summed over
    #: its resets): dropped samples per channel, coasted, invalid, saturated, out-of-model
    validity: dict = field(default_factory=dict)

    def add_validity(self, stats: dict | None) -> None:
        """Add one observer run's :meth:`~aerowrench.observer.Observer.stats` to :attr:`validity`."""
        from .._term import add_observer_counts

        add_observer_counts(self.validity, stats)

    @property
    def dropped(self) -> int:
        """IMU samples not estimated: duplicates, out of order, or with non-finite values."""
        return self.duplicates + self.out_of_order + self.unusable

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["record"] = None if self.record is None else str(self.record)
        d["files"] = {k: str(v) for k, v in self.files.items()}
        d["dropped"] = self.dropped
        return d

    def lines(self) -> list[str]:
        def ms(x):
            return f"{x * 1e3:.3f} ms" if math.isfinite(x) else "n/a"

        out = [f"live {self.url}: {self.messages} messages, {self.samples} samples, {self.estimated} "
               f"estimated in {self.wall_s:.1f} s ({self.samples_per_s:.0f} samples/s); ended: {self.reason}",
               f"  vehicle {self.vehicle}; last status: {self.status}",
               f"  dropped {self.dropped} (duplicates {self.duplicates}, out of order {self.out_of_order}, "
               f"non-finite {self.unusable}); waiting {self.waiting}; reboots {self.reboots}; gaps "
               f"{self.gaps}; observer resets {self.resets}; not ok {self.not_ok}; lost (sequence) "
               f"{self.mav_loss}",
               f"  latency message -> published estimate: median {ms(self.latency_median_s)}, p99 "
               f"{ms(self.latency_p99_s)}; observer update median {ms(self.update_median_s)}, p99 "
               f"{ms(self.update_p99_s)}"]
        st = [f"{k} {v['periods']}× ({v['seconds']:.2f} s)" for k, v in self.stale.items() if v["periods"]]
        if st:
            out.append("  stale: " + ", ".join(st))
        from .._term import observer_health_lines

        out += observer_health_lines(self.validity, self.estimated)
        if self.files:
            out.append(f"  wrote {', '.join(str(v) for v in self.files.values())}")
        return out


# ----------------------------------------------------------------------
# recording


class _Recorder:
    """Rows of what was seen and estimated; a row is appended whole (safe against Ctrl-C)."""

    def __init__(self):
        self.rows: list[tuple] = []
        self.est_cols: list[str] | None = None

    def add(self, s, row: dict, latency: float, update: float, reset: bool) -> None:
        if self.est_cols is None:
            self.est_cols = list(row)
        m = s.meas
        self.rows.append((s.t, s.time_usec, m.acc_B, m.gyro_B, m.omega, m.p_W, m.v_W, m.q_WB, m.power,
                          tuple(row.get(c, math.nan) for c in self.est_cols), latency, update,
                          bool(s.status.ok), bool(reset), s.battery_v, s.boot))

    def __len__(self) -> int:
        return len(self.rows)

    def log(self, meta: dict):
        from .tabular import MeasurementLog

        rows = list(self.rows)
        cols = list(zip(*rows, strict=True))
        n_rot = len(rows[0][4])
        power = None
        if any(r[8] is not None for r in rows):
            power = np.array([r[8] if r[8] is not None else np.full(n_rot, np.nan) for r in rows])
        series: dict[str, np.ndarray] = {}
        for j, c in enumerate(self.est_cols or []):
            v = [r[9][j] for r in rows]
            if all(isinstance(x, bool | np.bool_) for x in v):
                series[c] = np.array(v, dtype=bool)
            else:
                series[c] = np.array(v, dtype=float)
        series["live_time_usec"] = np.array(cols[1], dtype=np.int64)
        series["live_ok"] = np.array(cols[12], dtype=bool)
        series["live_reset"] = np.array(cols[13], dtype=bool)
        series["live_latency_s"] = np.array(cols[10], dtype=float)
        series["live_update_s"] = np.array(cols[11], dtype=float)
        series["live_battery_v"] = np.array(cols[14], dtype=float)
        series["live_boot"] = np.array(cols[15], dtype=np.int64)
        return MeasurementLog(np.array(cols[0], dtype=float), np.array(cols[2]), np.array(cols[3]),
                              np.array(cols[4]), np.array(cols[5]), np.array(cols[6]), np.array(cols[7]),
                              power, series, meta)

    def write(self, path, meta: dict) -> Path:
        from .tabular import write_table

        return write_table(self.log(meta), path)


def resolved_config(obs):
    """The observer's configuration with the step and noise it actually used (None if unknown)."""
    cfg = getattr(obs, "config", None)
    if cfg is None or not hasattr(cfg, "model_dump"):
        return None
    d = cfg.model_dump()
    if cfg.dt is None and getattr(obs, "dt", None):
        d["dt"] = float(obs.dt)
    sens = getattr(obs, "sensors", None)
    if (cfg.noise is None or cfg.noise == "log") and sens is not None:
        d["noise"] = {k: float(getattr(sens, k)) for k in (
            "accel_noise_density", "gyro_noise_density", "omega_noise", "pos_noise", "vel_noise",
            "att_noise", "accel_bias", "gyro_bias")}
    return type(cfg).model_validate(d)


def _write_companions(record: Path, vehicle, obs) -> dict:
    """``<record>.vehicle.toml`` and ``<record>.observer.toml``: what re-estimates the record exactly."""
    from ..atomic import write_text
    from .identify import write_vehicle_file

    out = {}
    stem = record.with_suffix("")
    if vehicle is not None:
        out["vehicle"] = write_vehicle_file(vehicle, stem.with_name(stem.name + ".vehicle.toml"))
    cfg = resolved_config(obs)
    if cfg is not None:
        out["observer"] = write_text(stem.with_name(stem.name + ".observer.toml"), observer_toml(cfg))
    return out


def observer_toml(cfg) -> str:
    """An observer file (``[observer]`` table) that :meth:`ObserverConfig.load` reads back exactly."""
    from .identify import _toml_table

    lines = ["# aerowrench observer configuration (written by 'aerowrench live')", "", "[observer]"]
    lines += _toml_table(cfg.model_dump(exclude_none=True), "observer")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------
# publishing


class _Publisher:
    """Sends a sample's messages in one write (one UDP datagram): fewer system calls, less latency.

    MAVLink receivers parse a byte stream, so several messages in a datagram are read as usual.
    """

    def __init__(self, conn):
        from .mavlink import _dialect

        self.conn = conn
        self.m = _dialect()
        self.count = 0

    def _pack(self, msg) -> bytes:
        mav = self.conn.mav  # what MAVLink.send does, without its write
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)
        return buf

    def publish(self, time_usec: int, est, valid: bool) -> None:
        m, pack = self.m, self._pack
        f, t = est.f_ext_W, est.m_ext_B
        bufs = [pack(m.MAVLink_debug_vect_message(b"AW_F", time_usec, float(f[0]), float(f[1]), float(f[2]))),
                pack(m.MAVLink_debug_vect_message(b"AW_M", time_usec, float(t[0]), float(t[1]), float(t[2])))]
        w = est.wind_W
        if w is not None:
            bufs.append(pack(m.MAVLink_debug_vect_message(b"AW_WIND", time_usec, float(w[0]), float(w[1]),
                                                          float(w[2]))))
        ms = (time_usec // 1000) & 0xFFFFFFFF
        bufs.append(pack(m.MAVLink_named_value_float_message(ms, b"AW_CONT", 1.0 if est.contact else 0.0)))
        bufs.append(pack(m.MAVLink_named_value_float_message(ms, b"AW_VALID", 1.0 if valid else 0.0)))
        self.conn.write(b"".join(bufs))
        self.count += len(bufs)

    def heartbeat(self) -> None:
        m = self.m
        self.conn.mav.heartbeat_send(m.MAV_TYPE_ONBOARD_CONTROLLER, m.MAV_AUTOPILOT_INVALID, 0, 0,
                                     m.MAV_STATE_ACTIVE)

    def request_params(self, system: int | None, component: int | None) -> None:
        self.conn.mav.param_request_list_send(system or 0, component or 0)


# ----------------------------------------------------------------------
# the view


def _view_table(s: LiveSummary, est, asm, rate: float, lat: list):
    from rich.table import Table

    def v3(a):
        return "—" if a is None else "  ".join(f"{x:+8.3f}" for x in a)

    tab = Table(title=f"aerowrench live  {s.url}", title_justify="left", show_header=False)
    tab.add_column("what", style="bold")
    tab.add_column("value")
    per_kg = "mass-normalised" in s.vehicle
    tab.add_row("status", asm.status)
    if est is not None:
        tab.add_row("f_ext_W (N/kg)" if per_kg else "f_ext_W (N)", v3(est.f_ext_W))
        tab.add_row("m_ext_B (N·m/kg)" if per_kg else "m_ext_B (N·m)", v3(est.m_ext_B))
        tab.add_row("wind_W (m/s)", v3(est.wind_W))
        tab.add_row("contact", "CONTACT" if est.contact else "no contact")
    tab.add_row("samples/s", f"{rate:.0f}")
    if lat:
        tab.add_row("latency (median of last)", f"{np.median(lat[-500:]) * 1e3:.3f} ms")
    tab.add_row("dropped / reboots / stale samples",
                f"{s.dropped} / {s.reboots} / {s.not_ok}")
    for name, count, state in asm.stream_table():
        tab.add_row(name, f"{count} msgs, {state}")
    return tab


# ----------------------------------------------------------------------
# the loop


def _update_counts(summary: LiveSummary, asm) -> None:
    c = asm.counters
    summary.samples = c["samples"]
    summary.waiting = c["waiting"]
    summary.duplicates = c["duplicates"]
    summary.out_of_order = c["out_of_order"]
    summary.unusable = c["unusable"]
    summary.rejected = c["rejected"]
    summary.reboots = c["reboots"]
    summary.gaps = c["gaps"]
    summary.ignored = dict(c["ignored"])


def run_live(url: str, vehicle=None, config=None, *, duration: float | None = None, record=None,
             publish: bool = True, view: bool = True, max_messages: int | None = None,
             idle_timeout: float | None = None, observer=None, connection=None,
             rotor_source: str = "actuators", assembler_options: dict | None = None,
             noise_warmup_s: float = 2.0, gap_reset_s: float = 0.5, request_params: bool = True,
             source_system: int = 1, source_component: int = 191, baud: int | None = None,
             stop: threading.Event | None = None, on_estimate=None) -> LiveSummary:
    """Run the observer on a live MAVLink stream until ``duration``, idle, ``stop`` or Ctrl-C.

    Parameters
    ----------
    url : str
        pymavlink URL: ``udpin:0.0.0.0:14550`` (listen for a vehicle sending to port 14550),
        ``udpout:HOST:PORT``, ``tcp:HOST:PORT``, a serial device (``/dev/ttyACM0``), ...
    vehicle : VehicleParams, preset name, vehicle file or None
        None: built from the stream's PX4 ``PARAM_VALUE`` messages with
        :func:`aerowrench.io.ulog.vehicle_from_px4_params` (mass-normalised).
    config : ObserverConfig, optional
        Default :func:`live_observer_config`. Noise ``None`` or ``"log"``: estimated from the
        first ``noise_warmup_s`` of samples (the estimates of those samples are published once the
        observer is built). ``dt`` None: the median IMU step of the first samples.
    duration : float, optional
        Wall-clock seconds to run.
    record : path, optional
        ``.csv`` / ``.parquet`` file for the samples and estimates (see the module docstring).
    publish : bool
        Send the estimates back over the connection (and a 1 Hz heartbeat).
    view : bool
        Live terminal view (only on a terminal).
    max_messages : int, optional
        Stop after this many received messages.
    idle_timeout : float, optional
        Stop when nothing has arrived for this long (s); None: wait for ever.
    observer : Observer, optional
        A ready observer (anything with ``step``, ``reset``); replaces ``config``.
    connection : pymavlink connection, optional
        Use this instead of opening ``url``.
    rotor_source : {"actuators", "esc"}
    assembler_options : dict, optional
        More keyword arguments of :class:`MeasurementAssembler` (``stale_s``, ``attitude``, ...).
    gap_reset_s : float
        Reset the observer after an IMU gap longer than this (s).
    request_params : bool
        Ask the vehicle for its parameter list (``PARAM_REQUEST_LIST``) when none have come.
    stop : threading.Event, optional
        Set to end the session.
    source_system, source_component : int
        MAVLink ids of the published messages (default 1, 191: an onboard computer of vehicle 1).
    baud : int, optional
        Serial baud rate.
    on_estimate : callable, optional
        Called as ``on_estimate(sample, estimate)`` after each publish.

    Returns
    -------
    LiveSummary
    """
    if duration is not None and not (isinstance(duration, int | float) and duration > 0):
        raise ParameterError("duration", f"must be > 0 s, got {duration!r}")
    if idle_timeout is not None and not (isinstance(idle_timeout, int | float) and idle_timeout > 0):
        raise ParameterError("idle_timeout", f"must be > 0 s, got {idle_timeout!r}")
    if not noise_warmup_s > 0:
        raise ParameterError("noise_warmup_s", f"must be > 0 s, got {noise_warmup_s!r}")
    from .mavlink import MeasurementAssembler, connect, enlarge_receive_buffer  # pymavlink: only when used

    if connection is not None:
        enlarge_receive_buffer(connection)  # data may be arriving while the observer is built
    if vehicle is not None and not hasattr(vehicle, "n_rotors"):
        vehicle = _resolve_vehicle(vehicle)
    if observer is None and config is None:
        config = live_observer_config()
    n_rot = vehicle.n_rotors if vehicle is not None else None
    asm_opts = dict(assembler_options or {})
    # without a vehicle the parameters are needed: wait for the whole list (a slow link takes a while)
    asm_opts.setdefault("param_timeout_s", 2.0 if vehicle is not None else 30.0)
    asm = MeasurementAssembler(n_rot, rotor_source=rotor_source, **asm_opts)
    summary = LiveSummary(url=str(url))
    noise_info: dict = {}

    def build(veh, warm_samples):
        from ..observer import Observer

        cfg = config
        kw = {}
        if cfg.dt is None:
            ts = [s.t for s in warm_samples]
            kw["dt"] = float(np.median(np.diff(ts))) if len(ts) > 1 else None
        needs_noise = cfg.noise is None or cfg.noise == "log"
        if needs_noise:
            from .tabular import MeasurementLog

            ms = [s.meas for s in warm_samples]
            lg = MeasurementLog(np.array([m.t for m in ms]), np.array([m.acc_B for m in ms]),
                                np.array([m.gyro_B for m in ms]), np.array([m.omega for m in ms]),
                                np.array([m.p_W for m in ms]), np.array([m.v_W for m in ms]),
                                np.array([m.q_WB for m in ms]))
            sens = _sensor_noise(lg)
            kw["sensors"] = sens
            noise_info.update(source=f"first {lg.duration:.2f} s of the stream",
                              accel_noise_density=sens.accel_noise_density,
                              gyro_noise_density=sens.gyro_noise_density, omega_noise=sens.omega_noise)
        else:
            noise_info.update(source="observer configuration")
        return Observer(cfg, veh, **kw)

    obs = observer
    veh = vehicle
    if obs is None and veh is not None and config.dt is not None and not (config.noise is None
                                                                          or config.noise == "log"):
        obs = build(veh, [])  # everything known: build before any data arrives
    if obs is not None and veh is None:
        veh = getattr(obs, "vehicle", None)
    summary.vehicle = getattr(veh, "name", "") if veh is not None else "(from the stream's parameters)"

    own = connection is None
    if own:
        ckw = {} if baud is None else {"baud": int(baud)}
        conn = connect(url, source_system=source_system, source_component=source_component, **ckw)
    else:
        conn = connection
    pub = _Publisher(conn) if publish else None
    rec = _Recorder()
    lat: list[float] = []
    upd: list[float] = []
    warm: list = []        # samples waiting for the observer to exist
    builder = None         # (thread, result dict) while the observer is being built
    hold = None            # first sample after a (re)start, waiting for the second's step
    t_prev = None
    last_est = None
    need_reset = False

    use_view = bool(view) and sys.stdout.isatty()
    live_ctx = None
    if use_view:
        from rich.live import Live

        live_ctx = Live(_view_table(summary, None, asm, 0.0, lat), refresh_per_second=4, transient=False)
        live_ctx.__enter__()

    def do_step(s, dt, t_rx, reset):
        nonlocal last_est
        t1 = time.perf_counter()
        est = obs.step(s.meas, dt)
        t2 = time.perf_counter()
        valid = bool(getattr(est, "valid", True)) and s.status.ok
        if pub is not None:
            pub.publish(s.time_usec, est, valid)
        t3 = time.perf_counter()
        latency = (t3 - t_rx) if t_rx is not None else math.nan
        if t_rx is not None:
            lat.append(latency)
        upd.append(t2 - t1)
        rec.add(s, est.row(), latency, t2 - t1, reset)
        summary.estimated += 1
        if not s.status.ok:
            summary.not_ok += 1
        last_est = est
        if on_estimate is not None:
            on_estimate(s, est)

    def process(s, t_rx):
        """Step the observer on a usable sample (holding the first one of a run for its dt)."""
        nonlocal hold, t_prev, need_reset
        reset = need_reset or "reboot" in s.status.flags or (
            t_prev is not None and s.t - t_prev > gap_reset_s)
        if reset:
            if hold is not None:  # a run of one sample: step it with the nominal period
                s0, _, r0 = hold
                do_step(s0, float(getattr(obs, "dt", 0.01)), None, r0)
                t_prev = s0.t
            if t_prev is not None:
                summary.add_validity(getattr(obs, "stats", dict)())
                obs.reset()
                summary.resets += 1
            hold, t_prev, need_reset = None, None, False
        if t_prev is None and hold is None:
            hold = (s, t_rx, reset)
            return
        if hold is not None:
            s0, t0_rx, r0 = hold
            hold = None
            dt0 = s.t - s0.t
            do_step(s0, dt0, None, r0)  # its latency includes the wait: not counted
            t_prev = s0.t
        do_step(s, s.t - t_prev, t_rx, False)
        t_prev = s.t

    def observer_ready() -> bool:
        """Build the observer once the vehicle, the nominal step and the noise are known."""
        nonlocal obs, veh, builder
        if obs is not None:
            return True
        if builder is not None:
            th, res = builder
            if th.is_alive():
                return False
            builder = None
            if "error" in res:
                raise res["error"]
            obs = res["observer"]
            return True
        if veh is None:
            if asm.actuator_model is None and rotor_source == "actuators":
                return False
            from .ulog import vehicle_from_px4_params

            try:
                veh = vehicle_from_px4_params(asm.params)
            except ParameterError as e:
                raise ParameterError("vehicle", f"the stream's parameters describe no PX4 vehicle ({e}): "
                                                "give a vehicle (--vehicle PRESET or FILE)") from None
            summary.vehicle = veh.name
        needs_noise = config.noise is None or config.noise == "log"
        if needs_noise:
            if not warm or warm[-1].t - warm[0].t < noise_warmup_s:
                return False
        elif config.dt is None and len(warm) < _NOMINAL_DT_SAMPLES:
            return False
        res: dict = {}
        snapshot = list(warm)

        def target():
            try:
                res["observer"] = build(veh, snapshot)
            except BaseException as e:  # re-raised in the loop
                res["error"] = e

        th = threading.Thread(target=target, name="aerowrench-observer-build", daemon=True)
        th.start()
        builder = (th, res)
        return False

    t_start = time.monotonic()
    last_rx = t_start
    last_view = 0.0
    last_hb = -math.inf
    param_requests = 0
    last_param_req = -math.inf
    first_sample_wall = None
    last_sample_wall = None
    clean = False
    try:
        while True:
            now = time.monotonic()
            if stop is not None and stop.is_set():
                summary.reason = "stopped"
                break
            if duration is not None and now - t_start >= duration:
                summary.reason = f"duration {duration:g} s"
                break
            if max_messages is not None and summary.messages >= max_messages:
                summary.reason = f"{max_messages} messages"
                break
            if pub is not None and now - last_hb >= 1.0 and summary.messages:
                pub.heartbeat()
                last_hb = now
            if (pub is not None and request_params and summary.messages and param_requests < 3
                    and not asm.params_complete and now - last_param_req > 3.0
                    and asm.system_id is not None):
                pub.request_params(asm.system_id, asm.component_id)
                param_requests += 1
                last_param_req = now
            if obs is None and observer_ready():
                for ws in warm:
                    process(ws, None)  # waited for the observer: latency not counted
                warm = []
            t_rx = time.perf_counter()
            msg = conn.recv_msg()
            if msg is None:
                if idle_timeout is not None and now - last_rx > idle_timeout:
                    summary.reason = f"idle for {idle_timeout:g} s"
                    break
                wait = 0.05
                if duration is not None:
                    wait = max(0.0, min(wait, duration - (now - t_start)))
                if builder is not None:
                    wait = min(wait, 0.005)
                conn.select(wait)
            else:
                last_rx = now
                summary.messages += 1
                s = asm.feed(msg)
                if s is not None:
                    if "reboot" in s.status.flags:
                        need_reset = True
                    if s.status.usable:
                        last_sample_wall = now
                        if first_sample_wall is None:
                            first_sample_wall = now
                        if obs is None:
                            warm.append(s)
                        else:
                            process(s, t_rx)
            if use_view and now - last_view >= 0.25:
                _update_counts(summary, asm)
                span = (last_sample_wall - first_sample_wall) if first_sample_wall else 0.0
                rate = summary.estimated / span if span > 0 else 0.0
                live_ctx.update(_view_table(summary, last_est, asm, rate, lat))
                last_view = now
        clean = True
    except KeyboardInterrupt:
        summary.interrupted = True
        summary.reason = "interrupted (Ctrl-C)"
        clean = True
    finally:
        if live_ctx is not None:
            live_ctx.__exit__(None, None, None)
        if clean and hold is not None and obs is not None:
            # the last start had one sample only: step it with the nominal period
            s0, _, r0 = hold
            do_step(s0, float(getattr(obs, "dt", 0.01)), None, r0)
        summary.wall_s = time.monotonic() - t_start
        if obs is not None:
            summary.add_validity(getattr(obs, "stats", dict)())
        _update_counts(summary, asm)
        summary.published = pub.count if pub is not None else 0
        summary.stale = asm.stale_summary()
        summary.status = asm.status
        summary.events = [f"t = {t:.3f} s: {e}" for t, e in asm.events]
        summary.mav_loss = int(getattr(conn, "mav_loss", 0) or 0)
        summary.noise = noise_info
        if veh is not None:
            summary.vehicle = veh.name
        if lat:
            a = np.array(lat)
            summary.latency_median_s = float(np.median(a))
            summary.latency_p99_s = float(np.percentile(a, 99))
            summary.latency_max_s = float(a.max())
        if upd:
            a = np.array(upd)
            summary.update_median_s = float(np.median(a))
            summary.update_p99_s = float(np.percentile(a, 99))
        if first_sample_wall is not None and last_sample_wall is not None and \
                last_sample_wall > first_sample_wall:
            summary.samples_per_s = summary.estimated / (last_sample_wall - first_sample_wall)
        if warm and obs is None and not summary.reason:
            summary.reason = "ended before the observer was ready"
        if record is not None and len(rec):
            meta = {"source": f"live {url}", "format": "live-mavlink",
                    "clock": "IMU (HIGHRES_IMU.time_usec); t = 0 at the first assembled sample; "
                             "live_time_usec is the vehicle's boot clock",
                    "vehicle": summary.vehicle, "omega_units": (
                        "normalised" if rotor_source == "actuators" else "rad/s"),
                    "thrust_model": asm.actuator_model.description if asm.actuator_model else "",
                    "noise": noise_info, "observer": (obs.describe() if hasattr(obs, "describe")
                                                      else {}),
                    "mass_normalised": "mass-normalised" in summary.vehicle,
                    "summary": {k: v for k, v in summary.to_dict().items() if k not in ("record", "files")}}
            summary.record = rec.write(record, meta)
            summary.files["record"] = summary.record
            summary.files.update(_write_companions(summary.record, veh, obs))
        if own:
            conn.close()
    return summary


# ----------------------------------------------------------------------
# command line


def cmd_live(args) -> int:
    """``aerowrench live``: returns 0; bad input raises :class:`aerowrench.errors.AerowrenchError`."""
    from ..observer import ObserverConfig

    if args.duration is not None and not args.duration > 0:
        raise ParameterError("--duration", f"must be > 0 s, got {args.duration!r}")
    if args.idle_timeout is not None and not args.idle_timeout > 0:
        raise ParameterError("--idle-timeout", f"must be > 0 s, got {args.idle_timeout!r}")
    vehicle = _resolve_vehicle(args.vehicle) if args.vehicle else None
    from_args = getattr(args, "observer_config", None)
    if from_args is not None:  # the CLI's own observer options (add_commands(observer_options=...))
        config = from_args(args)
    else:
        config = ObserverConfig.load(args.observer) if getattr(args, "observer", None) else None
    if args.record:
        suf = Path(args.record).suffix.lower()
        if suf not in (".csv", ".parquet", ".pq"):
            raise ParameterError("--record", f"{args.record!r}: expected a .csv or .parquet file")
    s = run_live(args.mavlink, vehicle, config, duration=args.duration, record=args.record,
                 publish=not args.no_publish, view=not args.no_view, idle_timeout=args.idle_timeout,
                 rotor_source=args.rotor_source, baud=args.baud)
    for line in s.lines():
        print(line)
    if s.estimated == 0 and not s.interrupted:
        raise LogError(f"{args.mavlink}: no sample was estimated ({s.messages} messages received; "
                       f"last status: {s.status or 'nothing received'})")
    return 0


def cmd_replay(args) -> int:
    """``aerowrench replay``: send a PX4 ULog as a MAVLink stream; returns 0."""
    from .mavlink import replay

    if not (args.speed >= 0):
        raise ParameterError("--speed", f"must be >= 0 (0: as fast as possible), got {args.speed!r}")
    try:
        res = replay(args.log, args.mavlink, speed=args.speed)
    except KeyboardInterrupt:
        print("replay interrupted")
        return 0
    for line in res.lines():
        print(line)
    return 0


def add_commands(subparsers, *, observer_options=None, observer_config=None) -> None:
    """Add the ``live`` and ``replay`` subcommands to an argparse ``subparsers`` object.

    ``observer_options(parser)``, if given, adds the observer options to ``live`` instead of its
    own ``--observer FILE``; ``observer_config(args)`` then turns them into an ``ObserverConfig``.
    """
    from ..cli import NONNEG, POSITIVE, _number

    p = subparsers.add_parser(
        "live", help="estimate online from a vehicle's MAVLink stream and publish the estimates back",
        description="Assemble measurements from a PX4/ArduPilot MAVLink stream, run the observer on "
                    "each IMU sample and publish AW_F, AW_M, AW_WIND (DEBUG_VECT) and AW_CONT, "
                    "AW_VALID (NAMED_VALUE_FLOAT). Docs: docs/live.md.")
    p.add_argument("--mavlink", required=True, metavar="URL",
                   help="pymavlink URL: udpin:0.0.0.0:14550, tcp:HOST:PORT, /dev/ttyACM0, ...")
    p.add_argument("--baud", type=_number(int, 1), default=57600, help="serial baud rate (default 57600)")
    p.add_argument("--vehicle", default=None, metavar="PRESET|FILE",
                   help="vehicle preset or TOML file; default: from the stream's PX4 parameters "
                        "(mass-normalised)")
    if observer_options is None:
        p.add_argument("--observer", default=None, metavar="FILE.toml", help="observer configuration file")
    else:
        observer_options(p)
    p.add_argument("--record", default=None, metavar="FILE",
                   help="write samples and estimates to this .csv/.parquet at the end")
    p.add_argument("--duration", type=POSITIVE, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--idle-timeout", dest="idle_timeout", type=POSITIVE, default=None, metavar="S",
                   help="stop when nothing has arrived for S seconds")
    p.add_argument("--rotor-source", dest="rotor_source", choices=("actuators", "esc"),
                   default="actuators",
                   help="rotor speeds from the actuator outputs (PX4 thrust model) or ESC rpm (rad/s)")
    p.add_argument("--no-view", dest="no_view", action="store_true", help="no live terminal view")
    p.add_argument("--no-publish", dest="no_publish", action="store_true",
                   help="do not send the estimates back")
    p.set_defaults(func=cmd_live, observer_config=observer_config)

    p = subparsers.add_parser("replay", help="replay a PX4 ULog as a MAVLink stream (to test 'live')",
                              description="Send a ULog's sensor_combined, vehicle_attitude, "
                                          "vehicle_local_position, actuator_outputs, esc_status and "
                                          "battery_status as MAVLink, paced by their timestamps.")
    p.add_argument("log", help="PX4 .ulg file")
    p.add_argument("--mavlink", required=True, metavar="URL", help="e.g. udpout:127.0.0.1:14550")
    p.add_argument("--speed", type=NONNEG, default=1.0,
                   help="1: real time, 10: ten times faster, 0: as fast as the pacing allows")
    p.set_defaults(func=cmd_replay)
