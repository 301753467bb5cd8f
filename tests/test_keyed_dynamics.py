"""Tier 1: keyed frequency, damping and gravity factor (tension and relaxation over a shot)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ikd_addon.dynamics.rig import RigError
from ikd_addon.dynamics.simulation import KDSettings, KDSimulator
from ikd_addon.motion.trajectory import FunctionTrajectory, PoseSamples
from scripts.demo_rigs import punch_arm, smoothstep

pytestmark = pytest.mark.core

FPS = 24.0
RELAXED, TENSE = 1.5, 6.0


def tensing(scene, shape=None) -> FunctionTrajectory:
    """The punch with every bone's frequency keyed from relaxed to tense at the contact and
    back after it (``shape`` overrides the frequency curve)."""
    contact = scene.contact_time

    def frequency(t: np.ndarray) -> np.ndarray:
        up = smoothstep((t - (contact - 0.3)) / 0.15)
        down = smoothstep((t - (contact + 0.1)) / 0.15)
        return RELAXED + (TENSE - RELAXED) * (up - down)

    curve = shape or frequency

    def motion(t: np.ndarray) -> PoseSamples:
        base = scene.trajectory.sample(t)
        settings = np.empty((*t.shape, 3, 3))
        settings[..., 0] = curve(t)[..., None]
        settings[..., 1] = 0.3
        settings[..., 2] = 0.0
        return PoseSamples(base.rotation, base.location, dynamics=settings)

    return FunctionTrajectory(3, motion)


def keyed_range(rig, low: float, high: float, damping: float) -> np.ndarray:
    out = np.empty((rig.bone_count, 3))
    out[:, 0], out[:, 1], out[:, 2] = low, high, damping
    return out


def hand_deviation(rig, trajectory, times, window=1.5) -> np.ndarray:
    sim = KDSimulator(rig, KDSettings(window, frame_rate=FPS))
    kin = KDSimulator(rig, KDSettings(0.0)).evaluate(trajectory, times)
    return np.linalg.norm(sim.evaluate(trajectory, times).tail[:, 2] - kin.tail[:, 2], axis=-1)


def test_tense_at_the_contact_loose_before_and_after():
    scene = punch_arm(frequency=RELAXED, damping_ratio=0.3, gravity_factor=0.0)
    rig = replace(scene.rig, keyed_range=keyed_range(scene.rig, RELAXED, TENSE, 0.3))
    contact = scene.contact_time
    times = np.array([contact - 0.25, contact, contact + 0.5])
    tense_at_contact = hand_deviation(rig, tensing(scene), times)
    relaxed = hand_deviation(scene.rig, tensing(scene, lambda t: np.full(t.shape, RELAXED)), times)
    tense = hand_deviation(scene.rig, tensing(scene, lambda t: np.full(t.shape, TENSE)), times)
    assert tense_at_contact[1] < 0.5 * relaxed[1], "tense at the contact: follows the keys"
    assert tense_at_contact[0] > 3.0 * tense[0], "relaxed before the contact: swings loosely"
    assert tense_at_contact[2] > 3.0 * tense[2], "and relaxed again after it"


def test_constant_keyed_settings_are_the_static_ones():
    scene = punch_arm(frequency=2.0, damping_ratio=0.3, gravity_factor=0.0)
    times = np.arange(0, 37) / FPS
    static = KDSimulator(scene.rig, KDSettings(0.5, frame_rate=FPS)).evaluate(
        scene.trajectory, times
    )
    keyed = KDSimulator(scene.rig, KDSettings(0.5, frame_rate=FPS)).evaluate(
        tensing(scene, lambda t: np.full(t.shape, 2.0)), times
    )
    np.testing.assert_allclose(keyed.tail, static.tail, atol=1e-12)


def test_keyed_settings_stay_history_free():
    scene = punch_arm(frequency=RELAXED, damping_ratio=0.3, gravity_factor=0.0)
    rig = replace(scene.rig, keyed_range=keyed_range(scene.rig, RELAXED, TENSE, 0.3))
    sim = KDSimulator(rig, KDSettings(0.0, auto_window=True, frame_rate=FPS))
    traj = tensing(scene)
    times = np.arange(0, 37) / FPS
    played = sim.evaluate(traj, times)
    for k in (3, 12, 30):  # jumping straight to a frame shows what playing to it shows
        jumped = sim.evaluate(traj, times[k : k + 1])
        np.testing.assert_array_equal(jumped.tail[0], played.tail[k])


def test_windows_come_from_the_loosest_and_rates_from_the_stiffest_values():
    scene = punch_arm(frequency=3.0, damping_ratio=0.3, gravity_factor=0.0)
    settings = KDSettings(0.0, auto_window=True, frame_rate=FPS)
    plain = KDSimulator(scene.rig, settings).plan.chains[0]
    keyed = KDSimulator(
        replace(scene.rig, keyed_range=keyed_range(scene.rig, RELAXED, 12.0, 0.3)), settings
    )
    chain = keyed.plan.chains[0]
    assert chain.window > plain.window, "relaxed to 1.5 Hz somewhere: a longer window"
    assert chain.dt < plain.dt, "tense to 12 Hz somewhere: finer steps"


def test_a_keyed_frequency_at_zero_is_refused():
    scene = punch_arm(frequency=2.0, damping_ratio=0.3, gravity_factor=0.0)
    sim = KDSimulator(scene.rig, KDSettings(0.5))
    bad = tensing(scene, lambda t: np.where(t > 0.4, 0.0, 2.0))
    with pytest.raises(RigError, match="frequency must stay above 0"):
        sim.evaluate(bad, [0.6])
