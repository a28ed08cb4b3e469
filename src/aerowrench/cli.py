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

from . import __version__
from .errors import AerowrenchError, ParameterError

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

    from .estimation.wrench import ESTIMATORS
    from .experiments.scenarios import list_scenarios, load_scenario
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
    from .experiments.runner import fmt_num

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
    from .control.tracking import SEED_GAINS
    from .estimation.wrench import EstimatorGains
    from .experiments.runner import run_scenario

    extra = {"controller_gains": SEED_GAINS, "estimator_gains": EstimatorGains()} if seed_gains else {}
    outs = []
    with _progress() as prog:
        for p in paths:
            task = prog.add_task(Path(p).stem, total=1.0)
            o = run_scenario(p, Path(out_root) / Path(p).stem if out_root else None,
                             estimator=args.estimator, seed=args.seed, fmt=args.format,
                             figures=not args.no_figures, log_physics=args.physics_log,
                             progress=lambda f, task=task: prog.update(task, completed=f),
                             plant=getattr(args, "plant", None), **extra)
            outs.append(o)
    _print_summary(outs, title)
    return outs


def cmd_run(args) -> int:
    from .experiments.scenarios import find_scenario, load_scenario

    path = find_scenario(args.scenario)
    load_scenario(path)  # validate before anything is written
    out = Path(args.out) if args.out else Path("runs") / path.stem
    outs = _run_many([path], None, args, f"run {path.stem}")
    from .experiments.runner import write_run

    o = outs[0]
    o.files = write_run(o.scenario, o.result, o.checks, out, args.format, not args.no_figures)
    print(f"wrote {out}/ ({', '.join(sorted(o.files))})")
    return 3 if (args.strict and not o.checks["all_passed"]) else 0


def cmd_reproduce(args) -> int:
    from .experiments.report import write_reproduction
    from .experiments.runner import paper_scenarios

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

    from .experiments.runner import fmt_num
    from .experiments.scenarios import find_scenario, load_scenario
    from .experiments.sweep import run_sweep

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


def cmd_wind_table(args) -> int:
    from .atomic import write_json
    from .experiments.wind_table import format_table, steady_wind_table, summarise

    rows = steady_wind_table(args.vehicle, tuple(args.methods), tuple(args.speeds), args.directions,
                             args.duration, workers=args.workers)
    summ = summarise(rows)
    print(format_table(summ))
    if args.out:
        write_json(args.out, {"summary": summ, "cases": rows})
        print(f"wrote {args.out}")
    return 0


def _observer_from_args(args):
    """The observer of ``estimate`` / ``live``: ``--observer FILE`` (or the log defaults), then the
    command-line settings on top."""
    from .io.offline import LOG_DEFAULTS
    from .observer import load_observer_config

    cfg = load_observer_config(args.observer) if args.observer else LOG_DEFAULTS
    ch = {}
    for name in ("estimator", "k_f", "k_m", "noise", "seed_threshold"):
        v = getattr(args, name)
        if v is not None:
            ch[name] = v
    if args.false_alarms_per_hour is not None:
        ch["false_alarm_rate"] = args.false_alarms_per_hour / 3600.0
    if args.min_force is not None:
        ch.update(min_force=args.min_force, min_force_weight=None)
    if args.min_torque is not None:
        ch.update(min_torque=args.min_torque, min_torque_weight=None)
    if args.aero_model is not None:
        ch["wind"] = {"model": args.aero_model}
    if args.wind_method is not None:
        if args.aero_model is None and cfg.wind is None:
            raise ParameterError("--wind-method", "needs --aero-model (or a [wind] section in --observer)")
        ch.setdefault("wind", {})["method"] = args.wind_method
    if args.hull is not None:
        ch["localisation"] = {"hull": args.hull}
    return cfg.updated(**ch) if ch else cfg


