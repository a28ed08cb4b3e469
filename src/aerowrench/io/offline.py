"""Estimation and identification on recorded flight logs (PX4 ULog, CSV, Parquet).

The observer of simulated runs (:class:`~aerowrench.observer.Observer`: wrench estimator, wind
estimation and discrimination with an aerodynamic model, detectors, contact localisation) runs
over a :class:`~aerowrench.io.MeasurementLog`, sample by sample, with the time step taken from the
log's own clock.

Contact detection on a real log has no simulated noise model to calibrate against unless the
observer configuration names one, so by default (``noise = "log"``) it uses the log's own sensors:
the white-noise level of the accelerometer, gyro and rotor signals is estimated robustly from
first differences (``σ = 1.4826·MAD(Δx)/√2``), turned into a :class:`SensorParams`, and the
observer's calibration gives the estimate's covariance, hence the chi-square threshold for the
stated false-alarm rate. Without a configuration, the detection floors are 10 % of the weight and
2 % of weight × arm (:data:`LOG_DEFAULTS`): an identified thrust model is only that accurate.

The "landed" verdict compared with PX4's land detector is: contact detected *and* the external
force points up and carries at least half the weight (``f̂_z ≤ -0.5·m·g`` in NED) -- the ground
holds the vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..atomic import write_json
from ..errors import LogError, ParameterError
from ..observer import Observer, ObserverConfig
from ..sensors import SensorParams
from ..sim.schema import MODEL_TERMS
from ..vehicle import PRESETS, VehicleParams, get_preset
from .logstats import LogScan, StreamMetrics
from .ulog import MASS_NORMALISED_TAG

__all__ = ["OfflineResult", "estimate_log", "run_observer", "sensor_noise_from_log", "identify_log",
           "resolve_vehicle", "LOG_DEFAULTS"]

#: The observer configuration of ``aerowrench estimate`` without ``--observer``: noise from the
#: log, detection floors relative to the weight.
LOG_DEFAULTS = ObserverConfig(noise="log", min_force_weight=0.10, min_torque_weight=0.02)


def resolve_vehicle(spec, info: dict) -> VehicleParams:
    """A vehicle from a preset name, a vehicle TOML file, a VehicleParams, or the log itself."""
    if isinstance(spec, VehicleParams):
        return spec
    if spec:
        if spec in PRESETS:
            return get_preset(spec)
        p = Path(spec)
        if not p.exists():
            from ..errors import did_you_mean

            raise ParameterError("vehicle", f"{spec!r} is neither a preset ({', '.join(PRESETS)}) nor a "
                                            f"file{did_you_mean(spec, PRESETS)}")
        from .identify import read_vehicle_file

        return read_vehicle_file(p)
    v = info.get("vehicle")
    if v is None:
        raise LogError("the log does not describe its vehicle: give --vehicle PRESET or a vehicle file "
                       "(e.g. from 'aerowrench identify')")
    return v


def sensor_noise_from_log(log) -> SensorParams:
    """White-noise levels of the log's sensors, estimated from first differences (no biases).

    ``log``: a :class:`~aerowrench.io.MeasurementLog` or the :class:`~aerowrench.io.logstats.LogScan`
    of a streamed one (on at most :data:`~aerowrench.io.logstats.SAMPLE_ROWS` of its differences).
    """
    scan = LogScan.of(log)
    rate = 1.0 / scan.dt_median
    acc, gyr, om = scan.noise_sigmas()
    for name, v in (("meas_acc_B", acc), ("meas_gyro_B", gyr), ("meas_omega (or the motor commands)", om)):
        if not math.isfinite(v):
            raise LogError(f"{name}: no two consecutive finite samples in the log's calibration rows: the "
                           "sensor's noise cannot be estimated")
    return SensorParams(accel_noise_density=acc / math.sqrt(rate), gyro_noise_density=gyr / math.sqrt(rate),
                        omega_noise=om, name="from-log")


def make_observer(log, vehicle: VehicleParams, config: ObserverConfig | None = None, *,
                  aero_model=None) -> Observer:
    """The observer of a log: ``config`` (default :data:`LOG_DEFAULTS`) on the log's clock and noise."""
    cfg = config or LOG_DEFAULTS
    scan = LogScan.of(log)
    if len(scan) < 2:
        raise LogError("the log has fewer than 2 samples")
    dt = scan.dt_median
    sensors = sensor_noise_from_log(scan) if cfg.sensor_params() is None else None
    # rotor speeds from motor commands (not ESC rpm or a measured column): saturation disarms detection
    commanded = log.meta.get("rotor_source") not in (None, "omega", "esc")
    return Observer(cfg, vehicle, dt=dt, sensors=sensors, aero_model=aero_model, commanded_rotors=commanded)


