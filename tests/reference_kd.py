"""The oracle for the KD kernel: the documented model integrated the plainest way.

One bone at a time, no packing, no shared samples; vectorised over windows only. It follows
docs/physics.md line by line, so the fast kernel (ikd_addon/integrator.py) is checked against
the physics as written rather than against itself.
"""

from __future__ import annotations

import numpy as np

from ikd_addon.dynamics.rig import Rig
from ikd_addon.motion.trajectory import Trajectory
from ikd_addon.numerics.rotations import quat_conjugate, quat_multiply, quat_rotate, quat_to_rotvec


def _log(q: np.ndarray) -> np.ndarray:
    """Rotation vector of (not necessarily unit) quaternions [..., 4]."""
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, np.abs(q[..., :1]))
    scale = np.where(
        s < 1e-12, 2.0 / np.maximum(np.abs(q[..., :1]), 1e-300), angle / np.maximum(s, 1e-300)
    )
    return q[..., 1:] * scale * np.where(q[..., :1] < 0.0, -1.0, 1.0)


def _axis_y(q: np.ndarray) -> np.ndarray:
    """R(q) e_y, for unit quaternions (the formula is used as is on stage values)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack((2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)), -1)


def kinematic_fk(
    rig: Rig, rotation: np.ndarray, location: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Armature-space rotations [T, B, 4] and heads [T, B, 3] with every bone on its keys."""
    t_count, b_count = rotation.shape[:2]
    rot = np.empty((t_count, b_count, 4))
    head = np.empty((t_count, b_count, 3))
    for b in range(b_count):
        rest = np.broadcast_to(rig.rest_rotation[b], (t_count, 4))
        offset = rig.rest_offset[b] + quat_rotate(rest, location[:, b])
        local = quat_multiply(
            rest, rotation[:, b] / np.linalg.norm(rotation[:, b], axis=-1, keepdims=True)
        )
        p = rig.parents[b]
        if p < 0:
            rot[:, b], head[:, b] = local, offset
        else:
            rot[:, b] = quat_multiply(rot[:, p], local)
            head[:, b] = head[:, p] + quat_rotate(rot[:, p], offset)
    return rot, head


def driver_of(rig: Rig, bone: int) -> int:
    """Nearest dynamic ancestor, or -1 (the bone hangs from keyed bones or the root only)."""
    p = int(rig.parents[bone])
    while p >= 0 and not rig.dynamic[p]:
        p = int(rig.parents[p])
    return p


# Fourth-order finite-difference stencils (coefficients over 12 h and 12 h^2): central inside,
# one-sided at the first two and last two samples, so only samples inside the window are used.
D1_CENTRAL = np.array([1.0, -8.0, 0.0, 8.0, -1.0])
D1_FIRST = np.array([-25.0, 48.0, -36.0, 16.0, -3.0])
D1_SECOND = np.array([-3.0, -10.0, 18.0, -6.0, 1.0])
D2_CENTRAL = np.array([-1.0, 16.0, -30.0, 16.0, -1.0])
D2_FIRST = np.array([45.0, -154.0, 214.0, -156.0, 61.0, -10.0])
D2_SECOND = np.array([10.0, -15.0, -4.0, 14.0, -6.0, 1.0])


def _apply(f: np.ndarray, k: int, stencil: np.ndarray, first: int, scale: float) -> np.ndarray:
    return sum(c * f[:, first + j] for j, c in enumerate(stencil)) / scale


def _derivative(f: np.ndarray, h: float, order: int) -> np.ndarray:
    """d/dt (order 1) or d2/dt2 (order 2) along axis 1 of samples spaced h."""
    m = f.shape[1]
    central, first, second = (
        (D1_CENTRAL, D1_FIRST, D1_SECOND) if order == 1 else (D2_CENTRAL, D2_FIRST, D2_SECOND)
    )
    sign = -1.0 if order == 1 else 1.0  # mirrored stencils at the end
    scale = 12.0 * h**order
    d = np.empty_like(f)
    for k in range(m):
        if k == 0:
            d[:, k] = _apply(f, k, first, 0, scale)
        elif k == 1:
            d[:, k] = _apply(f, k, second, 0, scale)
        elif k == m - 1:
            d[:, k] = sign * _apply(f, k, first[::-1], m - len(first), scale)
        elif k == m - 2:
            d[:, k] = sign * _apply(f, k, second[::-1], m - len(second), scale)
        else:
            d[:, k] = _apply(f, k, central, k - 2, scale)
    return d


def _rates(f: np.ndarray, h: float) -> np.ndarray:
    return _derivative(f, h, 1)


def _second(f: np.ndarray, h: float) -> np.ndarray:
    return _derivative(f, h, 2)


