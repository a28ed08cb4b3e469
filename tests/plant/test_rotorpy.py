"""RotorPy as an independent plant: the same vehicle in both plants, and its logs read back right.

RotorPy (``pip install aerowrench[rotorpy]``) has its own dynamics and conventions (ENU/FLU,
scalar-last quaternions). These tests cross-check the two plants (rotor wrench, hover thrust) and
the path RotorPy log -> declared-frame CSV/Parquet -> our reader -> our estimator.
"""

import math
import warnings

import numpy as np
import pytest

pytest.importorskip("rotorpy")

from aerowrench.io.offline import make_observer, run_observer  # noqa: E402
from aerowrench.io.tabular import read_table  # noqa: E402
from aerowrench.observer import ObserverConfig  # noqa: E402
from aerowrench.plant import rotorpy as rp  # noqa: E402
from aerowrench.plant.dynamics import hover_state  # noqa: E402
from aerowrench.vehicle import rotor_wrench  # noqa: E402

T_FLU_FRD = np.diag([1.0, -1.0, -1.0])


@pytest.mark.parametrize("name", ["hummingbird", "crazyflie"])
def test_rotor_wrench_agrees_with_rotorpy(name):
    """Thrust and torques of unequal rotor speeds (no aerodynamics, no airspeed) in both plants,
    RotorPy's turned from FLU to FRD: the geometry, spins and coefficients convert exactly. (RotorPy's
    Crazyflie inertia breaks the triangle inequality by about 1 %: accepted with a warning.)"""
    from rotorpy.vehicles.multirotor import Multirotor

    params = rp.rotorpy_params(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        veh = rp.vehicle_from_rotorpy(params, name)
    om = np.array([0.80, 0.95, 1.05, 1.15]) * params["rotor_speed_max"] * 0.6
    F_flu, M_flu = Multirotor(params, aero=False).compute_body_wrench(np.zeros(3), om, np.zeros(3))
    f_B, m_B = rotor_wrench(om, veh)
    np.testing.assert_allclose(f_B, T_FLU_FRD @ F_flu, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(m_B, T_FLU_FRD @ M_flu, rtol=1e-9, atol=1e-12 * np.abs(M_flu).max())


def test_hover_thrust_is_weight_in_both_plants():
    """RotorPy's SE(3) controller holds hover at Σ k_η ϖ² = m·g; our hover trim of the converted
    vehicle has the same rotor speeds."""
    veh = rp.vehicle_from_rotorpy("hummingbird")
    df = rp.fly("hummingbird", 1.0, noise=False)
    om = df[[f"meas_omega_{i}" for i in range(4)]].to_numpy()[-20:].mean(axis=0)
    assert veh.k_f * np.sum(om**2) == pytest.approx(veh.mass * veh.g, rel=1e-4)
    _, om_ours = hover_state(veh)
    np.testing.assert_allclose(om, om_ours, rtol=1e-4)
    np.testing.assert_allclose(df[["meas_acc_B_x", "meas_acc_B_y", "meas_acc_B_z"]].to_numpy()[-1],
                               [0.0, 0.0, 9.81], atol=1e-6)  # FLU: specific force up


def test_rotorpy_log_read_back_gives_the_push(tmp_path):
    """A 1.5 N push to the north in RotorPy (ENU inside), written with its declared frame, read by
    our reader (converted to NED/FRD) and estimated with our momentum observer: the estimate is
    RotorPy's external force (push + its drag on the drift the push causes) converted to NED within
    0.04 N (measured 0.029 N: the estimator's 0.2 s lag on a force that still changes), and the push
    within 0.1 N (measured 1.433 N for 1.5 N)."""
    df = rp.fly("hummingbird", 2.5, pushes=[rp.Push(1.0, 2.5, (1.5, 0.0, 0.0))], seed=3)
    np.testing.assert_allclose(df.loc[df.t > 1.0, "true_f_contact_W_y"].to_numpy(), 1.5)  # ENU: north is y
    veh = rp.vehicle_from_rotorpy("hummingbird")
    logs = {}
    for suffix in ("csv", "parquet"):
        p = rp.write_log(df, tmp_path / f"push.{suffix}")
        logs[suffix] = read_table(p)
        assert logs[suffix].meta["declared_frame"].startswith("enu-flu")
    assert open(tmp_path / "push.csv", encoding="utf-8").readline().startswith("# aerowrench: frame=enu-flu")
    np.testing.assert_array_equal(logs["csv"].q_WB, logs["parquet"].q_WB)
    log = logs["csv"]
    # yaw 0 in RotorPy faces east: heading 90° in NED
    np.testing.assert_allclose(log.q_WB[0], [math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)], atol=1e-3)
    obs = make_observer(log, veh, ObserverConfig(estimator="momentum", k_f=5.0, k_m=6.0))
    est = run_observer(log, obs)
    cols = ["est_f_ext_W_x", "est_f_ext_W_y", "est_f_ext_W_z"]
    f = est.loc[log.t >= 1.8, cols].to_numpy().mean(axis=0)
    f_true = rp.enu_to_ned(df.loc[df.t >= 1.8, ["true_f_ext_W_x", "true_f_ext_W_y", "true_f_ext_W_z"]]
                           .to_numpy()).mean(axis=0)
    print("push estimate (N, NED):", f, "RotorPy's external force:", f_true)
    np.testing.assert_allclose(f, f_true, atol=0.04)
    np.testing.assert_allclose(f, [1.5, 0.0, 0.0], atol=0.1)
    before = est.loc[(log.t > 0.3) & (log.t < 1.0), cols].to_numpy().mean(axis=0)
    print("before the push (N):", before)
    np.testing.assert_allclose(before, 0.0, atol=0.03)


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    """RotorPy's Hummingbird identified on its calm flights (hover, a circle at 5 m/s), read back
    through the vehicle file ``identify`` writes: (result, model, folder)."""
    import pandas as pd

    from aerowrench.io.identify import identify, read_vehicle_bundle, write_vehicle_file

    tmp_path = tmp_path_factory.mktemp("rotorpy_id")
    veh = rp.vehicle_from_rotorpy("hummingbird")
    calm = [rp.fly("hummingbird", 6.0, seed=10),
            rp.fly("hummingbird", 14.0, trajectory="circle", speed=5.0, radius=6.0, seed=11)]
    t0 = 0.0
    for df in calm:
        df["t"] += t0
        t0 = float(df["t"].iloc[-1]) + 0.01
    both = pd.concat(calm, ignore_index=True)
    both.attrs = dict(calm[0].attrs)
    res = identify(read_table(rp.write_log(both, tmp_path / "calm.csv")), veh, mass=veh.mass)
    model = read_vehicle_bundle(write_vehicle_file(res.vehicle, tmp_path / "v.toml", identification=res)
                                ).aero_model()
    return res, model, tmp_path


def test_identified_vertical_aerodynamics_give_the_wind_on_rotorpy(identified):
    """Identify on RotorPy's calm flights (hover, a circle at 5 m/s), estimate on a held-out hover in
    6 m/s of steady wind (force-based wind filter on the identified model).

    Hovering in wind the tilted rotors meet the air from below: RotorPy's axial rotor drag (``k_z``)
    pushes down and its translational lift (``k_h``) up, 0.45 N net at 6 m/s (9 % of the weight).
    The identified axial drag ``d_z`` and thrust change with inflow ``k_inflow`` carry it. Measured
    over the last 4 s: the contact flag never up, the contact estimate 0.001 N, the wind speed
    0.10 m/s high (a 0.17 m/s downdraft: the inflow model's shape is not RotorPy's k_h·V²). With
    ``d_z = k_inflow = 0`` (in-plane drag only) the filter cannot explain the vertical force: a
    0.45 N phantom contact, flagged on 85 % of the flight."""
    from dataclasses import replace

    from aerowrench.io.offline import sensor_noise_from_log
    from aerowrench.observer import Observer

    res, model, tmp_path = identified
    d = res.drag
    print("identified d_xy", 0.5 * (d["d_x"] + d["d_y"]), "d_z", d["d_z"], "k_inflow", d["k_inflow"])
    assert d["d_z"] > 0 and d["k_inflow"] > 0
    assert d["d_z_ci"] < 0.1 * d["d_z"] and d["k_inflow_ci"] < 0.1 * d["k_inflow"]
    # the model as the estimator reads it: through the vehicle file identify writes
    assert (model.d_z, model.k_inflow) == (d["d_z"], d["k_inflow"])
    log = read_table(rp.write_log(rp.fly("hummingbird", 10.0, wind_W=(6.0, 0.0, 0.0), seed=12),
                                  tmp_path / "wind.csv"))
    cfg = ObserverConfig(estimator="hybrid", k_f=5.0, k_m=6.0,
                         wind={"model": "identified", "method": "force"})
    out = {}
    for name, m in (("identified", model), ("in-plane only", replace(model, d_z=0.0, k_inflow=0.0))):
        obs = Observer(cfg, res.vehicle, dt=0.01, sensors=sensor_noise_from_log(log), aero_model=m)
        est = run_observer(log, obs)
        late = log.t >= 6.0
        w = np.median(est.loc[late, ["est_wind_W_x", "est_wind_W_y", "est_wind_W_z"]].to_numpy(), axis=0)
        fc = np.median(est.loc[late, ["est_f_contact_W_x", "est_f_contact_W_y", "est_f_contact_W_z"]]
                       .to_numpy(), axis=0)
        out[name] = (w, float(np.linalg.norm(fc)), float(est["det_contact_flag"].mean()))
    print("wind (m/s), |contact| (N), flagged fraction:", out)
    w, fc, flagged = out["identified"]
    assert flagged == 0.0 and fc < 0.01
    assert abs(np.linalg.norm(w) - 6.0) < 0.2 and abs(w[2]) < 0.3
    _, fc0, flagged0 = out["in-plane only"]
    assert fc0 > 0.35 and flagged0 > 0.7


def test_identified_model_states_its_error_and_pushes_in_strong_wind_are_seen(identified):
    """The identified model states its in-plane error relative to the force (3.1 % on these
    flights); the wind filter takes it, floored at 5 %, as its relative model error. Hovering in
    8 m/s of steady wind, a 15 % push (0.73 N) for 1.5 s is then flagged within 0.3 s and
    the flag is down 0.3 s after it, with no other flag, and the wind is unchanged (measured: flagged
    after 0.00 s, the wind 0.04 m/s off). With the presets' blanket 15 % the filter took the push for a wind
    change of 2.5 m/s: never flagged while it acted."""
    from aerowrench.io.offline import sensor_noise_from_log
    from aerowrench.observer import Observer

    res, model, tmp_path = identified
    rel = model.report["relative_residual_force"]
    assert 0.01 < rel < 0.05
    veh = res.vehicle
    f = 0.15 * veh.mass * veh.g
    log = read_table(rp.write_log(rp.fly("hummingbird", 12.0, wind_W=(-5.66, 5.66, 0.0), seed=5,
                                         pushes=[rp.Push(8.0, 9.5, (-0.94 * f, 0.34 * f, 0.0))]),
                                  tmp_path / "push8.csv"))
    t = log.t
    push = (t >= 8.0) & (t < 9.5)
    figures = {}
    for name, wind in (("stated", {}), ("blanket", {"model_rel_force": 0.15})):
        cfg = ObserverConfig(estimator="hybrid", k_f=5.0, k_m=6.0,
                             wind={"model": "identified", "method": "force", **wind})
        obs = Observer(cfg, veh, dt=0.01, sensors=sensor_noise_from_log(log), aero_model=model)
        if name == "stated":
            assert obs.wind_estimator.params.model_rel_force == 0.05
        est = run_observer(log, obs)
        flag = est["det_contact_flag"].to_numpy().astype(bool)
        w = est[["est_wind_W_x", "est_wind_W_y", "est_wind_W_z"]].to_numpy()
        k_on = np.flatnonzero(flag & push)
        figures[name] = (float(t[k_on[0]] - 8.0) if k_on.size else math.inf,
                         bool(flag[(t >= 3.0) & (t < 7.9)].any() or flag[t >= 9.8].any()),
                         float(np.linalg.norm(w[t >= 10.5].mean(0) - w[(t >= 6.0) & (t < 7.9)].mean(0))))
    print("latency (s), flag outside the push, wind change (m/s):", figures)
    latency, outside, dw = figures["stated"]
    assert latency <= 0.3 and not outside and dw < 0.2
    assert figures["blanket"][0] == math.inf
