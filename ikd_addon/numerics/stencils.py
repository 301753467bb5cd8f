"""Fourth-order finite differences that only look inside a window.

The integrator is fourth order, so the keyed rates it is fed (target angular velocity, pivot
velocity and acceleration) must be too, or the whole scheme drops to second order. Samples come
every ``h``; a rate at a window's first two or last two samples uses one-sided stencils, so a
window never reads keys from outside ``[t - W, t]``.

Coefficients are over ``12 h`` (first derivative) and ``12 h^2`` (second derivative). At the
end of a window the first-derivative stencils are mirrored with a sign change, the second-
derivative ones without.
"""

from __future__ import annotations

import numpy as np

D1_CENTRAL = (1.0, -8.0, 0.0, 8.0, -1.0)  # samples k-2 .. k+2
D1_EDGE = (
    (-25.0, 48.0, -36.0, 16.0, -3.0),  # at sample 0, from samples 0..4
    (-3.0, -10.0, 18.0, -6.0, 1.0),
)  # at sample 1
D2_CENTRAL = (-1.0, 16.0, -30.0, 16.0, -1.0)
D2_EDGE = (
    (45.0, -154.0, 214.0, -156.0, 61.0, -10.0),  # at sample 0, from samples 0..5
    (10.0, -15.0, -4.0, 14.0, -6.0, 1.0),
)

# A window needs this many samples for the edge stencils (2 steps of 2 half steps, plus one).
MIN_SAMPLES = 7


def combine(coefficients: tuple[float, ...], values: list[np.ndarray], scale: float) -> np.ndarray:
    """``sum_i c_i values_i / scale``, skipping zero coefficients."""
    out = None
    for c, v in zip(coefficients, values, strict=True):
        if c == 0.0:
            continue
        term = v * c
        out = term if out is None else out + term
    assert out is not None
    return out / scale


def edge_positions(samples: int) -> tuple[int, int, int, int]:
    """Window positions that take one-sided stencils: the first two and the last two."""
    return 0, 1, samples - 2, samples - 1


def edge_stencil(position: int, samples: int, order: int) -> tuple[tuple[float, ...], int]:
    """(coefficients, first sample) of the one-sided stencil at an edge position."""
    edge = D1_EDGE if order == 1 else D2_EDGE
    if position < 2:
        return edge[position], 0
    coeffs = edge[samples - 1 - position]
    first = samples - len(coeffs)
    mirrored = tuple(reversed(coeffs))
    if order == 1:
        mirrored = tuple(-c for c in mirrored)
    return mirrored, first
