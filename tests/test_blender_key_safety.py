"""Tier 2: the stateful random test of the animator's data (``key_safety_machine``), with a
fixed seed and 200 steps (the benchmark runs it longer)."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, settings
from hypothesis import seed as fixed_seed
from hypothesis.stateful import run_state_machine_as_test
from key_safety_machine import KeySafety

pytestmark = pytest.mark.blender

STEPS = 200
SEED = 20261216


def run_machine(steps: int, seed: int) -> int:
    """One run of ``steps`` steps; returns the steps checked."""
    before = KeySafety.checked
    run = fixed_seed(seed)(
        lambda: run_state_machine_as_test(
            KeySafety,
            settings=settings(
                max_examples=1,
                stateful_step_count=steps,
                deadline=None,
                derandomize=False,
                database=None,
                suppress_health_check=list(HealthCheck),
            ),
        )
    )
    run()
    return KeySafety.checked - before - 1


def test_any_sequence_keeps_the_animators_keys(ikd):
    assert run_machine(STEPS, SEED) >= STEPS
