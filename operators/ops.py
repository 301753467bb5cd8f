"""The IKD operators: thin wrappers that check the context, call one module, and report.

Every refusal is an ``IKDError`` (the core's and the Blender side's alike); ``_IKDOperator``
(through ``checks.RefusingOperator``) turns it into ``self.report`` and ``{'CANCELLED'}`` in one
place."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, StringProperty

from ..ikd_addon.errors import IKDError
from . import preview, shape_ops
from .bake_targets import BakeOptions
from .baking import bake_armature
from .checks import RefusingOperator, active_armature, ikd_object_or_none
from .history import clear_histories, store_histories
from .markers import sync_markers
from .progress import progress
from .solving import clear_armature, solve_armature


class _IKDOperator(RefusingOperator):
    """An operator on the active armature or mesh."""

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return ikd_object_or_none(context) is not None


class IKD_OT_solve(_IKDOperator, bpy.types.Operator):
    """Correct the keys so the dynamic motion hits every enabled IKD target"""

    bl_idname = "ikd.solve"
    bl_label = "Solve IKD"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context: bpy.types.Context) -> set[str]:
        if shape_ops.mesh_or_none(context) is not None:
            outcome = shape_ops.solve(context)
            preview.invalidate()
        else:
            obj = active_armature(context)
            sync_markers(obj, context.scene)
            with progress(context):
                outcome = solve_armature(obj, context)
            store_histories(obj, outcome)
        level = "INFO" if outcome.status == "CONVERGED" else "WARNING"
        self.report({level}, outcome.summary())
        return {"FINISHED"}


class IKD_OT_clear(_IKDOperator, bpy.types.Operator):
    """Remove every IKD correction: the action's keys are exactly the animator's again"""

    bl_idname = "ikd.clear"
    bl_label = "Clear IKD"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context: bpy.types.Context) -> set[str]:
        if shape_ops.mesh_or_none(context) is not None:
            count = shape_ops.clear(context)
        else:
            obj = active_armature(context)
            count = clear_armature(obj)
            clear_histories(obj)
        preview.invalidate()
        self.report({"INFO"}, f"IKD corrections removed from {count} channel(s)")
        return {"FINISHED"}


class IKD_OT_bake(_IKDOperator, BakeOptions, bpy.types.Operator):
    """Write the dynamic motion into a new action or in place, one key per frame"""

    bl_idname = "ikd.bake"
    bl_label = "Bake KD"
    bl_options = {"REGISTER", "UNDO"}

    action_name: StringProperty(
        name="Action Name", description="Name of the new action (empty: <action>.KD)"
    )
    assign: BoolProperty(
        name="Assign", description="Play the baked action on the armature", default=False
    )

    def run(self, context: bpy.types.Context) -> set[str]:
        if shape_ops.mesh_or_none(context) is not None:
            with progress(context):
                baked = shape_ops.bake(context, self.action_name, self.assign)
            scene = context.scene
            self.report(
                {"INFO"}, f"Baked '{baked.name}' (frames {scene.frame_start}-{scene.frame_end})"
            )
            return {"FINISHED"}
        obj = active_armature(context)
        options = self.bake_settings(obj, context.scene)
        with progress(context):
            baked = bake_armature(obj, context.scene, self.action_name, self.assign, **options)
        first, last = options["frames"]
        where = " in place" if options["target"] == "IN_PLACE" else ""
        self.report({"INFO"}, f"Baked '{baked.name}'{where} (frames {first}-{last})")
        return {"FINISHED"}


class IKD_OT_constraint_add(_IKDOperator, bpy.types.Operator):
    """Add a target for the active bone at the current frame (a selected Empty is the target)"""

    bl_idname = "ikd.constraint_add"
    bl_label = "Add IKD Constraint"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context: bpy.types.Context) -> set[str]:
        if shape_ops.mesh_or_none(context) is not None:
            shape_ops.constraint_add(context)
            return {"FINISHED"}
        obj = active_armature(context)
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
        return {"FINISHED"}


class IKD_OT_constraint_remove(_IKDOperator, bpy.types.Operator):
    """Remove the active IKD constraint (its correction goes at the next Solve or Clear)"""

    bl_idname = "ikd.constraint_remove"
    bl_label = "Remove IKD Constraint"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context: bpy.types.Context) -> set[str]:
        obj = shape_ops.mesh_or_none(context) or active_armature(context)
        settings = obj.ikd
        index = settings.active_constraint_index
        if not 0 <= index < len(settings.constraints):
            raise IKDError("No constraint selected")
        settings.constraints.remove(index)
        settings.active_constraint_index = max(0, min(index, len(settings.constraints) - 1))
        return {"FINISHED"}


class IKD_OT_apply_dynamics(_IKDOperator, bpy.types.Operator):
    """Copy the active bone's dynamics settings to every selected bone"""

    bl_idname = "ikd.apply_dynamics"
    bl_label = "Apply to Selected"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context: bpy.types.Context) -> set[str]:
        source = context.active_pose_bone
        if source is None:
            raise IKDError("Make a bone active first")
        count = 0
        for pb in context.selected_pose_bones or []:
            if pb != source:
                for name in ("dynamic", "frequency", "damping_ratio", "gravity_factor"):
                    setattr(pb.ikd, name, getattr(source.ikd, name))
                count += 1
        self.report({"INFO"}, f"Dynamics copied to {count} bone(s)")
        return {"FINISHED"}


classes = (
    IKD_OT_solve,
    IKD_OT_clear,
    IKD_OT_bake,
    IKD_OT_constraint_add,
    IKD_OT_constraint_remove,
    IKD_OT_apply_dynamics,
)
register, unregister = bpy.utils.register_classes_factory(classes)
