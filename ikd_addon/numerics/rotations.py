"""Quaternion and rotation-vector math, vectorised with numpy.

Quaternions are (w, x, y, z) as in Blender. Two layouts are used:

* "AoS" arrays ``[..., 4]`` at the public edges (what callers hand in and get back);
* "component-major" arrays ``[4, ...]`` inside the simulation, where each component is a
  contiguous array. Only elementwise ufuncs are used on them, so a value never depends on how
  many other values share the batch: evaluating frames one by one or all at once gives bitwise
  identical results (the history-free contract).

Products (``qmul``, ``qmul_conj``, ``cross``) are written as tables of signed terms. Small
arrays take them in a gathered form (one multiply for all terms, then one add per term) and big
ones row by row; both perform the same IEEE operations in the same order, so which one runs
never changes a bit.
"""

from __future__ import annotations

import numpy as np

_SMALL_ANGLE = 1e-8

# Product tables: output row c is the sum over terms (sign, i, j) of sign * a[i] * b[j], summed
# left to right. Every row's first term is positive.
QMUL = (
    ((1, 0, 0), (-1, 1, 1), (-1, 2, 2), (-1, 3, 3)),
    ((1, 0, 1), (1, 1, 0), (1, 2, 3), (-1, 3, 2)),
    ((1, 0, 2), (-1, 1, 3), (1, 2, 0), (1, 3, 1)),
    ((1, 0, 3), (1, 1, 2), (-1, 2, 1), (1, 3, 0)),
)
QMUL_CONJ = (
    ((1, 0, 0), (1, 1, 1), (1, 2, 2), (1, 3, 3)),
    ((1, 1, 0), (-1, 0, 1), (-1, 2, 3), (1, 3, 2)),
    ((1, 2, 0), (-1, 0, 2), (1, 1, 3), (-1, 3, 1)),
    ((1, 3, 0), (-1, 0, 3), (-1, 1, 2), (1, 2, 1)),
)
CROSS = (
    ((1, 1, 2), (-1, 2, 1)),
    ((1, 2, 0), (-1, 0, 2)),
    ((1, 0, 1), (-1, 1, 0)),
)

# Below this many elements per component, products gather their operands into term-major
# blocks (one multiply, then one add per term) instead of one multiply per term and row:
# for small arrays numpy's per-call overhead dominates. Both give bitwise identical values,
# because a * (-b) == -(a * b) and x + (-y) == x - y exactly.
_GATHERED_MAX = 1024


class _Gathered:
    """A product table as index and sign arrays in term-major order."""

    def __init__(self, table: tuple) -> None:
        entries = [table[c][t] for t in range(len(table[0])) for c in range(len(table))]
        self.rows = len(table)
        self.left = np.array([i for _, i, _ in entries])
        self.right = np.array([j for _, _, j in entries])
        self.signs = [
            np.array([float(s) for s, _, _ in entries]).reshape(-1, *([1] * k)) for k in range(8)
        ]

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        nd = max(a.ndim, b.ndim)  # align per-component shapes at the right, as numpy does
        if a.ndim < nd:
            a = a.reshape(a.shape[0], *([1] * (nd - a.ndim)), *a.shape[1:])
        if b.ndim < nd:
            b = b.reshape(b.shape[0], *([1] * (nd - b.ndim)), *b.shape[1:])
        right = b.take(self.right, axis=0)
        right *= self.signs[nd - 1]
        terms = a.take(self.left, axis=0) * right
        rows = self.rows
        out = terms[:rows] + terms[rows : 2 * rows]
        for t in range(2 * rows, len(terms), rows):
            out += terms[t : t + rows]
        return out


_QMUL, _QMUL_CONJ, _CROSS = _Gathered(QMUL), _Gathered(QMUL_CONJ), _Gathered(CROSS)


def _small(a: np.ndarray, b: np.ndarray) -> bool:
    return max(a[0].size, b[0].size) <= _GATHERED_MAX


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of component-major quaternions ``a (x) b``."""
    if _small(a, b):
        return _QMUL(a, b)
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    out = np.empty((4, *np.broadcast_shapes(aw.shape, bw.shape)))
    out[0] = aw * bw - ax * bx - ay * by - az * bz
    out[1] = aw * bx + ax * bw + ay * bz - az * by
    out[2] = aw * by - ax * bz + ay * bw + az * bx
    out[3] = aw * bz + ax * by - ay * bx + az * bw
    return out


def qmul_conj(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a (x) conj(b)`` without building the conjugate."""
    if _small(a, b):
        return _QMUL_CONJ(a, b)
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    out = np.empty((4, *np.broadcast_shapes(aw.shape, bw.shape)))
    out[0] = aw * bw + ax * bx + ay * by + az * bz
    out[1] = ax * bw - aw * bx - ay * bz + az * by
    out[2] = ay * bw - aw * by + ax * bz - az * bx
    out[3] = az * bw - aw * bz - ax * by + ay * bx
    return out


