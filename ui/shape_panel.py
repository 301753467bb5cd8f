"""The IKD sidebar for the active mesh: its dynamic shape keys and SHAPE constraints."""

from __future__ import annotations

import bpy

from ..ikd_addon.wording import plural
from ..operators.ops.shape_ops import mesh_or_none
from .panels import _wrapped, list_editor


class IKD_UL_shape_keys(bpy.types.UIList):
    """One row per dynamic shape key: dynamic, name, frequency."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        row = layout.row(align=True)
        row.prop(item, "dynamic", text="")
        row.label(text=item.name, icon="SHAPEKEY_DATA")
        row.label(text=f"{item.frequency:.3g} Hz")


class _ShapePanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "IKD"

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        obj = mesh_or_none(context)
        return obj is not None and obj.data.shape_keys is not None


class IKD_PT_shape_main(_ShapePanel, bpy.types.Panel):
    bl_label = "Inverse Kinodynamics: Shape Keys"

    def draw(self, context: bpy.types.Context) -> None:
        settings = mesh_or_none(context).ikd
        layout = self.layout
        layout.prop(settings, "live_preview", toggle=True, icon="PLAY")
        row = layout.row(align=True)
        row.operator("ikd.solve", icon="CON_KINEMATIC")
        row.operator("ikd.clear", icon="X")
        layout.operator("ikd.bake", icon="ACTION")


class IKD_PT_shape_keys(_ShapePanel, bpy.types.Panel):
    bl_label = "Dynamic Shape Keys"
    bl_parent_id = "IKD_PT_shape_main"

    def draw(self, context: bpy.types.Context) -> None:
        obj = mesh_or_none(context)
        settings = obj.ikd
        layout = self.layout
        item = list_editor(
            layout,
            "IKD_UL_shape_keys",
            "",
            settings,
            "shape_keys",
            "active_shape_key_index",
            "ikd.shape_key_add",
            "ikd.shape_key_remove",
        )
        if item is None:
            layout.label(text="Make a shape key active, then +")
            return
        col = layout.column()
        col.prop_search(item, "name", obj.data.shape_keys, "key_blocks")
        col.prop(item, "dynamic")
        sub = col.column(align=True)
        sub.active = item.dynamic
        sub.prop(item, "frequency")
        sub.prop(item, "damping_ratio")
        box = col.box()
        box.label(text="Inertia (jiggle from a moving bone)")
        box.prop(item, "inertia_object")
        if item.inertia_object is not None and item.inertia_object.type == "ARMATURE":
            box.prop_search(item, "inertia_bone", item.inertia_object.data, "bones")
        box.prop(item, "inertia_gain")


class IKD_PT_shape_solver(_ShapePanel, bpy.types.Panel):
    bl_label = "Window and Solver"
    bl_parent_id = "IKD_PT_shape_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        settings = mesh_or_none(context).ikd
        col = self.layout.column()
        col.prop(settings, "auto_window")
        col.prop(settings, "echo_tolerance" if settings.auto_window else "window")
        for name in ("substep_hz", "tolerance"):
            col.prop(settings, name)


class IKD_PT_shape_constraints(_ShapePanel, bpy.types.Panel):
    bl_label = "Shape Key Constraints"
    bl_parent_id = "IKD_PT_shape_main"

    def draw(self, context: bpy.types.Context) -> None:
        obj = mesh_or_none(context)
        settings = obj.ikd
        layout = self.layout
        item = list_editor(
            layout,
            "IKD_UL_constraints",
            "shapes",
            settings,
            "constraints",
            "active_constraint_index",
            "ikd.constraint_add",
            "ikd.constraint_remove",
        )
        if item is None:
            return
        col = layout.column()
        col.prop_search(item, "shape_key", obj.data.shape_keys, "key_blocks")
        col.prop(item, "frame")
        col.prop(item, "use_target_value")
        if item.use_target_value:
            col.prop(item, "target_value")
        col.prop(item, "width")
        col.prop(item, "width_after")
        col.prop(item, "shape")
        box = layout.box()
        box.label(text=f"Last result: {item.status.title()}")
        if item.status != "NONE":
            box.label(text=f"Error {item.error:.2e}, {plural(item.iterations, 'iteration')}")
        if item.message:
            lines = box.column(align=True)
            for line in _wrapped(item.message, 40):
                lines.label(text=line)


classes = (
    IKD_UL_shape_keys,
    IKD_PT_shape_main,
    IKD_PT_shape_keys,
    IKD_PT_shape_solver,
    IKD_PT_shape_constraints,
)
register, unregister = bpy.utils.register_classes_factory(classes)
