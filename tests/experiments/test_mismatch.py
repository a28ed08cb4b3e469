"""Model-mismatch scenarios and what a user sees of a contact flag (false stretches, release, latching)."""

import math

import numpy as np
import pytest

from aerowrench.aero.params import aero_preset
from aerowrench.errors import ScenarioError
from aerowrench.experiments.runner import run_scenario
from aerowrench.experiments.scenarios import load_scenario
from aerowrench.experiments.sweep import run_sweep, user_summary, user_table
from aerowrench.sim.metrics import flag_figures
from aerowrench.vehicle import get_preset

BASE = """
name = "mm"
[sim]
duration = 3.0
estimator = "momentum"
k_f = 5.0
[trajectory]
type = "hover"
position = [0.0, 0.0, -1.0]
"""
WIND = """
[wind]
type = "constant"
speed = 3.0
[wind_estimation]
method = "fusion"
"""


def _load(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return load_scenario(p)


# --- flag figures: closed forms on synthetic series ---------------------------------------------------
def _series(spans, n=1000, dt=0.01):
    t = np.arange(n) * dt
    x = np.zeros(n, bool)
    for a, b in spans:
        x[(t >= a - 1e-9) & (t < b - 1e-9)] = True
    return t, x


def test_flag_figures_closed_forms():
    t, contact = _series([(2.0, 3.0), (6.0, 7.0)])
    # flag up 1.9-3.25 (the first contact, released 0.25 s after its end), 4.0-4.5 (false: 1 s from
    # either contact), 6.1-9.5 (released 2.5 s late: up 2.0 s beyond the 0.5 s tolerance)
    _, flag = _series([(1.9, 3.25), (4.0, 4.5), (6.1, 9.5)])
    f = flag_figures(t, flag, contact, tol_s=0.5, latch_s=2.0)
    assert f["false_stretches"] == 1
    assert f["release_s"] == pytest.approx([0.25, 2.5], abs=1e-9)
    assert f["false_flag_s"] == pytest.approx(0.5 + 2.0, abs=1e-9)
    assert f["longest_false_s"] == pytest.approx(2.0, abs=1e-9) and not f["latched"]
    # contact within ±0.5 s: 1.5-3.5 and 5.5-7.5 -> 6 s of the 10 s log are exposure
    assert f["exposure_s"] == pytest.approx(6.0, abs=1e-9)
    g = flag_figures(t, flag, contact, tol_s=0.5, latch_s=1.9)
    assert g["latched"] and g["latched_at_end"] is False


def test_flag_latched_to_the_end_and_never_released():
    t, contact = _series([(2.0, 3.0)])
    _, flag = _series([(2.05, 10.0)])
    f = flag_figures(t, flag, contact)
    assert f["release_s"] == [math.inf] and f["latched"] and f["latched_at_end"]
    assert f["false_stretches"] == 0  # it started with the contact: a release failure, not a false alarm
    # a contact the flag never saw has no release time; a flag before any contact is false
    _, flag2 = _series([(0.5, 0.7)])
    f2 = flag_figures(t, flag2, contact)
    assert f2["release_s"] == [] and f2["false_stretches"] == 1 and not f2["latched"]


# --- the [mismatch] section -----------------------------------------------------------------------
def test_mismatch_builds_the_perturbed_plant_and_keeps_the_model(tmp_path):
    sc = _load(tmp_path, BASE + WIND + """
[mismatch]
rotor_drag_scale = 1.3
body_drag_scale = 2.0
inflow_scale = 0.7
mass_scale = 1.1
mass_offset = 0.02
motor_efficiency_scale = 0.9
com_offset = [0.01, 0.0, -0.005]
""")
    nom, a0 = get_preset("seed"), aero_preset("seed")
    veh = sc.build_plant_vehicle()
    assert veh.mass == pytest.approx(nom.mass * 1.1 + 0.02, rel=1e-12)
    np.testing.assert_allclose(np.asarray(veh.rotor_positions),
                               np.asarray(nom.rotor_positions) - [0.01, 0.0, -0.005], atol=1e-15)
    assert veh.inertia == nom.inertia
    a = sc.build_plant_aero()
    np.testing.assert_allclose(a.rotor_drag, np.asarray(a0.rotor_drag) * 1.3, rtol=1e-12)
    assert a.cd_area == pytest.approx(2.0 * a0.cd_area) and a.k_inflow == pytest.approx(0.7 * a0.k_inflow)
    assert a.motor.eta_motor == pytest.approx(0.9 * a0.motor.eta_motor)
    assert a.motor.eta_prop == a0.motor.eta_prop
    kw = sc.model_kwargs()
    assert kw["estimator_vehicle"] == nom and kw["aero"] == a
    # without [mismatch]: the plant is the model
    plain = _load(tmp_path, BASE + WIND, "p.toml")
    assert plain.build_plant_vehicle() == nom and plain.build_plant_aero() == a0


def test_mismatch_ranges_are_drawn_per_seed(tmp_path):
    sc = _load(tmp_path, BASE + "\n[mismatch]\nmass_scale = [1.0, 1.2]\ncom_offset = [0.0, 0.01, 0.0]\n")
    draws = [sc.with_seed(s).draw_mismatch()["mass_scale"] for s in range(6)]
    assert all(1.0 <= d <= 1.2 for d in draws) and len(set(draws)) == 6
    assert sc.with_seed(3).draw_mismatch() == sc.with_seed(3).draw_mismatch()


@pytest.mark.parametrize("extra, needle", [
    ("rotor_drag_scale = -0.5", "mismatch.rotor_drag_scale"),
    ("mass_scale = [1.2, 1.0]", "mismatch.mass_scale"),
    ("mass_offset = [0.2, -0.1]", "mismatch.mass_offset"),
    ("drag = 1.3", "mismatch.drag: unknown field"),
    ('inflow_scale = "1.3 x"', "mismatch.inflow_scale"),
    ("com_offset = [0.0, 0.01]", "mismatch.com_offset"),
    ("mass_offset = -2.0", "mass 0.5 kg × 1 + -2 kg = -1.5 kg is not > 0"),
    ("motor_efficiency_scale = 1.5", "motor_efficiency_scale"),
])
def test_bad_mismatch_names_the_field(tmp_path, extra, needle):
    with pytest.raises(ScenarioError) as e:
        _load(tmp_path, BASE + WIND + "\n[mismatch]\n" + extra + "\n")
    assert needle in str(e.value)


def test_aero_mismatch_needs_wind(tmp_path):
    with pytest.raises(ScenarioError, match="need a \\[wind\\] section"):
        _load(tmp_path, BASE + "\n[mismatch]\nrotor_drag_scale = 1.3\n")


def test_heavier_plant_reads_as_its_extra_weight(tmp_path):
    """Physics: a plant 10 % heavier than the model hovers with 10 % more thrust; the observer
    (nominal mass) sees the difference as an external force ``+0.1·m·g`` down (NED +z)."""
    sc = _load(tmp_path, BASE + "\n[mismatch]\nmass_scale = 1.1\n")
    o = run_scenario(sc, None, figures=False)
    log = o.result.log
    fz = log.loc[log.t >= 2.0, "est_f_ext_W_z"].to_numpy().mean()
    nom = get_preset("seed")
    assert fz == pytest.approx(0.1 * nom.mass * nom.g, rel=0.02)


# --- sweeps report what a user sees ----------------------------------------------------------------
def test_sweep_reports_false_stretches_release_and_latching(tmp_path):
    """The sweep's user figures are those of each run's log (recomputed here from a run of the
    same seed), every sample counted; the exposure is fixed by the scenario: 12 s less the 2 s
    contact ± 0.5 s = 9 s a run. The detector's own figures (they change with the detection chain)
    are the benchmark's: benchmarks/bench_mismatch.py."""
    text = (find_scenario_text("mismatch_contact_1n").replace("duration = 30.0", "duration = 12.0")
            .replace("start = 8.0, end = 10.0", "start = 6.0, end = 8.0"))
    text = text[:text.index("[[disturbance]]", text.index("[[disturbance]]") + 1)] + "[checks]\n"
    p = tmp_path / "one_contact.toml"
    p.write_text(text)
    res = run_sweep(p, 1, None, workers=1, base_seed=7)
    s = res.summary
    d = s["detectors"]["contact"]
    assert d["contacts"] == 1 and d["flight_hours_outside_contact"] == pytest.approx(9.0 / 3600, rel=1e-9)
    o = run_scenario(load_scenario(p), None, seed=7, figures=False)
    log = o.result.log
    f = flag_figures(log["t"].to_numpy(), log["det_contact_flag"].to_numpy(), log["true_contact"].to_numpy())
    assert d["false_stretches_all"] == f["false_stretches"]
    assert d["false_flag_s"] == pytest.approx(f["false_flag_s"])
    assert d["release_s"]["contacts"] == len(f["release_s"])
    if f["release_s"]:
        assert d["release_s"]["median"] == f["release_s"][0] == d["release_s"]["p99"]
    assert d["latched_runs"] == int(f["latched"])
    assert s["wind_speed_rmse_m_s"]["pooled"] == pytest.approx(o.result.metrics["wind_speed_rmse_m_s"])
    assert s["contact_tolerance_s"] == 0.5 and s["latch_s"] == 2.0
    assert user_summary(res.runs, "contact")["false_stretches_all"] == d["false_stretches_all"]
    head, rows, title = user_table(s)
    assert len(rows) == len(s["detectors"]) and "wind speed RMSE" in title
    assert len(head) == len(rows[0])


def find_scenario_text(name: str) -> str:
    from aerowrench.experiments.scenarios import find_scenario

    return find_scenario(name).read_text(encoding="utf-8")


def test_sweep_samples_the_mismatch_per_run(tmp_path):
    p = tmp_path / "mm.toml"
    p.write_text(BASE.replace("duration = 3.0", "duration = 0.5") + "\n[mismatch]\nmass_scale = [1.0, 1.2]\n")
    res = run_sweep(p, 2, None, workers=1)
    m = [r["mismatch"]["mass_scale"] for r in res.runs]
    assert m[0] != m[1] and all(1.0 <= x <= 1.2 for x in m)
    sc = load_scenario(p)
    assert m == [sc.with_seed(1000 + i).draw_mismatch()["mass_scale"] for i in range(2)]


def _bench_mismatch():
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_mismatch.py"
    spec = importlib.util.spec_from_file_location("aerowrench_bench_mismatch", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def test_benchmark_lists_the_runs_behind_its_tails():
    """The mismatch benchmark names, by seed and contact, the contacts flagged later than 0.1 s, the
    releases over 1 s (inf: never) and the latched runs; a run with none is not listed."""
    bm = _bench_mismatch()
    runs = [{"seed": 1000, "latencies": {"contact": [0.0, 0.02, 0.0]},
             "user": {"contact": {"release_s": [0.2, 0.3, 0.1], "latched": False}}},
            {"seed": 1001, "latencies": {"contact": [0.0, 1.2, 0.1]},
             "user": {"contact": {"release_s": [1.5, 0.2, math.inf], "latched": True}}}]
    o = bm.outliers(runs)
    assert o == {"late": [[1001, 1, 1.2]], "slow": [[1001, 0, 1.5], [1001, 2, math.inf]], "latched": [1001]}
    text = bm.format_outliers([("a", {"contact_sweep_outliers": o}),
                               ("b", {"contact_sweep_outliers": bm.outliers(runs[:1])})])
    assert "a: late 1001#1 1.20 s; release > 1 s 1001#0 1.5 s, 1001#2 ∞ s; latched 1001" in text
    assert "b:" not in text


def test_benchmark_pools_the_cases_with_their_intervals():
    """The pooled line counts over every case: 1 N contacts flagged in time and latched runs with
    their Wilson intervals, false stretches per hour with the exact Poisson one (0 in 1 h: at most
    3.69 per hour, -ln(0.025))."""
    bm = _bench_mismatch()
    case = {"detected_1n_within_0.1s": 101 / 102, "contacts_1n": 102, "contact_sweep_latched_runs": 1,
            "contact_sweep_runs": 34, "contact_sweep_false_stretches": 3, "contact_sweep_hours": 0.25,
            "turbulence_false_stretches": 0, "turbulence_hours": 0.5, "turbulence_latched_runs": 0,
            "turbulence_runs": 30}
    p = bm.pooled([("a", case), ("b", case)])
    d = p["detected_1n_within_0.1s"]
    assert (d["k"], d["n"]) == (202, 204)
    lo, hi = d["ci95"]
    assert lo < 202 / 204 < hi and hi < 1.0
    assert p["contact_sweep_latched_runs"]["k"] == 2 and p["contact_sweep_latched_runs"]["n"] == 68
    cf = p["contact_sweep_false"]
    assert cf["k"] == 6 and cf["per_hour"] == pytest.approx(12.0)
    tf = p["turbulence_false"]
    assert tf["ci95"][0] == 0.0 and tf["ci95"][1] == pytest.approx(-math.log(0.025), rel=1e-6)
    text = bm.format_pooled(p)
    assert "202/204 (99.0 %" in text and "6 in 0.50 h (12.0 per hour" in text
