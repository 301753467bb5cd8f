"""Tier 2: the stateful random test of the animator's data (``key_safety_machine``), with a
fixed seed: enough examples of a few steps each that every rule runs many times (the counts
are asserted; the benchmark runs it longer and prints them)."""

from __future__ import annotations

import pytest
from key_safety_machine import KeySafety
from seeded_machine import run_seeded

pytestmark = pytest.mark.blender

STEPS = 320
STEPS_PER_EXAMPLE = 8
SEED = 20261216
OPERATORS = ("solve", "clear", "bake new", "bake in place")
EDITS = ("move key", "insert key", "delete key", "rename", "switch action", "change setting")


def run_machine(steps: int, seed: int) -> tuple[int, dict]:
    """About ``steps`` steps over examples of ``STEPS_PER_EXAMPLE``; returns the steps
    checked and each rule's runs."""
    before = KeySafety.checked
    runs_before = dict(KeySafety.runs)
    examples = max(1, steps // STEPS_PER_EXAMPLE)
    run_seeded(KeySafety, examples, STEPS_PER_EXAMPLE, seed)
    runs = {k: v - runs_before.get(k, 0) for k, v in KeySafety.runs.items()}
    return KeySafety.checked - before - examples, runs


def test_any_sequence_keeps_the_animators_keys(ikd):
    steps, runs = run_machine(STEPS, SEED)
    print("key safety runs:", dict(sorted(runs.items())))
    assert steps >= 200, (steps, runs)
    for rule in (*OPERATORS, *EDITS, "toggle preview", "jump", "save and reload"):
        assert runs.get(rule, 0) >= 5, (rule, runs)
    for rule in OPERATORS:
        assert runs.get(f"{rule} finished", 0) >= 3, (rule, runs)
    assert runs.get("faults injected", 0) >= 10, runs
