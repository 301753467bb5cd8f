"""Tier 1: the kernel against batches kept from the engine before its constant-call rewrite.

The rewrite changes how the pivot accelerations are summed (all levels at once rather than one
level at a time), so results may differ by roundoff only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from kd_reference_cases import CASES

pytestmark = pytest.mark.core

REFERENCE = Path(__file__).resolve().parent / "data" / "kd_reference.npz"


@pytest.mark.parametrize("name", sorted(CASES))
def test_kernel_matches_the_kept_batches_within_roundoff(name):
    sim, trajectory, times = CASES[name]
    kept = np.load(REFERENCE)
    pose = sim().evaluate(trajectory, times, workers=1)
    rotation = kept[f"{name}.rotation"]
    sign = np.sign(np.sum(pose.rotation * rotation, axis=-1, keepdims=True))
    chord = np.linalg.norm(pose.rotation - sign * rotation, axis=-1)
    angle = 4.0 * np.arcsin(np.minimum(1.0, chord / 2.0))  # |q - p| = 2 sin(angle / 4)
    assert float(angle.max()) < 1e-12
    np.testing.assert_allclose(pose.tail, kept[f"{name}.tail"], rtol=0.0, atol=1e-12)
