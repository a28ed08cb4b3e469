"""Live MAVLink source and ULog replay: loopback only (127.0.0.1), every loop bounded in time."""

from __future__ import annotations

import argparse
import math
import socket
import threading
import time

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("pymavlink")

from aerowrench.errors import AerowrenchError, LogError, ParameterError  # noqa: E402
from aerowrench.io.mavlink import (  # noqa: E402
    ActuatorModel,
    MeasurementAssembler,
    _dialect,
    connect,
    decode_param_value,
    replay,
    ulog_to_mavlink,
)

M = _dialect()
_TX = M.MAVLink(None, srcSystem=1, srcComponent=1)
_RX = M.MAVLink(None)


def _wire(msg):
    """A message as the receiver sees it: packed by system 1 and decoded."""
    out = _RX.parse_char(msg.pack(_TX))
    assert out is not None
    return out


def imu(t_us, acc=(0.0, 0.0, -9.81), gyro=(0.0, 0.0, 0.0)):
    return _wire(M.MAVLink_highres_imu_message(t_us, *acc, *gyro, 0, 0, 0, 0, 0, 0, 0, 0b111111, 0))


def att(t_ms, q=(1.0, 0.0, 0.0, 0.0)):
    return _wire(M.MAVLink_attitude_quaternion_message(t_ms, *q, 0, 0, 0, [0, 0, 0, 0]))


def pos(t_ms, p=(0.0, 0.0, -1.0), v=(0.0, 0.0, 0.0)):
    return _wire(M.MAVLink_local_position_ned_message(t_ms, *p, *v))


def act(t_us, pwm=(1500.0,) * 4):
    outs = list(pwm) + [0.0] * (32 - len(pwm))
    return _wire(M.MAVLink_actuator_output_status_message(t_us, len(pwm), outs))


MODEL4 = ActuatorModel((0, 1, 2, 3), (1000.0,) * 4, (2000.0,) * 4)


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


# ----------------------------------------------------------------------
# the offline chain


def _offline(path, vehicle, config):
    """``estimate_log`` with the given observer configuration: its ``.log`` frame."""
    from aerowrench.io.offline import estimate_log

    df = estimate_log(path, vehicle=vehicle, observer=config, out_dir=None, figures=False).log
    # a record already holds est_*/det_* columns: the re-estimated ones come last
    return df.loc[:, ~df.columns.duplicated(keep="last")]


def _assert_same_estimates(live: pd.DataFrame, off: pd.DataFrame, atol=1e-9):
    assert len(off) == len(live)
    np.testing.assert_array_equal(off["t"].to_numpy(), live["t"].to_numpy())
    est_cols = [c for c in live.columns if c.startswith(("est_", "det_"))]
    assert {f"est_f_ext_W_{c}" for c in "xyz"} | {f"est_m_ext_B_{c}" for c in "xyz"} <= set(est_cols)
    assert any(c.endswith("_flag") for c in est_cols)
    for c in est_cols:
        a, b = live[c].to_numpy(), off[c].to_numpy()
        if c.endswith("_flag"):
            np.testing.assert_array_equal(a.astype(bool), b.astype(bool), err_msg=c)
        else:
            np.testing.assert_allclose(a.astype(float), b.astype(float), rtol=0, atol=atol,
                                       equal_nan=True, err_msg=c)


# ----------------------------------------------------------------------
# 1. replay on loopback -> run_live -> offline re-estimate


@pytest.fixture(scope="module")
def px4_vehicle(sample):
    return sample[1]["vehicle"]


