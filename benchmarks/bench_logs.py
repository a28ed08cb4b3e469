"""Reading and estimating a whole flight log: the PX4 sample, 31 s at 250 Hz.

Prints a table and writes JSON where ``--out`` says. The figures are
wall-clock seconds on this machine, median of ``--repeat`` runs, after one warm-up run (numba's
kernels and pyulog's imports are then loaded); figures are excluded (``figures=False``).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from aerowrench.atomic import write_json
from aerowrench.io import read_log
from aerowrench.io.offline import estimate_log, make_observer, resolve_vehicle, run_observer

SAMPLE = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "sample_px4_events.ulg"


def _observe(path):
    log, info = read_log(path)
    return run_observer(log, make_observer(log, resolve_vehicle(None, info)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--log", default=str(SAMPLE))
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", default=None, help="JSON file (default: none written)")
    a = ap.parse_args()
    estimate_log(a.log, figures=False)  # warm-up
    rows = {}
    for name, fn in {
        "read": lambda: read_log(a.log),
        "read + observer (calibration, estimator, detectors)": lambda: _observe(a.log),
        "estimate (read, observer, metrics)": lambda: estimate_log(a.log, figures=False),
    }.items():
        ts = []
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
        rows[name] = statistics.median(ts)
    log, _ = read_log(a.log)
    print(f"log: {a.log} ({len(log)} samples, {log.t[-1] - log.t[0]:.1f} s)")
    print(f"{'step':58s} {'seconds':>8s}  {'x real time':>11s}")
    for k, v in rows.items():
        print(f"{k:58s} {v:8.3f}  {(log.t[-1] - log.t[0]) / v:11.1f}")
    if a.out:
        write_json(a.out, {"log": a.log, "samples": len(log), "seconds": rows, "target_s": 5.0})


if __name__ == "__main__":
    main()