def add_observer_options(p) -> None:
    """The observer settings of ``estimate`` and ``live``."""
    from .estimation.wrench import ESTIMATORS

    g = p.add_argument_group("observer", "estimator, detectors, wind and localisation (override --observer)")
    g.add_argument("--observer", default=None, metavar="FILE",
                   help="observer TOML (estimator, gains, detectors, [wind], [localisation])")
    g.add_argument("--estimator", choices=ESTIMATORS, default=None, help="default hybrid")
    g.add_argument("--k-f", type=float, default=None, metavar="1/s", help="force gain (default 2)")
    g.add_argument("--k-m", type=float, default=None, metavar="1/s", help="torque gain (default 6)")
    g.add_argument("--noise", default=None,
                   help="detector calibration noise: log (the default), realistic or perfect")
    g.add_argument("--false-alarms-per-hour", type=float, default=None, metavar="N",
                   help="design false-alarm rate of the detectors (default 1)")
    g.add_argument("--min-force", type=float, default=None, metavar="N",
                   help="chi-square force floor (default 10%% of the weight)")
    g.add_argument("--min-torque", type=float, default=None, metavar="N·m",
                   help="chi-square torque floor (default 2%% of weight × arm)")
    g.add_argument("--seed-threshold", type=float, default=None, metavar="N·m",
                   help="the seed detector's threshold (default 0.2)")
    g.add_argument("--aero-model", default=None, metavar="FILE",
                   help="aerodynamic model (.aero.npz from fit-aero, or a preset's shipped one): wind "
                        "estimation and the aerodynamic/contact split")
    g.add_argument("--wind-method", choices=("power", "force", "mlp", "fusion"), default=None)
    g.add_argument("--hull", default=None, metavar="HULL",
                   help="localise contacts on a hull: vehicle, vehicle+guards or a JSON file of points")


def cmd_estimate(args) -> int:
    from .io.offline import estimate_log

    res = estimate_log(args.log, vehicle=args.vehicle, out_dir=Path(args.out),
                       observer=_observer_from_args(args), fmt=args.format, figures=not args.no_figures)
    for w in res.warnings:
        print(f"aerowrench: warning: {w}", file=sys.stderr)
    for line in res.summary_lines():
        print(line)
    return 0


def cmd_identify(args) -> int:
    from .io.offline import identify_log

    res = identify_log(args.log, out=Path(args.out), mass=args.mass)
    for line in res.summary_lines():
        print(line)
    return 0


