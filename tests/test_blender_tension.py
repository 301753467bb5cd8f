"""Tier 2: keyed dynamics in real Blender: a punch whose arm frequency is keyed from relaxed
(1.5 Hz) to tense (6 Hz) at the contact (``pose.bones["B"].ikd.frequency`` F-curves), read back
through Blender's evaluation of baked actions and of the live preview."""

from __future__ import annotations

import bpy
import numpy as np
import pytest

from scripts.face_scenes import CONTACT, RELAXED, TENSE, key_tension, tension_scene
from scripts.scenes import aim_hand, assign_action, world_tail

pytestmark = pytest.mark.blender

BEFORE, AFTER = CONTACT - 6, CONTACT + 12


def hand_deviation(rig, frames) -> np.ndarray:
    """How far the baked KD hand tail is from the keyed one at ``frames`` (m)."""
    scene = bpy.context.scene
    source = rig.animation_data.action
    keyed = []
    for frame in frames:
        scene.frame_set(frame)
        keyed.append(world_tail(rig, "Hand"))
    assert bpy.ops.ikd.bake() == {"FINISHED"}
    assign_action(rig, bpy.data.actions[source.name + ".KD"])
    try:
        kd = []
        for frame in frames:
            scene.frame_set(frame)
            kd.append(world_tail(rig, "Hand"))
    finally:
        assign_action(rig, source)
    return np.linalg.norm(np.array(kd) - np.array(keyed), axis=1)


def deviations(ikd, keyed: bool, frequency: float = RELAXED) -> np.ndarray:
    rig = tension_scene(keyed=keyed, frequency=frequency)
    bpy.context.view_layer.objects.active = rig
    return hand_deviation(rig, [BEFORE, CONTACT, AFTER])


def test_tense_at_the_contact_loose_before_and_after(ikd):
    tensing = deviations(ikd, keyed=True)
    relaxed = deviations(ikd, keyed=False, frequency=RELAXED)
    tense = deviations(ikd, keyed=False, frequency=TENSE)
    assert tensing[1] < 0.5 * relaxed[1], "tense at the contact: the arm follows the keys"
    assert tensing[0] > 3.0 * tense[0], "relaxed before the contact: it swings loosely"
    assert tensing[2] > 3.0 * tense[2], "and relaxed again after it"


def test_jumping_to_a_frame_shows_what_playing_to_it_shows(ikd):
    rig = tension_scene()
    bpy.context.view_layer.objects.active = rig
    scene = bpy.context.scene
    rig.ikd.live_preview = True
    try:
        jumped = {}
        for frame in (AFTER, CONTACT, BEFORE):
            scene.frame_set(frame)
            jumped[frame] = [tuple(pb.rotation_quaternion) for pb in rig.pose.bones]
        played = {}
        for frame in range(0, AFTER + 1):
            scene.frame_set(frame)
            if frame in jumped:
                played[frame] = [tuple(pb.rotation_quaternion) for pb in rig.pose.bones]
        assert played == jumped
    finally:
        rig.ikd.live_preview = False


def test_the_solve_converges_with_keyed_tension(ikd):
    rig = tension_scene()
    item, _ = aim_hand(rig, [0.02, -0.01, -0.03], CONTACT)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert item.status == "CONVERGED", item.message
    assert item.error < 1e-4


def test_keyed_tension_sets_the_windows_and_rates(ikd):
    from ikd.operators.reading.kd_setup import chain_windows

    rig = tension_scene(keyed=False, frequency=TENSE)
    rig.ikd.auto_window = True
    tense = chain_windows(rig, bpy.context.scene)[0]
    key_tension(rig)
    keyed = chain_windows(rig, bpy.context.scene)[0]
    assert keyed.window_frames > 2.0 * tense.window_frames, "relaxed somewhere: longer window"
    assert keyed.substep_hz >= tense.substep_hz, "tense somewhere: the tense rate"


def test_a_keyed_frequency_at_zero_is_refused_and_changes_nothing(ikd):
    from ikd.operators.curves import channels

    rig = tension_scene()
    bpy.context.view_layer.objects.active = rig
    action = rig.animation_data.action
    fc = channels.find_fcurve(action, rig, 'pose.bones["Forearm"].ikd.frequency', 0)
    fc.keyframe_points[0].co[1] = 0.0  # the property's own minimum does not guard F-curves
    names = {a.name for a in bpy.data.actions}
    with pytest.raises(RuntimeError, match="Forearm.*frequency must stay above 0"):
        bpy.ops.ikd.bake()
    assert {a.name for a in bpy.data.actions} == names
