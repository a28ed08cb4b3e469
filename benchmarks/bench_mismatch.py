"""Wind/contact discrimination when the plant is not the estimator's model (the mismatch table).

Each case perturbs the plant with a ``[mismatch]`` section (rotor drag, body drag, inflow, mass,
motor efficiency); the observer and the controller keep the nominal vehicle and the nominal
aerodynamic model (``seed.aero.npz``). Per case, seeded runs of shipped scenarios:

- ``steady_wind_random`` (steady wind of 0-10 m/s, random direction, 10 s): wind speed RMSE and
  wind vector RMSE (a phantom vertical wind shows in the vector), pooled over the runs (the
  metric's settling window excluded);
- ``steady_wind_manoeuvre`` (the same winds; a 20 s circle, 2 m/s over the ground, then 10 s of
  hover): the same two figures over the hover. With ``--adapt`` its observer also learns the drag
  and the inflow term (``adapt_drag``: observable on the circle, not in hover); without, it adapts
  nothing;
- ``turbulence_manoeuvre`` (the same circle and hover in light Dryden turbulence around 0-8 m/s):
  the wind speed RMSE over the hover, and the false contact stretches of both manoeuvre flights
  (contact-free: every flag is false);
- ``calm_push`` (a 2 N push for 5 s in calm air): the largest shift of the wind estimate during
  the push (m/s) and the contact force RMSE (N, settled samples), mean over the runs;
- ``sweep_quiet_turbulence`` (contact-free, light Dryden turbulence around 0-8 m/s, 60 s): false
  contact stretches per hour (every sample counts, start-up included) and latched runs;
- ``mismatch_contact_1n`` (three 1 N contacts of 2 s in turbulence around 0-12 m/s, 30 s): share
  of contacts flagged within 0.1 s, release-time median/p90/p99 (contact end until the fused flag
  drops; inf: not before the next contact or the end), false stretches per hour during the
  contact sweep (flags farther than 0.5 s from every contact), latched runs.

"Latched": the fused contact flag up for more than 2 s at a stretch with no contact within 0.5 s
(:func:`aerowrench.sim.metrics.flag_figures`). The detector is the fused ``contact`` flag.

Usage::

    python benchmarks/bench_mismatch.py --quick            # ~2 min on 2 free cores
    python benchmarks/bench_mismatch.py --json out.json    # full: 30 min of turbulence per case
    python benchmarks/bench_mismatch.py --quick --adapt    # the observer adapting its model online
    python benchmarks/bench_mismatch.py --adapt --hold     # the wind held during contact (not tracked)
    python benchmarks/bench_mismatch.py --adapt --adapt-drag-all   # the drag scale learnt in every part
    python benchmarks/bench_mismatch.py --adapt --onset 2 1e-3     # with the onset confirmation rule
    python benchmarks/bench_mismatch.py --adapt --base-seed 2000   # other seeds than the defaults'

The wind is tracked during a contact by default (``[wind] track_during_contact``); ``--hold`` runs
the rule before it (the wind held while a contact is flagged), ``--track`` states the default.

Prints a table, then the 1 N contact sweep's runs behind its tails (contacts flagged later than
0.1 s, releases over 1 s, latched runs) by seed and contact: one is flown again by ``aerowrench run``
of a copy of ``mismatch_contact_1n`` with the case's ``[mismatch]`` (and, with ``--adapt``,
``[wind_estimation] adapt = true``), ``--seed S``. ``--json`` also writes every figure (with the
per-case sweep summaries' user figures and run counts, and those runs). With ``--adapt`` a third
table gives the drag and inflow terms the circle taught the model (``est_model_scale_*`` at the end
of both manoeuvre flights, median and p10-p90 over the runs) beside the plant's factors.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

from aerowrench.atomic import write_json
from aerowrench.cli import SEED
from aerowrench.experiments.runner import fmt_num
from aerowrench.experiments.scenarios import MismatchSpec, find_scenario, load_scenario
from aerowrench.experiments.sweep import poisson_ci, run_sweep, wilson

#: the cases of the table: (label, [mismatch] fields)
CASES: tuple[tuple[str, dict], ...] = (
    ("nominal", {}),
    ("rotor drag ×0.7", {"rotor_drag_scale": 0.7}),
    ("rotor drag ×1.3", {"rotor_drag_scale": 1.3}),
    ("body drag ×0.5", {"body_drag_scale": 0.5}),
    ("body drag ×2", {"body_drag_scale": 2.0}),
    ("inflow ×0.7", {"inflow_scale": 0.7}),
    ("inflow ×1.3", {"inflow_scale": 1.3}),
    ("mass +10 %", {"mass_scale": 1.1}),
    ("motor efficiency ×0.9", {"motor_efficiency_scale": 0.9}),
)

#: runs per part: (steady, calm_push, quiet turbulence, 1 N contacts, steady after a manoeuvre,
#: turbulence after a manoeuvre)
RUNS = {"full": (20, 3, 30, 34, 20, 10), "quick": (4, 1, 3, 4, 4, 2)}
PARTS = ("steady_wind_random", "calm_push", "sweep_quiet_turbulence", "mismatch_contact_1n",
         "steady_wind_manoeuvre", "turbulence_manoeuvre")
#: the parts whose flight manoeuvres before its wind is scored: with --adapt they learn the drag too
MANOEUVRE = "steady_wind_manoeuvre"
TURBULENT_MANOEUVRE = "turbulence_manoeuvre"
MANOEUVRES = (MANOEUVRE, TURBULENT_MANOEUVRE)
#: simulated seconds per run of each part (the longest jobs go first)
SECONDS = {"steady_wind_random": 10, "calm_push": 10, "sweep_quiet_turbulence": 60,
           "mismatch_contact_1n": 30, MANOEUVRE: 30, TURBULENT_MANOEUVRE: 30}
DETECTOR = "contact"
WINDOW_S = 0.1


def _part(args):
    """One sweep of one case: (case index, part, summary, runs)."""
    # track: None/True/False
    i, part, n, mm, adapt, track, drag_all, onset, inflow_sigma, base_seed, window = args
    sc = load_scenario(find_scenario(part))
    update = {"mismatch": MismatchSpec(**mm)}
    we = {}
    if part in MANOEUVRES:  # adapting (gains, drag and inflow) with --adapt, nothing without
        we.update(adapt=adapt, adapt_drag=adapt)
        if adapt and inflow_sigma is not None:
            we["adapt_sigma0_inflow"] = inflow_sigma
    elif adapt:  # the scenario's [wind_estimation] adapt = true
        we["adapt"] = True
        if drag_all:
            we["adapt_drag"] = True
    if track is not None:  # track_during_contact = true / false
        we["track_during_contact"] = track
    if onset is not None:  # onset_confirm / onset_level
        we["onset_confirm"], we["onset_level"] = onset
    if window is not None:  # onset_window
        we["onset_window"] = window
    if we:
        update["wind_estimation"] = sc.wind_estimation.model_copy(update=we)
    sc = sc.model_copy(update=update)
    res = run_sweep(sc, n, None, workers=1, window=WINDOW_S, base_seed=base_seed)
    return i, part, res.summary, res.runs


def case_figures(parts: dict) -> dict:
    """The table's figures of one case from its part sweeps (``parts[name] = (summary, runs)``)."""
    steady, steady_runs = parts["steady_wind_random"]
    man, man_runs = parts[MANOEUVRE]
    tman, tman_runs = parts[TURBULENT_MANOEUVRE]
    md, td = man["detectors"][DETECTOR], tman["detectors"][DETECTOR]
    _, push_runs = parts["calm_push"]
    quiet, quiet_runs = parts["sweep_quiet_turbulence"]
    cont, cont_runs = parts["mismatch_contact_1n"]
    qd, cd = quiet["detectors"][DETECTOR], cont["detectors"][DETECTOR]
    rel = cd["release_s"]
    return {
        "steady_wind_speed_rmse_m_s": steady["wind_speed_rmse_m_s"]["pooled"],
        # the vector error too: a phantom vertical wind hardly changes the speed
        "steady_wind_vector_rmse_m_s": float(np.sqrt(np.nanmean([r["metrics"]["wind_rmse_m_s"] ** 2
                                                                 for r in steady_runs]))),
        # the same after the manoeuvre (over the hover that follows it)
        "manoeuvre_wind_speed_rmse_m_s": man["wind_speed_rmse_m_s"]["pooled"],
        "manoeuvre_wind_vector_rmse_m_s": float(np.sqrt(np.nanmean([r["metrics"]["wind_rmse_m_s"] ** 2
                                                                    for r in man_runs]))),
        # in turbulence after the manoeuvre, and the false contacts of both (contact-free) flights
        "turbulent_manoeuvre_wind_speed_rmse_m_s": tman["wind_speed_rmse_m_s"]["pooled"],
        "manoeuvre_false_stretches": md["false_stretches_all"] + td["false_stretches_all"],
        "manoeuvre_false_flag_s": md["false_flag_s"] + td["false_flag_s"],
        "manoeuvre_runs": len(man_runs) + len(tman_runs),
        "manoeuvre_latched_runs": md["latched_runs"] + td["latched_runs"],
        "calm_push_wind_shift_m_s": float(np.mean([r["metrics"]["wind_shift_during_contact_m_s"]
                                                   for r in push_runs])),
        "calm_push_contact_force_rmse_N": float(np.mean([r["metrics"]["contact_force_rmse_N"]
                                                         for r in push_runs])),
        "turbulence_hours": qd["flight_hours_outside_contact"],
        "turbulence_false_stretches": qd["false_stretches_all"],
        "turbulence_false_per_hour": qd["false_stretches_per_hour_all"],
        "turbulence_false_flag_s": qd["false_flag_s"],
        "turbulence_latched_runs": qd["latched_runs"],
        "turbulence_runs": len(quiet_runs),
        "contacts_1n": cd["contacts"],
        "detected_1n_within_0.1s": cd["detection_rate"],
        "release_median_s": rel["median"], "release_p90_s": rel["p90"], "release_p99_s": rel["p99"],
        "release_never_dropped": rel["never_dropped"],
        "contact_sweep_false_stretches": cd["false_stretches_all"],
        "contact_sweep_false_per_hour": cd["false_stretches_per_hour_all"],
        "contact_sweep_hours": cd["flight_hours_outside_contact"],
        "contact_sweep_latched_runs": cd["latched_runs"],
        "contact_sweep_runs": len(cont_runs),
        "contact_sweep_wind_speed_rmse_m_s": cont["wind_speed_rmse_m_s"]["pooled"],
        # the runs behind the tails, by seed: contacts flagged late, releases over 1 s, latched runs
        "contact_sweep_outliers": outliers(cont_runs),
        # what the circle taught the model (with --adapt): the terms at the flight's end
        "manoeuvre_learnt": learnt_terms(man_runs),
        "turbulent_manoeuvre_learnt": learnt_terms(tman_runs),
    }


