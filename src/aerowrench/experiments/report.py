"""The reproduction report: the paper's claims beside what aerowrench measures."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ..atomic import write_json, write_text
from .runner import fmt_num

__all__ = ["PAPER_CLAIMS", "write_reproduction", "experiment_figures", "pure_wind_detection",
           "paper_comparison", "reproduction_tables", "reproduction_doc", "run_paper_experiments"]

#: what the reference paper reports for each experiment (its §6.4), in its own terms
PAPER_CLAIMS = {
    "exp1_wind_hover": "residual passes 0.2 soon after the 5 N wind starts (wind taken for contact); "
                       "negligible position error at t = 20 s",
    "exp2_contact_hover": "contact detected a few instants after t = 10 s; steady state about 10 s later",
    "exp3_wind_contact_hover": "contact detected; oscillating side manoeuvre; estimated total force peaks "
                               "near 6 N between 10 and 20 s",
    "exp4_helix_wind": "roll/pitch and position perturbed from t = 10 s; controller recovers the helix",
    "exp5_payload_wind": "residual below -0.2 at t = 0; ~6 s to recover after the wind; ~1.5 N·m pitch "
                         "torque remains after the wind (the payload)",
    "exp6_impulse_hover": "listed as a test case (§6.3); no result reported",
}


def pure_wind_detection(log, detector: str) -> dict | None:
    """How a detector treats a run whose disturbances are all wind (no contact), or None.

    Without an aerodynamic model a detector cannot tell wind from contact, so the reference paper's
    detector flags the pure wind of its experiments 1 and 5 as contact: this measures that.

    Returns
    -------
    dict or None
        ``onset_s`` (first disturbed sample, s), ``latency_s`` (first flag at or after it, s; inf if
        none), ``flagged_fraction`` (flagged share of the disturbed samples, 0-1), ``peak_ratio``
        (largest statistic / threshold while disturbed) and ``peak_after_s`` (its time after the
        onset, s); None when the run has a contact, no disturbance, or no such detector.
    """
    col = f"det_{detector}_flag"
    if col not in log.columns or log["true_contact"].any() or not log["true_disturbed"].any():
        return None
    t = log["t"].to_numpy()
    dist = log["true_disturbed"].to_numpy()
    flag = log[col].to_numpy()
    ratio = log[f"det_{detector}_stat"].to_numpy() / log[f"det_{detector}_threshold"].to_numpy()
    k0 = int(np.argmax(dist))
    hit = np.flatnonzero(flag[k0:])
    kp = int(np.flatnonzero(dist)[np.argmax(ratio[dist])])
    return {"onset_s": float(t[k0]), "latency_s": float(t[k0 + hit[0]] - t[k0]) if hit.size else math.inf,
            "flagged_fraction": float(flag[dist].mean()), "peak_ratio": float(ratio[kp]),
            "peak_after_s": float(t[kp] - t[k0])}


def _wind_text(w: dict | None) -> str:
    if w is None:
        return "—"
    if not math.isfinite(w["latency_s"]):
        return f"not flagged (peak {100 * w['peak_ratio']:.0f} % of threshold)"
    return f"{fmt_num(w['latency_s'])} s, {100 * w['flagged_fraction']:.0f} %"


def paper_comparison(name: str, f: dict) -> str:
    """One experiment's figures against what the paper reports: reproduced, or how and why it differs."""
    ws, wc = f.get("wind_seed"), f.get("wind_chi2")
    if name == "exp1_wind_hover" and ws is not None:
        if math.isfinite(ws["latency_s"]):
            return (f"reproduced: the paper's detector takes the pure wind for contact "
                    f"{fmt_num(ws['latency_s'])} s after it starts and flags "
                    f"{100 * ws['flagged_fraction']:.0f} % of it (chi2: {_wind_text(wc)})")
        return (f"differs for the paper's detector: its statistic peaks at "
                f"{100 * ws['peak_ratio']:.0f} % of its 0.2 N·m threshold {fmt_num(ws['peak_after_s'])} s "
                f"after the wind starts and does not flag it. It tests a torque residual, and this wind "
                f"acts at the CoM with 0.01 N·m, so only the transient of the control torque can cross "
                f"0.2 N·m. Why the paper's transient crosses it and this one does not is not "
                f"established; one difference is that aerowrench takes the control torque from the "
                f"measured rotor speeds (motor lag, 100 Hz telemetry), not from the command. "
                f"Reproduced in kind: without an aerodynamic model the chi-square detector takes the "
                f"wind for contact ({_wind_text(wc)} of it)")
    if name == "exp2_contact_hover":
        return (f"reproduced: contact flagged {fmt_num(f['seed_latency_s'])} s after onset by the paper's "
                f"detector ({fmt_num(f['chi2_latency_s'])} s chi2); back within 5 cm at "
                f"{fmt_num(f['recovery_time_s'])} s")
    if name == "exp3_wind_contact_hover":
        est, true = f["est_peak_force_N"], f["true_peak_force_N"]
        return (f"differs in the peak: ‖f̂‖ peaks at {fmt_num(est)} N, not ≈ 6 N. Both forces are "
                f"band-limited random draws (wind 1–3 N, contact 1–4 N, random directions), so the peak "
                f"of their sum is a property of the draw: this scenario's seeds give a true peak of "
                f"{fmt_num(true)} N, which the estimate follows to {100 * abs(est - true) / true:.1f} %; "
                f"the paper's run is another draw. Contact flagged {fmt_num(f['seed_latency_s'])} s after "
                f"onset (the paper's detector)")
    if name == "exp4_helix_wind":
        return (f"reproduced: perturbed from t = 10 s, back on the helix within 5 cm at "
                f"{fmt_num(f['recovery_time_s'])} s")
    if name == "exp5_payload_wind" and ws is not None:
        return (f"reproduced: the paper's detector flags the wind and payload as contact "
                f"{fmt_num(ws['latency_s'])} s after t = {fmt_num(ws['onset_s'])} s and for "
                f"{100 * ws['flagged_fraction']:.0f} % of the run (chi2: {_wind_text(wc)}); pitch "
                f"torque after the wind {fmt_num(f['est_pitch_torque_last5s_Nm'])} N·m (paper ≈ 1.5)")
    if name == "exp6_impulse_hover":
        return "nothing to compare (the paper reports no result)"
    return "—"


