"""The ``aerowrench`` command line.

Exit codes: 0 success; 2 bad input (an argument, parameter, scenario, log, or an output that
cannot be written: one line ``aerowrench: error: ...`` naming it and why); 3 a run finished but
failed its scenario checks (only with ``--strict``); 130 interrupted (Ctrl-C), 143 terminated
(SIGTERM). Outputs are whole or absent: an interrupted or failed command leaves no partial file
or folder (see :mod:`aerowrench.atomic`).
"""

from __future__ import annotations

import argparse
import math
import re
import signal
import sys
import time
from pathlib import Path

from . import __version__
from .errors import AerowrenchError, ParameterError, did_you_mean

EPILOG = "Units SI; world frame NED, body FRD, quaternions (w, x, y, z). Docs: README.md, docs/."


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``aerowrench: error: ...``, status 2) and 'did you mean'."""

    def error(self, message):
        m = re.search(r"invalid choice: '(.*?)' \(choose from (.*)\)", message)
        if m:
            message += did_you_mean(m[1], re.findall(r"'([^']*)'", m[2]))
        message = " ".join(message.split())
        self.exit(2, f"aerowrench: error: {message} (see '{self.prog} --help')\n")


def _number(kind, lo=None, hi=None, lo_open=False, name=None):
    """An argparse ``type=``: a finite int or float within [lo, hi] (``lo_open``: > lo)."""

    def conv(text):
        try:
            v = kind(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(
                f"expected {'an integer' if kind is int else 'a number'}, got {text!r}") from None
        if kind is float and not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise argparse.ArgumentTypeError(f"must be {'>' if lo_open else '>='} {lo:g}, got {text!r}")
        if hi is not None and v > hi:
            raise argparse.ArgumentTypeError(f"must be <= {hi:g}, got {text!r}")
        return v

    conv.__name__ = name or kind.__name__
    return conv


#: argparse types: seeds, counts and workers are integers (seeds >= 0, counts >= 1); every float
#: is finite.
SEED = _number(int, 0, name="seed")
COUNT = _number(int, 1, name="count")
WORKERS = _number(int, 1, 1024, name="workers")
FINITE = _number(float, name="finite")
NONNEG = _number(float, 0.0, name="nonneg")
POSITIVE = _number(float, 0.0, lo_open=True, name="positive")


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
    from ._choices import ESTIMATORS
    from ._term import console, print_scenarios
    from .experiments.scenarios import list_scenarios, load_scenario
    from .vehicle import PRESETS

    con = console()
    rows = []
    for p in list_scenarios():
        sc = load_scenario(p)
        rows.append((sc.name, sc.paper, sc.vehicle.preset, f"{sc.sim.duration:g}", sc.description))
    print_scenarios(con, rows)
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
    from ._term import console, print_table

    print_table(console(), SUMMARY_HEAD, _summary_rows(outs), title)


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
                             plant=getattr(args, "plant", None),
                             compiled=not getattr(args, "python_loop", False), **extra)
            outs.append(o)
    _print_summary(outs, title)
    return outs


def cmd_run(args) -> int:
    from .atomic import check_output_dir
    from .experiments.scenarios import find_scenario, load_scenario

    path = find_scenario(args.scenario)
    load_scenario(path)  # validate before anything is written
    out = check_output_dir(Path(args.out) if args.out else Path("runs") / path.stem)
    outs = _run_many([path], None, args, f"run {path.stem}")
    from .experiments.runner import write_run

    o = outs[0]
    o.files = write_run(o.scenario, o.result, o.checks, out, args.format, not args.no_figures)
    from ._term import observer_health_lines, wrote_line

    for line in observer_health_lines(o.result.metrics, len(o.result.log)):
        print(line)
    print(wrote_line(out, o.files))
    return 3 if (args.strict and not o.checks["all_passed"]) else 0


def cmd_reproduce(args) -> int:
    from .atomic import atomic_dir
    from .experiments.report import write_reproduction
    from .experiments.runner import paper_scenarios

    out = Path(args.out)
    t0 = time.perf_counter()
    paths = paper_scenarios()
    with atomic_dir(out) as tmp:  # the whole tree appears at the end, or not at all
        outs = _run_many(paths, tmp, args, "seed paper experiments (aerowrench tuning)")
        base = _run_many(paths, tmp / "seed_gains", args, "the same with the seed's own gains",
                         seed_gains=True)
        idx = write_reproduction(outs, tmp, base)
    idx = out / Path(idx).relative_to(tmp)
    print(f"wrote {idx} and {len(outs)} run folders in {time.perf_counter() - t0:.1f} s")
    ok = all(o.checks["all_passed"] for o in outs)
    return 3 if (args.strict and not ok) else 0


def cmd_sweep(args) -> int:
    from ._term import console, observer_health_lines, print_table, wrote_line
    from .atomic import check_output_dir
    from .experiments.runner import fmt_num
    from .experiments.scenarios import find_scenario, load_scenario
    from .experiments.sweep import run_sweep, user_table

    path = find_scenario(args.scenario)
    load_scenario(path)
    out = check_output_dir(Path(args.out) if args.out else Path("runs") / f"sweep_{path.stem}")
    kw = {"estimator": args.estimator} if args.estimator else {}
    if args.duration is not None:
        kw["duration"] = args.duration
    where = f" on {args.scheduler}" if args.scheduler else ""
    with _progress() as prog:
        task = prog.add_task(f"{path.stem} × {args.runs}{where}", total=1.0)
        res = run_sweep(path, args.runs, out, base_seed=args.base_seed, workers=args.workers,
                        window=args.window, tolerance=args.tolerance, latch=args.latch,
                        scheduler=args.scheduler, chunk_size=args.chunk_size, resume=args.resume,
                        progress=lambda f: prog.update(task, completed=f), **kw)
    if res.reused_runs:
        print(f"resumed: {res.reused_runs} of {args.runs} runs from the finished chunks of an earlier start")
    s = res.summary
    head = ("detector", "contacts", f"detected ≤ {args.window:g} s", "rate (95 % CI)",
            "median latency (s)", "false alarms", "per hour (95 % CI)")
    rows = []
    for name, d in s["detectors"].items():
        lo, hi = d["detection_rate_ci95"]
        flo, fhi = d["false_alarms_per_hour_ci95"]
        rows.append([name, str(d["contacts"]), str(d["detected_within_window"]),
                     f"{fmt_num(d['detection_rate'])} ({fmt_num(lo)}–{fmt_num(hi)})",
                     fmt_num(d["median_latency_s"]), str(d["false_alarm_stretches"]),
                     f"{fmt_num(d['false_alarms_per_hour'])} ({fmt_num(flo)}–{fmt_num(fhi)})"])
    print_table(console(), head, rows, f"sweep {s['scenario']}: {s['runs']} runs, "
                f"{s['contact_free_hours']:.2f} h contact-free")
    print_table(console(), *user_table(s))
    h = s["observer_health"]
    for line in observer_health_lines(h, h["samples"], indent=""):
        print(f"over the runs: {line}")
    print(wrote_line(out, res.files))
    return 0


def cmd_wind_table(args) -> int:
    from .atomic import check_output_file, write_json
    from .experiments.scenarios import models_dir
    from .experiments.wind_table import format_table, steady_wind_table, summarise
    from .vehicle import get_preset

    get_preset(args.vehicle)  # a bad name fails here, not in every worker
    model = models_dir() / f"{args.vehicle}.aero.npz"
    if not model.exists():
        raise ParameterError("--vehicle", f"preset {args.vehicle!r} has no shipped aerodynamic model "
                                          f"({model.name}); the wind estimators need one")
    if args.out:
        check_output_file(args.out)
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
    if args.adapt is not None:
        if args.aero_model is None and cfg.wind is None:
            raise ParameterError("--adapt", "needs --aero-model (or a [wind] section in --observer)")
        ch.setdefault("wind", {}).update(adapt=True, adapt_drag=args.adapt == "drag")
    if args.hull is not None:
        ch["localisation"] = {"hull": args.hull}
    return cfg.updated(**ch) if ch else cfg


def add_observer_options(p) -> None:
    """The observer settings of ``estimate`` and ``live``."""
    from ._choices import ESTIMATORS, WIND_METHODS

    g = p.add_argument_group("observer", "estimator, detectors, wind and localisation (override --observer)")
    g.add_argument("--observer", default=None, metavar="FILE",
                   help="observer TOML (estimator, gains, detectors, [wind], [localisation])")
    g.add_argument("--estimator", choices=ESTIMATORS, default=None, help="default hybrid")
    g.add_argument("--k-f", type=POSITIVE, default=None, metavar="1/s", help="force gain (default 2)")
    g.add_argument("--k-m", type=POSITIVE, default=None, metavar="1/s", help="torque gain (default 6)")
    g.add_argument("--noise", default=None,
                   help="detector calibration noise: log (the default), realistic or perfect")
    g.add_argument("--false-alarms-per-hour", type=POSITIVE, default=None, metavar="N",
                   help="design false-alarm rate of the detectors (default 1)")
    g.add_argument("--min-force", type=NONNEG, default=None, metavar="N",
                   help="chi-square force floor (default 10%% of the weight)")
    g.add_argument("--min-torque", type=NONNEG, default=None, metavar="N·m",
                   help="chi-square torque floor (default 2%% of weight × arm)")
    g.add_argument("--seed-threshold", type=POSITIVE, default=None, metavar="N·m",
                   help="the seed detector's threshold (default 0.2)")
    g.add_argument("--aero-model", default=None, metavar="FILE",
                   help="aerodynamic model (.aero.npz from fit-aero, or a preset's shipped one): wind "
                        "estimation and the aerodynamic/contact split")
    g.add_argument("--wind-method", choices=WIND_METHODS, default=None)
    g.add_argument("--adapt", choices=("gains", "drag"), default=None,
                   help="adapt the aerodynamic model online: its thrust and power gains, or those and "
                        "its drag and inflow term, learnt where the vehicle manoeuvres ([wind] adapt, "
                        "adapt_drag; the learnt terms go to the log and the summary)")
    g.add_argument("--hull", default=None, metavar="HULL",
                   help="localise contacts on a hull: vehicle, vehicle+guards or a JSON file of points")


def cmd_estimate(args) -> int:
    from .atomic import atomic_dir
    from .io.offline import estimate_log

    out = Path(args.out)
    observer = _observer_from_args(args)
    with atomic_dir(out) as tmp:  # whole or absent
        res = estimate_log(args.log, vehicle=args.vehicle, out_dir=tmp, observer=observer,
                           fmt=args.format, figures=not args.no_figures, frame=args.frame,
                           quat_order=args.quat_order, nan_policy=args.nan_policy)
    res.files = {k: out / Path(v).relative_to(tmp) if Path(v).is_relative_to(tmp) else v
                 for k, v in res.files.items()}
    for w in res.warnings:
        print(f"aerowrench: warning: {w}", file=sys.stderr)
    for line in res.summary_lines():
        print(line)
    return 0


def cmd_identify(args) -> int:
    from .atomic import check_output_file
    from .io.offline import identify_log

    actuator = None
    if args.input is not None or args.thr_mdl_fac is not None or args.pwm_range is not None:
        from .io.actuators import ActuatorModel

        kw = {"kind": args.input or ("pwm" if args.pwm_range is not None else "motor_cmd")}
        if args.pwm_range is not None:
            kw.update(pwm_min=args.pwm_range[0], pwm_max=args.pwm_range[1])
        actuator = ActuatorModel.px4(args.thr_mdl_fac or 0.0, **kw)
    res = identify_log(args.log, out=check_output_file(args.out), mass=args.mass, vehicle=args.vehicle,
                       frame=args.frame, quat_order=args.quat_order, nan_policy=args.nan_policy,
                       actuator=actuator,
                       figures=not args.no_figures)
    for w in res.warnings:
        print(f"aerowrench: warning: {w}", file=sys.stderr)
    for line in res.summary_lines():
        print(line)
    return 0


def add_convention_options(p) -> None:
    """``--frame`` / ``--quat-order`` of ``estimate`` and ``identify`` (CSV/Parquet logs)."""
    from ._choices import FRAMES, QUAT_ORDERS

    p.add_argument("--frame", choices=FRAMES, default=None,
                   help="the log's world/body frames when the file does not declare them (default ned-frd)")
    p.add_argument("--quat-order", choices=QUAT_ORDERS, default=None,
                   help="the log's quaternion order when the file does not declare it (default wxyz)")


def add_nan_policy_option(p, default: str, what: str) -> None:
    """``--nan-policy`` of ``estimate`` and ``identify`` (CSV/Parquet logs)."""
    from ._choices import NAN_POLICIES

    p.add_argument("--nan-policy", choices=NAN_POLICIES, default=default,
                   help=f"NaN/inf samples in a CSV/Parquet log: {what} (default {default})")


def cmd_wind_tunnel(args) -> int:
    from .aero.windtunnel import TunnelConfig, run_tunnel, tunnel_points, write_dataset
    from .atomic import check_output_file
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
    check_output_file(out)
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
    from .atomic import check_output_file

    ds = read_dataset(args.dataset)
    out = check_output_file(Path(args.out) if args.out else Path(args.dataset).with_suffix(".aero.npz"))
    model = fit_aero(ds, holdout=args.holdout, seed=args.seed, mlp=not args.no_mlp, hidden=args.hidden)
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
    p.add_argument("--speeds", type=NONNEG, nargs="+", default=None,
                   help="horizontal wind speeds, m/s (default 0 1 2 3 4 5 6 8 10 12)")
    p.add_argument("--directions", type=_number(int, 1, 3600), default=12,
                   help="wind azimuths, evenly spaced (default 12)")
    p.add_argument("--verticals", type=FINITE, nargs="+", default=None,
                   help="vertical wind components, m/s NED (+ = downdraft; default -1 0 1)")
    p.add_argument("--loads", type=NONNEG, nargs="+", default=None,
                   help="extra weight as a fraction of the vehicle's, the thrust levels (default 0 0.3)")
    p.add_argument("--settle-s", dest="settle_s", type=NONNEG, default=None,
                   help="hold before recording, s (default 6)")
    p.add_argument("--record-s", dest="record_s", type=POSITIVE, default=None,
                   help="averaging window, s (default 2)")
    p.add_argument("--sensors", choices=sorted(SENSOR_PRESETS), default="realistic", help="sensor noise")
    p.add_argument("--seed", type=SEED, default=0, help="sensor-noise seed (integer >= 0)")
    p.add_argument("--workers", type=WORKERS, default=None, help="parallel processes (default: one per CPU)")
    p.set_defaults(func=cmd_wind_tunnel)

    p = sub.add_parser("fit-aero", help="identify the estimator's aero model and the airspeed MLP from a "
                                        "wind-tunnel data set")
    p.add_argument("dataset", help="Parquet file from 'aerowrench wind-tunnel'")
    p.add_argument("--out", default=None, help="model file (default <dataset>.aero.npz)")
    p.add_argument("--holdout", type=_number(float, 0.0, 0.9), default=0.25,
                   help="fraction of (speed, direction) conditions held out for the comparison "
                        "(default 0.25; 0: fit on all, no comparison)")
    p.add_argument("--seed", type=SEED, default=0, help="seed of the split and the MLP (integer >= 0)")
    p.add_argument("--hidden", type=_number(int, 1, 4096), default=32,
                   help="hidden units of the MLP (default 32)")
    p.add_argument("--no-mlp", action="store_true", help="physical model only (no scikit-learn needed)")
    p.set_defaults(func=cmd_fit_aero)


def build_parser() -> argparse.ArgumentParser:
    from ._choices import ESTIMATORS

    ap = _Parser(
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
        p.add_argument("--seed", type=SEED, default=None,
                       help="run seed (integer >= 0): varies sensor noise and every random disturbance")
        p.add_argument("--format", choices=("parquet", "csv"), default="parquet", help="log format")
        p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
        p.add_argument("--strict", action="store_true", help="exit 3 if a scenario check fails")
        p.add_argument("--physics-log", action="store_true",
                       help="also write the truth at every physics step (truth_physics.<format>)")
        p.add_argument("--python-loop", dest="python_loop", action="store_true",
                       help="fly the readable Python loop instead of the compiled one (the same log "
                            "and metrics to 1e-9, about 20-40 times slower)")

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
    p.add_argument("--runs", type=_number(int, 1, 1_000_000), default=100,
                   help="number of seeded runs (1 to 1,000,000)")
    p.add_argument("--base-seed", type=SEED, default=1000,
                   help="run i uses seed base_seed + i (integer >= 0)")
    p.add_argument("--workers", type=WORKERS, default=None,
                   help="local processes (default: all cores; with --scheduler, the cluster's workers)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the chunks on the Dask distributed scheduler at ADDRESS (tcp://host:8786; "
                   "needs the 'dask' extra, and aerowrench on the workers)")
    p.add_argument("--chunk-size", type=COUNT, default=None, metavar="N",
                   help="runs per chunk (default: about four chunks per worker, at most 16 runs)")
    p.add_argument("--resume", action=argparse.BooleanOptionalAction, default=True,
                   help="reuse the finished chunks of an interrupted start of the same sweep, kept in "
                   ".<out>.sweep-chunks beside the output folder (default: yes)")
    p.add_argument("--duration", type=POSITIVE, default=None,
                   help="simulated seconds per run (default: the scenario's)")
    p.add_argument("--window", type=POSITIVE, default=0.1, help="detection window after onset (s, > 0)")
    p.add_argument("--tolerance", type=NONNEG, default=0.5,
                   help="a flag within this time of a contact is the contact's; beyond it, a false "
                   "alarm (s, >= 0)")
    p.add_argument("--latch", type=NONNEG, default=2.0,
                   help="a run is latched when its flag stays up longer than this with no contact "
                   "near (s, >= 0)")
    p.add_argument("--estimator", choices=ESTIMATORS, default=None)
    p.add_argument("--out", default=None, help="output folder (default runs/sweep_<scenario>)")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("wind-table", help="steady-wind accuracy of each online wind estimator (table)")
    p.add_argument("--vehicle", default="seed", help="vehicle preset with a shipped aerodynamic model")
    p.add_argument("--methods", nargs="+", default=["power", "force", "mlp", "fusion"],
                   choices=["power", "force", "mlp", "fusion"])
    p.add_argument("--speeds", nargs="+", type=NONNEG, default=[0.0, 2.0, 4.0, 6.0, 8.0, 10.0], help="m/s")
    p.add_argument("--directions", type=_number(int, 1, 3600), default=8)
    p.add_argument("--duration", type=_number(float, 3.0, 3600.0), default=8.0,
                   help="s per case (3 to 3600; the estimate is averaged over the last 3 s)")
    p.add_argument("--workers", type=WORKERS, default=2)
    p.add_argument("--out", default=None, help="JSON file for every case")
    p.set_defaults(func=cmd_wind_table)

    p = sub.add_parser("estimate", help="estimate wrench and contact from a PX4 ULog or CSV/Parquet log")
    p.add_argument("log")
    p.add_argument("--vehicle", default=None,
                   help="preset name or vehicle TOML (from 'aerowrench identify'); default: from the log")
    p.add_argument("--out", default="runs/estimate", help="output folder")
    p.add_argument("--format", choices=("parquet", "csv"), default="parquet")
    add_convention_options(p)
    add_nan_policy_option(p, "coast", "coast: the observer drops them channel by channel and coasts; "
                          "drop: whole rows dropped; raise: refused")
    add_observer_options(p)
    p.add_argument("--no-figures", action="store_true")
    p.set_defaults(func=cmd_estimate)

    p = sub.add_parser("identify", help="identify a vehicle file (thrust model and curve, motor lag, drag, "
                       "torque bias, inertia) from a PX4 ULog or CSV/Parquet log")
    p.add_argument("log")
    p.add_argument("--out", default="vehicle.toml", help="vehicle file to write (and <out>.fit.png)")
    p.add_argument("--mass", type=POSITIVE, default=None, help="known mass (kg); else per unit mass")
    p.add_argument("--vehicle", default=None,
                   help="preset or vehicle TOML giving geometry and limits (required for CSV/Parquet); "
                        "its [actuator] table declares the input")
    add_convention_options(p)
    add_nan_policy_option(p, "drop", "drop: the rows are left out of the fits; raise: refused "
                          "(coast is the same as drop here)")
    p.add_argument("--input", choices=("omega", "motor_cmd", "pwm", "thrust_sp"), default=None,
                   help="which rotor input to identify the thrust model on (default: what the log has)")
    p.add_argument("--thr-mdl-fac", type=float, default=None, metavar="F",
                   help="declared thrust-curve shape rel = F·x² + (1-F)·x, kept when the flight does not "
                        "span enough of the command range (default 0)")
    p.add_argument("--pwm-range", type=float, nargs=2, default=None, metavar=("MIN", "MAX"),
                   help="command range of meas_pwm_* (default 1000 2000)")
    p.add_argument("--no-figures", action="store_true", help="skip the fit-report figure")
    p.set_defaults(func=cmd_identify)
    _add_aero_commands(sub)
    from .io.live import add_commands

    add_commands(sub, observer_options=add_observer_options, observer_config=_observer_from_args)
    return ap


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that temporaries are removed on the way out."""