def run_observer(log, observer: Observer, *, chunk_rows: int | None = None, t_before: float | None = None,
                 dt0: float | None = None, first_row: int = 0, reset: bool = True) -> pd.DataFrame:
    """The observer over a whole log: one row of ``est_*`` / ``det_*`` columns per sample.

    The first sample's step is ``t[1] - t[0]``, each later one ``t[k] - t[k-1]``, as in the
    simulation harness for a uniform clock. The chain runs compiled
    (:meth:`~aerowrench.observer.Observer.run`), ``chunk_rows`` samples per call (default: the
    whole log in one call).

    A long log read in blocks continues block after block: ``reset=False`` keeps the observer's
    state, ``t_before`` is the time of the previous block's last sample, ``dt0`` the first
    sample's step of the whole log and ``first_row`` the block's first row (for messages).
    """
    if log.omega is None:
        raise LogError("the log has no rotor speeds or motor commands: no estimator can run without a "
                       "rotor model")
    t = log.t
    N = len(t)
    if reset:
        observer.reset()
    dt = np.empty(N)
    if N:
        dt[1:] = np.diff(t)
        dt[0] = (t[0] - t_before if t_before is not None else
                 dt0 if dt0 is not None else float(t[1] - t[0]) if N > 1 else observer.dt)
    bad = ~(dt > 0)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise LogError(f"time does not increase at sample {first_row + k} (t = {t[k]})")
    rows = int(chunk_rows or max(N, 1))
    arrays = {"t": t, "dt": dt, "acc_B": log.acc_B, "gyro_B": log.gyro_B, "omega": log.omega, "p_W": log.p_W,
              "v_W": log.v_W, "q_WB": log.q_WB, "power": log.power}
    parts = [observer.run({k: (None if v is None else v[i:i + rows]) for k, v in arrays.items()})
             for i in range(0, N, rows)]
    cols = observer.columns
    if len(parts) == 1:  # the columns are fresh arrays: the frame takes them as they are
        return pd.DataFrame(parts[0], columns=cols, copy=False)
    return pd.DataFrame({c: np.concatenate([p[c] for p in parts]) for c in cols}, columns=cols, copy=False)


#: A vehicle whose thrust model gives more than this factor (or less than its inverse) of the thrust
#: the accelerometer shows in the log's flight is reported: wrong vehicle, or wrong units.
THRUST_MISMATCH_FACTOR = 1.3
#: Fewer samples are refused.
MIN_SAMPLES = 10
#: Shorter logs (s) are estimated, with a warning that the noise calibration rests on little data.
MIN_CALIBRATION_S = 5.0


def vehicle_warnings(log, vehicle: VehicleParams) -> list[str]:
    """What a user must hear about a log and the vehicle it is estimated with (printed by ``estimate``).

    - the vehicle's thrust model against the log's own accelerometer: in flight (rotors above half
      their largest speed, specific force within 30 % of g) the rotor thrust per unit mass
      ``Σ k_f ϖ²/m`` should equal the accelerometer's ``|a_z|``; a median ratio beyond
      :data:`THRUST_MISMATCH_FACTOR` means a wrong vehicle file or wrong rotor-speed units;
    - a log shorter than :data:`MIN_CALIBRATION_S`, on which the noise calibration rests on little data.
    """
    out = []
    log = LogScan.of(log)  # its rows: every row of a short log, a uniform sample of a long one
    dur = log.duration
    if dur < MIN_CALIBRATION_S:
        out.append(f"the log lasts {dur:.2f} s: the detectors' noise calibration rests on little data "
                   f"(at least {MIN_CALIBRATION_S:g} s recommended)")
    if log.omega is None:
        return out
    with np.errstate(over="ignore", invalid="ignore"):
        om = np.asarray(log.omega, dtype=float)
        T = vehicle.k_f * np.sum(om * om, axis=1) / vehicle.mass
        az = np.abs(np.asarray(log.acc_B, dtype=float)[:, 2])
        g = vehicle.g
        fly = np.isfinite(T) & np.isfinite(az) & (np.abs(az - g) < 0.3 * g)
        top = np.nanmax(np.where(np.isfinite(om), om, np.nan)) if np.isfinite(om).any() else 0.0
        fly &= np.all(om > 0.5 * top, axis=1) if top > 0 else False
    if fly.sum() >= 50:
        r = float(np.median(T[fly] / az[fly]))
        if not (1.0 / THRUST_MISMATCH_FACTOR <= r <= THRUST_MISMATCH_FACTOR):
            out.append(f"vehicle {vehicle.name!r}: its thrust model gives {r:.3g}× the thrust the log's "
                       "accelerometer shows in flight: a wrong vehicle file or wrong rotor-speed units "
                       "(identify the vehicle from this log with 'aerowrench identify')")
    return out