#: the drag and inflow terms the identifier learns, and the [mismatch] field of the plant's factor
LEARNT = (("rotor_drag", "rotor_drag_scale"), ("body_drag", "body_drag_scale"), ("inflow", "inflow_scale"))


def learnt_terms(runs: list[dict]) -> dict | None:
    """Median, p10 and p90 over ``runs`` of each learnt term at the end of the flight
    (``model_scale_*``, factors on the model), and the median seconds learnt from; None where the
    runs did not adapt."""
    if not runs or "model_scale_rotor_drag" not in runs[0]["metrics"]:
        return None
    out = {}
    for term, _ in LEARNT:
        v = np.array([r["metrics"][f"model_scale_{term}"] for r in runs], dtype=float)
        out[term] = [float(np.median(v)), float(np.percentile(v, 10)), float(np.percentile(v, 90))]
    out["learnt_s"] = float(np.median([r["metrics"]["drag_learnt_s"] for r in runs]))
    return out


def format_learnt(rows: list[tuple[str, dict]], cases) -> str:
    """The terms learnt on the circle beside the plant's factors (steady wind; in turbulence)."""
    head = ("case", *(f"{t.replace('_', ' ')}: plant; learnt, steady wind / turbulence" for t, _ in LEARNT),
            "s learnt (steady / turb.)")
    out = ["terms learnt on the circle (median [p10, p90] over the runs; factors on the model):",
           " | ".join(head), " | ".join("---" for _ in head)]
    for (name, f), (_, mm) in zip(rows, cases, strict=True):
        a, b = f["manoeuvre_learnt"], f["turbulent_manoeuvre_learnt"]
        if a is None or b is None:
            return ""
        cells = [name]
        for term, field in LEARNT:
            m, lo, hi = a[term]
            mt, lot, hit = b[term]
            cells.append(f"{mm.get(field, 1.0):g}; {m:.2f} [{lo:.2f}, {hi:.2f}] / "
                         f"{mt:.2f} [{lot:.2f}, {hit:.2f}]")
        cells.append(f"{a['learnt_s']:.1f} / {b['learnt_s']:.1f}")
        out.append(" | ".join(cells))
    return "\n".join(out)


