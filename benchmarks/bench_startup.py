"""Start-up of the command-line tool: what a user waits for before anything is computed.

Usage::

    python benchmarks/bench_startup.py [--repeat 5] [--out FILE.json]

Each command runs in a fresh process (the installed ``aerowrench`` entry point beside this
interpreter, else the one on the PATH), ``--repeat`` times, after one warm-up run (the disk cache
of the compiled kernels and Python's byte code are then in place, as for any run after the
first). Measured, median and best, wall clock:

- ``aerowrench --help`` and ``aerowrench --version`` (aim: at most 0.5 s);
- ``aerowrench list`` (reads the shipped scenarios);
- ``aerowrench estimate`` of a small CSV log (2 s at 100 Hz, written here from a simulated hover),
  figures off: the start-up of a command that does work, the compiled observer loaded from its cache;
- the Python interpreter alone (``python -c pass``), the floor of every figure.

Prints a table; writes the figures as JSON only with ``--out`` (atomically). Figures depend on the
machine and on what else runs on it: say which when quoting them.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

AIM_HELP_S = 0.5


def _time(cmd: list[str], repeat: int, cwd: Path) -> list[float]:
    subprocess.run(cmd, cwd=cwd, check=True, capture_output=True)  # warm-up
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=cwd, check=True, capture_output=True)
        out.append(time.perf_counter() - t0)
    return out


def _small_log(folder: Path) -> Path:
    from aerowrench.control.trajectories import Hover
    from aerowrench.sensors import REALISTIC
    from aerowrench.sim.harness import SimConfig, simulate
    from aerowrench.vehicle import SEED

    r = simulate(SEED, Hover((0.0, 0.0, -1.0)), [], SimConfig(duration=2.0, sensors=REALISTIC), compiled=True)
    cols = ["t"] + [c for c in r.log.columns if c.startswith("meas_")]
    path = folder / "small.csv"
    r.log[cols].to_csv(path, index=False)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="runs per command (median reported)")
    ap.add_argument("--out", type=Path, default=None, help="JSON output path (default: none written)")
    a = ap.parse_args(argv)
    py = sys.executable
    exe = Path(py).with_name("aerowrench")
    aw = str(exe) if exe.is_file() else shutil.which("aerowrench")
    if aw is None:
        ap.error("the aerowrench command is not installed (pip install -e .)")
    with tempfile.TemporaryDirectory(prefix="aw_startup_") as tmp:
        tmp = Path(tmp)
        log = _small_log(tmp)
        cmds = {
            "python -c pass": [py, "-c", "pass"],
            "aerowrench --help": [aw, "--help"],
            "aerowrench --version": [aw, "--version"],
            "aerowrench list": [aw, "list"],
            "aerowrench estimate (2 s CSV, no figures)": [aw, "estimate", str(log),
                                                          "--vehicle", "seed", "--out", str(tmp / "est"),
                                                          "--no-figures"],
        }
        res = {name: _time(cmd, a.repeat, tmp) for name, cmd in cmds.items()}
    from rich.console import Console
    from rich.table import Table

    tab = Table(title=f"aerowrench start-up (fresh processes, median of {a.repeat})")
    for c in ("command", "median (s)", "best (s)"):
        tab.add_column(c, justify="left" if c == "command" else "right")
    for name, ts in res.items():
        med = statistics.median(ts)
        mark = ""
        if name == "aerowrench --help":
            mark = f"  (aim <= {AIM_HELP_S} s: {'met' if med <= AIM_HELP_S else 'NOT met'})"
        tab.add_row(name, f"{med:.3f}{mark}", f"{min(ts):.3f}")
    Console().print(tab)
    if a.out is not None:
        from aerowrench.atomic import write_json

        write_json(a.out, {"repeat": a.repeat, "python": sys.version.split()[0],
                           "seconds": res, "median_s": {k: statistics.median(v) for k, v in res.items()},
                           "aim_help_s": AIM_HELP_S})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
