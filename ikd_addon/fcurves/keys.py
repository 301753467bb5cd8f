"""``FCurveKeys``: one F-curve's keyframes as numpy arrays, checked once when built."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import FCurveError
from .codes import (
    DEFAULT_AMPLITUDE,
    DEFAULT_BACK,
    DEFAULT_PERIOD,
    EASINGS,
    EXTRAPOLATIONS,
    HANDLE_TYPES,
    INTERPOLATIONS,
    KEYFRAME_TYPES,
    _codes,
)

# Every per-key array of FCurveKeys, in constructor order.
KEY_ARRAYS = (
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


@dataclass(eq=False)
class FCurveKeys:
    """One F-curve's keyframes as numpy arrays (the data ``fcurve.keyframe_points`` holds).

    ``co``, ``handle_left``, ``handle_right``: [N, 2] float64 (frame, value), sorted by frame.
    Enumerations are int8 arrays of Blender codes (tables in ``codes``); the constructor also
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
                raise FCurveError(f"{name}: expected shape ({n}, 2), got {arr.shape}")
            setattr(self, name, arr)
        for name in ("back", "amplitude", "period"):
            arr = np.array(getattr(self, name), dtype=np.float64)
            arr = np.full(n, float(arr)) if arr.ndim == 0 else arr.reshape(-1)
            if arr.shape != (n,):
                raise FCurveError(f"{name}: expected {n} values, got {arr.shape[0]}")
            setattr(self, name, arr)
        self.interpolation = _codes(self.interpolation, INTERPOLATIONS, n, "interpolation")
        self.easing = _codes(self.easing, EASINGS, n, "easing")
        self.handle_left_type = _codes(self.handle_left_type, HANDLE_TYPES, n, "handle type")
        self.handle_right_type = _codes(self.handle_right_type, HANDLE_TYPES, n, "handle type")
        self.type = _codes(self.type, KEYFRAME_TYPES, n, "keyframe type")
        if self.extrapolation not in EXTRAPOLATIONS:
            raise FCurveError(f"extrapolation must be one of {EXTRAPOLATIONS}")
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
            raise FCurveError(f"extrapolation must be one of {EXTRAPOLATIONS}")
        z2 = np.zeros((0, 2))
        z = np.zeros(0)
        codes = np.zeros(0, dtype=np.int8)
        return cls.unchecked(
            z2,
            z2.copy(),
            z2.copy(),
            codes,
            codes.copy(),
            z,
            z.copy(),
            z.copy(),
            codes.copy(),
            codes.copy(),
            codes.copy(),
            extrapolation,
            float(value),
        )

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
            raise FCurveError("frames and values differ in length")
        if x.size > 1 and np.any(np.diff(x) <= 0):
            raise FCurveError("frames must be strictly increasing")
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
            *(getattr(self, name).copy() for name in KEY_ARRAYS),
            self.extrapolation,
            self.default_value,
        )

    def same_data(self, other: FCurveKeys) -> bool:
        """True when every key array and the extrapolation are identical (bit for bit)."""
        return self.extrapolation == other.extrapolation and all(
            np.array_equal(getattr(self, a), getattr(other, a)) for a in KEY_ARRAYS
        )

    def as_float32(self) -> FCurveKeys:
        """The curve as Blender stores it (floats rounded to float32), for exact comparisons."""
        out = self.copy()
        for name in ("co", "handle_left", "handle_right", "back", "amplitude", "period"):
            setattr(out, name, getattr(out, name).astype(np.float32).astype(np.float64))
        return out