def qconj(q: np.ndarray) -> np.ndarray:
    """Conjugate (inverse for unit quaternions), component-major."""
    out = -q
    out[0] = q[0]
    return out


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of component-major vectors ``[3, ...]``."""
    if _small(a, b):
        return _CROSS(a, b)
    ax, ay, az = a[0], a[1], a[2]
    bx, by, bz = b[0], b[1], b[2]
    out = np.empty((3, *np.broadcast_shapes(ax.shape, bx.shape)))
    out[0] = ay * bz - az * by
    out[1] = az * bx - ax * bz
    out[2] = ax * by - ay * bx
    return out


def qrot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate component-major vectors ``v`` by unit quaternions ``q``."""
    w = q[0]
    u = q[1:]
    t = cross(u, v)
    t *= 2.0
    out = cross(u, t)
    out += v
    out += w * t
    return out


def qaxis_y(q: np.ndarray) -> np.ndarray:
    """The rotated Y axis (a Blender bone's direction) of unit quaternions, component-major."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out = np.empty((3, *w.shape))
    out[0] = 2.0 * (x * y - w * z)
    out[1] = 1.0 - 2.0 * (x * x + z * z)
    out[2] = 2.0 * (y * z + w * x)
    return out


def qnormalize(q: np.ndarray) -> np.ndarray:
    """Normalise component-major quaternions."""
    n = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return q / n


def qexp(v: np.ndarray) -> np.ndarray:
    """Unit quaternion of the rotation vector ``v`` (angle = |v|), component-major."""
    angle = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    half = 0.5 * angle
    small = angle < _SMALL_ANGLE
    safe = np.where(small, 1.0, angle)
    scale = np.where(small, 0.5 - angle * angle / 48.0, np.sin(half) / safe)
    out = np.empty((4, *angle.shape))
    out[0] = np.cos(half)
    np.multiply(v, scale, out=out[1:])
    return out


def qlog(q: np.ndarray) -> np.ndarray:
    """Rotation vector of unit quaternions (shortest arc), component-major."""
    w = q[0]
    v = q[1:]
    s = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    angle = 2.0 * np.arctan2(s, np.abs(w))
    small = s < _SMALL_ANGLE
    scale = np.where(small, 2.0, angle / np.where(small, 1.0, s))
    scale = np.where(w < 0.0, -scale, scale)
    return v * scale


# ---- AoS wrappers ([..., 4] / [..., 3]) for callers outside the integrator ----


def to_cm(a: np.ndarray) -> np.ndarray:
    """AoS ``[..., k]`` to a contiguous component-major ``[k, ...]`` array."""
    a = np.asarray(a, dtype=float)
    return np.ascontiguousarray(a.transpose(a.ndim - 1, *range(a.ndim - 1)))


def to_aos(a: np.ndarray) -> np.ndarray:
    """Component-major ``[k, ...]`` back to AoS ``[..., k]``."""
    return np.ascontiguousarray(a.transpose(*range(1, a.ndim), 0))


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of AoS quaternions."""
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    return to_aos(qmul(to_cm(a), to_cm(b)))


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate of AoS quaternions."""
    q = np.array(q, dtype=float)
    q[..., 1:] *= -1.0
    return q


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate AoS vectors by AoS unit quaternions."""
    q, v = np.asarray(q, float), np.asarray(v, float)
    shape = np.broadcast_shapes(q.shape[:-1], v.shape[:-1])
    q = np.broadcast_to(q, (*shape, 4))
    v = np.broadcast_to(v, (*shape, 3))
    return to_aos(qrot(to_cm(q), to_cm(v)))


def quat_from_rotvec(v: np.ndarray) -> np.ndarray:
    """AoS unit quaternions from AoS rotation vectors."""
    return to_aos(qexp(to_cm(v)))


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """AoS rotation vectors (shortest arc) from AoS unit quaternions."""
    return to_aos(qlog(to_cm(q)))


def quat_angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle (radians) of ``a * conj(b)`` for AoS unit quaternions."""
    return np.linalg.norm(quat_to_rotvec(quat_multiply(a, quat_conjugate(b))), axis=-1)


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """3x3 rotation matrices ``[..., 3, 3]`` to AoS unit quaternions with w >= 0."""
    m = np.asarray(m, float)
    shape = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    out = np.empty((m.shape[0], 4))
    for i, r in enumerate(m):
        tr = r[0, 0] + r[1, 1] + r[2, 2]
        if tr > 0:
            s = np.sqrt(tr + 1.0) * 2
            out[i] = (
                0.25 * s,
                (r[2, 1] - r[1, 2]) / s,
                (r[0, 2] - r[2, 0]) / s,
                (r[1, 0] - r[0, 1]) / s,
            )
        elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
            s = np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2
            out[i] = (
                (r[2, 1] - r[1, 2]) / s,
                0.25 * s,
                (r[0, 1] + r[1, 0]) / s,
                (r[0, 2] + r[2, 0]) / s,
            )
        elif r[1, 1] > r[2, 2]:
            s = np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2
            out[i] = (
                (r[0, 2] - r[2, 0]) / s,
                (r[0, 1] + r[1, 0]) / s,
                0.25 * s,
                (r[1, 2] + r[2, 1]) / s,
            )
        else:
            s = np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2
            out[i] = (
                (r[1, 0] - r[0, 1]) / s,
                (r[0, 2] + r[2, 0]) / s,
                (r[1, 2] + r[2, 1]) / s,
                0.25 * s,
            )
    out[out[:, 0] < 0] *= -1.0
    out /= np.linalg.norm(out, axis=-1, keepdims=True)
    return out.reshape(*shape, 4)
