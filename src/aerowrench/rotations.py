"""Rotations, quaternions and frame helpers.

Conventions (SPEC §1): quaternions are unit, scalar-first ``(w, x, y, z)``;
``q_WB`` maps body-frame coordinates to world-frame coordinates, as does the
rotation matrix ``R_WB``. Every function broadcasts over leading axes: a
quaternion array has shape ``(..., 4)``, a vector ``(..., 3)``, a matrix
``(..., 3, 3)``. Conversion to scipy's scalar-last order happens only in
:func:`to_scipy` / :func:`from_scipy`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # scipy is imported where it is used: importing this module stays light
    from scipy.spatial.transform import Rotation

__all__ = [
    "cross",
    "hat",
    "vee",
    "quat_mul",
    "quat_conj",
    "quat_normalize",
    "quat_to_rotmat",
    "rotmat_to_quat",
    "quat_rotate",
    "quat_from_rpy",
    "rpy_from_quat",
    "quat_exp",
    "to_scipy",
    "from_scipy",
]


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of (..., 3) arrays, broadcasting (np.cross is slow on small arrays)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def hat(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix ``[v]x`` with ``hat(a) @ b == cross(a, b)``.

    Parameters
    ----------
    v : array, shape (..., 3)

    Returns
    -------
    array, shape (..., 3, 3)
    """
    v = np.asarray(v, dtype=float)
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack(
        [
            np.stack([z, -w, y], axis=-1),
            np.stack([w, z, -x], axis=-1),
            np.stack([-y, x, z], axis=-1),
        ],
        axis=-2,
    )


def vee(S: np.ndarray) -> np.ndarray:
    """Inverse of :func:`hat` for the skew part of ``S``, shape (..., 3, 3) -> (..., 3)."""
    S = np.asarray(S, dtype=float)
    return 0.5 * np.stack(
        [S[..., 2, 1] - S[..., 1, 2], S[..., 0, 2] - S[..., 2, 0], S[..., 1, 0] - S[..., 0, 1]],
        axis=-1,
    )


def quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p ⊗ q`` of (w, x, y, z) quaternions, shape (..., 4)."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(np.broadcast_shapes(p.shape, q.shape))
    out[..., 0] = pw * qw - px * qx - py * qy - pz * qz
    out[..., 1] = pw * qx + px * qw + py * qz - pz * qy
    out[..., 2] = pw * qy - px * qz + py * qw + pz * qx
    out[..., 3] = pw * qz + px * qy - py * qx + pz * qw
    return out


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion), shape (..., 4)."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternion with non-negative scalar part, shape (..., 4)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix ``R_WB`` of the unit quaternion ``q_WB`` (w, x, y, z).

    Parameters
    ----------
    q : array, shape (..., 4)

    Returns
    -------
    array, shape (..., 3, 3)
    """
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def rotmat_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), ``w >= 0``, of rotation matrices, shape (..., 3, 3) -> (..., 4)."""
    R = np.asarray(R, dtype=float)
    shape = R.shape[:-2]
    from scipy.spatial.transform import Rotation

    q = from_scipy(Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat())
    return quat_normalize(q).reshape(*shape, 4)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate body vectors ``v_B`` into the world: ``R_WB @ v``, shapes (..., 4), (..., 3)."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    u = q[..., 1:]
    w = q[..., :1]
    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)


def quat_from_rpy(rpy: np.ndarray) -> np.ndarray:
    """Quaternion from roll, pitch, yaw (rad), Z-Y-X intrinsic (aerospace), (..., 3) -> (..., 4)."""
    rpy = np.asarray(rpy, dtype=float)
    cr, sr = np.cos(rpy[..., 0] / 2), np.sin(rpy[..., 0] / 2)
    cp, sp = np.cos(rpy[..., 1] / 2), np.sin(rpy[..., 1] / 2)
    cy, sy = np.cos(rpy[..., 2] / 2), np.sin(rpy[..., 2] / 2)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


def rpy_from_quat(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad) of (w, x, y, z) quaternions, Z-Y-X intrinsic, (..., 4) -> (..., 3)."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def quat_exp(phi: np.ndarray) -> np.ndarray:
    """Quaternion of the rotation vector ``phi`` (rad, axis·angle), (..., 3) -> (..., 4)."""
    phi = np.asarray(phi, dtype=float)
    angle = np.linalg.norm(phi, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(x)/x written so the small-angle limit is exact
    k = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.concatenate([np.cos(half), k * phi], axis=-1)


def quat_rate(q0: np.ndarray, q1: np.ndarray, dt: float) -> np.ndarray:
    """Body rates (rad/s, body frame) that turn ``q0`` into ``q1`` in ``dt`` (s), the shorter way:
    ``log(q0* ⊗ q1) / dt``, the inverse of ``q1 = q0 ⊗ quat_exp(w dt)``.
    (w, x, y, z) quaternions (..., 4) -> (..., 3)."""
    dq = quat_mul(quat_conj(np.asarray(q0, dtype=float)), np.asarray(q1, dtype=float))
    dq = np.where(dq[..., :1] < 0.0, -dq, dq)  # q and -q: the same rotation
    v = dq[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, dq[..., :1])
    # angle/s written so the small-angle limit (2) is exact
    k = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return k * v / dt


def to_scipy(q: np.ndarray) -> Rotation:
    """scipy ``Rotation`` of (w, x, y, z) quaternions (scipy itself is scalar-last)."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(q, dtype=float)
    return Rotation.from_quat(np.concatenate([q[..., 1:], q[..., :1]], axis=-1))


def from_scipy(q_xyzw: np.ndarray) -> np.ndarray:
    """(w, x, y, z) quaternions from scipy's scalar-last array, shape (..., 4)."""
    q_xyzw = np.asarray(q_xyzw, dtype=float)
    return np.concatenate([q_xyzw[..., 3:], q_xyzw[..., :3]], axis=-1)
