"""Tier 1: the speed the bones come at the colliders, from their keyed motion (the floor of
the barrier's stiffness and of the substeps)."""

from __future__ import annotations

import numpy as np
import pytest

from ikd_addon.dynamics.contacts import chain_reach, keyed_speed

pytestmark = pytest.mark.core


def test_chain_reach_sums_the_dynamic_run_down_to_each_tail():
    parents = np.array([-1, 0, 1, 2, 0])
    dynamic = np.array([False, True, True, True, True])
    length = np.array([1.0, 0.1, 0.2, 0.3, 0.5])
    np.testing.assert_allclose(chain_reach(parents, dynamic, length), [1.0, 0.1, 0.3, 0.6, 0.5])


def test_keyed_speed_is_the_ends_speed_plus_the_swing():
    fps = 24.0
    frames = np.arange(10.0)
    omega = 3.0  # radians per second about Z, a bone from 0.5 m to 1 m out
    angle = omega * frames / fps
    direction = np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=1)
    heads, tails = (0.5 * direction)[:, None], (1.0 * direction)[:, None]
    speed = keyed_speed(heads, tails, np.array([0.8]), fps)
    chord = 2.0 * np.sin(0.5 * omega / fps) * fps  # the tail's speed between whole frames
    np.testing.assert_allclose(speed, chord + 0.8 * omega, rtol=1e-9)
    still = keyed_speed(np.repeat(heads[:1], 5, 0), np.repeat(tails[:1], 5, 0), [0.8], fps)
    assert still == 0.0
    shifted = keyed_speed(heads + frames[:, None, None] * 0.1, tails + 0.0, [0.0], fps)
    assert shifted >= 0.1 * fps
    assert keyed_speed(heads[:1], tails[:1], [0.8], fps) == 0.0
