"""Tier 1: force fields in the core (ikd_addon/dynamics/fields.py): the air a field gives a
point, and what the dynamic bones do in it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ikd_addon.dynamics.fields import ForceField, air_acceleration
from ikd_addon.dynamics.integrator import ALPHA, AXIS, PU, STAGE_ROWS, W
from ikd_addon.dynamics.limits import LimitConstants, add_limit_torques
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
    fields = (wind(6.0, kind, noise=0.3, seed=4, size=0.5, flow=1.5),)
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


def test_tube_and_cone_falloff_as_blenders() -> None:
    """Both take the falloff along the axis (+X here, origin (0, 0, 1)) times a radial one:
    the distance from the axis (TUBE) or the angle from it in degrees (CONE)."""
    t = np.array([1.0])
    p = _points([2.0, 0.0, 1.0 + 2.0 * np.sqrt(3.0)], [2.0, 0.0, 1.5])  # 60 degrees; near
    settings = dict(power=1.0, radial_power=2.0)
    tube = wind(1.0, falloff="TUBE", **settings).acceleration(p, t)[0, 0]
    assert tube[0] == pytest.approx((1.0 + 2.0) ** -1.0 * (1.0 + 2.0 * np.sqrt(3.0)) ** -2.0)
    assert tube[1] == pytest.approx((1.0 + 2.0) ** -1.0 * (1.0 + 0.5) ** -2.0)
    cone = wind(1.0, falloff="CONE", radial_max=45.0, **settings).acceleration(p, t)[0, 0]
    assert cone[0] == 0.0  # beyond the cone's 45 degrees
    angle = np.degrees(np.arctan2(0.5, 2.0))
    assert cone[1] == pytest.approx((1.0 + 2.0) ** -1.0 * (1.0 + angle) ** -2.0)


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


def test_flow_is_blenders_drag_on_the_velocity() -> None:
    """As Blender's particles feel it: the push does not depend on flow, and flow adds a drag
    of rate ``flow falloff`` (the air then moves at push / rate)."""
    p, t = _points([0.5, 0.0, 1.0]), np.array([1.0])
    plain = wind(3.0, power=2.0).air(p, t)
    flowing = wind(3.0, power=2.0, flow=2.0).air(p, t)
    assert np.array_equal(plain[0], flowing[0])
    assert np.all(plain[1] == 0.0)
    falloff = (1.0 + 0.5) ** -2.0  # PLANE shape: the distance along the wind's axis
    assert flowing[1][0, 0] == pytest.approx(2.0 * falloff)


def _drag_torque(u, w, head_velocity, push, rate, length=0.3) -> np.ndarray:
    """``add_limit_torques`` on one bone with the given axis, spin, head velocity and air."""
    c = LimitConstants.of(
        np.zeros(1), np.zeros(1), np.ones(1), np.ones(1), np.array([1]), (slice(0, 1),)
    )
    stage = np.zeros((STAGE_ROWS, 2, 1))
    stage[AXIS][:, 0, 0] = u
    stage[PU][:, 0, 0] = np.asarray(u) * 1.5 / length
    stage[W][:, 0, 0] = w
    air = np.zeros((4, 2, 1))
    air[:3, 0, 0], air[3, 0, 0] = push, rate
    heads = np.zeros((3, 2, 1))
    heads[:, 0, 0] = head_velocity
    add_limit_torques(
        c, stage, np.zeros((4, 2, 1)), np.zeros((3, 2, 1)), air, heads, AXIS, W, ALPHA, PU
    )
    return stage[ALPHA][:, 0, 0]


def test_the_air_drags_the_rod_relative_to_its_own_velocity() -> None:
    u = np.array([0.0, 0.6, 0.8])
    w = np.array([1.5, -0.4, 0.3])
    v_head, v_air, rate, length = np.array([0.4, -0.2, 0.1]), np.array([2.0, 0.5, 0.0]), 3.0, 0.3
    alpha = _drag_torque(u, w, v_head, rate * v_air, rate, length)
    # The drag c (v_air - v(s)) integrated along a uniform rod, about its head, over its inertia.
    s = (np.arange(20000) + 0.5) / 20000 * length
    v = v_head[:, None] + s * np.cross(w, u)[:, None]
    torque = np.cross(s * u[:, None], rate * (v_air[:, None] - v), axis=0).mean(axis=1) * length
    assert np.allclose(alpha, torque / (length**3 / 3.0), atol=1e-6)
    # A rod carried along with the air, not turning, feels nothing.
    assert np.allclose(_drag_torque(u, np.zeros(3), v_air, rate * v_air, rate, length), 0.0)


def test_flow_drags_the_chains_through_the_air() -> None:
    """With flow the chains' own motion through the air is dragged; at strength 0 the field,
    flow and all, is off."""
    pushed = _pose((wind(0.5),))
    dragged = _pose((wind(0.5, flow=4.0),))
    assert np.abs(dragged.world_tail - pushed.world_tail).max() > 0.005
    assert np.array_equal(_pose(()).local_rotation, _pose((wind(0.0, flow=4.0),)).local_rotation)