@pytest.fixture(scope="module")
def live_run(sample_path, px4_vehicle, tmp_path_factory):
    """The sample log replayed at 10× real time (2 500 IMU samples/s), estimated live with the default
    configuration (the log defaults, noise from the first 2 s of the stream: the observer is built
    while the stream goes on)."""
    from aerowrench.io.live import run_live

    out = tmp_path_factory.mktemp("live") / "live.csv"
    stream = ulog_to_mavlink(sample_path)
    port = _free_udp_port()
    conn = connect(f"udpin:127.0.0.1:{port}")
    tx = connect(f"udpout:127.0.0.1:{port}")  # the "vehicle": it also receives the estimates
    sender = threading.Thread(target=replay, args=(stream, f"udpout:127.0.0.1:{port}"),
                              kwargs={"speed": 10.0, "connection": tx}, daemon=True)
    t0 = time.monotonic()
    replies = []
    try:
        sender.start()
        summary = run_live(f"udpin:127.0.0.1:{port}", px4_vehicle, connection=conn, record=out,
                           view=False, idle_timeout=1.5, duration=25.0)
        sender.join(timeout=5.0)
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            m = tx.recv_msg()
            if m is None:
                if not tx.select(0.1):
                    break
                continue
            if m.get_type() in ("DEBUG_VECT", "NAMED_VALUE_FLOAT"):
                replies.append(m)
    finally:
        conn.close()
        tx.close()
    return {"summary": summary, "path": out, "stream": stream, "wall": time.monotonic() - t0,
            "replies": replies}


def test_live_publishes_estimates(live_run):
    """What reaches the vehicle: AW_F / AW_M (DEBUG_VECT) and AW_CONT / AW_VALID (NAMED_VALUE_FLOAT)."""
    live = pd.read_csv(live_run["path"]).set_index("live_time_usec")
    rep = live_run["replies"]
    names = {m.name for m in rep}
    assert {"AW_F", "AW_M", "AW_CONT", "AW_VALID"} <= names and "AW_WIND" not in names
    n_f = 0
    for m in rep:
        if m.get_type() == "DEBUG_VECT" and m.name in ("AW_F", "AW_M"):
            base = "est_f_ext_W" if m.name == "AW_F" else "est_m_ext_B"
            row = live.loc[m.time_usec]
            np.testing.assert_allclose([m.x, m.y, m.z], [row[f"{base}_{c}"] for c in "xyz"], rtol=1e-6,
                                       atol=1e-6)
            n_f += m.name == "AW_F"
        elif m.name == "AW_VALID":
            assert m.value == 1.0
    assert n_f > 500  # not all: the sender reads them only at the end (its socket buffer overflows)


def test_live_replay_matches_offline_exactly(live_run, px4_vehicle):
    from aerowrench.observer import ObserverConfig

    s = live_run["summary"]
    assert live_run["wall"] < 30.0
    assert s.reason.startswith("idle"), s.reason
    n_imu = live_run["stream"].counts["HIGHRES_IMU"]
    # nothing dropped on loopback; the first 20 IMU samples precede the other streams
    assert s.estimated == s.samples >= n_imu - 25, s.lines()
    assert s.dropped == 0 and s.reboots == 0 and s.resets == 0 and s.mav_loss == 0
    assert s.published == 4 * s.estimated and math.isfinite(s.latency_median_s)
    assert s.noise["source"].startswith("first 2.00 s")
    path = live_run["path"]
    live = pd.read_csv(path)
    assert len(live) == s.estimated
    # the record's companion files give the vehicle and the observer configuration it ran with
    veh_file, obs_file = path.with_suffix(".vehicle.toml"), path.with_suffix(".observer.toml")
    assert s.files == {"record": path, "vehicle": veh_file, "observer": obs_file}
    cfg = ObserverConfig.load(obs_file)
    assert cfg.noise is not None and cfg.dt == pytest.approx(0.004)
    _assert_same_estimates(live, _offline(path, veh_file, cfg))
    _assert_same_estimates(live, _offline(path, px4_vehicle, cfg))
    assert 0.2 < live["det_chi2_flag"].mean() < 0.9  # on the ground, then flying: the flags move


def test_live_record_is_a_log(live_run):
    from aerowrench.io import read_log

    log, _ = read_log(live_run["path"])
    assert len(log) == live_run["summary"].estimated
    assert log.n_rotors == 4
    assert np.all(np.diff(log.t) > 0)
    for k in ("live_time_usec", "live_ok", "live_latency_s", "est_f_ext_W_x"):
        assert k in log.series
    assert np.all(log.series["live_ok"].astype(bool))
    # no latency for the samples that waited for the observer (noise from the first 2 s)
    ok = np.isfinite(log.series["live_latency_s"])
    k = int(np.argmax(ok))
    assert log.t[k] >= 2.0 and ok[k:].all()