def cmd_wind_tunnel(args) -> int:
    from .aero.windtunnel import TunnelConfig, run_tunnel, tunnel_points, write_dataset
    from .sensors import SENSOR_PRESETS
    from .vehicle import get_preset

    vehicle = get_preset(args.vehicle)
    kw = {k: tuple(v) for k, v in (("speeds", args.speeds), ("verticals", args.verticals),
                                    ("loads", args.loads)) if v}
    for k in ("settle_s", "record_s"):
        if getattr(args, k) is not None:
            kw[k] = getattr(args, k)
    cfg = TunnelConfig(directions=args.directions, sensors=SENSOR_PRESETS[args.sensors], seed=args.seed, **kw)
    out = Path(args.out) if args.out else Path("runs") / "windtunnel" / f"{vehicle.name}.parquet"
    n = len(tunnel_points(cfg))
    t0 = time.perf_counter()
    with _progress() as prog:
        task = prog.add_task(f"wind tunnel, {vehicle.name}, {n} points", total=1.0)
        df, meta = run_tunnel(vehicle, config=cfg, workers=args.workers,
                              progress=lambda f: prog.update(task, completed=f))
    write_dataset(out, df, meta)
    print(f"wrote {out}: {len(df)} points ({meta['n_settled']} settled) in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_fit_aero(args) -> int:
    from .aero.windtunnel import comparison_table, fit_aero, read_dataset

    ds = read_dataset(args.dataset)
    model = fit_aero(ds, holdout=args.holdout, seed=args.seed, mlp=not args.no_mlp, hidden=args.hidden)
    out = Path(args.out) if args.out else Path(args.dataset).with_suffix(".aero.npz")
    model.save(out)
    r = model.report
    print(f"{model.vehicle}: {r['n_train']} training and {r['n_test']} held-out conditions")
    print(f"rotor drag d_xy = {model.d_xy:.4g}, d_z = {model.d_z:.4g} N/((m/s)(rad/s)); "
          f"body C_D·A = {model.cd_area:.4g} m²; inflow k = {model.k_inflow:.4g} N/((m/s)(rad/s))")
    print(f"power: P_el = {model.p_idle:.3g} W + P_a / {model.eta:.3f}; residual "
          f"{r['power_residual_rms_W']:.3g} W RMS; force residual (x, y, z) "
          f"{', '.join(f'{x:.3g}' for x in r['force_residual_rms_N'])} N RMS")
    if r.get("comparison"):
        print("airspeed on held-out conditions:")
        print(comparison_table(r["comparison"]))
    print(f"wrote {out}")
    return 0


def _add_aero_commands(sub) -> None:
    from .sensors import SENSOR_PRESETS
    from .vehicle import PRESETS

    p = sub.add_parser("wind-tunnel",
                       help="hold a vehicle in swept steady winds; write a calibration data set")
    p.add_argument("--vehicle", choices=sorted(PRESETS), default="seed", help="vehicle preset (default seed)")
    p.add_argument("--out", default=None, help="Parquet file (default runs/windtunnel/<vehicle>.parquet)")
    p.add_argument("--speeds", type=float, nargs="+", default=None,
                   help="horizontal wind speeds, m/s (default 0 1 2 3 4 5 6 8 10 12)")
    p.add_argument("--directions", type=int, default=12, help="wind azimuths, evenly spaced (default 12)")
    p.add_argument("--verticals", type=float, nargs="+", default=None,
                   help="vertical wind components, m/s NED (+ = downdraft; default -1 0 1)")
    p.add_argument("--loads", type=float, nargs="+", default=None,
                   help="extra weight as a fraction of the vehicle's, the thrust levels (default 0 0.3)")
    p.add_argument("--settle-s", dest="settle_s", type=float, default=None,
                   help="hold before recording, s (default 6)")
    p.add_argument("--record-s", dest="record_s", type=float, default=None,
                   help="averaging window, s (default 2)")
    p.add_argument("--sensors", choices=sorted(SENSOR_PRESETS), default="realistic", help="sensor noise")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed")
    p.add_argument("--workers", type=int, default=None, help="parallel processes (default: one per CPU)")
    p.set_defaults(func=cmd_wind_tunnel)

    p = sub.add_parser("fit-aero", help="identify the estimator's aero model and the airspeed MLP from a "
                                        "wind-tunnel data set")
    p.add_argument("dataset", help="Parquet file from 'aerowrench wind-tunnel'")
    p.add_argument("--out", default=None, help="model file (default <dataset>.aero.npz)")
    p.add_argument("--holdout", type=float, default=0.25,
                   help="fraction of (speed, direction) conditions held out for the comparison "
                        "(default 0.25)")
    p.add_argument("--seed", type=int, default=0, help="seed of the split and the MLP")
    p.add_argument("--hidden", type=int, default=32, help="hidden units of the MLP (default 32)")
    p.add_argument("--no-mlp", action="store_true", help="physical model only (no scikit-learn needed)")
    p.set_defaults(func=cmd_fit_aero)


def build_parser() -> argparse.ArgumentParser:
    from .estimation.wrench import ESTIMATORS

    ap = argparse.ArgumentParser(
        prog="aerowrench",
        description="External wrench estimation, wind/contact discrimination, contact detection and "
                    "wrench-compensating control for multirotors: simulate the seed paper's experiments "
                    "and scenarios (built-in or MuJoCo plant, physical wind), sweep them, build the "
                    "estimator's aero model in a virtual wind tunnel, estimate from real flight logs.",
        epilog=EPILOG,
    )
    ap.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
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
    p.add_argument("--plant", choices=("builtin", "mujoco"), default=None,
                   help="simulator: the built-in RK4 plant or MuJoCo (default: mujoco for scenarios "
                        "with a [world], builtin otherwise)")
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

    p = sub.add_parser("wind-table", help="steady-wind accuracy of each online wind estimator (table)")
    p.add_argument("--vehicle", default="seed")
    p.add_argument("--methods", nargs="+", default=["power", "force", "mlp", "fusion"],
                   choices=["power", "force", "mlp", "fusion"])
    p.add_argument("--speeds", nargs="+", type=float, default=[0.0, 2.0, 4.0, 6.0, 8.0, 10.0], help="m/s")
    p.add_argument("--directions", type=int, default=8)
    p.add_argument("--duration", type=float, default=8.0, help="s per case")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default=None, help="JSON file for every case")
    p.set_defaults(func=cmd_wind_table)

    p = sub.add_parser("estimate", help="estimate wrench and contact from a PX4 ULog or CSV/Parquet log")
    p.add_argument("log")
    p.add_argument("--vehicle", default=None,
                   help="preset name or vehicle TOML (from 'aerowrench identify'); default: from the log")
    p.add_argument("--out", default="runs/estimate", help="output folder")
    p.add_argument("--format", choices=("parquet", "csv"), default="parquet")
    add_observer_options(p)
    p.add_argument("--no-figures", action="store_true")
    p.set_defaults(func=cmd_estimate)

    p = sub.add_parser("identify", help="identify a vehicle file (thrust model, drag) from a flight log")
    p.add_argument("log")
    p.add_argument("--out", default="vehicle.toml", help="vehicle file to write")
    p.add_argument("--mass", type=float, default=None, help="known mass (kg); else per unit mass")
    p.set_defaults(func=cmd_identify)
    _add_aero_commands(sub)
    from .io.live import add_commands

    add_commands(sub, observer_options=add_observer_options, observer_config=_observer_from_args)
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
