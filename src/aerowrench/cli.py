"""The ``aerowrench`` command line.

Exit codes: 0 success; 2 bad input (parameter, scenario, log: the message
names the field); 3 a run finished but failed its scenario checks (only with
``--strict``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .errors import AerowrenchError

EPILOG = "Units SI; world frame NED, body FRD, quaternions (w, x, y, z). Docs: README.md, docs/."


def _progress():
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>5.1f}%"),
                    TimeElapsedColumn(), TimeRemainingColumn(), transient=False)


def cmd_list(args) -> int:
    from rich.console import Console
    from rich.table import Table

    from .estimation import ESTIMATORS
    from .scenarios import list_scenarios, load_scenario
    from .vehicle import PRESETS

    con = Console()
    tab = Table(title="scenarios")
    for c in ("name", "paper", "vehicle", "duration (s)", "description"):
        tab.add_column(c, overflow="fold")
    for p in list_scenarios():
        sc = load_scenario(p)
        tab.add_row(sc.name, sc.paper, sc.vehicle.preset, f"{sc.sim.duration:g}", sc.description[:90])
    con.print(tab)
    con.print("vehicle presets: " + ", ".join(PRESETS))
    con.print("estimators: " + ", ".join(ESTIMATORS))
    return 0


def _summary_rows(outs):
    from .runner import fmt_num

    rows = []
    for o in outs:
        m = o.result.metrics
        rows.append([
            o.scenario.name, m["estimator"], m["vehicle"], fmt_num(m["force_rmse_N"]),
            fmt_num(m["torque_rmse_Nm"]), fmt_num(m["position_max_err_m"]),
            fmt_num(m["recovery_time_s"]), fmt_num(m["chi2_detection_latency_s"]),
            fmt_num(m["seed_detection_latency_s"]), fmt_num(m["realtime_factor"]),
            "PASS" if o.checks["all_passed"] else "FAIL",
        ])
    return rows


SUMMARY_HEAD = ["scenario", "estimator", "vehicle", "force RMSE (N)", "torque RMSE (N·m)",
                "max pos. err (m)", "recovered at (s)", "chi2 latency (s)", "seed latency (s)",
                "× real time", "checks"]


def _print_summary(outs, title):
    from rich.console import Console
    from rich.table import Table

    tab = Table(title=title, title_justify="left")
    for h in SUMMARY_HEAD:
        tab.add_column(h)
    for r in _summary_rows(outs):
        tab.add_row(*r)
    Console(width=max(160, Console().width)).print(tab)


def _run_many(paths, out_root, args, title, seed_gains=False):
    from .control import SEED_GAINS
    from .estimation import EstimatorGains
    from .runner import run_scenario

    extra = {"controller_gains": SEED_GAINS, "estimator_gains": EstimatorGains()} if seed_gains else {}
    outs = []
    with _progress() as prog:
        for p in paths:
            task = prog.add_task(Path(p).stem, total=1.0)
            o = run_scenario(p, Path(out_root) / Path(p).stem if out_root else None,
                             estimator=args.estimator, seed=args.seed, fmt=args.format,
                             figures=not args.no_figures, log_physics=args.physics_log,
                             progress=lambda f, task=task: prog.update(task, completed=f), **extra)
            outs.append(o)
    _print_summary(outs, title)
    return outs


def cmd_run(args) -> int:
    from .scenarios import find_scenario, load_scenario

    path = find_scenario(args.scenario)
    load_scenario(path)  # validate before anything is written
    out = Path(args.out) if args.out else Path("runs") / path.stem
    outs = _run_many([path], None, args, f"run {path.stem}")
    from .runner import write_run

    o = outs[0]
    o.files = write_run(o.scenario, o.result, o.checks, out, args.format, not args.no_figures)
    print(f"wrote {out}/ ({', '.join(sorted(o.files))})")
    return 3 if (args.strict and not o.checks["all_passed"]) else 0


def cmd_reproduce(args) -> int:
    from .report import write_reproduction
    from .runner import paper_scenarios

    out = Path(args.out)
    t0 = time.perf_counter()
    paths = paper_scenarios()
    outs = _run_many(paths, out, args, "seed paper experiments (aerowrench tuning)")
    base = _run_many(paths, out / "seed_gains", args, "the same with the seed's own gains",
                     seed_gains=True)
    idx = write_reproduction(outs, out, base)
    print(f"wrote {idx} and {len(outs)} run folders in {time.perf_counter() - t0:.1f} s")
    ok = all(o.checks["all_passed"] for o in outs)
    return 3 if (args.strict and not ok) else 0


def cmd_sweep(args) -> int:
    from rich.console import Console
    from rich.table import Table

    from .runner import fmt_num
    from .scenarios import find_scenario, load_scenario
    from .sweep import run_sweep

    path = find_scenario(args.scenario)
    load_scenario(path)
    out = Path(args.out) if args.out else Path("runs") / f"sweep_{path.stem}"
    kw = {"estimator": args.estimator} if args.estimator else {}
    with _progress() as prog:
        task = prog.add_task(f"{path.stem} × {args.runs}", total=1.0)
        res = run_sweep(path, args.runs, out, base_seed=args.base_seed, workers=args.workers,
                        window=args.window, progress=lambda f: prog.update(task, completed=f), **kw)
    s = res.summary
    tab = Table(title=f"sweep {s['scenario']}: {s['runs']} runs, "
                f"{s['contact_free_hours']:.2f} h contact-free", title_justify="left")
    for h in ("detector", "contacts", f"detected ≤ {args.window:g} s", "rate (95 % CI)",
              "median latency (s)", "false alarms", "per hour (95 % CI)"):
        tab.add_column(h)
    for name, d in s["detectors"].items():
        lo, hi = d["detection_rate_ci95"]
        flo, fhi = d["false_alarms_per_hour_ci95"]
        tab.add_row(name, str(d["contacts"]), str(d["detected_within_window"]),
                    f"{fmt_num(d['detection_rate'])} ({fmt_num(lo)}–{fmt_num(hi)})",
                    fmt_num(d["median_latency_s"]), str(d["false_alarm_stretches"]),
                    f"{fmt_num(d['false_alarms_per_hour'])} ({fmt_num(flo)}–{fmt_num(fhi)})")
    Console(width=max(140, Console().width)).print(tab)
    print(f"wrote {out}/ ({', '.join(sorted(res.files))})")
    return 0


def cmd_estimate(args) -> int:
    from .offline import estimate_log

    res = estimate_log(args.log, vehicle=args.vehicle, out_dir=Path(args.out), estimator=args.estimator,
                       fmt=args.format, figures=not args.no_figures)
    for line in res.summary_lines():
        print(line)
    return 0


def cmd_identify(args) -> int:
    from .offline import identify_log

    res = identify_log(args.log, out=Path(args.out), mass=args.mass)
    for line in res.summary_lines():
        print(line)
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .estimation import ESTIMATORS

    ap = argparse.ArgumentParser(
        prog="aerowrench",
        description="External wrench estimation, contact detection and wrench-compensating control "
                    "for multirotors: simulate the seed paper's experiments, run scenarios, estimate "
                    "from real flight logs.",
        epilog=EPILOG,
    )
    sub = ap.add_subparsers(dest="command", required=True)

    def run_opts(p):
        p.add_argument("--estimator", choices=ESTIMATORS, default=None,
                       help="override the scenario's estimator")
        p.add_argument("--seed", type=int, default=None,
                       help="run seed: varies sensor noise and every random disturbance")
        p.add_argument("--format", choices=("parquet", "csv"), default="parquet", help="log format")
        p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
        p.add_argument("--strict", action="store_true", help="exit 3 if a scenario check fails")
        p.add_argument("--physics-log", action="store_true",
                       help="also write the truth at every physics step (truth_physics.<format>)")

    p = sub.add_parser("list", help="list scenarios, vehicle presets and estimators")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("run", help="run one scenario (name or .toml path)")
    p.add_argument("scenario")
    p.add_argument("--out", default=None, help="output folder (default runs/<scenario>)")
    run_opts(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("reproduce", help="run all of the seed paper's experiments, with a summary")
    p.add_argument("--out", default="runs/reproduce", help="output folder")
    run_opts(p)
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("sweep", help="seeded Monte-Carlo runs of a scenario in parallel: rates, CIs, ROC")
    p.add_argument("scenario")
    p.add_argument("--runs", type=int, default=100, help="number of seeded runs")
    p.add_argument("--base-seed", type=int, default=1000, help="run i uses seed base_seed + i")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--window", type=float, default=0.1, help="detection window after onset (s)")
    p.add_argument("--estimator", choices=ESTIMATORS, default=None)
    p.add_argument("--out", default=None, help="output folder (default runs/sweep_<scenario>)")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("estimate", help="estimate wrench and contact from a PX4 ULog or CSV/Parquet log")
    p.add_argument("log")
    p.add_argument("--vehicle", default=None,
                   help="preset name or vehicle TOML (from 'aerowrench identify'); default: from the log")
    p.add_argument("--out", default="runs/estimate", help="output folder")
    p.add_argument("--estimator", choices=ESTIMATORS, default="hybrid")
    p.add_argument("--format", choices=("parquet", "csv"), default="parquet")
    p.add_argument("--no-figures", action="store_true")
    p.set_defaults(func=cmd_estimate)

    p = sub.add_parser("identify", help="identify a vehicle file (thrust model, drag) from a flight log")
    p.add_argument("log")
    p.add_argument("--out", default="vehicle.toml", help="vehicle file to write")
    p.add_argument("--mass", type=float, default=None, help="known mass (kg); else per unit mass")
    p.set_defaults(func=cmd_identify)
    return ap


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        return args.func(args)
    except AerowrenchError as e:
        print(f"aerowrench: error: {e}", file=sys.stderr)
        return 2
    except FileNotFoundError as e:
        print(f"aerowrench: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
