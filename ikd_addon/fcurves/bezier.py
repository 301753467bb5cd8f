"""Bezier segments as Blender evaluates them: handle correction, solving x(u) = frame for u
(Newton with Blender's own cubic solver as the float32 reference), flat-segment shortcut."""

from __future__ import annotations

import numpy as np

from .codes import _FLT_EPSILON
from .keys import FCurveKeys


def _segment_controls(keys: FCurveKeys, seg: np.ndarray) -> np.ndarray:
    """Control points [k, 4, 2] of segments ``seg`` after ``BKE_fcurve_correct_bezpart``.

    Blender (4.x/5.0) shortens each handle on its own, along its direction, so that its frame
    extent does not exceed the segment's length; this keeps x(u) monotonic.
    """
    p0 = keys.co[seg]
    p1 = keys.handle_right[seg].copy()
    p2 = keys.handle_left[seg + 1].copy()
    p3 = keys.co[seg + 1]
    h1 = p0 - p1
    h2 = p3 - p2
    length = p3[:, 0] - p0[:, 0]
    len1 = np.abs(h1[:, 0])
    len2 = np.abs(h2[:, 0])
    active = (len1 + len2) != 0.0
    m1 = active & (len1 > length)
    m2 = active & (len2 > length)
    if m1.any():
        fac = length[m1] / len1[m1]
        p1[m1] = p0[m1] - fac[:, None] * h1[m1]
    if m2.any():
        fac = length[m2] / len2[m2]
        p2[m2] = p3[m2] - fac[:, None] * h2[m2]
    return np.stack((p0, p1, p2, p3), axis=1)


