"""Identify a RotorPy vehicle from its own calm flights, then tell wind from pushes on held-out flights.

RotorPy (``pip install 'aerowrench[rotorpy]'``) is a plant that shares nothing with ours: its own
dynamics, aerodynamics (rotor drag, parasitic drag, translational lift), controller and frames
(ENU/FLU). Its flights are logged in our CSV schema with their frame declared
(:mod:`aerowrench.plant.rotorpy`), read back through :func:`aerowrench.io.tabular.read_table`
(converted to NED/FRD there), and then:

1. **identify** on calm flights (a hover, circles at 3 and 6 m/s; airspeed = ground velocity): the
   thrust coefficient with the known mass, rotor and body drag, and the vertical terms (axial rotor
   drag, translational lift) (:func:`aerowrench.io.identify.identify`, the library behind
   ``aerowrench identify``), written as one vehicle file with its ``[aero]``;
2. **estimate** on held-out flights in 0-8 m/s of steady wind with pushes of 10-50 % of the weight
   (horizontal, 1.5 s each), with the identified vehicle and aerodynamic model (force-based wind
   estimation: RotorPy models no motor power);
3. print the wind speed RMSE (est. vs true, after 3 s, farther than 0.5 s before and 2 s after every
   push; also of the horizontal speed alone), the false-contact seconds
   in contact-free wind (the fused contact flag farther than 0.5 s from every push) and the share
   of pushes flagged within 0.3 s (all, and those of at least 15 % of the weight).

Usage::

    python examples/rotorpy_cross_plant.py [--out runs/rotorpy_cross_plant] [--workers 2] [--json F]
"""

from __future__ import annotations

import argparse
import math
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

from aerowrench.atomic import write_json
from aerowrench.io.identify import identify, read_vehicle_bundle, write_vehicle_file
from aerowrench.io.offline import run_observer, sensor_noise_from_log
from aerowrench.io.tabular import read_table
from aerowrench.observer import Observer, ObserverConfig
from aerowrench.plant import rotorpy as rp
from aerowrench.sim.metrics import edges, flag_figures

VEHICLE = "hummingbird"
#: held-out flights: (wind speed m/s, wind from rad, push fractions of the weight, push seed)
HELD_OUT = [(0.0, 0.0, (0.10, 0.30), 1), (2.0, 1.0, (0.50, 0.20), 2), (4.0, 2.5, (0.40, 0.15), 3),
            (6.0, 4.0, (0.25, 0.50), 4), (8.0, 5.5, (0.15, 0.35), 5)]
PUSH_STARTS = (8.0, 13.0)
PUSH_S = 1.5
FLIGHT_S = 18.0
SETTLE_S = 3.0
DETECT_S = 0.3
TOL_S = 0.5


def _fly(job):
    kind, kw, path = job
    df = rp.fly(VEHICLE, **kw)
    rp.write_log(df, path)
    return kind, str(path)


def _jobs(out: Path, mass: float, g: float):
    jobs = [("calm", dict(duration=10.0, trajectory="hover", seed=100), out / "calm_hover.csv"),
            ("calm", dict(duration=25.0, trajectory="circle", speed=3.0, seed=101), out / "calm_circle.csv"),
            ("calm", dict(duration=25.0, trajectory="circle", speed=6.0, radius=10.0, seed=102),
             out / "calm_circle_fast.csv")]
    for i, (ws, wdir, fracs, seed) in enumerate(HELD_OUT):
        rng = np.random.default_rng(seed)
        pushes = []
        for t0, fr in zip(PUSH_STARTS, fracs, strict=True):
            a = rng.uniform(0, 2 * math.pi)
            f = fr * mass * g
            pushes.append(rp.Push(t0, t0 + PUSH_S, (f * math.cos(a), f * math.sin(a), 0.0)))
        # wind *from* wdir (meteorological): the air moves towards wdir + pi
        wind = (-ws * math.cos(wdir), -ws * math.sin(wdir), 0.0)
        jobs.append(("held", dict(duration=FLIGHT_S, wind_W=wind, pushes=pushes, seed=200 + i),
                     out / f"held_{i}_wind{ws:g}.csv"))
    return jobs


