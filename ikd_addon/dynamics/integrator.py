"""The window integrator: classical fourth-order Runge-Kutta over every window at once.

State per dynamic bone: world rotation ``q`` (unit quaternion) and angular velocity ``w``. One
right-hand-side evaluation handles every bone of every window in a few vectorised passes: the
spring target, the deviation, the target angular velocity and the parts of the pivot
acceleration that need only the state are computed for all bones together; only the pivot
acceleration's dependence on the driver's angular acceleration runs down the chain one dynamic
level at a time (a few small operations per level).

Stage quaternions are not renormalised: the right-hand side is smooth off the unit sphere
(the deviation log is scale invariant), so RK4 keeps its order; the state is renormalised
after each full step. Only elementwise operations touch the windows, so one window alone and
the same window in any batch give bitwise identical results.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..numerics.rotations import qlog, qmul, qmul_conj
from .kinematics import FA, FQ, FV, FW, ROWS, ROWS_ANIMATED, SC, SG, SK

# A bone never turns more than this (radians) in one step. Motion that fast cannot be
# resolved at the step anyway; it only happens where a long, loose chain amplifies its
# driver's motion without bound (docs/physics.md, "Deep chains"), and the limit keeps such a
# chain finite instead of letting RK4 diverge.
MAX_TURN_PER_STEP = 2.5


@dataclass(frozen=True)
class GroupParams:
    """Constants of the dynamic bones integrated together (same step and step count).

    Columns are ordered by dynamic depth: ``levels[0]`` (the chain tops, driven by the world)
    first, then each deeper level, each a contiguous slice; ``driver[k]`` is the column of
    bone k's driver (unused for level 0).
    """

    stiffness: np.ndarray  # w0^2 [D, 1] (shaped to broadcast over windows)
    damping: np.ndarray  # 2 zeta w0 [D, 1]
    pivot: np.ndarray  # 3 / (2 l) [D, 1]
    gravity: np.ndarray  # [3, D, 1] gravity times each bone's gravity factor
    driver: np.ndarray  # [D]
    levels: tuple[slice, ...]
    dt: float
    steps: int

    @property
    def count(self) -> int:
        return int(self.driver.size)

    @property
    def tops(self) -> int:
        """Columns driven by the world (the first ``tops`` columns)."""
        return self.levels[0].stop if self.levels else 0


# Component arrays up to this many elements use gathered products (fewer numpy calls); bigger
# ones go row by row (fewer element operations). Both round identically.
_GATHER_MAX = 2048
_CROSS_A = np.array([1, 2, 0, 2, 0, 1])
_CROSS_B = np.array([2, 0, 1, 1, 2, 0])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of component-major vectors [3, ...] (same shapes)."""
    if a[0].size <= _GATHER_MAX:
        t = a.take(_CROSS_A, axis=0)
        t *= b.take(_CROSS_B, axis=0)
        return t[:3] - t[3:]
    out = np.empty_like(a)
    np.multiply(a[1], b[2], out=out[0])
    out[0] -= a[2] * b[1]
    np.multiply(a[2], b[0], out=out[1])
    out[1] -= a[0] * b[2]
    np.multiply(a[0], b[1], out=out[2])
    out[2] -= a[1] * b[0]
    return out


def _matrix(q: np.ndarray) -> np.ndarray:
    """``v (1 - 2|u|^2) + 2 u (u.v) + 2 w u x v`` as a matrix [3, 3, ...] of quaternions
    ``(w, u)``: the rotation for unit quaternions, and the same smooth formula on stage values
    (rotations.qrot computes the same function)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out = np.empty((3, 3, *w.shape))
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    np.add(yy, zz, out=out[0, 0])
    np.add(xx, zz, out=out[1, 1])
    np.add(xx, yy, out=out[2, 2])
    np.subtract(xy, wz, out=out[0, 1])
    np.add(xy, wz, out=out[1, 0])
    np.add(xz, wy, out=out[0, 2])
    np.subtract(xz, wy, out=out[2, 0])
    np.subtract(yz, wx, out=out[1, 2])
    np.add(yz, wx, out=out[2, 1])
    out *= 2.0
    for i in range(3):
        np.subtract(1.0, out[i, i], out=out[i, i])
    return out


def _rotate(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``m [3, 3, ...] @ v [k, 3, ...]`` for k stacked vectors."""
    out = m[:, 0] * v[:, 0:1]
    out += m[:, 1] * v[:, 1:2]
    out += m[:, 2] * v[:, 2:3]
    return out