def _on_sigterm(signum, frame):
    raise Terminated(signum)


def _one_line(msg, limit: int = 1000) -> str:
    """A message on one line, its middle elided beyond ``limit`` characters."""
    msg = " ".join(str(msg).split())
    if len(msg) > limit:
        msg = f"{msg[:limit // 2]} … {msg[-limit // 2:]}"
    return msg


def _validation_message(e) -> str:
    """A pydantic ``ValidationError`` as ``Model.field: why`` (the first error, and a count)."""
    errs = e.errors(include_url=False)
    if not errs:
        return str(e)
    first = errs[0]
    loc = ".".join(str(x) for x in first.get("loc", ()))
    msg = f"{e.title}{'.' + loc if loc else ''}: {first.get('msg', 'invalid')}"
    if "input" in first and not isinstance(first["input"], dict | list):
        msg += f" (got {first['input']!r})"
    if len(errs) > 1:
        msg += f"; and {len(errs) - 1} more"
    return msg


def error_message(e: BaseException) -> str | None:
    """The one-line message of a user-facing error (``None`` for anything else, a bug)."""
    if isinstance(e, AerowrenchError):
        return str(e)
    try:
        from pydantic import ValidationError
    except ImportError:  # pragma: no cover - pydantic is a dependency
        ValidationError = ()  # noqa: N806
    if ValidationError and isinstance(e, ValidationError):
        return _validation_message(e)
    if isinstance(e, OSError):
        name = e.filename if e.filename is not None else None
        why = e.strerror or str(e) or type(e).__name__
        return f"{name}: {why}" if name is not None else why
    return None


def main(argv=None) -> int:
    """Run the command line; returns the exit status (see the module's docstring)."""
    import threading

    in_main = threading.current_thread() is threading.main_thread()
    old_term = signal.signal(signal.SIGTERM, _on_sigterm) if in_main else None
    try:
        try:
            ap = build_parser()
            args = ap.parse_args(argv)
        except SystemExit as e:  # --help, --version, or a one-line argument error
            return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
        try:
            return args.func(args)
        except BrokenPipeError:  # the reader went away (`aerowrench list | head`)
            import os

            try:
                os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            except OSError:
                pass
            return 0
        except Exception as e:  # noqa: BLE001 - user-facing ones become one line; others re-raised
            msg = error_message(e)
            if msg is None:
                raise
            print(f"aerowrench: error: {_one_line(msg)}", file=sys.stderr)
            return 2
    except KeyboardInterrupt:
        print("aerowrench: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print("aerowrench: terminated", file=sys.stderr)
        return 143
    finally:
        if in_main and old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


if __name__ == "__main__":
    sys.exit(main())
