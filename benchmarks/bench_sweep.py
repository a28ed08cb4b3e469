"""Sweep throughput: ``aerowrench sweep`` on local processes and on a two-worker Dask cluster.

Runs ``aerowrench sweep SCENARIO --runs N --workers W`` as a user would (a fresh process, its
output in a temporary folder outside the checkout), then the same with ``--scheduler`` on a Dask
cluster started beside it as separate processes (``dask scheduler`` and ``dask worker
--nworkers W --nthreads 1`` on loopback; its start-up is not counted). Throughput is in
vehicle-physics-steps per wall second: ``runs × duration / dt_physics / wall``; the median of
``--repeat`` sweeps each. Needs the ``dask`` extra for the cluster row (skipped without it). Two
more rows run :func:`~aerowrench.experiments.sweep.run_sweep` in this process, its chunks as
compiled batches (the default, what the command runs) and run by run on the Python path
(``compiled=False``, the sweeps before the compiled loop): the speed-up of the compiled loop.

    python benchmarks/bench_sweep.py [--runs 8] [--workers 2] [--repeat 3] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from aerowrench.experiments.scenarios import find_scenario, load_scenario


def _sweep(args: list[str], out: Path) -> float:
    """Wall seconds of one ``aerowrench sweep`` in a fresh process (its output discarded)."""
    cmd = [sys.executable, "-m", "aerowrench.cli", "sweep", *args, "--out", str(out), "--no-resume"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"bench_sweep: {' '.join(cmd)} failed ({r.returncode}): {r.stderr.strip()}")
    return wall


def _in_process(scenario: str, runs: int, workers: int, compiled: bool) -> float:
    """Wall seconds of one :func:`run_sweep` in this process (no output written)."""
    from aerowrench.experiments.sweep import run_sweep

    t0 = time.perf_counter()
    run_sweep(scenario, runs, None, workers=workers, compiled=compiled)
    return time.perf_counter() - t0


class _Cluster:
    """``dask scheduler`` and ``dask worker`` as separate processes on loopback."""

    def __init__(self, workers: int, tmp: Path):
        dask = shutil.which("dask", path=os.path.dirname(sys.executable)) or shutil.which("dask")
        sf = tmp / "scheduler.json"
        quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
        self.procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0",
                                        "--no-dashboard", "--scheduler-file", str(sf)], **quiet)]
        deadline = time.monotonic() + 60
        while not sf.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        self.procs.append(subprocess.Popen(
            [dask, "worker", "--scheduler-file", str(sf), "--nworkers", str(workers), "--nthreads", "1",
             "--no-dashboard", "--host", "127.0.0.1", "--local-directory", str(tmp / "w")], **quiet))
        from distributed import Client

        with Client(scheduler_file=str(sf), timeout=60) as c:
            c.wait_for_workers(workers, timeout=120)
            self.address = c.scheduler.address

    def close(self) -> None:
        for p in reversed(self.procs):
            p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="sweep_quiet_turbulence")
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3, help="sweeps per row (median)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON instead of a table")
    a = ap.parse_args()
    sc = load_scenario(find_scenario(a.scenario))
    steps = a.runs * round(sc.sim.duration / sc.sim.dt_physics)
    base = [a.scenario, "--runs", str(a.runs), "--workers", str(a.workers)]
    rows = []
    with tempfile.TemporaryDirectory(prefix="aerowrench-bench-sweep-") as td:
        tmp = Path(td)
        walls = [_sweep(base, tmp / f"local{k}") for k in range(a.repeat)]
        rows.append({"where": f"local processes (--workers {a.workers})", "walls_s": walls})
        for compiled in (False, True):  # run_sweep in this process: each chunk as one batch, or run by run
            walls = [_in_process(a.scenario, a.runs, a.workers, compiled) for _ in range(a.repeat)]
            how = "compiled batches" if compiled else "Python path, run by run"
            rows.append({"where": f"run_sweep, {how} ({a.workers} processes)", "walls_s": walls})
        try:
            import distributed  # noqa: F401
        except ImportError:
            rows.append({"where": "Dask cluster: skipped (the 'dask' extra is not installed)", "walls_s": []})
        else:
            cl = _Cluster(a.workers, tmp)
            try:
                walls = [_sweep([*base, "--scheduler", cl.address], tmp / f"dask{k}")
                         for k in range(a.repeat)]
            finally:
                cl.close()
            rows.append({"where": f"Dask cluster, {a.workers} workers × 1 thread (--scheduler)",
                         "walls_s": walls})
    for r in rows:
        r["median_wall_s"] = statistics.median(r["walls_s"]) if r["walls_s"] else None
        r["vehicle_steps_per_s"] = steps / r["median_wall_s"] if r["walls_s"] else None
    res = {"scenario": a.scenario, "runs": a.runs, "duration_s": sc.sim.duration,
           "dt_physics_s": sc.sim.dt_physics, "vehicle_steps": steps, "repeat": a.repeat,
           "cpu_count": os.cpu_count(), "rows": rows}
    if a.json:
        print(json.dumps(res, indent=2))
        return
    print(f"sweep {a.scenario}: {a.runs} runs × {sc.sim.duration:g} s at dt_physics {sc.sim.dt_physics:g} s "
          f"= {steps:,} vehicle-steps; wall of the whole command, median of {a.repeat}")
    print(f"{'where':<60} {'wall (s)':>9} {'vehicle-steps/s':>16}")
    for r in rows:
        if r["walls_s"]:
            print(f"{r['where']:<60} {r['median_wall_s']:>9.2f} {r['vehicle_steps_per_s']:>16,.0f}")
        else:
            print(r["where"])


if __name__ == "__main__":
    main()