def _concat(paths) -> Path:
    """Calm flights back to back in one log (time shifted; identification needs no continuity)."""
    dfs, t0 = [], 0.0
    for p in paths:
        with open(p, encoding="utf-8") as fh:
            first = fh.readline()
        d = pd.read_csv(p, skiprows=1)
        d["t"] += t0
        t0 = float(d["t"].iloc[-1]) + 0.01
        dfs.append(d)
    out = Path(paths[0]).with_name("calm.csv")
    df = pd.concat(dfs, ignore_index=True)
    with open(out, "w", encoding="utf-8", newline="") as fh:
        fh.write(first)
        df.to_csv(fh, index=False, lineterminator="\n")
    return out


def evaluate(path: Path, bundle) -> dict:
    """Wind and contact figures of one held-out flight with the identified vehicle and model."""
    log = read_table(path)
    veh = bundle.vehicle
    # the identified [aero] table is the observer's aerodynamic model (``wind.model`` names it only)
    cfg = ObserverConfig(estimator="hybrid", k_f=5.0, k_m=6.0,
                         wind={"model": "identified [aero] of vehicle.toml", "method": "force"})
    obs = Observer(cfg, veh, dt=float(np.median(np.diff(log.t))), sensors=sensor_noise_from_log(log),
                   aero_model=bundle.aero_model())
    est = run_observer(log, obs)
    t = log.t
    truth = log.series
    w_true = rp.enu_to_ned(np.stack([truth[f"true_wind_W_{c}"] for c in "xyz"], axis=1))
    contact = np.asarray(truth["true_contact"]).astype(bool)
    w_est = est[["est_wind_W_x", "est_wind_W_y", "est_wind_W_z"]].to_numpy()
    near = np.zeros(len(t), bool)
    r, f = edges(contact)
    for a, b in zip(r, f, strict=True):
        near |= (t >= t[a] - TOL_S) & (t < t[b - 1] + 2.0)
    sel = (t >= SETTLE_S) & ~near
    sp_err = np.linalg.norm(w_est[sel], axis=1) - np.linalg.norm(w_true[sel], axis=1)
    h_err = np.linalg.norm(w_est[sel, :2], axis=1) - np.linalg.norm(w_true[sel, :2], axis=1)
    flag = est["det_contact_flag"].to_numpy()
    ff = flag_figures(t, flag, contact, TOL_S)
    pushes = []
    F = np.stack([truth[f"true_f_contact_W_{c}"] for c in "xyz"], axis=1)
    for a, _b in zip(r, f, strict=True):
        hit = np.flatnonzero(flag[a:a + int(round(DETECT_S / 0.01)) + 1])
        pushes.append({"onset_s": float(t[a]), "force_N": float(np.linalg.norm(F[a])),
                       "frac_weight": float(np.linalg.norm(F[a]) / (veh.mass * veh.g)),
                       "detected_within_0.3s": bool(hit.size), "latency_s": float(hit[0] * 0.01)
                       if hit.size else math.inf})
    return {"log": str(path), "wind_speed_m_s": float(np.median(np.linalg.norm(w_true, axis=1))),
            "wind_speed_rmse_m_s": float(np.sqrt(np.mean(sp_err**2))),
            "wind_speed_bias_m_s": float(np.mean(sp_err)),
            "horizontal_wind_speed_rmse_m_s": float(np.sqrt(np.mean(h_err**2))),
            "false_contact_s": ff["false_flag_s"], "false_stretches": ff["false_stretches"],
            "contact_free_s": ff["exposure_s"],
            "flag_fraction_before_pushes": float(flag[(t >= SETTLE_S) & (t < PUSH_STARTS[0])].mean()),
            "release_s": ff["release_s"], "pushes": pushes}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="runs/rotorpy_cross_plant", help="folder for the logs and files")
    ap.add_argument("--workers", type=int, default=2, help="processes flying RotorPy (default 2)")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    ap.add_argument("--reuse", action="store_true", help="fly only the flights missing from --out")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    geometry = rp.vehicle_from_rotorpy(VEHICLE)
    t0 = time.perf_counter()
    jobs = _jobs(out, geometry.mass, geometry.g)
    todo = [j for j in jobs if not (a.reuse and j[2].exists())]
    with ProcessPoolExecutor(max_workers=a.workers) as ex:
        list(ex.map(_fly, sorted(todo, key=lambda j: -j[1]["duration"])))
    done = [(k, str(p)) for k, _, p in jobs]
    fly_s = time.perf_counter() - t0
    calm = _concat(sorted(p for k, p in done if k == "calm"))
    held = sorted(Path(p) for k, p in done if k == "held")

    # 1. identification on the calm flights (mass known: k_f in N/(rad/s)²)
    res = identify(read_table(calm), geometry, mass=geometry.mass)
    vfile = write_vehicle_file(res.vehicle, out / "vehicle.toml", identification=res)
    bundle = read_vehicle_bundle(vfile)
    p = rp.rotorpy_params(VEHICLE)
    ident = {"k_f": bundle.vehicle.k_f, "k_f_rotorpy": p["k_eta"],
             "aero": ({k: bundle.aero.get(k)
                       for k in ("d_xy", "cd_area", "d_z", "k_inflow", "residual_force_N")}
                      if bundle.aero else None),
             "rotorpy": {"k_d": p["k_d"], "k_z": p["k_z"], "k_h": p["k_h"],
                         "c_D": [p["c_Dx"], p["c_Dy"], p["c_Dz"]]},
             "warnings": list(getattr(res, "warnings", []))}

    # 2.-3. held-out flights
    rows, failed = [], []
    for h in held:
        try:
            rows.append(evaluate(h, bundle))
        except np.linalg.LinAlgError as e:  # reported, not hidden: the flight is left out of the figures
            failed.append({"log": str(h), "error": f"{type(e).__name__}: {e}"})
    pushes = [x for r in rows for x in r["pushes"]]
    big = [x for x in pushes if x["frac_weight"] >= 0.15 - 1e-9]
    summary = {
        "vehicle": VEHICLE, "identification": ident, "flights": rows, "failed_flights": failed,
        "wind_speed_rmse_m_s": float(np.sqrt(np.mean([r["wind_speed_rmse_m_s"] ** 2 for r in rows]))),
        "horizontal_wind_speed_rmse_m_s": float(np.sqrt(np.mean([r["horizontal_wind_speed_rmse_m_s"] ** 2
                                                                  for r in rows]))),
        "false_contact_s": float(sum(r["false_contact_s"] for r in rows)),
        "contact_free_s": float(sum(r["contact_free_s"] for r in rows)),
        "pushes": len(pushes),
        "pushes_detected_within_0.3s": sum(x["detected_within_0.3s"] for x in pushes),
        "pushes_ge15_detected_within_0.3s": f"{sum(x['detected_within_0.3s'] for x in big)} of {len(big)}",
        "fly_wall_s": fly_s,
    }
    print(f"RotorPy {VEHICLE}: identified on {calm.name} (hover 10 s, circles at 3 and 6 m/s 25 s each, "
          "calm air)")
    print(f"  k_f {ident['k_f']:.4g} N/(rad/s)² (RotorPy k_eta {p['k_eta']:.4g}); aero {ident['aero']} "
          f"(RotorPy k_d {p['k_d']:.3g}, c_D {p['c_Dx']:.3g}/{p['c_Dz']:.3g}; its axial drag "
          f"k_z {p['k_z']:.3g} and translational lift k_h {p['k_h']:.3g}, which the model has in other "
          "forms, are carried by d_z and k_inflow)")
    print("held-out flights (force-based wind estimation with the identified model; fused contact flag):")
    print("  wind (m/s) | wind speed RMSE (m/s) | bias (m/s) | horizontal speed RMSE (m/s) "
          "| false contact (s) | flag up before pushes | pushes: % weight -> detected within 0.3 s")
    for r in rows:
        ps = ", ".join(f"{100 * x['frac_weight']:.0f} % -> {'yes' if x['detected_within_0.3s'] else 'no'}"
                       for x in r["pushes"])
        print(f"  {r['wind_speed_m_s']:.1f} | {r['wind_speed_rmse_m_s']:.3f} | "
              f"{r['wind_speed_bias_m_s']:+.3f} | {r['horizontal_wind_speed_rmse_m_s']:.3f} | "
              f"{r['false_contact_s']:.2f} | "
              f"{100 * r['flag_fraction_before_pushes']:.0f} % | {ps}")
    print(f"overall: wind speed RMSE {summary['wind_speed_rmse_m_s']:.3f} m/s (horizontal "
          f"{summary['horizontal_wind_speed_rmse_m_s']:.3f} m/s); false-contact "
          f"{summary['false_contact_s']:.2f} s in contact-free wind; pushes >= 15 % of the weight detected "
          f"within 0.3 s: {summary['pushes_ge15_detected_within_0.3s']} (all pushes: "
          f"{summary['pushes_detected_within_0.3s']} of {summary['pushes']})")
    for fl in failed:
        print(f"  observer failed on {Path(fl['log']).name}: {fl['error']} (left out of the figures above)")
    if a.json:
        write_json(a.json, summary)
        print(f"wrote {a.json}")
    return summary


if __name__ == "__main__":
    main()
