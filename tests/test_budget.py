"""Tier 1: the memory and time estimate of window simulations, and the bake keys (numpy only).

The memory estimate is checked against the peak numpy memory of real evaluations
(tracemalloc); time is not asserted here (that is the benchmark's job, ``make bench``).
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from ikd_addon import fcurves as fc
from ikd_addon.dynamics import budget
from ikd_addon.dynamics.budget import Budget
from ikd_addon.dynamics.simulation import KDSettings, KDSimulator
from ikd_addon.keys.bake_keys import sample_keys, spliced_keys
from ikd_addon.motion.trajectory import PoseSamples
from scripts.demo_rigs import chain_rig, punch_arm

pytestmark = pytest.mark.core

FPS = 24.0


def variants_of(trajectory, count: int):
    """A sampler giving ``count`` identical variants (the solver's batches, without bells)."""

    def sample(times):
        s = trajectory.sample(times)
        return PoseSamples(
            np.repeat(np.asarray(s.rotation)[None], count, 0),
            np.repeat(np.asarray(s.location)[None], count, 0),
        )

    return sample


def peak_memory(sim: KDSimulator, trajectory, times: np.ndarray, count: int) -> int:
    variant = np.repeat(np.arange(count), len(times))
    tracemalloc.start()
    try:
        sim.evaluate_variants(variants_of(trajectory, count), variant, np.tile(times, count))
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize(
    ("rig_name", "window", "frames", "count"),
    [
        ("punch", 100, 37, 1),  # a bake of a shot: long windows, shared samples
        ("punch", 100, 1, 10),  # a solver batch: one time, ten variants
        ("chains", 8, 250, 1),  # many bones, many frames
        ("chains", 48, 2, 20),  # many bones, many variants
    ],
)
def test_memory_estimate_is_within_a_factor_of_two_of_the_peak(rig_name, window, frames, count):
    if rig_name == "punch":
        scene = punch_arm(frequency=5.0, damping_ratio=0.5)
        rig, trajectory = scene.rig, scene.trajectory
    else:
        rig, trajectory = chain_rig(3, 10)
    sim = KDSimulator(rig, KDSettings(window / FPS, frame_rate=FPS))
    times = 3.0 + np.arange(frames) / FPS
    estimate = budget.batch_estimate(sim.plan, frames, (frames - 1) / FPS, count)
    measured = peak_memory(sim, trajectory, times, count)
    assert 0.5 < estimate.memory / measured < 2.0, (estimate.memory, measured)
    assert estimate.windows == frames * count


def punch_plan(window_frames: float, substep_hz: float = 0.0):
    scene = punch_arm(frequency=5.0, damping_ratio=0.5)
    return KDSimulator(scene.rig, KDSettings(window_frames / FPS, substep_hz, frame_rate=FPS)).plan


def test_a_ten_thousand_frame_window_is_beyond_the_budget_for_a_bake_and_a_solve():
    plan = punch_plan(10_000)
    limit = Budget()
    bake = budget.frames_estimate(plan, 37, FPS, limit)
    assert not limit.allows_frames(bake, 37)
    one = budget.frames_estimate(plan, 1, FPS, limit)  # the preview's frame, a render
    assert not limit.allows_frames(one, 1)
    solve = budget.solve_estimate(plan, 1, 9, 10)
    assert not limit.allows(solve)
    assert solve.seconds > bake.seconds and solve.windows == 10 + 10 * 11 + 4


def test_a_megahertz_substep_rate_is_beyond_the_budget():
    plan = punch_plan(8, substep_hz=1e6)
    assert not Budget().allows_frames(budget.frames_estimate(plan, 37, FPS, Budget()), 37)


def test_a_big_rig_over_a_long_shot_is_allowed_by_the_frame():
    """1,000 dynamic bones x 1,000 frames at a window of 8 takes over a minute, but each frame
    costs what the budget allows a frame: that is work, not a slip."""
    rig, _ = chain_rig(100, 10)
    plan = KDSimulator(rig, KDSettings(8 / FPS, frame_rate=FPS)).plan
    limit = Budget()
    estimate = budget.frames_estimate(plan, 1000, FPS, limit)
    assert estimate.seconds > limit.seconds and limit.allows_frames(estimate, 1000)
    assert estimate.memory <= limit.memory  # in batches


def test_one_frame_of_a_long_window_is_allowed_within_the_time_budget():
    plan = punch_plan(500)
    one = budget.frames_estimate(plan, 1, FPS, Budget())
    assert one.seconds < Budget().seconds and Budget().allows_frames(one, 1)


def test_everyday_settings_are_well_within_the_budget():
    """The benchmark's bake (100 dynamic bones x 250 frames, window 24) and a solve of the
    punch at its automatic window must never be refused."""
    rig, _ = chain_rig(10, 10)
    plan = KDSimulator(rig, KDSettings(24 / FPS, frame_rate=FPS)).plan
    bake = budget.frames_estimate(plan, 250, FPS, Budget())
    assert bake.seconds < 0.5 * Budget().seconds and bake.memory < 0.25 * Budget().memory
    scene = punch_arm(frequency=5.0, damping_ratio=0.5)
    auto = KDSimulator(scene.rig, KDSettings(0.0, auto_window=True, frame_rate=FPS)).plan
    assert budget.solve_estimate(auto, 1, 9, 10).seconds < 0.25 * Budget().seconds


def test_long_bakes_are_split_into_batches_that_fit_the_memory_budget():
    plan = punch_plan(400)
    small = Budget(memory=64 * 2**20, seconds=1e9)
    size = budget.chunk_size(plan, 5000, FPS, small)
    assert 1 <= size < 5000
    assert budget.batch_estimate(plan, size, (size - 1) / FPS).memory <= small.memory
    assert budget.batch_estimate(plan, size + 1, size / FPS).memory > small.memory
    whole = budget.frames_estimate(plan, 5000, FPS, small)
    assert whole.memory <= small.memory and whole.windows == 5000
    # A frame that alone does not fit cannot be split further.
    assert budget.chunk_size(plan, 10, FPS, Budget(memory=1e3)) == 0


def test_batched_evaluation_is_bitwise_the_evaluation_in_one_batch():
    """What lets a bake run in memory-sized batches without changing a bit."""
    scene = punch_arm(frequency=5.0, damping_ratio=0.5)
    sim = KDSimulator(scene.rig, KDSettings(12 / FPS, frame_rate=FPS))
    times = np.arange(60) / FPS
    whole = sim.evaluate(scene.trajectory, times, workers=1).local_rotation
    parts = [
        sim.evaluate(scene.trajectory, times[i : i + 7], workers=1).local_rotation
        for i in range(0, 60, 7)
    ]
    np.testing.assert_array_equal(np.concatenate(parts), whole)


def test_refusal_gives_the_figures_and_what_to_change():
    message = budget.refusal(
        "Computing 37 frames of 'Rig'",
        budget.Estimate(3.5 * budget.GIB, 64.0, 37),
        Budget(),
        "a window of 10000 frames at 96 substeps per second",
        frames=37,
    )
    for part in (
        "37 frames",
        "3.5 GB",
        "64 s",
        "2 s a frame",
        "2.0 GB",
        "60 s",
        "240 ms a frame",
        "10000 frames",
        "shorten the window",
        "substep rate",
    ):
        assert part in message, part


def test_sample_keys_are_linear_keys_on_the_frames():
    frames = np.arange(10.0, 15.0)
    values = np.array([0.0, 1.0, 3.0, 2.0, 5.0])
    keys = sample_keys(frames, values)
    np.testing.assert_array_equal(keys.co, np.stack((frames, values), -1))
    half = fc.evaluate(keys, frames[:-1] + 0.5)
    np.testing.assert_allclose(half, 0.5 * (values[:-1] + values[1:]), atol=1e-12)


def test_spliced_keys_keep_the_curve_outside_the_baked_range():
    old = fc.FCurveKeys.from_points(
        [0.0, 8.0, 20.0, 30.0],
        [0.0, 1.0, -1.0, 0.5],
        interpolation="BEZIER",
        extrapolation="LINEAR",
    )
    frames = np.arange(10.0, 16.0)
    values = np.linspace(2.0, 3.0, 6)
    out = spliced_keys(old, frames, values)
    np.testing.assert_array_equal(out.frames, [0.0, 8.0, *frames, 20.0, 30.0])
    np.testing.assert_array_equal(out.values, [0.0, 1.0, *values, -1.0, 0.5])
    assert out.extrapolation == "LINEAR"
    kept = np.array([0, 1, 8, 9])
    for name in ("handle_left", "handle_right", "interpolation", "handle_left_type"):
        np.testing.assert_array_equal(getattr(out, name)[kept], getattr(old, name))
    np.testing.assert_array_equal(fc.evaluate(out, frames), values)
    # Keys inside the range are replaced; a curve with none is just the samples.
    assert len(spliced_keys(None, frames, values)) == 6
    inside = fc.FCurveKeys.from_points([11.0, 12.0], [9.0, 9.0])
    assert np.all(spliced_keys(inside, frames, values).values != 9.0)
