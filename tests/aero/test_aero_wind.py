"""Tests of aerowrench.aero.wind (world NED, m/s, s)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aerowrench.aero.wind import (
    DRYDEN_W20_KNOTS,
    ConstantWind,
    DrydenTurbulence,
    OneMinusCosineGust,
    SinusoidalWind,
    SumWind,
    WindField,
    WindSteps,
    dryden_length_scales,
    dryden_sigmas,
)

FT = 0.3048
KNOT = 1852.0 / 3600.0


def _autocorr(x: np.ndarray, lag: int) -> float:
    x = x - x.mean()
    return float(np.mean(x[:-lag] * x[lag:]) / np.var(x))


# --------------------------------------------------------------------------- constant


def test_constant_wind_meteorological_from_direction():
    # From the north: blows toward the south (-x in NED).
    np.testing.assert_allclose(ConstantWind(5.0, 0.0).velocity_W(0.0), [-5.0, 0.0, 0.0], atol=1e-12)
    # From the east: blows toward the west (-y).
    np.testing.assert_allclose(ConstantWind(5.0, math.pi / 2).velocity_W(0.0), [0.0, -5.0, 0.0], atol=1e-12)
    # From the south-west (225 deg): toward the north-east.
    v = ConstantWind(2.0, math.radians(225.0), vertical=0.5).velocity_W(3.0)
    np.testing.assert_allclose(v, [math.sqrt(2), math.sqrt(2), 0.5], atol=1e-12)


def test_constant_wind_shapes():
    w = ConstantWind(3.0, 1.0)
    assert w.velocity_W(0.0).shape == (3,)
    assert w.velocity_W(np.zeros(7)).shape == (7, 3)
    assert w.velocity_W(np.zeros((2, 5))).shape == (2, 5, 3)
    assert isinstance(w, WindField)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"speed": -1.0, "direction_from_rad": 0.0}, "speed"),
        ({"speed": float("nan"), "direction_from_rad": 0.0}, "speed"),
        ({"speed": 1.0, "direction_from_rad": float("inf")}, "direction_from_rad"),
        ({"speed": 1.0, "direction_from_rad": 0.0, "vertical": "x"}, "vertical"),
    ],
)
def test_constant_wind_validation(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ConstantWind(**kwargs)


def test_constant_wind_is_frozen():
    w = ConstantWind(1.0, 0.0)
    with pytest.raises(AttributeError):
        w.speed = 2.0  # type: ignore[misc]


# --------------------------------------------------------------------------- steps


def test_wind_steps_piecewise_constant():
    w = WindSteps([1.0, 2.0, 5.0], [[1, 0, 0], [0, 2, 0], [0, 0, 0]])
    t = np.array([0.0, 0.999, 1.0, 1.5, 2.0, 4.9, 5.0, 100.0])
    v = w.velocity_W(t)
    expected = np.array(
        [[0, 0, 0], [0, 0, 0], [1, 0, 0], [1, 0, 0], [0, 2, 0], [0, 2, 0], [0, 0, 0], [0, 0, 0]]
    )
    np.testing.assert_array_equal(v, expected)
    assert w.velocity_W(1.5).shape == (3,)


@pytest.mark.parametrize(
    "times, vel, field",
    [
        ([1.0, 1.0], [[0, 0, 0], [1, 0, 0]], "times"),
        ([2.0, 1.0], [[0, 0, 0], [1, 0, 0]], "times"),
        ([], np.zeros((0, 3)), "times"),
        ([1.0, 2.0], [[0, 0, 0]], "velocities"),
        ([1.0], [[0, 0]], "velocities"),
        ([1.0], [[0, np.nan, 0]], "velocities"),
    ],
)
def test_wind_steps_validation(times, vel, field):
    with pytest.raises(ValueError, match=field):
        WindSteps(times, vel)


# --------------------------------------------------------------------------- 1-cos gust


def test_one_minus_cosine_gust_shape():
    amp = np.array([4.0, -2.0, 1.0])
    g = OneMinusCosineGust(start=2.0, duration=4.0, amplitude_W=amp)
    np.testing.assert_allclose(g.velocity_W([0.0, 1.99, 6.01, 50.0]), np.zeros((4, 3)))
    np.testing.assert_allclose(g.velocity_W(4.0), amp)  # peak at start + duration/2
    np.testing.assert_allclose(g.velocity_W(3.0), 0.5 * amp, atol=1e-12)  # quarter: half-amplitude
    # continuous at both ends, symmetric about the peak
    np.testing.assert_allclose(g.velocity_W([2.0, 6.0]), np.zeros((2, 3)), atol=1e-12)
    np.testing.assert_allclose(g.velocity_W(3.3), g.velocity_W(4.7), atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"start": 0.0, "duration": 0.0, "amplitude_W": [1, 0, 0]}, "duration"),
        ({"start": 0.0, "duration": -1.0, "amplitude_W": [1, 0, 0]}, "duration"),
        ({"start": 0.0, "duration": 1.0, "amplitude_W": [1, 0]}, "amplitude_W"),
        ({"start": np.nan, "duration": 1.0, "amplitude_W": [1, 0, 0]}, "start"),
    ],
)
def test_gust_validation(kwargs, field):
    with pytest.raises(ValueError, match=field):
        OneMinusCosineGust(**kwargs)


# --------------------------------------------------------------------------- sinusoid / sum


def test_sinusoidal_wind():
    w = SinusoidalWind(mean_W=[1, 2, 0], amplitude_W=[0.5, 0, 1], frequency_hz=0.25, phase=0.0)
    t = np.array([0.0, 1.0, 2.0, 3.0])
    v = w.velocity_W(t)
    np.testing.assert_allclose(v[:, 0], 1.0 + 0.5 * np.sin(2 * np.pi * 0.25 * t), atol=1e-12)
    np.testing.assert_allclose(v[:, 1], 2.0)
    np.testing.assert_allclose(v[1], [1.5, 2.0, 1.0], atol=1e-12)
    w2 = SinusoidalWind([0, 0, 0], [1, 1, 1], 1.0, phase=[0.0, np.pi / 2, np.pi])
    np.testing.assert_allclose(w2.velocity_W(0.0), [0.0, 1.0, 0.0], atol=1e-12)
    with pytest.raises(ValueError, match="frequency_hz"):
        SinusoidalWind([0, 0, 0], [1, 1, 1], -1.0)
    with pytest.raises(ValueError, match="phase"):
        SinusoidalWind([0, 0, 0], [1, 1, 1], 1.0, phase=[0.0, 1.0])


def test_sum_wind():
    a = ConstantWind(3.0, 0.0)
    b = OneMinusCosineGust(1.0, 2.0, [0.0, 1.0, 0.0])
    s = SumWind((a, b))
    t = np.linspace(0, 4, 9)
    np.testing.assert_allclose(s.velocity_W(t), a.velocity_W(t) + b.velocity_W(t))
    assert SumWind([a]).components == (a,)
    with pytest.raises(ValueError, match="components"):
        SumWind(())
    with pytest.raises(ValueError, match="components"):
        SumWind((a, 3.0))


# --------------------------------------------------------------------------- Dryden


def test_dryden_length_scales_and_sigmas_formulas():
    h_ft = 100.0
    L_u, L_v, L_w = dryden_length_scales(h_ft * FT)
    assert L_w == pytest.approx(100.0 * FT)
    assert L_u == L_v == pytest.approx(100.0 / (0.177 + 0.0823) ** 1.2 * FT)
    w20 = 30.0 * KNOT
    s_u, s_v, s_w = dryden_sigmas(h_ft * FT, w20)
    assert s_w == pytest.approx(0.1 * w20)
    assert s_u == s_v == pytest.approx(0.1 * w20 / (0.177 + 0.0823) ** 0.4)
    # at 1000 ft the MIL ratio is 1 and L_u = 1000 ft (isotropic top of the low-altitude layer)
    assert dryden_length_scales(1000 * FT)[0] == pytest.approx(1000 * FT)
    assert dryden_sigmas(1000 * FT, 1.0)[0] == pytest.approx(0.1)
    # below 10 ft the model uses 10 ft
    assert dryden_length_scales(1.0) == dryden_length_scales(10 * FT)
    with pytest.raises(ValueError, match="altitude_m"):
        dryden_length_scales(400.0)
    with pytest.raises(ValueError, match="altitude_m"):
        dryden_length_scales(0.0)


def test_dryden_named_intensities():
    assert DRYDEN_W20_KNOTS == {"light": 15.0, "moderate": 30.0, "severe": 45.0}
    for name, kt in DRYDEN_W20_KNOTS.items():
        d = DrydenTurbulence([5.0, 0.0, 0.0], intensity=name, altitude_m=20.0)
        np.testing.assert_allclose(d.sigma_uvw, dryden_sigmas(20.0, kt * KNOT))
    # numeric sigma is sigma_w; u and v follow the MIL ratio
    d = DrydenTurbulence([5.0, 0.0, 0.0], intensity=1.0, altitude_m=20.0)
    ratio = dryden_sigmas(20.0, 1.0)
    np.testing.assert_allclose(d.sigma_uvw, np.array(ratio) / ratio[2])
    d = DrydenTurbulence([5.0, 0.0, 0.0], intensity=(1.0, 2.0, 3.0))
    np.testing.assert_allclose(d.sigma_uvw, [1.0, 2.0, 3.0])


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"intensity": "extreme"}, "intensity"),
        ({"intensity": -1.0}, "intensity"),
        ({"intensity": (1.0, 2.0)}, "intensity"),
        ({"altitude_m": 500.0}, "altitude_m"),
        ({"airspeed": 0.0}, "airspeed"),
        ({"dt": 0.0}, "dt"),
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"mean_W": [0.0, 0.0, 1.0]}, "airspeed"),  # calm horizontally and no airspeed given
        ({"mean_W": [1.0, 0.0]}, "mean_W"),
    ],
)
def test_dryden_validation(kwargs, field):
    args = {"mean_W": [5.0, 0.0, 0.0]} | kwargs
    with pytest.raises(ValueError, match=field):
        DrydenTurbulence(**args)


@pytest.fixture(scope="module")
def dryden_record():
    """2000 s of moderate turbulence at 5 m, swept at 20 m/s (T_u = 1.8 s, T_w = 0.25 s)."""
    d = DrydenTurbulence(
        mean_W=[0.0, 6.0, 0.0],
        intensity="moderate",
        altitude_m=5.0,
        airspeed=20.0,
        seed=7,
        dt=0.02,
    )
    t = np.arange(0.0, 2000.0, d.dt)
    return d, t, d.turbulence_uvw(t)


def test_dryden_sigma_matches_spec(dryden_record):
    d, _, uvw = dryden_record
    # sample std within 10 % of the specified sigma, each component
    np.testing.assert_allclose(uvw.std(axis=0), d.sigma_uvw, rtol=0.10)
    assert np.all(np.abs(uvw.mean(axis=0)) < 0.15 * d.sigma_uvw)


def test_dryden_autocorrelation(dryden_record):
    d, _, uvw = dryden_record
    dt = d.dt
    # u: R(tau) = exp(-V tau / L_u), so exp(-1) at lag L_u / V. Tolerance 0.08: about 3
    # standard deviations of the estimator for a record of ~1100 correlation times.
    lag = int(round(d.time_constants_uvw[0] / dt))
    assert _autocorr(uvw[:, 0], lag) == pytest.approx(math.exp(-1.0), abs=0.08)
    # v, w: R(tau) = (1 - tau/(2T)) exp(-tau/T), at the grid lag nearest T
    for j in (1, 2):
        T = d.time_constants_uvw[j]
        lag = int(round(T / dt))
        tau = lag * dt
        expected = (1 - tau / (2 * T)) * math.exp(-tau / T)
        assert _autocorr(uvw[:, j], lag) == pytest.approx(expected, abs=0.08)


def test_dryden_axes_and_mean():
    # only longitudinal turbulence: the deviation lies along the mean-wind direction (east here)
    d = DrydenTurbulence([0.0, 6.0, 0.0], intensity=(1.0, 0.0, 0.0), seed=3)
    v = d.velocity_W(np.linspace(0.0, 30.0, 301))
    dev = v - [0.0, 6.0, 0.0]
    np.testing.assert_allclose(dev[:, [0, 2]], 0.0, atol=1e-12)
    assert np.std(dev[:, 1]) > 0.1
    # lateral only: 90 deg clockwise from east seen from above, i.e. along south (x)
    d = DrydenTurbulence([0.0, 6.0, 0.0], intensity=(0.0, 1.0, 0.0), seed=3)
    dev = d.velocity_W(np.linspace(0.0, 30.0, 301)) - [0.0, 6.0, 0.0]
    np.testing.assert_allclose(dev[:, 1:], 0.0, atol=1e-12)


def test_dryden_deterministic_and_query_independent():
    kw = {"mean_W": [4.0, 3.0, 0.0], "intensity": "light", "altitude_m": 8.0, "dt": 0.01}
    t = np.linspace(0.0, 120.0, 5001)
    a = DrydenTurbulence(seed=11, **kw)
    ref = a.velocity_W(t)
    # same seed, queried piecewise, backwards, and at a time beyond first
    b = DrydenTurbulence(seed=11, **kw)
    b.velocity_W(3.0)
    late = b.velocity_W(t[2500:])  # later half first
    early = b.velocity_W(t[:2500])
    np.testing.assert_array_equal(np.concatenate([early, late]), ref)
    c = DrydenTurbulence(seed=11, **kw)
    c.velocity_W(500.0)  # generates far ahead first
    np.testing.assert_array_equal(c.velocity_W(t), ref)
    # different seed, different series
    other = DrydenTurbulence(seed=12, **kw).velocity_W(t)
    assert np.max(np.abs(other - ref)) > 0.1
    # grid values are reproduced exactly; between them, linear interpolation
    g = a.velocity_W(np.array([1.0, 1.01]))
    np.testing.assert_allclose(a.velocity_W(1.005), 0.5 * (g[0] + g[1]), rtol=1e-12)
    assert a.velocity_W(1.0).shape == (3,)
    assert a.velocity_W(np.zeros((2, 3))).shape == (2, 3, 3)
    with pytest.raises(ValueError, match="t"):
        a.velocity_W(-1.0)
