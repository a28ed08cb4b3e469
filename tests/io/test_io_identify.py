"""Vehicle identification and TOML vehicle files (tests/io)."""

from __future__ import annotations

import numpy as np
import pytest

from aerowrench.errors import LogError, ParameterError
from aerowrench.io import (
    MASS_NORMALISED_TAG,
    MeasurementLog,
    identify,
    read_vehicle_file,
    write_vehicle_file,
)
from aerowrench.vehicle import HEAVY, LARGE


@pytest.fixture(scope="module")
def sample_result(sample):
    log, info = sample
    return identify(log, info["vehicle"])


def test_hover_thrust_matches_px4(sample_result, sample):
    _, info = sample
    r = sample_result
    assert r.mass_normalised and MASS_NORMALISED_TAG in r.vehicle.name
    assert r.vehicle.mass == 1.0 and r.vehicle.k_f == r.c == r.k_f
    assert r.omega_units == "normalised"
    assert r.hover_thrust_px4 == pytest.approx(info["hover_thrust_px4"])
    # measured on the sample: ours 0.4904, PX4 0.4901 (difference +0.0003, +0.07 %)
    assert abs(r.hover_thrust_diff) < 0.005
    assert r.hover_thrust == pytest.approx(9.81 / (4 * r.c))
    assert r.c == pytest.approx(5.0, rel=0.01)
    assert r.residual_rms < 0.2 and r.hover_time > 3.0
    # ground contact while PX4 still says "not landed" (17-18.4 s, 26-27.4 s) is rejected
    assert r.bins_rejected >= 5
    assert r.drag is None and r.drag_status.startswith("not identifiable")
    assert "per unit mass" in r.summary()


def test_known_mass(sample):
    log, info = sample
    r = identify(log, info["vehicle"], mass=1.5)
    assert not r.mass_normalised and r.vehicle.mass == 1.5
    assert r.vehicle.k_f == pytest.approx(1.5 * r.c)
    np.testing.assert_allclose(r.vehicle.J, 1.5 * info["vehicle"].J)
    assert MASS_NORMALISED_TAG not in r.vehicle.name


def test_no_hover_segment(sample):
    log, info = sample
    ground = log.subset(log.t < 15.0)
    with pytest.raises(LogError, match="no hover segment"):
        identify(ground, info["vehicle"])
    with pytest.raises(LogError, match="rotors"):
        identify(log, HEAVY)  # six rotors, the log has four


def _synthetic_flight(c=2.6e-5, d_over_m=2e-4, seed=0):
    """Hover for 8 s, then level forward flight at 3 m/s; rotor speeds in rad/s."""
    rng = np.random.default_rng(seed)
    dt = 0.01
    t = np.arange(0, 20, dt)
    n = len(t)
    w_h = np.sqrt(9.81 / (4 * c))
    omega = w_h * (1 + 0.02 * np.sin(2 * np.pi * 0.3 * t))[:, None] * np.ones((n, 4))
    omega += rng.normal(0, 2.0, size=omega.shape)
    v_W = np.zeros((n, 3))
    v_W[t >= 8, 0] = 3.0
    s1, s2 = omega.sum(axis=1), np.square(omega).sum(axis=1)
    acc = np.zeros((n, 3))
    acc[:, 0] = -d_over_m * s1 * v_W[:, 0]
    acc[:, 2] = -c * s2
    acc += rng.normal(0, 0.05, size=acc.shape)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    return MeasurementLog(t, acc, np.zeros((n, 3)), omega, np.zeros((n, 3)), v_W, q,
                          meta={"source": "synthetic", "omega_units": "rad/s"})


def test_recovers_thrust_and_drag_of_a_synthetic_flight():
    c, d = 2.6e-5, 2e-4
    r = identify(_synthetic_flight(c, d), LARGE)
    assert r.c == pytest.approx(c, rel=2e-3)
    assert not r.mass_normalised and r.vehicle.mass == LARGE.mass
    assert r.vehicle.k_f == pytest.approx(LARGE.mass * c, rel=2e-3)
    assert r.hover_thrust is None  # rad/s units: no relative thrust
    assert r.drag is not None and r.drag["time"] > 10
    assert r.drag["d_x"] == pytest.approx(LARGE.mass * d, rel=0.02)


def test_vehicle_file_round_trip(sample_result, tmp_path):
    p = write_vehicle_file(sample_result.vehicle, tmp_path / "v.toml", sample_result)
    v, ident = read_vehicle_file(p, with_identification=True)
    assert v == sample_result.vehicle and v.source == sample_result.vehicle.source
    assert ident["c"] == sample_result.c and ident["mass_normalised"] is True
    assert "MASS-NORMALISED" in p.read_text()
    assert read_vehicle_file(p) == v
    write_vehicle_file(LARGE, p)  # replaced atomically
    assert read_vehicle_file(p) == LARGE
    assert [f.name for f in tmp_path.iterdir()] == ["v.toml"]


def test_vehicle_file_errors(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("mass = [1,\n")
    with pytest.raises(ParameterError, match="invalid TOML"):
        read_vehicle_file(p)
    p.write_text('name = "x"\nmass = 1.0\nwingspan = 2.0\n')
    with pytest.raises(ParameterError, match="wingspan"):
        read_vehicle_file(p)
    with pytest.raises(ParameterError, match="cannot read"):
        read_vehicle_file(tmp_path / "missing.toml")
