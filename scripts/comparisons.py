"""What the README's comparison pictures show, built from a solved showcase shot or from the
demo's face.blend: one panel for the animator's keys, one for KD without IKD, one for KD with
IKD per armature (needs bpy)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scripts.animation import ANIMATION_PANEL, IKD, KD, KEYED, Comparison
from scripts.panels import Variant


def animator_action(obj) -> str:
    """The animator's own keys: the untouched copy a solve keeps, or the action itself."""
    action = obj.animation_data.action
    return (action.ikd.original or action).name


def location_targets(obj, action: str) -> list[np.ndarray]:
    """Where each LOCATION constraint of ``obj`` aims at its frame: its target, or where the
    keys (``action``) put the bone then."""
    import bpy

    from scripts.scenes import assign_action, world_tail

    scene = bpy.context.scene
    points, source, current = [], obj.animation_data.action, scene.frame_current
    try:
        for item in obj.ikd.constraints:
            if not item.enabled or item.kind != "LOCATION":
                continue
            scene.frame_set(int(round(item.frame)))
            if item.target is not None:
                points.append(np.array(item.target.matrix_world.translation))
            elif item.use_target_location:
                points.append(np.array(item.target_location))
            else:
                assign_action(obj, bpy.data.actions[action])
                points.append(world_tail(obj, item.bone))
                assign_action(obj, source)
    finally:
        assign_action(obj, source)
        scene.frame_set(current)
    return points


def _widths(obj) -> str:
    widths = sorted({float(item.width) for item in obj.ikd.constraints if item.enabled})
    return "/".join(f"{w:g}" for w in widths)


def shot_comparison(result) -> Comparison:
    """Keyed, KD without IKD and KD with IKD of a solved shot; a shot of several armatures
    (the punch at two widths) gets one IKD panel per armature, labelled with its width."""
    import bpy

    shot = result.shot
    first = shot.armatures[0]
    keyed = animator_action(first)
    targets = location_targets(first, keyed)
    variants = [
        Variant("keyed", KEYED, first, keyed, targets=targets),
        Variant("KD without IKD", KD, first, result.unsolved[first.name], targets=targets),
    ]
    for obj in shot.armatures:
        label = "KD with IKD"
        if len(shot.armatures) > 1:
            label = f"IKD, {_widths(obj)}-frame bell"
        variants.append(
            Variant(
                label,
                IKD,
                obj,
                result.baked[obj.name],
                targets=location_targets(obj, animator_action(obj)),
            )
        )
    scene = bpy.context.scene
    frames = range(scene.frame_start, scene.frame_end + 1)
    notes = {
        int(round(item.frame)): "constraint"
        for obj in shot.armatures
        for item in obj.ikd.constraints
        if item.enabled
    }
    notes[shot.contact] = "contact"
    return Comparison(
        shot.name,
        variants,
        shot.view,
        frames,
        shot.contact,
        notes,
        focus=shot.focus,
        panel=(240, 210) if len(variants) > 3 else ANIMATION_PANEL,
        props=shot.props,
    )


def face_comparison(blend: Path) -> Comparison:
    """The demo's face.blend opened: the head mesh with its smile, jaw and cheek puff shape
    keys as keyed, as KD before the SHAPE constraint's solve, and as KD after it."""
    import bpy

    from scripts.face_scenes import SMILE_FRAME

    # Rigify's load handler outlives Rigify when a factory reset turns it off (the Rigify
    # scenes enable it), and fails on every armature of a file loaded afterwards.
    handlers = bpy.app.handlers.load_post
    for handler in [h for h in handlers if getattr(h, "__module__", "").startswith("rigify")]:
        handlers.remove(handler)
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    rig = bpy.data.objects["HeadRig"]
    face = bpy.data.objects["Face"]
    keys = face.data.shape_keys.animation_data.action
    original = (keys.ikd.original or keys).name
    base = original.removesuffix(".IKD_original")
    head = animator_action(rig)
    variants = [
        Variant("keyed", KEYED, rig, head, shape_action=original),
        Variant("KD without IKD", KD, rig, head, shape_action=f"{base}.KD_unsolved"),
        Variant("KD with IKD", IKD, rig, head, shape_action=f"{base}.KD"),
    ]
    scene = bpy.context.scene
    return Comparison(
        "face",
        variants,
        (0.35, -1.0, 0.1),
        range(scene.frame_start, scene.frame_end + 1),
        SMILE_FRAME,
        {SMILE_FRAME: "the smile's SHAPE constraint"},
        focus=("Head",),
        readout=("Smile", "JawOpen"),
        panel=(240, 260),
    )