#: Median wind speed (m/s) above which a flight whose drag was never learnt gets a note: the wind's
#: magnitude then rests on the model's drag (hovering in steady 0-10 m/s of wind, a plant's rotor drag
#: ×0.7 left the adapted wind 1.08 m/s off, docs/wind.md).
DRAG_NOTE_WIND = 3.0


def adaptation_lines(scale: dict, drag_learnt_s: float, wind_median: float | None,
                     drag_learning: bool = True, std: dict | None = None) -> list[str]:
    """What online adaptation learnt, for the ``estimate`` summary: the terms at the log's end (as
    factors on the model, with their 1-sigma as a percentage where ``std`` gives it: a term the
    flight did not teach keeps its prior's) and, where the drag was learnt on no sample of a windy
    flight, why the wind's magnitude then rests on the model."""
    def term(k, v):
        sd = None if std is None else std.get(k)
        return f"{k.replace('_', ' ')} ×{v:.3f}" + ("" if not sd else f" ±{100 * sd:.2g} %")

    terms = ", ".join(term(k, v) for k, v in scale.items())
    out = [f"  model adapted online (at the end; 1-sigma): {terms}" if std else
           f"  model adapted online (at the end): {terms}"]
    if drag_learnt_s > 0:
        out.append(f"    the drag and the inflow term learnt from {drag_learnt_s:.1f} s of manoeuvre")
    elif wind_median is not None and wind_median > DRAG_NOTE_WIND:
        why = "no manoeuvre through the air" if drag_learning else "[wind] adapt_drag is off"
        out.append(f"    the drag was not learnt on this flight ({why}): the wind's magnitude "
                   f"({wind_median:.1f} m/s median) rests on the model's drag; identify the vehicle from "
                   "a calm-air flight ('aerowrench identify') or fly a manoeuvre first")
    return out


