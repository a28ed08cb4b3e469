"""Strict scenario, vehicle, model and log files: nonsense is an error naming the field, not a run."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from aerowrench.aero.model import EstimatorAeroModel
from aerowrench.contact.detection import calibrate_noise
from aerowrench.errors import AerowrenchError, LogError, ParameterError, ScenarioError
from aerowrench.estimation.wrench import EstimatorGains
from aerowrench.experiments.scenarios import load_scenario, models_dir
from aerowrench.sensors import REALISTIC
from aerowrench.vehicle import SEED, VehicleParams

BASE = """
[trajectory]
type = "hover"
position = [0.0, 0.0, -1.0]
"""


def _scenario(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def test_empty_scenario_is_refused(tmp_path):
    with pytest.raises(ScenarioError, match="empty"):
        load_scenario(_scenario(tmp_path, ""))
    load_scenario(_scenario(tmp_path, BASE))  # the smallest valid one


@pytest.mark.parametrize("text, field", [
    ("[sim]\nduration = true\n", "duration"),
    ("[sim]\nk_f = false\n", "k_f"),
    ("[sim]\nduration = nan\n", "duration"),
    ("[sim]\ninitial_position = [0.0, nan, -1.0]\n", "initial_position"),
    ("[sim]\ninitial_position = [0.0, true, -1.0]\n", "initial_position"),
])
def test_booleans_and_nan_are_not_numbers(tmp_path, text, field):
    with pytest.raises(ScenarioError, match=field):
        load_scenario(_scenario(tmp_path, BASE + text))


def test_nan_in_trajectory_and_profiles(tmp_path):
    with pytest.raises(ScenarioError, match="position"):
        load_scenario(_scenario(tmp_path, BASE.replace("-1.0]", "nan]")))
    with pytest.raises(ScenarioError, match="yaw"):
        load_scenario(_scenario(tmp_path, BASE + "yaw = inf\n"))
    dist = ('[[disturbance]]\ntype = "force"\nvector = [1.0, 0.0, 0.0]\n'
            'profile = [{ type = "box", start = nan, end = 2.0 }]\n')
    with pytest.raises(ScenarioError, match="start"):
        load_scenario(_scenario(tmp_path, BASE + dist))


def test_fractional_rotor_spin_is_refused():
    d = SEED.to_dict()
    d["rotor_spin"] = [1.5, -1, 1, -1]
    with pytest.raises(ParameterError, match="rotor_spin"):
        VehicleParams.from_dict(d)
    d["rotor_spin"] = [True, -1, 1, -1]
    with pytest.raises(ParameterError, match="rotor_spin"):
        VehicleParams.from_dict(d)


def test_calibration_cost_is_bounded_by_tiny_gains():
    """A gain of 1e-6 1/s (settling in 2e6 s) is refused, naming the field; the smallest allowed one,
    0.01 1/s, would settle in 600 s: the calibration is capped at 30 s + 1 s of samples."""
    import time

    from aerowrench.errors import ParameterError
    from aerowrench.estimation.wrench import MIN_GAIN

    with pytest.raises(ParameterError, match="EstimatorGains.k_f: must be at least 0.01"):
        EstimatorGains(1e-6, 1e-6)
    t0 = time.process_time()
    cov = calibrate_noise("hybrid", SEED, REALISTIC, EstimatorGains(MIN_GAIN, MIN_GAIN), 0.01, n_runs=32)
    assert np.all(np.isfinite(cov)) and time.process_time() - t0 < 60.0


def _model_copy(tmp_path, edit=None, name="m.aero.npz"):
    src = models_dir() / "seed.aero.npz"
    with np.load(src, allow_pickle=False) as z:
        arrs = {k: z[k] for k in z.files}
    header = json.loads(str(arrs["header"]))
    if edit:
        edit(header, arrs)
    arrs["header"] = np.array(json.dumps(header))
    p = tmp_path / name
    np.savez(p, **arrs)
    return p


@pytest.mark.parametrize("edit, why", [
    (lambda h, a: h.update(eta=0.0), "eta"),
    (lambda h, a: h.update(rho=float("nan")), "rho"),
    (lambda h, a: h.update(rotor_positions=[[0.1, 0.0]] * 4), "rotor_positions"),
    (lambda h, a: a.update(mlp_W2=np.zeros((3, 2))), "mlp"),
    (lambda h, a: a.update(mlp_b1=np.full(a["mlp_b1"].shape, np.nan)), "mlp"),
])
def test_damaged_model_files_are_refused(tmp_path, edit, why):
    with pytest.raises(LogError, match=why):
        EstimatorAeroModel.load(_model_copy(tmp_path, edit))


def test_foreign_and_oversized_model_files(tmp_path):
    junk = tmp_path / "junk.aero.npz"
    junk.write_bytes(b"not a zip at all")
    with pytest.raises(LogError, match="not an aerowrench"):
        EstimatorAeroModel.load(junk)
    bomb = tmp_path / "bomb.aero.npz"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("header.npy", b"\0" * 30_000_000)  # compresses to ~30 kB
    assert bomb.stat().st_size < 200_000
    with pytest.raises(LogError, match="decompress"):
        EstimatorAeroModel.load(bomb)


def test_tiny_logs_are_refused(tmp_path):
    from aerowrench.experiments.runner import run_scenario
    from aerowrench.io.offline import estimate_log

    log = run_scenario("exp6_impulse_hover", None).result.log
    cols = [c for c in log.columns if c == "t" or c.startswith("meas_")]
    for n in (3, 5):
        p = tmp_path / f"tiny{n}.csv"
        log[cols].iloc[:n].to_csv(p, index=False)
        with pytest.raises(AerowrenchError, match="samples"):
            estimate_log(p, vehicle="seed", figures=False)