def _spin(w: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``dq/dt = (0, w) (x) q / 2`` for world angular velocity ``w``."""
    out = np.empty_like(q)
    v = q[1:]
    out[0] = w[0] * v[0]
    out[0] += w[1] * v[1]
    out[0] += w[2] * v[2]
    np.negative(out[0], out=out[0])
    out[1:] = _cross(w, v)
    out[1:] += w * q[0]
    out *= 0.5
    return out


def derivative(
    p: GroupParams,
    kin: np.ndarray,
    q: np.ndarray,
    w: np.ndarray,
    moving: bool = True,
    animated: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """``(dq/dt, dw/dt)`` for all windows, from the packed kinematic rows ``kin`` [ROWS, D, S]
    at the stage time and the stage state (bone-major: each bone's windows are contiguous).
    ``moving`` False skips the head velocity and acceleration of driven bones (all zero: no
    location keys, no keyed bones in between); ``animated`` takes the spring, damper and
    gravity factor from the keyed-settings rows instead of the constants."""
    n0 = p.tops
    rot = _matrix(q)
    u = rot[:, 1]  # the bone axis (Y)
    target = np.empty_like(q)
    target[:, :n0] = kin[FQ, :n0]
    target_w = np.empty_like(w)
    target_w[:, :n0] = kin[FW, :n0]
    acc = np.empty_like(w)
    acc[:, :n0] = kin[FA, :n0]
    driven = p.driver[n0:]
    r = None
    if driven.size:
        qd = q.take(driven, axis=1)
        wd = w.take(driven, axis=1)
        target[:, n0:] = qmul(qd, kin[FQ, n0:])
        # The keyed offset, angular velocity (and head motion) turned by the driver.
        rows = kin[4:16, n0:] if moving else kin[4:10, n0:]
        vec = _rotate(rot.take(driven, axis=2), rows.reshape(-1, 3, *rows.shape[1:]))
        r = vec[0]
        np.add(wd, vec[1], out=target_w[:, n0:])
        spun = _cross(wd, _cross(wd, r))
        if moving:
            spun += 2.0 * _cross(wd, vec[2])
            spun += vec[3]
        acc[:, n0:] = spun
    theta = qlog(qmul_conj(q, target))
    if animated:
        stiffness, damping = kin[SK], kin[SC]
        free = _cross(u, p.gravity * kin[SG])
    else:
        stiffness, damping = p.stiffness, p.damping
        free = _cross(u, p.gravity)
    free *= p.pivot
    free -= stiffness * theta
    w_rel = w - target_w
    w_rel *= damping
    free -= w_rel
    # Pivot accelerations and angular accelerations down the chains, one level at a time.
    alpha = np.empty_like(w)
    for k, cols in enumerate(p.levels):
        a = acc[:, cols]
        if k:
            drv = p.driver[cols]
            a += acc.take(drv, axis=1)
            assert r is not None
            a += _cross(alpha.take(drv, axis=1), r[:, cols.start - n0 : cols.stop - n0])
        tilt = _cross(u[:, cols], a)
        tilt *= p.pivot[cols]
        np.subtract(free[:, cols], tilt, out=alpha[:, cols])
    return _spin(w, q), alpha


# Windows are integrated in blocks of about this many bone-windows, so that the working arrays
# of a stage stay in cache (the arithmetic is cheap; memory traffic is not).
BLOCK_ELEMENTS = 32768


def integrate(
    p: GroupParams,
    kin: np.ndarray,
    edges: np.ndarray,
    flat: np.ndarray,
    q0: np.ndarray,
    w0: np.ndarray,
) -> np.ndarray:
    """World rotations [4, D, S] at each window's end.

    ``kin`` [ROWS, D, N] holds every sample with central rates, ``edges`` [4, ROWS, D, S] the
    first two and last two samples of each window with one-sided rates, ``flat`` [S, 2n + 1]
    the sample of each half step of each window; ``q0`` [4, D, S] and ``w0`` [3, D, S] the
    starting state.
    """
    assert kin.shape[0] in (ROWS, ROWS_ANIMATED)
    animated = kin.shape[0] == ROWS_ANIMATED
    n0 = p.tops
    moving = bool(np.any(kin[FV.start : FA.stop, n0:]) or np.any(edges[:, FV.start : FA.stop, n0:]))
    s_count = flat.shape[0]
    block = max(1, BLOCK_ELEMENTS // max(p.count, 1))
    out = np.empty_like(q0)
    for first in range(0, s_count, block):
        sims = slice(first, min(first + block, s_count))
        out[:, :, sims] = _integrate_block(
            p, kin, edges[..., sims], flat[sims], q0[..., sims], w0[..., sims], moving, animated
        )
    return out


def _integrate_block(
    p: GroupParams,
    kin: np.ndarray,
    edges: np.ndarray,
    flat: np.ndarray,
    q0: np.ndarray,
    w0: np.ndarray,
    moving: bool,
    animated: bool,
) -> np.ndarray:
    m = flat.shape[1]
    h = p.dt
    q, w = q0.copy(), w0.copy()
    columns = flat.T.copy()

    def rows(k: int) -> np.ndarray:
        if k < 2:
            return edges[k]
        if k >= m - 2:
            return edges[k - m + 4]
        return kin.take(columns[k], axis=2)

    start = rows(0)
    for step in range(p.steps):
        k = 2 * step
        mid, end = rows(k + 1), rows(k + 2)
        dq1, dw1 = derivative(p, start, q, w, moving, animated)
        dq2, dw2 = derivative(p, mid, q + (0.5 * h) * dq1, w + (0.5 * h) * dw1, moving, animated)
        dq3, dw3 = derivative(p, mid, q + (0.5 * h) * dq2, w + (0.5 * h) * dw2, moving, animated)
        dq4, dw4 = derivative(p, end, q + h * dq3, w + h * dw3, moving, animated)
        start = end
        dq2 += dq3
        dq2 *= 2.0
        dq2 += dq1
        dq2 += dq4
        dq2 *= h / 6.0
        q += dq2
        dw2 += dw3
        dw2 *= 2.0
        dw2 += dw1
        dw2 += dw4
        dw2 *= h / 6.0
        w += dw2
        q /= np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        _limit_spin(w, MAX_TURN_PER_STEP / h)
    return q


def _limit_spin(w: np.ndarray, limit: float) -> None:
    """Scale angular velocities above ``limit`` down to it, in place."""
    speed = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    over = speed > limit
    if over.any():
        w *= np.where(over, limit / np.where(over, speed, 1.0), 1.0)
