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

from ..atomic import write_frame, write_json
from ..errors import LogError, ParameterError
from ..observer import Observer, ObserverConfig
from ..sensors import SensorParams
from ..vehicle import PRESETS, VehicleParams, get_preset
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
            raise ParameterError("vehicle", f"{spec!r} is neither a preset ({', '.join(PRESETS)}) nor a file")
        from .identify import read_vehicle_file

        return read_vehicle_file(p)
    v = info.get("vehicle")
    if v is None:
        raise LogError("the log does not describe its vehicle: give --vehicle PRESET or a vehicle file "
                       "(e.g. from 'aerowrench identify')")
    return v


def _robust_sigma(x: np.ndarray) -> np.ndarray:
    d = np.diff(x, axis=0)
    return 1.4826 * np.median(np.abs(d - np.median(d, axis=0)), axis=0) / math.sqrt(2.0)


def sensor_noise_from_log(log) -> SensorParams:
    """White-noise levels of the log's sensors, estimated from first differences (no biases)."""
    rate = 1.0 / float(np.median(np.diff(log.t)))
    acc = float(np.mean(_robust_sigma(log.acc_B)))
    gyr = float(np.mean(_robust_sigma(log.gyro_B)))
    om = float(np.mean(_robust_sigma(log.omega))) if log.omega is not None else 0.0
    return SensorParams(accel_noise_density=acc / math.sqrt(rate), gyro_noise_density=gyr / math.sqrt(rate),
                        omega_noise=om, name="from-log")


def make_observer(log, vehicle: VehicleParams, config: ObserverConfig | None = None) -> Observer:
    """The observer of a log: ``config`` (default :data:`LOG_DEFAULTS`) on the log's clock and noise."""
    cfg = config or LOG_DEFAULTS
    if len(log) < 2:
        raise LogError("the log has fewer than 2 samples")
    dt = float(np.median(np.diff(log.t)))
    sensors = sensor_noise_from_log(log) if cfg.sensor_params() is None else None
    return Observer(cfg, vehicle, dt=dt, sensors=sensors)


def run_observer(log, observer: Observer) -> pd.DataFrame:
    """The observer over a whole log: one row of ``est_*`` / ``det_*`` columns per sample.

    The first sample's step is ``t[1] - t[0]``, each later one ``t[k] - t[k-1]``, as in the
    simulation harness for a uniform clock.
    """
    if log.omega is None:
        raise LogError("the log has no rotor speeds or motor commands: no estimator can run without a "
                       "rotor model")
    t = log.t
    N = len(t)
    cols = observer.columns
    out = np.empty((N, len(cols)))
    observer.reset()
    dt0 = float(t[1] - t[0]) if N > 1 else observer.dt
    for k in range(N):
        dt = float(t[k] - t[k - 1]) if k else dt0
        if not dt > 0:
            raise LogError(f"time does not increase at sample {k} (t = {t[k]})")
        row = observer.step(log.measurement(k), dt).row()
        out[k] = [row[c] for c in cols]
    df = pd.DataFrame(out, columns=cols)
    for c in cols:
        if c.endswith("_flag") or c == "est_valid":
            df[c] = df[c].astype(bool)
    return df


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
    dur = float(log.t[-1] - log.t[0]) if len(log) > 1 else 0.0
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


@dataclass
class OfflineResult:
    log: pd.DataFrame
    metrics: dict
    vehicle: VehicleParams
    files: dict = field(default_factory=dict)

    def summary_lines(self) -> list[str]:
        m = self.metrics
        unit = "N/kg" if m["mass_normalised"] else "N"
        out = [f"{m['source']}: {m['samples']} samples, {m['duration_s']:.1f} s, estimator {m['estimator']}, "
               f"vehicle {m['vehicle']} (forces in {unit})",
               f"  steady flight: max |f_ext| = {m['steady_flight_max_force_frac_weight']:.3f} of weight, "
               f"RMS {m['steady_flight_rms_force_frac_weight']:.3f}",
               f"  on the ground (idle): upward force {m['ground_idle_force_frac_weight']:.3f} of the weight",
               f"  contact flagged on {m['contact_fraction']:.1%} of samples"]
        dropped = {k: v for k, v in (m.get("dropped_samples") or {}).items() if v}
        if dropped:
            out.append("  dropped samples (not finite, implausible or a jump no vehicle makes): "
                       + ", ".join(f"{k} {v}" for k, v in dropped.items())
                       + f"; estimate invalid on {m['invalid_samples']} samples")
        if m.get("wind_median_speed_m_s") is not None:
            out.append(f"  wind: median {m['wind_median_speed_m_s']:.2f} m/s, max "
                       f"{m['wind_max_speed_m_s']:.2f} m/s")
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


