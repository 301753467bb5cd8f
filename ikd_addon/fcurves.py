"""Numpy model of Blender F-curves (keyframes only: no modifiers, no drivers).

Why: the solver works on whole trajectories in numpy, and the keys it writes back must give the
trajectory it computed *as Blender evaluates them*. So this module reproduces Blender's own
``FCurve.evaluate`` (``fcurve_eval_keyframes`` in ``blenkernel/intern/fcurve.cc``), for one curve
(``evaluate``) or for all curves of a rig at once (``evaluate_many``, same bits), gives curve
slopes, and builds corrected curves (``with_offset``) that leave the animator's curve untouched
outside the corrected frame range.

Enumerations are stored as small ints with Blender's own RNA values, so the Blender side can move
them with ``foreach_get``/``foreach_set``; the name tables below map them to identifiers.
This module must never import ``bpy`` or ``mathutils``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

# Blender's RNA enum values (checked against bpy 5.0.1: Keyframe.bl_rna enum_items).
INTERPOLATIONS: dict[str, int] = {
    "CONSTANT": 0,
    "LINEAR": 1,
    "BEZIER": 2,
    "BACK": 3,
    "BOUNCE": 4,
    "CIRC": 5,
    "CUBIC": 6,
    "ELASTIC": 7,
    "EXPO": 8,
    "QUAD": 9,
    "QUART": 10,
    "QUINT": 11,
    "SINE": 12,
}
EASINGS: dict[str, int] = {"AUTO": 0, "EASE_IN": 1, "EASE_OUT": 2, "EASE_IN_OUT": 3}
HANDLE_TYPES: dict[str, int] = {"FREE": 0, "AUTO": 1, "VECTOR": 2, "ALIGNED": 3, "AUTO_CLAMPED": 4}
KEYFRAME_TYPES: dict[str, int] = {
    "KEYFRAME": 0,
    "EXTREME": 1,
    "BREAKDOWN": 2,
    "JITTER": 3,
    "MOVING_HOLD": 4,
    "GENERATED": 5,
}
EXTRAPOLATIONS: tuple[str, ...] = ("CONSTANT", "LINEAR")

CONSTANT, LINEAR, BEZIER = 0, 1, 2
BACK, BOUNCE, CIRC, CUBIC, ELASTIC, EXPO, QUAD, QUART, QUINT, SINE = range(3, 13)
AUTO, EASE_IN, EASE_OUT, EASE_IN_OUT = 0, 1, 2, 3
HD_FREE, HD_AUTO, HD_VECTOR, HD_ALIGNED, HD_AUTO_CLAMPED = 0, 1, 2, 3, 4

# Defaults Blender gives a key inserted through the UI / keyframe_points.insert().
DEFAULT_BACK = 1.70158
DEFAULT_AMPLITUDE = 0.8
DEFAULT_PERIOD = 4.1

# Blender's fcurve_eval_keyframes_interpolate: a frame within this of a key returns its value.
BLENDER_KEY_THRESHOLD = np.float32(0.0001)
_FLT_EPSILON = float(np.finfo(np.float32).eps)
# with_offset: frames closer than this to a key are treated as that key. Blender merges keys
# up to 0.01 frames apart whenever it tidies a curve (FCurve.update(), most Graph Editor edits).
KEY_TOLERANCE = 0.02

# Easing types whose AUTO mode means "ease out" (the others default to "ease in").
_AUTO_EASE_OUT = (BACK, BOUNCE, ELASTIC)

_INTERP_TO_NAME = {v: k for k, v in INTERPOLATIONS.items()}


def _codes(values: object, table: dict[str, int], n: int, what: str) -> np.ndarray:
    """Enum values (names, codes, scalar or per key) -> a new int8 array of Blender codes.

    Why bounds only: every table holds the codes 0..len-1, so a code is valid when it lies in
    that range; int8 input (what Blender and this module produce) is checked with one max.
    """
    hi = len(table) - 1
    if isinstance(values, np.ndarray) and values.dtype.char == "b" and values.shape == (n,):
        if n and _max_byte(values) > hi:
            raise ValueError(f"invalid {what} code {int(values[(values < 0) | (values > hi)][0])}")
        return values.copy()
    if isinstance(values, str):
        if values not in table:
            raise ValueError(f"unknown {what} {values!r}; expected one of {list(table)}")
        return np.full(n, table[values], dtype=np.int8)
    arr = np.asarray(values)
    if arr.ndim == 0:
        arr = np.full(n, arr.item())
    if arr.dtype.kind in "US":
        try:
            arr = np.array([table[str(v)] for v in arr.reshape(-1)], dtype=np.int8)
        except KeyError as exc:
            known = list(table)
            raise ValueError(f"unknown {what} {exc.args[0]!r}; expected one of {known}") from None
    elif arr.dtype.char == "b":
        arr = arr.reshape(-1).copy()
    else:
        wide = arr.reshape(-1).astype(np.int64)
        if wide.size and (wide.min() < 0 or wide.max() > hi):
            raise ValueError(f"invalid {what} code {int(wide[(wide < 0) | (wide > hi)][0])}")
        arr = wide.astype(np.int8)
    if arr.shape != (n,):
        raise ValueError(f"{what}: expected {n} values, got {arr.shape[0]}")
    if n and _max_byte(arr) > hi:
        raise ValueError(f"invalid {what} code {int(arr[(arr < 0) | (arr > hi)][0])}")
    return arr


def _max_byte(codes: np.ndarray) -> int:
    """Largest code of a non-empty int8 array read as unsigned (negative codes give >= 128).

    Why two ways: for the few keys of a typical curve Python's bytes max is ~4x faster than a
    numpy reduction."""
    if codes.size <= 64:
        return max(codes.tobytes())
    return int(codes.view(np.uint8).max())


def names(codes: np.ndarray, table: dict[str, int]) -> list[str]:
    """Blender identifiers of a code array: ``names(keys.interpolation, INTERPOLATIONS)``."""
    inverse = {v: k for k, v in table.items()}
    return [inverse[int(c)] for c in np.asarray(codes).reshape(-1)]


@dataclass(eq=False)
class FCurveKeys:
    """One F-curve's keyframes as numpy arrays (the data ``fcurve.keyframe_points`` holds).

    ``co``, ``handle_left``, ``handle_right``: [N, 2] float64 (frame, value), sorted by frame.
    Enumerations are int8 arrays of Blender codes (see the tables above); the constructor also
    takes identifiers ('BEZIER', ...) or one value for all keys. ``default_value`` is what a
    curve without keys evaluates to (an unkeyed channel's static value).
    """

    co: np.ndarray
    handle_left: np.ndarray
    handle_right: np.ndarray
    interpolation: np.ndarray
    easing: np.ndarray
    back: np.ndarray
    amplitude: np.ndarray
    period: np.ndarray
    handle_left_type: np.ndarray
    handle_right_type: np.ndarray
    type: np.ndarray
    extrapolation: str = "CONSTANT"
    default_value: float = 0.0

    def __post_init__(self) -> None:
        co = np.array(self.co, dtype=np.float64).reshape(-1, 2)
        n = co.shape[0]
        self.co = co
        for name in ("handle_left", "handle_right"):
            arr = np.array(getattr(self, name), dtype=np.float64).reshape(-1, 2)
            if arr.shape != (n, 2):
                raise ValueError(f"{name}: expected shape ({n}, 2), got {arr.shape}")
            setattr(self, name, arr)
        for name in ("back", "amplitude", "period"):
            arr = np.array(getattr(self, name), dtype=np.float64)
            arr = np.full(n, float(arr)) if arr.ndim == 0 else arr.reshape(-1)
            if arr.shape != (n,):
                raise ValueError(f"{name}: expected {n} values, got {arr.shape[0]}")
            setattr(self, name, arr)
        self.interpolation = _codes(self.interpolation, INTERPOLATIONS, n, "interpolation")
        self.easing = _codes(self.easing, EASINGS, n, "easing")
        self.handle_left_type = _codes(self.handle_left_type, HANDLE_TYPES, n, "handle type")
        self.handle_right_type = _codes(self.handle_right_type, HANDLE_TYPES, n, "handle type")
        self.type = _codes(self.type, KEYFRAME_TYPES, n, "keyframe type")
        if self.extrapolation not in EXTRAPOLATIONS:
            raise ValueError(f"extrapolation must be one of {EXTRAPOLATIONS}")
        self.default_value = float(self.default_value)

    @classmethod
    def unchecked(
        cls,
        co: np.ndarray,
        handle_left: np.ndarray,
        handle_right: np.ndarray,
        interpolation: np.ndarray,
        easing: np.ndarray,
        back: np.ndarray,
        amplitude: np.ndarray,
        period: np.ndarray,
        handle_left_type: np.ndarray,
        handle_right_type: np.ndarray,
        type: np.ndarray,
        extrapolation: str = "CONSTANT",
        default_value: float = 0.0,
    ) -> FCurveKeys:
        """Wrap arrays already in stored form (float64 [N, 2] / [N], valid int8 codes [N]).

        Why: keys read from Blender or built here need neither copies nor checks; this takes
        the arrays as they are (no copy: the caller hands them over).
        """
        self = object.__new__(cls)
        self.__dict__.update(
            co=co,
            handle_left=handle_left,
            handle_right=handle_right,
            interpolation=interpolation,
            easing=easing,
            back=back,
            amplitude=amplitude,
            period=period,
            handle_left_type=handle_left_type,
            handle_right_type=handle_right_type,
            type=type,
            extrapolation=extrapolation,
            default_value=float(default_value),
        )
        return self

    # -- construction -------------------------------------------------------------------------

    @classmethod
    def empty(cls, value: float = 0.0, extrapolation: str = "CONSTANT") -> FCurveKeys:
        """A curve without keys that stands for a channel with the constant ``value``."""
        if extrapolation not in EXTRAPOLATIONS:
            raise ValueError(f"extrapolation must be one of {EXTRAPOLATIONS}")
        z2 = np.zeros((0, 2))
        z = np.zeros(0)
        codes = np.zeros(0, dtype=np.int8)
        return cls.unchecked(z2, z2.copy(), z2.copy(), codes, codes.copy(), z, z.copy(),
                             z.copy(), codes.copy(), codes.copy(), codes.copy(), extrapolation,
                             float(value))

    constant = empty

    @classmethod
    def from_points(
        cls,
        frames: Sequence[float] | np.ndarray,
        values: Sequence[float] | np.ndarray,
        *,
        handle_left: np.ndarray | None = None,
        handle_right: np.ndarray | None = None,
        interpolation: object = "BEZIER",
        easing: object = "AUTO",
        back: object = DEFAULT_BACK,
        amplitude: object = DEFAULT_AMPLITUDE,
        period: object = DEFAULT_PERIOD,
        handle_left_type: object = "FREE",
        handle_right_type: object = "FREE",
        type: object = "KEYFRAME",
        extrapolation: str = "CONSTANT",
        default_value: float = 0.0,
    ) -> FCurveKeys:
        """Keys at (frames, values); missing handles are flat at a third of the key spacing."""
        x = np.asarray(frames, dtype=np.float64).reshape(-1)
        y = np.asarray(values, dtype=np.float64).reshape(-1)
        if x.shape != y.shape:
            raise ValueError("frames and values differ in length")
        if x.size > 1 and np.any(np.diff(x) <= 0):
            raise ValueError("frames must be strictly increasing")
        gap = np.diff(x) / 3.0 if x.size > 1 else np.ones(0)
        left_gap = np.concatenate(([gap[0] if gap.size else 1.0], gap))
        right_gap = np.concatenate((gap, [gap[-1] if gap.size else 1.0]))
        if handle_left is None:
            handle_left = np.stack((x - left_gap, y), axis=-1)
        if handle_right is None:
            handle_right = np.stack((x + right_gap, y), axis=-1)
        return cls(
            np.stack((x, y), axis=-1),
            handle_left,
            handle_right,
            interpolation,
            easing,
            back,
            amplitude,
            period,
            handle_left_type,
            handle_right_type,
            type,
            extrapolation,
            default_value,
        )

    # -- helpers ------------------------------------------------------------------------------

    def __len__(self) -> int:
        return int(self.co.shape[0])

    @property
    def frames(self) -> np.ndarray:
        return self.co[:, 0]

    @property
    def values(self) -> np.ndarray:
        return self.co[:, 1]

    def copy(self) -> FCurveKeys:
        """Deep copy (all arrays copied)."""
        return FCurveKeys(
            self.co.copy(),
            self.handle_left.copy(),
            self.handle_right.copy(),
            self.interpolation.copy(),
            self.easing.copy(),
            self.back.copy(),
            self.amplitude.copy(),
            self.period.copy(),
            self.handle_left_type.copy(),
            self.handle_right_type.copy(),
            self.type.copy(),
            self.extrapolation,
            self.default_value,
        )

    def same_data(self, other: FCurveKeys) -> bool:
        """True when every key array and the extrapolation are identical (bit for bit)."""
        arrays = (
            "co",
            "handle_left",
            "handle_right",
            "interpolation",
            "easing",
            "back",
            "amplitude",
            "period",
            "handle_left_type",
            "handle_right_type",
            "type",
        )
        return self.extrapolation == other.extrapolation and all(
            np.array_equal(getattr(self, a), getattr(other, a)) for a in arrays
        )

    def as_float32(self) -> FCurveKeys:
        """The curve as Blender stores it (floats rounded to float32), for exact comparisons."""
        out = self.copy()
        for name in ("co", "handle_left", "handle_right", "back", "amplitude", "period"):
            setattr(out, name, getattr(out, name).astype(np.float32).astype(np.float64))
        return out


def key_range(keys: FCurveKeys, start: int, stop: int) -> FCurveKeys:
    """Keys ``start:stop`` of a curve (views, not copies), with its extrapolation."""
    pick = slice(start, stop)
    return FCurveKeys.unchecked(
        keys.co[pick], keys.handle_left[pick], keys.handle_right[pick],
        keys.interpolation[pick], keys.easing[pick], keys.back[pick], keys.amplitude[pick],
        keys.period[pick], keys.handle_left_type[pick], keys.handle_right_type[pick],
        keys.type[pick], extrapolation=keys.extrapolation, default_value=keys.default_value)


def joined(parts: Sequence[FCurveKeys]) -> FCurveKeys:
    """Consecutive key ranges of one curve as one curve (the first part's extrapolation)."""
    names = ("co", "handle_left", "handle_right", "interpolation", "easing", "back",
             "amplitude", "period", "handle_left_type", "handle_right_type", "type")
    arrays = [np.concatenate([getattr(p, name) for p in parts]) for name in names]
    return FCurveKeys.unchecked(*arrays, extrapolation=parts[0].extrapolation,
                                default_value=parts[0].default_value)


def deciding_keys(keys: FCurveKeys, first: float, last: float) -> tuple[int, int]:
    """Index range ``[start, stop)`` of the keys that decide a curve on ``[first, last]``
    (frames): those inside and one on each side. Every segment there depends on its two end
    keys only, so evaluating those keys alone gives the curve's values bit for bit; beyond an
    end of the curve the end key stays, and with it the extrapolation."""
    n = len(keys)
    frames = keys.co[:, 0]
    start = max(int(np.searchsorted(frames, first, side="right")) - 1, 0)
    stop = min(int(np.searchsorted(frames, last, side="left")) + 1, n - 1)
    return start, max(stop + 1, start)


def cropped(keys: FCurveKeys, first: float, last: float) -> FCurveKeys:
    """The curve reduced to the keys that decide it on ``[first, last]`` (see
    :func:`deciding_keys`): a long capture is sampled at the cost of that span."""
    if len(keys) < 3:
        return keys
    start, stop = deciding_keys(keys, first, last)
    return keys if (start, stop) == (0, len(keys)) else key_range(keys, start, stop)


# ------------------------------------------------------------------------------------------------
# Bezier segment geometry (after Blender's handle correction)
# ------------------------------------------------------------------------------------------------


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


# ------------------------------------------------------------------------------------------------
# Easing (Robert Penner's equations as in blenlib/intern/easing.cc)
# ------------------------------------------------------------------------------------------------


def _elastic_blend(time, change, duration, amplitude, s, f):
    t = np.abs(s)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(amplitude != 0, f * amplitude / np.abs(change), 0.0)
        near = np.abs(time * duration) < t
        lam = np.abs(time * duration) / t
        f = np.where(near, f * lam + (1.0 - lam), f)
    return np.where(change != 0, f, 1.0)


def _elastic(mode, time, begin, change, duration, amplitude, period):
    """Blender's elastic ease in / out / in-out (``mode`` 1, 2, 3)."""
    tau = 2.0 * np.pi
    with np.errstate(divide="ignore", invalid="ignore"):
        if mode == EASE_IN_OUT:
            tt = time / (duration / 2.0)
            end = tt == 2.0
            tt = tt - 1.0
            period = np.where(period != 0, period, duration * (0.3 * 1.5))
        else:
            tt = time / duration
            end = tt == 1.0
            tt = tt - 1.0 if mode == EASE_IN else -tt
            period = np.where(period != 0, period, duration * 0.3)
        low = (amplitude == 0) | (amplitude < np.abs(change))
        s_low = period / 4.0
        ratio = np.clip(change / np.where(amplitude != 0, amplitude, 1.0), -1.0, 1.0)
        s = np.where(low, s_low, period / tau * np.arcsin(ratio))
        f = np.where(low, _elastic_blend(tt, change, duration, amplitude, s_low, 1.0), 1.0)
        amp = np.where(low, change, amplitude)

        def wave(t):
            return amp * np.power(2.0, 10.0 * t) * np.sin((t * duration - s) * tau / period)

        if mode == EASE_IN:
            val = -f * wave(tt) + begin
        elif mode == EASE_OUT:
            val = f * wave(tt) + change + begin
        else:
            val = np.where(
                tt < 0, -0.5 * f * wave(tt) + begin, 0.5 * f * wave(-tt) + change + begin
            )
    val = np.where(end, begin + change, val)
    return np.where(time == 0, begin, val)


def _bounce_out(t, b, c, d):
    t = t / d
    k = 7.5625
    return np.select(
        [t < 1 / 2.75, t < 2 / 2.75, t < 2.5 / 2.75],
        [
            c * (k * t * t) + b,
            c * (k * (t - 1.5 / 2.75) ** 2 + 0.75) + b,
            c * (k * (t - 2.25 / 2.75) ** 2 + 0.9375) + b,
        ],
        c * (k * (t - 2.625 / 2.75) ** 2 + 0.984375) + b,
    )


def _bounce_in(t, b, c, d):
    return c - _bounce_out(d - t, 0.0, c, d) + b


_POW_MIN = 0.0009765625
_POW_SCALE = 1.0 / (1.0 - 0.0009765625)


def _expo_in(t, b, c, d):
    return np.where(t == 0, b, c * (np.power(2.0, 10 * (t / d - 1)) - _POW_MIN) * _POW_SCALE + b)


def _expo_out(t, b, c, d):
    return np.where(t == 0, b, c * (1 - (np.power(2.0, -10 * t / d) - _POW_MIN) * _POW_SCALE) + b)


def _ease(ipo: int, mode: int, t, b, c, d, back, amp, per):
    """One easing interpolation (type ``ipo``, resolved mode 1/2/3) evaluated on arrays."""
    if ipo == BACK:
        s = back
        if mode == EASE_IN:
            x = t / d
            return c * x * x * ((s + 1) * x - s) + b
        if mode == EASE_OUT:
            x = t / d - 1
            return c * (x * x * ((s + 1) * x + s) + 1) + b
        s = s * 1.525
        x = t / (d / 2)
        y = x - 2.0
        return np.where(
            x < 1,
            c / 2 * (x * x * ((s + 1) * x - s)) + b,
            c / 2 * (y * y * ((s + 1) * y + s) + 2) + b,
        )
    if ipo == BOUNCE:
        if mode == EASE_IN:
            return _bounce_in(t, b, c, d)
        if mode == EASE_OUT:
            return _bounce_out(t, b, c, d)
        return np.where(
            t < d / 2,
            _bounce_in(t * 2, 0.0, c, d) * 0.5 + b,
            _bounce_out(t * 2 - d, 0.0, c, d) * 0.5 + c * 0.5 + b,
        )
    if ipo == CIRC:
        with np.errstate(invalid="ignore"):
            if mode == EASE_IN:
                x = t / d
                return -c * (np.sqrt(1 - x * x) - 1) + b
            if mode == EASE_OUT:
                x = t / d - 1
                return c * np.sqrt(1 - x * x) + b
            x = t / (d / 2)
            y = x - 2.0
            return np.where(
                x < 1, -c / 2 * (np.sqrt(1 - x * x) - 1) + b, c / 2 * (np.sqrt(1 - y * y) + 1) + b
            )
    if ipo in (CUBIC, QUART, QUINT):
        power = {CUBIC: 3, QUART: 4, QUINT: 5}[ipo]
        sign = -1.0 if ipo == QUART else 1.0  # quart "out" is 1 - (t-1)^4, the others 1 + (t-1)^n
        if mode == EASE_IN:
            return c * (t / d) ** power + b
        if mode == EASE_OUT:
            return c * (sign * (t / d - 1) ** power + 1) + b
        x = t / (d / 2)
        return np.where(x < 1, c / 2 * x**power + b, c / 2 * (sign * (x - 2) ** power + 2) + b)
    if ipo == ELASTIC:
        return _elastic(mode, t, b, c, d, amp, per)
    if ipo == EXPO:
        if mode == EASE_IN:
            return _expo_in(t, b, c, d)
        if mode == EASE_OUT:
            return _expo_out(t, b, c, d)
        dh = d / 2.0
        ch = c / 2.0
        return np.where(t <= dh, _expo_in(t, b, ch, dh), _expo_out(t - dh, b + ch, ch, dh))
    if ipo == QUAD:
        x = t / d
        if mode == EASE_IN:
            return c * x * x + b
        if mode == EASE_OUT:
            return -c * x * (x - 2) + b
        x = t / (d / 2)
        y = x - 1.0
        return np.where(x < 1, c / 2 * x * x + b, -c / 2 * (y * (y - 2) - 1) + b)
    if ipo == SINE:
        if mode == EASE_IN:
            return -c * np.cos(t / d * (np.pi / 2)) + c + b
        if mode == EASE_OUT:
            return c * np.sin(t / d * (np.pi / 2)) + b
        return -c / 2 * (np.cos(np.pi * t / d) - 1) + b
    raise ValueError(f"not an easing interpolation: {ipo}")


def _resolve_easing(ipo: np.ndarray, easing: np.ndarray) -> np.ndarray:
    """Blender's AUTO easing: ease out for Back/Bounce/Elastic, ease in for the others."""
    auto = np.where(np.isin(ipo, _AUTO_EASE_OUT), EASE_OUT, EASE_IN)
    return np.where(easing == AUTO, auto, easing)


def _eval_easing(keys: FCurveKeys, seg: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Easing interpolation of segments ``seg`` at frames ``f`` (inside each segment)."""
    out = np.empty(f.shape)
    ipo = keys.interpolation[seg]
    mode = _resolve_easing(ipo, keys.easing[seg])
    b = keys.co[seg, 1]
    c = keys.co[seg + 1, 1] - b
    d = keys.co[seg + 1, 0] - keys.co[seg, 0]
    t = f - keys.co[seg, 0]
    for kind in np.unique(ipo):
        for m in (EASE_IN, EASE_OUT, EASE_IN_OUT):
            sel = (ipo == kind) & (mode == m)
            if sel.any():
                out[sel] = _ease(
                    int(kind),
                    m,
                    t[sel],
                    b[sel],
                    c[sel],
                    d[sel],
                    keys.back[seg][sel],
                    keys.amplitude[seg][sel],
                    keys.period[seg][sel],
                )
    return out


# ------------------------------------------------------------------------------------------------
# Evaluation
# ------------------------------------------------------------------------------------------------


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


_EVAL_ARRAYS = (
    "co",
    "handle_left",
    "handle_right",
    "interpolation",
    "easing",
    "back",
    "amplitude",
    "period",
)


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


# ------------------------------------------------------------------------------------------------
# Slopes
# ------------------------------------------------------------------------------------------------


def _bezier_slope(ctrl: np.ndarray, u: np.ndarray) -> np.ndarray:
    """dy/dx of Bezier segments at u; at a zero-length handle, the limit (next derivative)."""
    cx = ctrl[:, :, 0]
    cy = ctrl[:, :, 1]
    dx = _bez_d1(cx, u)
    dy = _bez_d1(cy, u)
    scale = np.maximum(np.abs(cx[:, 3] - cx[:, 0]), 1e-300)
    tiny = np.abs(dx) <= 1e-12 * scale
    if tiny.any():
        dx2 = _bez_d2(cx, u)
        dy2 = _bez_d2(cy, u)
        use2 = tiny & (np.abs(dx2) > 1e-12 * scale)
        dx = np.where(use2, dx2, dx)
        dy = np.where(use2, dy2, dy)
        use3 = tiny & ~use2
        if use3.any():
            dx = np.where(use3, _bez_d3(cx), dx)
            dy = np.where(use3, _bez_d3(cy), dy)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = dy / dx
    return np.where(np.isfinite(s), s, 0.0)


def slope(
    keys: FCurveKeys, frames: np.ndarray | Sequence[float] | float, side: str = "right"
) -> np.ndarray:
    """Derivative dvalue/dframe of the evaluated curve, one-sided at keys.

    ``side='right'`` is the slope just after each frame, ``'left'`` just before (they differ at
    keys with broken handles or changing interpolation). Continuous curve (no 1e-4 key snap).
    """
    if side not in ("left", "right"):
        raise ValueError("side must be 'left' or 'right'")
    f_in = np.asarray(frames, dtype=np.float64)
    f = f_in.reshape(-1)
    n = len(keys)
    out = np.zeros(f.shape)
    if n == 0:
        return out.reshape(f_in.shape)
    x = keys.co[:, 0]
    if side == "right":
        before = f < x[0]
        after = f >= x[-1]
    else:
        before = f <= x[0]
        after = f > x[-1]
    out[before] = _extrapolation_slope(keys, 0)
    out[after] = _extrapolation_slope(keys, -1)
    inside = ~(before | after)
    if inside.any() and n > 1:
        fi = f[inside]
        search = "right" if side == "right" else "left"
        seg = np.clip(np.searchsorted(x, fi, side=search) - 1, 0, n - 2)
        out[inside] = _segment_slopes(keys, seg, fi)
    return out.reshape(f_in.shape)


def _segment_slopes(keys: FCurveKeys, seg: np.ndarray, f: np.ndarray) -> np.ndarray:
    out = np.zeros(f.shape)
    ipo = keys.interpolation[seg]
    x0 = keys.co[seg, 0]
    x1 = keys.co[seg + 1, 0]
    dur = x1 - x0
    const = (ipo == CONSTANT) | (dur == 0)
    lin = ~const & (ipo == LINEAR)
    out[lin] = (keys.co[seg[lin] + 1, 1] - keys.co[seg[lin], 1]) / dur[lin]
    bez = ~const & (ipo == BEZIER)
    if bez.any():
        sb = seg[bez]
        vals = np.zeros(sb.shape)
        curved = ~_flat_segments(keys, sb)
        if curved.any():
            ctrl = _segment_controls(keys, sb[curved])
            u, _ = _segment_u(ctrl[:, :, 0], f[bez][curved])
            vals[curved] = _bezier_slope(ctrl, u)
        out[bez] = vals
    ease = ~const & ~lin & ~bez
    if ease.any():
        se = seg[ease]
        fe = f[ease]
        h = 1e-5 * dur[ease]
        lo = np.maximum(fe - h, x0[ease])
        hi = np.minimum(fe + h, x1[ease])
        out[ease] = (_eval_easing(keys, se, hi) - _eval_easing(keys, se, lo)) / (hi - lo)
    return out


# ------------------------------------------------------------------------------------------------
# Corrections: original curve + a smooth bump, exact outside the bump
# ------------------------------------------------------------------------------------------------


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
            raise ValueError(
                f"Keys on {label} at frame {x[i]:g} share a frame; IKD needs one key per frame"
            )
        if ipo not in (BEZIER, LINEAR):
            raise ValueError(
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
        raise ValueError(f"invalid correction range {f0!r}..{f1!r}")
    x = keys.co[:, 0]
    f0 = _snap_to_key(x, f0)
    f1 = _snap_to_key(x, f1)
    if not f0 < f1:
        raise ValueError(f"correction range {f0:g}..{f1:g} is shorter than {KEY_TOLERANCE} frames")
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
