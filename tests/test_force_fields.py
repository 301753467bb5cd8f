"""Tier 1: force fields in the core (ikd_addon/dynamics/fields.py): the air a field gives a
point, and what the dynamic bones do in it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ikd_addon.dynamics.fields import ForceField, air_acceleration
from ikd_addon.dynamics.simulation import KDSettings, KDSimulator
from scripts.demo_rigs import chain_rig

pytestmark = pytest.mark.core

FPS = 24.0
TIMES = 1.0 + np.arange(48) / FPS
SAMPLED = np.arange(0.0, 4.01, 1.0 / FPS)


def wind(strength, kind: str = "WIND", **settings) -> ForceField:
    """A field at (0, 0, 1) blowing along +X, its strength sampled once a frame."""
    n = SAMPLED.size
    return ForceField(
        kind,
        SAMPLED,
        np.tile([0.0, 0.0, 1.0], (n, 1)),
        np.tile([1.0, 0.0, 0.0], (n, 1)),
        np.broadcast_to(np.asarray(strength, float), n).copy(),
        **settings,
    )


def _pose(fields: tuple[ForceField, ...], times: np.ndarray = TIMES, **bones):
    rig, trajectory = chain_rig(2, 4, frequency=2.0, damping_ratio=0.5)
    rig = dataclasses.replace(rig, force_fields=fields, **bones)
    sim = KDSimulator(rig, KDSettings(0.0, auto_window=True, frame_rate=FPS))
    return sim.evaluate(trajectory, times, workers=1)


def test_strength_zero_gives_exactly_the_pose_without_the_field() -> None:
    still = _pose(())
    calm = _pose((wind(0.0, noise=0.5),))
    assert np.array_equal(still.local_rotation, calm.local_rotation)


def test_wind_pushes_the_chains_downwind() -> None:
    still = _pose(())
    blown = _pose((wind(8.0),))
    shift = blown.world_tail - still.world_tail
    assert shift[..., 0].mean() > 0.01  # along the wind
    assert shift[..., 0].mean() > 3.0 * abs(shift[..., 1].mean())


def test_wind_factor_scales_what_a_bone_feels() -> None:
    still = _pose(())
    sheltered = _pose((wind(8.0),), wind_factor=0.0)
    assert np.array_equal(still.local_rotation, sheltered.local_rotation)


def test_a_keyed_strength_shows_later_in_the_motion() -> None:
    gust = np.where(SAMPLED < 2.0, 0.0, np.minimum((SAMPLED - 2.0) * 20.0, 10.0))
    still = _pose(())
    gusty = _pose((wind(gust),))
    # Frames whose windows end before the gust starts are untouched; later ones move.
    before = TIMES < 2.0
    assert np.array_equal(gusty.local_rotation[before], still.local_rotation[before])
    after = TIMES > 2.5
    moved = np.abs(gusty.world_tail[after] - still.world_tail[after]).max()
    assert moved > 0.01


@pytest.mark.parametrize("kind", ["WIND", "FORCE", "VORTEX", "TURBULENCE"])
def test_frames_in_random_order_equal_frames_in_order_with_fields(kind: str) -> None:
    fields = (wind(6.0, kind, noise=0.3, seed=4, size=0.5),)
    order = np.random.default_rng(7).permutation(TIMES.size)
    in_order = _pose(fields).local_rotation
    shuffled = _pose(fields, TIMES[order]).local_rotation
    assert np.array_equal(shuffled, in_order[order])
    alone = _pose(fields, TIMES[9:10]).local_rotation
    assert np.array_equal(alone[0], in_order[9])


def _points(*xyz) -> np.ndarray:
    return np.asarray(xyz, float).T[:, None, :]  # [3, 1, P]


def test_field_directions() -> None:
    t = np.array([1.0])
    p = _points([1.0, 0.0, 1.0], [0.0, 2.0, 1.0])
    force = wind(2.0, "FORCE").acceleration(p, t)
    assert np.allclose(force[:, 0, 0], [2.0, 0.0, 0.0])  # away from the origin
    assert np.allclose(force[:, 0, 1], [0.0, 2.0, 0.0])
    vortex = wind(2.0, "VORTEX").acceleration(p, t)  # about +X: Y turns toward +Z
    assert np.allclose(vortex[:, 0, 1], [0.0, 0.0, 2.0])
    blow = wind(2.0).acceleration(p, t)
    assert np.allclose(blow[:, 0, :].T, [[2.0, 0.0, 0.0]] * 2)


def test_falloff_and_max_distance() -> None:
    t = np.array([1.0])
    p = _points([0.0, 0.0, 1.0], [0.0, 3.0, 1.0], [0.0, 6.0, 1.0])
    field = wind(1.0, "FORCE", power=2.0, min_distance=1.0, max_distance=5.0)
    strength = np.linalg.norm(field.acceleration(p + _points([0.5, 0, 0]), t), axis=0)[0]
    assert strength[0] == pytest.approx(1.0)  # within the minimum distance: full
    assert strength[1] == pytest.approx((1.0 + np.hypot(3.0, 0.5) - 1.0) ** -2.0)
    assert strength[2] == 0.0


def test_noise_is_seeded_from_the_field() -> None:
    t = np.linspace(0.0, 4.0, 97)
    p = np.zeros((3, t.size, 1))
    a = air_acceleration((wind(1.0, noise=0.8, seed=3),), p, t)
    b = air_acceleration((wind(1.0, noise=0.8, seed=3),), p, t)
    c = air_acceleration((wind(1.0, noise=0.8, seed=4),), p, t)
    assert np.array_equal(a, b)
    assert np.abs(a - c).max() > 0.05
    assert np.abs(a[0] - 1.0).max() > 0.1 and np.all(a[0] >= 0.2 - 1e-12)
    turbulence = wind(1.0, "TURBULENCE", size=0.5, seed=2)
    near = turbulence.acceleration(_points([0.0, 0.0, 0.0], [0.001, 0.0, 0.0]), np.array([1.0]))
    assert np.abs(near[:, 0, 0] - near[:, 0, 1]).max() < 0.01  # smooth in space
    assert np.abs(near).max() > 0.0
