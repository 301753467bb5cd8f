"""Tier 2: the stateful random test of what you see (``wysiwyg_machine``), with a fixed seed:
enough short examples that every kind of step runs many times (the counts are asserted; the
benchmark runs it longer and prints them)."""

from __future__ import annotations

import pytest
from seeded_machine import run_seeded
from wysiwyg_machine import STEPS as KINDS
from wysiwyg_machine import Wysiwyg

pytestmark = pytest.mark.blender

STEPS = 210
STEPS_PER_EXAMPLE = 10
SEED = 20261222


def run_machine(steps: int, seed: int) -> tuple[int, int, dict]:
    """About ``steps`` steps over examples of ``STEPS_PER_EXAMPLE``; returns the steps run,
    the poses compared and each kind's runs."""
    checked = Wysiwyg.checked
    runs_before = dict(Wysiwyg.runs)
    examples = max(1, steps // STEPS_PER_EXAMPLE)
    run_seeded(Wysiwyg, examples, STEPS_PER_EXAMPLE, seed)
    runs = {k: v - runs_before.get(k, 0) for k, v in Wysiwyg.runs.items()}
    kinds = sum(runs.get(name, 0) for name, *_ in KINDS)
    return kinds, Wysiwyg.checked - checked, runs


def test_any_sequence_shows_the_kd_pose(ikd):
    steps, poses, runs = run_machine(STEPS, SEED)
    print("wysiwyg runs:", dict(sorted(runs.items())), "poses compared:", poses)
    assert steps >= 200, (steps, runs)
    for name, *_ in KINDS:
        assert runs.get(name, 0) >= 5, (name, runs)
    assert poses >= 500, poses
