"""Rigid-body dynamics (SPEC §2, eq. 1-3): the numba RK4 kernel against physics.

The compiled kernel :func:`integrate` is checked against the numpy model
:func:`state_derivative` integrated by scipy's adaptive solver, against the
conservation laws of a torque-free body, and against closed forms (hover,
free fall, first-order motor lag).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from aerowrench.errors import ParameterError
from aerowrench.plant.dynamics import (
    RigidBodyPlant,
    external_wrench,
    hover_state,
    integrate,
    state_derivative,
)
from aerowrench.rotations import quat_from_rpy, quat_to_rotmat
from aerowrench.vehicle import PRESETS, SEED, VehicleParams, quad_geometry

# a body with three different principal moments (the intermediate axis is unstable) and
# rotors that can be switched off (omega_min = 0)
_pos, _spin = quad_geometry(0.2, "x")
TUMBLER = VehicleParams(
    name="tumbler", mass=1.0, inertia=((0.01, 0, 0), (0, 0.02, 0), (0, 0, 0.025)),
    rotor_positions=_pos, rotor_spin=_spin, k_f=6e-6, k_m=1e-7, rotor_radius=0.1,
    omega_min=0.0, omega_max=1000.0, tau_motor_up=0.02, tau_motor_down=0.04,
)


def no_wrench(N: int, S: int, D: int = 0):
    return (np.zeros((N, S, D, 3)), np.zeros((N, S, D, 3)), np.zeros((D, 3)), np.zeros((N, S, 3)))


def run_kernel(v, x0, om0, cmd, dt, S, F_W=None, F_B=None, P_B=None, M_B=None):
    """Integrate one vehicle for S steps with constant inputs; return (traj_x, traj_om)."""
    x = np.ascontiguousarray(np.asarray(x0, float).reshape(1, 13)).copy()
    om = np.ascontiguousarray(np.asarray(om0, float).reshape(1, -1)).copy()
    if F_W is None:
        FW, FB, PB, MB = no_wrench(1, S)
    else:
        D = P_B.shape[0]
        FW = np.ascontiguousarray(np.broadcast_to(F_W, (1, S, D, 3)))
        FB = np.ascontiguousarray(np.broadcast_to(F_B, (1, S, D, 3)))
        PB = np.ascontiguousarray(P_B)
        MB = np.ascontiguousarray(np.broadcast_to(M_B, (1, S, 3)))
    tx, to = integrate(x, om, np.asarray(cmd, float).reshape(1, -1), dt, v, FW, FB, PB, MB,
                       record=True)
    return tx[0], to[0]


def test_kernel_matches_numpy_model_solved_by_scipy():
    """Random constant-command flight with point forces and a torque, 1 s at dt = 1 ms.

    Reference: ``state_derivative`` plus the motor lag ``dϖ/dt = (c - ϖ)/τ``, solved by
    ``solve_ivp`` (DOP853, rtol 1e-10, atol 1e-12). Tolerance: position 1e-7 m, velocity
    1e-7 m/s, quaternion 1e-8, body rates 1e-6 rad/s, rotor speeds 1e-6 rad/s. Measured
    at 1 s: 8e-10 m, 3e-9 m/s, 1.5e-9, 3.4e-8 rad/s, 6e-13 rad/s (RK4 at 1 ms, global error
    ~ dt^4); a wrong sign or frame anywhere (gyroscopic term ~1e-4 N·m here, lever arms,
    body vs world force) moves the result by orders of magnitude more.
    """
    v = SEED
    rng = np.random.default_rng(42)
    x0 = np.zeros(13)
    x0[0:3] = rng.normal(0, 1, 3)
    x0[3:6] = rng.normal(0, 0.5, 3)
    x0[6:10] = quat_from_rpy(rng.uniform(-0.3, 0.3, 3))
    x0[10:13] = rng.normal(0, 0.3, 3)
    om0 = v.hover_omega * (1 + rng.uniform(-0.1, 0.1, 4))
    cmd = v.hover_omega * (1 + rng.uniform(-0.03, 0.03, 4))
    P_B = np.array([[0.1, -0.05, 0.02], [-0.2, 0.1, -0.05]])
    F_W = np.array([[0.8, -0.3, 0.5], [0.0, 0.0, 0.0]])
    F_B = np.array([[0.0, 0.0, 0.0], [0.2, 0.4, -0.1]])
    M_B = np.array([0.01, -0.02, 0.005])
    dt, S = 1e-3, 1000
    tx, to = run_kernel(v, x0, om0, cmd, dt, S, F_W, F_B, P_B, M_B)

    up = cmd > om0
    tau = np.where(up, v.tau_motor_up, v.tau_motor_down)

    def rhs(t, y):
        x, om = y[:13], y[13:]
        f_W, m_B = external_wrench(x[6:10] / np.linalg.norm(x[6:10]), F_W, F_B, P_B, M_B)
        dx = state_derivative(t, x, om, v, f_W, m_B)
        return np.concatenate([dx, (cmd - om) / tau])

    sol = solve_ivp(rhs, (0.0, 1.0), np.concatenate([x0, om0]), method="DOP853", rtol=1e-10,
                    atol=1e-12, dense_output=True)
    assert sol.success
    for t_chk in (0.25, 0.5, 1.0):
        k = int(round(t_chk / dt)) - 1  # traj row k is the state after k+1 steps
        ref = sol.sol(t_chk)
        q_ref = ref[6:10] / np.linalg.norm(ref[6:10])
        x = tx[k]
        np.testing.assert_allclose(x[0:3], ref[0:3], atol=1e-7, err_msg=f"p_W at {t_chk} s")
        np.testing.assert_allclose(x[3:6], ref[3:6], atol=1e-7, err_msg=f"v_W at {t_chk} s")
        np.testing.assert_allclose(x[6:10], q_ref, atol=1e-8, err_msg=f"q_WB at {t_chk} s")
        np.testing.assert_allclose(x[10:13], ref[10:13], atol=1e-6, err_msg=f"w_B at {t_chk} s")
        np.testing.assert_allclose(to[k], ref[13:], atol=1e-6, err_msg=f"omega at {t_chk} s")
    # the flight really went somewhere (the check is not trivially about a vehicle at rest)
    assert np.linalg.norm(tx[-1, 0:3] - x0[0:3]) > 0.3
    assert np.linalg.norm(tx[-1, 10:13] - x0[10:13]) > 0.1


def test_state_derivative_hover_is_equilibrium_and_broadcasts():
    for v in PRESETS.values():
        x, om = hover_state(v, (1.0, -2.0, -3.0), yaw=0.7)
        d = state_derivative(0.0, x, om, v)
        np.testing.assert_allclose(d, 0.0, atol=1e-12 * v.g, err_msg=v.name)
    rng = np.random.default_rng(0)
    X = rng.normal(size=(5, 13))
    X[:, 6:10] /= np.linalg.norm(X[:, 6:10], axis=1, keepdims=True)
    U = rng.uniform(300, 600, (5, 4))
    Fe, Me = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    D = state_derivative(0.0, X, U, SEED, Fe, Me)
    for i in range(5):
        np.testing.assert_allclose(D[i], state_derivative(0.0, X[i], U[i], SEED, Fe[i], Me[i]),
                                   rtol=1e-14, atol=1e-14)


def _torque_free_check(traj, J, w0, q0, label):
    """½wᵀJw, ‖Jw‖ and the world angular momentum R J w conserved to 1e-6 relative.

    Energy is conserved whatever the sign of the gyroscopic term; the world-frame momentum
    vector is conserved only with the correct one (J dw/dt = -w × J w). Measured drift over
    10 s at dt = 1 ms: 2e-14 (energy) and 3e-13 (world momentum).
    """
    w = traj[:, 10:13]
    R = quat_to_rotmat(traj[:, 6:10])
    E = 0.5 * np.einsum("ti,ij,tj->t", w, J, w)
    H_B = w @ J.T
    H_W = np.einsum("tij,tj->ti", R, H_B)
    E0 = 0.5 * w0 @ J @ w0
    H0_W = quat_to_rotmat(q0) @ (J @ w0)
    assert np.max(np.abs(E / E0 - 1)) < 1e-6, f"{label}: energy drift {np.max(np.abs(E / E0 - 1))}"
    hn = np.linalg.norm(H_B, axis=1) / np.linalg.norm(H0_W)
    assert np.max(np.abs(hn - 1)) < 1e-6, f"{label}: |Jw| drift {np.max(np.abs(hn - 1))}"
    dH = np.linalg.norm(H_W - H0_W, axis=1) / np.linalg.norm(H0_W)
    assert np.max(dH) < 1e-6, f"{label}: world angular momentum drift {np.max(dH)}"
    # the body really tumbled: the body-frame momentum direction moved a lot
    turn = np.arccos(np.clip(H_B @ H_B[0] / np.linalg.norm(H_B, axis=1) ** 2, -1, 1))
    assert np.max(turn) > 1.0, f"{label}: expected an intermediate-axis tumble"


# near the unstable intermediate axis (J_y = 0.02): the body flips over within 10 s
W0 = np.array([0.05, 3.0, 0.05])
Q0 = quat_from_rpy(np.array([0.2, -0.1, 0.4]))


def test_torque_free_kernel_conserves_energy_and_momentum():
    """Rotors off (ϖ = 0, omega_min = 0), gravity on: 10 s at dt = 1 ms, tolerance 1e-6 relative."""
    x0 = np.zeros(13)
    x0[6:10] = Q0
    x0[10:13] = W0
    tx, to = run_kernel(TUMBLER, x0, np.zeros(4), np.zeros(4), 1e-3, 10_000)
    np.testing.assert_array_equal(to, 0.0)
    _torque_free_check(tx, TUMBLER.J, W0, Q0, "numba kernel")
    # free-falling frame: translation is pure gravity, independent of the tumbling
    t = np.arange(1, 10_001) * 1e-3
    np.testing.assert_allclose(tx[:, 2], 0.5 * TUMBLER.g * t**2, rtol=1e-12)
    np.testing.assert_allclose(tx[:, 0:2], 0.0, atol=1e-12)


def test_torque_free_numpy_model_conserves_energy_and_momentum():
    """state_derivative with zero thrust, fixed-step RK4 in the test (dt = 1 ms, 10 s)."""
    v = TUMBLER
    x = np.zeros(13)
    x[6:10] = Q0
    x[10:13] = W0
    om = np.zeros(4)
    dt, S = 1e-3, 10_000
    traj = np.empty((S, 13))

    def f(x):
        return state_derivative(0.0, x, om, v)

    for k in range(S):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x[6:10] /= np.linalg.norm(x[6:10])
        traj[k] = x
    _torque_free_check(traj, v.J, W0, Q0, "numpy model")


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_hover_equilibrium_stays_put(name):
    v = PRESETS[name]
    x0, om0 = hover_state(v, (0.5, 1.0, -2.0), yaw=0.3)
    tx, to = run_kernel(v, x0, om0, om0, 1e-3, 2000)
    # 2 s: drift below 1e-9 m, 1e-9 in the quaternion, rotor speeds unchanged to 1e-9 rad/s
    np.testing.assert_allclose(tx[:, 0:3], np.broadcast_to(x0[0:3], (2000, 3)), atol=1e-9)
    np.testing.assert_allclose(tx[:, 3:6], 0.0, atol=1e-9)
    np.testing.assert_allclose(tx[:, 6:10], np.broadcast_to(x0[6:10], (2000, 4)), atol=1e-9)
    np.testing.assert_allclose(tx[:, 10:13], 0.0, atol=1e-9)
    np.testing.assert_allclose(to, np.broadcast_to(om0, to.shape), atol=1e-9)


def test_free_fall_with_rotors_off():
    """z = g t²/2 (NED, z down) from rest with ϖ = 0; RK4 is exact on a quadratic (1e-9 m)."""
    x0 = np.zeros(13)
    x0[6] = 1.0
    x0[0:3] = (1.0, 2.0, -10.0)
    tx, _ = run_kernel(TUMBLER, x0, np.zeros(4), np.zeros(4), 1e-3, 1500)
    t = np.arange(1, 1501) * 1e-3
    np.testing.assert_allclose(tx[:, 2], -10.0 + 0.5 * 9.81 * t**2, atol=1e-9)
    np.testing.assert_allclose(tx[:, 5], 9.81 * t, atol=1e-9)
    np.testing.assert_allclose(tx[:, 0:2], [[1.0, 2.0]] * 1500, atol=1e-12)


@pytest.mark.parametrize("direction", ["up", "down"])
def test_motor_lag_closed_form(direction):
    """A rotor speed step reaches 63 % (1 - 1/e) at t = τ, and follows c + (ϖ₀-c)e^{-t/τ} (1e-9)."""
    v = TUMBLER
    lo, hi = 300.0, 700.0
    om0, c = (lo, hi) if direction == "up" else (hi, lo)
    tau = v.tau_motor_up if direction == "up" else v.tau_motor_down
    dt = 5e-4
    S = int(round(3 * tau / dt))
    x0 = np.zeros(13)
    x0[6] = 1.0
    _, to = run_kernel(v, x0, np.full(4, om0), np.full(4, c), dt, S)
    t = np.arange(1, S + 1) * dt
    np.testing.assert_allclose(to, (c + (om0 - c) * np.exp(-t / tau))[:, None] * np.ones(4),
                               rtol=1e-12)
    k_tau = int(round(tau / dt)) - 1
    frac = (to[k_tau, 0] - om0) / (c - om0)
    assert frac == pytest.approx(1 - math.exp(-1), abs=1e-12), "63.2 % at t = τ"


def test_mujoco_plant_motor_series_is_the_builtin_motor_model():
    """One motor model for both plants: the MuJoCo plant's half-step series (kernels.motor_lag_series,
    from the start of the control period) and the RK4 driver's step-by-step speeds agree to rounding."""
    from aerowrench.kernels import motor_lag_series

    v, dt, S = TUMBLER, 1e-3, 10
    om0 = np.array([300.0, 650.0, 480.0, 480.0])
    cmd = np.array([700.0, 350.0, 480.0, 470.0])  # up, down, held, a small step down
    x0 = np.zeros(13)
    x0[6] = 1.0
    _, to = run_kernel(v, x0, om0, cmd, dt, S)
    om = np.empty((2 * S + 1, 4))
    motor_lag_series(om0, cmd, (0.5 * dt) * np.arange(2 * S + 1.0), v.tau_motor_up, v.tau_motor_down, om)
    np.testing.assert_array_equal(om[0], om0)
    np.testing.assert_allclose(om[2::2], to, rtol=1e-14)
    ideal = np.empty((3, 4))
    motor_lag_series(om0, cmd, np.array([0.0, 1e-3, 1.0]), 0.0, 0.0, ideal)
    np.testing.assert_array_equal(ideal, np.broadcast_to(cmd, (3, 4)))