def test_live_close_to_offline_ulog(live_run, sample_path, px4_vehicle, sample):
    """Live (causal, latest-sample hold) against the offline reader (interpolated) on the same ULog."""
    log, _ = sample
    live = pd.read_csv(live_run["path"])
    from aerowrench.observer import ObserverConfig

    cfg = ObserverConfig.load(live_run["path"].with_suffix(".observer.toml"))
    off = _offline(sample_path, px4_vehicle, cfg)
    us_off = np.round(off["t"].to_numpy() * 1e6).astype(np.int64) + log.meta["t0_us"]
    us_live = live["live_time_usec"].to_numpy().astype(np.int64) + live_run["stream"].origin_us
    _, il, io_ = np.intersect1d(us_live, us_off, return_indices=True)
    assert len(il) > 0.95 * len(live)
    cols = [f"est_f_ext_W_{c}" for c in "xyz"]
    df = np.linalg.norm(live[cols].to_numpy()[il] - off[cols].to_numpy()[io_], axis=1)
    W = px4_vehicle.mass * px4_vehicle.g
    # measured on the sample: median 0.20 %, p99 2.7 %, max 4.0 % of the weight (the offline reader
    # interpolates the 10 Hz motor commands and 20 Hz attitude, looking ahead; live holds the latest)
    assert np.median(df) < 0.005 * W
    assert np.percentile(df, 99) < 0.05 * W
    dm = np.linalg.norm(live[[f"est_m_ext_B_{c}" for c in "xyz"]].to_numpy()[il]
                        - off[[f"est_m_ext_B_{c}" for c in "xyz"]].to_numpy()[io_], axis=1)
    assert np.median(dm) < 0.001 * W  # measured 0.02 % of the weight (N·m per m)
    flags = [c for c in live.columns if c.endswith("_flag")]
    for c in flags:
        agree = np.mean(live[c].to_numpy()[il].astype(bool) == off[c].to_numpy()[io_].astype(bool))
        assert agree > 0.98, (c, agree)  # measured: chi2 99.7 %, seed 100 %


# ----------------------------------------------------------------------
# 2. the assembler


def _ready(asm, t_ms=100):
    asm.feed(att(t_ms))
    asm.feed(pos(t_ms))
    asm.feed(act(t_ms * 1000))


def test_assembler_waits_for_every_stream():
    asm = MeasurementAssembler(4, actuator_model=MODEL4)
    assert asm.feed(imu(100_000)) is None
    assert asm.status.startswith(
        "waiting for ATTITUDE_QUATERNION, LOCAL_POSITION_NED, ACTUATOR_OUTPUT_STATUS")
    asm.feed(att(100))
    asm.feed(imu(104_000))
    assert "ATTITUDE_QUATERNION" not in asm.status and "LOCAL_POSITION_NED" in asm.status
    asm.feed(pos(100))
    asm.feed(act(100_000))
    s = asm.feed(imu(108_000))
    assert s is not None and s.status.usable and s.status.ok and s.status.flags == ("first",)
    assert s.t == 0.0 and math.isnan(s.dt) and s.time_usec == 108_000
    np.testing.assert_allclose(s.meas.omega, np.sqrt(0.5))
    np.testing.assert_allclose(s.meas.acc_B, (0, 0, -9.81), rtol=1e-6)
    s2 = asm.feed(imu(112_000))
    assert s2.status.flags == () and s2.dt == pytest.approx(0.004)
    assert asm.counters["waiting"] == 2 and asm.counters["samples"] == 2