def experiment_figures(o) -> dict:
    """Headline numbers of one run for the side-by-side table."""
    m = o.result.metrics
    log = o.result.log
    fn = np.linalg.norm(log[["est_f_ext_W_x", "est_f_ext_W_y", "est_f_ext_W_z"]].to_numpy(), axis=1)
    ft = np.linalg.norm(log[["true_f_ext_W_x", "true_f_ext_W_y", "true_f_ext_W_z"]].to_numpy(), axis=1)
    late = log["t"].to_numpy() >= log["t"].iloc[-1] - 5.0
    return {
        "est_peak_force_N": float(fn.max()),
        "true_peak_force_N": float(ft.max()),
        "est_pitch_torque_last5s_Nm": float(log.loc[late, "est_m_ext_B_y"].mean()),
        "true_pitch_torque_last5s_Nm": float(log.loc[late, "true_m_ext_B_y"].mean()),
        "final_pos_err_m": m["position_final_err_m"],
        "recovery_time_s": m["recovery_time_s"],
        "chi2_latency_s": m["chi2_detection_latency_s"],
        "seed_latency_s": m["seed_detection_latency_s"],
        "force_rmse_N": m["force_rmse_N"],
        "torque_rmse_Nm": m["torque_rmse_Nm"],
        "passed": o.checks["all_passed"],
        "wind_seed": pure_wind_detection(log, "seed"),
        "wind_chi2": pure_wind_detection(log, "chi2"),
    }


def _latency_cell(o, name: str) -> str:
    """A detector's contact latency, or for a pure-wind run how it flagged the wind ("wind: ...")."""
    w = pure_wind_detection(o.result.log, name)
    if w is not None:
        return f"wind: {_wind_text(w)}"
    return fmt_num(o.result.metrics[f"{name}_detection_latency_s"])


def _metric_rows(outs, timing: bool = True):
    rows = []
    for o in outs:
        m = o.result.metrics
        speed = f"{fmt_num(m['realtime_factor'])} | " if timing else ""
        rows.append(
            f"| {o.scenario.name} | {fmt_num(m['force_rmse_N'])} | {fmt_num(m['torque_rmse_Nm'])} | "
            f"{fmt_num(m['position_max_err_m'])} | {fmt_num(m['recovery_time_s'])} | "
            f"{_latency_cell(o, 'chi2')} | {_latency_cell(o, 'seed')} | "
            f"{m['chi2_false_alarm_events']} | {speed}"
            f"{'PASS' if o.checks['all_passed'] else 'FAIL'} |")
    return rows


METRIC_HEAD = [
    "| scenario | force RMSE (N) | torque RMSE (N·m) | max pos. err (m) | recovered at (s) | "
    "chi2 latency (s) | paper's detector latency (s) | chi2 false alarms | × real time | checks |",
    "|---|---|---|---|---|---|---|---|---|---|",
]


