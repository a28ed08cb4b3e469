"""The compiled observer (:meth:`Observer.run`) against the readable one (:meth:`Observer.step`).

Short simulated flights (a push, wind for the wind filter) exported as measurement logs, with sensor
faults injected by the simulation (NaN, dropout, spike on each channel), clock glitches and rotor
speeds at the limit written into the arrays: both paths give every ``est_*`` / ``det_*`` column to
1e-9 and the same dropped-sample counts, and a log fed in blocks gives what it gives in one call.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from aerowrench.aero.wind import ConstantWind
from aerowrench.control import ControllerGains
from aerowrench.control.trajectories import Hover
from aerowrench.errors import ParameterError
from aerowrench.io.offline import estimate_log
from aerowrench.observer import Observer, ObserverConfig
from aerowrench.plant.disturbances import Box, PointForce
from aerowrench.sensors import REALISTIC, SensorFault
from aerowrench.sim import SimConfig, simulate
from aerowrench.vehicle import get_preset

SEED = get_preset("seed")
GAINS = ControllerGains(kp=(4.0, 4.0, 4.0), kv=(5.0, 5.0, 8.0), kR=(400.0, 400.0, 100.0),
                        kw=(40.0, 40.0, 20.0))
FAULTS = (SensorFault("acc", "nan", 0.3), SensorFault("gyro", "dropout", 0.4, 0.2),
          SensorFault("omega", "spike", 0.7), SensorFault("att", "dropout", 0.8, 0.05),
          SensorFault("vel", "dropout", 0.9, 0.3), SensorFault("acc", "spike", 1.3),
          SensorFault("pos", "nan", 1.35), SensorFault("att", "nan", 1.4),
          SensorFault("power", "dropout", 1.45, 0.2),
          SensorFault("omega", "dropout", 1.5, 0.15), SensorFault("gyro", "stuck", 1.7, 0.2),
          SensorFault("acc", "stuck", 1.95, 0.15))
ESTIMATORS = ("momentum", "acceleration", "hybrid")


def _arrays(log) -> dict:
    """The measurement arrays of a simulated run's log (faults included), with clock glitches."""
    def cols(base, comps):
        return np.array(log[[f"{base}_{c}" for c in comps]].to_numpy(float))

    n = SEED.n_rotors
    a = {"t": log.t.to_numpy(float).copy(), "acc_B": cols("meas_acc_B", "xyz"),
         "gyro_B": cols("meas_gyro_B", "xyz"), "omega": cols("meas_omega", [str(i) for i in range(n)]),
         "p_W": cols("meas_p_W", "xyz"), "v_W": cols("meas_v_W", "xyz"), "q_WB": cols("meas_q_WB", "wxyz"),
         "power": cols("meas_power", [str(i) for i in range(n)]) if "meas_power_0" in log else None}
    t = a["t"]
    t[40] = np.nan  # an unreadable time stamp
    t[60] = t[59]  # a repeated one
    a["omega"][100:110, 1] = 1.01 * SEED.omega_max  # at the limit: saturated, the model still valid
    a["omega"][120:125, 2] = 1.2 * SEED.omega_max  # beyond it: outside the thrust model
    dt = np.diff(t, prepend=t[0] - (t[1] - t[0]))
    a["dt"] = dt
    return a


@pytest.fixture(scope="module")
def calm():
    cfg = SimConfig(duration=3.5, observer=ObserverConfig(k_f=5.0), controller_gains=GAINS, sensors=REALISTIC,
                    seed=3, faults=FAULTS[:-2] + FAULTS[-1:])
    push = PointForce((1.5, 0.0, 0.0), (0.0, 0.1, 0.0), Box(2.3, 3.3), kind="contact")
    return _arrays(simulate(SEED, Hover((0.0, 0.0, -1.0)), [push], cfg).log)


@pytest.fixture(scope="module")
def windy():
    ocfg = ObserverConfig(k_f=5.0, wind={"model": "seed"}, calibration_runs=8)
    cfg = SimConfig(duration=3.5, observer=ocfg, controller_gains=GAINS, sensors=REALISTIC, seed=5,
                    faults=FAULTS)
    push = PointForce((0.0, -2.0, 0.0), (0.0, 0.25, 0.0), Box(2.3, 3.3), kind="contact")
    log = simulate(SEED, Hover((0.0, 0.0, -1.0)), [push], cfg, wind=ConstantWind(3.0, 0.5)).log
    assert "meas_power_0" in log
    return _arrays(log)