def test_assembler_waits_for_parameters_then_uses_them():
    asm = MeasurementAssembler()  # no vehicle: rotor count and mapping from PARAM_VALUE
    _ready(asm)
    assert asm.feed(imu(100_000)) is None
    assert "thrust-model parameters" in asm.status
    params = {"CA_ROTOR_COUNT": 4, "PWM_MAIN_FUNC1": 104, "PWM_MAIN_FUNC2": 103, "PWM_MAIN_FUNC3": 102,
              "PWM_MAIN_FUNC4": 101, "PWM_MAIN_MIN1": 1100, "THR_MDL_FAC": 0.0}
    for i, (k, v) in enumerate(params.items()):
        raw = M.MAVLink_param_value_message(k.encode(), float(np.array(v, np.int32).view(np.float32))
                                            if isinstance(v, int) else v,
                                            M.MAV_PARAM_TYPE_INT32 if isinstance(v, int) else
                                            M.MAV_PARAM_TYPE_REAL32, len(params), i)
        asm.feed(_wire(raw))
    assert asm.params == params
    asm.feed(act(102_000, (1100.0, 1500.0, 1500.0, 2000.0)))
    s = asm.feed(imu(104_000))
    assert s is not None
    # motor 0 is channel 4 (2000 µs), motor 3 is channel 1 (1100 µs = its MIN)
    np.testing.assert_allclose(s.meas.omega, [1.0, np.sqrt(0.5), np.sqrt(0.5), 0.0])


def test_assembler_stale_stream():
    asm = MeasurementAssembler(4, actuator_model=MODEL4)
    _ready(asm)
    assert asm.feed(imu(100_000)).status.ok
    asm.feed(pos(250))
    asm.feed(act(250_000))
    s = asm.feed(imu(320_000))  # attitude 0.22 s old
    assert s.status.usable and not s.status.ok
    assert "stale:ATTITUDE_QUATERNION" in s.status.flags
    assert s.status.ages["ATTITUDE_QUATERNION"] == pytest.approx(0.22)
    asm.feed(att(321))
    assert asm.feed(imu(324_000)).status.ok
    st = asm.stale_summary()["ATTITUDE_QUATERNION"]
    assert st["periods"] == 1 and st["seconds"] == pytest.approx(0.004)


def test_assembler_drops_duplicate_and_out_of_order_imu():
    asm = MeasurementAssembler(4, actuator_model=MODEL4)
    _ready(asm)
    assert asm.feed(imu(100_000)) is not None
    assert asm.feed(imu(104_000)) is not None
    assert asm.feed(imu(104_000)) is None          # duplicate
    assert asm.feed(imu(102_000)) is None          # out of order (< 1 s back)
    s = asm.feed(imu(108_000))
    assert s is not None and s.dt == pytest.approx(0.004)
    c = asm.counters
    assert (c["duplicates"], c["out_of_order"], c["samples"]) == (1, 1, 3)


def test_assembler_reboot():
    asm = MeasurementAssembler(4, actuator_model=MODEL4)
    _ready(asm, t_ms=5000)
    for k in range(3):
        assert asm.feed(imu(5_000_000 + 4000 * k)) is not None
    t_last = 0.008
    assert asm.feed(imu(200_000)) is None           # 4.8 s back: reboot
    assert asm.counters["reboots"] == 1 and asm.boot == 1
    assert asm.status.startswith("waiting for ATTITUDE_QUATERNION")
    _ready(asm, t_ms=200)
    s = asm.feed(imu(204_000))
    assert s is not None and "reboot" in s.status.flags and not s.status.ok
    assert s.t > t_last + 0.9 and s.boot == 1         # the record clock keeps increasing
    assert asm.feed(imu(208_000)).status.ok
    assert any("reboot" in e for _, e in asm.events)


