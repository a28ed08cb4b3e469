"""Closed-loop speed of aerowrench: plant + sensors + estimator + detectors + controller.

Usage::

    python benchmarks/bench_closed_loop.py [--out FILE.json] [--duration 20] [--repeat 3]
                                           [--batch 1000] [--batch-duration 2 10]
                                           [--rotorpy-duration 10] [--no-rotorpy]

The flight: the seed preset (0.5 kg) hovering at 1 m, pushed at the CoM by 25 % of its weight
(1.23 N, world x) from 1 s (a quarter of a shorter flight) to half the flight; 1 kHz physics,
100 Hz control, hybrid estimator, realistic sensors, seed and chi-square detectors; with wind
estimation off (calm air) and on (3 m/s steady wind, the fusion wind filter, five detectors).
Measured, after a JIT warm-up (the numba kernels compile once and are cached on disk), as the
median of ``--repeat`` runs, in CPU and wall time:

- the compiled closed loop (:func:`aerowrench.sim.simulate` with ``compiled=True``,
  :mod:`aerowrench.sim.compiled`): the whole call (log and metrics included) and the kernel alone;
- the same flight on the Python path (the readable reference), and the speed-up;
- RotorPy (optional extra) flying its ``hummingbird`` (0.5 kg) on the same flight (same push and
  wind, its SE(3) controller, its defaults: ``solve_ivp`` per 10 ms step) in this process, and
  aerowrench's speed against it per simulated second; then both run alternately (at least 5
  pairs) and the median of the pairs' ratios, which the machine's other work weighs on alike;
- a batch: ``--batch`` vehicles (different seeds, pushes and masses) in one
  :func:`aerowrench.sim.compiled.simulate_batch` call on every core: vehicle-physics-steps per
  second, kernel alone and whole call (median of ``--repeat`` calls, and the best), for each of
  the ``--batch-duration`` flight lengths. Each vehicle also costs a fixed amount of work outside
  the kernel (its inputs sampled, its observer made, its log and metrics): short flights show it,
  the table gives it per vehicle (from the whole call's CPU time at the two lengths);
- the Python path's parts (each estimator's ``update``, the sensor model, the controller, the
  detectors, the observer step, the plant), one call each (timeit).

Prints a table; writes the figures as JSON only with ``--out`` (atomically: write, then rename).
Figures depend on the machine and on what else runs on it: say which when quoting them.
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
#: the push, as a fraction of the vehicle's weight
PUSH_FRACTION = 0.25
#: aims of the compiled loop: real-time factor, speed against RotorPy, batch vehicle-physics-steps/s
AIM_COMPILED_REALTIME = 500.0
AIM_ROTORPY_RATIO = 100.0
AIM_BATCH_STEPS_PER_S = 1e6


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
    push = [PointForce((PUSH_FRACTION * v.mass * v.g, 0.0, 0.0),
                       profile=Box(min(1.0, duration / 4), duration / 2), kind="wind")]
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
            "disturbance": f"{PUSH_FRACTION:.0%} of the weight, world x, at the CoM from 1 s to duration/2",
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


def _timed(fn):
    """(result, wall s, CPU s) of one call."""
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def _flight(v, duration: float, wind: bool):
    """The benchmark flight's simulate arguments (module doc), wind estimation on or off."""
    from aerowrench.aero.wind import ConstantWind
    from aerowrench.contact.detection import calibrate_noise
    from aerowrench.control.trajectories import Hover
    from aerowrench.observer import ObserverConfig
    from aerowrench.plant.disturbances import Box, PointForce
    from aerowrench.sensors import REALISTIC
    from aerowrench.sim.harness import SimConfig

    ocfg = ObserverConfig(estimator="hybrid", wind={"model": "seed"} if wind else None)
    cfg = SimConfig(duration=duration, observer=ocfg, sensors=REALISTIC, seed=0)
    f = PUSH_FRACTION * v.mass * v.g
    push = [PointForce((f, 0.0, 0.0), profile=Box(min(1.0, duration / 4), duration / 2), kind="contact")]
    cov = calibrate_noise("hybrid", v, REALISTIC, cfg.estimator_gains, cfg.dt_control)
    return dict(vehicle=v, trajectory=Hover((0.0, 0.0, -1.0)), disturbances=push, config=cfg,
                noise_covariance=cov, wind=ConstantWind(3.0, 0.0) if wind else None)


