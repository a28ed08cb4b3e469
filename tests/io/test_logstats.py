"""Whole-log figures in bounded memory (aerowrench.io.logstats) against whole-array formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerowrench.io.logstats import LogScan, StreamMetrics, Thinned, robust_sigma
from aerowrench.sim.metrics import edges


def _splits(n: int, cuts: list[int]) -> list[slice]:
    b = sorted({0, n, *(c % (n + 1) for c in cuts)})
    return [slice(i, j) for i, j in zip(b[:-1], b[1:], strict=True)]


@settings(max_examples=60, deadline=None, derandomize=True)
@given(n=st.integers(0, 3000), cap=st.integers(1, 300), cuts=st.lists(st.integers(0, 3000), max_size=6))
def test_thinned_keeps_every_stride_th_row_whatever_the_blocks(n, cap, cuts):
    th = Thinned(cap)
    x = np.arange(n)
    for s in _splits(n, cuts):
        th.add(x[s])
    v = th.values()
    assert len(v) <= cap
    np.testing.assert_array_equal(v, x[::th.stride])
    # the stride is the smallest power of two that keeps at most cap rows
    assert th.stride == 1 or len(x[::th.stride // 2]) > cap


class _Log:
    def __init__(self, t, acc, gyro, omega, meta=None):
        self.t, self.acc_B, self.gyro_B, self.omega, self.meta = t, acc, gyro, omega, meta or {}

    def part(self, s):
        return _Log(self.t[s], self.acc_B[s], self.gyro_B[s], self.omega[s], self.meta)


def _noisy_log(n: int, seed: int = 0) -> _Log:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.004
    return _Log(t, rng.normal(0, 0.3, (n, 3)) + [0, 0, -9.81], rng.normal(0, 0.01, (n, 3)),
                800 + rng.normal(0, 2.0, (n, 4)), {"warnings": ["w"]})


def test_scan_of_a_short_log_is_exact_and_blocks_do_not_matter():
    log = _noisy_log(5000)
    whole = LogScan.of(log)
    streamed = LogScan()
    for s in _splits(5000, [7, 1000, 1001, 4321]):
        streamed.add(log.part(s))
    for scan in (whole, streamed):
        assert len(scan) == 5000
        assert scan.duration == pytest.approx(4999 * 0.004, abs=1e-12)
        assert scan.dt_median == pytest.approx(0.004, abs=1e-15)
        acc, gyr, om = scan.noise_sigmas()
        assert acc == pytest.approx(float(np.mean(robust_sigma(np.diff(log.acc_B, axis=0)))), rel=1e-12)
        assert gyr == pytest.approx(float(np.mean(robust_sigma(np.diff(log.gyro_B, axis=0)))), rel=1e-12)
        assert om == pytest.approx(float(np.mean(robust_sigma(np.diff(log.omega, axis=0)))), rel=1e-12)
        np.testing.assert_array_equal(scan.omega, log.omega)
        assert scan.omega2_top == pytest.approx(float((log.omega ** 2).sum(1).max()), rel=1e-15)
        assert scan.meta["warnings"] == ["w"]
    # white noise of sigma s gives first differences of sigma s*sqrt(2): robust_sigma returns s
    assert whole.noise_sigmas()[0] == pytest.approx(0.3, rel=0.05)
    assert whole.noise_sigmas()[2] == pytest.approx(2.0, rel=0.05)


def test_scan_of_a_long_log_holds_a_bounded_sample_with_the_same_noise_figures():
    log = _noisy_log(40_000, seed=1)
    scan = LogScan(cap=4096)
    for s in _splits(40_000, [12_345, 30_000]):
        scan.add(log.part(s))
    assert len(scan.t) <= 4096 and len(scan) == 40_000
    exact = LogScan.of(log).noise_sigmas()
    # the MAD of 4096 of the differences: its relative standard error is about 1.1/sqrt(4096) = 1.7 %
    np.testing.assert_allclose(scan.noise_sigmas(), exact, rtol=0.05)


def _reference(t, F, contact, landed, om2, px, W, dt):
    """The figures from whole arrays (the formulas of ``metrics.json``)."""
    def near(times, width, closed=False):
        if len(times) == 0:
            return np.zeros(len(t), bool)
        d = np.min(np.abs(t[:, None] - np.asarray(times)[None, :]), axis=1)
        return d <= width if closed else d < width

    r, f = edges(contact)
    nr = near(t[np.minimum(np.concatenate([r, f]), len(t) - 1)], 1.0)
    fn = np.linalg.norm(F, axis=1) / W
    steady = ~contact & ~nr
    top = np.nanmax(om2)
    idle = (om2 <= 0.05 * top) & ~nr
    out = {"contact_fraction": contact.mean(), "landed_fraction": landed.mean(),
           "steady_flight_s": steady.sum() * dt,
           "steady_flight_max_force_frac_weight": fn[steady].max() if steady.any() else math.nan,
           "steady_flight_rms_force_frac_weight": (np.sqrt(np.mean(fn[steady] ** 2)) if steady.any()
                                                   else math.nan),
           "ground_idle_force_frac_weight": np.median(-F[idle, 2]) / W if idle.any() else math.nan,
           "ground_idle_contact_fraction": contact[idle].mean() if idle.any() else math.nan}
    pxb = px > 0.5
    pr, pf = edges(pxb)
    ks = [int(k) for k in sorted(np.concatenate([pr, pf])) if 0 < k < len(t)]
    use = np.isfinite(px) & ~near(t[ks], 0.5, closed=True)
    out["px4_agreement"] = np.mean(landed[use] == pxb[use])
    trans = []
    for k in ks:
        ours = np.flatnonzero((landed[1:] == pxb[k]) & (landed[:-1] != pxb[k])) + 1
        j = ours[np.argmin(np.abs(t[ours] - t[k]))] if len(ours) else None
        trans.append((float(t[k]), bool(pxb[k]), float(t[j]) if j is not None else math.nan))
    return out, trans


@settings(max_examples=25, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000), cuts=st.lists(st.integers(0, 4000), max_size=8))
def test_streamed_figures_equal_the_whole_array_formulas(seed, cuts):
    rng = np.random.default_rng(seed)
    n, dt, W = 4000, 0.01, 9.81
    t = np.arange(n) * dt
    # flags with stretches: a contact run, a landed run, PX4 lagging ours
    def runs(p):
        x = np.zeros(n, bool)
        for _ in range(rng.integers(1, 6)):
            a = rng.integers(0, n)
            x[a:a + rng.integers(1, 600)] = True
        return x if p else ~x
    contact = runs(True)
    landed = contact & runs(True)
    px = np.roll(landed, int(rng.integers(-50, 50))).astype(float)
    px[rng.integers(0, n, 20)] = np.nan
    F = rng.normal(0, 0.5, (n, 3))
    F[landed, 2] -= 8.0
    om2 = np.where(runs(False), 4e6, 1e4) + rng.normal(0, 10, n)
    ref, trans = _reference(t, F, contact, landed, om2, px, W, dt)
    sm = StreamMetrics(W, float(om2.max()), dt)
    for s in _splits(n, cuts):
        sm.add(t[s], F[s], contact[s], landed[s], om2[s], px[s])
    got = sm.result()
    for k, v in ref.items():
        if isinstance(v, float) and math.isnan(v):
            assert math.isnan(got[k]), k
        else:
            assert got[k] == pytest.approx(float(v), rel=1e-12, abs=1e-15), k
    assert [(d["px4_t_s"], d["px4_state"] == "landed") for d in got["transitions"]] == [x[:2] for x in trans]
    np.testing.assert_array_equal([d["ours_t_s"] for d in got["transitions"]], [x[2] for x in trans])


def test_streamed_medians_are_exact_below_the_cap_and_close_above():
    rng = np.random.default_rng(3)
    n = 50_000
    t = np.arange(n) * 0.004
    wind = rng.gamma(2.0, 1.5, n)
    z = np.zeros(n, bool)
    sm = StreamMetrics(1.0, 1.0, 0.004, cap=2048)
    for s in _splits(n, [10_000, 25_000]):
        sm.add(t[s], np.zeros((len(t[s]), 3)), z[s], z[s], np.ones(len(t[s])), wind_speed=wind[s])
    got = sm.result()
    assert got["wind_max_speed_m_s"] == wind.max()
    # a median of 2048 evenly spread samples: within 3 standard errors (about 2 % here) of the exact one
    assert got["wind_median_speed_m_s"] == pytest.approx(float(np.median(wind)), rel=0.03)