def test_assembler_nan_fields_flagged_not_raised():
    asm = MeasurementAssembler(4, actuator_model=MODEL4)
    _ready(asm)
    assert asm.feed(imu(100_000)).status.ok
    s = asm.feed(imu(104_000, acc=(float("nan"), 0.0, -9.81)))
    assert s is not None and not s.status.usable and "nan:HIGHRES_IMU" in s.status.flags
    asm.feed(att(105, q=(float("nan"), 0.0, 0.0, 0.0)))   # rejected: the previous attitude is kept
    asm.feed(pos(105, p=(float("inf"), 0.0, 0.0)))
    assert asm.streams["ATTITUDE_QUATERNION"].rejected == 1
    assert asm.streams["LOCAL_POSITION_NED"].rejected == 1
    s = asm.feed(imu(108_000))
    assert s.status.ok and s.dt == pytest.approx(0.008)    # from the previous usable sample
    np.testing.assert_array_equal(s.meas.q_WB, [1, 0, 0, 0])
    # actuator NaN: a stopped motor, as the ULog reader treats it
    asm.feed(act(110_000, (float("nan"), 1500.0, 1500.0, 1500.0)))
    assert asm.feed(imu(112_000)).meas.omega[0] == 0.0
    assert asm.counters["unusable"] == 1


def test_assembler_ignores_unknown_and_foreign_messages():
    asm = MeasurementAssembler(4, actuator_model=MODEL4)
    hb = _wire(M.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3))
    assert asm.feed(hb) is None
    assert asm.counters["ignored"]["HEARTBEAT"] == 1

    class Odd:
        def get_type(self):
            return "SOMETHING_NEW"

    assert asm.feed(Odd()) is None and asm.feed(object()) is None
    _ready(asm)
    other = M.MAVLink(None, srcSystem=7, srcComponent=1)
    foreign = _RX.parse_char(M.MAVLink_attitude_quaternion_message(100, 0, 1, 0, 0, 0, 0, 0,
                                                                    [0, 0, 0, 0]).pack(other))
    asm.feed(foreign)
    assert asm.counters["foreign"] == 1
    assert asm.feed(imu(100_000)).meas.q_WB[0] == 1.0


def test_assembler_gyro_propagation_and_scaled_imu():
    asm = MeasurementAssembler(4, actuator_model=MODEL4)
    _ready(asm)
    s = asm.feed(_wire(M.MAVLink_scaled_imu_message(110, 0, 0, -1000, 0, 0, 500, 0, 0, 0, 0)))
    np.testing.assert_allclose(s.meas.acc_B, (0, 0, -9.80665))
    np.testing.assert_allclose(s.meas.gyro_B, (0, 0, 0.5))
    # attitude at 100 ms propagated 10 ms with 0.5 rad/s yaw rate
    yaw = 2 * math.atan2(s.meas.q_WB[3], s.meas.q_WB[0])
    assert yaw == pytest.approx(0.005, rel=1e-9)
    # HIGHRES_IMU takes over; SCALED_IMU is then ignored
    assert asm.feed(imu(114_000)) is not None
    assert asm.feed(_wire(M.MAVLink_scaled_imu_message(118, 0, 0, -1000, 0, 0, 0, 0, 0, 0, 0))) is None
    assert asm.counters["ignored"]["SCALED_IMU"] == 1


def test_param_value_decoding():
    bytewise = float(np.array(101, np.int32).view(np.float32))
    assert decode_param_value(bytewise, 6) == 101
    assert decode_param_value(101.0, 6) == 101          # a cast value (ArduPilot)
    assert decode_param_value(0.0, 6) == 0
    assert decode_param_value(0.25, 9) == 0.25


def test_actuator_model_matches_ulog_reader(sample_path):
    """The live thrust model is the ULog reader's, sample for sample at the actuator timestamps."""
    import pyulog

    from aerowrench.io import read_ulog

    log, info = read_ulog(sample_path, rotor_source="actuator_outputs")
    model = ActuatorModel.from_px4_params(info["params"])
    u = pyulog.ULog(str(sample_path), message_name_filter_list=["actuator_outputs"])
    ao = u.data_list[0].data
    outs = np.stack([ao[f"output[{i}]"] for i in range(16)], axis=1)
    us = ao["timestamp"].astype(np.int64)
    t_log = np.round(log.t * 1e6).astype(np.int64) + log.meta["t0_us"]
    _, ia, il = np.intersect1d(us, t_log, return_indices=True)
    assert len(ia) > 250
    np.testing.assert_array_equal(model.omega(outs[ia]), log.omega[il])


