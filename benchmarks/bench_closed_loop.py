"""Closed-loop speed of aerowrench: plant + sensors + estimator + detectors + controller.

Usage::

    python benchmarks/bench_closed_loop.py [--out FILE.json]
                                           [--duration 20] [--repeat 3]

Measures, after a JIT warm-up (the numba plant kernel compiles once and is cached):

- the full closed loop through :func:`aerowrench.sim.harness.simulate` on a seed-preset
  hover with a 5 N push (1 kHz physics, 100 Hz control, hybrid estimator, realistic
  sensors): microseconds per physics step and per control step, and the real-time factor
  (simulated seconds per wall-clock second). The loop time is ``SimResult.info
  ["wall_time_s"]``, which excludes the one-off noise calibration of the chi-square
  detector (reported separately);
- each estimator's ``update`` on one :class:`~aerowrench.sensors.Measurement` (timeit);
- the plant alone: one control period of 10 physics steps through
  :class:`~aerowrench.plant.dynamics.RigidBodyPlant` (per physics step, Python call included),
  and the bare kernel over many steps in one call;
- the sensor model, the controller and the two detectors, one call each (timeit).

Aim (issue 2): the full closed loop at 1 kHz physics runs at least 20x faster than real time.
Prints a table and writes the figures as JSON (atomically: write, then rename).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np

AIM_REALTIME_FACTOR = 20.0


def write_json_atomic(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(obj, fh, indent=2)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def per_call_us(fn, number: int, repeat: int = 5) -> float:
    """Best-of-``repeat`` mean time of one call, microseconds."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def bench(duration: float, repeat: int) -> dict:
    from aerowrench.contact.detection import Chi2Detector, SeedDetector, calibrate_noise
    from aerowrench.control.tracking import SEED_GAINS, TrackingController
    from aerowrench.control.trajectories import Hover
    from aerowrench.estimation.wrench import ESTIMATORS, EstimatorGains, make_estimator
    from aerowrench.observer import Observer, ObserverConfig
    from aerowrench.plant.disturbances import Box, PointForce
    from aerowrench.plant.dynamics import RigidBodyPlant, hover_state, integrate
    from aerowrench.sensors import REALISTIC, SensorModel
    from aerowrench.sim.harness import SimConfig, simulate
    from aerowrench.vehicle import SEED

    v = SEED
    dt_p, dt_c = 1e-3, 1e-2
    S = int(round(dt_c / dt_p))
    push = [PointForce((5.0, 0.0, 0.0), profile=Box(1.0, duration / 2), kind="wind")]
    cfg = SimConfig(duration=duration, dt_physics=dt_p, dt_control=dt_c,
                    observer=ObserverConfig(estimator="hybrid"), sensors=REALISTIC, seed=0)

    # warm-up: JIT compile (or load the cache) and touch every code path once
    simulate(v, Hover(), push, SimConfig(duration=0.5, dt_physics=dt_p, dt_control=dt_c))

    t0 = time.perf_counter()
    cov = calibrate_noise(cfg.estimator, v, cfg.sensors, cfg.estimator_gains, dt_c)
    calib_s = time.perf_counter() - t0

    loops = []
    for _ in range(repeat):
        r = simulate(v, Hover(), push, cfg, noise_covariance=cov)
        loops.append(r.info["wall_time_s"])
    loop_s = statistics.median(loops)
    best_s = min(loops)
    K = r.info["steps"]

    # per-component timings on realistic hover samples ---------------------------------
    x0, om0 = hover_state(v)
    sens = SensorModel(REALISTIC, v.n_rotors, seed=1)
    acc0 = np.array([0.0, 0.0, -v.g])

    def measure():
        return sens.measure(0.0, dt_c, x0[0:3], x0[3:6], x0[6:10], x0[10:13], acc0, om0)

    meas = measure()
    est_us = {}
    for kind in ESTIMATORS:
        est = make_estimator(kind, v, EstimatorGains())
        est.update(meas, dt_c)
        est_us[kind] = per_call_us(lambda est=est: est.update(meas, dt_c), number=2000)

    ctrl = TrackingController(v, SEED_GAINS)
    ref = Hover().sample(np.zeros(1))
    ref = tuple(a[0] for a in ref)
    z3 = np.zeros(3)
    ctrl_us = per_call_us(lambda: ctrl(ref, meas, z3, z3), number=2000)
    sensor_us = per_call_us(measure, number=2000)
    seed_det = SeedDetector()
    chi2_det = Chi2Detector(cov, dt_c)
    det_us = per_call_us(lambda: (seed_det.update(z3, z3, z3), chi2_det.update(z3, z3, z3)),
                         number=5000)
    obs = Observer(cfg.observer, v, dt=dt_c, sensors=cfg.sensors, noise_covariance=cov)
    clock = iter(range(10**9))

    def observe():  # a fresh time stamp each call: the observer drops samples whose time does not advance
        return obs.step(dataclasses.replace(meas, t=next(clock) * dt_c), dt_c)

    observe()
    observer_us = per_call_us(observe, number=2000)

    plant = RigidBodyPlant(v, dt_p)
    plant.reset(x0, om0)
    D = 1
    FW = np.zeros((S, D, 3))
    FB = np.zeros((S, D, 3))
    PB = np.zeros((D, 3))
    MB = np.zeros((S, 3))
    truth = np.array([False])
    plant_step_us = per_call_us(lambda: plant.step(om0, FW, FB, PB, MB), number=2000) / S
    plant_obs_us = per_call_us(lambda: plant.observe(FW[0], FB[0], PB, MB[0], truth, z3),
                               number=2000)

    N_k = 20_000
    xk, ok = x0[None].copy(), om0[None].copy()
    FWk, FBk = np.zeros((1, N_k, D, 3)), np.zeros((1, N_k, D, 3))
    MBk = np.zeros((1, N_k, 3))
    integrate(xk, ok, om0[None], dt_p, v, FWk[:, :10], FBk[:, :10], PB, MBk[:, :10])
    kernel_us = min(timeit.repeat(
        lambda: integrate(xk, ok, om0[None], dt_p, v, FWk, FBk, PB, MBk), number=1, repeat=5
    )) / N_k * 1e6

    rtf = duration / loop_s
    return {
        "benchmark": "closed_loop",
        "scenario": {
            "vehicle": v.name, "trajectory": "hover", "duration_s": duration,
            "disturbance": "5 N world-x push at the CoM from 1 s to duration/2",
            "dt_physics_s": dt_p, "dt_control_s": dt_c, "estimator": cfg.estimator,
            "sensors": cfg.sensors.name, "detectors": ["seed", "chi2"],
        },
        "repeats": repeat,
        "loop_wall_s": loops,
        "closed_loop_us_per_physics_step": loop_s / (K * S) * 1e6,
        "closed_loop_us_per_control_step": loop_s / K * 1e6,
        "closed_loop_best_us_per_physics_step": best_s / (K * S) * 1e6,
        "realtime_factor": rtf,
        "realtime_factor_best": duration / best_s,
        "noise_calibration_s": calib_s,
        "estimator_update_us": est_us,
        "controller_step_us": ctrl_us,
        "sensor_measure_us": sensor_us,
        "detectors_update_us": det_us,
        "observer_step_us": observer_us,
        "plant_us_per_physics_step": plant_step_us,
        "plant_observe_us": plant_obs_us,
        "plant_kernel_us_per_physics_step": kernel_us,
        "aim_realtime_factor": AIM_REALTIME_FACTOR,
        "meets_aim": bool(rtf >= AIM_REALTIME_FACTOR),
        "machine": {
            "python": platform.python_version(), "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(), "numpy": np.__version__,
            "numba": __import__("numba").__version__,
        },
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def print_table(res: dict) -> None:
    rows = [
        ("closed loop, per physics step (1 kHz)", f"{res['closed_loop_us_per_physics_step']:.2f} µs"),
        ("closed loop, per control step (100 Hz)", f"{res['closed_loop_us_per_control_step']:.1f} µs"),
        ("real-time factor (median of repeats)",
         f"{res['realtime_factor']:.1f}x  (aim >= {res['aim_realtime_factor']:.0f}x: "
         f"{'met' if res['meets_aim'] else 'NOT met'})"),
        ("real-time factor (best)", f"{res['realtime_factor_best']:.1f}x"),
    ]
    rows += [(f"estimator update: {k}", f"{u:.1f} µs") for k, u in res["estimator_update_us"].items()]
    rows += [
        ("controller step", f"{res['controller_step_us']:.1f} µs"),
        ("sensor measurement", f"{res['sensor_measure_us']:.1f} µs"),
        ("detectors (seed + chi2)", f"{res['detectors_update_us']:.1f} µs"),
        ("observer step (estimator + detectors, no wind)", f"{res['observer_step_us']:.1f} µs"),
        ("plant alone, per physics step (10-step calls)", f"{res['plant_us_per_physics_step']:.2f} µs"),
        ("plant observe (truth), per control step", f"{res['plant_observe_us']:.1f} µs"),
        ("plant kernel only, per physics step", f"{res['plant_kernel_us_per_physics_step']:.3f} µs"),
        ("noise calibration (once per run)", f"{res['noise_calibration_s'] * 1e3:.0f} ms"),
    ]
    try:
        from rich.console import Console
        from rich.table import Table
    except ImportError:  # plain fallback
        w = max(len(a) for a, _ in rows)
        for a, b in rows:
            print(f"{a:<{w}}  {b}")
        return
    t = Table(title=f"aerowrench closed loop ({res['scenario']['duration_s']:g} s hover, "
                    f"{res['scenario']['estimator']}, {res['machine']['cpu_count']} CPUs)")
    t.add_column("what")
    t.add_column("time", justify="right")
    for a, b in rows:
        t.add_row(a, b)
    Console().print(t)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="JSON output path (default: none written)")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=3, help="closed-loop runs (median reported)")
    a = ap.parse_args(argv)
    if a.duration <= 1.0 or a.repeat < 1:
        ap.error("--duration must be > 1 s and --repeat >= 1")
    res = bench(a.duration, a.repeat)
    print_table(res)
    if a.out is not None:
        write_json_atomic(a.out, res)
        print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
