"""Evaluating F-curves as Blender's ``FCurve.evaluate`` does: one curve (``evaluate``) or all
curves of a rig at once (``evaluate_many``, the same bits), extrapolation included."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .bezier import _bezier_float32, _flat_segments, _segment_controls, _segment_u_at, _x_table
from .codes import BEZIER, BLENDER_KEY_THRESHOLD, CONSTANT, LINEAR
from .easing import _eval_easing
from .keys import KEY_ARRAYS, FCurveKeys


def _extrapolation_slope(keys: FCurveKeys, end: int) -> float:
    """Slope Blender extends the curve with beyond key ``end`` (0 or -1)."""
    n = len(keys)
    e = end % n
    ipo = int(keys.interpolation[e])
    if keys.extrapolation == "CONSTANT" or ipo == CONSTANT:
        return 0.0
    x, y = keys.co[e]
    if ipo == LINEAR:
        if n == 1:
            return 0.0
        nb = e + 1 if end == 0 else e - 1
        fac = keys.co[nb, 0] - x
        return 0.0 if fac == 0.0 else float((keys.co[nb, 1] - y) / fac)
    # Any other type (Bezier and the easings): the direction of the outer handle.
    hx, hy = keys.handle_left[e] if end == 0 else keys.handle_right[e]
    fac = x - hx
    return 0.0 if fac == 0.0 else float((y - hy) / fac)


def evaluate(
    keys: FCurveKeys,
    frames: np.ndarray | Sequence[float] | float,
    *,
    default: float | None = None,
    snap: bool = True,
    float32: bool = False,
) -> np.ndarray:
    """Value of the curve at ``frames`` as Blender's ``FCurve.evaluate`` computes it.

    Vectorised over frames (any shape). Without keys returns ``default`` (or the curve's
    ``default_value``). ``snap`` reproduces Blender's rule that a frame within 1e-4 of a key
    returns that key's value exactly; turn it off to get the mathematically continuous curve.
    By default the curve is evaluated in float64 (the exact curve of the stored keys).
    ``float32=True`` mimics Blender's single-precision Bezier root solve instead; Blender's own
    result differs from the exact one by about eps32 * |dy/du| / x'(u), noticeable only where a
    segment end is steep, and this mode reproduces that too (used to validate the model).
    Each value depends on its own frame only; ``evaluate_many`` gives the same bits.
    """
    f_in = np.asarray(frames, dtype=np.float64)
    if len(keys) == 0:
        value = keys.default_value if default is None else float(default)
        return np.full(f_in.shape, value)
    return evaluate_many([keys], f_in, snap=snap, float32=float32)[0]


def evaluate_many(
    curves: Sequence[FCurveKeys],
    frames: np.ndarray | Sequence[float] | float,
    *,
    snap: bool = True,
    float32: bool = False,
) -> np.ndarray:
    """Values ``[len(curves), *frames.shape]`` of many curves at the same frames, in one pass.

    Why: sampling a trajectory evaluates hundreds of curves at thousands of frames. Here the
    segment search, the Bezier root solve and the interpolation run for all (curve, frame)
    pairs at once, and curves keyed with the same timing (same key and handle frames, e.g.
    the channels of one bone) share one root solve. Row ``i`` equals
    ``evaluate(curves[i], frames, snap=snap, float32=float32)`` bit for bit; a curve without
    keys gives its ``default_value``. Keys must be sorted by frame (as Blender keeps them).
    """
    f_in = np.asarray(frames, dtype=np.float64)
    f = f_in.reshape(-1)
    if float32:
        f = f.astype(np.float32).astype(np.float64)
    out = np.empty((len(curves), f.size))
    keyed = [i for i, k in enumerate(curves) if len(k)]
    if keyed and len(keyed) == len(curves):
        _evaluate_keyed(curves, f, snap, float32, out)
    elif curves:
        for i, k in enumerate(curves):
            if not len(k):
                out[i] = k.default_value
        if keyed:
            part = np.empty((len(keyed), f.size))
            _evaluate_keyed([curves[i] for i in keyed], f, snap, float32, part)
            out[keyed] = part
    return out.reshape((len(curves), *f_in.shape))


# Where a (curve, frame) pair lies: before the first key, after the last, within 1e-4 of the
# key starting / ending its segment (Blender returns that key's value), or inside a segment.
_BEFORE, _AFTER, _AT_LEFT, _AT_RIGHT, _INSIDE = range(5)
# How the inside of a segment is evaluated.
_SEG_CONST, _SEG_LINEAR, _SEG_BEZIER, _SEG_EASE = range(4)
_NO_CODES = np.zeros(0, dtype=np.int8)


# The arrays that shape the curve: all but the handle and key types.
_EVAL_ARRAYS = KEY_ARRAYS[:8]


@dataclass
class _Packed:
    """The keys of several curves concatenated (segments never cross curves)."""

    keys: FCurveKeys  # handle and key types left empty (evaluation does not use them)
    start: np.ndarray  # [C] index of each curve's first key
    count: np.ndarray  # [C] number of keys (> 0)


def _pack(curves: Sequence[FCurveKeys]) -> _Packed:
    count = np.fromiter((len(k) for k in curves), dtype=np.intp, count=len(curves))
    start = np.zeros_like(count)
    np.cumsum(count[:-1], out=start[1:])
    if len(curves) == 1:
        return _Packed(curves[0], start, count)
    arrays = [np.concatenate([getattr(k, name) for k in curves]) for name in _EVAL_ARRAYS]
    return _Packed(FCurveKeys.unchecked(*arrays, _NO_CODES, _NO_CODES, _NO_CODES), start, count)


def _timing_groups(curves: Sequence[FCurveKeys]) -> tuple[np.ndarray, np.ndarray]:
    """Group of each curve by its key and handle frames, and the first curve of each group.

    Why: everything up to the Bezier parameter u (segment search, key snap, handle correction
    in x, root solve) depends on those frames only, so curves that share them share u."""
    if len(curves) == 1:
        return np.zeros(1, dtype=np.intp), np.zeros(1, dtype=np.intp)
    groups: dict[bytes, int] = {}
    group = np.empty(len(curves), dtype=np.intp)
    first: list[int] = []
    for i, k in enumerate(curves):
        sig = k.co[:, 0].tobytes() + k.handle_left[:, 0].tobytes() + k.handle_right[:, 0].tobytes()
        g = groups.setdefault(sig, len(first))
        if g == len(first):
            first.append(i)
        group[i] = g
    return group, np.array(first, dtype=np.intp)


def _frame_order(f: np.ndarray) -> np.ndarray | None:
    """Permutation sorting the frames, or None when they are sorted already (the usual case)."""
    if f.size < 2 or bool(np.all(f[1:] >= f[:-1])):
        return None
    return np.argsort(f, kind="stable")


def _segment_index(
    x: np.ndarray, start: np.ndarray, count: np.ndarray, f: np.ndarray, order: np.ndarray | None
) -> np.ndarray:
    """[C, F] segment of each curve (keys ``x[start:start + count]``) holding each frame:
    ``searchsorted(keys, f, 'right') - 1`` clipped to the curve's segments, relative to its
    first key.

    Why counting: with the frames sorted once, the number of a curve's keys at or before each
    frame is a cumulative sum of where its keys fall among the frames (exact integers).
    """
    c, n = start.size, f.size
    if c == 1:
        keys = x[start[0] : start[0] + count[0]]
        seg = np.searchsorted(keys, f, side="right").reshape(1, n)
    else:
        fs = f if order is None else f[order]
        curve = np.repeat(np.arange(c), count)
        rank = np.searchsorted(fs, x[_ranges(start, count)], side="left")  # frames before key
        hist = np.bincount(curve * (n + 1) + rank, minlength=c * (n + 1)).reshape(c, n + 1)
        if order is None:
            seg = np.cumsum(hist[:, :n], axis=1)
        else:
            seg = np.empty((c, n), dtype=np.intp)
            seg[:, order] = np.cumsum(hist[:, :n], axis=1)  # keys <= the r-th smallest frame
    seg -= 1
    np.clip(seg, 0, np.maximum(count - 2, 0)[:, None], out=seg)
    return seg


def _ranges(start: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Concatenated ``arange(start[i], start[i] + count[i])``."""
    total = int(count.sum())
    return np.arange(total) + np.repeat(start - (np.cumsum(count) - count), count)


