"""Tier 1: the kernel against batches kept from the engine before its constant-call rewrite.

The rewrite solves the pivot accelerations of all levels at once rather than one level at a
time, and folds each bone's pivot constant into its axis, so results may differ by roundoff.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from kd_reference_cases import CASES
from test_integrator import mixed_rig

from ikd_addon.dynamics.bilinear import GATHER_MAX
from ikd_addon.dynamics.simulation import KDSettings, KDSimulator
from scripts.demo_rigs import chain_rig

pytestmark = pytest.mark.core

REFERENCE = Path(__file__).resolve().parent / "data" / "kd_reference.npz"

# Radians. The 6-deep chains flail (docs/physics.md, "Deep chains": the tips reach the spin
# limit), and a chain that amplifies its driver's motion amplifies roundoff as much.
TOLERANCE = {"chains_6_deep": 1e-11}


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle between unit quaternions [..., 4] (|q - p| = 2 sin(angle / 4))."""
    sign = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0.0, -1.0, 1.0)
    chord = np.linalg.norm(a - sign * b, axis=-1)
    return 4.0 * np.arcsin(np.minimum(1.0, chord / 2.0))


@pytest.mark.parametrize("name", sorted(CASES))
def test_kernel_matches_the_kept_batches_within_roundoff(name):
    make, trajectory, times = CASES[name]
    kept = np.load(REFERENCE)
    pose = make().evaluate(trajectory, times, workers=1)
    rotation = kept[f"{name}.rotation"]
    assert float(_angle(pose.rotation, rotation).max()) < TOLERANCE.get(name, 1e-12)
    np.testing.assert_allclose(pose.tail, kept[f"{name}.tail"], rtol=0.0, atol=1e-11)


def test_row_by_row_products_give_the_bits_of_gathered_ones():
    """A batch big enough for the kernel's row-by-row path (bilinear.GATHER_MAX elements per
    row) and the same frames one at a time (gathered products) agree bit for bit, with moving
    heads, deep chains and keyed bones in between."""
    for rig, trajectory, settings in (
        (*chain_rig(3, 6), KDSettings(6 / 24, frame_rate=24)),
        (*mixed_rig(), KDSettings(0.3, substep_hz=120.0)),
    ):
        sim = KDSimulator(rig, settings)
        count = GATHER_MAX // 4 + 50
        times = 0.5 + np.arange(count) / 48.0
        batch = sim.evaluate(trajectory, times, workers=1)
        assert sim.plan.structure.count * count > GATHER_MAX
        for k in (0, 7, count - 1):
            alone = sim.evaluate(trajectory, times[k : k + 1])
            np.testing.assert_array_equal(alone.rotation[0], batch.rotation[k])
