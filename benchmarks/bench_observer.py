"""The observer on long logs: compiled against Python, and ``estimate`` of a 1e6-row log.

Usage::

    python benchmarks/bench_observer.py [--rows 1000000] [--repeat 3] [--json FILE] [--tmp DIR]

Measures wall-clock and CPU time (this process's, ``time.process_time``: on a shared, loaded machine
the fair figure), median of ``--repeat`` runs after a warm-up that loads numba's cached kernels:

- the observer's update per sample, :meth:`Observer.run` (compiled) against :meth:`Observer.step`
  (Python), hybrid estimator without and with wind estimation (fusion), on a synthetic hover log
  (aim: ≤ 5 µs per sample compiled);
- ``run_observer`` (what ``estimate`` runs after reading) on the generated ``--rows`` log in memory:
  samples per second, file reading excluded (aim: ≥ 1e6 per second);
- the whole ``estimate`` (``aerowrench estimate LOG --out DIR``, figures included) of that log written
  as CSV and as Parquet with the package's log writer, each in a fresh process: wall time and the
  process's peak resident memory (``VmHWM``: ``ru_maxrss`` would report the parent's peak, which
  survives the exec; aim: ≤ 10 s, ≤ 500 MB).

The log is a seed-preset hover at 250 Hz with realistic noise and a 0.3 × weight push for 2 s
every 100 s; it is written under ``--tmp`` (default: a temporary folder, removed afterwards).
"""

from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from aerowrench.io.offline import make_observer, run_observer
from aerowrench.io.tabular import MeasurementLog, write_table
from aerowrench.observer import Observer, ObserverConfig
from aerowrench.vehicle import get_preset

VEH = get_preset("seed")
RATE = 250.0


def synthetic_log(rows: int, seed: int = 0) -> MeasurementLog:
    """A hover at 1 m with sensor noise and periodic pushes (world x, 0.3 × weight, 2 s every 100 s)."""
    rng = np.random.default_rng(seed)
    n, g, m = VEH.n_rotors, VEH.g, VEH.mass
    t = np.arange(rows) / RATE
    push = ((t % 100.0) > 50.0) & ((t % 100.0) < 52.0)
    acc = rng.normal(0.0, 0.05, (rows, 3))
    acc[:, 2] -= g
    acc[:, 0] += push * 0.3 * g
    gyro = rng.normal(0.0, 0.005, (rows, 3))
    om_h = math.sqrt(m * g / (n * VEH.k_f))
    omega = om_h + rng.normal(0.0, 2.0, (rows, n))
    p = np.zeros((rows, 3)) + rng.normal(0.0, 0.01, (rows, 3))
    p[:, 2] -= 1.0
    v = rng.normal(0.0, 0.02, (rows, 3))
    q = np.zeros((rows, 4))
    q[:, 0] = 1.0
    q[:, 1:] = rng.normal(0.0, 1e-3, (rows, 3))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return MeasurementLog(t, acc, gyro, omega, p, v, q, meta={"source": "synthetic hover"})


def _arrays(log: MeasurementLog) -> dict:
    dt = np.empty(len(log))
    dt[1:] = np.diff(log.t)
    dt[0] = dt[1]
    return {"t": log.t, "dt": dt, "acc_B": log.acc_B, "gyro_B": log.gyro_B, "omega": log.omega,
            "p_W": log.p_W, "v_W": log.v_W, "q_WB": log.q_WB, "power": None}


def _median(fn, repeat: int) -> tuple[float, float]:
    """Median (wall s, CPU s) of ``repeat`` calls."""
    ws, cs = [], []
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        ws.append(time.perf_counter() - w0)
        cs.append(time.process_time() - c0)
    return statistics.median(ws), statistics.median(cs)