def estimate_log(path, vehicle=None, out_dir: Path | None = None, observer: ObserverConfig | None = None,
                 fmt: str = "parquet", figures: bool = True) -> OfflineResult:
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
    """
    from ..sim.metrics import edges
    from . import read_log

    path = Path(path)
    log, info = read_log(path)
    veh = resolve_vehicle(vehicle, info)
    if log.omega is not None and log.omega.shape[1] != veh.n_rotors:
        raise LogError(f"{path}: the log has {log.omega.shape[1]} rotors, vehicle {veh.name!r} has "
                       f"{veh.n_rotors}")
    if len(log) < MIN_SAMPLES:
        raise LogError(f"{path}: {len(log)} samples: at least {MIN_SAMPLES} are needed (the estimators need "
                       "a history, the detectors calibrate on the log's own noise)")
    obs = make_observer(log, veh, observer)
    est = run_observer(log, obs)
    warnings = list(log.meta.get("warnings", [])) + vehicle_warnings(log, veh)
    F = est[["est_f_ext_W_x", "est_f_ext_W_y", "est_f_ext_W_z"]].to_numpy()
    contact = est["det_contact_flag" if "det_contact_flag" in est else "det_chi2_flag"].to_numpy()
    t = log.t
    dt = obs.dt
    W = veh.mass * veh.g
    landed = contact & (F[:, 2] <= -0.5 * W)

    df = log.to_frame() if hasattr(log, "to_frame") else pd.DataFrame({"t": t})
    # a log that already holds estimates (an exported run) gets this observer's instead
    df = pd.concat([df.drop(columns=[c for c in est.columns if c in df.columns]).reset_index(drop=True), est],
                   axis=1)
    df["det_landed_flag"] = landed

    fn = np.linalg.norm(F, axis=1) / W
    noise = obs.sensors
    metrics = {
        "source": str(path), "samples": int(len(t)), "duration_s": float(t[-1] - t[0]),
        "estimator": obs.config.estimator, "vehicle": veh.name,
        "mass_normalised": (bool(info.get("mass_normalised", False)) if vehicle is None
                            else MASS_NORMALISED_TAG in veh.name),
        "observer": obs.describe(),
        "sensor_noise": None if noise is None else {
            "name": noise.name, "accel_std_m_s2": noise.accel_noise_density / math.sqrt(dt),
            "gyro_std_rad_s": noise.gyro_noise_density / math.sqrt(dt), "omega_std": noise.omega_noise},
        "chi2_threshold": obs.chi2_threshold, "false_alarm_rate_per_s": obs.config.false_alarm_rate,
        "min_force_N": obs.min_force, "min_torque_Nm": obs.min_torque,
        "contact_fraction": float(contact.mean()), "landed_fraction": float(landed.mean()),
        **obs.stats(),
        "warnings": warnings,
    }
    # steady flight: more than 1 s from any of our contact transitions, not in contact
    r, f = edges(contact)
    near = np.zeros(len(t), bool)
    for k in np.concatenate([r, f]):
        tk = t[min(k, len(t) - 1)]
        near |= np.abs(t - tk) < 1.0
    steady = ~contact & ~near
    metrics["steady_flight_s"] = float(steady.sum() * dt)
    metrics["steady_flight_max_force_frac_weight"] = float(fn[steady].max()) if steady.any() else math.nan
    metrics["steady_flight_rms_force_frac_weight"] = (float(np.sqrt(np.mean(fn[steady] ** 2)))
                                                      if steady.any() else math.nan)
    with np.errstate(over="ignore", invalid="ignore"):
        om2 = (log.omega ** 2).sum(1) if log.omega is not None else np.zeros(len(t))
    om2 = np.where(np.isfinite(om2), om2, np.nan)
    top = np.nanmax(om2) if np.isfinite(om2).any() else 0.0
    idle = om2 <= 0.05 * top if top > 0 else np.ones(len(t), bool)
    idle &= ~near
    metrics["ground_idle_force_frac_weight"] = float(np.median(-F[idle, 2]) / W) if idle.any() else math.nan
    metrics["ground_idle_contact_fraction"] = float(contact[idle].mean()) if idle.any() else math.nan
    if "est_wind_W_x" in est:
        sp = np.linalg.norm(est[["est_wind_W_x", "est_wind_W_y", "est_wind_W_z"]].to_numpy(), axis=1)
        metrics["wind_median_speed_m_s"] = float(np.median(sp))
        metrics["wind_max_speed_m_s"] = float(np.max(sp))
    if "est_contact_point_B_x" in est:
        c = est[["est_contact_point_B_x", "est_contact_point_B_y", "est_contact_point_B_z"]].to_numpy()
        ok = np.all(np.isfinite(c), axis=1)
        metrics["contact_point_samples"] = int(ok.sum())
        metrics["contact_point_median_B"] = np.median(c[ok], axis=0).tolist() if ok.any() else None

    series = getattr(log, "series", {}) or {}
    if "px4_landed" in series:
        px = np.asarray(series["px4_landed"], dtype=float)
        valid = np.isfinite(px)
        pxb = px > 0.5
        pr, pf = edges(pxb)
        excl = np.zeros(len(t), bool)
        trans = []
        for k in sorted(np.concatenate([pr, pf])):
            if k == 0 or k >= len(t):
                continue
            excl |= np.abs(t - t[k]) <= 0.5
            state = "landed" if pxb[k] else "airborne"
            # our nearest transition into the same state
            ours = [j for j in range(1, len(t)) if landed[j] == pxb[k] and landed[j - 1] != pxb[k]]
            j = min(ours, key=lambda j: abs(t[j] - t[k])) if ours else None
            trans.append({"px4_state": state, "px4_t_s": float(t[k]),
                          "ours_t_s": float(t[j]) if j is not None else math.nan,
                          "delay_s": float(t[j] - t[k]) if j is not None else math.nan})
        use = valid & ~excl
        metrics["px4_agreement"] = float(np.mean(landed[use] == pxb[use])) if use.any() else math.nan
        metrics["transitions"] = trans
        df["px4_landed"] = pxb
    else:
        metrics["px4_agreement"] = None
        metrics["transitions"] = []

    res = OfflineResult(df, metrics, veh)
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        res.files["log"] = write_frame(df, out_dir / f"estimate.{fmt}")
        res.files["metrics"] = write_json(out_dir / "metrics.json", metrics)
        if figures:
            from ..plots import save_run_figures

            unit = "; mass unknown: read N as N/kg" if metrics["mass_normalised"] else ""
            title = f"{path.name} ({obs.config.estimator}{unit})"
            res.files.update(save_run_figures(df, out_dir, title=title))
    return res


@dataclass
class IdentifyOutput:
    result: object
    path: Path

    def summary_lines(self) -> list[str]:
        s = self.result.summary() if hasattr(self.result, "summary") else str(self.result)
        return [*str(s).splitlines(), f"wrote {self.path}"]


def identify_log(path, out: Path, mass: float | None = None) -> IdentifyOutput:
    """Identify the thrust (and drag) model of a log's vehicle and write a vehicle TOML file."""
    from . import read_log
    from .identify import identify, write_vehicle_file

    log, info = read_log(Path(path))
    veh = info.get("vehicle")
    if veh is None:
        raise LogError(f"{path}: identification needs the rotor geometry; CSV/Parquet logs need a vehicle "
                       "file (not supported yet by 'identify')")
    res = identify(log, veh, mass=mass)
    p = write_vehicle_file(res.vehicle, out, identification=res)
    return IdentifyOutput(res, Path(p))