def outliers(runs: list[dict], late_s: float = WINDOW_S, slow_s: float = 1.0) -> dict:
    """The contact sweep's runs behind its tails: ``late`` (seed, contact index, latency s) for
    contacts flagged later than ``late_s``, ``slow`` (seed, contact index, release s; inf: never)
    for releases longer than ``slow_s``, ``latched`` (seeds)."""
    late, slow, latched = [], [], []
    for r in runs:
        seed = int(r["seed"])
        for k, x in enumerate(r["latencies"][DETECTOR]):
            if x > late_s:
                late.append([seed, k, x])
        user = r["user"][DETECTOR]
        for k, x in enumerate(user["release_s"]):
            if x > slow_s:
                slow.append([seed, k, x])
        if user["latched"]:
            latched.append(seed)
    return {"late": late, "slow": slow, "latched": latched}


def format_outliers(rows: list[tuple[str, dict]]) -> str:
    """One line per case with any: the seeds of its late contacts, slow releases and latched runs."""
    lines = []
    for name, f in rows:
        o = f["contact_sweep_outliers"]
        parts = []
        if o["late"]:
            parts.append("late " + ", ".join(f"{s}#{k} {x:.2f} s" for s, k, x in o["late"]))
        if o["slow"]:
            parts.append("release > 1 s " + ", ".join(f"{s}#{k} {fmt_num(x)} s" for s, k, x in o["slow"]))
        if o["latched"]:
            parts.append("latched " + ", ".join(map(str, o["latched"])))
        if parts:
            lines.append(f"  {name}: " + "; ".join(parts))
    return "\n".join(["1 N contact sweep, runs behind the tails (seed#contact):"] + (lines or ["  none"]))


