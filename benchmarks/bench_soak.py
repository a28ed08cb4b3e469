"""Soak: one hour of simulated hover in light turbulence, the online chain running throughout.

The closed loop of :func:`aerowrench.sim.harness.simulate` (built-in plant with aerodynamics,
``realistic`` sensors, the observer with wind estimation and every detector, the tracking
controller), stepped by hand so that nothing is recorded: whatever memory grows, grows in the online
components. The Dryden record of the whole hour is generated before the clock starts (24 bytes per
0.01 s, about 8.6 MB), so that it does not count as growth.

Prints, for the whole run and per 10-minute block: the largest |f̂_ext| and |f̂_contact| (N), the
largest estimation error |f̂_ext - f_ext| (N), the mean estimate of the first and last 10 minutes and
their difference (drift), the false-alarm events of every detector and of the fused contact flag
(there is no contact), and the process's resident memory (and, with ``--tracemalloc``, Python's
traced allocations) at the start, middle and end. ``--json FILE`` also writes the figures as JSON.

Usage: ``python benchmarks/bench_soak.py [--duration 3600] [--wind 3.0] [--seed 0] [--json FILE]``
(about 3-4 min per simulated hour on one core).
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
import tracemalloc

import numpy as np

from aerowrench.aero.wind import ConstantWind, DrydenTurbulence
from aerowrench.atomic import write_json
from aerowrench.control import TrackingController
from aerowrench.experiments.scenarios import find_scenario, load_scenario
from aerowrench.observer import Observer
from aerowrench.plant.dynamics import RigidBodyPlant, hover_state
from aerowrench.sensors import SensorModel
from aerowrench.vehicle import SEED

BLOCK_S = 600.0  # the 10-minute blocks


def rss_mb() -> float:
    """Resident set size now (MB), from /proc (Linux); the peak RSS elsewhere."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=3600.0, help="simulated seconds (default 3600)")
    ap.add_argument("--wind", type=float, default=3.0, help="mean wind speed, m/s (default 3)")
    ap.add_argument("--seed", type=int, default=0, help="random seed of sensors and turbulence")
    ap.add_argument("--tracemalloc", action="store_true", help="also trace Python allocations (slower)")
    ap.add_argument("--json", default=None, metavar="FILE", help="also write the figures as JSON")
    a = ap.parse_args()
    if a.duration < 2 * BLOCK_S:
        ap.error(f"--duration: at least {2 * BLOCK_S:.0f} s (two 10-minute blocks)")

    # the contact-free turbulence scenario's controller and observer (wind estimation, fusion)
    sc = load_scenario(find_scenario("sweep_quiet_turbulence")).with_seed(a.seed)
    cfg = sc.build_config()
    veh = SEED
    dtc, S = cfg.dt_control, cfg.substeps
    K = int(round(a.duration / dtc))
    mean_W = ConstantWind(a.wind, 2.0).velocity_W(np.zeros(1))[0]
    wind = DrydenTurbulence(tuple(mean_W), intensity="light", altitude_m=10.0, seed=a.seed)
    t_phys_block = np.arange(S) * cfg.dt_physics
    wind.velocity_W(np.array([a.duration + 1.0]))  # generate the whole record up front

    from aerowrench.aero.params import aero_preset

    plant = RigidBodyPlant(veh, cfg.dt_physics, aero=aero_preset(veh.name))
    x0, om0 = hover_state(veh, np.array([0.0, 0.0, -1.0]), 0.0)
    plant.reset(x0, om0)
    sensors = SensorModel(cfg.sensors, veh.n_rotors, seed=cfg.seed)
    observer = Observer(cfg.observer, veh, dt=dtc, sensors=cfg.sensors)
    ctrl = TrackingController(veh, cfg.controller_gains)
    ref = (np.array([0.0, 0.0, -1.0]), np.zeros(3), np.zeros(3), 0.0)
    F0 = np.zeros((S, 0, 3))
    P0 = np.zeros((0, 3))
    M0 = np.zeros((S, 3))
    mask0 = np.zeros(0, bool)
    z3 = np.zeros(3)

    if a.tracemalloc:
        tracemalloc.start()
    n_blocks = int(a.duration // BLOCK_S)
    steps_per_block = int(round(BLOCK_S / dtc))
    blocks = []
    names = observer.detector_names
    events = {d: 0 for d in names} | {"contact (fused)": 0}
    prev = {d: False for d in events}
    mem = {}
    cur = None
    wall0 = time.perf_counter()
    for k in range(K):
        t = k * dtc
        if k % steps_per_block == 0 and len(blocks) < n_blocks:
            if blocks:
                print(f"  {t / 60:.0f} min simulated, {time.perf_counter() - wall0:.0f} s", file=sys.stderr)
            cur = {"t0_s": t, "max_f_N": 0.0, "max_f_contact_N": 0.0, "max_err_N": 0.0,
                   "sum_f": np.zeros(3), "sum_fc": np.zeros(3), "sum_err": np.zeros(3),
                   "sum_wind": np.zeros(3), "sum_true_wind": np.zeros(3), "n": 0}
            blocks.append(cur)
        if k == int(round(60.0 / dtc)):  # after a minute: caches, compiled kernels and buffers are in place
            mem["start"] = (t, rss_mb(), tracemalloc.get_traced_memory()[0] / 1e6 if a.tracemalloc else None)
        if k == K // 2:
            mem["middle"] = (t, rss_mb(), tracemalloc.get_traced_memory()[0] / 1e6 if a.tracemalloc else None)
        w_now = wind.velocity_W(t)
        tr = plant.observe(F0[0], F0[0], P0, M0[0], mask0, z3, wind_W=w_now)
        x = tr.x
        meas = sensors.measure(t, dtc, x[0:3], x[3:6], x[6:10], x[10:13], tr.acc_B, tr.omega, tr.power)
        est = observer.step(meas, dtc)
        f_comp, m_comp = (est.f_ext_W, est.m_ext_B) if est.valid else (z3, z3)
        _, _, om_cmd = ctrl(ref, observer.held_measurement, f_comp, m_comp)
        plant.step(om_cmd, F0, F0, P0, M0, wind_W=wind.velocity_W(t + t_phys_block))
        # figures
        flags = {d.name: d.flag for d in est.detectors} | {"contact (fused)": est.contact}
        for d, f in flags.items():
            if f and not prev[d]:
                events[d] += 1
            prev[d] = f
        if cur is not None and k * dtc < n_blocks * BLOCK_S:
            fn = float(np.linalg.norm(est.f_ext_W))
            fc = float(np.linalg.norm(est.f_contact_W))
            err = float(np.linalg.norm(est.f_ext_W - tr.f_ext_W))
            if t >= 5.0:  # past the start-up transient of the filters
                cur["max_f_N"] = max(cur["max_f_N"], fn)
                cur["max_f_contact_N"] = max(cur["max_f_contact_N"], fc)
                cur["max_err_N"] = max(cur["max_err_N"], err)
            cur["sum_f"] += est.f_ext_W
            cur["sum_fc"] += est.f_contact_W
            cur["sum_err"] += est.f_ext_W - tr.f_ext_W
            cur["sum_wind"] += est.wind_W
            cur["sum_true_wind"] += w_now
            cur["n"] += 1
    wall = time.perf_counter() - wall0
    mem["end"] = (K * dtc, rss_mb(), tracemalloc.get_traced_memory()[0] / 1e6 if a.tracemalloc else None)
    peak_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e6  # KiB on Linux

    for b in blocks:
        n = b.pop("n")
        for key in ("sum_f", "sum_fc", "sum_err", "sum_wind", "sum_true_wind"):
            b["mean_" + key[4:]] = (b.pop(key) / n).tolist()
    first, last = blocks[0], blocks[-1]
    drift_f = float(np.linalg.norm(np.subtract(last["mean_f"], first["mean_f"])))
    drift_fc = float(np.linalg.norm(np.subtract(last["mean_fc"], first["mean_fc"])))
    drift_err = float(np.linalg.norm(np.subtract(last["mean_err"], first["mean_err"])))
    out = {
        "simulated_s": K * dtc, "wall_s": wall, "realtime_factor": K * dtc / wall,
        "mean_wind_m_s": a.wind, "turbulence": "Dryden light, 10 m", "seed": a.seed,
        "max_f_ext_N": max(b["max_f_N"] for b in blocks),
        "max_f_contact_N": max(b["max_f_contact_N"] for b in blocks),
        "max_err_N": max(b["max_err_N"] for b in blocks),
        "drift_mean_f_ext_N": drift_f, "drift_mean_f_contact_N": drift_fc, "drift_mean_err_N": drift_err,
        "false_alarm_events": events,
        "memory": {k: {"t_s": v[0], "rss_MB": v[1], "traced_MB": v[2]} for k, v in mem.items()},
        "peak_rss_MB": peak_rss,
        "blocks": blocks,
    }

    print(f"soak: {out['simulated_s']:.0f} s simulated hover, {a.wind} m/s mean wind + light Dryden, "
          f"realistic sensors, {cfg.observer.estimator} estimator + wind EKF ({cfg.observer.wind.method}); "
          f"{wall:.0f} s wall ({out['realtime_factor']:.1f}× real time)")
    print()
    print("| block | max ‖f̂‖ (N) | max ‖f̂_contact‖ (N) | max ‖f̂ − f‖ (N) | mean f̂ (N) | mean f̂ − f (N) "
          "| mean f̂_contact (N) | mean ‖ŵ‖ / ‖w‖ horizontal (m/s) |")
    print("|---|---|---|---|---|---|---|---|")
    for b in blocks:
        mf = ", ".join(f"{v:+.3f}" for v in b["mean_f"])
        mc = ", ".join(f"{v:+.4f}" for v in b["mean_fc"])
        me = ", ".join(f"{v:+.4f}" for v in b["mean_err"])
        mw = (f"{np.linalg.norm(b['mean_wind'][:2]):.2f} / {np.linalg.norm(b['mean_true_wind'][:2]):.2f}")
        print(f"| {b['t0_s'] / 60:.0f}–{(b['t0_s'] + BLOCK_S) / 60:.0f} min | {b['max_f_N']:.3f} | "
              f"{b['max_f_contact_N']:.3f} | {b['max_err_N']:.3f} | {mf} | {me} | {mc} | {mw} |")
    print()
    print(f"max ‖f̂_ext‖ {out['max_f_ext_N']:.3f} N, max ‖f̂_contact‖ {out['max_f_contact_N']:.3f} N, "
          f"max error {out['max_err_N']:.3f} N (after the first 5 s)")
    print(f"drift of the 10-minute mean, first to last block: f̂_ext {drift_f:.4f} N (follows the wind), "
          f"error f̂_ext − f_ext {drift_err:.4f} N, f̂_contact {drift_fc:.4f} N")
    print("false-alarm events (no contact in the run): "
          + ", ".join(f"{k} {v}" for k, v in events.items()))
    print("| memory | t (s) | RSS (MB) | traced (MB) |")
    print("|---|---|---|---|")
    for k, v in mem.items():
        traced = "—" if v[2] is None else f"{v[2]:.2f}"
        print(f"| {k} | {v[0]:.0f} | {v[1]:.1f} | {traced} |")
    print(f"peak RSS {peak_rss:.1f} MB")
    if a.json:
        write_json(a.json, out)
        print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
