"""Tier 1: the size of a key-edit refill batch from the measured cost of earlier batches."""

from __future__ import annotations

import pytest

from ikd_addon.motion.refill_batches import (
    MAX_FIXED_SHARE,
    PRIOR_FRAME_SHARE,
    UNMEASURED_BATCH,
    RefillCost,
)

pytestmark = pytest.mark.core


def test_unmeasured_refills_take_the_default_batch():
    assert RefillCost().batch(74, 0.5) == UNMEASURED_BATCH
    assert RefillCost().batch(5, 0.5) == 5
    assert RefillCost().batch(0, 0.5) == 0


def test_two_batch_sizes_give_the_cost_line():
    # The figures at 60 bones: 74 frames in 0.41 s, 16 frames in about 0.13 s.
    cost = RefillCost()
    cost.record(16, 0.128)
    cost.record(74, 0.41)
    fixed, per_frame = cost.fixed_and_per_frame()
    assert per_frame == pytest.approx(0.282 / 58)
    assert fixed == pytest.approx(0.128 - 16 * 0.282 / 58)
    assert cost.batch(74, 0.5) == 74  # the whole refill in one batch
    assert cost.batch(74, 0.3) == int((0.3 - fixed) / per_frame)
    # A tight budget still leaves the fixed part at most a quarter of a batch.
    assert cost.batch(74, 0.01) == int((fixed / MAX_FIXED_SHARE - fixed) / per_frame)


def test_a_batch_is_never_empty():
    cost = RefillCost()
    cost.record(1, 0.0)
    cost.record(2, 0.0)
    assert cost.batch(74, 0.0) == 74
    cost = RefillCost({1: 0.4, 10: 4.0})  # no fixed part, 0.4 s a frame
    assert cost.batch(74, 0.1) == 1


def test_one_measured_size_counts_each_further_frame_at_the_prior_share():
    cost = RefillCost()
    cost.record(1, 0.05)  # the visible frame alone
    assert cost.estimate(1) == pytest.approx(0.05)
    assert cost.estimate(11) == pytest.approx(0.05 * (1 + 10 * PRIOR_FRAME_SHARE))
    assert cost.batch(74, 0.5) == 1 + int((0.5 - 0.05) / (0.05 * PRIOR_FRAME_SHARE))


def test_the_latest_cost_of_a_size_replaces_the_earlier_one():
    cost = RefillCost()
    cost.record(10, 1.0)
    cost.record(10, 0.1)
    cost.record(3, float("nan"))
    assert cost.seconds == {10: 0.1}
