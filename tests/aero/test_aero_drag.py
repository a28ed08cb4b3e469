"""Tests of aerowrench.aero.drag (body FRD / world NED, SI units)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from aerowrench.aero.drag import (
    A_D_DEFAULT,
    CD_AREA_BODY_DEFAULT,
    D_XY_ROTOR_DEFAULT,
    body_drag_W,
    rotor_drag_B,
    rotor_drag_per_rotor_B,
    rotor_drag_wrench_B,
    rotor_hub_velocity_B,
)

vec3 = arrays(np.float64, 3, elements=st.floats(-20.0, 20.0))
omega4 = arrays(np.float64, 4, elements=st.floats(0.0, 1000.0))


def _x_quad(arm: float, h: float) -> np.ndarray:
    """Hubs of an X quadrotor at distance ``arm`` from the CoM, height ``h`` (z_B, FRD)."""
    a = arm / math.sqrt(2)
    return np.array([[a, a, h], [-a, a, h], [-a, -a, h], [a, -a, h]])


def test_defaults():
    assert D_XY_ROTOR_DEFAULT == pytest.approx(8.06428e-5)
    np.testing.assert_array_equal(A_D_DEFAULT, [8.06428e-5, 8.06428e-5, 0.0])
    assert not A_D_DEFAULT.flags.writeable
    assert CD_AREA_BODY_DEFAULT > 0


def test_rotor_drag_closed_form():
    omega = np.array([400.0, 450.0, 500.0, 550.0])
    A_d = np.array([1e-4, 2e-4, 3e-4])
    v = np.array([2.0, -1.0, 0.5])
    f = rotor_drag_B(omega, v, A_d)
    np.testing.assert_allclose(f, -1900.0 * A_d * v)
    # spin direction (sign) is ignored
    np.testing.assert_allclose(rotor_drag_B(omega * [1, -1, 1, -1], v, A_d), f)
    # batched
    fb = rotor_drag_B(np.tile(omega, (3, 1)), np.tile(v, (3, 1)), A_d)
    assert fb.shape == (3, 3)
    with pytest.raises(ValueError, match="A_d"):
        rotor_drag_B(omega, v, [-1e-4, 0, 0])
    with pytest.raises(ValueError, match="A_d"):
        rotor_drag_B(omega, v, [1e-4, 0])


@given(omega=omega4, v=vec3)
def test_rotor_drag_dissipative(omega, v):
    f = rotor_drag_B(omega, v)
    assert float(f @ v) <= 0.0


def test_wrench_symmetric_hubs_closed_form():
    """Symmetric hubs at height h, w = 0: force = lumped; torque = (0, 0, h) x f only."""
    h = -0.05  # hubs 5 cm above the CoM (FRD z is down)
    r = _x_quad(0.25, h)
    omega = np.full(4, 469.0)
    A_d = np.array([8e-5, 8e-5, 2e-5])
    v = np.array([3.0, -2.0, 0.7])
    f, m = rotor_drag_wrench_B(omega, v, np.zeros(3), r, A_d)
    f_lumped = rotor_drag_B(omega, v, A_d)
    np.testing.assert_allclose(f, f_lumped, rtol=1e-12)
    np.testing.assert_allclose(m, np.cross([0.0, 0.0, h], f_lumped), atol=1e-15)
    np.testing.assert_allclose(m, [-h * f_lumped[1], h * f_lumped[0], 0.0], atol=1e-15)
    # hubs in the CoM plane: the in-plane airspeed gives no torque at all
    f0, m0 = rotor_drag_wrench_B(omega, v * [1, 1, 0], np.zeros(3), _x_quad(0.25, 0.0), A_d)
    np.testing.assert_allclose(m0, 0.0, atol=1e-15)


def test_wrench_unequal_rotor_speeds_give_torque():
    r = _x_quad(0.25, 0.0)
    omega = np.array([500.0, 400.0, 500.0, 400.0])  # unequal, e.g. yawing
    f, m = rotor_drag_wrench_B(omega, [0.0, 0.0, 1.0], np.zeros(3), r, [0.0, 0.0, 1e-4])
    # axial drag at hubs in the plane: torque = sum r_i x f_i with f_i along z
    expected = sum(np.cross(r[i], [0.0, 0.0, -omega[i] * 1e-4]) for i in range(4))
    np.testing.assert_allclose(m, expected, atol=1e-15)
    np.testing.assert_allclose(f, [0.0, 0.0, -1800.0 * 1e-4])


def test_wrench_body_rates_and_broadcasting():
    r = _x_quad(0.2, -0.03)
    w_B = np.array([0.0, 0.0, 2.0])  # yaw rate: hubs move tangentially
    v_hub = rotor_hub_velocity_B(np.zeros(3), w_B, r)
    np.testing.assert_allclose(v_hub, np.cross(w_B, r))
    f, m = rotor_drag_wrench_B(np.full(4, 450.0), np.zeros(3), w_B, r)
    np.testing.assert_allclose(f, 0.0, atol=1e-15)  # tangential drags cancel
    assert m[2] < 0.0  # and oppose the yaw rate
    # per-rotor function: shapes and sum
    fi = rotor_drag_per_rotor_B(np.full(4, 450.0), v_hub)
    assert fi.shape == (4, 3)
    np.testing.assert_allclose(np.cross(r, fi).sum(0), m)
    # batch (5, 4) rotors
    rng = np.random.default_rng(0)
    fb, mb = rotor_drag_wrench_B(
        rng.uniform(300, 600, (5, 4)), rng.normal(size=(5, 3)), rng.normal(size=(5, 3)), r
    )
    assert fb.shape == mb.shape == (5, 3)


@settings(max_examples=200, deadline=None)
@given(omega=omega4, v=vec3, w=arrays(np.float64, 3, elements=st.floats(-10.0, 10.0)))
def test_wrench_dissipative(omega, v, w):
    """Power of the drag wrench on the body, f . v_r + m . w_B, is never positive."""
    f, m = rotor_drag_wrench_B(omega, v, w, _x_quad(0.25, -0.04), [1e-4, 1.5e-4, 3e-5])
    assert float(f @ v + m @ w) <= 1e-12


def test_body_drag_closed_form():
    v = np.array([3.0, 4.0, 0.0])  # |v| = 5
    f = body_drag_W(v, rho=1.2, cd_area=0.01)
    np.testing.assert_allclose(f, -0.5 * 1.2 * 0.01 * 5.0 * v)
    np.testing.assert_allclose(f, [-0.09, -0.12, 0.0])
    np.testing.assert_allclose(body_drag_W(np.zeros(3)), 0.0)
    assert body_drag_W(np.ones((7, 3))).shape == (7, 3)
    with pytest.raises(ValueError, match="rho"):
        body_drag_W(v, rho=0.0)
    with pytest.raises(ValueError, match="cd_area"):
        body_drag_W(v, cd_area=-1.0)


@given(v=vec3)
def test_body_drag_opposes_airspeed(v):
    f = body_drag_W(v)
    speed = np.linalg.norm(v)
    assert float(f @ v) <= 0.0
    # exactly anti-parallel, quadratic magnitude
    np.testing.assert_allclose(np.cross(f, v), 0.0, atol=1e-12)
    assert np.linalg.norm(f) == pytest.approx(0.5 * 1.225 * CD_AREA_BODY_DEFAULT * speed**2, abs=1e-12)
