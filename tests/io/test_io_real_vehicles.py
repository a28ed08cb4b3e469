"""Real vehicles' logs: declared conventions, actuator models, logs without accelerometer, identification
from CSV/Parquet with confidence intervals, outlier-robust fits, and bad input (tests/io)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from aerowrench.errors import LogError, ParameterError
from aerowrench.io import MeasurementLog, identify, read_table, write_table
from aerowrench.io.actuators import ActuatorModel, equivalent_omega, first_order_lag, relative_thrust
from aerowrench.io.identify import read_vehicle_bundle, write_vehicle_file
from aerowrench.io.offline import estimate_log, identify_log
from aerowrench.io.tabular import apply_actuator_model
from aerowrench.vehicle import LARGE

sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
from flight_helpers import CURVE, G, pwm_flight, to_frame_declared  # noqa: E402

RUN = [sys.executable, "-m", "aerowrench.cli"]


@pytest.fixture(scope="module")
def pwm():
    return pwm_flight()


@pytest.fixture(scope="module")
def pwm_result(pwm):
    log, _ = pwm
    return identify(log, LARGE, actuator=ActuatorModel(kind="pwm"))


# ---------------------------------------------------------------------------------------------
# actuator models


def test_px4_thrust_model_and_lag_closed_forms():
    m = ActuatorModel.px4(0.3)
    assert m.curve == (0.0, 0.7, 0.3)
    x = np.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(relative_thrust(x, m.curve), [0.0, 0.7 * 0.5 + 0.3 * 0.25, 1.0])
    # a step through the exact first-order lag: 1 - exp(-t/τ) at the sample times
    t = np.arange(0, 0.2, 0.001)
    y = first_order_lag(t, np.ones_like(t) * (t > 0), 0.02)
    np.testing.assert_allclose(y[1:], 1 - np.exp(-(t[1:] - t[1]) / 0.02), atol=1e-12)
    # equivalent speed: k_f·ϖ² equals trim·T_max·rel
    om = equivalent_omega(t[:3], {"motor_cmd": np.full((3, 4), 0.5)},
                          ActuatorModel.px4(0.3, trim=(1.0, 1.1, 0.9, 1.0)), 800.0, 4)
    np.testing.assert_allclose(om[0] ** 2 / 800.0**2, np.array([1.0, 1.1, 0.9, 1.0]) * 0.425, rtol=1e-12)


def test_setpoint_pwm_battery_and_measured_speed_inputs():
    t = np.arange(5) * 0.01
    n = len(t)
    sp = np.full(n, 0.36)
    log = MeasurementLog(t, np.zeros((n, 3)), np.zeros((n, 3)), None, np.zeros((n, 3)), np.zeros((n, 3)),
                         np.tile([1.0, 0, 0, 0], (n, 1)),
                         actuators={"thrust_sp": sp, "pwm": np.full((n, 4), 1500.0),
                                    "battery_v": np.full(n, 15.0)})
    assert log.n_rotors == 4
    eq = apply_actuator_model(log, LARGE, ActuatorModel(kind="thrust_sp"))
    np.testing.assert_allclose(LARGE.k_f * eq.omega**2, 0.36 * LARGE.k_f * LARGE.omega_max**2, rtol=1e-12)
    assert any("collective thrust setpoint" in w for w in eq.meta["warnings"])
    # PWM 1500 µs at 15 V with v_ref 16 V: x = 0.5·15/16 through the curve
    m = ActuatorModel(kind="pwm", curve=CURVE, v_ref=16.0)
    eq = apply_actuator_model(log, LARGE, m)
    x = 0.5 * 15 / 16
    np.testing.assert_allclose(eq.omega**2 / LARGE.omega_max**2, relative_thrust(x, CURVE), rtol=1e-12)
    # measured speeds with per-rotor trims: T_i = trim_i·k_f·ϖ_i²
    om = MeasurementLog(t, log.acc_B, log.gyro_B, np.full((n, 4), 500.0), log.p_W, log.v_W, log.q_WB)
    eq = apply_actuator_model(om, LARGE, ActuatorModel(kind="omega", trim=(1.0, 1.04, 0.96, 1.0)))
    np.testing.assert_allclose(eq.omega[0] ** 2, 500.0**2 * np.array([1.0, 1.04, 0.96, 1.0]), rtol=1e-12)
    with pytest.raises(LogError, match="needs a thrust curve"):
        apply_actuator_model(MeasurementLog(t, log.acc_B, log.gyro_B, None, log.p_W, log.v_W, log.q_WB,
                                            actuators={"pwm": np.full((n, 4), 1500.0)}), LARGE)


def test_non_monotonic_curve_refused_in_a_vehicle_file(tmp_path):
    with pytest.raises(ParameterError, match="not monotonic"):
        ActuatorModel(kind="pwm", curve=(0.5, -1.0, 1.5))  # slope -1 at x = 0
    p = write_vehicle_file(LARGE, tmp_path / "v.toml", actuator=ActuatorModel(kind="pwm"))
    text = p.read_text().replace("curve = [0.0, 1.0, 0.0]", "curve = [0.6, -1.0, 1.4]")
    p.write_text(text)
    with pytest.raises(ParameterError, match=r"v.toml: actuator.curve.*not monotonic"):
        read_vehicle_bundle(p)


# ---------------------------------------------------------------------------------------------
# identification of a command log


def test_pwm_thrust_curve_lag_and_battery_recovered(pwm, pwm_result):
    log, truth = pwm
    r = pwm_result
    tc = r.thrust_curve
    assert tc["shape_identified"] and tc["input"] == "pwm"
    x = np.linspace(*tc["x_range"], 50)
    # measured: the identified curve within 0.11 % of the truth over the flown range
    np.testing.assert_allclose(relative_thrust(x, r.actuator.curve), relative_thrust(x, CURVE), rtol=2e-3)
    assert tc["max_thrust_per_rotor"] == pytest.approx(truth["per_rotor_max"], rel=2e-3)
    # each coefficient inside its 95 % interval (a few widths at most: the noise is white)
    for c, c_true, ci in zip(r.actuator.curve, CURVE, tc["curve_ci"], strict=True):
        assert abs(c - c_true) <= 3 * ci + 1e-4
    assert r.motor_lag["identified"] and r.motor_lag["tau"] == pytest.approx(truth["tau"], abs=0.005)
    assert r.actuator.v_ref == pytest.approx(truth["v_ref"], rel=1e-3)
    # the identified chain gives the true thrust: k_f·Σϖ² = m·thrust per unit mass (0.2 %)
    eq = apply_actuator_model(log, r.vehicle, r.actuator)
    T = r.vehicle.k_f * np.sum(eq.omega**2, axis=1) / r.vehicle.mass
    s = slice(200, -200)
    np.testing.assert_allclose(T[s], truth["thrust_per_mass"][s], rtol=3e-3)
    assert any("inertia" in w for w in r.warnings) and any("drag" in w for w in r.warnings)


def test_one_glitch_sample_moves_k_f_by_less_than_half_a_percent(pwm, pwm_result):
    log, _ = pwm
    for field in ("acc_B", "pwm"):
        acc = np.array(log.acc_B)
        acts = {k: np.array(v) for k, v in log.actuators.items()}
        k = 400  # in the first hover phase
        if field == "acc_B":
            acc[k, 2] *= 1e6
        else:
            acts["pwm"][k, 1] *= 1e6
        bad = MeasurementLog(log.t, acc, log.gyro_B, None, log.p_W, log.v_W, log.q_WB, meta=dict(log.meta),
                             actuators=acts)
        r = identify(bad, LARGE, actuator=ActuatorModel(kind="pwm"))
        assert r.vehicle.k_f == pytest.approx(pwm_result.vehicle.k_f, rel=5e-3), field
        np.testing.assert_allclose(r.actuator.curve, pwm_result.actuator.curve, atol=5e-3)


def test_glitch_on_a_measured_speed_flight():
    from test_io_identify import _synthetic_flight

    log = _synthetic_flight()
    ref = identify(log, LARGE)
    for field in ("acc_B", "omega"):
        a = {f: np.array(getattr(log, f)) for f in ("acc_B", "omega")}
        a[field][300, 2 if field == "acc_B" else 0] *= 1e6
        bad = MeasurementLog(log.t, a["acc_B"], log.gyro_B, a["omega"], log.p_W, log.v_W, log.q_WB,
                             meta=dict(log.meta))
        assert identify(bad, LARGE).k_f == pytest.approx(ref.k_f, rel=5e-3), field


@pytest.fixture(scope="module")
def px4_ident(sample):
    log, info = sample
    return identify(log, info["vehicle"])


def test_glitch_in_the_px4_sample(sample, px4_ident):
    log, info = sample
    ref = px4_ident
    acc = np.array(log.acc_B)
    acc[int(np.argmin(np.abs(log.t - 22.0))), 2] = 7.5e36  # a bit flip in the hover
    bad = MeasurementLog(log.t, acc, log.gyro_B, log.omega, log.p_W, log.v_W, log.q_WB, log.power,
                         log.series, dict(log.meta), log.actuators)
    r = identify(bad, info["vehicle"])
    assert r.k_f == pytest.approx(ref.k_f, rel=5e-3)
    # measured: the PX4 sample's hover thrust agrees with PX4's estimate within 0.03 %
    assert abs(ref.hover_thrust_diff) < 0.005 and ref.motor_lag is not None


def test_drag_body_drag_and_intervals():
    """Calm-air forward flight at 1-6 m/s: rotor drag and body drag separate."""
    from test_io_identify import _synthetic_flight

    c, d = 2.6e-5, 2e-4
    log = _synthetic_flight(c, d)
    m = LARGE.mass
    k_body = 0.05  # N/(m/s)²
    t = log.t
    v = np.zeros((len(t), 3))
    v[:, 0] = np.where(t >= 8, 1.0 + 5.0 * ((t - 8) / 12.0), 0.0)
    s1 = np.sum(log.omega, axis=1)
    rng = np.random.default_rng(3)
    acc = np.array(log.acc_B)
    acc[:, 0] = -d * s1 * v[:, 0] - k_body / m * np.abs(v[:, 0]) * v[:, 0] + rng.normal(0, 0.05, len(t))
    fl = MeasurementLog(t, acc, log.gyro_B, log.omega, log.p_W, v, log.q_WB, meta=dict(log.meta))
    r = identify(fl, LARGE)
    assert r.drag["d_x"] == pytest.approx(m * d, rel=0.03)
    assert abs(r.drag["d_x"] - m * d) < 2 * r.drag["d_x_ci"]
    assert r.drag["k_body"] == pytest.approx(k_body, rel=0.1)
    rows = r.report["residuals_vs_speed"]
    assert len(rows) >= 5 and max(abs(q["median_residual_x"]) for q in rows) < 0.05
    # d_y is not excited (no lateral speed): said so
    assert any("d_y is not excited" in w for w in r.warnings)


def test_inertia_identified_where_excited():
    from test_io_identify import _synthetic_flight

    from aerowrench.vehicle import rotor_wrench

    log = _synthetic_flight()
    t = log.t
    J = LARGE.J
    m_cmd = np.stack([0.05 * np.sin(2 * np.pi * 1.1 * t), 0.05 * np.sin(2 * np.pi * 0.7 * t + 1),
                      0.01 * np.sin(2 * np.pi * 0.5 * t)], axis=1)
    c = 2.6e-5
    Tsum = LARGE.mass * 9.81
    w2 = np.stack([np.concatenate([[Tsum], mm]) for mm in m_cmd]) @ np.linalg.pinv(
        LARGE.allocation_matrix * (c * LARGE.mass / LARGE.k_f)).T
    omega = np.sqrt(np.clip(w2, 0, None))
    veh = LARGE
    from dataclasses import replace

    veh = replace(LARGE, k_f=c * LARGE.mass, k_m=LARGE.k_m / LARGE.k_f * c * LARGE.mass)
    _, m_B = rotor_wrench(omega, veh)
    w = np.zeros((len(t), 3))
    dt = t[1] - t[0]
    for k in range(1, len(t)):
        wk = w[k - 1]
        w[k] = wk + dt * np.linalg.solve(J, m_B[k - 1] - np.cross(wk, J @ wk))
    fl = MeasurementLog(t, log.acc_B, w, omega, log.p_W, log.v_W * 0, log.q_WB, meta=dict(log.meta))
    r = identify(fl, veh)
    assert r.inertia["replaced"], r.inertia["status"]
    np.testing.assert_allclose(r.inertia["J_diag"], np.diag(J), rtol=0.05)
    np.testing.assert_allclose(r.vehicle.J, np.diag(r.inertia["J_diag"]))


def _climbing(log, v_z=-5.0):
    """The flight shifted into a steady climb (same thrust): never slow enough to hover."""
    v = np.array(log.v_W)
    v[:, 2] += v_z
    return MeasurementLog(log.t, log.acc_B, log.gyro_B, log.omega, log.p_W, v, log.q_WB, meta=dict(log.meta),
                          actuators=log.actuators)


def test_no_hover_is_an_error(pwm):
    log, _ = pwm
    climb = _climbing(log)
    with pytest.raises(LogError, match="no hover segment"):
        identify(climb, LARGE, actuator=ActuatorModel(kind="pwm"))


def test_reversed_commands_give_a_non_monotonic_curve(pwm):
    log, _ = pwm
    acts = {k: np.array(v) for k, v in log.actuators.items()}
    acts["pwm"] = 3000.0 - acts["pwm"]  # thrust falls as the command rises
    rev = MeasurementLog(log.t, log.acc_B, log.gyro_B, None, log.p_W, log.v_W, log.q_WB, meta=dict(log.meta),
                         actuators=acts)
    with pytest.raises(LogError, match="not monotonic|no thrust at full command"):
        identify(rev, LARGE, actuator=ActuatorModel(kind="pwm"))


# ---------------------------------------------------------------------------------------------
# declared conventions


def _hover_log(n=600, dt=0.01, seed=1):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    yaw = 0.3 + 0.2 * np.sin(t)
    q = np.stack([np.cos(yaw / 2), 0 * t + 0.02, 0 * t - 0.01, np.sin(yaw / 2)], axis=1)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    from aerowrench.rotations import quat_to_rotmat

    R = quat_to_rotmat(q)
    acc = np.einsum("nji,j->ni", R, [0, 0, -G]) + rng.normal(0, 0.05, (n, 3))
    om = np.full((n, 4), 600.0) + rng.normal(0, 2, (n, 4))
    v = rng.normal(0, 0.05, (n, 3))
    return MeasurementLog(t, acc, rng.normal(0, 0.01, (n, 3)), om, v.cumsum(0) * dt, v, q,
                          meta={"source": "hover"})


@pytest.mark.parametrize("ext", ["csv", "parquet"])
def test_enu_flu_xyzw_log_reads_as_ned_frd(tmp_path, ext):
    log = _hover_log()
    df = to_frame_declared(log, "enu-flu", "xyzw")
    p = tmp_path / f"enu.{ext}"
    if ext == "csv":
        p.write_text("# aerowrench: frame=enu-flu quat=xyzw\n" + df.to_csv(index=False))
    else:
        table = pa.Table.from_pandas(df, preserve_index=False)
        table = table.replace_schema_metadata({b"aerowrench.frame": b"enu-flu",
                                               b"aerowrench.quat_order": b"xyzw"})
        pq.write_table(table, p)
    back = read_table(p)
    for f in ("acc_B", "gyro_B", "p_W", "v_W", "omega"):
        np.testing.assert_allclose(getattr(back, f), getattr(log, f), atol=1e-12, err_msg=f)
    s = np.sign(np.sum(back.q_WB * log.q_WB, axis=1))[:, None]
    np.testing.assert_allclose(back.q_WB * s, log.q_WB, atol=1e-12)
    assert back.meta["declared_frame"] == "enu-flu (file)"


def test_undeclared_z_up_log_is_refused_and_the_cli_declares_it(tmp_path):
    log = _hover_log()
    p = tmp_path / "zup.csv"
    to_frame_declared(log, "enu-flu").to_csv(p, index=False)
    with pytest.raises(LogError, match="contradicts its declared frame ned-frd.*--frame"):
        read_table(p)
    assert np.allclose(read_table(p, frame="enu-flu").acc_B, log.acc_B)
    # a file and an argument that disagree
    p2 = tmp_path / "decl.csv"
    p2.write_text("# aerowrench: frame=enu-flu\n" + to_frame_declared(log, "enu-flu").to_csv(index=False))
    with pytest.raises(LogError, match="declares frame enu-flu but ned-frd was given"):
        read_table(p2, frame="ned-frd")
    # named quaternion columns with a w-last declaration are ambiguous
    with pytest.raises(LogError, match="named by component"):
        read_table(p, frame="enu-flu", quat_order="xyzw")
    out = tmp_path / "est"
    r = subprocess.run(RUN + ["estimate", str(p), "--vehicle", "large", "--out", str(out), "--no-figures"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.startswith("aerowrench: error:") and "contradicts" in r.stderr
    assert not out.exists()


def test_no_accelerometer_log_without_acc_wrong_frame_refused(tmp_path):
    log, _ = pwm_flight(dt=0.02, acc=False, battery=False)
    df = to_frame_declared(log, "enu-flu").drop(columns=[f"meas_acc_B_{c}" for c in "xyz"])
    p = tmp_path / "noacc_zup.csv"
    df.to_csv(p, index=False)
    with pytest.raises(LogError, match="without an accelerometer.*contradicts|contradicts.*without an acc"):
        read_table(p)
    assert read_table(p, frame="enu-flu").meta["has_accelerometer"] is False


# ---------------------------------------------------------------------------------------------
# logs without an accelerometer; CLI identify -> estimate from CSV


def test_identify_drops_rows_with_nan_cells_and_says_so(tmp_path):
    """A CSV whose accelerometer has 20 empty cells: identify leaves those rows out of its fits (the
    default ``drop``) and says how many, the thrust coefficient the same as the clean log's to
    0.1 %; ``raise`` refuses the log, naming the column."""
    log, _ = pwm_flight(dt=0.02, battery=False)
    df = log.to_frame()
    p_clean, p_nan = tmp_path / "clean.csv", tmp_path / "nan.csv"
    df.to_csv(p_clean, index=False)
    df.loc[100:119, "meas_acc_B_x"] = np.nan
    df.to_csv(p_nan, index=False)
    clean = identify_log(p_clean, tmp_path / "a.toml", vehicle="large", figures=False)
    out = identify_log(p_nan, tmp_path / "b.toml", vehicle="large", figures=False)
    assert any(w.startswith(f"dropped 20 of {len(df)} rows") and "meas_acc_B_x" in w for w in out.warnings)
    assert out.result.vehicle.k_f == pytest.approx(clean.result.vehicle.k_f, rel=1e-3)
    with pytest.raises(LogError, match="meas_acc_B_x: 20 row"):
        identify_log(p_nan, tmp_path / "c.toml", vehicle="large", figures=False, nan_policy="raise")


def test_motor_command_log_without_accelerometer_runs_momentum(tmp_path, pwm_result):
    """50 Hz state estimate + motor commands only: identify (from the velocity), then estimate."""
    log, truth = pwm_flight(dt=0.02, acc=False, battery=False)
    df = log.to_frame().drop(columns=[f"meas_acc_B_{c}" for c in "xyz"])
    x = (df[[f"meas_pwm_{i}" for i in range(4)]].to_numpy() - 1000.0) / 1000.0
    df = df.drop(columns=[f"meas_pwm_{i}" for i in range(4)])
    for i in range(4):
        df[f"meas_motor_cmd_{i}"] = x[:, i]
    p = tmp_path / "noacc.parquet"
    write_table(df, p)
    veh = tmp_path / "v.toml"
    out = identify_log(p, veh, vehicle="large", figures=False)
    assert out.result.specific_force_source.startswith("velocity derivative")
    assert "velocity derivative" in veh.read_text()
    b = read_vehicle_bundle(veh)
    # measured: lag and curve exact to the 5 ms grid and 1e-9 (the velocity's smoothing is modelled)
    assert b.actuator.kind == "motor_cmd" and b.actuator.tau_motor == pytest.approx(truth["tau"], abs=1e-9)
    xs = np.linspace(0.3, 0.65, 20)
    np.testing.assert_allclose(relative_thrust(xs, b.actuator.curve), relative_thrust(xs, CURVE), rtol=1e-6)
    res = estimate_log(p, vehicle=str(veh), figures=False)
    assert res.metrics["estimator"] == "momentum"
    assert any("no accelerometer: estimator momentum" in w for w in res.warnings)
    # measured: steady-flight force 3.5e-5 of the weight with the identified curve (a noise-free flight)
    assert res.metrics["steady_flight_max_force_frac_weight"] < 1e-3
    assert res.metrics["contact_fraction"] == 0.0
    from aerowrench.observer import ObserverConfig

    with pytest.raises(LogError, match="no accelerometer.*acceleration estimator needs"):
        estimate_log(p, vehicle=str(veh), figures=False, observer=ObserverConfig(estimator="acceleration",
                                                                                  noise="log"))


def test_cli_identify_bad_input_writes_nothing(tmp_path, pwm):
    log, _ = pwm
    p = tmp_path / "climb.csv"
    write_table(_climbing(log), p)
    out = tmp_path / "v.toml"
    r = subprocess.run(RUN + ["identify", str(p), "--vehicle", "large", "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.startswith("aerowrench: error:") and "no hover segment" in r.stderr
    # PWM commands reversed: the curve would fall with the command (in process: the same LogError the
    # command line prints with status 2)
    df = log.to_frame()
    for i in range(4):
        df[f"meas_pwm_{i}"] = 3000.0 - df[f"meas_pwm_{i}"]
    p2 = tmp_path / "rev.csv"
    df.to_csv(p2, index=False)
    with pytest.raises(LogError, match="thrust curve"):
        identify_log(p2, out, vehicle="large")
    # CSV without a vehicle: the geometry is needed
    with pytest.raises(LogError, match="--vehicle"):
        identify_log(p2, out)
    assert sorted(f.name for f in tmp_path.iterdir()) == ["climb.csv", "rev.csv"]


def test_vehicle_file_actuator_and_aero_round_trip(tmp_path, pwm_result):
    r = pwm_result
    p = write_vehicle_file(r.vehicle, tmp_path / "v.toml", r, aero={
        "rho": 1.225, "d_xy": 1e-4, "d_z": 0.0, "cd_area": 0.02, "k_inflow": 0.0, "eta": 1.0, "p_idle": 0.0})
    b = read_vehicle_bundle(p)
    assert b.vehicle == r.vehicle and b.actuator == r.actuator
    am = b.aero_model()
    assert am.d_xy == 1e-4 and am.cd_area == 0.02 and am.k_f == r.vehicle.k_f
    assert b.identification["thrust_curve"]["input"] == "pwm"


def test_the_models_stated_residual_widens_the_contact_test(tmp_path, pwm_result):
    """``[aero] residual_force_N`` (what identify states: per axis the RMS over speed bins of the fit's
    median residuals) is added to the contact test's variance: a remainder of 3 of those sigmas on
    z no longer trips it; a bad value is a named error."""
    from aerowrench.observer import Observer, ObserverConfig
    from aerowrench.sensors import REALISTIC

    r = pwm_result
    aero = {"rho": 1.225, "d_xy": 1e-4, "d_z": 0.0, "cd_area": 0.02, "k_inflow": 0.0, "eta": 1.0,
            "p_idle": 0.0}
    cfg = ObserverConfig(wind={"model": "file", "method": "force"})
    obs = {}
    for name, extra in (("bare", {}), ("stated", {"residual_force_N": [0.05, 0.05, 0.3]})):
        b = read_vehicle_bundle(write_vehicle_file(r.vehicle, tmp_path / f"{name}.toml", r,
                                                   aero={**aero, **extra}))
        obs[name] = Observer(cfg, b.vehicle, dt=0.01, sensors=REALISTIC, aero_model=b.aero_model())
    d0, d1 = obs["bare"]._det.var0, obs["stated"]._det.var0
    np.testing.assert_allclose(d1 - d0, [0.05**2, 0.05**2, 0.3**2, 0, 0, 0], rtol=1e-12)
    assert obs["stated"].describe()["model_residual_force_N"] == [0.05, 0.05, 0.3]
    # a 0.9 N vertical remainder: far past the bare test's threshold, within the stated model error's
    stat = {k: float(0.9**2 / (o._det.var0[2])) for k, o in obs.items()}
    assert stat["bare"] > obs["bare"].chi2_threshold > stat["stated"]
    # the observer file's own figure wins over the model's
    given = Observer(ObserverConfig(wind={"model": "file", "method": "force", "model_residual_force": 0.1}),
                     r.vehicle, dt=0.01, sensors=REALISTIC, aero_model=obs["stated"].wind_estimator.model)
    np.testing.assert_allclose(given._det.var0[:3] - d0[:3], 0.01, rtol=1e-12)
    for bad in ("x", [0.1, -1.0, 0.1], [0.1, 0.1]):
        p = write_vehicle_file(r.vehicle, tmp_path / "bad.toml", r, aero={**aero, "residual_force_N": bad})
        with pytest.raises(ParameterError, match="residual_force_N"):
            read_vehicle_bundle(p).aero_model()


def test_estimate_reads_the_aero_table_as_the_wind_model(tmp_path, pwm, pwm_result):
    from aerowrench.io.offline import LOG_DEFAULTS

    log, _ = pwm
    r = pwm_result
    v = write_vehicle_file(r.vehicle, tmp_path / "v.toml", r, aero={
        "rho": 1.225, "d_xy": 1e-4, "d_z": 0.0, "cd_area": 0.02, "k_inflow": 0.0, "eta": 1.0, "p_idle": 0.0})
    p = write_table(log, tmp_path / "f.csv")
    res = estimate_log(p, vehicle=str(v), figures=False,
                       observer=LOG_DEFAULTS.updated(wind={"model": str(v), "method": "force"}))
    assert "est_wind_W_x" in res.log and res.metrics["wind_median_speed_m_s"] is not None
    bare = write_vehicle_file(r.vehicle, tmp_path / "bare.toml", actuator=r.actuator)
    with pytest.raises(ParameterError, match="no \\[aero\\] table"):
        estimate_log(p, vehicle=str(bare), figures=False,
                     observer=LOG_DEFAULTS.updated(wind={"model": str(bare)}))


def test_px4_sample_identify_then_estimate_with_the_new_actuator_model(sample_path, px4_ident, tmp_path):
    """The vehicle file's [actuator] table (PX4's thrust-linear actuator_motors, CT trims, the
    identified motor lag) gives the sample's figures of the log's own vehicle."""
    v = write_vehicle_file(px4_ident.vehicle, tmp_path / "px4.toml", px4_ident)
    b = read_vehicle_bundle(v)
    assert b.actuator.kind == "motor_cmd" and b.actuator.curve == (0.0, 1.0, 0.0)
    # measured: tau 15 ms (95 % interval 10-20 ms)
    assert 0.005 <= b.actuator.tau_motor <= 0.03 and px4_ident.motor_lag["identified"]
    res = estimate_log(sample_path, vehicle=str(v), figures=False)
    m = res.metrics
    # measured: steady-flight force 1.2 % of the weight, 97.8 % agreement with PX4's landed flag
    assert m["steady_flight_max_force_frac_weight"] < 0.05
    assert m["px4_agreement"] >= 0.95