def bench_compiled(duration: float, repeat: int) -> dict:
    """The compiled loop and the Python path on the benchmark flight, wind estimation off and on."""
    from aerowrench.sim.harness import simulate
    from aerowrench.vehicle import SEED

    out = {}
    flights = {wind: _flight(SEED, duration, wind) for wind in (False, True)}
    # the compiled runs first, both flights, then the Python path: measured after a heavy Python
    # workload in the same process, the compiled runs came out up to 40 % slower for a while
    compiled_runs = {}
    for wind, kw in flights.items():
        short = dict(kw, config=dataclasses.replace(kw["config"], duration=1.0))
        simulate(**short, compiled=True)  # compile (or load the cache)
        compiled_runs[wind] = [_timed(lambda kw=kw: simulate(**kw, compiled=True)) for _ in range(repeat)]
    for wind, kw in flights.items():
        runs = compiled_runs[wind]
        r = runs[-1][0]
        py = [_timed(lambda kw=kw: simulate(**kw)) for _ in range(repeat)]
        dev = np.linalg.norm(r.log[[f"true_p_W_{c}" for c in "xyz"]].to_numpy()
                             - r.log[[f"ref_p_W_{c}" for c in "xyz"]].to_numpy(), axis=1)
        K, S = r.info["steps"], r.info["substeps"]
        wall = statistics.median(x[1] for x in runs)
        cpu = statistics.median(x[2] for x in runs)
        py_wall = statistics.median(x[1] for x in py)
        py_cpu = statistics.median(x[2] for x in py)
        out["wind" if wind else "calm"] = {
            "wall_s": [x[1] for x in runs], "cpu_s": [x[2] for x in runs],
            "kernel_wall_s": [x[0].info["wall_time_s"] for x in runs],
            "median_wall_s": wall, "median_cpu_s": cpu,
            "realtime_factor_wall": duration / wall, "realtime_factor_cpu": duration / cpu,
            "realtime_factor_kernel": duration / statistics.median(x[0].info["wall_time_s"] for x in runs),
            "us_per_physics_step_cpu": cpu / (K * S) * 1e6,
            "python_median_wall_s": py_wall, "python_median_cpu_s": py_cpu,
            "speedup_vs_python_cpu": py_cpu / cpu,
            "cpu_s_per_simulated_s": cpu / duration,
            "max_position_error_m": float(dev.max()),
            "detectors": list(r.info["observer"]["detectors"]),
        }
    return out


def _rotorpy_flight(duration: float):
    """``flight(wind, seconds=duration)``: RotorPy's hummingbird on the benchmark flight (its
    defaults; the push and, with ``wind``, the 3 m/s wind of :func:`_flight`); None without RotorPy."""
    try:
        from aerowrench.plant.rotorpy import Push, fly, rotorpy_params
        rotorpy_params("hummingbird")
    except Exception:  # the optional extra is not installed
        return None
    m = float(rotorpy_params("hummingbird")["mass"])
    push = [Push(min(1.0, duration / 4), duration / 2, (PUSH_FRACTION * m * 9.81, 0.0, 0.0))]

    def flight(wind: bool, seconds: float = duration):
        w = (-3.0, 0.0, 0.0) if wind else (0.0, 0.0, 0.0)  # ConstantWind(3.0, 0.0): from the north
        return fly("hummingbird", seconds, pushes=push if seconds == duration else (), wind_W=w)

    return flight


def bench_rotorpy(duration: float, repeat: int) -> dict | None:
    """RotorPy's hummingbird on the same flight (its defaults), wind off and on; None without RotorPy."""
    flight = _rotorpy_flight(duration)
    if flight is None:
        return None
    out = {}
    for wind in (False, True):
        flight(wind, 0.5)  # imports and first calls
        runs = [_timed(lambda wind=wind: flight(wind)) for _ in range(repeat)]
        log = runs[-1][0]
        out["wind" if wind else "calm"] = {
            "wall_s": [x[1] for x in runs], "cpu_s": [x[2] for x in runs],
            "median_wall_s": statistics.median(x[1] for x in runs),
            "median_cpu_s": statistics.median(x[2] for x in runs),
            "cpu_s_per_simulated_s": statistics.median(x[2] for x in runs) / duration,
            "max_position_error_m": float(np.abs(log[[f"meas_p_W_{c}" for c in "xyz"]].to_numpy()
                                                 - np.array([0.0, 0.0, 1.0])).max()),
        }
    return out


def bench_pairs(duration: float, rotorpy_duration: float, pairs: int) -> dict | None:
    """aerowrench compiled and RotorPy on the same flight, run alternately ``pairs`` times (wind
    estimation off and on): the ratio of each pair's CPU per simulated second, so that what else
    runs on the machine weighs on both alike. None without RotorPy."""
    flight = _rotorpy_flight(rotorpy_duration)
    if flight is None:
        return None
    from aerowrench.sim.harness import simulate
    from aerowrench.vehicle import SEED

    out = {}
    for wind in (False, True):
        kw = _flight(SEED, duration, wind)
        ratios = []
        for _ in range(pairs):
            aw = _timed(lambda kw=kw: simulate(**kw, compiled=True))[2] / duration
            rp = _timed(lambda wind=wind: flight(wind))[2] / rotorpy_duration
            ratios.append(rp / aw)
        out["wind" if wind else "calm"] = {"ratios": ratios, "median_ratio": statistics.median(ratios),
                                           "min_ratio": min(ratios), "max_ratio": max(ratios)}
    return out


