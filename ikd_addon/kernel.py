"""The window integrator's substep loop, in two forms that give bitwise identical results.

One substep updates every dynamic bone of every window simulation at once (the physics is in
``simulation.py``; the operations per element are those of the reference loop that used
rotations.py, in the same order). The two forms only arrange the work differently:

* the row form (big batches, e.g. a bake, where the cost is arithmetic on long rows): each
  quaternion or cross product is evaluated one output row at a time into preallocated
  buffers, so no element is computed twice and nothing is allocated inside the loop; windows
  run in chunks of about ``ROW_CHUNK`` elements per row;
* the packed form (small batches, e.g. the IKD solve or one live-preview frame, where the cost
  is the number of numpy calls, about 0.7 us each whatever their size): each substep starts
  with one gather that lays out the driver and own state in the operand patterns of the
  product tables, and one that fetches the substep's frame data with the tables' signs folded
  in. A quaternion product is then one multiply and three adds, and independent products share
  calls: about 70 calls a substep instead of about 280.

Identities the packed form relies on, all exact in IEEE arithmetic with round to nearest:
``a * (-b) == -(a * b)`` and ``x + (-y) == x - y`` (signs folded into an operand), ``x * 1 ==
x``, ``x + x == 2 * x``, ``(-x) / n == -(x / n)``, and ``copysign(s, w + 0.0) == where(w < 0,
-s, s)`` for ``s >= 0``. Only elementwise ufuncs are used, so a window's result never depends
on which other windows share the batch (the history-free contract), whichever form runs it;
``tests/test_kernel_equivalence.py`` checks that both agree bit for bit.

Bit-exactness is not a nicety here: the tips of long passive chains are chaotic (a 1e-16
change grows to order 1 within 80 substeps in the 10 x 10 chain benchmark), so any operation
that merely rounds differently would change their results visibly.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .rotations import CROSS, QMUL, QMUL_CONJ

_SMALL_ANGLE = 1e-8  # rotations.qlog's small-angle branch
_TINY = np.finfo(float).tiny  # smallest normal double

# Batch size (windows x dynamic bones) up to which the packed form is used, and the chunk size
# of the row form (per-call overhead is small against rows this long).
PACKED_MAX = 768
ROW_CHUNK = 12800

mul, add, sub, divide = np.multiply, np.add, np.subtract, np.divide
_minimum = np.minimum.reduce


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
    layouts: dict = field(default_factory=dict, repr=False, compare=False)


@dataclass
class KernelInput:
    """Kinematic data per sample ``j`` and dynamic bone ``d``, and the windows to run.

    ``frame_q``/``frame_w``/``frame_t`` are the spring target frame relative to the driver
    (world for a kinematic driver), its angular velocity and the bone's pivot offset in it;
    ``frame_t`` is None when no bone has a dynamic driver (the pivot terms then vanish).
    """

    frame_q: np.ndarray  # [4, J, D]
    frame_w: np.ndarray  # [3, J, D], used at the substep's end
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
    if s_count * d_count <= PACKED_MAX:
        return _run_packed(params, data, np.arange(s_count), n)
    out = np.empty((4, s_count, d_count))
    per_chunk = max(1, ROW_CHUNK // d_count)
    for first in range(0, s_count, per_chunk):
        sims = np.arange(first, min(first + per_chunk, s_count))
        out[:, sims] = _run_rows(params, data, sims, n)
    return out


# ---- shared steps -------------------------------------------------------------------------


def _qlog_step(e: np.ndarray, out: np.ndarray) -> Callable[[], None]:
    """``out [3, M] = log(e [4, M])`` for unit quaternions, as rotations.qlog computes it;
    views and scratch are made once, so a step is nothing but ufuncs."""
    m = e.shape[1]
    w, v = e[0], e[1:4]
    sq = np.empty((3, m))
    sq0, sq1, sq2 = sq
    s, scale, tmp, zero = np.empty(m), np.empty(m), np.empty(m), np.zeros(m)

    def step() -> None:
        mul(v, v, sq)
        add(sq0, sq1, s)
        add(s, sq2, s)
        np.sqrt(s, s)
        np.absolute(w, tmp)
        np.arctan2(s, tmp, scale)
        add(scale, scale, scale)
        if _minimum(s) >= _SMALL_ANGLE:  # both branches give the same value per element
            divide(scale, s, scale)
        else:
            small = s < _SMALL_ANGLE
            scale[...] = np.where(small, 2.0, scale / np.where(small, 1.0, s))
        add(w, zero, tmp)  # -0.0 -> +0.0, so copysign flips exactly where w < 0
        np.copysign(scale, tmp, scale)
        mul(v, scale, out)

    return step


def _qexp_step(v: np.ndarray, out: np.ndarray) -> Callable[[], None]:
    """``out [4, M] = exp(v [3, M])`` for rotation vectors, as rotations.qexp computes it.

    rotations.qexp takes ``0.5 - angle^2 / 48`` below 1e-8 rad, which is exactly 0.5 there,
    and so is ``sin(angle / 2) / angle`` (``sin(x) == x`` in double precision for such x): the
    quotient is used everywhere, guarded against 0 / 0 (where ``v`` and the result are zero
    either way). Subnormal angles are the only ones that could round differently.
    """
    m = v.shape[1]
    out_w, out_v = out[0], out[1:4]
    sq = np.empty((3, m))
    sq0, sq1, sq2 = sq
    angle, half, scale = np.empty(m), np.empty(m), np.empty(m)
    halves, tiny = np.full(m, 0.5), np.full(m, _TINY)

    def step() -> None:
        mul(v, v, sq)
        add(sq0, sq1, angle)
        add(angle, sq2, angle)
        np.sqrt(angle, angle)
        mul(halves, angle, half)
        np.sin(half, scale)
        np.cos(half, out_w)
        np.fmax(angle, tiny, angle)
        divide(scale, angle, scale)
        mul(v, scale, out_v)

    return step


def _normalize_step(q: np.ndarray, out: np.ndarray, src: np.ndarray | None = None
                    ) -> Callable[[], None]:
    """``out = src / |q|`` with the norm of the quaternions ``q [4, M]`` (rotations.qnormalize);
    ``src`` may carry more rows than ``q`` (the packed form divides q and -q at once)."""
    m = q.shape[1]
    src = q if src is None else src
    sq = np.empty((4, m))
    sq0, sq1, sq2, sq3 = sq
    norm = np.empty(m)

    def step() -> None:
        mul(q, q, sq)
        add(sq0, sq1, norm)
        add(norm, sq2, norm)
        add(norm, sq3, norm)
        np.sqrt(norm, norm)
        divide(src, norm, out)

    return step


def _gather_index(drivers: np.ndarray, s_count: int, spec: list[tuple[int, str]],
                  row_count: int) -> np.ndarray:
    """Flat indices into a state ``[R * S * D]`` followed by its pad (one value per row, the
    state of a kinematic driver): for each (row, source) of ``spec``, that row of the bone
    itself (``"own"``), of its driver (``"driver"``), or the pad of row 0 (``"one"``: 1.0)."""
    d_count = drivers.size
    m = s_count * d_count
    rows = np.array([r for r, _ in spec], dtype=np.intp)[:, None]
    kind = np.array([src for _, src in spec])[:, None]
    own = np.arange(m)[None, :]
    drv = np.tile(drivers, s_count)[None, :]
    at_driver = np.repeat(np.arange(s_count) * d_count, d_count)[None, :] + drv
    of_driver = np.where(drv >= 0, rows * m + at_driver, row_count * m + rows)
    out = np.where(kind == "own", rows * m + own, of_driver)
    return np.where(kind == "one", row_count * m, out)


def _per_element(values: np.ndarray, s_count: int, rows: int | None = None) -> np.ndarray:
    """Per bone constants ``[..., D]`` as full rows ``[..., S * D]``: broadcasting inside the
    loop costs more than the arithmetic for small batches."""
    tiled = np.tile(values, s_count)
    if rows is not None:
        tiled = np.broadcast_to(tiled, (rows, tiled.shape[-1]))
    return np.ascontiguousarray(tiled)


# ---- the row form -------------------------------------------------------------------------

# State rows: rotation, angular velocity, angular acceleration, pivot acceleration.
_Q, _W, _AL, _AC = 0, 4, 7, 10
_STATE_ROWS = 13
_PAD = np.array([1.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0])  # a kinematic driver: at rest


def _bilinear_rows(table: tuple, a: list, b: list, out: list, tmp: np.ndarray) -> None:
    """``out[c] = sum of sign * a[i] * b[j]`` for each row of ``table``, one row at a time."""
    for c, ((_, i0, j0), *rest) in enumerate(table):
        o = out[c]
        mul(a[i0], b[j0], o)
        for sign, i, j in rest:
            mul(a[i], b[j], tmp)
            (add if sign > 0 else sub)(o, tmp, o)


def _qrot_rows(q: np.ndarray, v: np.ndarray, out: np.ndarray, t: np.ndarray,
               tmp: np.ndarray) -> None:
    """``out = (u x t + v) + w t`` with ``t = 2 u x v``: rotations.qrot, same operation order.

    ``q [4, M]``, ``v``, ``out``, ``t`` and ``tmp`` ``[3, M]``."""
    u = list(q[1:4])
    _bilinear_rows(CROSS, u, list(v), list(t), tmp[0])
    add(t, t, t)
    _bilinear_rows(CROSS, u, list(t), list(out), tmp[0])
    add(out, v, out)
    mul(q[0], t, tmp)
    add(out, tmp, out)


class _DriverGather:
    """Copies each bone's driver state (or the pad of a kinematic driver) into a buffer.

    Bones with a kinematic driver come first in the kernel order (one broadcast of the pad),
    and dynamic chains are consecutive, so most other bones find their driver at one fixed
    distance (one shifted copy); the rest take a small gather.
    """

    def __init__(self, drivers: np.ndarray, s_count: int) -> None:
        spec = [(r, "driver") for r in range(_STATE_ROWS)]
        index = _gather_index(drivers, s_count, spec, _STATE_ROWS)
        d_count = drivers.size
        m = index.shape[1]
        self.rooted = int(np.argmax(drivers >= 0)) if (drivers >= 0).any() else d_count
        if not np.all(drivers[:self.rooted] < 0) or np.any(drivers[self.rooted:] < 0):
            self.rooted = 0  # not in kernel order: gather the pad like any other source
        shift = np.arange(m) - index[0]
        driven = index[0] < _STATE_ROWS * m
        values, counts = np.unique(shift[driven], return_counts=True)
        best = int(values[np.argmax(counts)]) if values.size else 0
        self.shift = best if values.size and counts.max() > m // 4 else 0
        done = driven & (shift == self.shift) if self.shift else np.zeros(m, bool)
        done |= np.tile(np.arange(d_count) < self.rooted, s_count)
        cols = np.flatnonzero(~done)
        self.patch_to = (np.arange(_STATE_ROWS)[:, None] * m + cols[None, :]).ravel()
        self.patch_from = index[:, cols].ravel()
        self.patch = np.empty(self.patch_to.size)
        self.m, self.s_count, self.d_count = m, s_count, d_count

    def __call__(self, x: np.ndarray, out: np.ndarray) -> None:
        m, k = self.m, self.shift
        if k:
            out[:, k:] = x[:_STATE_ROWS * m].reshape(_STATE_ROWS, m)[:, :m - k]
        if self.rooted:
            out.reshape(_STATE_ROWS, self.s_count, self.d_count)[:, :, :self.rooted] = (
                _PAD[:, None, None])
        if self.patch.size:
            x.take(self.patch_from, out=self.patch, mode="clip")
            out.reshape(-1)[self.patch_to] = self.patch


def _run_rows(params: KernelParams, data: KernelInput, sims: np.ndarray, n: int) -> np.ndarray:
    """The substep loop for the windows ``sims``, one output row at a time."""
    d_count = params.drivers.size
    s_count = sims.size
    m = s_count * d_count
    pivots = data.frame_t is not None
    x = np.zeros(_STATE_ROWS * m + _STATE_ROWS)
    x[_STATE_ROWS * m:] = _PAD
    state = x[:_STATE_ROWS * m].reshape(_STATE_ROWS, m)
    q, w, alpha, acc = (state[_Q:_Q + 4], state[_W:_W + 3], state[_AL:_AL + 3],
                        state[_AC:_AC + 3])
    q[...] = data.q0[:, sims].reshape(4, m)
    w[...] = data.w0[:, sims].reshape(3, m)
    acc[...] = data.acc0[:, sims].reshape(3, m)
    gather = _DriverGather(params.drivers, s_count)
    drv = np.empty((_STATE_ROWS, m))
    fq, fw, falpha, facc = drv[0:4], drv[4:7], list(drv[7:10]), drv[10:13]
    fq_rows = list(fq)
    fw_rows = list(fw)
    # The substep's frame data: target frame, pivot offset and acceleration at its start,
    # angular velocity at its end.
    fbuf = np.empty((13, s_count, d_count))
    fr = fbuf.reshape(13, m)
    f_q, f_w, f_t, f_acc = fr[0:4], fr[4:7], fr[7:10], fr[10:13]
    f_q_rows = list(f_q)
    b_q, b_w, b_t, b_acc = fbuf[0:4], fbuf[4:7], fbuf[7:10], fbuf[10:13]
    c_keep, c_theta, c_target, c_force, c_pivot = (
        _per_element(c, s_count) for c in (params.c_keep, params.c_theta, params.c_target,
                                            params.c_force, params.c_pivot))
    gravity = _per_element(params.gravity, s_count)
    dt = np.full(m, params.dt)
    inv_dt = np.full(m, 1.0 / params.dt)
    one = np.ones(m)
    target_q, e, ex, qn = (np.empty((4, m)) for _ in range(4))
    target_w, r, t, c1, c2, theta, axis, gma, force, new_w, v = (
        np.empty((3, m)) for _ in range(11))
    tmp3 = np.empty((3, m))
    tmp = tmp3[0]
    q_rows, target_q_rows, e_rows = list(q), list(target_q), list(e)
    r_rows, c1_rows, c2_rows = list(r), list(c1), list(c2)
    axis_rows, gma_rows, force_rows, ex_rows, qn_rows = (
        list(axis), list(gma), list(force), list(ex), list(qn))
    qlog, qexp = _qlog_step(e, theta), _qexp_step(v, ex)
    normalize = _normalize_step(qn, q)
    flat = data.flat[sims]
    for k in range(n):
        gather(x, drv)
        idx = flat[:, k]
        data.frame_q.take(idx, axis=1, out=b_q, mode="clip")
        data.frame_w.take(flat[:, k + 1], axis=1, out=b_w, mode="clip")
        (data.acc_kin if k else data.acc_kin_start).take(idx, axis=1, out=b_acc, mode="clip")
        # Spring target: the keyed frame carried by the driver's current state.
        _bilinear_rows(QMUL, fq_rows, f_q_rows, target_q_rows, tmp)
        _qrot_rows(fq, f_w, target_w, t, tmp3)
        add(fw, target_w, target_w)
        # Pivot acceleration: kinematic part plus the driver's rigid-body terms at the pivot.
        if pivots:
            data.frame_t.take(idx, axis=1, out=b_t, mode="clip")
            _qrot_rows(fq, f_t, r, t, tmp3)
            add(f_acc, facc, acc)
            _bilinear_rows(CROSS, falpha, r_rows, c1_rows, tmp)
            add(acc, c1, acc)
            _bilinear_rows(CROSS, fw_rows, r_rows, c1_rows, tmp)
            _bilinear_rows(CROSS, fw_rows, c1_rows, c2_rows, tmp)
            add(acc, c2, acc)
        else:
            acc[...] = f_acc
        # Spring deviation and the pivot torque arm (the bone axis: rotated Y).
        _bilinear_rows(QMUL_CONJ, q_rows, target_q_rows, e_rows, tmp)
        qlog()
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
        _bilinear_rows(CROSS, axis_rows, gma_rows, force_rows, tmp)
        mul(c_pivot, force, force)
        # Implicit damper, symplectic spring.
        mul(c_keep, w, new_w)
        mul(c_theta, theta, tmp3)
        sub(new_w, tmp3, new_w)
        mul(c_target, target_w, tmp3)
        add(new_w, tmp3, new_w)
        mul(c_force, force, tmp3)
        add(new_w, tmp3, new_w)
        sub(new_w, w, alpha)
        mul(alpha, inv_dt, alpha)
        w[...] = new_w
        mul(new_w, dt, v)
        qexp()
        _bilinear_rows(QMUL, ex_rows, q_rows, qn_rows, tmp)
        normalize()
    return q.reshape(4, s_count, d_count)


# ---- the packed form ----------------------------------------------------------------------

# Rows of the packed state: the integrator state and its negation (signs of the product tables
# are folded into gathered operands), then scratch rows right after the angular velocity, so
# the damper update is one multiply over [w, theta, target_w, force].
_PQ, _PNQ, _PAC, _PAL, _PW, _PTH, _PTW, _PFO = 0, 4, 8, 11, 14, 17, 20, 23
_PACKED_ROWS = 26


def _terms(table: tuple, copies: int = 1) -> list[list[tuple[int, int, int, int]]]:
    """Per term of a bilinear table, its (sign, i, j, copy) entries for every copy and output
    row: the order in which the packed form lays out products."""
    return [[(*table[c][t], v) for v in range(copies) for c in range(len(table))]
            for t in range(len(table[0]))]


class _PackedLayout:
    """Where each operand of the packed substep lives. It depends only on the driver list, the
    batch size and whether pivot terms exist, so it is built once per simulator and size.

    One workspace holds, in this order, the stage-1 results, the substep's frame rows and the
    gathered state, so that a multiply's operands can span two of them: the stage-1 multiply
    takes frame rows and own-state rows as its right operand in one block.
    """

    def __init__(self, params: KernelParams, s_count: int, pivots: bool) -> None:
        nv = 2 if pivots else 1  # vectors rotated into the driver frame: frame_w (and frame_t)
        self.pivots, self.nv = pivots, nv
        qm, qc, cr, crv = _terms(QMUL), _terms(QMUL_CONJ), _terms(CROSS), _terms(CROSS, nv)
        spec: list[tuple[int, str]] = []
        frame: list[tuple[int, int]] = []  # (source row, sign); sources: [q, w, t, acc, one]
        src_v = (4, 7)
        src_acc, src_one = 10, 13

        def block(rows: list[tuple[int, str]]) -> slice:
            spec.extend(rows)
            return slice(len(spec) - len(rows), len(spec))

        def own(sign: int, i: int) -> tuple[int, str]:
            return ((_PQ if sign > 0 else _PNQ) + i, "own")

        # Frame rows: the rotated vectors, acc_kin, then stage 1's right operands (last, so
        # that the own-state rows gathered next continue the block).
        self.frame_v = slice(0, 3 * nv)
        frame += [(src_v[v] + c, 1) for v in range(nv) for c in range(3)]
        self.frame_acc = slice(3 * nv, 3 * nv + 3)
        frame += [(src_acc + c, 1) for c in range(3)]
        # Bone axis partial products (x y - w z, x x + z z, y z + w x), own state: the right
        # operands first in the gather, the left ones after stage 1's.
        ax_right = [own(1, i) for i in (2, 1, 3, 3, 3, 1)]
        ax_left = [own(1, 1), own(1, 1), own(1, 2), own(-1, 0), own(1, 3), own(1, 0)]
        block(ax_right)
        # Stage 1: target_q = fq (x) frame_q, u x v for the rotated vectors v (doubled after
        # the sum), and (with pivots) acc_kin * 1 + f_acc * 1, all in one multiply, laid out
        # term by term so that each term is one add.
        left, right = [], []
        for t in range(4):
            if pivots and t == 0:
                left += [(0, "one")] * 3
                right += [(src_acc + c, 1) for c in range(3)]
            if pivots and t == 1:
                left += [(_PAC + c, "driver") for c in range(3)]
                right += [(src_one, 1)] * 3
            left += [(_PQ + i, "driver") for _, i, _, _ in qm[t]]
            right += [(j, sign) for sign, _, j, _ in qm[t]]
            if t < 2:
                left += [(_PQ + 1 + i, "driver") for _, i, _, _ in crv[t]]
                right += [(src_v[v] + j, sign) for sign, _, j, v in crv[t]]
        s1_left = block(left + ax_left)
        frame += right
        self.s1_width = (3 if pivots else 0) + 4 + 3 * nv
        self.s1_rows = len(left)
        # Stage 2: u x t (second cross of the rotations, u's second term negated), + v (as
        # v * 1), + w t, and e = cur_q (x) conj(target_q) with signs folded into cur_q.
        left = []
        for t in range(4):
            if t == 0 or t == 1:
                left += [((_PQ if t == 0 else _PNQ) + 1 + i, "driver")
                         for _, i, _, _ in crv[t]]
            elif t == 2:
                left += [(0, "one")] * (3 * nv)
            else:
                left += [(_PQ, "driver")] * (3 * nv)
            left += [own(sign, i) for sign, i, _, _ in qc[t]]
        s2_left = block(left)
        fw = block([(_PW + c, "driver") for c in range(3)])
        af = fwp = None
        if pivots:
            af = block([(src + i, "driver") for t in range(2) for src in (_PAL, _PW)
                        for _, i, _, _ in cr[t]])
            fwp = block([(_PW + i, "driver") for t in range(2) for _, i, _, _ in cr[t]])
        # Final product exp (x) cur_q for q and -q at once (8 output rows per term).
        cqr = block([own(sign * flip, j) for t in range(4) for flip in (1, -1)
                     for sign, _, j, _ in qm[t]])
        self.gather = _gather_index(params.drivers, s_count, spec, _PACKED_ROWS)
        self.frame_rows = np.array([r for r, _ in frame])
        self.frame_signs = np.array([float(s) for _, s in frame])[:, None]
        # Workspace rows: [stage-1 output | frame rows | gathered state]. Stage-1 output:
        # [acc (pivots) | target_q | t | axis | gravity - acc].
        o_tq = 3 if pivots else 0
        o_t = o_tq + 4
        o_ax = o_t + 3 * nv
        self.o_tq, self.o_t, self.o_ax, self.o_rows = o_tq, o_t, o_ax, o_ax + 6
        g0 = self.o_rows
        d0 = g0 + len(frame)
        self.g_rows = slice(g0, d0)
        self.dg_rows = slice(d0, d0 + len(spec))
        self.ws_rows = d0 + len(spec)
        self.s1_left = slice(d0 + s1_left.start, d0 + s1_left.stop)
        self.s1_right = slice(d0 - len(right), d0 + len(ax_right))
        self.s2_left = slice(d0 + s2_left.start, d0 + s2_left.stop)
        self.fw = slice(d0 + fw.start, d0 + fw.stop)
        self.af = slice(d0 + af.start, d0 + af.stop) if af else None
        self.fwp = slice(d0 + fwp.start, d0 + fwp.stop) if fwp else None
        self.cqr = slice(d0 + cqr.start, d0 + cqr.stop)
        # Stage-2 right operands taken from the workspace, matching s2_left.
        pick = []
        for t in range(4):
            if t < 2:
                pick += [o_t + 3 * v + j for _, _, j, v in crv[t]]
            elif t == 2:
                pick += [g0 + self.frame_v.start + c for c in range(3 * nv)]
            else:
                pick += [o_t + c for c in range(3 * nv)]
            pick += [o_tq + j for _, _, j, _ in qc[t]]
        self.s2_pick = np.array(pick)
        self.s2_width = 3 * nv + 4
        self.r_pick = np.array([j for t in range(2) for _ in range(2) for _, _, j, _ in cr[t]])
        self.c_pick = np.array([j for t in range(2) for _, _, j, _ in cr[t]])
        self.f_pick = np.array([i for t in range(2) for _, i, _, _ in cr[t]]
                               + [3 + j for t in range(2) for _, _, j, _ in cr[t]])
        self.ex_pick = np.array([i for t in range(4) for _ in range(2) for _, i, _, _ in qm[t]])
        m = s_count * params.drivers.size
        self.one = np.ones(m)
        self.gravity = _per_element(params.gravity, s_count)
        self.c_pivot = _per_element(params.c_pivot, s_count, 3)
        self.coef = np.concatenate([_per_element(c, s_count, 3) for c in (
            params.c_keep, -params.c_theta, params.c_target, params.c_force)])
        self.dt3 = np.full((3, m), params.dt)
        self.inv_dt3 = np.full((3, m), 1.0 / params.dt)

    @staticmethod
    def get(params: KernelParams, s_count: int, pivots: bool) -> _PackedLayout:
        key = (s_count, pivots)
        if key not in params.layouts:
            params.layouts[key] = _PackedLayout(params, s_count, pivots)
        return params.layouts[key]

    def frames(self, data: KernelInput, flat: np.ndarray, n: int
               ) -> tuple[np.ndarray, np.ndarray]:
        """Frame rows ``[R, J', D]`` with the tables' signs folded in, one entry per (sample,
        next sample, window start), and each substep's entry ``[S, n]``.

        Windows of a bake share most samples, so entries are deduplicated for many windows;
        a few windows (the solver's variants) rarely share any.
        """
        count = data.frame_q.shape[1]
        if flat.shape[0] > 16:
            first = np.zeros((flat.shape[0], n), dtype=np.int64)
            first[:, 0] = 1
            keys = (flat[:, :n].astype(np.int64) * count + flat[:, 1:n + 1]) * 2 + first
            uniq, slot = np.unique(keys, return_inverse=True)
            start = (uniq % 2).astype(bool)
            nxt = (uniq // 2) % count
            cur = uniq // 2 // count
            slot = slot.reshape(flat.shape[0], n)
        else:
            cur, nxt = flat[:, :n].ravel(), flat[:, 1:n + 1].ravel()
            start = np.zeros((flat.shape[0], n), dtype=bool)
            start[:, 0] = True
            start = start.ravel()
            slot = np.arange(cur.size).reshape(flat.shape[0], n)
        acc = data.acc_kin.take(cur, axis=1)
        acc[:, start] = data.acc_kin_start.take(cur[start], axis=1)
        parts = [data.frame_q.take(cur, axis=1), data.frame_w.take(nxt, axis=1)]
        if self.pivots:
            parts.append(data.frame_t.take(cur, axis=1))
        else:
            parts.append(np.empty((3, cur.size, data.q0.shape[2])))
        parts += [acc, np.ones((1, cur.size, data.q0.shape[2]))]
        rows = np.concatenate(parts).take(self.frame_rows, axis=0)
        mul(rows.reshape(rows.shape[0], -1), self.frame_signs, rows.reshape(rows.shape[0], -1))
        return rows, slot


def _run_packed(params: KernelParams, data: KernelInput, sims: np.ndarray, n: int) -> np.ndarray:
    """The substep loop with operands laid out for few, wide numpy calls (small batches)."""
    d_count = params.drivers.size
    s_count = sims.size
    m = s_count * d_count
    lay = _PackedLayout.get(params, s_count, data.frame_t is not None)
    pivots, nv = lay.pivots, lay.nv
    frames, slot = lay.frames(data, data.flat[sims], n)
    ws = np.empty((lay.ws_rows, m))
    o1, g, dg = ws[:lay.o_rows], ws[lay.g_rows], ws[lay.dg_rows]
    g3 = g.reshape(-1, s_count, d_count)
    # Double-buffered state: a substep reads one buffer and writes the other.
    buffers = []
    for _ in range(2):
        x = np.zeros(_PACKED_ROWS * m + _PACKED_ROWS)
        x[_PACKED_ROWS * m + _PQ] = 1.0
        x[_PACKED_ROWS * m + _PNQ] = -1.0
        x[_PACKED_ROWS * m + _PNQ + 1:_PACKED_ROWS * m + _PNQ + 4] = -0.0
        buffers.append((x, x[:_PACKED_ROWS * m].reshape(_PACKED_ROWS, m)))
    rows0 = buffers[0][1]
    rows0[_PQ:_PQ + 4] = data.q0[:, sims].reshape(4, m)
    np.negative(rows0[_PQ:_PQ + 4], rows0[_PNQ:_PNQ + 4])
    rows0[_PW:_PW + 3] = data.w0[:, sims].reshape(3, m)
    rows0[_PAC:_PAC + 3] = data.acc0[:, sims].reshape(3, m)
    # Scratch and views, all made once.
    w1, w2, r1 = lay.s1_width, lay.s2_width, lay.s1_rows
    p1 = np.empty((r1 + 6, m))
    p2, o2 = np.empty((4 * w2, m)), np.empty((w2, m))
    t2 = np.empty((lay.s2_pick.size, m))
    rr, pa, c12 = np.empty((12, m)), np.empty((12, m)), np.empty((6, m))
    cc, pc, c3 = np.empty((6, m)), np.empty((6, m)), np.empty((3, m))
    ff, pf, f3 = np.empty((12, m)), np.empty((6, m)), np.empty((3, m))
    ps, v3, ex = np.empty((12, m)), np.empty((3, m)), np.empty((4, m))
    ex32, p32, qn = np.empty((32, m)), np.empty((32, m)), np.empty((8, m))
    ws_s1l, ws_s1r, ws_s2l = ws[lay.s1_left], ws[lay.s1_right], ws[lay.s2_left]
    dg_fw, dg_cqr = ws[lay.fw], ws[lay.cqr]
    dg_af = ws[lay.af] if pivots else None
    dg_fwp = ws[lay.fwp] if pivots else None
    g_acc = g[lay.frame_acc]
    p1_a, p1_b = p1[:w1], p1[w1:2 * w1]
    p1_c, p1_d = p1[2 * w1:2 * w1 + 4], p1[2 * w1 + 4:r1]
    p1_x, p1_y = p1[r1:r1 + 3], p1[r1 + 3:]
    o1_sum, o1_acc = o1[:w1], o1[:3]
    o1_tq = o1[lay.o_tq:lay.o_tq + 4]
    o1_ax, o1_ax1, o1_gma = o1[lay.o_ax:lay.o_ax + 3], o1[lay.o_ax + 1], o1[lay.o_ax + 3:]
    o1_tax, o1_axg = o1[lay.o_t:lay.o_ax + 3], o1[lay.o_ax:]
    p2_a, p2_b, p2_c, p2_d = p2[:w2], p2[w2:2 * w2], p2[2 * w2:3 * w2], p2[3 * w2:]
    o2_e, o2_r, o2_w = o2[3 * nv:], o2[3:6], o2[0:3]
    pa_a, pa_b, c12_a, c12_b, pc_a, pc_b = pa[:6], pa[6:], c12[:3], c12[3:], pc[:3], pc[3:]
    ff_a, ff_b, pf_a, pf_b = ff[:6], ff[6:], pf[:3], pf[3:]
    ps_a, ps_b, ps_c, ps_d = ps[0:3], ps[3:6], ps[6:9], ps[9:12]
    p32_a, p32_b, p32_c, p32_d = p32[:8], p32[8:16], p32[16:24], p32[24:]
    one, gravity, c_pivot, coef = lay.one, lay.gravity, lay.c_pivot, lay.coef
    dt3, inv_dt3 = lay.dt3, lay.inv_dt3
    qexp = _qexp_step(v3, ex)
    steps = []
    for parity in range(2):
        x, xs = buffers[parity]
        xn = buffers[1 - parity][1]
        steps.append((x, xs[_PW:_PW + 12], xs[_PW:_PW + 3], xs[_PTW:_PTW + 3],
                      xs[_PFO:_PFO + 3], _qlog_step(o2_e, xs[_PTH:_PTH + 3]),
                      xn[_PAC:_PAC + 3], xn[_PAL:_PAL + 3], xn[_PW:_PW + 3],
                      _normalize_step(qn[:4], xn[_PQ:_PQ + 8], qn)))
    gather, s2_pick, ex_pick, f_pick = lay.gather, lay.s2_pick, lay.ex_pick, lay.f_pick
    r_pick, c_pick = lay.r_pick, lay.c_pick
    columns = list(slot.T.copy())
    for k in range(n):
        x, stack, w_cur, tw_cur, fo_cur, qlog, acc_n, al_n, w_n, normalize = steps[k % 2]
        x.take(gather, None, dg, "clip")
        frames.take(columns[k], 1, g3, "clip")
        # Spring target, the first cross of both rotations, acc_kin + f_acc and the bone axis.
        mul(ws_s1l, ws_s1r, p1)
        add(p1_a, p1_b, o1_sum)
        add(o1_tq, p1_c, o1_tq)
        add(o1_tq, p1_d, o1_tq)
        add(p1_x, p1_y, o1_ax)
        add(o1_tax, o1_tax, o1_tax)
        sub(one, o1_ax1, o1_ax1)
        # Second cross of the rotations (rotated frame_w and pivot offset) and the deviation
        # quaternion e = cur_q (x) conj(target_q).
        ws.take(s2_pick, 0, t2, "clip")
        mul(ws_s2l, t2, p2)
        add(p2_a, p2_b, o2)
        add(o2, p2_c, o2)
        add(o2, p2_d, o2)
        add(dg_fw, o2_w, tw_cur)
        # Pivot acceleration: the driver's rigid-body terms at the pivot.
        if pivots:
            o2_r.take(r_pick, 0, rr, "clip")
            mul(dg_af, rr, pa)
            sub(pa_a, pa_b, c12)
            c12_b.take(c_pick, 0, cc, "clip")
            mul(dg_fwp, cc, pc)
            sub(pc_a, pc_b, c3)
            add(o1_acc, c12_a, o1_acc)
            add(o1_acc, c3, acc_n)
        else:
            acc_n[...] = g_acc
        qlog()
        sub(gravity, acc_n, o1_gma)
        o1_axg.take(f_pick, 0, ff, "clip")
        mul(ff_a, ff_b, pf)
        sub(pf_a, pf_b, f3)
        mul(c_pivot, f3, fo_cur)
        # Implicit damper, symplectic spring: one multiply over [w, theta, target_w, force].
        mul(stack, coef, ps)
        add(ps_a, ps_b, w_n)
        add(w_n, ps_c, w_n)
        add(w_n, ps_d, w_n)
        sub(w_n, w_cur, al_n)
        mul(al_n, inv_dt3, al_n)
        mul(w_n, dt3, v3)
        qexp()
        ex.take(ex_pick, 0, ex32, "clip")
        mul(ex32, dg_cqr, p32)
        add(p32_a, p32_b, qn)
        add(qn, p32_c, qn)
        add(qn, p32_d, qn)
        normalize()
    return buffers[n % 2][1][_PQ:_PQ + 4].reshape(4, s_count, d_count).copy()
