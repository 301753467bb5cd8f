"""Tier 1: KD on shape key values and the SHAPE solver (numpy only)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from ikd_addon.dynamics.simulation import KDSettings
from ikd_addon.errors import RigError
from ikd_addon.numerics.rotations import quat_from_rotvec
from ikd_addon.shapes.scalar_kd import ScalarChannels, ScalarSamples, ScalarSimulator
from ikd_addon.shapes.shape_solver import ShapeConstraint, solve_shapes
from scripts.demo_rigs import smoothstep

pytestmark = pytest.mark.core

FPS = 24.0
KEYS = ("Smile", "JawOpen", "CheekPuff")


@dataclass
class Face:
    """Keyed shape key values (and a swaying head) as a function of time."""

    function: Callable[[np.ndarray], ScalarSamples]
    channel_count: int = 3

    def sample(self, times: np.ndarray) -> ScalarSamples:
        return self.function(np.asarray(times, float))


def smile(sway: float = 0.0) -> Face:
    """A smile keyed on over 0.25 s at t = 0.5, the jaw held half open, no cheek puff; the
    head sways ``sway`` metres sideways."""

    def f(t: np.ndarray) -> ScalarSamples:
        value = np.zeros((*t.shape, 3))
        value[..., 0] = smoothstep((t - 0.5) / 0.25)
        value[..., 1] = 0.5
        head = np.zeros((*t.shape, 3, 3))
        head[..., 0] = sway * np.sin(2 * np.pi * 1.5 * t)[..., None]
        rot = np.broadcast_to(quat_from_rotvec(np.zeros(3)), (*t.shape, 3, 4))
        return ScalarSamples(value, head, rot)

    return Face(f)


def channels(gain: float = 0.0) -> ScalarChannels:
    return ScalarChannels(
        KEYS,
        frequency=np.array([2.0, 3.0, 4.0]),
        damping_ratio=np.array([0.3, 0.5, 0.2]),
        inertia_gain=np.array([0.0, 0.0, gain]),
    )


def test_the_expression_lags_its_keys_and_overshoots():
    sim = ScalarSimulator(channels(), KDSettings(1.0, frame_rate=FPS))
    times = np.arange(0, 48) / FPS
    face = smile()
    kd = sim.evaluate(face, times)
    keyed = face.sample(times).value
    rising = (times > 0.55) & (times < 0.7)
    assert np.all(kd[rising, 0] < keyed[rising, 0] - 0.02), "the smile lags its keys"
    assert kd[:, 0].max() > 1.02, "and overshoots once they stop"
    np.testing.assert_allclose(kd[:, 1], 0.5, atol=1e-12)  # a held value stays put
    np.testing.assert_allclose(kd[:, 2], 0.0, atol=1e-12)


def test_shape_keys_are_history_free():
    sim = ScalarSimulator(channels(gain=0.05), KDSettings(0.0, auto_window=True, frame_rate=FPS))
    face = smile(sway=0.1)
    times = np.arange(0, 60) / FPS
    together = sim.evaluate(face, times)
    shuffled = np.random.default_rng(1).permutation(len(times))
    np.testing.assert_array_equal(sim.evaluate(face, times[shuffled]), together[shuffled])
    for k in (0, 20, 59):
        np.testing.assert_array_equal(sim.evaluate(face, times[k : k + 1])[0], together[k])


def test_head_sway_shakes_the_cheeks_through_the_inertia_gain():
    times = np.arange(24, 72) / FPS
    still = ScalarSimulator(channels(gain=0.0), KDSettings(1.0, frame_rate=FPS))
    shaken = ScalarSimulator(channels(gain=0.05), KDSettings(1.0, frame_rate=FPS))
    np.testing.assert_allclose(still.evaluate(smile(0.1), times)[:, 2], 0.0, atol=1e-12)
    puff = shaken.evaluate(smile(0.1), times)[:, 2]
    # Sway 0.1 m at 1.5 Hz: 8.9 m/s^2 peak; a 4 Hz / 0.2 spring driven near 1.5 Hz carries
    # about 1 / (1 - (1.5 / 4)^2) of the quasi-static 0.05 * 8.9 / w0^2.
    assert 0.3 * 0.05 * 8.9 / (2 * np.pi * 4.0) ** 2 < np.abs(puff).max() < 0.2


def test_the_default_rate_is_accurate():
    face = smile()
    times = np.arange(0, 48) / FPS
    fine = ScalarSimulator(channels(), KDSettings(1.0, substep_hz=1920.0)).evaluate(face, times)
    auto = ScalarSimulator(channels(), KDSettings(1.0, frame_rate=FPS)).evaluate(face, times)
    assert np.max(np.abs(auto - fine)) < 2e-3


def test_a_shape_constraint_restores_the_keyed_value_at_its_frame():
    sim = ScalarSimulator(channels(), KDSettings(1.0, frame_rate=FPS))
    face = smile()
    frame = 0.75  # the smile's key frame: fully on
    before = sim.evaluate(face, [frame])[0, 0]
    assert abs(before - 1.0) > 0.05
    con = ShapeConstraint("Smile", frame, 6 / FPS)
    report = solve_shapes(sim, face, [con])
    assert report.status == "CONVERGED"
    after = sim.evaluate(report.correction.apply(face), [frame])[0, 0]
    assert abs(after - 1.0) < 1e-9
    assert report.results[0].error < 1e-9


def test_two_constraints_on_one_key_and_a_target_value():
    sim = ScalarSimulator(channels(), KDSettings(1.0, frame_rate=FPS))
    face = smile()
    cons = [
        ShapeConstraint("Smile", 0.7, 5 / FPS),
        ShapeConstraint("Smile", 0.9, 5 / FPS),
        ShapeConstraint("JawOpen", 0.8, 4 / FPS, target=0.8),
    ]
    report = solve_shapes(sim, face, cons)
    assert report.status == "CONVERGED"
    kd = sim.evaluate(report.correction.apply(face), [0.7, 0.9, 0.8])
    keyed = face.sample(np.array([0.7, 0.9])).value[:, 0]
    np.testing.assert_allclose(kd[[0, 1], 0], keyed, atol=1e-9)
    assert abs(kd[2, 1] - 0.8) < 1e-9


def test_a_hopeless_width_is_unreachable_and_never_worse():
    sim = ScalarSimulator(channels(), KDSettings(1.0, frame_rate=FPS))
    face = smile()
    con = ShapeConstraint("Smile", 0.75, 0.001 / FPS, target=3.0)
    report = solve_shapes(sim, face, [con])
    result = report.results[0]
    assert report.status == "UNREACHABLE"
    assert result.error <= result.initial_error
    assert result.message


def test_bad_settings_are_refused():
    with pytest.raises(RigError, match="frequency above 0"):
        ScalarChannels(("Smile",), frequency=0.0, damping_ratio=0.3, inertia_gain=0.0)
    sim = ScalarSimulator(channels(), KDSettings(0.5))
    with pytest.raises(RigError, match="not a dynamic shape key"):
        solve_shapes(sim, smile(), [ShapeConstraint("Frown", 0.5, 0.2)])