def _bez(c: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Cubic Bernstein polynomial; ``c`` [..., 4] coefficients, ``u`` [...]."""
    v = 1.0 - u
    return v * v * v * c[..., 0] + 3.0 * u * v * (v * c[..., 1] + u * c[..., 2]) + u**3 * c[..., 3]


def _bez_d1(c: np.ndarray, u: np.ndarray) -> np.ndarray:
    v = 1.0 - u
    d0 = c[..., 1] - c[..., 0]
    d1 = c[..., 2] - c[..., 1]
    d2 = c[..., 3] - c[..., 2]
    return 3.0 * (v * v * d0 + 2.0 * u * v * d1 + u * u * d2)


def _bez_d2(c: np.ndarray, u: np.ndarray) -> np.ndarray:
    e0 = c[..., 2] - 2.0 * c[..., 1] + c[..., 0]
    e1 = c[..., 3] - 2.0 * c[..., 2] + c[..., 1]
    return 6.0 * ((1.0 - u) * e0 + u * e1)


def _bez_d3(c: np.ndarray) -> np.ndarray:
    return 6.0 * (c[..., 3] - 3.0 * c[..., 2] + 3.0 * c[..., 1] - c[..., 0])


# Newton iterations for u work on chunks that stay in the CPU cache.
_SOLVE_CHUNK = 1 << 15
_SOLVE_TOL = 1e-15


def _x_table(cx: np.ndarray) -> np.ndarray:
    """Rows [7, k] for ``_solve_u_at`` from corrected x controls [k, 4]: x0, the span for the
    first guess, and the power-basis coefficients of x(u) - x0 (Blender's ``berekeny`` form)
    and of x'(u)."""
    x0, x1, x2, x3 = cx[:, 0], cx[:, 1], cx[:, 2], cx[:, 3]
    span = x3 - x0
    c1 = 3.0 * (x1 - x0)
    c2 = 3.0 * (x0 - 2.0 * x1 + x2)
    c3 = span + 3.0 * (x1 - x2)
    return np.stack((x0, np.where(span > 0, span, 1.0), c1, c2, c3, 2.0 * c2, 3.0 * c3))


def _solve_u(cx: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Parameter u in [0, 1] with x(u) = f, for monotonic segments (safeguarded Newton)."""
    return _solve_u_at(_x_table(cx), np.arange(f.size), f)


def _solve_u_at(table: np.ndarray, seg: np.ndarray, f: np.ndarray) -> np.ndarray:
    """``_solve_u`` for frames ``f`` in the segments ``seg`` (columns of an ``_x_table``).

    Each u depends only on its own segment and frame (an element stops iterating once its
    step or bracket is below 1e-15), so results do not depend on what else is solved with it.
    """
    u = np.empty(f.shape)
    for a in range(0, f.size, _SOLVE_CHUNK):
        b = a + _SOLVE_CHUNK
        u[a:b] = _solve_u_chunk(*(np.take(row, seg[a:b]) for row in table), f[a:b])
    return u


def _solve_u_chunk(
    x0: np.ndarray,
    span: np.ndarray,
    c1: np.ndarray,
    c2: np.ndarray,
    c3: np.ndarray,
    d2: np.ndarray,
    d3: np.ndarray,
    f: np.ndarray,
) -> np.ndarray:
    e = x0 - f  # x(u) - f = e + u (c1 + u (c2 + u c3)), with this constant term exact
    u = np.clip((f - x0) / span, 0.0, 1.0)
    lo = np.zeros_like(u)
    hi = np.ones_like(u)
    out = np.empty_like(u)
    active = np.arange(u.size)
    frozen = np.zeros(u.size, dtype=bool)  # done, but still in the arrays (not yet compacted)
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(100):
            r = e + u * (c1 + u * (c2 + u * c3))
            lo = np.where(r <= 0.0, u, lo)
            hi = np.where(r >= 0.0, u, hi)
            un = u - r / (c1 + u * (d2 + u * d3))
            un = np.where((un >= lo) & (un <= hi), un, 0.5 * (lo + hi))  # also catches NaN
            done = (np.abs(un - u) <= _SOLVE_TOL) | (hi - lo <= _SOLVE_TOL)
            u = np.where(frozen, u, un)
            frozen |= done
            left = u.size - np.count_nonzero(frozen)
            if not left:
                out[active] = u
                return out
            if left <= u.size // 2:  # drop the finished elements
                out[active[frozen]] = u[frozen]
                keep = ~frozen
                active = active[keep]
                u, lo, hi, e, c1, c2, c3, d2, d3 = (
                    a[keep] for a in (u, lo, hi, e, c1, c2, c3, d2, d3)
                )
                frozen = np.zeros(u.size, dtype=bool)
    out[active] = u
    return out


def _blender_findzero(f: np.ndarray, cx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Blender's ``findzero``/``solve_cubic`` root order, for non-monotonic (odd) segments.

    Used only when a handle lies on the wrong side of its key (possible through Python without
    ``fcurve.update()``); then several roots exist and Blender takes the first one it finds.
    """
    f32 = np.float32
    q0, q1, q2, q3 = (cx[:, i].astype(f32) for i in range(4))
    x = f.astype(f32)
    c0 = (q0 - x).astype(np.float64)
    c1 = (f32(3.0) * (q1 - q0)).astype(np.float64)
    c2 = (f32(3.0) * (q0 - f32(2.0) * q1 + q2)).astype(np.float64)
    c3 = (q3 - q0 + f32(3.0) * (q1 - q2)).astype(np.float64)
    small = -1.0e-10
    out = np.zeros_like(c0)
    ok = np.zeros(c0.shape, dtype=bool)

    def take(cand: np.ndarray, mask: np.ndarray) -> None:
        cand32 = cand.astype(f32).astype(np.float64)
        good = mask & ~ok & (cand32 >= small) & (cand32 <= float(f32(1.000001)))
        out[good] = cand32[good]
        ok[good] = True

    def cbrt(d: np.ndarray) -> np.ndarray:  # Blender's sqrt3d
        mag = np.exp(np.log(np.where(d == 0, 1.0, np.abs(d))) / 3.0)
        return np.where(d == 0, 0.0, np.where(d < 0, -mag, mag))

    with np.errstate(all="ignore"):
        cubic = c3 != 0.0
        a = np.where(cubic, c2 / c3, 0.0) / 3.0
        b = np.where(cubic, c1 / c3, 0.0)
        c = np.where(cubic, c0 / c3, 0.0)
        p = b / 3.0 - a * a
        q = (2 * a * a * a - a * b + c) / 2.0
        d = q * q + p * p * p
        m = cubic & (d > 0)
        t = np.sqrt(np.where(m, d, 0.0))
        take(cbrt(-q + t) + cbrt(-q - t) - a, m)
        m = cubic & (d == 0)
        t = cbrt(-q)
        take(2 * t - a, m)
        take(-t - a, m)
        m = cubic & (d < 0)
        phi = np.arccos(np.clip(-q / np.sqrt(np.where(m, -(p * p * p), 1.0)), -1, 1))
        t = np.sqrt(np.where(m, -p, 0.0))
        pc = np.cos(phi / 3)
        qs = np.sqrt(3 - 3 * pc * pc)
        take(2 * t * pc - a, m)
        take(-t * (pc + qs) - a, m)
        take(-t * (pc - qs) - a, m)
        quad = ~cubic & (c2 != 0.0)
        disc = c1 * c1 - 4 * c2 * c0
        sq = np.sqrt(np.where(quad & (disc > 0), disc, 0.0))
        take((-c1 - sq) / (2 * c2), quad & (disc > 0))
        take((-c1 + sq) / (2 * c2), quad & (disc > 0))
        take(-c1 / (2 * c2), quad & (disc == 0))
        lin = ~cubic & (c2 == 0.0) & (c1 != 0.0)
        take(-c0 / c1, lin)
        zero = ~cubic & (c2 == 0.0) & (c1 == 0.0) & (c0 == 0.0)
        take(np.zeros_like(c0), zero)
    return out, ok


def _bezier_float32(keys: FCurveKeys, seg: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Bezier segments the way Blender computes them: float32 handle correction, ``findzero``
    on float32 coefficients with a double-precision cubic solve, float32 ``berekeny``."""
    f32 = np.float32
    p0 = keys.co[seg].astype(f32)
    p1 = keys.handle_right[seg].astype(f32)
    p2 = keys.handle_left[seg + 1].astype(f32)
    p3 = keys.co[seg + 1].astype(f32)
    h1 = p0 - p1
    h2 = p3 - p2
    length = p3[:, 0] - p0[:, 0]
    len1 = np.abs(h1[:, 0])
    len2 = np.abs(h2[:, 0])
    active = (len1 + len2) != 0
    with np.errstate(divide="ignore", invalid="ignore"):
        m1 = active & (len1 > length)
        fac = (length / len1)[:, None]
        p1 = np.where(m1[:, None], p0 - fac * h1, p1)
        m2 = active & (len2 > length)
        fac = (length / len2)[:, None]
        p2 = np.where(m2[:, None], p3 - fac * h2, p2)
    cx = np.stack((p0[:, 0], p1[:, 0], p2[:, 0], p3[:, 0]), axis=1).astype(np.float64)
    u, ok = _blender_findzero(f, cx)
    t = u.astype(f32)
    c0 = p0[:, 1]
    c1 = f32(3.0) * (p1[:, 1] - p0[:, 1])
    c2 = f32(3.0) * (p0[:, 1] - f32(2.0) * p1[:, 1] + p2[:, 1])
    c3 = p3[:, 1] - p0[:, 1] + f32(3.0) * (p1[:, 1] - p2[:, 1])
    y = c0 + t * c1 + t * t * c2 + t * t * t * c3
    return np.where(ok, y.astype(np.float64), 0.0)


def _segment_u(cx: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """u for frame f in each segment (corrected x controls ``cx`` [k, 4]), and whether Blender
    finds it."""
    return _segment_u_at(cx, _x_table(cx), np.arange(f.size), f)


def _segment_u_at(
    cx: np.ndarray, table: np.ndarray, seg: np.ndarray, f: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``_segment_u`` for frames ``f`` in segments ``seg`` (rows of ``cx``, columns of its
    ``_x_table``)."""
    mono = (cx[:, 1] >= cx[:, 0]) & (cx[:, 2] <= cx[:, 3])
    if mono.all():
        return _solve_u_at(table, seg, f), np.ones(f.shape, dtype=bool)
    mono = mono[seg]
    u = np.zeros(f.shape)
    ok = np.ones(f.shape, dtype=bool)
    if mono.any():
        u[mono] = _solve_u_at(table, seg[mono], f[mono])
    odd = ~mono
    u[odd], ok[odd] = _blender_findzero(f[odd], cx[seg[odd]])
    return u, ok


def _flat_segments(keys: FCurveKeys, seg: np.ndarray) -> np.ndarray:
    """Blender's shortcut: a Bezier segment whose key and handle values agree within FLT_EPSILON
    evaluates to the first key's value everywhere."""
    v1 = keys.co[seg, 1]
    v2 = keys.handle_right[seg, 1]
    v3 = keys.handle_left[seg + 1, 1]
    v4 = keys.co[seg + 1, 1]
    return (
        (np.abs(v1 - v4) < _FLT_EPSILON)
        & (np.abs(v2 - v3) < _FLT_EPSILON)
        & (np.abs(v3 - v4) < _FLT_EPSILON)
    )
