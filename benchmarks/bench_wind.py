"""Cost of online wind estimation and discrimination per control step (aim <= 50 µs median added).

Two measurements, printed as a table and written as JSON (``--out``):

1. the observer's step in isolation, with and without its wind section (EKF predict/update, model,
   force and power innovation tests, the detectors on the remainder), on measurements recorded
   from a run in 5 m/s wind; median and p90 over ``--calls`` calls;
2. whole closed loops side by side (aerodynamic plant, 5 m/s wind, 20 s): without and with the
   wind section; the difference per control step, median of ``--repeat`` runs.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from aerowrench.aero.wind import ConstantWind
from aerowrench.atomic import write_json
from aerowrench.control.trajectories import Hover
from aerowrench.observer import Observer, ObserverConfig
from aerowrench.sensors import Measurement
from aerowrench.sim.harness import SimConfig, simulate
from aerowrench.vehicle import SEED


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--calls", type=int, default=5000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=None, help="JSON file (default: none written)")
    a = ap.parse_args()
    plain = ObserverConfig()
    windy = ObserverConfig(wind={"model": "seed"})
    cfg = SimConfig(duration=20.0, observer=windy)
    wind = ConstantWind(5.0, 0.5)
    r = simulate(SEED, Hover((0, 0, -1)), [], cfg, wind=wind)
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
    step = {}
    for name, oc in (("without wind", plain), ("with wind", windy)):
        obs = Observer(oc, SEED, dt=cfg.dt_control, sensors=cfg.sensors)
        ts = []
        for i in range(a.calls):
            m = ms[i % len(ms)]
            t0 = time.perf_counter()
            obs.step(m, cfg.dt_control)
            ts.append(time.perf_counter() - t0)
        step[name] = np.array(ts[100:]) * 1e6
    loops = {}
    for name, oc in (("without wind", plain), ("with wind", windy)):
        walls = []
        for _ in range(a.repeat):
            res = simulate(SEED, Hover((0, 0, -1)), [], SimConfig(duration=20.0, observer=oc), wind=wind)
            walls.append(res.metrics["wall_time_s"])
        loops[name] = statistics.median(walls) / (cfg.duration / cfg.dt_control) * 1e6
    added = loops["with wind"] - loops["without wind"]
    print(f"{'measurement':52s} {'µs':>8s}")
    for k, ts in step.items():
        print(f"{'observer step ' + k + ', median':52s} {np.median(ts):8.1f}")
        print(f"{'observer step ' + k + ', p90':52s} {np.percentile(ts, 90):8.1f}")
    for k, v in loops.items():
        print(f"{'closed loop per control step, ' + k:52s} {v:8.1f}")
    print(f"{'added per control step (closed loops)':52s} {added:8.1f}")
    print("aim: <= 50 µs median added per control step")
    if a.out:
        res = {k.replace(" ", "_") + "_step_median_us": float(np.median(v)) for k, v in step.items()}
        res |= {"closed_loop_us_per_control_step": loops, "added_us_per_control_step": added}
        write_json(a.out, res)


if __name__ == "__main__":
    main()