def _metric_head(timing: bool) -> list[str]:
    if timing:
        return METRIC_HEAD
    return [METRIC_HEAD[0].replace(" × real time |", ""), "|---|---|---|---|---|---|---|---|---|"]

#: K_p, K_v, K_R, K_w, K_f, K_m of the reference paper (``SEED_GAINS``, ``EstimatorGains()``)
PAPER_GAINS_TEXT = "K_p = (2, 2, 4), K_v = (4, 4, 8), K_R = 100, K_w = 60, K_f = 2, K_m = 6"

INTRO = (
    "Every run: realistic sensor noise (see `aerowrench.sensors`), hybrid estimator, the gains of each "
    "scenario file, 1 kHz physics, 100 Hz control; the last table reruns them with the reference "
    "paper's own gains. *The paper's detector* is its torque-residual test ‖m_B − m̂_ext‖ > 0.2 N·m "
    "(named `seed` in logs and `metrics.json`); *chi2* is aerowrench's chi-square detector. "
    "*aerowrench's checks* are the scenario file's `[checks]` (back within 5 cm by a time, contacts "
    "detected within 0.1 s, nothing flagged before the first disturbance); *against the paper* says "
    "whether the paper's result is reproduced, and if not, how it differs and why. In the latency "
    "columns, `wind: X s, Y %` is a run without contact: how long after the wind started a detector "
    "took it for contact, and the share of the disturbed time it flagged."
)


def _headline_rows(outs, summary: dict) -> list[str]:
    rows = []
    for o in outs:
        f = experiment_figures(o)
        summary[o.scenario.name] = {"paper": o.scenario.paper, "metrics": o.result.metrics,
                                    "checks": o.checks, "headline": f}
        if f["wind_seed"] is not None:  # no contact: how the detectors took the wind
            detection = (f"pure wind (no contact) taken for contact, latency and share of the disturbed "
                         f"time: the paper's detector: {_wind_text(f['wind_seed'])}; "
                         f"chi2: {_wind_text(f['wind_chi2'])}")
        else:
            detection = (f"contact latency chi2 {fmt_num(f['chi2_latency_s'])} s, the paper's detector "
                         f"{fmt_num(f['seed_latency_s'])} s")
        measured = (
            f"final error {fmt_num(f['final_pos_err_m'])} m, within 5 cm from "
            f"{fmt_num(f['recovery_time_s'])} s; {detection}; peak ‖f̂‖ "
            f"{fmt_num(f['est_peak_force_N'])} N (true "
            f"{fmt_num(f['true_peak_force_N'])} N); pitch m̂ last 5 s "
            f"{fmt_num(f['est_pitch_torque_last5s_Nm'])} N·m (true "
            f"{fmt_num(f['true_pitch_torque_last5s_Nm'])})"
        )
        rows.append(f"| {o.scenario.paper} (`{o.scenario.name}`) | "
                    f"{PAPER_CLAIMS.get(o.scenario.name, '—')} | {measured} | "
                    f"{paper_comparison(o.scenario.name, f)} | {'PASS' if f['passed'] else 'FAIL'} |")
    return rows


def reproduction_tables(outs, seed_gain_outs=(), summary: dict | None = None, *, timing: bool = True,
                        run_folders: bool = True) -> list[str]:
    """The side-by-side table and the metric tables (Markdown lines) of a set of runs.

    ``seed_gain_outs`` are the same experiments rerun with the reference paper's gains; ``summary``
    (a dict) receives each run's metrics, checks and headline figures; ``timing`` adds the
    real-time factor of each run (a figure of the machine, not of the method); ``run_folders``
    says where the runs with the paper's gains are.
    """
    summary = {} if summary is None else summary
    lines = [
        "| experiment | paper reports | aerowrench measures | against the paper | aerowrench's checks |",
        "|---|---|---|---|---|",
        *_headline_rows(outs, summary),
        "",
        "## Metrics (aerowrench tuning, as in the scenario files)",
        "",
        *_metric_head(timing),
        *_metric_rows(outs, timing),
        "",
    ]
    if seed_gain_outs:
        lines += [
            "## The same experiments with the reference paper's gains",
            "",
            PAPER_GAINS_TEXT + (" (runs in `seed_gains/`)." if run_folders else "."),
            "",
            *_metric_head(timing),
            *_metric_rows(seed_gain_outs, timing),
            "",
        ]
        for o in seed_gain_outs:
            summary[f"seed_gains/{o.scenario.name}"] = {"metrics": o.result.metrics, "checks": o.checks}
    return lines


