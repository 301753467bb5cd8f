"""Body colliders in one click: the active armature's deform bones become capsules fitted to
the skin they move, and the armature collides with itself (its dynamic chains with its body)."""

from __future__ import annotations

import bpy

from ...ikd_addon.errors import IKDError
from ...ikd_addon.wording import plural
from ..checks.context import RefusingOperator, active_armature, armature_or_none
from ..reading.colliders import body_radii


class IKD_OT_body_colliders(RefusingOperator, bpy.types.Operator):
    """Fit the deform bones' envelopes to the skin and let the dynamic bones collide with them"""

    bl_description = (
        "Fit each deform bone's envelope radii to the skin it moves and let the armature's"
        " dynamic bones collide with its body: the armature joins its collision collection"
        " (made if there is none), and its dynamic bones without a Collision Radius get 2 cm"
    )

    bl_idname = "ikd.body_colliders"
    bl_label = "Body Colliders"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return armature_or_none(context) is not None

    def run(self, context: bpy.types.Context) -> set[str]:
        obj = active_armature(context)
        radii = body_radii(obj)  # read everything first: nothing below can refuse
        if not radii:
            raise IKDError(
                f"No mesh skinned to '{obj.name}' (an Armature modifier and vertex groups of"
                " its deform bones) gives the body's shape; nothing was changed"
            )
        collection = obj.ikd.collision_collection
        if collection is None:
            collection = bpy.data.collections.new(f"{obj.name} Colliders")
            context.scene.collection.children.link(collection)
            obj.ikd.collision_collection = collection
        if obj.name not in collection.objects:
            collection.objects.link(obj)
        for name, (head, tail) in radii.items():
            bone = obj.data.bones[name]
            bone.head_radius, bone.tail_radius = head, tail
        for pb in obj.pose.bones:
            if pb.ikd.dynamic and pb.ikd.collision_radius == 0.0:
                pb.ikd.collision_radius = 0.02
        self.report({"INFO"}, f"{plural(len(radii), 'body capsule')} in '{collection.name}'")
        return {"FINISHED"}


classes = (IKD_OT_body_colliders,)
register, unregister = bpy.utils.register_classes_factory(classes)
