"""Tier 2: the scene's force fields reach the dynamic bones (``Object.ikd.use_force_fields``):
a Wind field's keyed strength, strength 0 exactly as no field, frames in any order."""

from __future__ import annotations

import bpy
import numpy as np
import pytest

from scripts.scenes import chain_scene

pytestmark = pytest.mark.blender

FRAMES = np.arange(20, 60, dtype=float)


def _kd(obj: bpy.types.Object, frames: np.ndarray = FRAMES, continuous: bool = True) -> np.ndarray:
    """Rotation channels at ``frames`` (``continuous``: Euler angles unwrapped in frame order,
    as a bake writes them; off, each frame on its own)."""
    from ikd.operators.reading.kd_pose import kd_frames

    return np.concatenate(kd_frames(obj, frames, continuous=continuous).values, axis=1)


@pytest.fixture
def breezy(ikd):
    obj = chain_scene(2, 4, frames=80, key_every=10, frequency=2.0, damping=0.5)
    bpy.ops.object.effector_add(type="WIND", location=(0.0, -1.0, 1.0), rotation=(-1.5708, 0, 0))
    wind = bpy.context.object
    wind.field.strength = 0.0
    bpy.context.view_layer.objects.active = obj
    return obj, wind


def test_fields_are_off_unless_asked(breezy) -> None:
    obj, wind = breezy
    wind.field.strength = 50.0
    still = _kd(obj)
    obj.ikd.use_force_fields = True
    assert np.abs(_kd(obj) - still).max() > 1e-3
    obj.ikd.use_force_fields = False
    assert np.array_equal(_kd(obj), still)


def test_strength_zero_is_exactly_no_field(breezy) -> None:
    obj, _ = breezy
    still = _kd(obj)
    obj.ikd.use_force_fields = True
    assert np.array_equal(_kd(obj), still)


def test_a_keyed_strength_shows_later_and_frames_in_any_order_agree(breezy) -> None:
    obj, wind = breezy
    still = _kd(obj)
    wind.field.strength = 0.0
    wind.field.keyframe_insert("strength", frame=40)
    wind.field.strength = 60.0
    wind.field.keyframe_insert("strength", frame=44)
    obj.ikd.use_force_fields = True
    gusty = _kd(obj)
    before = FRAMES < 40
    assert np.array_equal(gusty[before], still[before])
    assert np.abs(gusty[FRAMES > 46] - still[FRAMES > 46]).max() > 1e-3
    order = np.random.default_rng(5).permutation(FRAMES.size)
    shuffled = _kd(obj, FRAMES[order], continuous=False)
    assert np.array_equal(shuffled, _kd(obj, continuous=False)[order])


def test_wind_factor_zero_shelters_a_bone(breezy) -> None:
    obj, wind = breezy
    wind.field.strength = 50.0
    obj.ikd.use_force_fields = True
    blown = _kd(obj)
    for pb in obj.pose.bones[1:]:
        pb.ikd.wind_factor = 0.0
    obj.ikd.use_force_fields = False
    still = _kd(obj)
    obj.ikd.use_force_fields = True
    assert np.array_equal(_kd(obj), still)
    assert np.abs(blown - still).max() > 1e-3
