"""Tier 1: reading only the keys a span needs changes no value (numpy only)."""

from __future__ import annotations

import numpy as np
import pytest

from ikd_addon import fcurves as fc
from ikd_addon.keys.correction_keys import offset_span
from ikd_addon.solver.constraints import Constraint
from ikd_addon.solver.solve import sample_span

pytestmark = pytest.mark.core


def long_curve(rng: np.random.Generator, n: int, ipos=("BEZIER", "LINEAR")) -> fc.FCurveKeys:
    """A capture-like curve: a key on (almost) every frame, handles on the correct side."""
    x = np.cumsum(rng.uniform(0.5, 2.0, n))
    y = np.cumsum(rng.normal(0, 0.05, n))
    hl = np.stack((x - rng.uniform(0.1, 0.5, n), y + rng.normal(0, 0.02, n)), -1)
    hr = np.stack((x + rng.uniform(0.1, 0.5, n), y + rng.normal(0, 0.02, n)), -1)
    return fc.FCurveKeys.from_points(
        x,
        y,
        handle_left=hl,
        handle_right=hr,
        interpolation=rng.choice(ipos, n),
        handle_right_type="FREE",
        extrapolation=str(rng.choice(["CONSTANT", "LINEAR"])),
    ).as_float32()


def bump(center: float, half_width: float):
    def delta(x):
        s = (np.asarray(x, float) - center) / half_width
        return np.where(np.abs(s) < 1, 0.1 * (1 - s * s) ** 3, 0.0)

    def slope(x):
        s = (np.asarray(x, float) - center) / half_width
        return np.where(np.abs(s) < 1, -0.6 * s * (1 - s * s) ** 2 / half_width, 0.0)

    return delta, slope


@pytest.mark.parametrize("seed", range(6))
def test_cropped_curve_evaluates_bit_for_bit_on_its_span(seed):
    rng = np.random.default_rng(seed)
    keys = long_curve(rng, 3000)
    x = keys.frames
    for first in (
        x[0] - 5.0,
        x[0] - 80.0,
        float(rng.uniform(x[0], x[-1] - 60.0)),
        x[-1] - 20.0,
        x[-1] + 10.0,
    ):
        last = first + 50.0
        part = fc.cropped(keys, first, last)
        assert len(part) < 80
        frames = np.linspace(first, last, 997)
        np.testing.assert_array_equal(fc.evaluate(part, frames), fc.evaluate(keys, frames))


@pytest.mark.parametrize("seed", range(6))
def test_offset_of_the_deciding_keys_spliced_back_is_the_whole_curves_offset(seed):
    """Inside the curve, and across either end (then it goes through whole)."""
    rng = np.random.default_rng(seed)
    keys = long_curve(rng, 2000)
    x = keys.frames
    f0 = (float(rng.uniform(x[5], x[-40])), float(x[-1] - 10.0), float(x[0] - 30.0))[seed % 3]
    f1 = f0 + 24.0
    delta, slope = bump(0.5 * (f0 + f1), 12.0)
    frames = np.arange(np.ceil(f0), f1)
    whole = fc.with_offset(keys, f0, f1, delta, slope, frames)
    spliced = offset_span(keys, f0, f1, delta, slope, frames, "test")
    assert spliced.same_data(whole)


def test_sample_span_covers_every_window_and_bell():
    cons = [
        Constraint("Hand", "LOCATION", 2.0, 0.25, width_after=0.5),
        Constraint("Hand", "VELOCITY", 3.0, 0.1, velocity_step=0.01),
    ]
    first, last = sample_span(cons, window=0.6)
    assert first == pytest.approx(2.0 - 0.6)
    assert last == pytest.approx(3.1)
