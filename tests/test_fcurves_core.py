"""Tests for ikd_addon.fcurves that need numpy only (the Blender comparison is in
test_fcurves_blender.py)."""

from __future__ import annotations

import numpy as np
import pytest

from ikd_addon import fcurves as fc

pytestmark = pytest.mark.core

SEED = 20250214


def bump(center: float, half_width: float, amplitude: float = 0.1):
    """delta = a * (1 - s^2)^3 with s = (x - c) / w, and its derivative."""

    def delta(x: np.ndarray) -> np.ndarray:
        s = (np.asarray(x, dtype=float) - center) / half_width
        return np.where(np.abs(s) < 1, amplitude * (1 - s * s) ** 3, 0.0)

    def delta_slope(x: np.ndarray) -> np.ndarray:
        s = (np.asarray(x, dtype=float) - center) / half_width
        return np.where(np.abs(s) < 1, -6 * amplitude * s * (1 - s * s) ** 2 / half_width, 0.0)

    return delta, delta_slope


def random_curve(rng: np.random.Generator, n: int, ipos=("BEZIER", "LINEAR")) -> fc.FCurveKeys:
    """Random keys as Blender stores them (float32), handles anywhere on the correct side."""
    x = np.cumsum(rng.uniform(1, 12, n))
    y = rng.normal(0, 1, n)
    hl = np.stack((x - rng.uniform(0, 8, n), y + rng.normal(0, 1, n)), -1)
    hr = np.stack((x + rng.uniform(0, 8, n), y + rng.normal(0, 1, n)), -1)
    return fc.FCurveKeys.from_points(
        x,
        y,
        handle_left=hl,
        handle_right=hr,
        interpolation=rng.choice(ipos, n),
        handle_left_type=rng.choice(["AUTO_CLAMPED", "FREE", "VECTOR", "ALIGNED"], n),
        handle_right_type="FREE",
        type=rng.choice(["KEYFRAME", "BREAKDOWN"], n),
        extrapolation=str(rng.choice(["CONSTANT", "LINEAR"])),
    ).as_float32()


def random_cases(count: int, seed: int = SEED):
    """(curve, f0, f1) with ranges before, inside, across and after the keys, on keys too."""
    rng = np.random.default_rng(seed)
    for t in range(count):
        if t % 10 == 0:
            keys = fc.FCurveKeys.empty(float(rng.normal()))
            f0 = float(rng.uniform(-10, 10))
        else:
            keys = random_curve(rng, int(rng.integers(1, 8)))
            x = keys.frames
            f0 = float(rng.uniform(x[0] - 12, x[-1] + 4))
            if t % 7 == 0:
                f0 = float(x[rng.integers(x.size)])
        yield keys, f0, f0 + 8.0


def test_constructors_and_copy():
    k = fc.FCurveKeys.from_points([0, 10], [1, 2], interpolation=["LINEAR", "BEZIER"])
    assert fc.names(k.interpolation, fc.INTERPOLATIONS) == ["LINEAR", "BEZIER"]
    assert k.handle_left_type.dtype == np.int8 and len(k) == 2
    c = k.copy()
    c.co[0, 1] = 5.0
    c.interpolation[0] = fc.CONSTANT
    assert k.co[0, 1] == 1.0 and k.interpolation[0] == fc.LINEAR
    assert k.same_data(k.copy()) and not k.same_data(c)
    e = fc.FCurveKeys.empty(2.5)
    assert len(e) == 0
    np.testing.assert_array_equal(fc.evaluate(e, [-3.0, 0.0, 7.5]), [2.5, 2.5, 2.5])
    np.testing.assert_array_equal(fc.evaluate(e, [1.0], default=-1.0), [-1.0])
    with pytest.raises(ValueError, match="interpolation"):
        fc.FCurveKeys.from_points([0], [0], interpolation="SMOOTH")


