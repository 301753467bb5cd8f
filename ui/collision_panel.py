"""The sidebar's Collisions panel: the armature's collider collection and contact speed, the
active bone's capsule radius, and each collider's side, thickness and friction."""

from __future__ import annotations

import bpy

from ..operators.checks.context import armature_or_none
from .panels import _IKDPanel

# Colliders listed with their settings; the rest are counted.
_COLLIDERS_SHOWN = 8


class IKD_PT_collisions(_IKDPanel, bpy.types.Panel):
    bl_label = "Collisions"
    bl_parent_id = "IKD_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        obj = armature_or_none(context)
        layout = self.layout
        layout.prop(obj.ikd, "collision_collection")
        row = layout.row(align=True)
        row.prop(obj.ikd, "collision_speed")
        row.prop(obj.ikd, "collision_speed_from_keys", text="", icon="ACTION")
        layout.prop(obj.ikd, "show_colliders", toggle=True, icon="SHADING_WIRE")
        layout.operator("ikd.body_colliders")
        pb = context.active_pose_bone
        if pb is not None and pb.id_data == obj:
            row = layout.row()
            row.active = pb.ikd.dynamic
            row.prop(pb.ikd, "collision_radius", text=f"{pb.name} Radius")
        collection = obj.ikd.collision_collection
        if collection is None:
            return
        objects = list(collection.all_objects)
        box = layout.box()
        for collider in objects[:_COLLIDERS_SHOWN]:
            row = box.row(align=True)
            row.label(text=collider.name)
            row.prop(collider.ikd, "collision_kind", text="")
            row.prop(collider.ikd, "collision_thickness", text="")
            row.prop(collider.ikd, "collision_friction", text="")
        if len(objects) > _COLLIDERS_SHOWN:
            box.label(text=f"and {len(objects) - _COLLIDERS_SHOWN} more")


classes = (IKD_PT_collisions,)
register, unregister = bpy.utils.register_classes_factory(classes)
