"""The IKD operators: thin wrappers that check the context, call the active object's side
(``sides.side_of``: the armature or the mesh), and report.

Every refusal is an ``IKDError`` (the core's and the Blender side's alike); ``_IKDOperator``
(through ``checks.RefusingOperator``) turns it into ``self.report`` and ``{'CANCELLED'}`` in one
place."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, StringProperty

from ...ikd_addon.errors import IKDError
from ...ikd_addon.wording import plural
from ..checks.context import RefusingOperator, ikd_object_or_none
from ..writing.bake_targets import BakeOptions
from .sides import side_of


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
        outcome = side_of(context).solve(context)
        level = "INFO" if outcome.status == "CONVERGED" else "WARNING"
        self.report({level}, outcome.summary())
        return {"FINISHED"}


class IKD_OT_clear(_IKDOperator, bpy.types.Operator):
    """Remove every IKD correction: the action's keys are exactly the animator's again"""

    bl_idname = "ikd.clear"
    bl_label = "Clear IKD"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context: bpy.types.Context) -> set[str]:
        count = side_of(context).clear(context)
        self.report({"INFO"}, f"IKD corrections removed from {plural(count, 'channel')}")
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
        self.report({"INFO"}, side_of(context).bake(context, self, self.action_name, self.assign))
        return {"FINISHED"}


class IKD_OT_constraint_add(_IKDOperator, bpy.types.Operator):
    """Add a target for the active bone at the current frame (a selected Empty is the target)"""

    bl_idname = "ikd.constraint_add"
    bl_label = "Add IKD Constraint"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context: bpy.types.Context) -> set[str]:
        side_of(context).constraint_add(context)
        return {"FINISHED"}


class IKD_OT_constraint_remove(_IKDOperator, bpy.types.Operator):
    """Remove the active IKD constraint (its correction goes at the next Solve or Clear)"""

    bl_idname = "ikd.constraint_remove"
    bl_label = "Remove IKD Constraint"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context: bpy.types.Context) -> set[str]:
        settings = side_of(context).obj.ikd
        index = settings.active_constraint_index
        if not 0 <= index < len(settings.constraints):
            raise IKDError("No constraint selected")
        settings.constraints.remove(index)
        settings.active_constraint_index = max(0, min(index, len(settings.constraints) - 1))
        return {"FINISHED"}


# The dynamics settings "Apply to Selected" copies.
BONE_DYNAMICS = (
    "dynamic",
    "frequency",
    "damping_ratio",
    "gravity_factor",
    "angle_limit",
    "drag",
    "wind_factor",
    "collision_radius",
)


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
                for name in BONE_DYNAMICS:
                    setattr(pb.ikd, name, getattr(source.ikd, name))
                count += 1
        self.report({"INFO"}, f"Dynamics copied to {plural(count, 'bone')}")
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