@dataclass
class OfflineResult:
    log: pd.DataFrame
    metrics: dict
    vehicle: VehicleParams
    files: dict = field(default_factory=dict)
    #: ``log`` holds every ``log_step``-th row of the log (1: all; see ``estimate_log(keep_rows=)``)
    log_step: int = 1

    def summary_lines(self) -> list[str]:
        m = self.metrics
        unit = "N/kg" if m["mass_normalised"] else "N"
        out = [f"{m['source']}: {m['samples']} samples, {m['duration_s']:.1f} s, estimator {m['estimator']}, "
               f"vehicle {m['vehicle']} (forces in {unit})"]
        if math.isfinite(m["steady_flight_max_force_frac_weight"]):
            out.append(f"  steady flight: max |f_ext| = {m['steady_flight_max_force_frac_weight']:.3f} of "
                       f"weight, RMS {m['steady_flight_rms_force_frac_weight']:.3f}")
        else:
            out.append("  steady flight: none (every sample is within 1 s of a contact transition)")
        if math.isfinite(m["ground_idle_force_frac_weight"]):
            out.append(f"  on the ground (idle): upward force {m['ground_idle_force_frac_weight']:.3f} "
                       "of the weight")
        else:
            out.append("  on the ground (idle): no idle-rotor phase in the log")
        out.append(f"  contact flagged on {m['contact_fraction']:.1%} of samples")
        from .._term import observer_health_lines

        out += observer_health_lines(m, m["samples"])
        if m.get("wind_median_speed_m_s") is not None:
            out.append(f"  wind: median {m['wind_median_speed_m_s']:.2f} m/s, max "
                       f"{m['wind_max_speed_m_s']:.2f} m/s")
        if m.get("model_scale_final") is not None:
            out += adaptation_lines(m["model_scale_final"], m["drag_learnt_s"],
                                    m.get("wind_median_speed_m_s"), m.get("adapt_drag", True),
                                    m.get("model_scale_std_final"))
        if m.get("contact_point_median_B") is not None:
            c = m["contact_point_median_B"]
            out.append(f"  contact point (median, body FRD): ({c[0]:+.3f}, {c[1]:+.3f}, {c[2]:+.3f}) m")
        if m.get("px4_agreement") is not None:
            out.append(f"  agreement with PX4 landed (outside ±0.5 s of its transitions): "
                       f"{m['px4_agreement']:.1%}")
            for tr in m["transitions"]:
                out.append(f"    PX4 {tr['px4_state']} at {tr['px4_t_s']:.2f} s; aerowrench at "
                           f"{tr['ours_t_s']:.2f} s ({tr['delay_s']:+.2f} s)")
        out.append(f"  wrote {', '.join(str(p) for p in self.files.values())}" if self.files else "")
        return [x for x in out if x]

    @property
    def warnings(self) -> list[str]:
        return list(self.metrics.get("warnings", []))


def read_log_declared(path, frame: str | None = None, quat_order: str | None = None,
                      nan_policy: str = "raise"):
    """``read_log`` with the declared conventions (a ULog is NED/FRD, (w, x, y, z) by definition)
    and, for CSV/Parquet, the ``nan_policy`` of :func:`aerowrench.io.tabular.log_from_frame`."""
    from . import read_log

    path = Path(path)
    if path.suffix.lower() == ".ulg":
        for name, v, native in (("--frame", frame, "ned-frd"), ("--quat-order", quat_order, "wxyz")):
            if v is not None and str(v).lower() != native:
                raise ParameterError(name, f"a PX4 ULog is {native} by definition, got {v!r}")
        return read_log(path)
    return read_log(path, frame=frame, quat_order=quat_order, nan_policy=nan_policy)


def resolve_actuator(spec):
    """The ``[actuator]`` model of a vehicle file (None for presets, the log's own vehicle, no table)."""
    if isinstance(spec, str | Path) and spec and spec not in PRESETS and Path(spec).is_file():
        from .identify import read_vehicle_bundle

        return read_vehicle_bundle(spec).actuator
    return None


def _estimator_for_log(log, observer: ObserverConfig | None, notes: list[str]) -> ObserverConfig | None:
    """Momentum for a log without an accelerometer (a note), or a clear refusal of what cannot run."""
    if log.meta.get("has_accelerometer", True):
        return observer
    cfg = observer or LOG_DEFAULTS
    if cfg.estimator == "momentum":
        return observer
    src = log.meta.get("source", "log")
    if observer is None or observer == LOG_DEFAULTS:
        if not log.meta.get("has_velocity", True):
            raise LogError(f"{src}: no accelerometer and no velocity: no estimator can run")
        notes.append(f"the log has no accelerometer: estimator momentum (the {cfg.estimator} estimator "
                     "needs the accelerometer)")
        return cfg.updated(estimator="momentum")
    raise LogError(f"{src}: the log has no accelerometer (meas_acc_B_*): the {cfg.estimator} estimator needs "
                   "it; use --estimator momentum (it needs the velocity, the gyro and the rotor input only)")


#: The result's ``log`` (:class:`OfflineResult`) holds every row of a log up to this many, every k-th row
#: of a longer one (the output file holds them all).
KEEP_ROWS = 20_000
#: The figures of a longer log are drawn from every k-th row, at most about this many.
FIGURE_ROWS = 20_000


