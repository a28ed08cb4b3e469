"""Cost of online wind estimation and discrimination per control step (issue 3: aim <= 50 µs median).

Two measurements, printed as a table and written as JSON (``--out``):

1. the added work per control step in isolation: ``WindEstimator.update`` (EKF predict/update,
   model, force and power innovation tests) plus the detector's discrimination arithmetic, on
   measurements recorded from a run in 5 m/s wind; median and p90 over ``--calls`` calls;
2. whole closed loops side by side (aerodynamic plant, 5 m/s wind, 20 s): without and with the
   wind estimator; the difference per control step, median of ``--repeat`` runs.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from aerowrench.aero.model import EstimatorAeroModel
from aerowrench.aero.wind import ConstantWind
from aerowrench.atomic import write_json
from aerowrench.control.trajectories import Hover
from aerowrench.estimation.wind import WindEstimator
from aerowrench.experiments.scenarios import models_dir
from aerowrench.sensors import Measurement
from aerowrench.sim.harness import SimConfig, simulate
from aerowrench.vehicle import SEED


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--calls", type=int, default=5000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default="benchmarks/results/wind.json")
    a = ap.parse_args()
    model = EstimatorAeroModel.load(models_dir() / "seed.aero.npz")
    cfg = SimConfig(duration=20.0)
    wind = ConstantWind(5.0, 0.5)

    def make():
        return WindEstimator(model, SEED, cfg.sensors, dt=cfg.dt_control)

    r = simulate(SEED, Hover((0, 0, -1)), [], cfg, wind=wind, wind_estimator=make())
    L = r.log
    n = SEED.n_rotors

    def meas(k):
        g = L.iloc[k]
        return Measurement(float(g.t), g[["meas_acc_B_x", "meas_acc_B_y", "meas_acc_B_z"]].to_numpy(float),
                           g[["meas_gyro_B_x", "meas_gyro_B_y", "meas_gyro_B_z"]].to_numpy(float),
                           g[[f"meas_omega_{i}" for i in range(n)]].to_numpy(float),
                           g[["meas_p_W_x", "meas_p_W_y", "meas_p_W_z"]].to_numpy(float),
                           g[["meas_v_W_x", "meas_v_W_y", "meas_v_W_z"]].to_numpy(float),
                           g[["meas_q_WB_w", "meas_q_WB_x", "meas_q_WB_y", "meas_q_WB_z"]].to_numpy(float),
                           g[[f"meas_power_{i}" for i in range(n)]].to_numpy(float))

    ms = [meas(k) for k in range(0, len(L), max(1, len(L) // 500))]
    west = make()
    ts = []
    for i in range(a.calls):
        m = ms[i % len(ms)]
        t0 = time.perf_counter()
        west.update(m, False)
        xv = np.concatenate([(0.15 * west.f_aero_W) ** 2, (0.15 * west.m_aero_B) ** 2])
        _ = float(np.sum(xv))
        ts.append(time.perf_counter() - t0)
    ts = np.array(ts[100:]) * 1e6
    loops = {}
    for name, est in (("without wind estimator", None), ("with wind estimator", True)):
        walls = []
        for _ in range(a.repeat):
            res = simulate(SEED, Hover((0, 0, -1)), [], cfg, wind=wind,
                           wind_estimator=make() if est else None)
            walls.append(res.metrics["wall_time_s"])
        loops[name] = statistics.median(walls) / (cfg.duration / cfg.dt_control) * 1e6
    added = loops["with wind estimator"] - loops["without wind estimator"]
    print(f"{'measurement':52s} {'µs':>8s}")
    print(f"{'WindEstimator.update + discrimination, median':52s} {np.median(ts):8.1f}")
    print(f"{'WindEstimator.update + discrimination, p90':52s} {np.percentile(ts, 90):8.1f}")
    for k, v in loops.items():
        print(f"{'closed loop per control step, ' + k:52s} {v:8.1f}")
    print(f"{'added per control step (closed loops)':52s} {added:8.1f}")
    print("aim: <= 50 µs median added per control step")
    write_json(a.out, {"update_median_us": float(np.median(ts)),
                       "update_p90_us": float(np.percentile(ts, 90)),
                       "closed_loop_us_per_control_step": loops, "added_us_per_control_step": added})


if __name__ == "__main__":
    main()
