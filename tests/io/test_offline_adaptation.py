"""``estimate`` with online adaptation: the learnt terms in the output log, the metrics and the
summary, and the note where a windy flight never manoeuvred (its wind then rests on the model's
drag)."""

import numpy as np
import pytest

from aerowrench.experiments.runner import run_scenario
from aerowrench.experiments.scenarios import MismatchSpec, find_scenario, load_scenario
from aerowrench.io.offline import DRAG_NOTE_WIND, adaptation_lines, estimate_log

OBSERVER = {"wind": {"model": "seed", "method": "fusion", "adapt": True, "adapt_drag": True}}


def _estimate(tmp_path, part: str):
    sc = load_scenario(find_scenario(part))
    sc = sc.model_copy(update={"mismatch": MismatchSpec(rotor_drag_scale=0.7),
                               "wind_estimation": sc.wind_estimation.model_copy(
                                   update={"adapt": True, "adapt_drag": True})})
    o = run_scenario(sc, tmp_path / "run", figures=False, seed=1002)
    off = estimate_log(tmp_path / "run" / "log.parquet", vehicle="seed",
                       observer=o.result.info["observer_config"], out_dir=tmp_path / "est", figures=True)
    return o.result.log, off


def test_a_log_estimated_with_adaptation_says_what_was_learnt(tmp_path):
    """A manoeuvre on rotor drag ×0.7 (seed 1002) estimated from its own log: the learnt terms are
    the online ones to 1e-9, the metrics take the last row, the summary says how much flight the
    drag was learnt from, and the adaptation figure is written."""
    on, off = _estimate(tmp_path, "steady_wind_manoeuvre")
    cols = [c for c in on.columns if c.startswith(("est_model_scale_", "est_drag_learnt"))]
    assert len(cols) == 11  # five terms, their five sigmas, the learning time
    for c in cols:
        np.testing.assert_allclose(off.log[c].to_numpy(), on[c].to_numpy(), rtol=0, atol=1e-9, err_msg=c)
    m = off.metrics
    assert m["model_scale_final"]["rotor_drag"] == pytest.approx(on["est_model_scale_rotor_drag"].iloc[-1])
    assert m["drag_learnt_s"] == pytest.approx(15.0, abs=0.011)
    assert m["model_scale_std_final"]["rotor_drag"] == pytest.approx(
        on["est_model_scale_std_rotor_drag"].iloc[-1])
    text = "\n".join(off.summary_lines())
    assert "rotor drag ×0.6" in text and "learnt from 15.0 s of manoeuvre" in text
    assert "1-sigma" in text and " %" in text
    assert off.files["adaptation"].is_file()


def test_a_windy_hover_that_never_learnt_the_drag_is_told_so(tmp_path):
    """Hovering in 6.1 m/s of wind the drag is not learnt (not observable): the summary says the
    wind's magnitude rests on the model's drag and what to do."""
    _, off = _estimate(tmp_path, "steady_wind_random")
    assert off.metrics["drag_learnt_s"] == 0.0
    assert off.metrics["wind_median_speed_m_s"] > DRAG_NOTE_WIND
    text = "\n".join(off.summary_lines())
    assert "the drag was not learnt on this flight (no manoeuvre through the air)" in text
    assert "aerowrench identify" in text


def test_adaptation_lines():
    """The summary's lines: the terms, then where the drag came from; no note in light air."""
    scale = {"thrust": 1.0, "power": 0.99, "rotor_drag": 0.7, "body_drag": 1.2, "inflow": 1.0}
    lines = adaptation_lines(scale, 15.0, 6.0)
    assert "rotor drag ×0.700" in lines[0] and "learnt from 15.0 s" in lines[1]
    std = {"thrust": 0.004, "power": 0.003, "rotor_drag": 0.063, "body_drag": 0.3, "inflow": 0.0}
    assert "thrust ×1.000 ±0.4 %, power ×0.990 ±0.3 %, rotor drag ×0.700 ±6.3 %, body drag ×1.200 ±30 %, " \
        "inflow ×1.000" in adaptation_lines(
        scale, 15.0, 6.0, std=std)[0]
    assert len(adaptation_lines(scale, 0.0, DRAG_NOTE_WIND - 0.5)) == 1
    assert "adapt_drag is off" in adaptation_lines(scale, 0.0, 6.0, drag_learning=False)[1]


def test_estimate_adapt_option(tmp_path):
    """``estimate --adapt drag`` on a manoeuvre log: the learnt terms in the output log and the summary;
    without a wind model, ``--adapt`` is refused naming the option, status 2, nothing written."""
    import json
    import subprocess
    import sys

    import pandas as pd

    sc = load_scenario(find_scenario("steady_wind_manoeuvre"))
    run_scenario(sc, tmp_path / "run", figures=False, seed=1002)
    cmd = [sys.executable, "-m", "aerowrench.cli", "estimate", str(tmp_path / "run" / "log.parquet"),
           "--vehicle", "seed", "--no-figures"]
    r = subprocess.run(cmd + ["--aero-model", "seed", "--adapt", "drag", "--out", str(tmp_path / "e")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "model adapted online" in r.stdout and "learnt from 15.0 s of manoeuvre" in r.stdout
    log = pd.read_parquet(tmp_path / "e" / "estimate.parquet")
    assert log["est_drag_learnt"].iloc[-1] == pytest.approx(15.0, abs=0.011)
    assert json.loads((tmp_path / "e" / "metrics.json").read_text())["adapt_drag"] is True
    r = subprocess.run(cmd + ["--adapt", "gains", "--out", str(tmp_path / "f")], capture_output=True,
                       text=True)
    assert r.returncode == 2 and r.stderr.startswith("aerowrench: error: --adapt: needs --aero-model")
    assert not (tmp_path / "f").exists()