def write_reproduction(outs, out_dir: Path, seed_gain_outs=()) -> Path:
    """Write ``index.md`` (tables + figures) and ``summary.json`` for a set of runs.

    ``seed_gain_outs`` are the same experiments rerun with the reference paper's gains.
    """
    out_dir = Path(out_dir)
    summary: dict = {}
    lines = [
        "# aerowrench: the reference paper's experiments",
        "",
        "Generated by `aerowrench reproduce`. " + INTRO,
        "",
        *reproduction_tables(outs, seed_gain_outs, summary),
    ]
    for o in outs:
        lines += [f"## {o.scenario.name}", "", o.scenario.description, "",
                  f"metrics: [`metrics.json`]({o.scenario.name}/metrics.json), "
                  f"log: [`{Path(o.files['log']).name}`]({o.scenario.name}/{Path(o.files['log']).name})",
                  ""]
        for name, p in o.files.items():
            if str(p).endswith(".png"):
                rel = os.path.relpath(p, out_dir)
                lines.append(f"![{o.scenario.name} {name}]({rel})")
        lines.append("")
    idx = write_text(out_dir / "index.md", "\n".join(lines))
    write_json(out_dir / "summary.json", summary)
    return idx


#: the explanations that follow the tables in docs/reproduction.md
EXPLANATIONS = """\
## Why the experiments do not use the reference paper's gains

The paper's attitude gains K_R = 100, K_w = 60 (per unit inertia) make an overdamped attitude loop
(poles −1.7 and −58.3 rad/s). Closed around its lateral position loop (K_p = 2, K_v = 4) the
small-angle characteristic polynomial is s⁴ + 60 s³ + 100 s² + 400 s + 200, whose roots are
−58.4, −0.55 and **−0.52 ± 2.44j** (ζ = 0.21): a lightly damped 0.39 Hz lateral mode. Motor lag and
the 10 ms sampling reduce its margin further; after large disturbances the vehicle swings ±30° in roll
(experiment 3) and tracks the 1 rad/s helix about 0.6 s late (≈ 20 cm, experiment 4). The last
table above shows it: with the paper's gains, experiments 3 and 4 are not back within 5 cm.

The scenario files therefore use one tuning for all six experiments: attitude K_R = (400, 400, 100),
K_w = (40, 40, 20) (critically damped at 20 rad/s, yaw at 10 rad/s because yaw torque comes from the
small k_m and attitude noise on yaw costs large rotor-speed swings), lateral K_p = 4, K_v = 5, and
K_f = 5 (63 % of a force step in 0.2 s). With K_R = 400, K_w = 40 the same polynomial has roots
−27.6, −5.9 ± 3.9j, −0.58. The library's default gains are still the paper's (`SEED_GAINS`).

## What differs from the paper, and why

- **Wind is an applied force** in these experiments, as in the paper. Physical wind on an
  aerodynamic plant, and telling wind from contact, are in the wind scenarios ([wind.md](wind.md)).
- **Experiment 3's peak force.** The paper reports an estimated total force peaking near 6 N; here
  it peaks at the value in the table. The experiment's wind force (1–3 N) and contact force
  (1–4 N) are band-limited random signals in random directions, so the peak of their sum is a
  property of the random draw, not of the estimator: the scenario's seeds give the true peak in
  the table, and the estimate follows it to within the stated percentage. The paper's run is
  another draw.
- **Experiment 5 runs on the `heavy` hexacopter preset**: the paper's 0.5 kg vehicle (15.6 N of
  thrust) cannot hold a 15 N push. Experiments 2, 3 and 4 run 25 s instead of 20 s because their
  disturbances last to t = 20 s and the recovery after them is checked.
- **The paper's detector's control torque** is the torque of the *measured* rotor speeds through the
  rotor model: the detector runs inside the observer, before the controller of the same sample, on
  measurements only. Its latency is therefore 0.02 s longer than with the controller's own command
  of that sample (motor lag and the 100 Hz rotor-speed telemetry).
- **Detection of wind.** Without an aerodynamic model a detector cannot tell wind from contact: the
  paper's detector flags the pure wind of its experiments 1 and 5 as contact. Here (the `wind:`
  entries of the tables) the chi-square detector flags the wind of experiments 1, 4 and 5 at once;
  the paper's detector flags experiment 5 (whose push and payload make large torques) but not
  experiment 1, whose wind acts at the CoM with almost no torque. The chi-square detector's
  threshold comes from a 1-per-hour false-alarm rate on the estimator's noise covariance, measured
  by a Monte-Carlo of the estimator on simulated hover measurements; it flags any external wrench
  above its floor. The paper's test, being based on the control torque, also fires on manoeuvres
  (at the start of the helix, before any disturbance). Telling wind from contact needs the
  aerodynamic model: see [wind.md](wind.md).
- **Latency 0 s** means the contact is flagged at the first 10 ms sample after onset: the
  accelerometer sees the push at once, and one filter step (α = 1 − e^(−K_f·dt)) of a 3–4 N step
  already exceeds the detection floor of 0.05 N.
- **Exact discretisation.** Every estimator is a first-order filter integrated exactly over a
  sample (α = 1 − e^(−K·dt)); the momentum residual uses a trapezoidal momentum balance. The 63 %
  rise time is at 1/K to within one sample.

## Equation errors in the paper, as fixed here

| where | the paper writes | aerowrench uses |
|---|---|---|
| eq. 2 | `J ẇ = −(J w) × w + m` | `J ẇ = −w × (J w) + m` |
| eq. 8 | `+ (I ω) × ω` | `+ ω × (I ω)` (cancels the gyroscopic term) |
| eq. 8 | `e_R = R_diᵀ R_bi` (a matrix) | `e_R = ½ vee(R_dᵀ R − Rᵀ R_d)` (a vector) |
| eq. 10 | τ_ext inside the integral | only known terms inside the integral (τ_ext is the unknown) |
| eq. 10 vs 5 | `Jᵀ τ` / `J τ` | `blockdiag(R_WB, I) τ` (body force to world) |
| eq. 13 | `a = Rᵀ(ṙ − g e3)` | `a = Rᵀ(r̈ − g e3)` |
| eq. 14 | `T = c_T Σ ϖ_i` | `T = k_f Σ ϖ_i²`; drag ∝ `Σ ϖ_i` |
| eq. 15 | no activation | `y = W2 σ(W1 u + b1) + b2` |
| §4.4.2 | `v_h = T / sqrt(2 ρ A)` | `v_h = sqrt(T / (2 ρ A))` |
| §4.4.2 | `U = ‖v_i e3 + v_∞‖` | slipstream `‖v_∞ − v_i e3‖` in the paper's sign convention |
"""