def _angular_rates(q: np.ndarray, h: float) -> np.ndarray:
    """Spatial angular velocity of rotations q [S, M, 4] sampled every h: the first-derivative
    stencil applied to the rotation vectors log(q_j q_k^-1) of the neighbours j around each k."""
    m = q.shape[1]
    w = np.empty(q.shape[:-1] + (3,))
    for k in range(m):
        lo = 0 if k < 2 else (m - 5 if k > m - 3 else k - 2)
        rel = np.stack(
            [
                quat_to_rotvec(quat_multiply(q[:, j], quat_conjugate(q[:, k])))
                for j in range(lo, lo + 5)
            ],
            axis=1,
        )
        w[:, k] = _derivative(rel, h, 1)[:, k - lo]
    return w


def simulate(
    rig: Rig, trajectory: Trajectory, times: np.ndarray, window: float, steps: int
) -> np.ndarray:
    """World rotations [S, B, 4] of the dynamic bones at ``times`` (others are NaN): classical
    RK4 with ``steps`` steps over each window, the keys sampled at the stage times."""
    times = np.asarray(times, float)
    h = window / steps
    m = 2 * steps + 1
    grid = times[:, None] - window + np.arange(m) * (h / 2)
    samples = trajectory.sample(grid.ravel())
    s_count, b_count = len(times), rig.bone_count
    kin_q, kin_p = kinematic_fk(rig, samples.rotation, samples.location)
    kin_q = kin_q.reshape(s_count, m, b_count, 4)
    kin_p = kin_p.reshape(s_count, m, b_count, 3)
    dyn = [b for b in range(b_count) if rig.dynamic[b]]
    gravity = rig.gravity_in_armature()
    # The keyed frame of each dynamic bone relative to its driver, and its rates.
    frames = {}
    for b in dyn:
        d = driver_of(rig, b)
        if d < 0:
            fq, ft = kin_q[:, :, b], kin_p[:, :, b]
        else:
            inv = quat_conjugate(kin_q[:, :, d])
            fq = quat_multiply(inv, kin_q[:, :, b])
            ft = quat_rotate(inv, kin_p[:, :, b] - kin_p[:, :, d])
        frames[b] = (d, fq, ft, _angular_rates(fq, h / 2), _rates(ft, h / 2), _second(ft, h / 2))

    def derivative(k: int, q: dict, w: dict) -> tuple[dict, dict]:
        dq, dw, alpha, acc = {}, {}, {}, {}
        for b in dyn:
            d, fq, ft, fw, fv, fa = (x if i == 0 else x[:, k] for i, x in enumerate(frames[b]))
            if d < 0:
                target_q, target_w, a_head = fq, fw, fa
            else:
                qd = q[d]  # stage values: the rotation formula is used as is off the sphere
                r = quat_rotate(qd, ft)
                target_q = quat_multiply(q[d], fq)
                target_w = w[d] + quat_rotate(qd, fw)
                a_head = (
                    acc[d]
                    + np.cross(alpha[d], r)
                    + np.cross(w[d], np.cross(w[d], r))
                    + 2 * np.cross(w[d], quat_rotate(qd, fv))
                    + quat_rotate(qd, fa)
                )
            w0 = 2 * np.pi * rig.frequency[b]
            theta = _log(quat_multiply(q[b], quat_conjugate(target_q)))
            u = _axis_y(q[b])
            alpha[b] = (
                -w0 * w0 * theta
                - 2 * rig.damping_ratio[b] * w0 * (w[b] - target_w)
                + 1.5 / rig.rod_length[b] * np.cross(u, rig.gravity_factor[b] * gravity - a_head)
            )
            acc[b] = a_head
            omega = np.concatenate((np.zeros((s_count, 1)), w[b]), -1)
            dq[b] = 0.5 * quat_multiply(omega, q[b])
            dw[b] = alpha[b]
        return dq, dw

    q = {b: kin_q[:, 0, b].copy() for b in dyn}
    w = {b: _angular_rates(kin_q[:, :, b], h / 2)[:, 0] for b in dyn}
    for step in range(steps):
        k = 2 * step
        k1 = derivative(k, q, w)
        k2 = derivative(
            k + 1,
            *({b: x[b] + (h / 2) * dx[b] for b in dyn} for x, dx in zip((q, w), k1, strict=True)),
        )
        k3 = derivative(
            k + 1,
            *({b: x[b] + (h / 2) * dx[b] for b in dyn} for x, dx in zip((q, w), k2, strict=True)),
        )
        k4 = derivative(
            k + 2, *({b: x[b] + h * dx[b] for b in dyn} for x, dx in zip((q, w), k3, strict=True))
        )
        for state, parts in ((q, 0), (w, 1)):
            for b in dyn:
                state[b] = state[b] + (h / 6) * (
                    k1[parts][b] + 2 * k2[parts][b] + 2 * k3[parts][b] + k4[parts][b]
                )
        for b in dyn:
            q[b] = q[b] / np.linalg.norm(q[b], axis=-1, keepdims=True)
    out = np.full((s_count, b_count, 4), np.nan)
    for b in dyn:
        out[:, b] = q[b]
    return out
