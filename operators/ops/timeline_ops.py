"""Timeline helpers: jump to a constraint's frame, bind a constraint to a new marker."""

from __future__ import annotations

import math

import bpy
from bpy.props import IntProperty

from ...ikd_addon.errors import IKDError
from ..checks.context import active_armature
from .ikd_ops import _IKDOperator


def _constraint(context: bpy.types.Context, index: int):
    settings = active_armature(context).ikd
    index = settings.active_constraint_index if index < 0 else index
    if not 0 <= index < len(settings.constraints):
        raise IKDError("No constraint selected")
    return settings.constraints[index]


class IKD_OT_constraint_jump(_IKDOperator, bpy.types.Operator):
    """Go to the frame of the constraint (the active one by default)"""

    bl_idname = "ikd.constraint_jump"
    bl_label = "Jump to Constraint Frame"
    bl_options = {"REGISTER"}

    index: IntProperty(
        name="Index", description="Constraint index (-1: the active one)", default=-1
    )

    def run(self, context: bpy.types.Context) -> set[str]:
        item = _constraint(context, self.index)
        whole = math.floor(item.frame)
        context.scene.frame_set(int(whole), subframe=float(item.frame - whole))
        return {"FINISHED"}


class IKD_OT_constraint_marker(_IKDOperator, bpy.types.Operator):
    """Add a timeline marker at the constraint's frame; the constraint follows the marker"""

    bl_idname = "ikd.constraint_marker"
    bl_label = "Follow a New Marker"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context: bpy.types.Context) -> set[str]:
        item = _constraint(context, -1)
        marker = context.scene.timeline_markers.new(
            item.name or item.bone, frame=int(round(item.frame))
        )
        item.marker = marker.name
        return {"FINISHED"}


classes = (IKD_OT_constraint_jump, IKD_OT_constraint_marker)
register, unregister = bpy.utils.register_classes_factory(classes)
