"""How a batch hands back its results: logs made from two column blocks, metrics from the arrays.

The compiled loop builds each vehicle's log from one float and one boolean block
(:func:`aerowrench.sim.schema.frame_from_blocks`) and computes its metrics from the arrays before
they become the DataFrame; these must be the frame ``pd.DataFrame`` gives and the metrics
:func:`~aerowrench.sim.metrics.compute_metrics` gives on that frame, exactly.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from aerowrench.control.trajectories import Hover
from aerowrench.observer import ObserverConfig
from aerowrench.plant.disturbances import Box, PointForce
from aerowrench.sensors import REALISTIC
from aerowrench.sim import SimConfig, schema, simulate, simulate_batch
from aerowrench.sim.metrics import _rise_time, compute_metrics
from aerowrench.vehicle import get_preset

SEED = get_preset("seed")
#: metrics of the run's speed, not of its flight
TIMING = ("wall_time_s", "wall_s_per_sim_s", "realtime_factor")


def _same_metrics(a: dict, b: dict) -> None:
    """``a`` (compute_metrics) within ``b`` (a run's metrics: those and the observer's counts)."""
    assert set(a) <= set(b) and "force_rmse_N" in a
    for k, v in a.items():
        if k not in TIMING:
            assert b[k] == v or (v != v and b[k] != b[k]), k


@pytest.mark.parametrize("blocks", [True, False])
def test_frame_from_blocks_is_the_frame_of_its_columns(blocks, monkeypatch):
    if not blocks:  # a pandas without create_dataframe_from_blocks: built column by column
        import pandas.api.internals as internals

        monkeypatch.delattr(internals, "create_dataframe_from_blocks", raising=False)
    rng = np.random.default_rng(0)
    cols = ["t", "a_x", "flag", "a_y", "ok", "s"]
    floats = np.ascontiguousarray(rng.normal(size=(4, 7)))
    bools = rng.random((2, 7)) > 0.5
    df = schema.frame_from_blocks(cols, floats, np.array([0, 1, 3, 5]), bools, np.array([2, 4]))
    ref = pd.DataFrame({"t": floats[0], "a_x": floats[1], "flag": bools[0], "a_y": floats[2], "ok": bools[1],
                        "s": floats[3]})
    pd.testing.assert_frame_equal(df, ref)
    assert list(df.dtypes) == [np.float64, np.float64, bool, np.float64, bool, np.float64]
    # no boolean columns at all
    only = schema.frame_from_blocks(cols[:2], floats[:2], np.array([0, 1]), np.zeros((0, 7), bool),
                                    np.zeros(0, np.intp))
    pd.testing.assert_frame_equal(only, ref[["t", "a_x"]])


def _rise_reference(t, est, true, onset, frac=0.6321205588285577):
    """The rise time as defined: the first sample at or after ``onset`` that passes, scanned one by one."""
    k0 = int(np.searchsorted(t, onset))
    for k in range(k0, len(t)):
        n = np.linalg.norm(true[k])
        if n > 1e-9 and est[k] @ true[k] / n >= frac * n:
            return float(t[k] - onset)
    return math.nan


@pytest.mark.parametrize("case", range(6))
def test_rise_time_is_the_sample_by_sample_definition(case):
    """Estimates on the threshold itself (to the last bit), below it, above it, NaN and zero truth."""
    rng = np.random.default_rng(case)
    N, frac = 400, 0.6321205588285577
    t = np.arange(N) * 0.01
    true = rng.normal(size=(N, 3)) * rng.choice([1e-12, 1.0, 30.0], size=(N, 1))
    # the estimate's projection at frac of the truth, nudged by a few ulps either way
    est = true * frac * (1.0 + rng.integers(-4, 5, size=(N, 1)) * np.finfo(float).eps)
    est += rng.normal(size=(N, 3)) * 1e-17
    if case % 2:
        est[: N // 2] *= 0.5  # well below for the first half
    if case == 4:
        est[rng.random(N) < 0.2] = np.nan
    if case == 5:
        true[: N - 3] = 0.0
    for onset in (0.0, 0.37, 2.0, 3.99, 10.0):
        got, ref = _rise_time(t, est, true, onset), _rise_reference(t, est, true, onset)
        assert got == ref or (math.isnan(got) and math.isnan(ref)), (onset, got, ref)


@pytest.fixture(scope="module")
def batch():
    push = PointForce((1.0, 0.0, 0.0), profile=Box(0.3, 0.9), kind="contact")
    runs = [dict(vehicle=SEED, trajectory=Hover((0.0, 0.0, -1.0)), disturbances=[push],
                 config=SimConfig(duration=1.5, sensors=REALISTIC, seed=s,
                                  observer=ObserverConfig(estimator=e, k_f=5.0, calibration_runs=8)))
            for s, e in ((1, "hybrid"), (2, "momentum"), (3, "hybrid"))]
    return runs, simulate_batch(runs, max_batch=1, threads=2)


def test_metrics_from_the_arrays_are_those_of_the_log(batch):
    """What a batch computes before the log is a DataFrame equals compute_metrics on the DataFrame."""
    runs, results = batch
    for kw, r in zip(runs, results, strict=True):
        _same_metrics(compute_metrics(r.log, kw["config"], r.info), r.metrics)
        arrays = {c: r.log[c].to_numpy() for c in r.log.columns}
        _same_metrics(compute_metrics(arrays, kw["config"], r.info), r.metrics)
    # a real flight: the push is seen, and flights differ
    assert all(r.log["det_chi2_flag"].any() for r in results)
    assert len({float(r.log["est_f_ext_W_x"].iloc[-1]) for r in results}) == len(results)


def test_batch_logs_have_the_harness_columns_and_types(batch):
    runs, results = batch
    kw = dict(runs[0])
    ref = simulate(kw.pop("vehicle"), kw.pop("trajectory"), kw.pop("disturbances"), kw.pop("config"), **kw)
    got = results[0].log
    assert list(got.columns) == list(ref.log.columns)
    assert list(got.dtypes) == list(ref.log.dtypes)
    assert isinstance(got.index, pd.RangeIndex) and len(got) == len(ref.log)
    # a log is the user's own: writing into it leaves another run's log alone
    got.loc[0, "true_p_W_x"] = 123.0
    assert results[1].log.loc[0, "true_p_W_x"] != 123.0


def test_edges_of_a_flag():
    """Rising and falling edges (indices of the first sample up, of the first sample down again)."""
    from aerowrench.sim.metrics import edges

    rng = np.random.default_rng(1)
    for n in (0, 1, 2, 5, 300):
        for p in (0.0, 0.2, 0.5, 1.0):
            f = rng.random(n) < p
            d = np.diff(np.concatenate([[0], f.astype(int), [0]]))
            r, e = edges(f)
            assert np.array_equal(r, np.flatnonzero(d == 1)) and np.array_equal(e, np.flatnonzero(d == -1))
    r, e = edges([True, True, False, True])
    assert r.tolist() == [0, 3] and e.tolist() == [2, 4]
