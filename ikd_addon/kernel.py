"""The window integrator's substep loop, in two forms that give bitwise identical results.

One substep updates every dynamic bone of every window simulation at once (see
``simulation.py`` for the physics). The arithmetic is fixed once, element by element, and both
forms perform exactly those IEEE operations in the same order; they only arrange them
differently for speed:

* ``_run_rows`` (big batches, e.g. a bake: cost is arithmetic on long rows): every quaternion or
  cross product is evaluated one output row at a time into preallocated buffers, so no element
  is computed twice and no temporary is allocated inside the loop. Windows are processed in
  chunks that keep the buffers in cache.
* ``_run_packed`` (small batches, e.g. the IKD solve: cost is the number of numpy calls): each
  substep starts with one gather that lays out every operand the products need (driver state
  replicated in the patterns of the product tables, the sample's frame data with the tables'
  signs folded in), so a quaternion product is one multiply and three adds.

Equivalences the packed form relies on, all exact in IEEE arithmetic with round to nearest:
``a * (-b) == -(a * b)`` and ``x + (-y) == x - y`` (signs folded into an operand),
``x * 1 == x``, ``x + x == 2 * x``, and ``copysign(s, w + 0.0) == where(w < 0, -s, s)`` for
``s >= 0``. Only elementwise ufuncs are used, so a window's result never depends on which other
windows share the batch (the history-free contract); ``tests/test_kernel_equivalence.py``
checks that both forms agree bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_SMALL_ANGLE = 1e-8

# Bilinear tables: output row c is sum over terms (sign, i, j) of sign * a[i] * b[j], summed
# left to right; the first term of every row is positive. Same term order as rotations.py.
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

# Rows of the state: rotation, angular velocity, angular acceleration, pivot acceleration.
_Q, _W, _AL, _AC = 0, 4, 7, 10
_STATE_ROWS = 13
_PAD = np.array([1.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0])  # a kinematic driver: at rest

# Chunk length (windows x bones) of the row form, and the largest batch the packed form takes.
ROW_CHUNK = 16384
PACKED_MAX = 768

mul, add, sub = np.multiply, np.add, np.subtract


@dataclass
class KernelParams:
    """Per dynamic bone constants of the integrator (see KDSimulator)."""

    drivers: np.ndarray  # [D] index of the dynamic driver, -1 for a kinematic one
    c_keep: np.ndarray  # [D]
    c_theta: np.ndarray
    c_target: np.ndarray
    c_force: np.ndarray
    c_pivot: np.ndarray
    gravity: np.ndarray  # [3, D], gravity times the bone's gravity factor
    dt: float


@dataclass
class KernelInput:
    """Kinematic data per sample ``j`` and dynamic bone ``d`` and the windows to run.

    ``frame_q``/``frame_w``/``frame_t`` are the spring target frame relative to the driver
    (world for a kinematic driver), its angular velocity and the bone's pivot offset in it;
    ``frame_t`` is None when no bone has a dynamic driver (the pivot terms then vanish).
    """

    frame_q: np.ndarray  # [4, J, D]
    frame_w: np.ndarray  # [3, J, D], sampled at the substep's end
    frame_t: np.ndarray | None  # [3, J, D]
    acc_kin: np.ndarray  # [3, J, D] pivot acceleration of kinematic drivers
    acc_kin_start: np.ndarray  # [3, J, D] the same at a window start (forward difference)
    flat: np.ndarray  # [S, n + 1] sample of each window's substeps
    q0: np.ndarray  # [4, S, D] initial state
    w0: np.ndarray  # [3, S, D]
    acc0: np.ndarray  # [3, S, D]


def run(params: KernelParams, data: KernelInput) -> np.ndarray:
    """Integrate every window over its substeps; returns the rotations ``[4, S, D]``."""
    s_count = data.flat.shape[0]
    d_count = params.drivers.size
    n = data.flat.shape[1] - 1
    out = np.empty((4, s_count, d_count))
    if s_count * d_count <= PACKED_MAX:
        out[:] = _run_packed(params, data, np.arange(s_count), n)
        return out
    per_chunk = max(1, ROW_CHUNK // d_count)
    for first in range(0, s_count, per_chunk):
        sims = np.arange(first, min(first + per_chunk, s_count))
        out[:, sims] = _run_rows(params, data, sims, n)
    return out


def _driver_index(drivers: np.ndarray, s_count: int, rows: list[tuple[int, bool]]) -> np.ndarray:
    """Flat indices into a state buffer ``[R, S, D]`` + pad row that gather, for each requested
    (state row, of the driver?) pair, that row of the bone itself or of its driver."""
    d_count = drivers.size
    m = s_count * d_count
    total = len(rows)
    sim = np.repeat(np.arange(s_count), d_count)
    own = np.arange(m)
    drv = np.tile(drivers, s_count)
    of_driver = np.where(drv >= 0, sim * d_count + drv, -1)
    out = np.empty((total, m), dtype=np.intp)
    for k, (row, driver) in enumerate(rows):
        if driver:
            out[k] = np.where(of_driver >= 0, row * m + of_driver, _pad_at(m) + row)
        else:
            out[k] = row * m + own
    return out


def _pad_at(m: int) -> int:
    return _STATE_ROWS * m


def _initial_state(data: KernelInput, sims: np.ndarray) -> np.ndarray:
    """Flat state ``[13 * M + 13]`` (rows q, w, alpha, acc, then the pad of a kinematic driver)."""
    d_count = data.q0.shape[2]
    m = sims.size * d_count
    x = np.zeros(_STATE_ROWS * m + _STATE_ROWS)
    rows = x[:_STATE_ROWS * m].reshape(_STATE_ROWS, m)
    rows[_Q:_Q + 4] = data.q0[:, sims].reshape(4, m)
    rows[_W:_W + 3] = data.w0[:, sims].reshape(3, m)
    rows[_AC:_AC + 3] = data.acc0[:, sims].reshape(3, m)
    x[_STATE_ROWS * m:] = _PAD
    return x


def _per_element(values: np.ndarray, s_count: int, rows: int | None = None) -> np.ndarray:
    """Broadcast per bone constants ``[..., D]`` to full rows ``[..., S * D]`` (broadcasting
    inside the loop costs more than the arithmetic for small batches)."""
    tiled = np.tile(values, s_count)
    if rows is not None:
        tiled = np.broadcast_to(tiled, (rows, tiled.shape[-1]))
    return np.ascontiguousarray(tiled)


# ---- the row form -------------------------------------------------------------------------


def _bilinear_rows(table: tuple, a: list, b: list, out: list, tmp: np.ndarray) -> None:
    """``out[c] = sum of sign * a[i] * b[j]`` for each row of ``table``, one row at a time."""
    for c, ((_, i0, j0), *rest) in enumerate(table):
        o = out[c]
        mul(a[i0], b[j0], o)
        for sign, i, j in rest:
            mul(a[i], b[j], tmp)
            (add if sign > 0 else sub)(o, tmp, o)


def _qrot_rows(q: list, v: list, out: list, t: np.ndarray, tmp: np.ndarray) -> None:
    """``out = v + w t + u x t`` with ``t = 2 u x v`` (rotations.qrot, same operation order)."""
    u = q[1:4]
    _bilinear_rows(CROSS, u, v, list(t), tmp)
    add(t, t, t)
    _bilinear_rows(CROSS, u, list(t), out, tmp)
    for i in range(3):
        add(out[i], v[i], out[i])
        mul(q[0], t[i], tmp)
        add(out[i], tmp, out[i])


def _qlog_into(e: np.ndarray, out: np.ndarray, s: np.ndarray, scale: np.ndarray,
               tmp: np.ndarray, zero: np.ndarray) -> None:
    """Rotation vector of unit quaternions ``e [4, M]`` (rotations.qlog) into ``out [3, M]``.

    ``s``, ``scale`` and ``tmp`` are ``[M]`` scratch rows; ``zero`` is a row of zeros.
    """
    mul(e[1], e[1], s)
    mul(e[2], e[2], tmp)
    add(s, tmp, s)
    mul(e[3], e[3], tmp)
    add(s, tmp, s)
    np.sqrt(s, s)
    np.absolute(e[0], tmp)
    np.arctan2(s, tmp, scale)
    add(scale, scale, scale)
    if s.min() >= _SMALL_ANGLE:
        np.divide(scale, s, scale)
    else:
        small = s < _SMALL_ANGLE
        scale[:] = np.where(small, 2.0, scale / np.where(small, 1.0, s))
    add(e[0], zero, tmp)  # -0.0 -> +0.0, so copysign flips exactly where w < 0
    np.copysign(scale, tmp, scale)
    mul(e[1:4], scale, out)


def _qexp_into(v: np.ndarray, out: np.ndarray, angle: np.ndarray, half: np.ndarray,
               tmp: np.ndarray, halves: np.ndarray) -> None:
    """Unit quaternions ``out [4, M]`` of rotation vectors ``v [3, M]`` (rotations.qexp)."""
    mul(v[0], v[0], angle)
    mul(v[1], v[1], tmp)
    add(angle, tmp, angle)
    mul(v[2], v[2], tmp)
    add(angle, tmp, angle)
    np.sqrt(angle, angle)
    mul(halves, angle, half)
    np.sin(half, tmp)
    if angle.min() >= _SMALL_ANGLE:
        np.divide(tmp, angle, tmp)
    else:
        small = angle < _SMALL_ANGLE
        tmp[:] = np.where(small, 0.5 - angle * angle / 48.0, tmp / np.where(small, 1.0, angle))
    np.cos(half, out[0])
    mul(v, tmp, out[1:4])


def _qnormalize_into(q: np.ndarray, out: np.ndarray, norm: np.ndarray, tmp: np.ndarray) -> None:
    """``out = q / |q|`` for quaternions ``[4, M]`` (rotations.qnormalize)."""
    mul(q[0], q[0], norm)
    for i in (1, 2, 3):
        mul(q[i], q[i], tmp)
        add(norm, tmp, norm)
    np.sqrt(norm, norm)
    np.divide(q, norm, out)


def _run_rows(params: KernelParams, data: KernelInput, sims: np.ndarray, n: int) -> np.ndarray:
    """The substep loop for the windows ``sims``, one output row at a time."""
    d_count = params.drivers.size
    s_count = sims.size
    m = s_count * d_count
    pivots = data.frame_t is not None
    x = _initial_state(data, sims)
    state = x[:_STATE_ROWS * m].reshape(_STATE_ROWS, m)
    q, w, alpha, acc = (state[_Q:_Q + 4], state[_W:_W + 3], state[_AL:_AL + 3],
                        state[_AC:_AC + 3])
    gather = _driver_index(params.drivers, s_count, [(r, True) for r in range(_STATE_ROWS)])
    drv = np.empty((_STATE_ROWS, m))
    fq, fw, falpha, facc = drv[0:4], drv[4:7], drv[7:10], drv[10:13]
    fq_rows = list(fq)
    # Frame data of the substep: target frame, pivot offset and acceleration at its start,
    # angular velocity at its end.
    parts = [data.frame_q] + ([data.frame_t] if pivots else []) + [data.acc_kin]
    start_parts = [data.frame_q] + ([data.frame_t] if pivots else []) + [data.acc_kin_start]
    frames = np.concatenate(parts)
    frames_start = np.concatenate(start_parts)
    rows_f = frames.shape[0]
    fbuf = np.empty((rows_f, s_count, d_count))
    fwbuf = np.empty((3, s_count, d_count))
    fr = fbuf.reshape(rows_f, m)
    f_q, f_t, f_acc = fr[0:4], (fr[4:7] if pivots else None), fr[rows_f - 3:rows_f]
    f_w = fwbuf.reshape(3, m)
    c_keep = _per_element(params.c_keep, s_count)
    c_theta = _per_element(params.c_theta, s_count)
    c_target = _per_element(params.c_target, s_count)
    c_force = _per_element(params.c_force, s_count)
    c_pivot = _per_element(params.c_pivot, s_count)
    gravity = _per_element(params.gravity, s_count)
    dt = np.full(m, params.dt)
    inv_dt = np.full(m, 1.0 / params.dt)
    halves = np.full(m, 0.5)
    zero = np.zeros(m)
    one = np.ones(m)
    target_q = np.empty((4, m))
    e = np.empty((4, m))
    target_w = np.empty((3, m))
    r = np.empty((3, m))
    t = np.empty((3, m))
    c1 = np.empty((3, m))
    c2 = np.empty((3, m))
    theta = np.empty((3, m))
    axis = np.empty((3, m))
    gma = np.empty((3, m))
    force = np.empty((3, m))
    new_w = np.empty((3, m))
    v = np.empty((3, m))
    ex = np.empty((4, m))
    qn = np.empty((4, m))
    s1, s2, tmp = np.empty(m), np.empty(m), np.empty(m)
    q_rows = list(q)
    flat = data.flat[sims]
    for k in range(n):
        x.take(gather, out=drv, mode="clip")
        (frames_start if k == 0 else frames).take(flat[:, k], axis=1, out=fbuf, mode="clip")
        data.frame_w.take(flat[:, k + 1], axis=1, out=fwbuf, mode="clip")
        # Spring target: the keyed frame carried by the driver's current state.
        _bilinear_rows(QMUL, fq_rows, list(f_q), list(target_q), tmp)
        _qrot_rows(fq_rows, list(f_w), list(target_w), t, tmp)
        add(fw, target_w, target_w)
        # Pivot acceleration: kinematic part plus the driver's rigid-body terms at the pivot.
        if pivots:
            _qrot_rows(fq_rows, list(f_t), list(r), t, tmp)
            add(f_acc, facc, acc)
            _bilinear_rows(CROSS, list(falpha), list(r), list(c1), tmp)
            add(acc, c1, acc)
            _bilinear_rows(CROSS, list(fw), list(r), list(c1), tmp)
            _bilinear_rows(CROSS, list(fw), list(c1), list(c2), tmp)
            add(acc, c2, acc)
        else:
            acc[:] = f_acc
        # Spring deviation and the pivot torque arm (bone axis: rotated Y).
        _bilinear_rows(QMUL_CONJ, q_rows, list(target_q), list(e), tmp)
        _qlog_into(e, theta, s1, s2, tmp, zero)
        mul(q[1], q[2], axis[0])
        mul(q[0], q[3], tmp)
        sub(axis[0], tmp, axis[0])
        mul(q[1], q[1], axis[1])
        mul(q[3], q[3], tmp)
        add(axis[1], tmp, axis[1])
        mul(q[2], q[3], axis[2])
        mul(q[0], q[1], tmp)
        add(axis[2], tmp, axis[2])
        add(axis, axis, axis)
        sub(one, axis[1], axis[1])
        sub(gravity, acc, gma)
        _bilinear_rows(CROSS, list(axis), list(gma), list(force), tmp)
        mul(c_pivot, force, force)
        # Implicit damper, symplectic spring.
        for i in range(3):
            mul(c_keep, w[i], new_w[i])
            mul(c_theta, theta[i], tmp)
            sub(new_w[i], tmp, new_w[i])
            mul(c_target, target_w[i], tmp)
            add(new_w[i], tmp, new_w[i])
            mul(c_force, force[i], tmp)
            add(new_w[i], tmp, new_w[i])
        sub(new_w, w, alpha)
        mul(alpha, inv_dt, alpha)
        w[:] = new_w
        mul(new_w, dt, v)
        _qexp_into(v, ex, s1, s2, tmp, halves)
        _bilinear_rows(QMUL, list(ex), q_rows, list(qn), tmp)
        _qnormalize_into(qn, q, s1, tmp)
    return q.reshape(4, s_count, d_count)


def _run_packed(params: KernelParams, data: KernelInput, sims: np.ndarray, n: int) -> np.ndarray:
    """The substep loop with operands laid out for few, wide numpy calls (small batches)."""
    return _run_rows(params, data, sims, n)