def test_motor_command_is_clipped_to_limits():
    v = SEED
    x0, om0 = hover_state(v)
    _, to = run_kernel(v, x0, om0, np.full(4, 5000.0), 1e-3, 500)
    assert np.all(to <= v.omega_max + 1e-9)
    assert to[-1, 0] == pytest.approx(v.omega_max, rel=1e-9)  # 25 τ: settled


def test_batch_equals_single_runs_exactly():
    v = SEED
    rng = np.random.default_rng(7)
    N, S = 5, 200
    X = np.zeros((N, 13))
    X[:, 0:6] = rng.normal(size=(N, 6))
    X[:, 6:10] = quat_from_rpy(rng.uniform(-0.5, 0.5, (N, 3)))
    X[:, 10:13] = rng.normal(0, 0.5, (N, 3))
    OM = v.hover_omega * (1 + rng.uniform(-0.2, 0.2, (N, 4)))
    CMD = v.hover_omega * (1 + rng.uniform(-0.2, 0.2, (N, 4)))
    P_B = np.array([[0.1, 0.0, -0.05]])
    FW = rng.normal(size=(N, S, 1, 3))
    FB = rng.normal(size=(N, S, 1, 3))
    MB = rng.normal(0, 0.01, (N, S, 3))
    Xb, OMb = X.copy(), OM.copy()
    tx, to = integrate(Xb, OMb, CMD, 1e-3, v, FW, FB, P_B, MB, record=True)
    for i in range(N):
        x1, o1 = X[i:i + 1].copy(), OM[i:i + 1].copy()
        t1, u1 = integrate(x1, o1, CMD[i:i + 1], 1e-3, v, np.ascontiguousarray(FW[i:i + 1]),
                           np.ascontiguousarray(FB[i:i + 1]), P_B,
                           np.ascontiguousarray(MB[i:i + 1]), record=True)
        np.testing.assert_array_equal(Xb[i], x1[0])
        np.testing.assert_array_equal(OMb[i], o1[0])
        np.testing.assert_array_equal(tx[i], t1[0])
        np.testing.assert_array_equal(to[i], u1[0])
    # in-place update equals the last recorded state
    np.testing.assert_array_equal(Xb, tx[:, -1])