def estimate_log(path, vehicle=None, out_dir: Path | None = None, observer: ObserverConfig | None = None,
                 fmt: str = "parquet", figures: bool = True, chunk_rows: int | None = None,
                 keep_rows: int = KEEP_ROWS, *, frame: str | None = None,
                 quat_order: str | None = None, nan_policy: str = "coast") -> OfflineResult:
    """Run the observer over a flight log and (optionally) write the results.

    Parameters
    ----------
    path : str or Path
        ``.ulg``, ``.csv`` or ``.parquet`` (schema: ``t`` + ``meas_*`` columns).
    vehicle : preset name, vehicle TOML path, VehicleParams or None (from the log)
    out_dir : Path, optional
        Where ``estimate.<fmt>``, ``metrics.json`` and figures go.
    observer : ObserverConfig, optional
        Estimator, gains, detectors, aerodynamic model, localisation; default
        :data:`LOG_DEFAULTS`. A configuration whose ``noise`` is None calibrates on the log's noise.
    chunk_rows : int, optional
        Rows per block (default :data:`~aerowrench.io.chunks.CHUNK_ROWS`). A CSV or Parquet log is
        read block by block twice (the noise calibration, then the observer) and its output written
        block by block, so memory stays bounded whatever the log's length.
    keep_rows : int
        The result's ``log`` holds every row of a log up to this many, else every
        ``OfflineResult.log_step``-th row (the output file holds every row; figures are drawn
        from at most about :data:`FIGURE_ROWS` rows).
    frame, quat_order : str, optional
        The log's declared conventions (CSV/Parquet; see :mod:`aerowrench.io.tabular`).
    nan_policy : {"coast", "drop", "raise"}
        Non-finite samples in a CSV/Parquet log's required columns: kept for the observer's
        validity layer, which drops them channel by channel and coasts (default), whole rows
        dropped, or refused (:data:`aerowrench.io.tabular.NAN_POLICIES`).

    A vehicle file's ``[actuator]`` table turns the log's motor commands, PWM or thrust setpoint
    into the equivalent rotor speeds (:func:`aerowrench.io.tabular.apply_actuator_model`; the motor
    lag restarts at each block of a streamed log). A log without an accelerometer runs the
    momentum-based estimator (with a note) unless another one is asked for explicitly (then a
    LogError). The observer's ``wind.model`` may be a vehicle file with an ``[aero]`` table.
    """
    from contextlib import ExitStack

    from .chunks import CHUNK_ROWS, BlockSpool, BlockWriter, table_blocks

    path = Path(path)
    rows = int(chunk_rows or CHUNK_ROWS)
    if rows < 2 or keep_rows < 1:
        raise ParameterError("chunk_rows" if rows < 2 else "keep_rows", "must be at least 2 (rows) / 1")
    from .tabular import apply_actuator_model

    act = resolve_actuator(vehicle)
    if path.suffix.lower() in (".csv", ".parquet", ".pq"):
        info: dict = {}
        veh = resolve_vehicle(vehicle, info)

        # one parse: pass 1 (calibration) spools the validated blocks, pass 2 (observer) reads them back
        spool = BlockSpool()
        log = LogScan()
        for _, blk in table_blocks(path, rows, frame=frame, quat_order=quat_order, nan_policy=nan_policy):
            blk = apply_actuator_model(blk, veh, act)
            log.add(blk)
            spool.put(blk)
            del blk
        blocks = spool.__iter__
    else:
        full, info = read_log_declared(path, frame, quat_order, nan_policy)
        veh = resolve_vehicle(vehicle, info)
        full = apply_actuator_model(full, veh, act)
        log, spool = LogScan.of(full), None

        def blocks():
            return iter([full])

    if log.n_rotors is not None and log.n_rotors != veh.n_rotors:
        raise LogError(f"{path}: the log has {log.n_rotors} rotors, vehicle {veh.name!r} has "
                       f"{veh.n_rotors}")
    if len(log) < MIN_SAMPLES:
        raise LogError(f"{path}: {len(log)} samples: at least {MIN_SAMPLES} are needed (the estimators need "
                       "a history, the detectors calibrate on the log's own noise)")
    notes: list[str] = []
    observer = _estimator_for_log(log, observer, notes)
    aero_model = None
    cfg_w = (observer or LOG_DEFAULTS).wind
    if cfg_w is not None and str(cfg_w.model).lower().endswith(".toml"):
        from .identify import read_vehicle_bundle

        aero_model = read_vehicle_bundle(cfg_w.model).aero_model()
        if aero_model is None:
            raise ParameterError("wind.model", f"{cfg_w.model}: the vehicle file has no [aero] table "
                                 "(identify on a flight with forward flight)")
    obs = make_observer(log, veh, observer, aero_model=aero_model)
    warnings = notes + list(log.meta.get("warnings", [])) + vehicle_warnings(log, veh)
    N, t_first, t_last, dt0 = len(log), log.t_first, log.t_last, log.t_second - log.t_first
    dt = obs.dt
    W = veh.mass * veh.g
    stats = StreamMetrics(W, log.omega2_top, dt)
    del log  # the scan's sampled rows
    step = -(-N // keep_rows)
    fig_step = max(1, N // FIGURE_ROWS)
    kept, fig = [], []
    obs.reset()
    with ExitStack() as stack:
        writer = None
        if out_dir is not None:
            out_dir = Path(out_dir)
            out_dir.mkdir(parents=True, exist_ok=True)
            writer = stack.enter_context(BlockWriter(out_dir / f"estimate.{fmt}"))
        r0, t_before = 0, None
        for blk in blocks():
            est = run_observer(blk, obs, t_before=t_before, dt0=dt0, first_row=r0, reset=False,
                               chunk_rows=rows)
            Fb = est[["est_f_ext_W_x", "est_f_ext_W_y", "est_f_ext_W_z"]].to_numpy()
            cb = est["det_contact_flag" if "det_contact_flag" in est else "det_chi2_flag"].to_numpy()
            lb = cb & (Fb[:, 2] <= -0.5 * W)
            df = blk.to_frame() if hasattr(blk, "to_frame") else pd.DataFrame({"t": blk.t})
            # a log that already holds estimates (an exported run) gets this observer's instead
            df = pd.concat([df.drop(columns=[c for c in est.columns if c in df.columns])
                            .reset_index(drop=True), est], axis=1)
            df["det_landed_flag"] = lb
            series = getattr(blk, "series", {}) or {}
            px = None
            if "px4_landed" in series:
                px = np.asarray(series["px4_landed"], dtype=float)
                df["px4_landed"] = px > 0.5
            with np.errstate(over="ignore", invalid="ignore"):
                om2 = (blk.omega ** 2).sum(1)
            wind = (np.linalg.norm(est[["est_wind_W_x", "est_wind_W_y", "est_wind_W_z"]].to_numpy(), axis=1)
                    if "est_wind_W_x" in est else None)
            cp = (est[["est_contact_point_B_x", "est_contact_point_B_y", "est_contact_point_B_z"]].to_numpy()
                  if "est_contact_point_B_x" in est else None)
            scale = (est[[f"est_model_scale_{c}" for c in MODEL_TERMS]].to_numpy()
                     if "est_model_scale_thrust" in est else None)
            scale_std = (est[[f"est_model_scale_std_{c}" for c in MODEL_TERMS]].to_numpy()
                         if scale is not None else None)
            stats.add(np.asarray(blk.t, dtype=float), Fb, cb, lb, om2, px, wind, cp, scale,
                      None if scale is None else est["est_drag_learnt"].to_numpy(), scale_std)
            if writer is not None:
                writer.write(df)
            # copies: a slice of a block would keep the whole block alive
            kept.append(df if step == 1 else df.iloc[(-r0) % step::step].copy())
            if figures and out_dir is not None and fig_step > 1:
                fig.append(df.iloc[(-r0) % fig_step::fig_step].copy())
            r0 += len(blk)
            t_before = float(blk.t[-1])
            del df, est, blk
    if spool is not None:
        spool.close()
    df = pd.concat(kept, ignore_index=True) if len(kept) > 1 else kept[0].reset_index(drop=True)

    noise = obs.sensors
    metrics = {
        "source": str(path), "samples": int(N), "duration_s": float(t_last - t_first),
        "estimator": obs.config.estimator, "vehicle": veh.name,
        "mass_normalised": (bool(info.get("mass_normalised", False)) if vehicle is None
                            else MASS_NORMALISED_TAG in veh.name),
        "observer": obs.describe(),
        "sensor_noise": None if noise is None else {
            "name": noise.name, "accel_std_m_s2": noise.accel_noise_density / math.sqrt(dt),
            "gyro_std_rad_s": noise.gyro_noise_density / math.sqrt(dt), "omega_std": noise.omega_noise},
        "chi2_threshold": obs.chi2_threshold, "false_alarm_rate_per_s": obs.config.false_alarm_rate,
        "min_force_N": obs.min_force, "min_torque_Nm": obs.min_torque,
        **obs.stats(),
        "warnings": warnings,
    }
    metrics.update(stats.result())
    if "model_scale_final" in metrics:
        metrics["adapt_drag"] = bool(obs.wind_estimator.params.adapt_drag)

    res = OfflineResult(df, metrics, veh, log_step=step)
    if out_dir is not None:
        res.files["log"] = out_dir / f"estimate.{fmt}"
        res.files["metrics"] = write_json(out_dir / "metrics.json", metrics)
        if figures:
            from ..plots import save_run_figures
            from ..plots.figures import enabled_detectors

            unit = "; mass unknown: read N as N/kg" if metrics["mass_normalised"] else ""
            title = f"{path.name} ({obs.config.estimator}{unit})"
            fdf = df if fig_step == 1 else pd.concat(fig, ignore_index=True)
            res.files.update(save_run_figures(fdf, out_dir, title=title,
                                              detectors=enabled_detectors(obs.config)))
    return res


@dataclass
class IdentifyOutput:
    result: object
    path: Path
    figure: Path | None = None
    #: what the log's reader said (rows dropped, series converted, …)
    log_warnings: list = field(default_factory=list)

    @property
    def warnings(self) -> list[str]:
        """The reader's warnings, then the identification's."""
        return [*self.log_warnings, *getattr(self.result, "warnings", ())]

    def summary_lines(self) -> list[str]:
        s = self.result.summary() if hasattr(self.result, "summary") else str(self.result)
        files = [str(self.path)] + ([str(self.figure)] if self.figure is not None else [])
        return [*str(s).splitlines(), f"wrote {', '.join(files)}"]


def identify_log(path, out: Path, mass: float | None = None, *, vehicle=None, frame: str | None = None,
                 quat_order: str | None = None, nan_policy: str = "drop", actuator=None,
                 figures: bool = True) -> IdentifyOutput:
    """Identify a log's vehicle (thrust model and curve, motor lag, drag, torque bias, inertia) and write
    a vehicle TOML file (plus ``<out>.fit.png``, the fit report, with ``figures``).

    Parameters
    ----------
    path : ``.ulg``, ``.csv`` or ``.parquet``
    out : Path
        The vehicle file to write (atomically; nothing is written when identification fails).
    mass : float, optional
        Known mass (kg): thrust in N; else per unit mass.
    vehicle : preset name, vehicle file or VehicleParams, optional
        Geometry, spins and limits (required for CSV/Parquet; a ULog brings PX4's). A vehicle
        file's ``[actuator]`` table declares the input, PWM range and curve shape.
    frame, quat_order : str, optional
        The log's declared conventions (CSV/Parquet).
    nan_policy : {"drop", "raise", "coast"}
        Rows of a CSV/Parquet log with non-finite samples in required columns: left out of the fits
        (``"coast"`` is the same here), or refused.
    actuator : ActuatorModel, optional
        Overrides the vehicle file's actuator table (e.g. ``ActuatorModel.px4(THR_MDL_FAC)``).
    """
    from .identify import fit_figure, identify, write_vehicle_file

    log, info = read_log_declared(path, frame, quat_order, "drop" if nan_policy == "coast" else nan_policy)
    if vehicle is not None:
        veh = resolve_vehicle(vehicle, info)
        if actuator is None:
            actuator = resolve_actuator(vehicle)
    else:
        veh = info.get("vehicle")
    if veh is None:
        raise LogError(f"{path}: identification needs the rotor geometry: give --vehicle PRESET or a vehicle "
                       "file (CSV/Parquet logs do not carry it)")
    res = identify(log, veh, mass=mass, actuator=actuator)
    out = Path(out)
    p = write_vehicle_file(res.vehicle, out, identification=res)
    fig = fit_figure(res, out.with_name(out.name + ".fit.png")) if figures else None
    return IdentifyOutput(res, Path(p), fig, list(log.meta.get("warnings", [])))