def pooled(rows: list[tuple[str, dict]]) -> dict:
    """The rates a user meets over every case at once, with their 95 % intervals: 1 N contacts
    flagged within the window and latched runs (Wilson), false stretches per hour (Poisson)."""
    def prop(k: int, n: int) -> dict:
        return {"k": int(k), "n": int(n), "rate": k / n if n else math.nan, "ci95": list(wilson(k, n))}

    def per_hour(k: int, h: float) -> dict:
        return {"k": int(k), "hours": float(h), "per_hour": k / h if h > 0 else math.nan,
                "ci95": poisson_ci(int(k), h)}

    fs = [f for _, f in rows]
    hit = sum(round(f["detected_1n_within_0.1s"] * f["contacts_1n"]) for f in fs)
    return {
        "detected_1n_within_0.1s": prop(hit, sum(f["contacts_1n"] for f in fs)),
        "contact_sweep_latched_runs": prop(sum(f["contact_sweep_latched_runs"] for f in fs),
                                           sum(f["contact_sweep_runs"] for f in fs)),
        "contact_sweep_false": per_hour(sum(f["contact_sweep_false_stretches"] for f in fs),
                                        sum(f["contact_sweep_hours"] for f in fs)),
        "turbulence_false": per_hour(sum(f["turbulence_false_stretches"] for f in fs),
                                     sum(f["turbulence_hours"] for f in fs)),
        "turbulence_latched_runs": prop(sum(f["turbulence_latched_runs"] for f in fs),
                                        sum(f["turbulence_runs"] for f in fs)),
    }


