"""PX4 ULog reader on the real SITL sample log (tests/io)."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
import pyulog
from ulog_edit_helpers import drop_topics, ulog_messages

from aerowrench.errors import LogError, ParameterError
from aerowrench.io import MASS_NORMALISED_TAG, read_ulog, vehicle_from_px4_params
from aerowrench.io.ulog import hold_previous, interp_linear, scan_ulog, slerp
from aerowrench.rotations import quat_to_rotmat


@pytest.fixture(scope="module")
def raw(sample_bytes):
    """The sample parsed by pyulog directly: {topic: data dict} of instance 0."""
    u = pyulog.ULog(io.BytesIO(sample_bytes))
    return {d.name: d.data for d in u.data_list if d.multi_id == 0}, u


def _index_on_clock(log, raw_ts, t0):
    """Indices into the log of source samples whose timestamp is an IMU timestamp."""
    us = np.round(log.t * 1e6).astype(np.int64) + t0
    rel = raw_ts.astype(np.int64)
    k = np.searchsorted(us, rel)
    ok = (k < len(us)) & (us[np.clip(k, 0, len(us) - 1)] == rel)
    return np.flatnonzero(ok), k[ok]


def test_reads_sample(sample):
    log, info = sample
    assert log.n_rotors == 4
    assert 30.5 < log.duration < 31.5
    assert log.meta["format"] == "ulog"
    assert log.meta["rotor_source"] == "actuator_motors"
    assert log.meta["omega_units"] == "normalised"
    assert log.meta["mass_normalised"] is True
    assert log.meta["file_scan"] == "complete"
    assert set(log.meta["runnable_estimators"]) == {"momentum", "acceleration", "hybrid"}
    assert info["vehicle"] is not None and MASS_NORMALISED_TAG in info["vehicle"].name
    m = log.measurement(100)
    assert m.omega.shape == (4,) and m.power.shape == (4,)
    assert sum(1 for _ in log.iter_measurements()) == len(log)
    rates = log.meta["topic_rates_hz"]
    assert rates["sensor_combined"] == pytest.approx(250, rel=0.01)
    assert rates["actuator_motors"] == pytest.approx(10, rel=0.05)
    assert rates["esc_status"] == pytest.approx(4, rel=0.05)


def test_time_base_is_the_imu(sample, raw):
    log, _ = sample
    d, _ = raw
    ts = d["sensor_combined"]["timestamp"].astype(np.int64)
    t0 = log.meta["t0_us"]
    assert t0 == ts[0]
    # every log sample is an IMU sample, in order, with t = (timestamp - first IMU)/1e6
    a = log.meta["trimmed"]["dropped_start"]
    expect = (ts[a:a + len(log)] - ts[0]) * 1e-6
    np.testing.assert_array_equal(log.t, expect)
    assert np.all(np.diff(log.t) > 0)
    assert np.allclose(np.diff(log.t), 0.004)
    assert log.t[0] >= 0.0


def test_quaternions_are_unit(sample):
    log, _ = sample
    assert np.max(np.abs(np.linalg.norm(log.q_WB, axis=1) - 1.0)) < 1e-12


def test_gravity_on_the_ground(sample):
    log, _ = sample
    ground = log.t < 15.0
    mean = log.acc_B[ground].mean(axis=0)
    np.testing.assert_allclose(mean, [0.0, 0.0, -9.81], atol=0.1)
    # body -> world: the specific force at rest points up in NED (-g along z_W)
    f_W = np.einsum("nij,nj->ni", quat_to_rotmat(log.q_WB[ground]), log.acc_B[ground])
    np.testing.assert_allclose(f_W.mean(axis=0), [0.0, 0.0, -9.81], atol=0.1)


def test_landed_series(sample):
    log, info = sample
    landed = log.series["px4_landed"]
    assert np.all(landed[log.t < 16.5] == 1)
    assert np.all(landed[(log.t > 17.0) & (log.t < 27.0)] == 0)
    assert np.all(landed[log.t > 28.2] == 1)
    tr = info["landed_transitions"]
    assert [s for _, s in tr] == [False, True]
    assert tr[0][0] == pytest.approx(16.73, abs=0.05)
    assert tr[1][0] == pytest.approx(28.12, abs=0.05)
    for k in ("px4_hover_thrust", "px4_hover_thrust_valid", "px4_thrust_sp_z", "px4_armed",
              "px4_esc_omega_0", "px4_ground_contact"):
        assert k in log.series and log.series[k].shape == (len(log),)


def test_resampling_keeps_source_values(sample, raw):
    log, _ = sample
    d, _ = raw
    t0 = log.meta["t0_us"]
    # slerp: attitude samples that fall on IMU times are reproduced (normalised)
    att = d["vehicle_attitude"]
    src_i, k = _index_on_clock(log, att["timestamp_sample"], t0)
    assert len(src_i) > 500
    q = np.stack([att[f"q[{j}]"][src_i] for j in range(4)], axis=1).astype(float)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    sign = np.sign(np.sum(q * log.q_WB[k], axis=1))[:, None]
    np.testing.assert_allclose(log.q_WB[k], sign * q, atol=1e-12, rtol=0)
    # linear: local position and velocity
    lp = d["vehicle_local_position"]
    src_i, k = _index_on_clock(log, lp["timestamp_sample"], t0)
    assert len(src_i) > 250
    np.testing.assert_array_equal(log.p_W[k, 2], lp["z"][src_i].astype(float))
    np.testing.assert_array_equal(log.v_W[k, 0], lp["vx"][src_i].astype(float))
    # linear on the relative thrust: omega² = actuator_motors.control (equal CTs)
    am = d["actuator_motors"]
    src_i, k = _index_on_clock(log, am["timestamp_sample"], t0)
    assert len(src_i) > 250
    u = np.clip(am["control[2]"][src_i].astype(float), 0, 1)
    np.testing.assert_allclose(log.omega[k, 2] ** 2, u, atol=1e-15, rtol=1e-12)
    # zero-order hold: ESC rpm and landed flags equal the latest sample at or before t
    esc = d["esc_status"]
    te = esc["timestamp"].astype(np.int64) - t0
    us = np.round(log.t * 1e6)
    j = np.searchsorted(te, us, side="right") - 1
    rpm = esc["esc[1].esc_rpm"].astype(float)[j]
    np.testing.assert_array_equal(log.series["px4_esc_omega_1"],
                                  np.abs(rpm) * (2 * math.pi / 60))
    ld = d["vehicle_land_detected"]
    tl = ld["timestamp"].astype(np.int64) - t0
    j = np.searchsorted(tl, us, side="right") - 1
    assert np.all(j >= 0)
    np.testing.assert_array_equal(log.series["px4_landed"], ld["landed"][j].astype(float))


def test_resampling_primitives():
    ts = np.array([0.0, 1.0, 3.0])
    y = np.array([[0.0, 10.0], [2.0, 20.0], [6.0, 0.0]])
    np.testing.assert_array_equal(interp_linear(ts, y, ts), y)
    np.testing.assert_allclose(interp_linear(ts, y, [0.5, 2.0]), [[1.0, 15.0], [4.0, 10.0]])
    z = hold_previous(ts, y[:, 0], [-1.0, 0.0, 0.99, 1.0, 2.9, 5.0])
    np.testing.assert_array_equal(z[1:], [0.0, 0.0, 2.0, 2.0, 6.0])
    assert np.isnan(z[0])
    # slerp about z from 0 to 90 deg: the midpoint is 45 deg; -q is the same rotation
    a = math.radians(90.0)
    q0 = [1.0, 0.0, 0.0, 0.0]
    q1 = [-math.cos(a / 2), 0.0, 0.0, -math.sin(a / 2)]
    q = slerp([0.0, 1.0], [q0, q1], [0.0, 0.5, 1.0])
    np.testing.assert_allclose(q[1], [math.cos(a / 4), 0, 0, math.sin(a / 4)], atol=1e-15)
    np.testing.assert_allclose(q[2], -np.array(q1), atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)


def test_rotor_sources_agree(sample_path, sample):
    log, _ = sample
    lo, _ = read_ulog(sample_path, rotor_source="actuator_outputs")
    assert lo.meta["rotor_source"] == "actuator_outputs"
    m = (log.t > 19) & (log.t < 25)
    # PWM is quantised to 1 µs = 0.001 of the range
    assert np.max(np.abs(lo.omega[m] ** 2 - log.omega[m] ** 2)) < 2e-3
    le, info = read_ulog(sample_path, rotor_source="esc")
    assert le.meta["omega_units"] == "rad/s" and info["vehicle"] is None
    # PX4 SITL synthesises esc_rpm = 6000 rpm per unit relative thrust
    ratio = le.omega[m] / (2 * math.pi / 60) / 6000.0 / (log.omega[m] ** 2)
    assert np.median(ratio) == pytest.approx(1.0, abs=0.01)


def test_truncated_file_raises(sample_bytes, tmp_path):
    p = tmp_path / "trunc.ulg"
    p.write_bytes(sample_bytes[: int(0.6 * len(sample_bytes))])
    with pytest.raises(LogError, match="truncated"):
        read_ulog(p)
    log, _ = read_ulog(p, allow_truncated=True)
    assert log.t[-1] < 0.7 * 31.1 and any("truncated" in w for w in log.meta["warnings"])


def test_definitions_only_or_tiny_file_raises(sample_bytes, tmp_path):
    data_offset = scan_ulog(sample_bytes)["data_offset"]
    p = tmp_path / "defs.ulg"
    p.write_bytes(sample_bytes[:data_offset])
    with pytest.raises(LogError, match="no data"):
        read_ulog(p)
    p.write_bytes(sample_bytes[:10])
    with pytest.raises(LogError, match="not a ULog"):
        read_ulog(p)
    p.write_bytes(b"")
    with pytest.raises(LogError, match="empty"):
        read_ulog(p)
    with pytest.raises(LogError, match="no such file"):
        read_ulog(tmp_path / "missing.ulg")


def _first_param_offset(data: bytes) -> int:
    return next(pos for pos, t, _ in ulog_messages(data) if t == "P")


@pytest.mark.parametrize("seed", range(8))
def test_corrupt_definitions_raise(sample_bytes, tmp_path, seed):
    """32 random bytes overwritten in the header / format / info section."""
    rng = np.random.default_rng(seed)
    data = bytearray(sample_bytes)
    start = int(rng.integers(16, _first_param_offset(sample_bytes) - 32))
    data[start:start + 32] = rng.integers(0, 256, 32, dtype=np.uint8).tobytes()
    p = tmp_path / "corrupt.ulg"
    p.write_bytes(bytes(data))
    with pytest.raises(LogError, match="corrupt|truncated"):
        read_ulog(p)


def test_corrupt_magic_raises(sample_bytes, tmp_path):
    p = tmp_path / "magic.ulg"
    p.write_bytes(b"XXXX" + sample_bytes[4:])
    with pytest.raises(LogError, match="not a ULog"):
        read_ulog(p)


def test_missing_local_position(sample_bytes, tmp_path):
    p = tmp_path / "nolpos.ulg"
    p.write_bytes(drop_topics(sample_bytes, {"vehicle_local_position"}))
    with pytest.raises(LogError, match="vehicle_local_position") as e:
        read_ulog(p)
    assert "momentum" in str(e.value) and "acceleration and hybrid" in str(e.value)
    assert e.value.runnable == ("acceleration", "hybrid")
    log, _ = read_ulog(p, allow_missing_position=True)
    assert np.all(np.isnan(log.v_W)) and log.meta["runnable_estimators"] == ["acceleration",
                                                                              "hybrid"]


def test_missing_rotor_topics(sample_bytes, tmp_path):
    p = tmp_path / "norotors.ulg"
    p.write_bytes(drop_topics(sample_bytes, {"esc_status", "actuator_motors",
                                             "actuator_outputs"}))
    with pytest.raises(LogError, match="no estimator can run") as e:
        read_ulog(p, allow_missing_position=True)
    assert "actuator_motors" in str(e.value) and e.value.runnable == ()
    p.write_bytes(drop_topics(sample_bytes, {"actuator_motors"}))
    log, _ = read_ulog(p)  # falls back to actuator_outputs
    assert log.meta["rotor_source"] == "actuator_outputs"


def test_missing_imu(sample_bytes, tmp_path):
    p = tmp_path / "noimu.ulg"
    p.write_bytes(drop_topics(sample_bytes, {"sensor_combined"}))
    with pytest.raises(LogError, match="sensor_combined"):
        read_ulog(p)


def test_read_whole_sample(sample_path):
    """The whole file is read onto the IMU clock (250 Hz), trimmed to the span every input covers.

    Functional only: the reading time is measured by ``python benchmarks/bench_logs.py`` (row "read").
    """
    log, _ = read_ulog(sample_path)
    assert len(log) == 7751
    assert log.t[0] == pytest.approx(0.08, abs=1e-9) and log.t[-1] == pytest.approx(31.08, abs=1e-9)
    np.testing.assert_allclose(np.diff(log.t), 0.004, atol=1e-6)
    for name in ("acc_B", "gyro_B", "p_W", "q_WB", "omega"):
        assert np.all(np.isfinite(getattr(log, name))), name


def test_vehicle_from_px4_params(sample):
    _, info = sample
    params = info["params"]
    v = info["vehicle"]
    assert v.rotor_spin == (1, 1, -1, -1)
    assert v.rotor_positions[0] == pytest.approx((0.1515, 0.245, 0.0))
    assert v.mass == 1.0 and v.omega_max == 1.0
    assert v.k_f == pytest.approx(9.81 / (4 * info["hover_thrust_px4"]))
    # PX4's effectiveness matrix (ActuatorEffectivenessRotors): moment = CT·(r × a) - CT·KM·a,
    # a = (0, 0, -1); ours (k_f·(-y, x), s·k_m) is the same up to the thrust scale
    n = 4
    eff = np.zeros((3, n))
    for i in range(n):
        r = np.array([params[f"CA_ROTOR{i}_P{c}"] for c in "XYZ"])
        ct, km = params[f"CA_ROTOR{i}_CT"], params[f"CA_ROTOR{i}_KM"]
        a = np.array([0.0, 0.0, -1.0])
        eff[:, i] = ct * np.cross(r, a) - ct * km * a
    np.testing.assert_allclose(v.allocation_matrix[1:] / v.k_f, eff / params["CA_ROTOR0_CT"],
                               rtol=1e-6)
    heavy = vehicle_from_px4_params(params, mass=1.5, hover_thrust=0.49)
    assert heavy.mass == 1.5 and heavy.k_f == pytest.approx(1.5 * 9.81 / (4 * 0.49))
    assert MASS_NORMALISED_TAG not in heavy.name
    tilted = dict(params, CA_ROTOR0_AX=0.5)
    with pytest.raises(ParameterError, match="CA_ROTOR0_AX"):
        vehicle_from_px4_params(tilted)
    with pytest.raises(ParameterError, match="CA_ROTOR_COUNT"):
        vehicle_from_px4_params({})
