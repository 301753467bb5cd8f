"""Which side an operator works on: the active armature's dynamic bones or the active mesh's
dynamic shape keys. Each side owns its solve, clear, bake and adding a constraint, and drops
the previews those change, so the operators never branch on the object type."""

from __future__ import annotations

import bpy

from ...ikd_addon.errors import IKDError
from ..checks.context import active_armature, ikd_object_or_none
from ..preview import engine
from ..settings.markers import sync_markers
from ..sides.armature import clear_armature, solve_armature
from ..writing.bake_targets import BakeOptions
from ..writing.baking import bake_armature
from . import shape_ops
from .history import clear_histories, store_histories
from .progress import progress


class ArmatureSide:
    """The active armature: its dynamic bones, its constraints and its action."""

    def __init__(self, context: bpy.types.Context) -> None:
        self.obj = active_armature(context)

    def solve(self, context: bpy.types.Context):
        sync_markers(self.obj, context.scene)
        with progress(context):
            outcome = solve_armature(self.obj, context)
        store_histories(self.obj, outcome)
        return outcome

    def clear(self, context: bpy.types.Context) -> int:
        count = clear_armature(self.obj)
        clear_histories(self.obj)
        engine.invalidate_all()
        engine.refresh(context.scene)  # the keys changed: show their KD pose at once
        return count

    def bake(self, context: bpy.types.Context, options: BakeOptions, name: str, assign: bool):
        settings = options.bake_settings(self.obj, context.scene)
        with progress(context):
            baked = bake_armature(self.obj, context.scene, name, assign, **settings)
        first, last = settings["frames"]
        if settings["target"] == "IN_PLACE":  # the baked bones are no longer dynamic
            engine.invalidate_all()
            engine.refresh(context.scene)
        where = " in place" if settings["target"] == "IN_PLACE" else ""
        return f"Baked '{baked.name}'{where} (frames {first}-{last})"

    def constraint_add(self, context: bpy.types.Context) -> None:
        obj = self.obj
        bone = context.active_pose_bone or (
            obj.data.bones.active and obj.pose.bones.get(obj.data.bones.active.name)
        )
        if bone is None:
            raise IKDError("Make a bone active first")
        frame = context.scene.frame_current
        item = obj.ikd.constraints.add()
        item.bone = bone.name
        item.frame = frame
        item.name = f"{bone.name} @ {frame}"
        empties = [o for o in context.selected_objects if o.type == "EMPTY"]
        if empties:
            item.target = empties[0]
        obj.ikd.active_constraint_index = len(obj.ikd.constraints) - 1


class MeshSide:
    """The active mesh: its dynamic shape keys, its SHAPE constraints, its shape-key action."""

    def __init__(self, context: bpy.types.Context) -> None:
        self.obj = shape_ops.active_mesh(context)

    def solve(self, context: bpy.types.Context):
        outcome = shape_ops.solve(context)
        engine.invalidate_all()
        engine.refresh(context.scene)
        return outcome

    def clear(self, context: bpy.types.Context) -> int:
        count = shape_ops.clear(context)
        engine.invalidate_all()
        engine.refresh(context.scene)
        return count

    def bake(self, context: bpy.types.Context, options: BakeOptions, name: str, assign: bool):
        with progress(context):
            baked = shape_ops.bake(context, name, assign)
        scene = context.scene
        return f"Baked '{baked.name}' (frames {scene.frame_start}-{scene.frame_end})"

    def constraint_add(self, context: bpy.types.Context) -> None:
        shape_ops.constraint_add(context)


def side_of(context: bpy.types.Context) -> ArmatureSide | MeshSide:
    """The side of the active object (a mesh works on its shape keys, else the armature)."""
    obj = ikd_object_or_none(context)
    if obj is not None and obj.type == "MESH":
        return MeshSide(context)
    return ArmatureSide(context)
