"""The built-in plant with aerodynamics (SPEC §5): kernel against the numpy physics, closed forms.

Frames and units as everywhere (SI, NED / FRD, quaternions (w, x, y, z)). The numba
aerodynamics of :mod:`aerowrench.plant.dynamics` is checked against the colleague's numpy
functions of :mod:`aerowrench.aero` (momentum theory, rotor and body drag), against
closed forms (hover power, the SPEC's forward-flight induced velocities, a steady tilt
in wind), and the default plant (``aero=None``) against the rigid body's closed forms.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from aerowrench.aero.drag import body_drag_W, rotor_drag_wrench_B
from aerowrench.aero.params import AERO_PRESETS, AeroParams, aero_preset, equivalent_heave_drag
from aerowrench.aero.rotor import (
    MotorPowerModel,
    axial_and_inplane_speed,
    ideal_power,
    rotor_freestream_P,
    solve_induced_velocity,
    thrust_with_inflow,
)
from aerowrench.aero.wind import ConstantWind
from aerowrench.control.trajectories import Helix, Hover
from aerowrench.errors import ParameterError
from aerowrench.plant.dynamics import RigidBodyPlant, aero_truth, hover_state, integrate
from aerowrench.rotations import quat_from_rpy, quat_to_rotmat
from aerowrench.sensors import PERFECT, REALISTIC, SensorModel
from aerowrench.sim.harness import SimConfig, simulate
from aerowrench.vehicle import PRESETS, SEED

EYE6 = np.eye(6)
X = ("x", "y", "z")
Q = ("w", "x", "y", "z")
AERO = aero_preset("seed")


def vec(log, base, comps=X):
    return log[[f"{base}_{c}" for c in comps]].to_numpy()


def reference_aero(v, a, x, om, W):
    """The plant's aerodynamics (dynamics module doc) in the numpy functions of aerowrench.aero."""
    R = quat_to_rotmat(x[:, 6:10])
    v_r_W = x[:, 3:6] - W
    vinf = rotor_freestream_P(v_r_W, R, x[:, 10:13], v.r_B)
    T, vi = thrust_with_inflow(om, vinf, v.k_f, a.k_inflow, a.rho, v.rotor_area)
    Vc, _ = axial_and_inplane_speed(vinf)
    v_r_B = np.einsum("kji,kj->ki", R, v_r_W)
    f_d, m_d = rotor_drag_wrench_B(om, v_r_B, x[:, 10:13], v.r_B, np.array(a.rotor_drag))
    fT = np.zeros(om.shape + (3,))
    fT[..., 2] = -(T - v.k_f * om**2)
    f_B = f_d + fT.sum(1)
    m_B = m_d + np.cross(v.r_B, fT).sum(1)
    Pa = ideal_power(T, vi, Vc)
    P_h0 = v.k_f * om**3 * np.sqrt(v.k_f / (2 * a.rho * v.rotor_area))
    m_B[:, 2] += np.sum(v.spin * (Pa - P_h0) / om, axis=1)
    f_W = np.einsum("kij,kj->ki", R, f_B) + body_drag_W(v_r_W, a.rho, a.cd_area)
    v_h = np.sqrt(T / (2 * a.rho * v.rotor_area))
    return {"thrust": T, "v_induced": vi, "aero_power": Pa, "f_aero_W": f_W, "m_aero_B": m_B,
            "normal_state": Vc > -1.5 * v_h}


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_numba_aerodynamics_matches_the_numpy_physics(name):
    """Random flight states (tilt, rates, airspeed up to ~10 m/s, rotor speeds ±30 %): thrust, induced
    velocity and power to 1e-6 relative, wrench to 1e-9 N / N·m, in the normal working state
    (V_c > -1.5 v_h, where the plant's warm-started Newton and the numpy solver's branch logic agree)."""
    v, a = PRESETS[name], aero_preset(name)
    rng = np.random.default_rng(7)
    K = 300
    x = np.zeros((K, 13))
    x[:, 3:6] = rng.normal(0.0, 3.0, (K, 3))
    x[:, 6:10] = quat_from_rpy(rng.normal(0.0, 0.3, (K, 3)))
    x[:, 10:13] = rng.normal(0.0, 2.0, (K, 3))
    om = v.hover_omega * (1.0 + rng.uniform(-0.3, 0.3, (K, v.n_rotors)))
    W = rng.normal(0.0, 4.0, (K, 3)) * np.array([1.0, 1.0, 0.3])
    got = aero_truth(v, a, x, om, W)
    ref = reference_aero(v, a, x, om, W)
    ok = ref["normal_state"]
    assert ok.mean() > 0.95
    for k in ("thrust", "v_induced", "aero_power"):
        np.testing.assert_allclose(got[k][ok], ref[k][ok], rtol=1e-6, atol=1e-9 * np.abs(ref[k]).max())
    rows = ok.all(1)
    np.testing.assert_allclose(got["f_aero_W"][rows], ref["f_aero_W"][rows], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got["m_aero_B"][rows], ref["m_aero_B"][rows], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got["power"], a.motor.electrical_power(got["aero_power"]), rtol=1e-12)


