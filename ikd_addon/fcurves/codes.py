"""Blender's enum codes for keyframes (interpolation, easing, handle and key types) and the
constants its F-curve evaluation uses.

Enumerations are stored as small ints with Blender's own RNA values, so the Blender side can move
them with ``foreach_get``/``foreach_set``; the name tables map them to identifiers.
"""

from __future__ import annotations

import numpy as np

from ..errors import FCurveError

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
    that range; int8 input (what Blender and this package produce) is checked with one max.
    """
    hi = len(table) - 1
    if isinstance(values, np.ndarray) and values.dtype.char == "b" and values.shape == (n,):
        if n and _max_byte(values) > hi:
            raise FCurveError(f"invalid {what} code {int(values[(values < 0) | (values > hi)][0])}")
        return values.copy()
    if isinstance(values, str):
        if values not in table:
            raise FCurveError(f"unknown {what} {values!r}; expected one of {list(table)}")
        return np.full(n, table[values], dtype=np.int8)
    arr = np.asarray(values)
    if arr.ndim == 0:
        arr = np.full(n, arr.item())
    if arr.dtype.kind in "US":
        try:
            arr = np.array([table[str(v)] for v in arr.reshape(-1)], dtype=np.int8)
        except KeyError as exc:
            known = list(table)
            raise FCurveError(f"unknown {what} {exc.args[0]!r}; expected one of {known}") from None
    elif arr.dtype.char == "b":
        arr = arr.reshape(-1).copy()
    else:
        wide = arr.reshape(-1).astype(np.int64)
        if wide.size and (wide.min() < 0 or wide.max() > hi):
            raise FCurveError(f"invalid {what} code {int(wide[(wide < 0) | (wide > hi)][0])}")
        arr = wide.astype(np.int8)
    if arr.shape != (n,):
        raise FCurveError(f"{what}: expected {n} values, got {arr.shape[0]}")
    if n and _max_byte(arr) > hi:
        raise FCurveError(f"invalid {what} code {int(arr[(arr < 0) | (arr > hi)][0])}")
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
