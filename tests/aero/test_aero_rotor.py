"""Tests of aerowrench.aero.rotor (momentum theory; SI units; propeller frame thrust along -z_P)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerowrench.aero.rotor import (
    K_F_DEFAULT,
    K_INFLOW_DEFAULT,
    RHO_SEA_LEVEL,
    ROTOR_AREA_DEFAULT,
    ROTOR_RADIUS_DEFAULT,
    MotorPowerModel,
    axial_and_inplane_speed,
    hover_induced_velocity,
    hover_power,
    ideal_power,
    induced_velocity,
    inflow_thrust_gain,
    rotor_freestream_P,
    solve_induced_velocity,
    thrust_with_inflow,
)
from aerowrench.rotations import quat_from_rpy, quat_to_rotmat

RHO, A = RHO_SEA_LEVEL, ROTOR_AREA_DEFAULT


def _glauert_residual(v_i, v_h, V_c, V_xy):
    """Relative residual of v_i = v_h^2 / sqrt(V_xy^2 + (V_c + v_i)^2)."""
    return (v_i - v_h**2 / np.sqrt(V_xy**2 + (V_c + v_i) ** 2)) / v_i


# --------------------------------------------------------------------------- hover


def test_hover_induced_velocity_units_and_value():
    # 0.5 kg quadrotor, 4 rotors of R = 0.1 m: T = 1.226 N per rotor -> v_h ~ 4 m/s
    T = 0.5 * 9.81 / 4
    v_h = hover_induced_velocity(T, RHO, A)
    assert v_h == pytest.approx(math.sqrt(T / (2 * RHO * A)))
    assert v_h == pytest.approx(3.99, abs=0.01)
    # the seed paper's T / sqrt(2 rho A) is not even a velocity: it scales as T, not sqrt(T)
    assert hover_induced_velocity(4 * T, RHO, A) == pytest.approx(2 * v_h)
    assert hover_power(T, RHO, A) == pytest.approx(T * v_h)
    np.testing.assert_allclose(hover_induced_velocity(np.zeros(3), RHO, A), 0.0)
    with pytest.raises(ValueError, match="thrust"):
        hover_induced_velocity(-1.0, RHO, A)
    with pytest.raises(ValueError, match="rho"):
        hover_induced_velocity(1.0, 0.0, A)
    with pytest.raises(ValueError, match="area"):
        hover_induced_velocity(1.0, RHO, -A)


# --------------------------------------------------------------------------- induced velocity


def test_spec_forward_flight_figures():
    # SPEC §5: v_h = 4 m/s, level forward flight: v_i/v_h = 0.94, 0.79, 0.49 at 2, 4, 8 m/s
    V_xy = np.array([2.0, 4.0, 8.0])
    ratio = solve_induced_velocity(4.0, 0.0, V_xy) / 4.0
    np.testing.assert_allclose(ratio, [0.94, 0.79, 0.49], atol=0.01)
    # ...and so the ideal power at constant thrust falls with airspeed
    assert np.all(np.diff(ratio) < 0)


def test_induced_velocity_through_propeller_frame():
    T = 1.226
    v_h = float(hover_induced_velocity(T, RHO, A))
    # 5 m/s edgewise; 2 m/s climb; hover
    v_inf_P = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, -2.0], [0.0, 0.0, 0.0]])
    v = induced_velocity(T, v_inf_P, RHO, A)
    assert v.shape == (3,)
    assert v[0] == pytest.approx(float(solve_induced_velocity(v_h, 0.0, 5.0)))
    assert v[1] == pytest.approx(-1.0 + math.sqrt(1.0 + v_h**2))  # V_c = +2: climb
    assert v[2] == pytest.approx(v_h)
    V_c, V_xy = axial_and_inplane_speed(v_inf_P)
    np.testing.assert_allclose(V_c, [0.0, 2.0, 0.0])
    np.testing.assert_allclose(V_xy, [5.0, 0.0, 0.0])


@given(
    v_h=st.floats(0.5, 15.0),
    V_c=st.floats(0.0, 30.0),
)
def test_axial_climb_closed_form(v_h, V_c):
    v = solve_induced_velocity(v_h, V_c, 0.0)
    expected = -V_c / 2 + math.sqrt((V_c / 2) ** 2 + v_h**2)
    assert v == pytest.approx(expected, rel=1e-10)


def test_axial_descent_branches():
    v_h = 4.0
    # vortex-ring region -2 v_h < V_c < 0: the helicopter branch continued (unique root)
    V_c = np.array([-1.0, -4.0, -6.0, -7.9])
    np.testing.assert_allclose(
        solve_induced_velocity(v_h, V_c, 0.0), -V_c / 2 + np.sqrt(V_c**2 / 4 + v_h**2), rtol=1e-10
    )
    # windmill-brake state V_c < -2 v_h: the windmill root, v_i = -V_c/2 - sqrt(V_c^2/4 - v_h^2)
    V_c = np.array([-8.5, -10.0, -20.0, -50.0])
    v = solve_induced_velocity(v_h, V_c, 0.0)
    np.testing.assert_allclose(v, -V_c / 2 - np.sqrt(V_c**2 / 4 - v_h**2), rtol=1e-9)
    assert np.all(V_c + 2 * v < 0)  # flow up through the whole stream tube
    assert np.all(ideal_power(1.0, v, V_c) < 0)  # the rotor extracts power


def test_induced_velocity_zero_thrust_and_shapes():
    np.testing.assert_array_equal(solve_induced_velocity(0.0, [1.0, -3.0], [0.0, 5.0]), 0.0)
    out = solve_induced_velocity(np.full((2, 4), 3.0), np.zeros(4), np.linspace(0, 6, 4))
    assert out.shape == (2, 4)
    with pytest.raises(ValueError, match="v_h"):
        solve_induced_velocity(-1.0, 0.0, 0.0)


@settings(max_examples=300, deadline=None)
@given(
    v_h=st.floats(0.05, 20.0),
    V_c=st.floats(-40.0, 40.0),
    V_xy=st.floats(0.0, 40.0),
)
def test_induced_velocity_solves_its_equation(v_h, V_c, V_xy):
    v = solve_induced_velocity(v_h, V_c, V_xy)
    assert v > 0
    assert abs(_glauert_residual(v, v_h, V_c, V_xy)) < 1e-9


def test_induced_velocity_vectorised_random_batch():
    rng = np.random.default_rng(0)
    n = 20000
    v_h = rng.uniform(0.05, 20.0, n)
    V_c = rng.uniform(-40.0, 40.0, n)
    V_xy = rng.uniform(0.0, 40.0, n) * (rng.uniform(size=n) > 0.2)  # some exactly axial
    v = solve_induced_velocity(v_h, V_c, V_xy)
    assert np.all(v > 0)
    assert np.max(np.abs(_glauert_residual(v, v_h, V_c, V_xy))) < 1e-9
    # one call equals element-wise calls (no cross-talk between elements)
    idx = rng.integers(0, n, 20)
    for i in idx:
        assert float(solve_induced_velocity(v_h[i], V_c[i], V_xy[i])) == pytest.approx(v[i], rel=1e-12)


def test_branch_rule_against_quartic_roots():
    """Documented branch: the smallest root where there are three, else the unique one.

    With x = v_i/v_h, c = V_c/v_h, mu = V_xy/v_h the positive roots of Glauert's equation
    are the positive real roots of x^4 + 2c x^3 + (c^2 + mu^2) x^2 - 1 = 0.
    """
    rng = np.random.default_rng(5)
    n = 1500
    c = rng.uniform(-6.0, 3.0, n)
    mu = rng.uniform(0.0, 1.0, n) ** 2  # three roots need small mu
    x = solve_induced_velocity(1.0, c, mu)
    n_three = 0
    for i in range(n):
        r = np.roots([1.0, 2 * c[i], c[i] ** 2 + mu[i] ** 2, 0.0, -1.0])
        real = np.sort(r[(np.abs(r.imag) < 1e-7) & (r.real > 0)].real)
        if real.size >= 3:
            n_three += 1
            expected = real[0]
        else:
            expected = real[-1]
        assert x[i] == pytest.approx(expected, rel=1e-6)
    assert n_three > 100  # the windmill-brake region was exercised


def test_level_flight_continuous_and_monotone():
    V_xy = np.linspace(0.0, 20.0, 2001)
    v = solve_induced_velocity(4.0, 0.0, V_xy)
    assert np.all(np.diff(v) < 0)
    assert np.max(np.abs(np.diff(v))) < 0.01  # no jumps
    # high speed: v_i -> v_h^2 / V_xy (Glauert's high-speed limit)
    assert v[-1] == pytest.approx(16.0 / 20.0, rel=0.01)


def test_rotor_freestream_P():
    # hover in a 3 m/s north wind blowing south (air moves -x), yawed 90 deg, yaw rate 1 rad/s
    q = quat_from_rpy(np.array([0.0, 0.0, math.pi / 2]))
    R_WB = quat_to_rotmat(q)
    v_r_W = np.array([0.0, 0.0, 0.0]) - np.array([-3.0, 0.0, 0.0])
    w_B = np.array([0.0, 0.0, 1.0])
    r = np.array([[0.2, 0.0, -0.05], [0.0, 0.2, -0.05]])
    v = rotor_freestream_P(v_r_W, R_WB, w_B, r)
    v_r_B = R_WB.T @ v_r_W
    np.testing.assert_allclose(v_r_B, [0.0, -3.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(v, v_r_B + np.cross(w_B, r), atol=1e-12)
    # tilted rotor: R_BP rotates the hub velocity into P
    R_BP = np.stack([np.eye(3), quat_to_rotmat(quat_from_rpy(np.array([0.3, 0.0, 0.0])))])
    vp = rotor_freestream_P(v_r_W, R_WB, w_B, r, R_BP)
    np.testing.assert_allclose(vp[1], R_BP[1].T @ v[1], atol=1e-12)
    # batched attitude (5,) x rotors (2,)
    vb = rotor_freestream_P(np.tile(v_r_W, (5, 1)), np.tile(R_WB, (5, 1, 1)), np.tile(w_B, (5, 1)), r)
    assert vb.shape == (5, 2, 3)


def test_ideal_power():
    T, v_h = 1.226, float(hover_induced_velocity(1.226, RHO, A))
    assert ideal_power(T, v_h, 0.0) == pytest.approx(float(hover_power(T, RHO, A)))
    # level forward flight at constant thrust: P_a/P_h = v_i/v_h
    v = solve_induced_velocity(v_h, 0.0, 8.0)
    assert ideal_power(T, v, 0.0) / (T * v_h) == pytest.approx(float(v / v_h))


# --------------------------------------------------------------------------- thrust with inflow


def test_inflow_gain_default():
    k = inflow_thrust_gain(RHO, ROTOR_RADIUS_DEFAULT, 0.10, 5.5)
    assert float(k) == pytest.approx(RHO * A * 0.1 * 0.10 * 5.5 / 4)
    assert K_INFLOW_DEFAULT == pytest.approx(float(k))


def test_thrust_with_inflow_reduces_to_hover():
    w = np.array([300.0, 469.0, 800.0])
    T, v = thrust_with_inflow(w, np.zeros(3))
    np.testing.assert_allclose(T, K_F_DEFAULT * w**2, rtol=1e-12)
    np.testing.assert_allclose(v, w * math.sqrt(K_F_DEFAULT / (2 * RHO * A)), rtol=1e-12)
    # no inflow sensitivity: constant k_f w^2 whatever the freestream
    T0, _ = thrust_with_inflow(469.0, np.array([5.0, 0.0, -3.0]), k_inflow=0.0)
    assert float(T0) == pytest.approx(K_F_DEFAULT * 469.0**2, rel=1e-12)
    # spin direction (sign of omega) does not matter
    Tm, _ = thrust_with_inflow(-469.0, np.array([2.0, 0.0, -1.0]))
    Tp, _ = thrust_with_inflow(469.0, np.array([2.0, 0.0, -1.0]))
    assert float(Tm) == float(Tp)


def test_thrust_with_inflow_physics():
    w = 469.0
    T0 = K_F_DEFAULT * w**2
    V_c = np.array([0.0, 1.0, 2.0, 5.0])
    T_climb, _ = thrust_with_inflow(w, np.stack([np.zeros(4), np.zeros(4), -V_c], -1))
    assert np.all(np.diff(T_climb) < 0)  # less thrust in climb at fixed rotor speed
    V_x = np.array([0.0, 2.0, 5.0, 10.0])
    T_fwd, v_fwd = thrust_with_inflow(w, np.stack([V_x, np.zeros(4), np.zeros(4)], -1))
    assert np.all(np.diff(T_fwd) > 0)  # translational lift
    assert np.all(np.diff(v_fwd) < 0)
    # zero thrust at an advance ratio J = V/(n D) typical of P/D ~ 0.55 propellers
    V = np.linspace(0.0, 15.0, 3001)
    T, _ = thrust_with_inflow(w, np.stack([0 * V, 0 * V, -V], -1))
    V_zero = V[np.argmax(T <= 1e-9)]
    J = V_zero / (w / (2 * math.pi) * 2 * ROTOR_RADIUS_DEFAULT)
    assert 0.5 < J < 0.7
    assert np.all(T >= 0.0)
    assert T[0] == pytest.approx(T0)


def _bem_residual(w, v_inf, T, v):
    V_c, _ = axial_and_inplane_speed(v_inf)
    T0 = K_F_DEFAULT * w**2
    v_h0 = w * math.sqrt(K_F_DEFAULT / (2 * RHO * A))
    return float(T) - max(T0 - K_INFLOW_DEFAULT * w * (V_c + float(v) - v_h0), 0.0)


def _v_jumps_at(T, v_inf, w):
    """True if the momentum-theory v_i(T) is discontinuous at T (the branch switch)."""
    v_lo = induced_velocity(float(T) * (1 - 1e-9), v_inf, RHO, A)
    v_hi = induced_velocity(float(T) * (1 + 1e-9), v_inf, RHO, A)
    return float(v_hi - v_lo) > 0.1 * w * math.sqrt(K_F_DEFAULT / (2 * RHO * A))


@settings(max_examples=150, deadline=None)
@given(
    w=st.floats(100.0, 1000.0),
    vx=st.floats(-15.0, 15.0),
    vy=st.floats(-15.0, 15.0),
    vz=st.floats(-6.0, 6.0),
)
def test_thrust_with_inflow_self_consistent(w, vx, vy, vz):
    v_inf = np.array([vx, vy, vz])
    T, v = thrust_with_inflow(w, v_inf)
    T0 = K_F_DEFAULT * w**2
    assert T >= 0.0
    if T > 0:
        assert float(v) == pytest.approx(float(induced_velocity(T, v_inf, RHO, A)), rel=1e-12)
    res = _bem_residual(w, v_inf, T, v)
    # either the blade-element and momentum thrusts agree, or T sits at the documented
    # branch switch of v_i (descent through the vortex-ring / windmill transition)
    assert abs(res) <= 1e-9 * T0 or _v_jumps_at(T, v_inf, w)


def test_thrust_with_inflow_at_branch_switch():
    # slow rotor (v_h0 = 0.85 m/s) descending axially at 3 m/s: v_i(T) jumps across the
    # self-consistent value; the solver returns the switching thrust instead of stalling
    w, v_inf = 100.0, np.array([0.0, 0.0, 3.0])
    T, v = thrust_with_inflow(w, v_inf)
    assert _v_jumps_at(T, v_inf, w)
    v_h = float(hover_induced_velocity(T, RHO, A))
    assert -3.0 / v_h == pytest.approx(-2.0, abs=1e-6)  # axial fold at V_c = -2 v_h
    # a little faster descent is cleanly in the windmill-brake state: consistent again
    T2, v2 = thrust_with_inflow(w, np.array([0.0, 0.0, 6.0]))
    assert abs(_bem_residual(w, np.array([0.0, 0.0, 6.0]), T2, v2)) <= 1e-9 * K_F_DEFAULT * w**2


def test_thrust_with_inflow_batched():
    rng = np.random.default_rng(1)
    w = rng.uniform(300, 700, (6, 4))
    v_inf = rng.normal(0, 3, (6, 4, 3))
    T, v = thrust_with_inflow(w, v_inf)
    assert T.shape == v.shape == (6, 4)
    T11, _ = thrust_with_inflow(w[1, 1], v_inf[1, 1])
    assert float(T11) == pytest.approx(T[1, 1], rel=1e-12)


# --------------------------------------------------------------------------- electrical power


def test_motor_power_model():
    m = MotorPowerModel()
    assert m.eta == pytest.approx(0.55 * 0.75)
    P_a = np.array([0.0, 4.9, 10.0])
    P_el = m.electrical_power(P_a)
    np.testing.assert_allclose(P_el, P_a / (0.55 * 0.75) + 0.5)
    np.testing.assert_allclose(m.aerodynamic_power(P_el), P_a, atol=1e-12)
    # windmilling: no regeneration, idle power only
    assert float(m.electrical_power(-3.0)) == pytest.approx(0.5)
    # a 0.5 kg quad in hover draws ~50 W
    T = 0.5 * 9.81 / 4
    assert 4 * float(m.electrical_power(hover_power(T, RHO, A))) == pytest.approx(50.0, rel=0.1)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"eta_prop": 0.0}, "eta_prop"),
        ({"eta_prop": 1.2}, "eta_prop"),
        ({"eta_motor": -0.1}, "eta_motor"),
        ({"eta_motor": "a"}, "eta_motor"),
        ({"p_idle": -1.0}, "p_idle"),
        ({"p_idle": float("inf")}, "p_idle"),
    ],
)
def test_motor_power_model_validation(kwargs, field):
    with pytest.raises(ValueError, match=field):
        MotorPowerModel(**kwargs)