def test_ulog_to_mavlink(sample_path):
    st = ulog_to_mavlink(sample_path)
    types = [m.get_type() for _, m in st.messages]
    t = np.array([x for x, _ in st.messages])
    assert np.all(np.diff(t) >= 0)
    n_par = st.counts["PARAM_VALUE"]
    assert set(types[:n_par]) == {"PARAM_VALUE"}
    need = {"CA_ROTOR_COUNT", "CA_ROTOR0_CT", "PWM_MAIN_FUNC1", "THR_MDL_FAC", "MPC_THR_HOVER"}
    assert need <= set(st.params)
    for k in ("HIGHRES_IMU", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ACTUATOR_OUTPUT_STATUS",
              "ESC_TELEMETRY_1_TO_4", "BATTERY_STATUS", "HEARTBEAT"):
        assert st.counts[k] > 0, k
    assert st.counts["HIGHRES_IMU"] == 7783 and st.warnings == []
    assert st.duration_s == pytest.approx(31.1, abs=0.2)
    # every message encodes (MAVLink 2) and every uint32 ms field fits
    for _, m in st.messages[:200] + st.messages[-200:]:
        assert _RX.parse_char(m.pack(_TX)) is not None


def test_ulog_to_mavlink_bad_file(tmp_path):
    p = tmp_path / "x.ulg"
    p.write_bytes(b"not a ulog at all" * 10)
    with pytest.raises(LogError):
        ulog_to_mavlink(p)
    with pytest.raises(LogError):
        ulog_to_mavlink(tmp_path / "missing.ulg")


class _FakeLink:
    """A connection that hands out a list of decoded messages (no sockets)."""

    def __init__(self, msgs):
        self.msgs = list(msgs)
        self.mav_loss = 0

    def recv_msg(self):
        return self.msgs.pop(0) if self.msgs else None

    def select(self, timeout):
        time.sleep(min(timeout, 0.01))
        return bool(self.msgs)

    def close(self):
        pass