def format_pooled(p: dict) -> str:
    def prop(d: dict) -> str:
        lo, hi = d["ci95"]
        return f"{d['k']}/{d['n']} ({100 * d['rate']:.1f} %, 95 % CI {100 * lo:.1f}-{100 * hi:.1f} %)"

    def rate(d: dict) -> str:
        lo, hi = d["ci95"]
        return f"{d['k']} in {d['hours']:.2f} h ({d['per_hour']:.1f} per hour, 95 % CI {lo:.1f}-{hi:.1f})"

    return ("all cases pooled: 1 N contacts flagged within 0.1 s " + prop(p["detected_1n_within_0.1s"])
            + "; latched contact-sweep runs " + prop(p["contact_sweep_latched_runs"])
            + "; false stretches, contact sweep " + rate(p["contact_sweep_false"])
            + "; false stretches, contact-free turbulence " + rate(p["turbulence_false"])
            + ", latched runs there " + prop(p["turbulence_latched_runs"]))


def format_table(rows: list[tuple[str, dict]]) -> str:
    head = ("case", "steady wind RMSE speed / vector (m/s)",
            "steady wind after a manoeuvre, speed / vector (m/s)",
            "turbulence after a manoeuvre, speed (m/s); false stretches, flag s (both manoeuvres)",
            "calm_push shift (m/s)",
            "contact F RMSE (N)",
            "false/h turb. (n, h)", "1 N ≤ 0.1 s", "release med/p90/p99 (s)", "false/h contact sweep",
            "latched (turb., contact)")
    out = [" | ".join(head), " | ".join("---" for _ in head)]
    for name, f in rows:
        out.append(" | ".join((
            name, f"{fmt_num(f['steady_wind_speed_rmse_m_s'])} / {fmt_num(f['steady_wind_vector_rmse_m_s'])}",
            f"{fmt_num(f['manoeuvre_wind_speed_rmse_m_s'])} / {fmt_num(f['manoeuvre_wind_vector_rmse_m_s'])}",
            f"{fmt_num(f['turbulent_manoeuvre_wind_speed_rmse_m_s'])}; {f['manoeuvre_false_stretches']}, "
            f"{f['manoeuvre_false_flag_s']:.1f} s ({f['manoeuvre_runs']} runs)",
            fmt_num(f["calm_push_wind_shift_m_s"]),
            fmt_num(f["calm_push_contact_force_rmse_N"]),
            f"{fmt_num(f['turbulence_false_per_hour'])} ({f['turbulence_false_stretches']}, "
            f"{f['turbulence_hours']:.2f})",
            f"{round(f['detected_1n_within_0.1s'] * f['contacts_1n'])}/{f['contacts_1n']}",
            f"{fmt_num(f['release_median_s'])} / {fmt_num(f['release_p90_s'])} / "
            f"{fmt_num(f['release_p99_s'])}",
            f"{fmt_num(f['contact_sweep_false_per_hour'])} ({f['contact_sweep_false_stretches']})",
            f"{f['turbulence_latched_runs']}/{f['turbulence_runs']}, "
            f"{f['contact_sweep_latched_runs']}/{f['contact_sweep_runs']}",
        )))
    return "\n".join(out)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="few runs per case (a smoke figure, wide intervals)")
    ap.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    ap.add_argument("--cases", nargs="+", default=None, help="labels of the cases to run (default all)")
    ap.add_argument("--json", default=None, help="also write every figure to this JSON file")
    ap.add_argument("--adapt", action="store_true",
                    help="the observer adapts its model online ([wind] adapt = true)")
    ap.add_argument("--adapt-drag-all", action="store_true",
                    help="with --adapt: the drag scale learnt in every part ([wind] adapt_drag = true), "
                    "not only in the flight that manoeuvres first")
    rule = ap.add_mutually_exclusive_group()
    rule.add_argument("--track", dest="track", action="store_const", const=True, default=None,
                      help="the wind tracked during a contact ([wind] track_during_contact = true; "
                      "the default)")
    rule.add_argument("--hold", dest="track", action="store_const", const=False,
                      help="the wind held during a contact ([wind] track_during_contact = false)")
    ap.add_argument("--onset", nargs=2, metavar=("N", "LEVEL"), default=None,
                    help="onset confirmation ([wind] onset_confirm = N, onset_level = LEVEL; N = 0: off)")
    ap.add_argument("--onset-window", type=int, default=None, metavar="M",
                    help="the windowed onset test over M samples ([wind] onset_window = M; 0: off)")
    ap.add_argument("--inflow-sigma", type=float, default=None,
                    help="with --adapt: where the drag learns, the prior 1-sigma of the learnt inflow gain "
                    "(ln k_inflow; [wind] adapt_sigma0_inflow, default 0.3; 0: the inflow taken as known)")
    ap.add_argument("--base-seed", type=SEED, default=1000,
                    help="seed of each part's first run (default 1000; another value: runs the figures "
                    "were not tuned on)")
    a = ap.parse_args(argv)
    onset = None if a.onset is None else (int(a.onset[0]), float(a.onset[1]))
    if a.inflow_sigma is not None and (a.inflow_sigma < 0 or not a.adapt):
        ap.error("--inflow-sigma must be >= 0, and is only for --adapt")
    if a.adapt_drag_all and not a.adapt:
        ap.error("--adapt-drag-all needs --adapt")
    cases = [c for c in CASES if a.cases is None or c[0] in a.cases]
    if not cases:
        ap.error(f"--cases: none of {a.cases} is a case; known: {', '.join(c[0] for c in CASES)}")
    counts = RUNS["quick" if a.quick else "full"]
    jobs = [(i, part, n, mm, a.adapt, a.track, a.adapt_drag_all, onset, a.inflow_sigma, a.base_seed,
             a.onset_window)
            for i, (_, mm) in enumerate(cases) for part, n in zip(PARTS, counts, strict=True)]
    jobs.sort(key=lambda j: -j[2] * SECONDS[j[1]])  # longest first
    t0 = time.perf_counter()
    got: dict[int, dict] = {i: {} for i in range(len(cases))}
    with ProcessPoolExecutor(max_workers=a.workers or os.cpu_count() or 1) as ex:
        for fu in as_completed([ex.submit(_part, j) for j in jobs]):
            i, part, summ, runs = fu.result()
            got[i][part] = (summ, runs)
    wall = time.perf_counter() - t0
    rows = [(name, case_figures(got[i])) for i, (name, _) in enumerate(cases)]
    print(f"model mismatch ({'quick' if a.quick else 'full'}: runs per case steady/calm_push/turbulence/"
          f"1 N contacts/steady and turbulence after a manoeuvre = {'/'.join(map(str, counts))}; "
          f"estimator: nominal model"
          f"{', adapted online (drag and inflow: ' if a.adapt else ''}"
          f"{('every part' if a.adapt_drag_all else 'the manoeuvres') + ')' if a.adapt else ''}"
          f"{f', inflow gain prior 1-sigma {a.inflow_sigma:g}' if a.inflow_sigma is not None else ''}"
          f"{', wind held during contact' if a.track is False else ', wind tracked during contact'}"
          f"{f', onset confirmation {onset[0]} above p = {onset[1]:g}' if onset and onset[0] else ''}"
          f"{f', windowed onset test over {a.onset_window} samples' if a.onset_window else ''}, "
          f"fused contact flag; seeds from {a.base_seed}; "
          f"{wall:.0f} s wall)")
    print(format_table(rows))
    pool = pooled(rows)
    print(format_pooled(pool))
    print(format_outliers(rows))
    learnt = format_learnt(rows, cases)
    if learnt:
        print(learnt)
    if a.json:
        per_case = dict(zip(PARTS, counts, strict=True))
        drag = "every part" if a.adapt_drag_all else (", ".join(MANOEUVRES) if a.adapt else "none")
        write_json(a.json, {"mode": "quick" if a.quick else "full", "adapt": a.adapt, "adapt_drag": drag,
                            "track": a.track is not False, "onset": None if onset is None else list(onset),
                            "inflow_sigma": a.inflow_sigma, "base_seed": a.base_seed,
                            "onset_window": a.onset_window,
                            "runs_per_case": per_case, "wall_s": wall,
                            "cases": [{"case": n, "mismatch": mm, **f}
                                      for (n, f), (_, mm) in zip(rows, cases, strict=True)],
                            "pooled": pool})
        print(f"wrote {a.json}")
    if any(math.isnan(f[k]) for _, f in rows for k in ("steady_wind_speed_rmse_m_s",
                                                        "manoeuvre_wind_speed_rmse_m_s")):
        raise SystemExit("a case produced no wind estimate")


if __name__ == "__main__":
    main()