def test_aero_params_presets_and_validation():
    for name in PRESETS:
        a = aero_preset(name)
        assert a.name == name and len(a.source) > 50
        assert AeroParams.from_dict(a.to_dict()) == a
    assert set(AERO_PRESETS) == set(PRESETS)
    with pytest.raises(ParameterError, match="AeroParams.rho"):
        AeroParams(rho=0.0)
    with pytest.raises(ParameterError, match="AeroParams.rotor_drag"):
        AeroParams(rotor_drag=(1e-4, -1e-5, 0.0))
    with pytest.raises(ParameterError, match="AeroParams.cd_area"):
        AeroParams(cd_area=math.nan)
    with pytest.raises(ParameterError, match="AeroParams.motor"):
        AeroParams(motor=0.5)
    with pytest.raises(ParameterError, match="unknown field"):
        AeroParams.from_dict({"rho": 1.2, "drag": 1})
    with pytest.raises(ParameterError, match="aero"):
        aero_preset("nope")
    with pytest.raises(ParameterError, match="aero"):
        RigidBodyPlant(SEED, 1e-3, aero={"rho": 1.2})


def test_default_plant_is_the_rigid_body_closed_forms():
    """The default plant (no aerodynamics) against closed forms, not against another plant.

    1. Rotors held at 1.1× the hover speed from rest: thrust 1.21 m g up, so in NED
       ``a_z = g (1 - 1.21)``, ``z(t) = z0 + a_z t²/2``, ``v_z = a_z t``, no lateral motion or rotation
       (an aerodynamic plant would lose thrust to the climb's inflow). Measured error 4e-15 m
       (fixed-step RK4 is exact on a quadratic); tolerance 1e-12, float round-off.
    2. ``simulate`` on the default plant with perfect sensors, hovering at (0, 0, -1): the vehicle stays
       there (measured 9e-16 m) and the estimated external force is exactly 0.
    """
    S, T = 10, 1.0
    p = RigidBodyPlant(SEED, 1e-3)
    x0, om0 = hover_state(SEED, (0.0, 0.0, -1.0))
    p.reset(x0, 1.1 * om0)
    for _ in range(int(round(T / (S * 1e-3)))):
        p.step(1.1 * om0, np.zeros((S, 0, 3)), np.zeros((S, 0, 3)), np.zeros((0, 3)), np.zeros((S, 3)))
    a_z = SEED.g * (1.0 - 1.1**2)
    x = p.state
    np.testing.assert_allclose(x[0:3], [0.0, 0.0, -1.0 + 0.5 * a_z * T**2], atol=1e-12)
    np.testing.assert_allclose(x[3:6], [0.0, 0.0, a_z * T], atol=1e-12)
    np.testing.assert_allclose(x[6:10], [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(x[10:13], 0.0, atol=1e-12)
    np.testing.assert_allclose(p.rotor_speeds, 1.1 * om0, rtol=1e-12)
    r = simulate(SEED, Hover((0.0, 0.0, -1.0)), [], SimConfig(duration=1.0, sensors=PERFECT, seed=3),
                 noise_covariance=EYE6)
    np.testing.assert_allclose(vec(r.log, "true_p_W"), np.tile([0.0, 0.0, -1.0], (len(r.log), 1)), atol=1e-12)
    assert np.all(vec(r.log, "est_f_ext_W") == 0.0)


def test_default_plant_no_aero_columns_and_wind_needs_aero():
    cfg = SimConfig(duration=1.0, sensors=REALISTIC, seed=3)
    a = simulate(SEED, Helix(), [], cfg, noise_covariance=EYE6)
    for base in ("true_f_aero_W", "true_m_aero_B", "true_wind_W"):
        assert np.all(vec(a.log, base) == 0.0)
    assert not any(c.startswith(("true_power", "meas_power", "true_aero_power")) for c in a.log.columns)
    wind = ConstantWind(3.0, 0.0)
    with pytest.raises(ParameterError, match="wind"):
        simulate(SEED, Hover(), [], cfg, plant=RigidBodyPlant(SEED, 1e-3), wind=wind, noise_covariance=EYE6)
    with pytest.raises(ParameterError, match="aero"):
        simulate(SEED, Hover(), [], cfg, plant=RigidBodyPlant(SEED, 1e-3), aero=AERO, noise_covariance=EYE6)
    p = RigidBodyPlant(SEED, 1e-3)
    x0, om0 = hover_state(SEED)
    p.reset(x0, om0)
    tr = p.observe(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3), np.zeros(0, bool),
                   np.zeros(3))
    assert tr.power is None and tr.f_aero_W is None and tr.wind_W is None


def test_zero_wind_hover_equals_rigid_body_except_the_inflow_effect():
    """Hover in still air: the aerodynamic plant is the rigid body (1e-9); a climb of 1 m shows the
    documented inflow effect, thrust lost in the axial inflow, about d_z,eq·Σϖ·V_c (linearised)."""
    cfg = SimConfig(duration=2.0, sensors=PERFECT)
    ref = Hover((0.0, 0.0, -1.0))
    plain = simulate(SEED, ref, [], cfg, noise_covariance=EYE6)
    aero = simulate(SEED, ref, [], cfg, noise_covariance=EYE6, aero=AERO)
    for base, comps in (("true_p_W", X), ("true_v_W", X), ("true_q_WB", Q)):
        np.testing.assert_allclose(vec(aero.log, base, comps), vec(plain.log, base, comps), atol=1e-9)
    assert np.abs(vec(aero.log, "true_f_aero_W")).max() < 1e-9
    # climb 1 m: the aero plant's rotors lose thrust to the inflow, f_aero_z > 0 (down)
    climb = simulate(SEED, Hover((0.0, 0.0, -2.0)), [], SimConfig(duration=3.0, sensors=PERFECT,
                                                                   initial_position=(0.0, 0.0, -1.0)),
                     noise_covariance=EYE6, aero=AERO)
    L = climb.log
    V_c = -L["true_v_W_z"].to_numpy()
    k = int(np.argmax(V_c))
    assert V_c[k] > 0.3
    om_sum = L[[f"true_omega_{i}" for i in range(4)]].to_numpy()[k].sum()
    d_eq = equivalent_heave_drag(SEED.k_f, SEED.rotor_radius, AERO.k_inflow, SEED.hover_omega)
    expect = d_eq * om_sum * V_c[k] + 0.5 * AERO.rho * AERO.cd_area * V_c[k] ** 2
    assert L["true_f_aero_W_z"].iloc[k] == pytest.approx(expect, rel=0.1)


def test_steady_wind_tilt_matches_the_drag_closed_form():
    """6 m/s from 30°: the vehicle holds position leaning into the wind; its aerodynamic force is the
    closed form of the drag model at the steady state, and the tilt balances it."""
    wind = ConstantWind(6.0, math.radians(30.0))
    res = simulate(SEED, Hover((0.0, 0.0, -1.0)), [], SimConfig(duration=10.0, sensors=PERFECT),
                   noise_covariance=EYE6, wind=wind, aero=AERO)
    L = res.log.iloc[-1]
    x = np.concatenate([L[[f"true_p_W_{c}" for c in X]], L[[f"true_v_W_{c}" for c in X]],
                        L[[f"true_q_WB_{c}" for c in Q]], L[[f"true_w_B_{c}" for c in X]]]).astype(float)
    om = L[[f"true_omega_{i}" for i in range(4)]].to_numpy(float)
    assert np.linalg.norm(x[3:6]) < 1e-2 and np.linalg.norm(x[0:3] - [0, 0, -1]) < 2e-2
    W = wind.vector_W
    ref = reference_aero(SEED, AERO, x[None], om[None], W[None])
    f = L[[f"true_f_aero_W_{c}" for c in X]].to_numpy(float)
    np.testing.assert_allclose(f, ref["f_aero_W"][0], atol=1e-9)
    # the closed form: rotor drag (Σϖ) d v_r plus body drag, in the body plane; thrust change along z_B
    R = quat_to_rotmat(x[6:10])
    v_r_B = R.T @ (x[3:6] - W)
    f_B = R.T @ f
    sp = np.linalg.norm(v_r_B)
    drag_xy = -(om.sum() * AERO.rotor_drag[0] + 0.5 * AERO.rho * AERO.cd_area * sp) * v_r_B[:2]
    np.testing.assert_allclose(f_B[:2], drag_xy, rtol=1e-6, atol=1e-6)
    assert np.linalg.norm(f[:2]) == pytest.approx(1.0, abs=0.05)  # 6 m/s: ~1 N on the seed vehicle
    # balance: thrust direction -z_B leans into the wind, at the angle that cancels the aero force
    up = -R[:, 2]
    f_rest = f + np.array([0.0, 0.0, SEED.mass * SEED.g])
    tilt = math.acos(up @ -f_rest / np.linalg.norm(f_rest))
    assert tilt < math.radians(0.2)
    lean = math.degrees(math.atan2(up[1], up[0]))
    assert lean == pytest.approx(30.0, abs=0.5)  # toward where the wind comes from
    assert math.degrees(math.acos(-up[2])) == pytest.approx(
        math.degrees(math.atan2(np.linalg.norm(f[:2]), SEED.mass * SEED.g + f[2])), abs=0.1)


def test_rotor_power_hover_closed_form_and_forward_flight():
    """Hover: P_a = T·v_h = T^1.5/sqrt(2ρA) per rotor, P_el from the motor model. At constant thrust in
    level flight the induced velocity falls as SPEC §5 says (v_i/v_h ≈ 0.94, 0.79, 0.49 at 2, 4, 8 m/s
    for v_h ≈ 4 m/s), and so does the power."""
    x0, om0 = hover_state(SEED)
    h = aero_truth(SEED, AERO, x0[None], om0[None])
    T = SEED.hover_thrust / 4
    A = SEED.rotor_area
    np.testing.assert_allclose(h["thrust"][0], T, rtol=1e-12)
    np.testing.assert_allclose(h["aero_power"][0], T**1.5 / math.sqrt(2 * AERO.rho * A), rtol=1e-10)
    m = AERO.motor
    np.testing.assert_allclose(h["power"][0], h["aero_power"][0] / (m.eta_prop * m.eta_motor) + m.p_idle,
                               rtol=1e-12)
    v_h = math.sqrt(T / (2 * AERO.rho * A))
    assert v_h == pytest.approx(4.0, abs=0.01)
    P_prev = h["aero_power"][0, 0]
    for V, ratio in ((2.0, 0.940), (4.0, 0.786), (8.0, 0.486)):
        W = np.array([[V, 0.0, 0.0]])  # level, edgewise only (V_c = 0)

        def thrust_err(w, W=W):
            return aero_truth(SEED, AERO, x0[None], np.full((1, 4), w), W)["thrust"][0, 0] - T

        w = brentq(thrust_err, 0.5 * om0[0], 1.5 * om0[0], xtol=1e-12)
        a = aero_truth(SEED, AERO, x0[None], np.full((1, 4), w), W)
        exact = solve_induced_velocity(v_h, 0.0, V) / v_h
        assert a["v_induced"][0, 0] / v_h == pytest.approx(exact, rel=1e-9)
        assert exact == pytest.approx(ratio, abs=0.005)
        assert a["aero_power"][0, 0] == pytest.approx(T * exact * v_h, rel=1e-9)
        assert a["aero_power"][0, 0] < P_prev
        P_prev = a["aero_power"][0, 0]
    # in closed loop, held against 0, 2 and 4 m/s of wind, the measured electrical power falls
    P = []
    for V in (0.0, 2.0, 4.0):
        r = simulate(SEED, Hover((0.0, 0.0, -1.0)), [], SimConfig(duration=8.0, sensors=PERFECT),
                     noise_covariance=EYE6, wind=ConstantWind(V, 0.0), aero=AERO)
        P.append(r.log[[f"meas_power_{i}" for i in range(4)]].iloc[-100:].to_numpy().sum(1).mean())
    assert P[0] > P[1] > P[2]
    assert P[0] == pytest.approx(4 * h["power"][0, 0], rel=1e-3)


def test_physics_log_and_truth_columns_with_wind():
    wind = ConstantWind(4.0, 1.0, vertical=0.5)
    cfg = SimConfig(duration=1.0, sensors=PERFECT, log_physics=True)
    res = simulate(SEED, Hover((0.0, 0.0, -1.0)), [], cfg, noise_covariance=EYE6, wind=wind, aero=AERO)
    L, P = res.log, res.physics
    np.testing.assert_allclose(vec(L, "true_wind_W"), np.broadcast_to(wind.vector_W, (len(L), 3)))
    assert L["true_disturbed"].all() and not L["true_contact"].any()
    every = P.iloc[::10].reset_index(drop=True)
    for base in ("true_f_ext_W", "true_f_aero_W", "true_m_aero_B", "true_wind_W"):
        np.testing.assert_allclose(vec(every, base), vec(L, base), atol=1e-9)
    # with no other disturbance the external wrench is the aerodynamic one
    np.testing.assert_allclose(vec(L, "true_f_ext_W"), vec(L, "true_f_aero_W"), atol=1e-12)
    np.testing.assert_allclose(every[[f"true_power_{i}" for i in range(4)]].to_numpy(),
                               L[[f"true_power_{i}" for i in range(4)]].to_numpy(), rtol=1e-9)
    assert np.abs(vec(L, "true_f_aero_W")).max() > 0.3


def test_power_measurement_noise_and_unchanged_other_noise():
    P = np.array([10.0, 12.0, 0.0, 50.0])
    a = SensorModel(REALISTIC, 4, seed=5)
    b = SensorModel(REALISTIC, 4, seed=5)
    z, q = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
    om = np.full(4, 400.0)
    draws = []
    for k in range(4000):
        ma = a.measure(0.01 * k, 0.01, z, z, q, z, z, om, P)
        mb = b.measure(0.01 * k, 0.01, z, z, q, z, z, om)
        assert mb.power is None
        # the other noise does not depend on whether power is measured
        np.testing.assert_array_equal(ma.acc_B, mb.acc_B)
        np.testing.assert_array_equal(ma.omega, mb.omega)
        np.testing.assert_array_equal(ma.q_WB, mb.q_WB)
        draws.append(ma.power)
    D = np.array(draws)
    sd = np.sqrt((REALISTIC.power_noise_rel * P) ** 2 + REALISTIC.power_noise_abs**2)
    assert np.all(np.abs(D.mean(0) - P) < 4 * sd / math.sqrt(len(D)))
    np.testing.assert_allclose(D.std(0), sd, rtol=0.06)
    perfect = SensorModel(PERFECT, 4).measure(0.0, 0.01, z, z, q, z, z, om, P)
    np.testing.assert_array_equal(perfect.power, P)
    with pytest.raises(ParameterError, match="power_noise_rel"):
        dataclasses.replace(REALISTIC, power_noise_rel=-0.1)


def test_motor_model_in_presets_is_the_colleagues():
    for a in AERO_PRESETS.values():
        assert isinstance(a.motor, MotorPowerModel)


def _gusty_open_loop(dt: float, duration: float = 2.0) -> np.ndarray:
    """The seed vehicle open loop for ``duration`` s (uneven rotor commands: it tilts and spins up)
    in a gusty wind (4 ± 3 m/s at 1.3 Hz, plus side and vertical gusts), physics step ``dt``."""
    S = int(round(duration / dt))
    t = (np.arange(S) + 0.5) * dt
    W = np.zeros((1, S, 3))
    W[0, :, 0] = 4.0 + 3.0 * np.sin(2 * math.pi * 1.3 * t)
    W[0, :, 1] = 2.0 * np.cos(2 * math.pi * 0.7 * t)
    W[0, :, 2] = 0.5 * np.sin(2 * math.pi * 2.1 * t)
    x, om = hover_state(SEED, (0.0, 0.0, -1.0))
    x, om = x[None].copy(), om[None].copy()
    cmd = om * np.array([1.06, 0.97, 1.03, 0.95])
    vi = aero_truth(SEED, AERO, x, om, W[:, 0])["v_induced"].copy()  # the inflow solved at the start
    Z = np.zeros((1, S, 1, 3))
    integrate(x, om, cmd, dt, SEED, Z, Z, np.zeros((1, 3)), np.zeros((1, S, 3)), aero=AERO, wind_W=W,
              v_induced=vi)
    return x[0]


def test_aerodynamic_plant_is_second_order_in_the_step():
    """The aerodynamic wrench is evaluated once per physics step at its midpoint: against a step
    16 times finer, the 1 ms step is within 23 µm / 17 µm/s after 2 s of tumbling flight in gusts
    (measured 2.25e-5 m, 1.67e-5 m/s), and halving the step divides the error by about four."""
    ref = _gusty_open_loop(1e-3 / 16)
    e1 = np.abs(_gusty_open_loop(1e-3) - ref)
    e2 = np.abs(_gusty_open_loop(0.5e-3) - ref)
    assert e1[0:3].max() < 3e-5 and e1[3:6].max() < 2.5e-5
    assert 3.5 < e1[0:3].max() / e2[0:3].max() < 4.6
    assert 3.5 < e1[3:6].max() / e2[3:6].max() < 4.6
