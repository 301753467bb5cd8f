"""Bell-shaped correction profiles: peak 1 at the constraint time, compact support.

Even bells move a pose at the constraint time; odd bells (zero at the peak time, extremal beside
it) change its velocity. Widths are in seconds and may differ before and after the peak (the part
after only shapes the release).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConstraintError

SHAPES = ("POLY", "GAUSS")
_GAUSS_EDGE = float(np.exp(-4.5))
_POLY_ODD_PEAK = (1.0 / np.sqrt(7.0)) * (6.0 / 7.0) ** 3


def _poly(s: np.ndarray) -> np.ndarray:
    inside = np.abs(s) < 1.0
    return np.where(inside, (1.0 - s * s) ** 3, 0.0)


def _gauss(s: np.ndarray) -> np.ndarray:
    inside = np.abs(s) < 1.0
    return np.where(inside, (np.exp(-4.5 * s * s) - _GAUSS_EDGE) / (1.0 - _GAUSS_EDGE), 0.0)


def _gauss_odd_peak() -> float:
    s = np.linspace(0.0, 1.0, 20001)
    return float(np.max(s * _gauss(s)))


_GAUSS_ODD_PEAK = _gauss_odd_peak()


def check_widths(width: float, width_after: float, label: str = "") -> None:
    """The one rule for a bell's widths: the width is positive, the width after the peak is 0
    (the same as the width) or positive. ``label`` names the constraint in the message."""
    prefix = f"{label}: the" if label else "The"
    if not (np.isfinite(width) and width > 0.0):
        raise ConstraintError(f"{prefix} width must be greater than 0")
    if not (np.isfinite(width_after) and width_after >= 0.0):
        raise ConstraintError(f"{prefix} width after must be 0 (same as the width) or more")


def width_after_of(width: float, width_after: float) -> float:
    """The width after the peak: ``width_after``, or the width itself where it is 0."""
    return width_after if width_after > 0.0 else width


@dataclass(frozen=True)
class Bell:
    """One correction profile in time: centre, widths (seconds), shape and parity."""

    center: float
    width: float
    width_after: float = 0.0
    shape: str = "POLY"
    odd: bool = False

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ConstraintError(f"Unknown bell shape '{self.shape}' (use POLY or GAUSS)")
        check_widths(self.width, self.width_after)

    @property
    def after(self) -> float:
        return width_after_of(self.width, self.width_after)

    @property
    def support(self) -> tuple[float, float]:
        """The open time interval outside which the bell is exactly zero."""
        return self.center - self.width, self.center + self.after

    def normalized_time(self, times: np.ndarray) -> np.ndarray:
        d = np.asarray(times, dtype=float) - self.center
        return np.where(d < 0.0, d / self.width, d / self.after)

    def __call__(self, times: np.ndarray) -> np.ndarray:
        s = self.normalized_time(times)
        base = _poly(s) if self.shape == "POLY" else _gauss(s)
        if not self.odd:
            return base
        peak = _POLY_ODD_PEAK if self.shape == "POLY" else _GAUSS_ODD_PEAK
        return s * base / peak