def test_external_wrench_point_force_lever_arm():
    """A world force F at body point c gives f_W = F and m_B = c × Rᵀ F (exact up to 1e-15)."""
    q = quat_from_rpy(np.array([0.3, -0.4, 1.1]))
    R = quat_to_rotmat(q)
    c = np.array([[0.1, -0.2, 0.05]])
    F = np.array([[1.0, 2.0, -0.5]])
    f_W, m_B = external_wrench(q, F, np.zeros((1, 3)), c, np.zeros(3))
    np.testing.assert_allclose(f_W, F[0], atol=1e-15)
    np.testing.assert_allclose(m_B, np.cross(c[0], R.T @ F[0]), atol=1e-15)
    f_W, m_B = external_wrench(q, np.zeros((1, 3)), F, c, np.array([0.0, 0.0, 0.3]))
    np.testing.assert_allclose(f_W, R @ F[0], atol=1e-15)
    np.testing.assert_allclose(m_B, np.cross(c[0], F[0]) + [0, 0, 0.3], atol=1e-15)


def test_plant_step_matches_integrate_and_validates_dt():
    v = SEED
    x0, om0 = hover_state(v)
    p = RigidBodyPlant(v, 1e-3)
    p.reset(x0, om0)
    S = 10
    FW, FB, PB, MB = no_wrench(1, S, 1)
    FW[..., 0] = 1.0
    cmd = om0 * 1.01
    p.step(cmd, FW[0], FB[0], PB, MB[0])
    x, om = x0[None].copy(), om0[None].copy()
    integrate(x, om, cmd[None], 1e-3, v, FW, FB, PB, MB)
    np.testing.assert_array_equal(p.state, x[0])
    np.testing.assert_array_equal(p.rotor_speeds, om[0])
    truth = p.observe(FW[0, 0], FB[0, 0], PB, MB[0, 0], np.array([True]), np.zeros(3))
    np.testing.assert_allclose(truth.f_ext_W, [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(truth.f_contact_W, [1.0, 0.0, 0.0], atol=1e-15)
    for bad in (0.0, 1e-6, 0.02, float("nan")):
        with pytest.raises(ParameterError):
            RigidBodyPlant(v, bad)