def bench_batch(n_vehicles: int, duration: float, repeat: int = 1) -> dict:
    """``n_vehicles`` different vehicles (seed, push, mass) in one simulate_batch call on every core
    (``repeat`` calls: the median and the best)."""
    from aerowrench.sim import compiled
    from aerowrench.vehicle import SEED

    base = _flight(SEED, duration, False)
    rng = np.random.default_rng(0)
    runs = []
    for i in range(n_vehicles):
        veh = dataclasses.replace(SEED, mass=SEED.mass * float(rng.uniform(0.9, 1.1)))
        from aerowrench.plant.disturbances import Box, PointForce

        f = PUSH_FRACTION * veh.mass * veh.g * float(rng.uniform(0.5, 1.0))
        push = [PointForce((f, 0.0, 0.0), profile=Box(float(rng.uniform(0.2, duration / 2)), duration),
                           kind="contact")]
        runs.append(dict(base, vehicle=veh, disturbances=push, estimator_vehicle=veh,
                         config=dataclasses.replace(base["config"], seed=i)))
    compiled.simulate_batch(runs[:2])  # compile (or load the cache)
    walls = []
    orig = compiled._run_group

    def timed_group(*a, **k):  # the kernel calls' own wall time
        r = orig(*a, **k)
        walls.append(r[2])
        return r

    compiled._run_group = timed_group
    calls, res = [], None
    try:
        for _ in range(max(1, repeat)):
            walls.clear()
            res = None  # the previous call's results let go before the next call
            res, wall, cpu = _timed(lambda: compiled.simulate_batch(runs, threads=None))
            calls.append((wall, cpu, sum(walls)))
    finally:
        compiled._run_group = orig
    steps = sum(r.info["steps"] * r.info["substeps"] for r in res)
    wall, cpu = statistics.median(c[0] for c in calls), statistics.median(c[1] for c in calls)
    # the kernel alone, on every core with nothing beside it (in the call above it shares the cores
    # with the logs and metrics being made): the same runs, prepared beforehand, 256 at a time
    alone = 0.0
    for lo in range(0, n_vehicles, 256):
        prepared = []
        for kw in runs[lo:lo + 256]:
            kw = dict(kw)
            prepared.append(compiled._prepare(kw.pop("vehicle"), kw.pop("trajectory"), kw.pop("disturbances"),
                                              kw.pop("config"), **kw))
        alone += compiled._run_group(prepared, os.cpu_count() or 1)[2]
    return {"vehicles": n_vehicles, "duration_s": duration, "vehicle_physics_steps": steps,
            "threads": os.cpu_count(), "calls": len(calls), "wall_s": wall, "cpu_s": cpu,
            "walls_s": [c[0] for c in calls], "cpus_s": [c[1] for c in calls], "kernel_wall_s": alone,
            "kernel_in_call_wall_s": statistics.median(c[2] for c in calls),
            "steps_per_s_kernel": steps / alone, "steps_per_s_wall": steps / wall,
            "steps_per_s_wall_best": steps / min(c[0] for c in calls), "steps_per_s_cpu": steps / cpu}


def batch_fixed_cost(batches: list) -> tuple[float, float] | None:
    """CPU seconds per vehicle ``(fixed, per simulated second)``: the line through the whole calls'
    CPU per vehicle at the shortest and longest flights; None with fewer than two lengths."""
    if len(batches) < 2:
        return None
    lo, hi = min(batches, key=lambda b: b["duration_s"]), max(batches, key=lambda b: b["duration_s"])
    c_lo, c_hi = lo["cpu_s"] / lo["vehicles"], hi["cpu_s"] / hi["vehicles"]
    slope = (c_hi - c_lo) / (hi["duration_s"] - lo["duration_s"])
    return c_lo - slope * lo["duration_s"], slope