def _locate(x: np.ndarray, start: np.ndarray, count: np.ndarray, f: np.ndarray, snap: bool):
    """Pair class [C, F] and segment start key [C, F] (an index into ``x``) of each curve at
    each frame."""
    n = f.size
    order = _frame_order(f)
    key = _segment_index(x, start, count, f, order)
    key += start[:, None]
    before = f <= x[start][:, None]
    after = ~before & (f >= x[start + count - 1][:, None])
    where = np.full(key.shape, _INSIDE, dtype=np.int8)
    where[before] = _BEFORE
    where[after] = _AFTER
    single = np.flatnonzero(count == 1)
    if single.size:  # only NaN frames are inside a single key: Blender gives the key
        rows = where[single]
        rows[rows == _INSIDE] = _AT_LEFT
        where[single] = rows
    if not snap:
        return where, key
    # Frames within 1e-4 of a key (compared in float32, as Blender): only frames near some
    # key of the curve can be, so test those candidates (found per key) and no others.
    fs = f if order is None else f[order]
    keys = _ranges(start, count)
    xk = x[keys]
    reach = 2.0 * float(BLENDER_KEY_THRESHOLD) + 2.5e-7 * (np.abs(xk) + 1.0)  # float32 slack
    lo = np.searchsorted(fs, xk - reach, side="left")
    hi = np.searchsorted(fs, xk + reach, side="right")
    hits = hi - lo
    if not hits.any():
        return where, key
    rank = _ranges(lo, hits)
    cand = np.repeat(np.repeat(np.arange(start.size), count), hits) * n + (
        rank if order is None else order[rank]
    )
    cand = cand[where.reshape(-1)[cand] == _INSIDE]
    ks = key.reshape(-1)[cand]
    f32 = f[cand % n].astype(np.float32)
    x32 = x.astype(np.float32)
    near_l = np.abs(f32 - x32[ks]) <= BLENDER_KEY_THRESHOLD
    near_r = np.abs(x32[ks + 1] - f32) <= BLENDER_KEY_THRESHOLD
    flat = where.reshape(-1)
    flat[cand[near_r]] = _AT_RIGHT
    flat[cand[near_l]] = _AT_LEFT
    return where, key