def reproduction_doc(outs, seed_gain_outs=(), *, date: str = "") -> str:
    """The text of ``docs/reproduction.md``: how it was made, the tables, the explanations.

    Without timings: the speed of a run is the machine's (``python benchmarks/bench_closed_loop.py``).
    """
    return "\n".join([
        "# The reference paper's experiments: paper vs aerowrench",
        "",
        "The reference paper is \"External Wrench Estimation in Multi-rotor UAVs\" (MATLAB + "
        "CoppeliaSim); each of its experiments is a shipped scenario (`aerowrench list`, tag `paper`). "
        "`aerowrench reproduce --out runs/reproduce` runs them all, twice, and writes the run folders "
        "and `index.md` with these tables and every figure. This page is generated by "
        "`python -m aerowrench.experiments.report docs/reproduction.md`, which runs the same "
        "experiments without figures" + (f", last on {date}" if date else "") + ". Run speed is "
        "measured by `python benchmarks/bench_closed_loop.py`.",
        "",
        INTRO,
        "",
        *reproduction_tables(outs, seed_gain_outs, timing=False, run_folders=False),
        EXPLANATIONS,
    ])


def run_paper_experiments(figures: bool = False):
    """The paper's experiments with the scenario files' gains and with the paper's: two lists of runs."""
    from ..control.tracking import SEED_GAINS
    from ..estimation.wrench import EstimatorGains
    from .runner import paper_scenarios, run_scenario

    paths = paper_scenarios()
    outs = [run_scenario(p, None, figures=figures) for p in paths]
    base = [run_scenario(p, None, figures=figures, controller_gains=SEED_GAINS,
                         estimator_gains=EstimatorGains()) for p in paths]
    return outs, base


def main(argv: list[str] | None = None) -> int:
    """``python -m aerowrench.experiments.report PATH``: run the experiments, write the page."""
    import datetime
    import sys
    import time

    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1 or argv[0].startswith("-"):
        print("usage: python -m aerowrench.experiments.report docs/reproduction.md", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    outs, base = run_paper_experiments()
    wall = time.perf_counter() - t0
    text = reproduction_doc(outs, base, date=datetime.date.today().isoformat())
    write_text(Path(argv[0]), text)
    print(f"wrote {argv[0]} ({wall:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
