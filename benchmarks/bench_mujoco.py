"""Benchmark: the MuJoCo plant against the built-in plant, closed loop at 1 kHz physics / 100 Hz control.

Prints a table and writes the figures as JSON (atomically) to ``--out``
(default ``benchmarks/bench_mujoco.json``). Each case is run ``--repeat``
times and the median is reported. Cases:

- ``helix``: 10 s of the seed helix with the experiments' controller, no
  contact (the cross-validation run), on each plant;
- ``wall``: the ``mujoco_wall_contact`` scenario (17 s, contact and
  localisation), MuJoCo only;
- ``plant.step``: one control period (10 physics steps) of each plant alone,
  no harness, in µs; and MuJoCo's own ``mj_step`` in µs per physics step.

"Real-time factor" is simulated seconds per wall-clock second of the closed
loop (harness, sensors, estimator, detectors, controller and plant; the
detector calibration before the loop is excluded, as in the run metrics).
Requirement (issue 5): MuJoCo closed loop at 1 kHz ≥ 10× real time.

Usage: ``python benchmarks/bench_mujoco.py [--repeat 3] [--out FILE]``
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np


def _helix(plant_kind: str):
    from aerowrench.control.trajectories import Helix
    from aerowrench.experiments.scenarios import find_scenario, load_scenario
    from aerowrench.plant.mujoco import MujocoPlant
    from aerowrench.sim.harness import simulate
    from aerowrench.vehicle import SEED

    sc = load_scenario(find_scenario("exp4_helix_wind"))
    cfg = sc.build_config(duration=10.0)
    plant = MujocoPlant(SEED) if plant_kind == "mujoco" else None
    t0 = time.perf_counter()
    res = simulate(SEED, Helix(), [], cfg, plant=plant)
    return res.metrics["realtime_factor"], 10.0 / (time.perf_counter() - t0), res


def _wall():
    from aerowrench.experiments.runner import run_scenario

    t0 = time.perf_counter()
    o = run_scenario("mujoco_wall_contact")
    d = o.result.metrics["duration_s"]
    return o.result.metrics["realtime_factor"], d / (time.perf_counter() - t0), o.result


def _plant_step_us(kind: str, n: int = 2000) -> float:
    from aerowrench.plant.dynamics import RigidBodyPlant, hover_state
    from aerowrench.plant.mujoco import MujocoPlant
    from aerowrench.vehicle import SEED

    p = MujocoPlant(SEED) if kind == "mujoco" else RigidBodyPlant(SEED)
    x0, om0 = hover_state(SEED, (0.0, 0.0, -1.0))
    p.reset(x0, om0)
    z = np.zeros((10, 0, 3))
    args = (z, z, np.zeros((0, 3)), np.zeros((10, 3)))
    cmd = om0 * 1.001
    p.step(cmd, *args)
    t0 = time.perf_counter()
    for _ in range(n):
        p.step(cmd, *args)
    return (time.perf_counter() - t0) / n * 1e6


def _mj_step_us(n: int = 20000) -> float:
    import mujoco

    from aerowrench.plant.dynamics import hover_state
    from aerowrench.plant.mujoco import MujocoPlant
    from aerowrench.vehicle import SEED

    p = MujocoPlant(SEED)
    p.reset(*hover_state(SEED, (0.0, 0.0, -1.0)))
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(p.model, p.data)
    return (time.perf_counter() - t0) / n * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=str(Path(__file__).with_name("bench_mujoco.json")))
    args = ap.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
    import mujoco

    from aerowrench.atomic import write_json

    _helix("builtin")  # warm the numba cache and imports
    _helix("mujoco")
    rows = []

    def case(name, plant, fn):
        loop, total = [], []
        for _ in range(args.repeat):
            a, b, res = fn()
            loop.append(a)
            total.append(b)
        rows.append({"case": name, "plant": plant, "realtime_factor_loop": statistics.median(loop),
                     "realtime_factor_total": statistics.median(total),
                     "wall_s_per_sim_s": 1.0 / statistics.median(loop), "runs": args.repeat})
        return res

    rb = case("helix 10 s, 1 kHz", "builtin", lambda: _helix("builtin"))
    rm = case("helix 10 s, 1 kHz", "mujoco", lambda: _helix("mujoco"))
    case("wall contact 17 s + localisation", "mujoco", _wall)
    P = [f"true_p_W_{c}" for c in "xyz"]
    diff = float(np.linalg.norm(rb.log[P].to_numpy() - rm.log[P].to_numpy(), axis=1).max())
    steps = {"builtin_plant_step_us_per_control_period": _plant_step_us("builtin"),
             "mujoco_plant_step_us_per_control_period": _plant_step_us("mujoco"),
             "mj_step_us_per_physics_step": _mj_step_us()}

    head = (f"{'case':<36} {'plant':<8} {'× real time (loop)':>19} {'× real time (total)':>20} "
            f"{'ms per sim s':>13}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['case']:<36} {r['plant']:<8} {r['realtime_factor_loop']:>19.1f} "
              f"{r['realtime_factor_total']:>20.1f} {1e3 * r['wall_s_per_sim_s']:>13.1f}")
    print()
    for k, v in steps.items():
        print(f"{k:<45} {v:8.1f}")
    print(f"{'helix: max position difference builtin/MuJoCo (m)':<45} {diff:8.2e}")
    mj = [r for r in rows if r["plant"] == "mujoco" and r["case"].startswith("helix")][0]
    ok = mj["realtime_factor_loop"] >= 10.0
    print(f"\nMuJoCo closed loop at 1 kHz: {mj['realtime_factor_loop']:.1f}× real time "
          f"({'meets' if ok else 'FAILS'} the ≥ 10× requirement)")
    out = {
        "rows": rows, **steps, "helix_max_position_difference_m": diff,
        "requirement_mujoco_realtime_factor_min": 10.0, "requirement_met": ok,
        "machine": {"python": platform.python_version(), "platform": platform.platform(),
                    "processor": platform.processor(), "cpus": os.cpu_count(),
                    "mujoco": mujoco.__version__},
    }
    write_json(args.out, out)
    print(f"wrote {args.out}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
