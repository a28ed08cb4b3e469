"""Virtual wind tunnel and the fit of the estimator's aerodynamic model (SPEC §5-6).

The tunnel runs a plant whose aerodynamics are *not* a preset (its coefficients differ from
every preset's), so a fit that recovers them cannot have read them anywhere but from the
measurements. A small sweep keeps the module near 20 s on two cores.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from aerowrench.aero.model import EstimatorAeroModel
from aerowrench.aero.params import AERO_PRESETS, AeroParams
from aerowrench.aero.rotor import MotorPowerModel
from aerowrench.aero.windtunnel import (
    TunnelConfig,
    comparison_table,
    fit_aero,
    read_dataset,
    run_tunnel,
    tunnel_points,
    write_dataset,
)
from aerowrench.cli import main
from aerowrench.errors import LogError, ParameterError
from aerowrench.sensors import PERFECT
from aerowrench.vehicle import SEED

#: The tunnel's plant: 1.3x the seed's rotor drag, 1.5x its body drag, another inflow gain and motor.
PLANT = AeroParams(name="tunnel-test", rotor_drag=(1.05e-4, 1.05e-4, 0.0), cd_area=0.015, k_inflow=4.5e-4,
                   motor=MotorPowerModel(eta_prop=0.6, eta_motor=0.8, p_idle=0.8))
SMALL = TunnelConfig(speeds=(0.0, 3.0, 6.0, 9.0), directions=4, verticals=(-0.5, 0.5), loads=(0.0, 0.4),
                     settle_s=5.0, record_s=1.0, seed=11)


@pytest.fixture(scope="module")
def tunnel(tmp_path_factory):
    df, meta = run_tunnel(SEED, PLANT, SMALL, workers=1)
    path = tmp_path_factory.mktemp("tunnel") / "seed.parquet"
    write_dataset(path, df, meta)
    return path, df, meta


@pytest.fixture(scope="module")
def model(tunnel):
    return fit_aero(tunnel[0])


def test_sweep_points_and_config_validation():
    pts = tunnel_points(SMALL)
    assert len(pts) == 2 * 2 * (1 + 3 * 4)
    assert {round(p.direction_from, 6) for p in pts if p.speed > 0} == {round(k * math.pi / 2, 6)
                                                                        for k in range(4)}
    p = next(p for p in pts if p.speed == 3.0 and abs(p.direction_from - math.pi / 2) < 1e-9)
    np.testing.assert_allclose(p.wind_W, [0.0, -3.0, p.vertical], atol=1e-12)  # from the east
    for bad in ({"speeds": (-1.0,)}, {"directions": 0}, {"record_s": 0.01}, {"settle_s": 1.0},
                {"loads": (math.nan,)}):
        with pytest.raises(ParameterError, match="TunnelConfig"):
            TunnelConfig(**bad)


def test_dataset_holds_measurements_not_the_plant_coefficients(tunnel):
    path, df, meta = tunnel
    back, meta2 = read_dataset(path)
    assert meta2 == meta and back.shape == df.shape
    assert not [p for p in path.parent.iterdir() if p.name.startswith(".")]  # atomic: no temporary left
    assert meta["plant_aero_preset"] == "tunnel-test" and meta["n_points"] == len(df) == 52
    text = json.dumps(meta)
    for number in ("0.000105", "1.05e-4", "1.05e-04", "0.015", "0.00045", "4.5e-4", "4.5e-04"):
        assert number not in text
    for c in ("meas_omega_0", "meas_power_3", "meas_acc_B_z", "meas_q_WB_w", "est_f_ext_W_x", "wind_W_y",
              "true_airspeed_B_x", "true_f_aero_W_z", "settled", "load_N"):
        assert c in df.columns
    assert df["settled"].mean() > 0.9
    # the vehicle holds position: airspeed = -wind; it leans into the wind
    st = df[df["settled"]]
    v_r = st[[f"true_airspeed_W_{c}" for c in "xyz"]].to_numpy()
    np.testing.assert_allclose(v_r, -st[[f"wind_W_{c}" for c in "xyz"]].to_numpy(), atol=0.1)
    with pytest.raises(LogError, match="wind-tunnel"):
        import pandas as pd

        bad = path.parent / "plain.parquet"
        pd.DataFrame({"a": [1.0]}).to_parquet(bad)
        read_dataset(bad)


def test_fit_recovers_the_plants_rotor_drag_despite_the_model_mismatch(model):
    """The fit recovers the tunnel plant's coefficients, which it never sees, to about 1 %.

    Measured on this sweep (realistic sensors, the estimator's own force estimate): rotor drag
    +0.30 %, body drag area +0.58 %, overall power efficiency -0.37 %, inflow gain +1.04 %; the
    tolerances are about twice that. In the steady tunnel the model's structural differences from the
    plant (lumped at the CoM, no reaction-torque change) vanish, hence the < 1 % of docs/windtunnel.md.
    """
    assert model.d_xy == pytest.approx(PLANT.rotor_drag[0], rel=0.006)
    assert model.cd_area == pytest.approx(PLANT.cd_area, rel=0.010)
    assert model.eta == pytest.approx(PLANT.motor.eta_prop * PLANT.motor.eta_motor, rel=0.007)
    assert model.k_inflow == pytest.approx(PLANT.k_inflow, rel=0.02)
    for other in AERO_PRESETS.values():  # it is nobody's preset value
        assert abs(model.d_xy - other.rotor_drag[0]) > 0.1 * other.rotor_drag[0]
    rep = model.report
    # measured: force residual at most 0.0117 N RMS per axis; held-out airspeed from the force model
    # 0.025 m/s RMSE, direction at most 0.61°
    assert rep["n_test"] > 0 and max(rep["force_residual_rms_N"]) < 0.02
    rows = {r["method"]: r for r in rep["comparison"]}
    assert set(rows) == {"force", "force+power", "mlp"}
    assert rows["force"]["speed_rmse_mps"] < 0.05
    assert math.degrees(rows["force"]["direction_err_max_rad"]) < 1.2
    table = comparison_table(rep["comparison"])
    assert table.count("\n") == 4 and "| mlp |" in table


def test_model_file_round_trips(model, tmp_path):
    path = model.save(tmp_path / "seed.aero.npz")
    back = EstimatorAeroModel.load(path)
    for k in ("vehicle", "rho", "k_f", "rotor_area", "d_xy", "d_z", "cd_area", "k_inflow", "eta", "p_idle"):
        assert getattr(back, k) == getattr(model, k)
    assert back.report == json.loads(json.dumps(model.report))
    rng = np.random.default_rng(0)
    om = SEED.hover_omega * (1 + 0.05 * rng.normal(size=(20, 4)))
    v = rng.normal(0.0, 4.0, (20, 3))
    for fn in ("force_B", "power_el"):
        np.testing.assert_array_equal(getattr(back, fn)(om, v), getattr(model, fn)(om, v))
    P = model.power_el(om, v)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (20, 1))
    f = rng.normal(0.0, 0.5, (20, 3))
    np.testing.assert_array_equal(back.airspeed_mlp(om, P, q, f), model.airspeed_mlp(om, P, q, f))
    assert back.mlp.inputs == model.mlp.inputs and len(back.mlp.inputs) == 14
    # a model-free file, or another kind of file, is refused with its name
    (tmp_path / "x.npz").write_bytes(b"not a zip")
    with pytest.raises(LogError, match="x.npz"):
        EstimatorAeroModel.load(tmp_path / "x.npz")
    np.savez(tmp_path / "y.npz", a=np.zeros(2))
    with pytest.raises(LogError, match="y.npz"):
        EstimatorAeroModel.load(tmp_path / "y.npz")


def test_fit_refuses_too_few_points(tunnel):
    path, df, meta = tunnel
    with pytest.raises(ParameterError, match="dataset"):
        fit_aero((df.iloc[:5], meta))
    with pytest.raises(ParameterError, match="holdout"):
        fit_aero((df, meta), holdout=1.0)


def test_cli_wind_tunnel_then_fit_aero(tmp_path, capsys):
    ds = tmp_path / "t.parquet"
    rc = main(["wind-tunnel", "--vehicle", "seed", "--out", str(ds), "--speeds", "0", "4",
               "--directions", "3", "--verticals", "0", "--loads", "0", "0.4", "--settle-s", "4",
               "--record-s", "1", "--sensors", "perfect", "--workers", "1"])
    assert rc == 0 and ds.exists()
    df, meta = read_dataset(ds)
    assert len(df) == 8 and meta["config"]["sensors"]["name"] == PERFECT.name
    out = tmp_path / "m.npz"
    rc = main(["fit-aero", str(ds), "--out", str(out), "--holdout", "0", "--no-mlp"])
    assert rc == 0 and out.exists()
    text = capsys.readouterr().out
    assert "rotor drag d_xy" in text and "wrote" in text
    assert EstimatorAeroModel.load(out).mlp is None
    assert main(["fit-aero", str(tmp_path / "missing.parquet")]) == 2