def _segment_tables(p: _Packed) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per key, as the start of a segment: how the segment is evaluated, its corrected Bezier
    x controls [N, 4] (any interpolation: curves of one timing group share them) and for Bezier
    segments the value coefficients [4, N] of 1, u, u^2, u^3 (Blender's ``berekeny`` form).
    A curve's last key starts no segment: CONST and zeros."""
    keys = p.keys
    n = len(keys)
    valid = np.ones(n, dtype=bool)
    valid[p.start + p.count - 1] = False
    s = np.flatnonzero(valid)
    ipo = keys.interpolation[s]
    timed = keys.co[s + 1, 0] - keys.co[s, 0] > 0
    bezier = ipo == BEZIER
    curved = bezier & ~_flat_segments(keys, s)  # a flat segment is its first key's value
    k = np.where(ipo == LINEAR, _SEG_LINEAR, np.where(curved, _SEG_BEZIER, _SEG_EASE))
    k[~timed | (ipo == CONSTANT) | (bezier & ~curved)] = _SEG_CONST
    kind = np.full(n, _SEG_CONST, dtype=np.int8)
    kind[s] = k
    cx = np.zeros((n, 4))
    coef = np.zeros((4, n))
    st = s[timed]
    if st.size:
        ctrl = _segment_controls(keys, st)
        cx[st] = ctrl[:, :, 0]
        sb = k[timed] == _SEG_BEZIER
        c0, c1, c2, c3 = (ctrl[sb, i, 1] for i in range(4))
        coef[:, st[sb]] = (
            c0, 3.0 * (c1 - c0), 3.0 * (c0 - 2.0 * c1 + c2), c3 - c0 + 3.0 * (c1 - c2)
        )  # fmt: skip
    return kind, cx, coef


def _evaluate_keyed(
    curves: Sequence[FCurveKeys], f: np.ndarray, snap: bool, float32: bool, out: np.ndarray
) -> None:
    """``evaluate_many`` for curves that all have keys, into ``out`` [C, F]."""
    n = f.size
    p = _pack(curves)
    group, first = _timing_groups(curves)
    shared = first.size < len(curves)
    x = p.keys.co[:, 0]
    y = p.keys.co[:, 1]
    # Pair classes and segments per timing group, on the keys of its first curve.
    g_where, g_key = _locate(x, p.start[first], p.count[first], f, snap)
    kind, cx, coef = _segment_tables(p)
    if shared:
        where = g_where[group].reshape(-1)
        key = (g_key[group] + (p.start - p.start[first][group])[:, None]).reshape(-1)
    else:
        where = g_where.reshape(-1)
        key = g_key.reshape(-1)
    res = out.reshape(-1)
    if float32:
        rest = np.flatnonzero(where != _INSIDE)
        inside = np.flatnonzero(where == _INSIDE)
        res[inside] = _eval_other(p.keys, kind, key[inside], f[inside % n], True)
    else:
        bulk = (where == _INSIDE) & (kind[key] == _SEG_BEZIER)
        rest = np.flatnonzero(~bulk)
        if rest.size < bulk.size:
            _eval_bezier(bulk, group if shared else None, first.size, g_key, cx, coef, key, f, res)
    if not rest.size:
        return

    codes = where[rest]
    kr = key[rest]
    row = rest // n
    fr = f[rest - row * n]
    vals = np.empty(rest.size)
    present = np.bincount(codes, minlength=5)
    if present[_BEFORE] or present[_AFTER]:
        linear = np.array([k.extrapolation == "LINEAR" for k in curves])
        if linear.any():
            slope0, slope1 = _end_slopes(p, linear)
        else:
            slope0 = slope1 = np.zeros(len(curves))
    for code in np.flatnonzero(present):
        sel = np.flatnonzero(codes == code)
        if code == _BEFORE:
            r = row[sel]
            e = p.start[r]
            vals[sel] = y[e] - slope0[r] * (x[e] - fr[sel])
        elif code == _AFTER:
            r = row[sel]
            e = p.start[r] + p.count[r] - 1
            vals[sel] = y[e] - slope1[r] * (x[e] - fr[sel])
        elif code == _AT_LEFT:
            vals[sel] = y[kr[sel]]
        elif code == _AT_RIGHT:
            vals[sel] = y[kr[sel] + 1]
        else:
            vals[sel] = _eval_other(p.keys, kind, kr[sel], fr[sel], float32)
    res[rest] = vals


def _eval_bezier(
    bulk: np.ndarray,
    group: np.ndarray | None,
    groups: int,
    g_key: np.ndarray,
    cx: np.ndarray,
    coef: np.ndarray,
    key: np.ndarray,
    f: np.ndarray,
    res: np.ndarray,
) -> None:
    """Values of the Bezier pairs ``bulk`` (flat [C * F]) into ``res``; other pairs get junk.

    u is solved once per timing group and frame, then every pair is evaluated densely (no
    index lists: cheaper than selecting the few pairs that are not inside a Bezier segment).
    """
    n = f.size
    if group is None:
        g_bulk = bulk
    else:  # a group needs u at a frame if any of its curves does
        order = np.argsort(group, kind="stable")
        heads = np.flatnonzero(np.diff(group[order], prepend=-1))
        g_bulk = np.logical_or.reduceat(bulk.reshape(-1, n)[order], heads, axis=0).reshape(-1)
    todo = np.flatnonzero(g_bulk)
    u = np.zeros(groups * n)
    ok = np.ones(groups * n, dtype=bool)
    u[todo], ok[todo] = _segment_u_at(cx, _x_table(cx), g_key.reshape(-1)[todo], f[todo % n])
    if group is not None:
        u = u.reshape(groups, n)[group].reshape(-1)
        ok = ok.reshape(groups, n)[group].reshape(-1)
    # Horner, c0 + u (c1 + u (c2 + u c3)), in place.
    np.take(coef[3], key, out=res)
    res *= u
    res += np.take(coef[2], key)
    res *= u
    res += np.take(coef[1], key)
    res *= u
    res += np.take(coef[0], key)
    if not ok.all():
        res[bulk & ~ok] = 0.0  # Blender finds no root there


def _eval_other(
    keys: FCurveKeys, kind: np.ndarray, seg: np.ndarray, f: np.ndarray, float32: bool
) -> np.ndarray:
    """Inside non-Bezier segments (and Bezier ones in float32): frames strictly inside."""
    kinds = kind[seg]
    out = np.empty(f.shape)
    for k in np.unique(kinds):
        sel = np.flatnonzero(kinds == k)
        s, fs = seg[sel], f[sel]
        if k == _SEG_CONST:
            out[sel] = keys.co[s, 1]
        elif k == _SEG_LINEAR:
            x0 = keys.co[s, 0]
            y0 = keys.co[s, 1]
            out[sel] = (keys.co[s + 1, 1] - y0) * (fs - x0) / (keys.co[s + 1, 0] - x0) + y0
        elif k == _SEG_BEZIER:  # float32 mode only: the others are done in bulk
            out[sel] = _bezier_float32(keys, s, fs)
        else:
            out[sel] = _eval_easing(keys, s, fs)
    return out


def _end_slopes(p: _Packed, linear: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``_extrapolation_slope`` of every packed curve at its first and at its last key."""
    x = p.keys.co[:, 0]
    y = p.keys.co[:, 1]
    last = p.start + p.count - 1
    slopes = []
    for e, nb, handle in (
        (p.start, p.start + 1, p.keys.handle_left),
        (last, last - 1, p.keys.handle_right),
    ):
        nb = np.where(p.count > 1, nb, e)
        ipo = p.keys.interpolation[e]
        with np.errstate(divide="ignore", invalid="ignore"):
            fac = x[nb] - x[e]
            to_neighbour = np.where(fac == 0.0, 0.0, (y[nb] - y[e]) / fac)
            fac = x[e] - handle[e, 0]
            along_handle = np.where(fac == 0.0, 0.0, (y[e] - handle[e, 1]) / fac)
        s = np.where(ipo == LINEAR, to_neighbour, along_handle)
        slopes.append(np.where(linear & (ipo != CONSTANT), s, 0.0))
    return slopes[0], slopes[1]