def per_sample(repeat: int) -> dict:
    """µs per sample of the observer update, compiled and Python, without and with wind."""
    out = {}
    log = synthetic_log(100_000, seed=1)
    a = _arrays(log)
    short = {k: (None if v is None else v[:5000]) for k, v in a.items()}
    for name, wind in (("hybrid", None), ("hybrid + wind (fusion)", {"model": "seed"})):
        cfg = ObserverConfig(noise="realistic", calibration_runs=8, wind=wind)
        obs = Observer(cfg, VEH, dt=1.0 / RATE)
        obs.run(short)  # warm-up (cached kernels load)

        def compiled(obs=obs):
            obs.reset()
            obs.run(a)

        def python(obs=obs):
            obs.reset()
            obs.run(short, compiled=False)

        (cw, cc), (pw, pc) = _median(compiled, repeat), _median(python, max(1, repeat // 2))
        c, p = cc / len(a["t"]) * 1e6, pc / len(short["t"]) * 1e6
        out[name] = {"compiled_us": c, "python_us": p, "speed_up": p / c,
                     "compiled_wall_us": cw / len(a["t"]) * 1e6, "python_wall_us": pw / len(short["t"]) * 1e6}
    return out


def in_memory(rows: int, repeat: int) -> dict:
    """``run_observer`` on the whole log in memory (file reading excluded): samples per second."""
    log = synthetic_log(rows)
    obs = make_observer(log, VEH)
    run_observer(log.subset(slice(0, 1000)), obs)  # warm-up
    w, c = _median(lambda: run_observer(log, obs), repeat)
    return {"rows": rows, "wall_s": w, "cpu_s": c, "samples_per_s": rows / c, "samples_per_wall_s": rows / w}


_CHILD = """
import resource, sys, time
t0 = time.perf_counter()
from aerowrench.cli import main
rc = main(["estimate", sys.argv[1], "--vehicle", "seed", "--out", sys.argv[2]])
wall = time.perf_counter() - t0
ru = resource.getrusage(resource.RUSAGE_SELF)
# the peak of this process's own memory (VmHWM): ru_maxrss would carry the parent's peak over the exec
hwm = next(int(x.split()[1]) for x in open("/proc/self/status") if x.startswith("VmHWM")) / 1024.0
print(rc, wall, ru.ru_utime + ru.ru_stime, hwm)
"""


def whole_estimate(rows: int, repeat: int, tmp: Path) -> dict:
    """``aerowrench estimate`` of the log as CSV and Parquet, each in a fresh process."""
    log = synthetic_log(rows)
    out = {}
    for suffix in ("csv", "parquet"):
        path = write_table(log, tmp / f"hover_{rows}.{suffix}")
        runs = []
        for i in range(repeat + 1):  # the first loads numba's cache into the OS page cache
            r = subprocess.run([sys.executable, "-c", _CHILD, str(path), str(tmp / f"out_{suffix}_{i}")],
                               capture_output=True, text=True, check=False)
            if r.returncode != 0:
                raise SystemExit(f"estimate of {path} failed:\n{r.stderr}")
            rc, wall, cpu, rss = r.stdout.strip().splitlines()[-1].split()
            runs.append((float(wall), float(cpu), float(rss)))
        runs = runs[1:]
        out[suffix] = {"rows": rows, "file_MB": path.stat().st_size / 1e6,
                       "wall_s": statistics.median(w for w, _, _ in runs),
                       "cpu_s": statistics.median(c for _, c, _ in runs),
                       "peak_rss_MB": max(m for _, _, m in runs)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rows", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    ap.add_argument("--tmp", default=None, help="folder for the generated logs (default: a temporary one)")
    a = ap.parse_args()
    res = {"per_sample_us": per_sample(a.repeat), "estimate_in_memory": in_memory(a.rows, a.repeat)}
    with tempfile.TemporaryDirectory(dir=a.tmp) as d:
        res["estimate_file"] = whole_estimate(a.rows, a.repeat, Path(d))
    print("observer update per sample, CPU µs (wall)   compiled            Python        speed-up")
    for k, v in res["per_sample_us"].items():
        print(f"  {k:40s} {v['compiled_us']:6.2f} ({v['compiled_wall_us']:6.2f})  {v['python_us']:7.1f} "
              f"({v['python_wall_us']:7.1f})  {v['speed_up']:6.0f}x   (aim compiled <= 5 µs)")
    m = res["estimate_in_memory"]
    print(f"run_observer on {m['rows']:,} rows in memory: CPU {m['cpu_s']:.2f} s (wall {m['wall_s']:.2f} s), "
          f"{m['samples_per_s'] / 1e6:.2f}e6 samples per CPU s (aim >= 1e6/s)")
    for k, v in res["estimate_file"].items():
        print(f"aerowrench estimate ({k}, {v['rows']:,} rows, {v['file_MB']:.0f} MB): "
              f"wall {v['wall_s']:.2f} s, "
              f"CPU {v['cpu_s']:.2f} s, peak RSS {v['peak_rss_MB']:.0f} MB (aim <= 10 s, <= 500 MB)")
    if a.json:
        from aerowrench.atomic import write_json

        write_json(a.json, res)


if __name__ == "__main__":
    main()