_COV: dict = {}


def _observer(estimator, wind=None, **kw) -> Observer:
    wind = None if wind is None else {"model": "seed", "method": wind, **kw}
    cfg = ObserverConfig(estimator=estimator, k_f=5.0, noise="realistic", calibration_runs=8, wind=wind,
                         min_force=0.02)
    obs = Observer(cfg, SEED, dt=0.01, noise_covariance=_COV.get(estimator))
    _COV.setdefault(estimator, obs.noise_covariance)
    return obs


def _agree(obs_a: Observer, obs_b: Observer, a: dict, blocks=None):
    ref = obs_a.run(a, compiled=False)
    if blocks is None:
        got = obs_b.run(a)
    else:
        parts = [obs_b.run({k: (None if v is None else v[i:j]) for k, v in a.items()})
                 for i, j in zip(blocks[:-1], blocks[1:], strict=True)]
        got = {c: np.concatenate([p[c] for p in parts]) for c in parts[0]}
    assert list(got) == list(ref) == obs_a.columns
    for c in ref:
        if ref[c].dtype == bool:
            assert got[c].dtype == bool and (got[c] == ref[c]).all(), (c, np.flatnonzero(got[c] != ref[c]))
        else:
            np.testing.assert_allclose(got[c], ref[c], rtol=0, atol=1e-9, err_msg=c)
    assert obs_b.stats() == obs_a.stats()
    return ref, obs_a.stats()


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_compiled_equals_step_without_wind(calm, estimator):
    ref, st = _agree(_observer(estimator), _observer(estimator), calm)
    # the faults are seen (counts checked against step's, which tests/test_faults.py checks exactly)
    d = st["dropped_samples"]
    assert d["time"] == 3 and min(d["acc"], d["gyro"], d["omega"], d["pos"], d["vel"], d["att"]) >= 1
    assert st["saturated_samples"] >= 10 and st["model_invalid_samples"] >= 5
    assert ref["det_chi2_flag"].any() and not ref["est_valid"].all()


@pytest.mark.parametrize("method", ["fusion", "power", "force"])
@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_compiled_equals_step_with_wind(windy, estimator, method):
    ref, st = _agree(_observer(estimator, method, arm_time=0.5, power_test=True),
                     _observer(estimator, method, arm_time=0.5, power_test=True), windy)
    assert st["dropped_samples"]["power"] >= 20
    # the filter has moved off calm air (towards -2.6 m/s; the powers alone are slow: 0.47 m/s measured)
    assert np.abs(ref["est_wind_W_x"][-50:]).max() > (0.4 if method == "power" else 0.5)
    if method == "fusion":
        # a rotor beyond the model's speeds (samples 120-125) gives its power no say either: the wind
        # stays at the true 3 m/s (3.14 measured at most), where those powers once drove it to 25-63 m/s
        w = np.stack([ref[f"est_wind_W_{c}"] for c in "xyz"], axis=1)[windy["t"] > 0.5]
        assert np.linalg.norm(w, axis=1).max() < 3.3


@pytest.mark.parametrize("wind", [None, "fusion"])
def test_compiled_equals_step_when_saturation_disarms(windy, calm, wind):
    """Rotors at a limit disarm the detectors and keep the force out of the wind filter."""
    cfg = _observer("hybrid", wind).config.updated(validity={"saturation_disarms": True})
    obs = [Observer(cfg, SEED, dt=0.01, noise_covariance=_COV["hybrid"]) for _ in range(2)]
    assert obs[0]._saturation_disarms
    _, st = _agree(obs[0], obs[1], calm if wind is None else windy)
    assert st["saturated_samples"] >= 10


def test_blocks_give_one_long_block(windy, calm):
    """A log in uneven blocks (one of a single sample, one of none) gives the one-call outputs."""
    for a, wind in ((calm, None), (windy, "fusion")):
        N = len(a["t"])
        _agree(_observer("hybrid", wind), _observer("hybrid", wind), a, blocks=[0, 1, 1, 97, 151, 152, N])


def test_localisation_runs_after_the_chain(calm):
    cfg = ObserverConfig(estimator="hybrid", k_f=5.0, noise="realistic", calibration_runs=8, min_force=0.02,
                         localisation={"n_particles": 64})
    obs = [Observer(cfg, SEED, dt=0.01, noise_covariance=_COV.get("hybrid")) for _ in range(2)]
    ref, _ = _agree(obs[0], obs[1], calm, blocks=[0, 120, len(calm["t"])])
    assert np.isfinite(ref["est_contact_point_B_x"]).sum() >= 5


