"""Rotations, quaternions and small vector helpers shared by the simulator and the autopilot.

Conventions (docs/conventions in README): inertial NED, body FRD, R maps body to NED,
quaternions are scalar first (w, x, y, z) as MAVLink sends them. Euler angles (ZYX:
yaw, pitch, roll) are for display and logs only; control math uses R.

The functions take and return float64 numpy arrays and are compiled with numba, so the
simulator's right-hand side and the control step can call them without Python overhead.
The small ones are inlined into their callers (`inline="always"`, numba's IR inlining): the
same operations, without a call boundary where numba counts a reference to each array
argument (docs/BENCHMARKS.md, "Campaigns").
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

E1 = np.array([1.0, 0.0, 0.0])
E2 = np.array([0.0, 1.0, 0.0])
E3 = np.array([0.0, 0.0, 1.0])


@njit(cache=True, inline="always")
def cross(a, b):
    """a × b for 3-vectors (np.cross is slow on tiny arrays outside numba)."""
    return np.array([
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ])


@njit(cache=True, inline="always")
def skew(a):
    """The matrix a× with a× b = a × b."""
    return np.array([
        [0.0, -a[2], a[1]],
        [a[2], 0.0, -a[0]],
        [-a[1], a[0], 0.0],
    ])


@njit(cache=True, inline="always")
def norm(a):
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


# The law's small products in scalar arithmetic: numba hands each `a @ b`, `M @ v`, `M.T @ v`,
# `A @ B` to BLAS, whose call overhead (~140 ns) dwarfs the 3 to 48 multiply-adds of the
# control law's operands (3-vectors, 3×3 rotations, the fins' 3×4 effectiveness). The sums run
# left to right, so the results differ from BLAS's in their last bits only (docs/BENCHMARKS.md).

@njit(cache=True, inline="always")
def dot3(a, b):
    """aᵀb of two 3-vectors, without the BLAS call of `a @ b`."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True, inline="always")
def dot(a, b):
    """aᵀb of two vectors of any (small) length, without the BLAS call of `a @ b`."""
    acc = 0.0
    for i in range(a.shape[0]):
        acc += a[i] * b[i]
    return acc


@njit(cache=True, inline="always")
def col_dot(M, j, v):
    """M[:, j]ᵀ v of a 3-row matrix (e1ᵀRᵀv: the body-x part of a NED vector), without a copy
    of the strided column or a BLAS call."""
    return M[0, j] * v[0] + M[1, j] * v[1] + M[2, j] * v[2]


@njit(cache=True, inline="always")
def mat_vec(M, v):
    """M v (a new vector) of a small matrix, R v for a rotation, without the BLAS call of `M @ v`."""
    out = np.empty(M.shape[0])
    for i in range(M.shape[0]):
        acc = 0.0
        for k in range(M.shape[1]):
            acc += M[i, k] * v[k]
        out[i] = acc
    return out


@njit(cache=True, inline="always")
def mat_t_vec(M, v):
    """Mᵀ v (a new vector) of a small matrix, Rᵀv (NED to body) for a rotation: mat_vec of the
    transposed view, the same sums in the same order, without `M.T @ v`'s BLAS call."""
    return mat_vec(M.T, v)


@njit(cache=True, inline="always")
def mat_mul(A, B):
    """A B (a new matrix) of small matrices (either may be a transposed view), without the BLAS
    call of `A @ B`."""
    out = np.empty((A.shape[0], B.shape[1]))
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            acc = 0.0
            for k in range(A.shape[1]):
                acc += A[i, k] * B[k, j]
            out[i, j] = acc
    return out


@njit(cache=True, inline="always")
def quat_to_rot(q):
    """R (body → NED) of the unit quaternion q = (w, x, y, z)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ])


@njit(cache=True)
def quat_to_rot_series(Q):
    """(N, 3, 3) rotations of an (N, 4) array of unit quaternions, quat_to_rot row by row in one call."""
    out = np.empty((Q.shape[0], 3, 3))
    for i in range(Q.shape[0]):
        out[i] = quat_to_rot(Q[i])
    return out


@njit(cache=True)
def add_in_body(out, q, v):
    """out[0:3] += Rᵀ v, R of the unit quaternion q (scalar first), in scalar arithmetic with
    no 3×3 matrix built: a NED vector added in body axes (the simulators' V = V_h + Rᵀ v_f)."""
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    out[0] += (1.0 - 2.0 * (qy * qy + qz * qz)) * v[0] + 2.0 * (qx * qy + qw * qz) * v[1] \
        + 2.0 * (qx * qz - qw * qy) * v[2]
    out[1] += 2.0 * (qx * qy - qw * qz) * v[0] + (1.0 - 2.0 * (qx * qx + qz * qz)) * v[1] \
        + 2.0 * (qy * qz + qw * qx) * v[2]
    out[2] += 2.0 * (qx * qz + qw * qy) * v[0] + 2.0 * (qy * qz - qw * qx) * v[1] \
        + (1.0 - 2.0 * (qx * qx + qy * qy)) * v[2]


@njit(cache=True)
def quat_derivative(q, omega):
    """q̇ = ½ q ⊗ (0, Ω) with Ω in the body frame, the quaternion form of Ṙ = R Ω× (1)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    p, r_, s = omega[0], omega[1], omega[2]
    return 0.5 * np.array([
        -x * p - y * r_ - z * s,
        w * p + y * s - z * r_,
        w * r_ + z * p - x * s,
        w * s + x * r_ - y * p,
    ])


@njit(cache=True)
def quat_normalize(q):
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    out = q / n
    if out[0] < 0.0:  # one sign for the same rotation keeps logs and wire values continuous
        out = -out
    return out


def rot_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w ≥ 0, of a rotation matrix (Shepperd's method)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    return quat_normalize(q)


def euler_to_rot(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), the paper's R_{φ,θ,ψ} (aerospace ZYX order)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def euler_to_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    return rot_to_quat(euler_to_rot(roll, pitch, yaw))


def rot_to_euler(R: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad of R, for display; pitch is clipped at ±90°."""
    pitch = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    roll = math.atan2(R[2, 1], R[2, 2])
    yaw = math.atan2(R[1, 0], R[0, 0])
    return roll, pitch, yaw


def quat_to_euler(q: np.ndarray) -> tuple[float, float, float]:
    return rot_to_euler(quat_to_rot(np.asarray(q, dtype=float)))


def euler_series(R_series: np.ndarray) -> np.ndarray:
    """(N, 3) roll, pitch, yaw in rad of an (N, 3, 3) stack of rotations, yaw unwrapped for plots."""
    roll = np.arctan2(R_series[:, 2, 1], R_series[:, 2, 2])
    pitch = -np.arcsin(np.clip(R_series[:, 2, 0], -1.0, 1.0))
    yaw = np.unwrap(np.arctan2(R_series[:, 1, 0], R_series[:, 0, 0]))
    return np.column_stack([roll, pitch, yaw])
