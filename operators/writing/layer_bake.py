"""A bake of the bones shown through the IKD layer: their deltas keyed on the bake's own layer.

Their channels cannot hold the KD motion (their constraints decide the pose), so what Blender
must play is the layer itself: one empty per bone keyed once a frame, a Child Of at the end of
the bone's stack, on exactly while the armature plays the baked action (``layer.carriers``).
Renders and farms play it with no add-on code; Clear IKD removes it.
"""

from __future__ import annotations

import bpy
import numpy as np

from ..layer import carriers
from ..reading.kd_pose import KDFrames


def bake_layer(
    obj: bpy.types.Object,
    result: KDFrames,
    names: set[str],
    action: bpy.types.Action,
    spliced: bool = False,
) -> list[str]:
    """Key the bake layer of the baked ``names`` that go through the layer, for ``action``;
    returns those bones. An earlier bake's layer for the same action is replaced.
    ``spliced`` (an in-place bake of part of the shot): the layer is the identity a frame
    before and after the baked frames, where the action plays its own keys."""
    layer = result.layer
    bones = [b for b in (layer.bones if layer is not None else []) if b in names]
    for empty in carriers.carriers(obj, carriers.BAKE):
        if empty.get("ikd_layer_action") == action.name and empty["ikd_layer_bone"] not in bones:
            carriers.remove_carrier(obj, empty)
    if bones:
        rows = [layer.bones.index(b) for b in bones]
        frames, deltas = layer.frames, layer.deltas[:, rows]
        if spliced:
            identity = np.zeros((1, len(bones), 7))
            identity[..., 3] = 1.0
            frames = np.concatenate([[frames[0] - 1.0], frames, [frames[-1] + 1.0]])
            deltas = np.concatenate([identity, deltas, identity])
        carriers.write(obj, bones, frames, deltas, carriers.BAKE, action.name)
        carriers.baked_now()
    if not obj.ikd.live_preview:
        carriers.remove(obj, carriers.PREVIEW)  # what the bake's computation keyed
    return bones