def test_linear_constant_and_extrapolation():
    k = fc.FCurveKeys.from_points(
        [0, 10, 20], [0, 10, 0], interpolation=["LINEAR", "CONSTANT", "LINEAR"]
    )
    f = np.array([-5.0, 0.0, 5.0, 10.0, 15.0, 20.0, 25.0])
    np.testing.assert_allclose(fc.evaluate(k, f), [0, 0, 5, 10, 10, 0, 0])
    k.extrapolation = "LINEAR"
    # Blender: a Linear first key extends towards its neighbour; the last key (Linear) too.
    np.testing.assert_allclose(fc.evaluate(k, [-5.0, 25.0]), [-5.0, -5.0])
    np.testing.assert_allclose(fc.slope(k, [-5.0, 5.0, 15.0, 25.0]), [1.0, 1.0, 0.0, -1.0])
    # Bezier end keys extend along their outer handle.
    k.interpolation[:] = fc.BEZIER
    k.handle_left[0] = (-1.0, -2.0)
    k.handle_right[2] = (21.0, 0.5)
    np.testing.assert_allclose(fc.evaluate(k, [-5.0, 24.0]), [-10.0, 2.0])
    # A single Linear key extends flat, a single Bezier key along its handles.
    one = fc.FCurveKeys.from_points([3], [1], interpolation="LINEAR", extrapolation="LINEAR")
    np.testing.assert_allclose(fc.evaluate(one, [0.0, 9.0]), [1.0, 1.0])
    one.interpolation[:] = fc.BEZIER
    one.handle_left[0] = (2.0, 0.0)
    one.handle_right[0] = (5.0, 2.0)
    np.testing.assert_allclose(fc.evaluate(one, [0.0, 9.0]), [-2.0, 4.0])


