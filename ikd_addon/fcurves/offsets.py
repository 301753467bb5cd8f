"""Corrected curves: ``with_offset`` adds a smooth bump to a curve over a frame range and leaves
the animator's curve exactly as it was outside that range."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import FCurveError
from .bezier import _bez, _bez_d1, _flat_segments, _segment_controls, _solve_u
from .codes import (
    _INTERP_TO_NAME,
    BEZIER,
    CONSTANT,
    DEFAULT_AMPLITUDE,
    DEFAULT_BACK,
    DEFAULT_PERIOD,
    HD_ALIGNED,
    HD_AUTO,
    HD_AUTO_CLAMPED,
    HD_FREE,
    KEY_TOLERANCE,
    KEYFRAME_TYPES,
    LINEAR,
)
from .evaluate import _extrapolation_slope, evaluate
from .keys import FCurveKeys


def _interp_label(code: int) -> str:
    return _INTERP_TO_NAME.get(int(code), str(code)).replace("_", " ").title()


@dataclass
class _Pieces:
    """Each node interval [nodes[j], nodes[j+1]] as an exact piece of the original curve.

    A piece is a Bezier sub-curve of one original segment or a line (Linear segment,
    extrapolation, flat Bezier segment, unkeyed curve). ``q0..q3`` are its control points:
    for lines, handles at a third of the interval along the line.
    """

    is_line: np.ndarray  # [m-1] bool
    q0: np.ndarray  # [m-1, 2]
    q1: np.ndarray
    q2: np.ndarray
    q3: np.ndarray
    seg: np.ndarray  # [m-1] original segment index (-1 / n-1: before / after the keys)
    ctrl: np.ndarray  # [m-1, 4, 2] corrected original controls (Bezier pieces only)
    ua: np.ndarray  # [m-1] parameter range on the original segment (Bezier pieces only)
    ub: np.ndarray


def _pieces(keys: FCurveKeys, nodes: np.ndarray) -> _Pieces:
    """Vectorised: locate every node interval on the original curve and subdivide exactly."""
    n = len(keys)
    a = nodes[:-1]
    b = nodes[1:]
    k = a.size
    x = keys.co[:, 0]
    y = keys.co[:, 1]
    seg = np.full(k, -1)
    line_x0 = np.zeros(k)
    line_y0 = np.full(k, keys.default_value)
    line_m = np.zeros(k)
    is_line = np.ones(k, dtype=bool)
    ctrl = np.zeros((k, 4, 2))
    ua = np.zeros(k)
    ub = np.ones(k)
    if n:
        mid = 0.5 * (a + b)
        seg = np.searchsorted(x, mid, side="right") - 1  # -1 before, n-1 after the keys
        before = seg < 0
        after = seg >= n - 1
        line_x0[before], line_y0[before] = x[0], y[0]
        line_m[before] = _extrapolation_slope(keys, 0)
        line_x0[after], line_y0[after] = x[-1], y[-1]
        line_m[after] = _extrapolation_slope(keys, -1)
        inside = ~before & ~after
        si = seg[inside]
        ipo = keys.interpolation[si]
        line_x0[inside], line_y0[inside] = x[si], y[si]
        lin = ipo == LINEAR
        slopes = np.zeros(si.size)
        slopes[lin] = (y[si[lin] + 1] - y[si[lin]]) / (x[si[lin] + 1] - x[si[lin]])
        line_m[inside] = slopes
        bez = ipo == BEZIER
        bez[bez] = ~_flat_segments(keys, si[bez])
        is_line[np.flatnonzero(inside)[bez]] = False
    q0 = np.stack((a, line_y0 + line_m * (a - line_x0)), axis=-1)
    q3 = np.stack((b, line_y0 + line_m * (b - line_x0)), axis=-1)
    third = (b - a) / 3.0
    q1 = q0 + np.stack((third, line_m * third), axis=-1)
    q2 = q3 - np.stack((third, line_m * third), axis=-1)
    bz = np.flatnonzero(~is_line)
    if bz.size:
        c = _segment_controls(keys, seg[bz])
        ctrl[bz] = c
        at_start = a[bz] == x[seg[bz]]
        at_end = b[bz] == x[seg[bz] + 1]
        uu = _solve_u(np.concatenate((c[:, :, 0], c[:, :, 0])), np.concatenate((a[bz], b[bz])))
        ua_b = np.where(at_start, 0.0, uu[: bz.size])
        ub_b = np.where(at_end, 1.0, uu[bz.size :])
        ua[bz], ub[bz] = ua_b, ub_b
        pa = np.stack([_bez(c[:, :, i], ua_b) for i in (0, 1)], axis=-1)
        pb = np.stack([_bez(c[:, :, i], ub_b) for i in (0, 1)], axis=-1)
        pa[at_start] = c[at_start, 0]
        pb[at_end] = c[at_end, 3]
        pa[:, 0], pb[:, 0] = a[bz], b[bz]  # exact frames (the solve is exact to ~1e-16)
        da = np.stack([_bez_d1(c[:, :, i], ua_b) for i in (0, 1)], axis=-1)
        db = np.stack([_bez_d1(c[:, :, i], ub_b) for i in (0, 1)], axis=-1)
        du = (ub_b - ua_b)[:, None]
        q0[bz], q3[bz] = pa, pb
        q1[bz] = pa + du / 3.0 * da
        q2[bz] = pb - du / 3.0 * db
        whole = at_start & at_end
        q1[bz[whole]] = c[whole, 1]
        q2[bz[whole]] = c[whole, 2]
    return _Pieces(is_line, q0, q1, q2, q3, seg, ctrl, ua, ub)


def _violates_clamp(p: _Pieces) -> np.ndarray:
    """Pieces whose handles Blender would shorten (a handle longer than the piece)."""
    length = p.q3[:, 0] - p.q0[:, 0]
    tol = length * (1.0 + 1e-7)
    return ~p.is_line & (((p.q1[:, 0] - p.q0[:, 0]) > tol) | ((p.q3[:, 0] - p.q2[:, 0]) > tol))


def _add_vertex_nodes(
    keys: FCurveKeys, nodes: np.ndarray, f0: float, f1: float
) -> tuple[np.ndarray, float, float]:
    """Add a node where x'(u) of a segment is smallest when a piece around it would be clamped.

    A sub-curve of a Blender segment keeps its handles within its own length unless it contains
    the minimum of x'(u) (a convex quadratic): then its x'(u) Bernstein coefficients are all
    non-negative. So splitting there makes every piece safe. This happens only in segments
    with very long handles. Added nodes within KEY_TOLERANCE of that frame move onto it, the
    range ends f0/f1 too (they are not animator keys); next to an original key the split is
    skipped (Blender would merge the two keys). Returns the nodes and the (moved) f0, f1.
    """
    p = _pieces(keys, nodes)
    bad = np.flatnonzero(_violates_clamp(p))
    extra: list[float] = []
    drop: list[float] = []
    for j in bad:
        c = p.ctrl[j]
        d0, d1, d2 = np.diff(c[:, 0])
        curv = d0 - 2.0 * d1 + d2
        if curv <= 0:
            continue
        um = (d0 - d1) / curv
        if not p.ua[j] < um < p.ub[j]:
            continue
        xm = float(_bez(c[None, :, 0], np.array([um]))[0])
        near = nodes[np.abs(nodes - xm) <= KEY_TOLERANCE]
        if near.size and np.isin(near, keys.co[:, 0]).any():
            continue
        if f0 in near:
            f0 = xm
        if f1 in near:
            f1 = xm
        drop.extend(near.tolist())
        extra.append(xm)
    if not extra:
        return nodes, f0, f1
    nodes = np.unique(np.concatenate((nodes[~np.isin(nodes, drop)], extra)))
    return nodes, f0, f1


def _check_supported(keys: FCurveKeys, f0: float, f1: float, label: str) -> None:
    """Raise (animator-facing) when a segment overlapping (f0, f1) cannot be corrected."""
    x = keys.co[:, 0]
    for i in np.flatnonzero((x[:-1] < f1) & (x[1:] > f0)):
        ipo = int(keys.interpolation[i])
        if x[i + 1] <= x[i]:
            raise FCurveError(
                f"Keys on {label} at frame {x[i]:g} share a frame; IKD needs one key per frame"
            )
        if ipo not in (BEZIER, LINEAR):
            raise FCurveError(
                f"Keys on {label} between frames {x[i]:g} and {x[i + 1]:g} use "
                f"{_interp_label(ipo)} interpolation; IKD needs Bezier or Linear keys there"
            )


def _snap_to_key(x: np.ndarray, frame: float) -> float:
    if x.size:
        j = int(np.argmin(np.abs(x - frame)))
        if abs(x[j] - frame) <= KEY_TOLERANCE:
            return float(x[j])
    return frame


def _clean_key_frames(
    key_frames: np.ndarray | Sequence[float], f0: float, f1: float, existing: np.ndarray
) -> np.ndarray:
    """Requested key frames strictly inside (f0, f1), away from existing keys and each other."""
    kf = np.unique(np.asarray(key_frames, dtype=np.float64).reshape(-1))
    kf = kf[np.isfinite(kf) & (kf > f0 + KEY_TOLERANCE) & (kf < f1 - KEY_TOLERANCE)]
    if existing.size and kf.size:
        dist = np.abs(kf[:, None] - existing[None, :]).min(axis=1)
        kf = kf[dist > KEY_TOLERANCE]
    if kf.size > 1:
        kf = kf[np.concatenate(([True], np.diff(kf) > KEY_TOLERANCE))]
    return kf


def with_offset(
    keys: FCurveKeys,
    f0: float,
    f1: float,
    offset: Callable[[np.ndarray], np.ndarray],
    offset_slope: Callable[[np.ndarray], np.ndarray],
    key_frames: np.ndarray | Sequence[float],
    *,
    tolerance: float | None = None,
    label: str = "this channel",
    new_key_type: str = "GENERATED",
) -> FCurveKeys:
    """A new curve evaluating to ``original + offset`` on [f0, f1] and to the original elsewhere.

    ``offset(frames)`` is the correction delta (0 with zero slope at and beyond f0, f1) and
    ``offset_slope(frames)`` its derivative. The animator's keys all stay at their frames; keys
    are added at ``key_frames`` inside (f0, f1) (frames near an existing key or outside are
    skipped) and at f0, f1 unless a key is already there (f0/f1 within KEY_TOLERANCE of a key
    snap to it). Boundary segments are split exactly (de Casteljau) so the curve outside
    [f0, f1] is unchanged; for segments with extreme handles one more exact split key may be
    added where x'(u) is smallest, so that Blender never re-clamps a handle (if that point is
    within KEY_TOLERANCE of f0 or f1, the range end moves onto it).

    Inside, each key gets value original+delta and FREE handles whose slopes are the one-sided
    original slope plus delta'. The handles lie on the exact subdivision of the original
    segment, so the original shape is kept exactly and only delta is approximated (a cubic
    Hermite per key interval: exact at the keys, error about h^4/384 * max|delta^(4)| between).
    With ``tolerance``, intervals whose sampled error exceeds it are halved (up to 8 times).

    Raises ``ValueError`` (message meant for the animator) when a segment overlapping (f0, f1)
    is Constant or an easing type. The input is not modified.
    """
    f0 = float(f0)
    f1 = float(f1)
    if not (np.isfinite(f0) and np.isfinite(f1) and f0 < f1):
        raise FCurveError(f"invalid correction range {f0!r}..{f1!r}")
    x = keys.co[:, 0]
    f0 = _snap_to_key(x, f0)
    f1 = _snap_to_key(x, f1)
    if not f0 < f1:
        raise FCurveError(f"correction range {f0:g}..{f1:g} is shorter than {KEY_TOLERANCE} frames")
    _check_supported(keys, f0, f1, label)
    new_type = KEYFRAME_TYPES[new_key_type]
    kf = _clean_key_frames(key_frames, f0, f1, x)
    out = _build_offset(keys, f0, f1, offset, offset_slope, kf, new_type)
    if tolerance is None:
        return out
    fractions = np.array([0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875])
    for _ in range(8):
        nodes = out.co[:, 0]
        nodes = nodes[(nodes >= f0) & (nodes <= f1)]
        a, b = nodes[:-1], nodes[1:]
        samples = a[:, None] + (b - a)[:, None] * fractions[None, :]
        want = evaluate(keys, samples, snap=False) + np.asarray(offset(samples)).reshape(
            samples.shape
        )
        err = np.abs(evaluate(out, samples, snap=False) - want).max(axis=1)
        split = (err > tolerance) & ((b - a) > 4 * KEY_TOLERANCE)
        if not split.any():
            break
        kf = np.union1d(kf, 0.5 * (a[split] + b[split]))
        out = _build_offset(keys, f0, f1, offset, offset_slope, kf, new_type)
    return out


def _build_offset(
    keys: FCurveKeys,
    f0: float,
    f1: float,
    offset: Callable[[np.ndarray], np.ndarray],
    offset_slope: Callable[[np.ndarray], np.ndarray],
    kf: np.ndarray,
    new_type: int,
) -> FCurveKeys:
    """``with_offset`` for validated inputs and cleaned key frames ``kf``."""
    n = len(keys)
    x = keys.co[:, 0]
    # The modified region runs from the last original key at/before f0 to the first at/after
    # f1 (or from f0 / to f1 beyond the curve's ends or without keys). Keys outside it are
    # copied unchanged; the region's end keys keep their outer handle.
    i_lo = int(np.searchsorted(x, f0, side="right") - 1) if n else -1
    i_hi = int(np.searchsorted(x, f1, side="left")) if n else 0
    region_lo = x[i_lo] if i_lo >= 0 else f0
    region_hi = x[i_hi] if i_hi < n else f1
    inner_orig = x[(x > f0) & (x < f1)]
    nodes = np.unique(np.concatenate(([region_lo, f0, f1, region_hi], inner_orig, kf)))
    nodes, f0, f1 = _add_vertex_nodes(keys, nodes, f0, f1)
    m = nodes.size
    orig_index = np.full(m, -1)
    if n:
        pos = np.minimum(np.searchsorted(x, nodes), n - 1)
        hit = x[pos] == nodes
        orig_index[hit] = pos[hit]
    is_orig = orig_index >= 0

    # Original value at every node and the exact original piece of every interval.
    p = _pieces(keys, nodes)
    values = np.concatenate((p.q0[:, 1], p.q3[-1:, 1]))
    values[is_orig] = keys.co[orig_index[is_orig], 1]
    q1 = p.q1.copy()
    q2 = p.q2.copy()

    # Add the correction inside [f0, f1]: delta on the values (exactly 0 at f0 and f1), and
    # delta' * handle length on the handles, i.e. Hermite data for delta on the same curve.
    inner_iv = (nodes[:-1] >= f0) & (nodes[1:] <= f1)
    delta = np.zeros(m)
    dslope = np.zeros(m)
    strict = (nodes > f0) & (nodes < f1)
    inner_node = (nodes >= f0) & (nodes <= f1)
    if strict.any():
        delta[strict] = np.asarray(offset(nodes[strict]), dtype=np.float64).reshape(-1)
    if inner_node.any():
        dslope[inner_node] = np.asarray(offset_slope(nodes[inner_node]), dtype=np.float64).reshape(
            -1
        )
    jj = np.flatnonzero(inner_iv)
    q1[jj, 1] += delta[jj] + dslope[jj] * (q1[jj, 0] - nodes[jj])
    q2[jj, 1] += delta[jj + 1] + dslope[jj + 1] * (q2[jj, 0] - nodes[jj + 1])
    values = values + delta

    # Key attributes: originals keep theirs, new keys get Blender's defaults. Every interval
    # inside is Bezier; outside, Bezier pieces stay Bezier and line pieces become Linear.
    hl = np.empty((m, 2))
    hr = np.empty((m, 2))
    hl[1:] = q2
    hr[:-1] = q1
    # Exception: the line after a single key stays Bezier (handle along the line), because a
    # Linear single key would also change the extrapolation before it.
    outer_linear = ~inner_iv & p.is_line & ~((n == 1) & (orig_index[:-1] == 0))
    ipo = np.full(m, BEZIER, dtype=np.int8)
    ipo[:-1] = np.where(outer_linear, LINEAR, BEZIER)
    src = orig_index[is_orig]
    easing = np.zeros(m, dtype=np.int8)
    easing[is_orig] = keys.easing[src]
    back = np.full(m, DEFAULT_BACK)
    back[is_orig] = keys.back[src]
    amplitude = np.full(m, DEFAULT_AMPLITUDE)
    amplitude[is_orig] = keys.amplitude[src]
    period = np.full(m, DEFAULT_PERIOD)
    period[is_orig] = keys.period[src]
    ktype = np.full(m, new_type, dtype=np.int8)
    ktype[is_orig] = keys.type[src]
    # All handles placed here are FREE, which Blender never recalculates.
    hlt = np.full(m, HD_FREE, dtype=np.int8)
    hrt = np.full(m, HD_FREE, dtype=np.int8)

    # A Linear piece outside keeps the original key's (unused) handle on that side.
    for j in np.flatnonzero(outer_linear):
        if orig_index[j] >= 0:
            hr[j] = keys.handle_right[orig_index[j]]
        if orig_index[j + 1] >= 0:
            hl[j + 1] = keys.handle_left[orig_index[j + 1]]
    # The region's first key: an original keeps its outer handle; a new first key of the
    # curve gets one along the original extrapolation.
    k = orig_index[0]
    if k >= 0:
        hl[0] = keys.handle_left[k]
        hlt[0] = _stable_outer_type(keys.handle_left_type[k])
    else:
        reach = _extrapolation_reach(nodes[1] - nodes[0])
        slope0 = _extrapolation_slope(keys, 0) if n else 0.0
        hl[0] = (nodes[0] - reach, values[0] - slope0 * reach)
    # The region's last key: an original keeps its outer handle and its interpolation (which
    # governs the segment after it); a new last key extends the original extrapolation.
    k = orig_index[-1]
    if k >= 0:
        hr[-1] = keys.handle_right[k]
        hrt[-1] = _stable_outer_type(keys.handle_right_type[k])
        ipo[-1] = keys.interpolation[k]
    else:
        reach = _extrapolation_reach(nodes[-1] - nodes[-2])
        slope1 = _extrapolation_slope(keys, -1) if n else 0.0
        hr[-1] = (nodes[-1] + reach, values[-1] + slope1 * reach)

    region = FCurveKeys(
        np.stack((nodes, values), axis=-1), hl, hr, ipo, easing, back, amplitude, period,
        hlt, hrt, ktype, keys.extrapolation if n else "CONSTANT", keys.default_value,
    )  # fmt: skip
    if n == 0:
        return region
    index = np.arange(n)
    out = _concat(keys, index < i_lo, region, index > i_hi)
    _keep_extrapolation(keys, out)
    return out


def _keep_extrapolation(orig: FCurveKeys, new: FCurveKeys) -> None:
    """Make ``new`` extend beyond its end keys with the original slopes (in place).

    Blender extrapolates along the end key's outer handle, or towards its neighbour key when
    the end key is Linear; a correction can change that neighbour or the key's interpolation.
    The first key's interpolation governs its segment, so there the outer handle is re-aimed;
    the last key's interpolation only drives extrapolation, so it becomes Bezier if needed.
    """
    if new.extrapolation != "LINEAR" or len(new) == 0:
        return
    for end in (0, -1):
        want = _extrapolation_slope(orig, end)
        have = _extrapolation_slope(new, end)
        if abs(have - want) <= 1e-12 * max(1.0, abs(want)):
            continue
        x, y = new.co[end]
        if end == 0:
            if new.interpolation[0] in (CONSTANT, LINEAR):
                continue  # slope fixed by the first segment itself (unchanged by construction)
            reach = _extrapolation_reach(
                max(3.0 * (x - new.handle_left[0, 0]), new.co[1, 0] - x if len(new) > 1 else 0.0)
            )
            new.handle_left[0] = (x - reach, y - want * reach)
            new.handle_left_type[0] = HD_FREE
        else:
            reach = _extrapolation_reach(
                max(3.0 * (new.handle_right[-1, 0] - x), x - new.co[-2, 0] if len(new) > 1 else 0.0)
            )
            new.interpolation[-1] = BEZIER
            new.handle_right[-1] = (x + reach, y + want * reach)
            new.handle_right_type[-1] = HD_FREE


def _extrapolation_reach(gap: float) -> float:
    """Frame length of a handle that only sets the extrapolation direction: a third of the key
    gap, but at least one frame, so float32 rounding of the handle barely tilts the line."""
    return max(gap / 3.0, 1.0)


def _stable_outer_type(code: int) -> int:
    """Auto handles depend on the neighbouring keys, which a correction changes; ALIGNED next
    to a FREE handle is never recalculated by Blender, so the outside curve stays put."""
    return HD_ALIGNED if int(code) in (HD_AUTO, HD_AUTO_CLAMPED) else int(code)


def _concat(
    keys: FCurveKeys, before: np.ndarray, region: FCurveKeys, after: np.ndarray
) -> FCurveKeys:
    def cat(name: str) -> np.ndarray:
        src = getattr(keys, name)
        return np.concatenate((src[before], getattr(region, name), src[after]))

    return FCurveKeys(
        cat("co"), cat("handle_left"), cat("handle_right"), cat("interpolation"), cat("easing"),
        cat("back"), cat("amplitude"), cat("period"), cat("handle_left_type"),
        cat("handle_right_type"), cat("type"), keys.extrapolation, keys.default_value,
    )  # fmt: skip
