"""Vehicle parameters, presets, rotor model and allocation (SPEC §2)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerowrench.errors import ParameterError
from aerowrench.vehicle import (
    PRESETS,
    SEED,
    VehicleParams,
    allocate,
    get_preset,
    quad_geometry,
    rotor_wrench,
)

PRESET_NAMES = sorted(PRESETS)


def _custom(**kw) -> VehicleParams:
    pos, spin = quad_geometry(0.2, "x")
    base = dict(
        name="custom", mass=1.0, inertia=((0.01, 0, 0), (0, 0.02, 0), (0, 0, 0.025)),
        rotor_positions=pos, rotor_spin=spin, k_f=6e-6, k_m=1e-7, rotor_radius=0.1,
        omega_min=0.0, omega_max=1000.0,
    )
    base.update(kw)
    return VehicleParams(**base)


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_hover_thrust_is_weight(name):
    v = get_preset(name)
    om, sat = allocate(np.asarray(v.hover_thrust), np.zeros(3), v)
    assert not sat
    f_B, m_B = rotor_wrench(om, v)
    mg = v.mass * v.g
    # thrust = m g to 1e-9 relative, no torque (1e-9 of m g times the arm scale), no side force
    assert abs(-f_B[2] - mg) <= 1e-9 * mg, f"{name}: hover thrust {-f_B[2]} vs m g {mg}"
    np.testing.assert_array_equal(f_B[:2], 0.0)
    arm = float(np.max(np.linalg.norm(v.r_B, axis=1)))
    np.testing.assert_allclose(m_B, 0.0, atol=1e-9 * mg * arm, err_msg=f"{name}: hover torque")
    assert np.all((om >= v.omega_min) & (om <= v.omega_max))
    assert v.hover_thrust == pytest.approx(mg, rel=1e-15)


def test_seed_preset_numbers():
    # SPEC §2: seed m = 0.5 kg, arm 0.25 m, J = diag(0.0019, 0.0019, 0.0033), Hummingbird k_f, k_m
    assert SEED.mass == 0.5
    np.testing.assert_allclose(np.linalg.norm(SEED.r_B[:, :2], axis=1), 0.25, rtol=1e-15)
    np.testing.assert_array_equal(SEED.J, np.diag([0.0019, 0.0019, 0.0033]))
    assert (SEED.k_f, SEED.k_m, SEED.rotor_radius) == (5.57e-6, 1.36e-7, 0.10)
    # equal rotors at hover: omega_h = sqrt(m g / (n k_f))
    assert SEED.hover_omega == pytest.approx(np.sqrt(0.5 * 9.81 / (4 * 5.57e-6)), rel=1e-15)
    large = get_preset("large")
    assert large.mass == 1.5 and large.k_f == 5.84e-6 and large.omega_max == 1100.0
    assert (large.tau_motor_up, large.tau_motor_down) == (0.0125, 0.025)


@settings(max_examples=200, deadline=None)
@given(
    st.sampled_from(PRESET_NAMES),
    st.floats(0.6, 1.6),  # thrust as a fraction of the weight
    st.tuples(*[st.floats(-1.0, 1.0)] * 3),  # torque as a fraction of a small authority
)
def test_allocation_round_trip_inside_limits(name, tf, mf):
    v = get_preset(name)
    T = tf * v.hover_thrust
    arm = float(np.max(np.linalg.norm(v.r_B, axis=1)))
    # a torque the rotors can make without leaving their limits: 5 % of hover thrust on an arm
    # (roll/pitch), 5 % of hover reaction torque (yaw)
    m = np.array(mf) * np.array([0.05 * T * arm / 2, 0.05 * T * arm / 2,
                                 0.05 * v.k_m * v.n_rotors * v.hover_omega**2])
    om, sat = allocate(np.asarray(T), m, v)
    assert not sat
    f_B, m_B = rotor_wrench(om, v)
    assert abs(-f_B[2] - T) <= 1e-9 * T, "thrust round trip (1e-9 relative)"
    np.testing.assert_allclose(m_B, m, atol=1e-9 * T * arm, err_msg="torque round trip")


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_saturation_keeps_limits_and_reports(name):
    v = get_preset(name)
    rng = np.random.default_rng(0)
    T = np.array([0.0, 10 * v.max_thrust, v.hover_thrust, v.hover_thrust])
    m = np.array([[0, 0, 0], [0, 0, 0], [50 * v.hover_thrust, 0, 0], [0, 0, 1e3]], dtype=float)
    om, sat = allocate(T, m, v)
    assert om.shape == (4, v.n_rotors)
    assert sat.tolist() == [v.omega_min > 0, True, True, True]
    assert np.all(om >= v.omega_min - 1e-12) and np.all(om <= v.omega_max + 1e-12)
    # random huge commands are always inside the limits
    T = rng.uniform(-2, 3, 100) * v.max_thrust
    m = rng.normal(0, 10, (100, 3))
    om, sat = allocate(T, m, v)
    assert np.all(om >= v.omega_min - 1e-12) and np.all(om <= v.omega_max + 1e-12)
    assert sat.shape == (100,)


def test_saturation_sacrifices_yaw_first():
    v = SEED
    T = v.hover_thrust
    om, sat = allocate(np.asarray(T), np.array([0.0, 0.0, 10.0]), v)  # far beyond yaw authority
    assert sat
    f_B, m_B = rotor_wrench(om, v)
    # yaw scaled down (to zero if needed); thrust, roll and pitch kept exactly
    assert abs(-f_B[2] - T) <= 1e-9 * T
    np.testing.assert_allclose(m_B[:2], 0.0, atol=1e-12)
    assert 0 < m_B[2] < 10.0


def test_batch_allocation_equals_single():
    v = get_preset("heavy")
    rng = np.random.default_rng(3)
    T = rng.uniform(0.5, 1.5, (2, 3)) * v.hover_thrust
    m = rng.normal(0, 0.3, (2, 3, 3))
    om, sat = allocate(T, m, v)
    for i in range(2):
        for j in range(3):
            o1, s1 = allocate(T[i, j], m[i, j], v)
            np.testing.assert_array_equal(om[i, j], o1)
            assert sat[i, j] == s1


@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(mass=-0.5), "VehicleParams.mass"),
        (dict(mass=0.0), "VehicleParams.mass"),
        (dict(mass=float("nan")), "VehicleParams.mass"),
        (dict(inertia=((0.01, 0.001, 0), (0, 0.02, 0), (0, 0, 0.025))), "VehicleParams.inertia"),
        (dict(inertia=((0.01, 0, 0), (0, -0.02, 0), (0, 0, 0.025))), "VehicleParams.inertia"),
        (dict(inertia=((0.01, 0, 0), (0, 0.01, 0), (0, 0, 0.03))), "VehicleParams.inertia"),
        (dict(inertia=((0.01, 0, 0), (0, 0.01, 0))), "VehicleParams.inertia"),
        (dict(omega_min=1000.0), "VehicleParams.omega_min"),
        (dict(omega_min=1200.0), "VehicleParams.omega_min"),
        (dict(omega_min=-1.0), "VehicleParams.omega_min"),
        (dict(omega_max=100.0), "VehicleParams.omega_max"),  # 4·6e-6·100² = 0.24 N < 9.81 N
        (dict(rotor_spin=(1, -1, 2, -1)), "VehicleParams.rotor_spin"),
        (dict(rotor_spin=(1, -1, 0, -1)), "VehicleParams.rotor_spin"),
        (dict(rotor_spin=(1, -1, 1)), "VehicleParams.rotor_spin"),
        (dict(rotor_positions=((0.2, 0, 0), (0, 0.2, 0), (-0.2, 0, 0)), rotor_spin=(1, -1, 1)),
         "VehicleParams.rotor_positions"),
        (dict(rotor_spin=(1, 1, 1, 1)), "VehicleParams.rotor_positions"),  # no yaw authority
        (dict(k_f=0.0), "VehicleParams.k_f"),
        (dict(tau_motor_up=-0.01), "VehicleParams.tau_motor_up"),
    ],
)
def test_invalid_values_raise_naming_the_field(kw, field):
    with pytest.raises(ParameterError) as ei:
        _custom(**kw)
    assert ei.value.field == field
    assert field in str(ei.value)


def test_triangle_inequality_boundary():
    # a flat plate, J_z = J_x + J_y, is a real body; beyond it by less than 2 % (rounded published
    # figures: RotorPy's Crazyflie by 1 %) is accepted with a warning; by more, refused
    _custom(inertia=((0.01, 0, 0), (0, 0.02, 0), (0, 0, 0.03)))
    with pytest.warns(UserWarning, match=r"triangle inequality by 0.33 %"):
        _custom(inertia=((0.01, 0, 0), (0, 0.02, 0), (0, 0, 0.0301)))
    with pytest.warns(UserWarning, match="triangle"):
        _custom(inertia=((0.01, 0, 0), (0, 0.02, 0), (0, 0, 0.0306)))  # 1.96 %
    with pytest.raises(ParameterError, match="triangle inequality by 2.3 %"):
        _custom(inertia=((0.01, 0, 0), (0, 0.02, 0), (0, 0, 0.0307)))


def test_symmetric_non_diagonal_inertia_accepted():
    v = _custom(inertia=((0.01, 0.001, 0.0), (0.001, 0.02, 0.0), (0.0, 0.0, 0.025)))
    assert np.allclose(v.J, v.J.T)


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_to_dict_from_dict_round_trip(name):
    v = get_preset(name)
    d = v.to_dict()
    v2 = VehicleParams.from_dict(d)
    assert v2 == v
    assert v2.source == v.source
    np.testing.assert_array_equal(v2.allocation_matrix, v.allocation_matrix)
    import json

    assert VehicleParams.from_dict(json.loads(json.dumps(d))) == v


def test_from_dict_errors_name_fields():
    d = SEED.to_dict()
    d["massa"] = 1.0
    with pytest.raises(ParameterError, match="massa"):
        VehicleParams.from_dict(d)
    d = SEED.to_dict()
    del d["inertia"]
    with pytest.raises(ParameterError) as ei:
        VehicleParams.from_dict(d)
    assert ei.value.field == "VehicleParams.inertia"
    d = SEED.to_dict()
    d["mass"] = -2.0
    with pytest.raises(ParameterError) as ei:
        VehicleParams.from_dict(d)
    assert ei.value.field == "VehicleParams.mass"


def test_replace_revalidates():
    with pytest.raises(ParameterError) as ei:
        dataclasses.replace(SEED, mass=-1.0)
    assert ei.value.field == "VehicleParams.mass"
    with pytest.raises(ParameterError) as ei:
        dataclasses.replace(SEED, omega_max=100.0)
    assert ei.value.field in ("VehicleParams.omega_min", "VehicleParams.omega_max")
    v = dataclasses.replace(SEED, mass=0.6)
    assert v.mass == 0.6 and v.hover_thrust == pytest.approx(0.6 * 9.81)
    assert SEED.mass == 0.5  # frozen original untouched


def test_presets_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        SEED.mass = 1.0  # type: ignore[misc]


def test_unknown_preset():
    with pytest.raises(ParameterError, match="seed"):
        get_preset("nope")


def test_rotor_wrench_closed_form():
    # '+' seed layout: rotor 0 front (x = +0.25), 1 right, 2 back, 3 left (FRD)
    v = SEED
    om = np.array([500.0, 400.0, 300.0, 450.0])
    f_B, m_B = rotor_wrench(om, v)
    T = v.k_f * om**2
    assert f_B[2] == pytest.approx(-T.sum(), rel=1e-14)
    # roll: (r × (0, 0, -T))_x = -y·T, so the right rotor (y > 0) rolls left (negative)
    assert m_B[0] == pytest.approx(-0.25 * T[1] + 0.25 * T[3], rel=1e-12)
    assert m_B[1] == pytest.approx(0.25 * T[0] - 0.25 * T[2], rel=1e-12)
    assert m_B[2] == pytest.approx(v.k_m * (om[0] ** 2 - om[1] ** 2 + om[2] ** 2 - om[3] ** 2),
                                   rel=1e-12)
    # r × (0, 0, -T) by numpy agrees
    m_cross = np.cross(v.r_B, np.column_stack([0 * T, 0 * T, -T])).sum(0)
    np.testing.assert_allclose(m_B[:2], m_cross[:2], rtol=1e-12)