def test_bezier_thirds_is_cubic_hermite_and_snap():
    # Handles at a third of the spacing make x(u) linear: the segment is the cubic Hermite.
    k = fc.FCurveKeys.from_points([0, 3], [0, 1])
    k.handle_right[0] = (1.0, 0.5)  # slope 0.5 at x = 0
    k.handle_left[1] = (2.0, 1.0)  # slope 0 at x = 3
    x = np.linspace(0.01, 2.99, 50)
    t = x / 3
    h = (t**3 - 2 * t**2 + t) * 3 * 0.5 + (-2 * t**3 + 3 * t**2)
    np.testing.assert_allclose(fc.evaluate(k, x), h, atol=1e-12)
    np.testing.assert_allclose(fc.slope(k, [0.0, 3.0], "left"), [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(fc.slope(k, [0.0], "right"), [0.5], atol=1e-12)
    # Blender snaps frames within 1e-4 of a key to the key's value.
    assert fc.evaluate(k, [3.0 - 5e-5])[0] == 1.0
    assert fc.evaluate(k, [3.0 - 5e-5], snap=False)[0] != 1.0


def test_handle_correction_is_per_handle():
    # Each handle is shortened on its own to the segment length (Blender 4.x/5.0 rule).
    k = fc.FCurveKeys.from_points([0, 10], [0, 1])
    k.handle_right[0] = (8.0, 0.0)
    k.handle_left[1] = (2.0, 1.0)
    long = k.copy()
    long.handle_right[0] = (16.0, 0.0)  # twice too long, same direction
    ref = fc.evaluate(k, np.linspace(0.5, 9.5, 19))
    k10 = k.copy()
    k10.handle_right[0] = (10.0, 0.0)
    np.testing.assert_allclose(
        fc.evaluate(long, np.linspace(0.5, 9.5, 19)), fc.evaluate(k10, np.linspace(0.5, 9.5, 19))
    )
    assert np.all(np.isfinite(ref)) and ref[9] == pytest.approx(0.5)


def test_slope_matches_finite_differences():
    rng = np.random.default_rng(SEED)
    for _ in range(20):
        k = random_curve(rng, 5, ipos=tuple(fc.INTERPOLATIONS)[1:])
        x = k.frames
        f = np.sort(rng.uniform(x[0] - 3, x[-1] + 3, 200))
        f = f[np.min(np.abs(f[:, None] - x[None, :]), axis=1) > 1e-3]
        h = 1e-6
        fd = (fc.evaluate(k, f + h, snap=False) - fc.evaluate(k, f - h, snap=False)) / (2 * h)
        s = fc.slope(k, f)
        scale = np.maximum(1.0, np.abs(fd))
        assert np.max(np.abs(s - fd) / scale) < 1e-3


@pytest.mark.parametrize("case", range(4))
def test_with_offset_outside_is_exact(case):
    worst = 0.0
    for keys, f0, f1 in random_cases(100, SEED + case):
        delta, dslope = bump(0.5 * (f0 + f1), 0.5 * (f1 - f0))
        new = fc.with_offset(keys, f0, f1, delta, dslope, np.arange(np.ceil(f0), f1))
        lo = keys.frames[0] if len(keys) else f0
        hi = keys.frames[-1] if len(keys) else f1
        grid = np.linspace(min(lo, f0) - 30, max(hi, f1) + 30, 20001)
        # A range end next to a segment's x'(u) = 0 point (very long handles) moves onto it.
        tol = fc.KEY_TOLERANCE
        outside = (grid < f0 - tol) | (grid > f1 + tol)
        diff = fc.evaluate(new, grid[outside], snap=False) - fc.evaluate(
            keys, grid[outside], snap=False
        )
        worst = max(worst, float(np.abs(diff).max()))
        # Every animator key is still there, unchanged in frame and value outside the range.
        assert np.isin(keys.frames, new.frames).all()
        keep = (keys.frames < f0) | (keys.frames > f1)
        idx = np.searchsorted(new.frames, keys.frames[keep])
        np.testing.assert_array_equal(new.co[idx], keys.co[keep])
        assert np.all(np.diff(new.frames) > 0)
        # Handles stay on their key's side; Blender would swap them otherwise.
        assert np.all(new.handle_left[:, 0] <= new.frames)
        assert np.all(new.handle_right[:, 0] >= new.frames)
    assert worst < 1e-9, worst


def test_with_offset_inside_matches_original_plus_delta():
    errors = []
    for keys, f0, f1 in random_cases(200):
        delta, dslope = bump(0.5 * (f0 + f1), 0.5 * (f1 - f0))
        kf = np.arange(np.ceil(f0), f1)
        new = fc.with_offset(keys, f0, f1, delta, dslope, kf)
        grid = np.linspace(f0, f1, 4001)
        want = fc.evaluate(keys, grid, snap=False) + delta(grid)
        errors.append(np.abs(fc.evaluate(new, grid, snap=False) - want).max())
        # Exact at every key inside the range.
        inner = new.frames[(new.frames >= f0) & (new.frames <= f1)]
        got = fc.evaluate(new, inner, snap=False)
        np.testing.assert_allclose(
            got, fc.evaluate(keys, inner, snap=False) + delta(inner), atol=1e-12
        )
        inside = (new.frames > f0) & (new.frames < f1)
        assert np.all(new.handle_left_type[inside] == fc.HD_FREE)
        assert np.all(new.handle_right_type[inside] == fc.HD_FREE)
        assert np.all(new.interpolation[(new.frames >= f0) & (new.frames < f1)] == fc.BEZIER)
    errors = np.array(errors)
    # Hermite bound for this bump with keys every frame: h^4/384 * max|delta^(4)| = 2.9e-4.
    # Pieces of segments with very long (clamped) handles have a non-uniform x(u) and do worse
    # (measured: median 1.7e-4, 75% 2.0e-4, 90% 9e-4, max 3.5e-3); ``tolerance`` refines them.
    assert np.median(errors) < 2.5e-4, np.median(errors)
    assert np.percentile(errors, 75) < 3e-4
    assert errors.max() < 1e-2


def test_with_offset_tolerance_refines():
    errors = []
    for keys, f0, f1 in random_cases(60):
        delta, dslope = bump(0.5 * (f0 + f1), 0.5 * (f1 - f0))
        sparse = np.arange(np.ceil(f0), f1, 4.0)
        new = fc.with_offset(keys, f0, f1, delta, dslope, sparse, tolerance=1e-4)
        grid = np.linspace(f0, f1, 4001)
        want = fc.evaluate(keys, grid, snap=False) + delta(grid)
        errors.append(np.abs(fc.evaluate(new, grid, snap=False) - want).max())
    assert max(errors) < 1.5e-4, max(errors)


def test_pure_bump_accuracy_numbers():
    empty = fc.FCurveKeys.empty(0.0)
    delta, dslope = bump(4.0, 4.0)
    grid = np.linspace(0, 8, 8001)
    every = fc.with_offset(empty, 0, 8, delta, dslope, np.arange(1, 8))
    every2 = fc.with_offset(empty, 0, 8, delta, dslope, np.arange(2, 8, 2))
    e1 = np.abs(fc.evaluate(every, grid) - delta(grid)).max()
    e2 = np.abs(fc.evaluate(every2, grid) - delta(grid)).max()
    assert e1 < 2.5e-4  # measured 2.1e-4 (bound 2.9e-4)
    assert e2 < 2.5e-3  # measured 2.2e-3 (16x: h^4)


def test_empty_curve():
    empty = fc.FCurveKeys.empty(0.75)
    delta, dslope = bump(14.0, 4.0)
    new = fc.with_offset(empty, 10, 18, delta, dslope, np.arange(11, 18))
    np.testing.assert_array_equal(new.frames, np.arange(10, 19))
    assert new.extrapolation == "CONSTANT"
    np.testing.assert_array_equal(new.co[[0, -1], 1], [0.75, 0.75])
    assert new.handle_left[0, 1] == 0.75 and new.handle_right[-1, 1] == 0.75
    np.testing.assert_array_equal(fc.evaluate(new, [-100.0, 9.9, 18.1, 50.0]), 0.75)
    grid = np.linspace(10, 18, 801)
    assert np.abs(fc.evaluate(new, grid) - 0.75 - delta(grid)).max() < 2.5e-4
    assert np.all(new.type == fc.KEYFRAME_TYPES["GENERATED"])


def test_existing_keys_at_range_ends_and_auto_handles():
    k = fc.FCurveKeys.from_points(
        [0, 10, 20, 30], [0, 1, -1, 0], handle_left_type="AUTO_CLAMPED",
        handle_right_type="AUTO_CLAMPED",
    )  # fmt: skip
    delta, dslope = bump(15.0, 5.0)
    new = fc.with_offset(k, 10, 20, delta, dslope, np.arange(11, 20))
    i10, i20 = np.searchsorted(new.frames, [10, 20])
    # The outer handles of the boundary keys are untouched but can no longer be recalculated
    # from neighbours that changed; the inner ones are explicit.
    np.testing.assert_array_equal(new.handle_left[i10], k.handle_left[1])
    np.testing.assert_array_equal(new.handle_right[i20], k.handle_right[2])
    assert new.handle_left_type[i10] == fc.HD_ALIGNED and new.handle_right_type[i10] == fc.HD_FREE
    assert new.handle_right_type[i20] == fc.HD_ALIGNED and new.handle_left_type[i20] == fc.HD_FREE
    # Keys away from the range keep their handle types.
    assert new.handle_left_type[0] == fc.HD_AUTO_CLAMPED
    assert new.type[i10] == fc.KEYFRAME_TYPES["KEYFRAME"]


def test_split_segment_shortens_neighbour_handle_along_same_direction():
    k = fc.FCurveKeys.from_points([0, 12], [0, 1])
    k.handle_right[0] = (3.0, 0.6)
    k.handle_left[1] = (8.0, 1.2)
    delta, dslope = bump(7.0, 3.0)
    new = fc.with_offset(k, 4, 10, delta, dslope, np.arange(5, 10))
    assert new.frames[0] == 0 and new.frames[1] == 4 and new.frames[-1] == 12
    d_old = k.handle_right[0] - k.co[0]
    d_new = new.handle_right[0] - new.co[0]
    # Same direction: the 2-D cross product (z of the 3-D one) vanishes.
    assert d_old[0] * d_new[1] - d_old[1] * d_new[0] == pytest.approx(0.0, abs=1e-12)
    assert 0 < d_new[0] < d_old[0]
    assert new.handle_right_type[0] == fc.HD_FREE


def test_extreme_handles_get_exact_split_key():
    # Both handles reach the other key: x'(u) vanishes mid-segment. A split through that
    # point keeps every sub-curve valid for Blender (no re-clamping), so outside stays exact.
    k = fc.FCurveKeys.from_points([0, 10], [0, 1])
    k.handle_right[0] = (14.0, -1.0)
    k.handle_left[1] = (-3.0, 2.0)
    delta, dslope = bump(2.0, 2.0)
    new = fc.with_offset(k, 0.5, 3.5, delta, dslope, [1, 2, 3])
    grid = np.linspace(-1, 11, 12001)
    outside = (grid < 0.5) | (grid > 3.5)
    diff = fc.evaluate(new, grid[outside], snap=False) - fc.evaluate(k, grid[outside], snap=False)
    assert np.abs(diff).max() < 1e-9
    # Keys: 0, 0.5, 1, 2, 3, 3.5, the x'(u) = 0 point (x = 5, outside the range), 10.
    np.testing.assert_allclose(new.frames, [0, 0.5, 1, 2, 3, 3.5, 5, 10], atol=1e-12)


@pytest.mark.parametrize("ipo", ["CONSTANT", "SINE", "BOUNCE", "ELASTIC", "EXPO"])
def test_unsupported_interpolation_raises_and_changes_nothing(ipo):
    k = fc.FCurveKeys.from_points([0, 10, 20], [0, 1, 0], interpolation=["BEZIER", ipo, "BEZIER"])
    before = k.copy()
    delta, dslope = bump(12.0, 4.0)
    label = ipo.title()
    with pytest.raises(ValueError, match=rf"between frames 10 and 20 use {label} interpolation"):
        fc.with_offset(k, 8, 16, delta, dslope, np.arange(9, 16), label='"Bone" Z Location')
    assert k.same_data(before)
    # Outside that segment it works.
    fc.with_offset(k, 1, 9, delta, dslope, np.arange(2, 9))


def test_input_not_mutated():
    for keys, f0, f1 in random_cases(30, SEED + 9):
        before = keys.copy()
        delta, dslope = bump(0.5 * (f0 + f1), 0.5 * (f1 - f0))
        fc.with_offset(keys, f0, f1, delta, dslope, np.arange(np.ceil(f0), f1))
        assert keys.same_data(before)


def test_zero_delta_keeps_curve():
    rng = np.random.default_rng(SEED + 3)
    for _ in range(30):
        keys = random_curve(rng, 6)
        f0 = float(keys.frames[1] + 0.4)
        f1 = f0 + 10
        new = fc.with_offset(
            keys, f0, f1, lambda x: np.zeros_like(x), lambda x: np.zeros_like(x),
            np.arange(np.ceil(f0), f1),
        )  # fmt: skip
        grid = np.linspace(keys.frames[0] - 5, keys.frames[-1] + 5, 5001)
        diff = fc.evaluate(new, grid, snap=False) - fc.evaluate(keys, grid, snap=False)
        assert np.abs(diff).max() < 1e-9


def test_key_frames_are_cleaned():
    # Blender merges keys up to 0.01 frames apart (FCurve.update()); with_offset never makes such.
    k = fc.FCurveKeys.from_points([0, 5, 20], [0, 1, 0])
    delta, dslope = bump(8.0, 4.0)
    assert fc.KEY_TOLERANCE >= 0.01
    kf = [3, 5.01, 6, 6, 6.015, 7, 11.99, 12, 13]
    new = fc.with_offset(k, 4.95, 12, delta, dslope, kf)
    # 4.95 is not near key 5; 5.01 and 6.015 merge with keys, 11.99 with f1; outside dropped.
    np.testing.assert_array_equal(new.frames, [0, 4.95, 5, 6, 7, 12, 20])
    new = fc.with_offset(k, 4.99, 12, delta, dslope, [6])
    np.testing.assert_array_equal(new.frames, [0, 5, 6, 12, 20])  # f0 snapped onto key 5


def many_curves(rng: np.random.Generator, count: int) -> list[fc.FCurveKeys]:
    """Curves of every kind, a third sharing the key and handle frames of another curve."""
    out: list[fc.FCurveKeys] = []
    for t in range(count):
        if t % 11 == 5:
            out.append(fc.FCurveKeys.empty(float(rng.normal())))
            continue
        if t % 3 == 2 and out and len(out[-1]):  # same timing, other values and types
            k = out[-1].copy()
            n = len(k)
            k.co[:, 1] = rng.normal(0, 1, n)
            k.handle_left[:, 1] = k.co[:, 1] + rng.normal(0, 1, n)
            k.handle_right[:, 1] = k.co[:, 1] + rng.normal(0, 1, n)
            k.interpolation = rng.choice(list(fc.INTERPOLATIONS.values()), n).astype(np.int8)
            k.extrapolation = "LINEAR" if k.extrapolation == "CONSTANT" else "CONSTANT"
            out.append(k.as_float32())
            continue
        ipos = ("BEZIER",) if t % 4 == 0 else tuple(fc.INTERPOLATIONS)
        k = random_curve(rng, int(rng.integers(1, 9)), ipos=ipos)
        k.easing = rng.integers(0, 4, len(k)).astype(np.int8)
        k.amplitude = rng.choice([0.0, 2.5], len(k))
        k.period = rng.choice([0.0, 3.0], len(k))
        if t % 5 == 1:  # handles on the wrong side (x(u) not monotonic)
            k.handle_right[:, 0] = k.co[:, 0] - rng.uniform(0, 2, len(k))
        if t % 7 == 3:  # flat segments
            k.co[:, 1] = k.handle_left[:, 1] = k.handle_right[:, 1] = 0.5
        if t % 13 == 4 and len(k) > 2:  # two keys on one frame
            k.co[1, 0] = k.co[0, 0]
        out.append(k)
    return out


def test_evaluate_many_is_evaluate_bit_for_bit():
    rng = np.random.default_rng(SEED + 11)
    curves = many_curves(rng, 150)
    keyed = [k for k in curves if len(k)]
    x = np.concatenate([k.frames for k in keyed])
    frames = np.concatenate(
        (np.linspace(x.min() - 10, x.max() + 10, 1500), x, x + 5e-5, x - 5e-5, x + 3e-4)
    )
    rng.shuffle(frames)
    frames = frames.astype(np.float32).astype(np.float64).reshape(2, -1)
    for opts in ({}, {"snap": False}, {"float32": True}):
        with np.errstate(all="ignore"):
            many = fc.evaluate_many(curves, frames, **opts)
            assert many.shape == (len(curves), *frames.shape)
            for k, row in zip(curves, many, strict=True):
                np.testing.assert_array_equal(row, fc.evaluate(k, frames, **opts))
    # Values do not depend on which other frames are evaluated with them.
    some = frames.reshape(-1)[::37]
    for k in keyed[:40]:
        alone = np.array([fc.evaluate(k, [f])[0] for f in some])
        np.testing.assert_array_equal(alone, fc.evaluate(k, some))
    assert fc.evaluate_many([], some).shape == (0, some.size)
    np.testing.assert_array_equal(fc.evaluate_many([curves[5]], 2.0), [curves[5].default_value])


def test_codes_are_validated_cheaply():
    codes = np.array([0, 12, 2], dtype=np.int8)
    k = fc.FCurveKeys.from_points([0, 1, 2], [0, 0, 0], interpolation=codes)
    assert k.interpolation is not codes and k.interpolation.dtype == np.int8
    assert fc.names(k.interpolation, fc.INTERPOLATIONS) == ["CONSTANT", "SINE", "BEZIER"]
    assert [sorted(t.values()) for t in (fc.INTERPOLATIONS, fc.EASINGS, fc.HANDLE_TYPES)] == [
        list(range(len(t))) for t in (fc.INTERPOLATIONS, fc.EASINGS, fc.HANDLE_TYPES)
    ]  # _codes checks bounds only
    for bad in (np.array([0, 13, 1], np.int8), np.array([0, -1, 1], np.int8), [0, 258, 1]):
        with pytest.raises(ValueError, match="invalid interpolation code"):
            fc.FCurveKeys.from_points([0, 1, 2], [0, 0, 0], interpolation=bad)
    with pytest.raises(ValueError, match="invalid easing code"):
        fc.FCurveKeys.from_points(np.arange(100.0), np.zeros(100), easing=np.full(100, 4))
    u = fc.FCurveKeys.unchecked(
        k.co, k.handle_left, k.handle_right, k.interpolation, k.easing, k.back, k.amplitude,
        k.period, k.handle_left_type, k.handle_right_type, k.type, "LINEAR", 2,
    )  # fmt: skip
    assert u.co is k.co and u.extrapolation == "LINEAR" and u.default_value == 2.0
    assert u.same_data(fc.FCurveKeys(**vars(u)))