def _flight(t0_us, n, pwm=1500.0):
    """n IMU samples at 250 Hz with attitude/position/actuators at 50 Hz, from t0_us."""
    out = []
    for k in range(n):
        t = t0_us + 4000 * k
        if k % 5 == 0:
            out += [att(t // 1000), pos(t // 1000), act(t, (pwm,) * 4)]
        out.append(imu(t))
    return out


def _fake_config():
    from aerowrench.observer import ObserverConfig

    return ObserverConfig(noise="realistic", dt=0.004, calibration_runs=16)


def test_run_live_reboot_resets_the_observer(px4_vehicle, tmp_path):
    from aerowrench.io import read_log
    from aerowrench.io.live import run_live

    msgs = _flight(10_000_000, 100) + _flight(500_000, 100)  # the second boot starts at 0.5 s
    rec = tmp_path / "reboot.csv"
    s = run_live("fake", px4_vehicle, _fake_config(), connection=_FakeLink(msgs), publish=False, view=False,
                 record=rec, idle_timeout=0.2, assembler_options={"actuator_model": MODEL4})
    assert s.reboots == 1 and s.resets == 1 and s.estimated == 200 and s.dropped == 0
    assert any("reboot" in e for e in s.events)
    # the synthetic IMU reads exactly the same every sample: the validity layer takes it for stuck
    # after 0.05 s (13 samples at 250 Hz) in each boot, counted over the observer's reset
    assert s.validity["dropped_samples"]["acc"] == s.validity["dropped_samples"]["gyro"] == 2 * 87
    assert any("stuck" in line and "acc 174" in line for line in s.lines())
    log, _ = read_log(rec)
    assert np.all(np.diff(log.t) > 0)
    boot = log.series["live_boot"]
    assert list(np.unique(boot)) == [0, 1]
    k = int(np.argmax(boot == 1))
    assert log.t[k] - log.t[k - 1] == pytest.approx(1.0)  # REBOOT_GAP_S
    assert log.series["live_reset"][k] and log.series["live_reset"].sum() == 1
    assert not log.series["live_ok"][k] and log.series["live_ok"][k + 1]


def test_run_live_ctrl_c_still_writes_the_record(px4_vehicle, tmp_path):
    from aerowrench.io import read_log
    from aerowrench.io.live import run_live

    def interrupt(sample, est):
        if sample.t > 0.199:
            raise KeyboardInterrupt

    rec = tmp_path / "cut.parquet"
    s = run_live("fake", px4_vehicle, _fake_config(), connection=_FakeLink(_flight(0, 250)), publish=False,
                 view=False, record=rec, idle_timeout=1.0, on_estimate=interrupt,
                 assembler_options={"actuator_model": MODEL4})
    assert s.interrupted and s.reason.startswith("interrupted")
    log, _ = read_log(rec)
    assert len(log) == s.estimated and log.t[-1] == pytest.approx(0.2)
    assert not list(tmp_path.glob(".cut*"))  # no temporary file left behind


def test_run_live_without_vehicle_needs_px4_geometry():
    from aerowrench.io.live import run_live

    four = float(np.array(4, np.int32).view(np.float32))  # bytewise, as PX4 sends integers
    count = _wire(M.MAVLink_param_value_message(b"CA_ROTOR_COUNT", four, M.MAV_PARAM_TYPE_INT32, 1, 0))
    link = _FakeLink([count] + _flight(0, 50))
    with pytest.raises(ParameterError, match="give a vehicle"):
        run_live("fake", None, _fake_config(), connection=link, publish=False, view=False, idle_timeout=0.5)


# ----------------------------------------------------------------------
# 3. the command line (through add_commands on a local parser)


def _parser():
    from aerowrench.io.live import add_commands

    ap = argparse.ArgumentParser(prog="aerowrench")
    sub = ap.add_subparsers(dest="command", required=True)
    add_commands(sub)
    return ap


def _cli_session(ap, sample_path, live_args: list[str], port: int, monkeypatch):
    """``live`` in a thread (on ``port``), then ``replay`` of the sample log to it; returns live's rc.

    The replay starts once live's connection is open: the wrapped ``connect`` says so. (Probing the
    port with a bind of our own raced live's bind and could make it fail.) Live's idle timeout
    counts from that opening, so it leaves the replay time to read and convert the log first: 5 s
    (with 1.5 s, on a loaded machine, live gave up before the first message).
    """
    import aerowrench.io.mavlink as mavlink_mod

    opened = threading.Event()
    real_connect = mavlink_mod.connect

    def connect(*a, **kw):
        conn = real_connect(*a, **kw)
        opened.set()
        return conn

    monkeypatch.setattr(mavlink_mod, "connect", connect)
    args = ap.parse_args(["live", "--mavlink", f"udpin:127.0.0.1:{port}", "--idle-timeout", "5",
                          "--duration", "25", "--no-view", *live_args])
    result = {}

    def run():
        try:
            result["rc"] = args.func(args)
        except BaseException as e:  # noqa: BLE001 - reported below
            result["error"] = e
        finally:
            opened.set()  # a failed start ends the wait too

    th = threading.Thread(target=run, daemon=True)
    th.start()
    assert opened.wait(timeout=120.0)
    assert "error" not in result, result.get("error")
    t0 = time.monotonic()
    rargs = ap.parse_args(["replay", str(sample_path), "--mavlink", f"udpout:127.0.0.1:{port}",
                           "--speed", "0"])
    assert rargs.func(rargs) == 0
    th.join(timeout=28.0)
    assert not th.is_alive() and time.monotonic() - t0 < 30.0
    assert "error" not in result, result.get("error")
    return result["rc"]


def test_cli_live_and_replay(sample_path, tmp_path, capsys, monkeypatch):
    """No --vehicle: the vehicle from the replayed PX4 parameters (mass-normalised)."""
    ap = _parser()
    rec = tmp_path / "cli.parquet"
    assert _cli_session(ap, sample_path, ["--record", str(rec)], _free_udp_port(), monkeypatch) == 0
    out = capsys.readouterr().out
    assert "replayed" in out and "estimated" in out and "px4-10017-mass-normalised" in out
    from aerowrench.io import read_log

    log, _ = read_log(rec)
    assert len(log) > 7000 and log.n_rotors == 4
    assert (tmp_path / "cli.vehicle.toml").is_file() and (tmp_path / "cli.observer.toml").is_file()


def test_cli_live_with_vehicle_and_observer_files(sample_path, tmp_path, live_run, monkeypatch):
    """--vehicle and --observer from a first session: the observer is ready at the first sample, and
    the same stream gives the same estimates."""
    ap = _parser()
    first = live_run["path"]
    rec = tmp_path / "again.csv"
    files = ["--vehicle", str(first.with_suffix(".vehicle.toml")),
             "--observer", str(first.with_suffix(".observer.toml"))]
    rc = _cli_session(ap, sample_path, ["--record", str(rec), *files], _free_udp_port(),
                      monkeypatch)
    assert rc == 0
    a, b = pd.read_csv(first), pd.read_csv(rec)
    _assert_same_estimates(a, b, atol=0.0)


def test_cli_errors(tmp_path):
    ap = _parser()
    port = _free_udp_port()
    with pytest.raises(SystemExit) as e:  # refused by the argument's own type, before anything starts
        ap.parse_args(["live", "--mavlink", f"udpin:127.0.0.1:{port}", "--duration", "-1", "--no-view"])
    assert e.value.code == 2
    a = ap.parse_args(["live", "--mavlink", f"udpin:127.0.0.1:{port}", "--vehicle", "nosuch", "--no-view"])
    with pytest.raises(ParameterError):
        a.func(a)
    bad = tmp_path / "bad.toml"
    bad.write_text("estimator = 'psychic'\n")
    a = ap.parse_args(["live", "--mavlink", f"udpin:127.0.0.1:{port}", "--observer", str(bad), "--no-view"])
    with pytest.raises(AerowrenchError):
        a.func(a)
    a = ap.parse_args(["live", "--mavlink", "udpin:127.0.0.1", "--no-view", "--duration", "0.2"])
    with pytest.raises(ParameterError):
        a.func(a)
    # nothing arrives: one clear error after the duration
    a = ap.parse_args(["live", "--mavlink", f"udpin:127.0.0.1:{port}", "--vehicle", "seed", "--duration",
                       "0.3", "--no-view", "--record", str(tmp_path / "none.csv")])
    with pytest.raises(LogError, match="no sample was estimated"):
        a.func(a)
    assert not (tmp_path / "none.csv").exists()
    a = ap.parse_args(["replay", str(tmp_path / "missing.ulg"), "--mavlink", f"udpout:127.0.0.1:{port}"])
    with pytest.raises(LogError):
        a.func(a)
    with pytest.raises(SystemExit) as e:
        ap.parse_args(["replay", str(tmp_path / "missing.ulg"), "--mavlink", f"udpout:127.0.0.1:{port}",
                       "--speed", "-2"])
    assert e.value.code == 2


def test_add_commands_with_the_cli_observer_options():
    """The CLI can hand its own observer options to ``live`` (instead of ``--observer FILE``)."""
    from aerowrench.io.live import add_commands

    seen = []

    def options(p):
        p.add_argument("--noise", default=None)

    def config(args):
        from aerowrench.observer import ObserverConfig

        seen.append(args.noise)
        return ObserverConfig(noise=args.noise, dt=0.004, calibration_runs=16)

    ap = argparse.ArgumentParser(prog="aerowrench")
    add_commands(ap.add_subparsers(dest="command", required=True), observer_options=options,
                 observer_config=config)
    port = _free_udp_port()
    a = ap.parse_args(["live", "--mavlink", f"udpin:127.0.0.1:{port}", "--vehicle", "seed", "--noise",
                       "realistic", "--duration", "0.3", "--no-view"])
    with pytest.raises(LogError, match="no sample was estimated"):
        a.func(a)
    assert seen == ["realistic"]