def print_table(res: dict) -> None:
    rows = [
        ("closed loop, per physics step (1 kHz)", f"{res['closed_loop_us_per_physics_step']:.2f} µs"),
        ("closed loop, per control step (100 Hz)", f"{res['closed_loop_us_per_control_step']:.1f} µs"),
        ("real-time factor (median of repeats)",
         f"{res['realtime_factor']:.1f}x  (aim >= {res['aim_realtime_factor']:.0f}x: "
         f"{'met' if res['meets_aim'] else 'NOT met'})"),
        ("real-time factor (best)", f"{res['realtime_factor_best']:.1f}x"),
    ]
    rows[0:0] = [("Python path (reference):", "")]
    comp, rp, batches = res.get("compiled") or {}, res.get("rotorpy"), res.get("batch") or []

    def met(x, aim):
        return f"(aim >= {aim:.3g}: {'met' if x >= aim else 'NOT met'})"

    for key, label in (("calm", "wind est. off"), ("wind", "wind est. on, 3 m/s")):
        c = comp.get(key)
        if c is None:
            continue
        rtf = c["realtime_factor_cpu"]
        rows += [
            (f"compiled, {label}: real-time factor, whole call (CPU / wall)",
             f"{rtf:.0f}x / {c['realtime_factor_wall']:.0f}x  {met(rtf, AIM_COMPILED_REALTIME)}"),
            (f"compiled, {label}: real-time factor, kernel alone", f"{c['realtime_factor_kernel']:.0f}x"),
            (f"compiled, {label}: CPU per physics step", f"{c['us_per_physics_step_cpu']:.3f} µs"),
            (f"compiled, {label}: speed-up on the Python path (CPU)", f"{c['speedup_vs_python_cpu']:.0f}x"),
            (f"compiled, {label}: largest position error", f"{c['max_position_error_m']:.3f} m"),
        ]
        if rp is not None and key in rp:
            r = rp[key]
            ratio = r["cpu_s_per_simulated_s"] / c["cpu_s_per_simulated_s"]
            wall = r["median_wall_s"] / res["rotorpy_duration_s"]
            rows += [
                (f"RotorPy hummingbird, {label}: per simulated s, CPU (wall)",
                 f"{r['cpu_s_per_simulated_s'] * 1e3:.0f} ms ({wall * 1e3:.0f} ms)"),
                (f"aerowrench compiled vs RotorPy, {label} (CPU)",
                 f"{ratio:.0f}x faster  {met(ratio, AIM_ROTORPY_RATIO)}"),
            ]
        pr = (res.get("pairs") or {}).get(key)
        if pr is not None:
            rows.append((f"the same, {len(pr['ratios'])} alternating pairs: median (range)",
                         f"{pr['median_ratio']:.0f}x ({pr['min_ratio']:.0f}-{pr['max_ratio']:.0f}x)  "
                         f"{met(pr['median_ratio'], AIM_ROTORPY_RATIO)}"))
    for batch in batches:
        head = f"batch, {batch['vehicles']} vehicles × {batch['duration_s']:g} s, {batch['threads']} threads"
        rows += [
            (f"{head}: vehicle-physics-steps/s, kernel alone", f"{batch['steps_per_s_kernel']:.3g}"),
            (f"{head}: the same, whole call (wall / CPU"
             + (f", median of {batch['calls']} calls; best {batch['steps_per_s_wall_best']:.3g} wall)"
                if batch["calls"] > 1 else ")"),
             f"{batch['steps_per_s_wall']:.3g} / {batch['steps_per_s_cpu']:.3g}  "
             f"{met(batch['steps_per_s_wall'], AIM_BATCH_STEPS_PER_S)}"),
        ]
    fixed = batch_fixed_cost(batches)
    if fixed is not None:
        rows.append(("batch: CPU per vehicle outside the flight's length (fixed) / per simulated s",
                     f"{fixed[0] * 1e3:.2f} ms / {fixed[1] * 1e3:.2f} ms"))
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
    ap.add_argument("--batch", type=int, default=1000, help="vehicles of the batch row (0: none)")
    ap.add_argument("--batch-duration", type=float, nargs="+", default=[2.0, 10.0],
                    help="simulated seconds per batch vehicle (one batch row per length)")
    ap.add_argument("--rotorpy-duration", type=float, default=10.0, help="simulated seconds per RotorPy run")
    ap.add_argument("--no-rotorpy", action="store_true", help="skip the RotorPy comparison")
    a = ap.parse_args(argv)
    if a.duration <= 1.0 or a.repeat < 1 or min(a.batch_duration) <= 0.0:
        ap.error("--duration must be > 1 s, --repeat >= 1 and --batch-duration > 0")
    compiled_res = bench_compiled(a.duration, a.repeat)  # first: see bench_compiled
    res = bench(a.duration, a.repeat)
    res["compiled"] = compiled_res
    res["rotorpy"] = None if a.no_rotorpy else bench_rotorpy(a.rotorpy_duration, a.repeat)
    res["rotorpy_duration_s"] = a.rotorpy_duration
    res["pairs"] = None if a.no_rotorpy else bench_pairs(a.duration, a.rotorpy_duration, max(a.repeat, 5))
    res["batch"] = [bench_batch(a.batch, d, a.repeat) for d in a.batch_duration] if a.batch > 0 else None
    print_table(res)
    if a.out is not None:
        write_json_atomic(a.out, res)
        print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