def test_reset_and_mixing_with_step(calm):
    obs = _observer("momentum")
    first = obs.run(calm)
    obs.reset()
    again = obs.run(calm)
    np.testing.assert_array_equal(first["est_f_ext_W_x"], again["est_f_ext_W_x"])
    obs.reset()
    obs.run({k: (None if v is None else v[:5]) for k, v in calm.items()}, compiled=False)
    with pytest.raises(ParameterError, match="reset"):
        obs.run(calm)
    with pytest.raises(ParameterError, match=r"Observer.run.omega: expected shape \(350, 4\)"):
        _observer("momentum").run({**calm, "omega": calm["omega"][:, :3]})


def test_the_compiled_path_is_the_default():
    assert _observer("hybrid").compiled_reason is None
    assert _observer("momentum", "fusion").compiled_reason is None


@pytest.mark.parametrize("suffix", ["csv", "parquet"])
def test_estimate_in_blocks_gives_the_whole_log(tmp_path, suffix):
    """``estimate`` of a log read and written in blocks of 37 rows: every output column equals the
    one-block run's bit for bit, the output file holds every row, and the result keeps every k-th row
    of a log longer than ``keep_rows``."""
    cfg = SimConfig(duration=2.0, observer=ObserverConfig(k_f=5.0), controller_gains=GAINS, sensors=REALISTIC,
                    seed=7)
    push = PointForce((1.5, 0.0, 0.0), (0.0, 0.1, 0.0), Box(0.8, 1.6), kind="contact")
    log = simulate(SEED, Hover((0.0, 0.0, -1.0)), [push], cfg).log
    src = tmp_path / f"flight.{suffix}"
    meas = log[[c for c in log.columns if c == "t" or c.startswith("meas_")]]
    meas.to_csv(src, index=False) if suffix == "csv" else meas.to_parquet(src, index=False)
    ocfg = ObserverConfig(k_f=5.0, noise="realistic", calibration_runs=8, min_force=0.02)
    one = estimate_log(src, vehicle="seed", observer=ocfg, out_dir=tmp_path / "one", figures=False,
                       fmt=suffix)
    blk = estimate_log(src, vehicle="seed", observer=ocfg, out_dir=tmp_path / "blk", figures=False,
                       chunk_rows=37, fmt=suffix)
    assert one.log_step == blk.log_step == 1 and len(blk.log) == len(log)
    pd.testing.assert_frame_equal(blk.log, one.log)
    back = pd.read_csv(blk.files["log"]) if suffix == "csv" else pd.read_parquet(blk.files["log"])
    assert len(back) == len(log) and list(back.columns) == list(one.log.columns)
    for c in one.log.columns:
        if one.log[c].dtype == bool:
            assert (back[c].astype(bool) == one.log[c]).all(), c
        else:
            np.testing.assert_array_equal(back[c].to_numpy(float), one.log[c].to_numpy(float), err_msg=c)
    assert blk.metrics["contact_fraction"] == one.metrics["contact_fraction"] > 0
    short = estimate_log(src, vehicle="seed", observer=ocfg, figures=False, chunk_rows=37, keep_rows=60)
    k = short.log_step
    assert k == -(-len(log) // 60) and len(short.log) == len(range(0, len(log), k))
    np.testing.assert_array_equal(short.log.t.to_numpy(), one.log.t.to_numpy()[::k])


@pytest.mark.parametrize("method", ["fusion", "force"])
def test_compiled_equals_step_with_online_adaptation(windy, method):
    """The adapting filter (seven states: wind, three model gains, the vertical wind's running mean)
    through faults, the push and its release: both paths agree, the gains have moved off nominal."""
    kw = dict(arm_time=0.5, adapt=True, adapt_max_airspeed=10.0)  # learning in the fixture's 3 m/s
    obs_a, obs_b = _observer("momentum", method, **kw), _observer("momentum", method, **kw)
    ref, _ = _agree(obs_a, obs_b, windy)
    WX = obs_b._kernel_state()["WX"]
    assert WX.shape == (7,) and np.allclose(obs_a.state.wind.x, WX, rtol=0, atol=1e-9)
    assert abs(WX[3]) > 1e-4  # the force-balance gain learnt something
    assert ref["det_contact_flag"].any()



@pytest.fixture(scope="module")
def soft():
    """A 0.2 N push through the centre of mass at 2.0-2.6 s in 3 m/s of wind (faults before it): its
    first force NIS (14.9) is below the gate (28.6), and the wind filter takes the push for wind."""
    ocfg = ObserverConfig(k_f=5.0, wind={"model": "seed"}, calibration_runs=8)
    cfg = SimConfig(duration=3.0, observer=ocfg, controller_gains=GAINS, sensors=REALISTIC, seed=5,
                    faults=FAULTS[:6])
    push = PointForce((0.0, -0.2, 0.0), (0.0, 0.0, 0.0), Box(2.0, 2.6), kind="contact")
    return _arrays(simulate(SEED, Hover((0.0, 0.0, -1.0)), [push], cfg, wind=ConstantWind(3.0, 0.5)).log)


@pytest.mark.parametrize("adapt", [False, True])
def test_compiled_equals_step_with_onset_confirmation(soft, adapt):
    """The onset confirmation (``onset_confirm`` 3, ``onset_level`` 0.01): force samples above the
    lower level held out of the wind filter, three in a row raising the ``nis`` flag below the gate;
    both paths agree. The soft push is flagged at its third sample (NIS 14.9, 12.3, 11.5, measured),
    never without the rule (NIS 14.9, 3.2, 1.7: taken for wind)."""
    kw = dict(arm_time=0.5, adapt=adapt, adapt_max_airspeed=10.0, onset_confirm=3, onset_level=0.01)
    obs_a, obs_b = _observer("momentum", "fusion", **kw), _observer("momentum", "fusion", **kw)
    ref, _ = _agree(obs_a, obs_b, soft)
    t, gate = soft["t"], obs_a.wind_estimator.gate
    assert (ref["det_nis_flag"] & (ref["det_nis_stat"] <= gate)).any()  # where the gate alone would not
    on = np.flatnonzero(ref["det_contact_flag"] & (t >= 2.0))
    assert t[on[0]] == pytest.approx(2.02, abs=1e-6)
    off = _observer("momentum", "fusion", **{**kw, "onset_confirm": 0}).run(soft)
    assert not (off["det_contact_flag"] & (t >= 2.0)).any()


def test_compiled_equals_step_with_the_windowed_onset_test(soft):
    """The windowed onset test (``onset_window`` 4): both paths agree where it fires. At a
    false-alarm rate of 0.5/s (in-plane gate 10.6) it fires on the soft push's samples and flags
    one sample more than the per-sample rules alone (measured: 30 against 29)."""
    kw = dict(arm_time=0.5, adapt_max_airspeed=10.0, onset_confirm=3, false_alarm_rate=0.5)
    obs_a, obs_b = (_observer("momentum", "fusion", onset_window=4, **kw) for _ in range(2))
    assert obs_a.wind_estimator.window_gate == pytest.approx(-2 * np.log(0.005), rel=1e-9)
    ref, _ = _agree(obs_a, obs_b, soft)
    off = _observer("momentum", "fusion", onset_window=0, **kw).run(soft)
    assert int(ref["det_contact_flag"].sum()) == int(off["det_contact_flag"].sum()) + 1


def test_read_only_inputs_share_the_simulated_flights_build(windy):
    """A log's columns are often read-only views: the compiled observer takes them as a simulated
    flight's closed loop passes its own arrays, writable, so both use one build of the kernel (a
    read-only array is an argument type of its own: minutes of compiling in a fresh install)."""
    from aerowrench.kernels import observer_run

    def frozen(a):
        out = {}
        for k, v in a.items():
            if v is not None:
                v = v.copy()
                v.setflags(write=False)
            out[k] = v
        return out

    obs = _observer("hybrid", "fusion", arm_time=0.5)
    ref = obs.run(windy)
    before = list(observer_run.signatures)
    assert before and all(not t.readonly for sig in before for t in sig if hasattr(t, "readonly"))
    obs.reset()
    got = obs.run(frozen(windy))
    assert list(observer_run.signatures) == before, "read-only inputs compiled a build of their own"
    for c in ref:
        np.testing.assert_array_equal(got[c], ref[c], err_msg=c)
    # and the simulated flight's closed loop calls that same build
    cfg = SimConfig(duration=0.3, observer=ObserverConfig(k_f=5.0, wind={"model": "seed"},
                                                          calibration_runs=8),
                    controller_gains=GAINS, sensors=REALISTIC, seed=5)
    simulate(SEED, Hover((0.0, 0.0, -1.0)), [], cfg, wind=ConstantWind(3.0, 0.5))
    assert list(observer_run.signatures) == before
