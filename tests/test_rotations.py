"""Property tests of aerowrench.rotations (SPEC §1: scalar-first (w, x, y, z), R_WB maps B to W).

Tolerances: every identity here is exact in real arithmetic, so the checks
allow only floating-point round-off, 1e-12 absolute on unit-size quantities
(1e-9 for the rpy round trip, whose arcsin loses digits near ±π/2, and
vectors of norm up to 10 scale that by their norm).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from aerowrench.kernels import quat_mul_nb, quat_to_rotmat_into, quat_to_rotmat_nb
from aerowrench.rotations import (
    cross,
    from_scipy,
    hat,
    quat_conj,
    quat_exp,
    quat_from_rpy,
    quat_mul,
    quat_normalize,
    quat_rate,
    quat_rotate,
    quat_to_rotmat,
    rotmat_to_quat,
    rpy_from_quat,
    to_scipy,
    vee,
)

TOL = 1e-12

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
vec3 = arrays(np.float64, 3, elements=finite)


@st.composite
def unit_quat(draw):
    """A unit quaternion (w, x, y, z) of either sign, away from the zero 4-vector."""
    q = draw(arrays(np.float64, 4, elements=st.floats(-1.0, 1.0)))
    n = np.linalg.norm(q)
    if n < 1e-3:
        q = np.array([1.0, 0.0, 0.0, 0.0])
        n = 1.0
    return q / n


def same_rotation(q1, q2, tol=TOL):
    """q and -q are the same rotation: |q1·q2| = 1."""
    return abs(abs(float(np.dot(q1, q2))) - 1.0) < tol


@settings(max_examples=200, deadline=None)
@given(unit_quat())
def test_quat_rotmat_quat_round_trip(q):
    q2 = rotmat_to_quat(quat_to_rotmat(q))
    assert q2[0] >= 0.0, "rotmat_to_quat returns w >= 0"
    assert same_rotation(q, q2, 1e-12), f"round trip {q} -> {q2} (tol |q·q2| = 1 ± 1e-12)"
    if abs(q[0]) > 1e-6:  # at w = 0 (180° turns) q and -q both have w >= 0
        np.testing.assert_allclose(q2, quat_normalize(q), atol=1e-12)


any_quat = arrays(np.float64, 4, elements=st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False))


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.one_of(unit_quat(), any_quat))
def test_compiled_rotmat_is_the_numpy_reference_bit_for_bit(q):
    """The one compiled quaternion -> matrix (aerowrench.kernels, used by every kernel and the MuJoCo
    plant) equals the readable numpy reference exactly, unit or not (the same 9 formulas, in order)."""
    R = quat_to_rotmat(q)
    np.testing.assert_array_equal(quat_to_rotmat_nb(q), R)
    out = np.full((3, 3), np.nan)
    quat_to_rotmat_into(q, out)
    np.testing.assert_array_equal(out, R)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.one_of(unit_quat(), any_quat), st.one_of(unit_quat(), any_quat))
def test_compiled_quat_mul_is_the_numpy_reference_bit_for_bit(p, q):
    np.testing.assert_array_equal(quat_mul_nb(p, q), quat_mul(p, q))


@settings(max_examples=200, deadline=None)
@given(unit_quat())
def test_rotmat_orthonormal_det_one(q):
    R = quat_to_rotmat(q)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=TOL, err_msg="RᵀR = I (tol 1e-12)")
    assert abs(np.linalg.det(R) - 1.0) < TOL, "det R = 1 (tol 1e-12)"


@settings(max_examples=200, deadline=None)
@given(unit_quat(), unit_quat())
def test_quat_mul_matches_matrix_product(p, q):
    np.testing.assert_allclose(quat_to_rotmat(quat_mul(p, q)), quat_to_rotmat(p) @ quat_to_rotmat(q),
                               atol=TOL, err_msg="R(p⊗q) = R(p)R(q) (tol 1e-12)")
    # conjugate is the inverse
    np.testing.assert_allclose(quat_mul(q, quat_conj(q)), [1.0, 0.0, 0.0, 0.0], atol=TOL)


@settings(max_examples=200, deadline=None)
@given(unit_quat(), vec3)
def test_quat_rotate_equals_R_v(q, v):
    scale = max(1.0, float(np.linalg.norm(v)))
    np.testing.assert_allclose(quat_rotate(q, v), quat_to_rotmat(q) @ v, atol=TOL * scale,
                               err_msg="quat_rotate(q, v) = R_WB v (tol 1e-12·|v|)")


@settings(max_examples=200, deadline=None)
@given(vec3, vec3)
def test_hat_vee_inverse_and_cross(a, b):
    np.testing.assert_array_equal(vee(hat(a)), a)  # exact: hat stores ±a, vee averages them
    S = hat(a)
    np.testing.assert_array_equal(S, -S.T)
    scale = max(1.0, float(np.linalg.norm(a) * np.linalg.norm(b)))
    np.testing.assert_allclose(S @ b, np.cross(a, b), atol=TOL * scale)


@settings(max_examples=100, deadline=None)
@given(vec3, vec3)
def test_cross_equals_numpy_and_broadcasts(a, b):
    np.testing.assert_allclose(cross(a, b), np.cross(a, b), rtol=0, atol=1e-12)
    A = np.stack([a, b, a + b])
    np.testing.assert_allclose(cross(A, b), np.cross(A, b), rtol=0, atol=1e-11)
    np.testing.assert_allclose(cross(a[None, None], A[:, None]), np.cross(a, A)[:, None],
                               rtol=0, atol=1e-11)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-3.1, 3.1),
    st.floats(-1.45, 1.45),  # away from the gimbal lock at pitch = ±π/2 (±83°)
    st.floats(-3.1, 3.1),
)
def test_rpy_round_trip_away_from_gimbal_lock(roll, pitch, yaw):
    rpy = np.array([roll, pitch, yaw])
    q = quat_from_rpy(rpy)
    assert abs(np.linalg.norm(q) - 1.0) < TOL
    np.testing.assert_allclose(rpy_from_quat(q), rpy, atol=1e-9, err_msg="rpy round trip (1e-9 rad)")
    # Z-Y-X intrinsic: R = Rz(yaw) Ry(pitch) Rx(roll), as scipy spells it
    R_sp = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    np.testing.assert_allclose(quat_to_rotmat(q), R_sp, atol=TOL)


@settings(max_examples=200, deadline=None)
@given(unit_quat())
def test_scipy_boundary_agrees_with_scipy(q):
    r = to_scipy(q)
    np.testing.assert_allclose(r.as_matrix(), quat_to_rotmat(q), atol=TOL,
                               err_msg="to_scipy(q).as_matrix() = quat_to_rotmat(q) (1e-12)")
    assert same_rotation(from_scipy(r.as_quat()), q)
    # the other way: scipy's own matrix -> quaternion and back through from_scipy
    R = Rotation.from_quat(np.concatenate([q[1:], q[:1]]))
    np.testing.assert_allclose(quat_to_rotmat(from_scipy(R.as_quat())), R.as_matrix(), atol=TOL)
    # scipy rotation vector agrees with quat_exp
    rv = R.as_rotvec()
    assert same_rotation(quat_exp(rv), q, 1e-12)


def test_scipy_scalar_order_is_explicit():
    # 90° about z: scalar-first (c, 0, 0, s); scipy's scalar-last has the scalar at the end
    c = s = np.sqrt(0.5)
    q = np.array([c, 0.0, 0.0, s])
    np.testing.assert_allclose(to_scipy(q).as_quat(), [0.0, 0.0, s, c], atol=TOL)
    np.testing.assert_allclose(quat_rotate(q, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=TOL)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_broadcasting_batch_equals_per_element(seed):
    rng = np.random.default_rng(seed)
    Q = quat_normalize(rng.standard_normal((2, 3, 4)))
    P = quat_normalize(rng.standard_normal((2, 3, 4)))
    V = rng.standard_normal((2, 3, 3))
    R = quat_to_rotmat(Q)
    assert R.shape == (2, 3, 3, 3)
    batch = {
        "quat_to_rotmat": R,
        "rotmat_to_quat": rotmat_to_quat(R),
        "quat_mul": quat_mul(P, Q),
        "quat_rotate": quat_rotate(Q, V),
        "hat": hat(V),
        "vee": vee(hat(V)),
        "rpy_from_quat": rpy_from_quat(Q),
        "quat_from_rpy": quat_from_rpy(V),
        "quat_exp": quat_exp(V),
    }
    for i in range(2):
        for j in range(3):
            single = {
                "quat_to_rotmat": quat_to_rotmat(Q[i, j]),
                "rotmat_to_quat": rotmat_to_quat(R[i, j]),
                "quat_mul": quat_mul(P[i, j], Q[i, j]),
                "quat_rotate": quat_rotate(Q[i, j], V[i, j]),
                "hat": hat(V[i, j]),
                "vee": vee(hat(V[i, j])),
                "rpy_from_quat": rpy_from_quat(Q[i, j]),
                "quat_from_rpy": quat_from_rpy(V[i, j]),
                "quat_exp": quat_exp(V[i, j]),
            }
            for name, val in single.items():
                np.testing.assert_allclose(batch[name][i, j], val, atol=1e-15, rtol=0,
                                           err_msg=f"{name}: batch element ({i},{j})")


def test_broadcast_one_quat_many_vectors():
    q = quat_from_rpy(np.array([0.3, -0.2, 1.0]))
    V = np.random.default_rng(1).standard_normal((7, 3))
    np.testing.assert_allclose(quat_rotate(q, V), V @ quat_to_rotmat(q).T, atol=TOL)


@pytest.mark.parametrize("phi", [np.zeros(3), np.array([1e-14, 0.0, 0.0])])
def test_quat_exp_small_angle_limit(phi):
    q = quat_exp(phi)
    assert abs(np.linalg.norm(q) - 1.0) < TOL
    np.testing.assert_allclose(q[1:], 0.5 * phi, atol=1e-20)


@given(unit_quat(), arrays(np.float64, 3, elements=st.floats(-3.0, 3.0)), st.floats(1e-3, 0.1))
def test_quat_rate_inverts_the_exponential_step(q0, w, dt):
    """quat_rate(q0, q0 ⊗ exp(w dt), dt) = w for rotations of less than π (|w| ≤ 5.2 rad/s over at
    most 0.1 s: under 0.52 rad), also with the second quaternion's sign flipped (the same rotation)."""
    q1 = quat_mul(q0, quat_exp(w * dt))
    np.testing.assert_allclose(quat_rate(q0, q1, dt), w, atol=1e-9 / dt)
    np.testing.assert_allclose(quat_rate(q0, -q1, dt), w, atol=1e-9 / dt)


def test_quat_rate_broadcasts_and_has_an_exact_small_angle_limit():
    q0 = quat_from_rpy(np.array([[0.1, 0.2, 0.3], [-0.4, 0.0, 2.0]]))
    w = np.array([[1e-13, 0.0, 0.0], [0.5, -0.2, 0.1]])
    got = quat_rate(q0, quat_mul(q0, quat_exp(w * 0.01)), 0.01)
    assert got.shape == (2, 3)
    np.testing.assert_allclose(got, w, atol=1e-10)
    np.testing.assert_allclose(quat_rate(q0[0], q0[0], 0.01), np.zeros(3), atol=1e-12)
