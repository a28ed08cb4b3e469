"""Steady-wind accuracy of the online wind estimators, per method.

Each case hovers the vehicle (aerodynamic plant, realistic sensors) in a constant wind of a
given speed and direction; the estimate is averaged over the last ``average_s`` seconds and
compared with the truth. Speed error is ``|ŵ| - |w|``; direction error is the horizontal angle
between estimate and truth, counted only above 2 m/s (below it the direction means little).
"""

from __future__ import annotations

import math

import numpy as np

from ..aero.wind import ConstantWind
from ..control.tracking import ControllerGains
from ..control.trajectories import Hover
from ..observer import ObserverConfig
from ..sim.harness import SimConfig, simulate
from ..vehicle import get_preset
from .scenarios import models_dir

__all__ = ["steady_wind_case", "steady_wind_table", "summarise", "format_table"]

GAINS = ControllerGains(kp=(4, 4, 4), kv=(5, 5, 8), kR=(400, 400, 100), kw=(40, 40, 20))


def steady_wind_case(args) -> dict:
    """One case ``(vehicle, method, speed, direction_from, duration, average_s, seed, model_path)``."""
    vname, method, speed, dirn, duration, avg, seed, model_path = args
    veh = get_preset(vname)
    obs = ObserverConfig(k_f=5.0, k_m=6.0, wind={"model": str(model_path), "method": method})
    cfg = SimConfig(duration=duration, controller_gains=GAINS, observer=obs, seed=seed)
    wind = ConstantWind(speed, dirn)
    r = simulate(veh, Hover((0.0, 0.0, -1.0)), [], cfg, wind=wind)
    L = r.log[r.log.t >= duration - avg]
    est = L[["est_wind_W_x", "est_wind_W_y", "est_wind_W_z"]].to_numpy().mean(0)
    true = np.asarray(wind.velocity_W(np.zeros(1))[0])
    d = math.degrees(abs(math.remainder(math.atan2(est[1], est[0]) - math.atan2(true[1], true[0]),
                                        2 * math.pi)))
    return {"method": method, "speed": speed, "direction_from": dirn,
            "speed_err": float(np.linalg.norm(est) - np.linalg.norm(true)),
            "vector_err": float(np.linalg.norm(est - true)),
            "direction_err_deg": d if speed > 2.0 else math.nan,
            "false_alarm": bool(r.log["det_contact_flag"].any())}


def steady_wind_table(vehicle: str = "seed", methods=("power", "force", "mlp", "fusion"),
                      speeds=(0.0, 2.0, 4.0, 6.0, 8.0, 10.0), directions: int = 8, duration: float = 8.0,
                      average_s: float = 3.0, workers: int = 1, model_path=None) -> list[dict]:
    """All cases; returns one row per case (see :func:`steady_wind_case`)."""
    path = str(model_path or models_dir() / f"{vehicle}.aero.npz")
    jobs = [(vehicle, m, float(s), 2 * math.pi * k / directions, duration, average_s, 100 + i, path)
            for m in methods for i, (s, k) in enumerate((s, k) for s in speeds for k in range(directions))]
    from .sweep import pool_map  # stops its workers on Ctrl-C / SIGTERM

    return pool_map(steady_wind_case, jobs, workers)


def summarise(rows: list[dict]) -> list[dict]:
    """Per method: speed RMSE (all speeds), RMS and max direction error above 2 m/s."""
    out = []
    for m in dict.fromkeys(r["method"] for r in rows):
        rs = [r for r in rows if r["method"] == m]
        se = np.array([r["speed_err"] for r in rs])
        ve = np.array([r["vector_err"] for r in rs])
        de = np.array([r["direction_err_deg"] for r in rs if math.isfinite(r["direction_err_deg"])])
        out.append({"method": m, "cases": len(rs), "speed_rmse_m_s": float(np.sqrt(np.mean(se**2))),
                    "vector_rmse_m_s": float(np.sqrt(np.mean(ve**2))),
                    "direction_rms_deg": float(np.sqrt(np.mean(de**2))) if de.size else math.nan,
                    "direction_max_deg": float(de.max()) if de.size else math.nan,
                    "false_alarm_cases": int(sum(r["false_alarm"] for r in rs))})
    return out


def format_table(summary: list[dict]) -> str:
    """A Markdown table of :func:`summarise`."""
    lines = ["| method | cases | speed RMSE (m/s) | vector RMSE (m/s) | direction RMS / max above 2 m/s (°) "
             "| cases with a false contact |", "|---|---|---|---|---|---|"]
    for s in summary:
        lines.append(f"| {s['method']} | {s['cases']} | {s['speed_rmse_m_s']:.3f} | "
                     f"{s['vector_rmse_m_s']:.3f} | {s['direction_rms_deg']:.1f} / "
                     f"{s['direction_max_deg']:.1f} | {s['false_alarm_cases']} |")
    return "\n".join(lines)
