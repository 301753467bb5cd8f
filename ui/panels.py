"""The IKD tab of the 3D viewport sidebar."""

from __future__ import annotations

import math

import bpy

from ..ikd_addon.errors import IKDError
from ..ikd_addon.wording import plural
from ..operators.checks.context import armature_or_none as _armature
from ..operators.checks.context import last_refusal
from ..operators.ops.history import history
from ..operators.preview import bones as bone_preview
from ..operators.reading.kd_setup import chain_windows
from .outcomes import constraint_outcome


def _wrapped(text: str, width: int) -> list[str]:
    """Lines of at most about ``width`` characters (a label does not wrap by itself)."""
    lines, line = [], ""
    for word in text.split():
        if line and len(line) + 1 + len(word) > width:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}" if line else word
    return [*lines, line] if line else lines


def list_editor(
    layout,
    list_type: str,
    list_id: str,
    settings,
    collection: str,
    index_prop: str,
    add_op: str,
    remove_op: str,
):
    """A list with its add and remove buttons beside it; the active item, or None."""
    row = layout.row()
    row.template_list(list_type, list_id, settings, collection, settings, index_prop, rows=3)
    col = row.column(align=True)
    col.operator(add_op, icon="ADD", text="")
    col.operator(remove_op, icon="REMOVE", text="")
    items = getattr(settings, collection)
    index = getattr(settings, index_prop)
    return items[index] if 0 <= index < len(items) else None


_BARS = "▁▂▃▄▅▆▇█"


def history_text(errors: list[float], scale: float, unit: str) -> str:
    """Error per iteration in one line: a bar per iteration on a log scale, first and last
    value ("█▅▂▁ 71 → 0.0003 mm")."""
    logs = [math.log10(max(e, 1e-15)) for e in errors]
    low, high = min(logs), max(logs)
    spread = max(high - low, 1e-9)
    bars = "".join(_BARS[round((v - low) / spread * (len(_BARS) - 1))] for v in logs)
    return f"{bars} {errors[0] * scale:.3g} → {errors[-1] * scale:.3g} {unit}"


class IKD_UL_constraints(bpy.types.UIList):
    """One row per constraint: enabled, name, kind, frame, last result."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        row = layout.row(align=True)
        row.prop(item, "enabled", text="")
        row.prop(item, "name", text="", emboss=False)
        row.label(text=item.kind.title())
        row.label(text=f"{item.frame:g}")
        result = constraint_outcome(data.id_data, item)
        row.label(text=result.status, icon=result.icon)


class _IKDPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "IKD"

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return _armature(context) is not None


class IKD_PT_main(_IKDPanel, bpy.types.Panel):
    bl_label = "Inverse Kinodynamics"

    def draw(self, context: bpy.types.Context) -> None:
        obj = _armature(context)
        settings = obj.ikd
        layout = self.layout
        row = layout.row(align=True)
        row.prop(settings, "live_preview", toggle=True, icon="PLAY")
        row.prop(settings, "show_overlay", toggle=True, icon="CURVE_PATH")
        why = bone_preview.PREVIEW.errors.get(obj.name) if settings.live_preview else None
        if why:  # the viewport shows the keyed motion: say so, and why
            outcome(layout, "Live preview stopped: the viewport shows the keys", why)
        row = layout.row(align=True)
        row.operator("ikd.solve", icon="CON_KINEMATIC")
        row.operator("ikd.clear", icon="X")
        layout.operator("ikd.bake", icon="ACTION")
        refused = last_refusal.get(obj.name)
        if refused:
            outcome(layout, f"{refused[0]}: refused, nothing changed", refused[1])


def outcome(layout, title: str, message: str) -> None:
    """A box with what happened and why, wrapped to the sidebar."""
    box = layout.box()
    box.label(text=title, icon="ERROR")
    col = box.column(align=True)
    for line in _wrapped(message, 40):
        col.label(text=line)


class IKD_PT_dynamics(_IKDPanel, bpy.types.Panel):
    bl_label = "Bone Dynamics"
    bl_parent_id = "IKD_PT_main"

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        pb = context.active_pose_bone
        if pb is None:
            layout.label(text="Select a bone in Pose Mode")
            return
        layout.label(text=pb.name, icon="BONE_DATA")
        layout.prop(pb.ikd, "dynamic")
        col = layout.column(align=True)
        col.active = pb.ikd.dynamic
        col.prop(pb.ikd, "frequency")
        col.prop(pb.ikd, "damping_ratio")
        col.prop(pb.ikd, "gravity_factor")
        col.prop(pb.ikd, "angle_limit")
        col.prop(pb.ikd, "drag")
        col.prop(pb.ikd, "wind_factor")
        layout.operator("ikd.apply_dynamics")


class IKD_PT_solver(_IKDPanel, bpy.types.Panel):
    bl_label = "Window and Solver"
    bl_parent_id = "IKD_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        obj = _armature(context)
        settings = obj.ikd
        col = self.layout.column()
        col.prop(settings, "auto_window")
        if settings.auto_window:
            col.prop(settings, "echo_tolerance")
        else:
            col.prop(settings, "window")
        for name in ("substep_hz", "tolerance", "max_iterations", "step_damping", "time_budget"):
            col.prop(settings, name)
        col.prop(settings, "use_force_fields")
        _draw_chains(col.box(), obj, context.scene)


# Chains listed in the sidebar before the rest are summed up in one line.
_CHAINS_SHOWN = 6


def _draw_chains(box: bpy.types.UILayout, obj: bpy.types.Object, scene: bpy.types.Scene) -> None:
    """Each dynamic chain's window and substep rate, as the simulation will run them."""
    try:
        chains = chain_windows(obj, scene)
    except IKDError as exc:
        box.label(text=str(exc), icon="ERROR")
        return
    if not chains:
        box.label(text="No dynamic bones")
        return
    for chain in chains[:_CHAINS_SHOWN]:
        box.label(
            text=f"{chain.top} ({chain.bones}): {chain.window_frames:.0f} frames,"
            f" {chain.substep_hz:.0f} Hz",
            icon="CON_SPLINEIK",
        )
    if len(chains) > _CHAINS_SHOWN:
        longest = max(c.window_frames for c in chains[_CHAINS_SHOWN:])
        box.label(text=f"{len(chains) - _CHAINS_SHOWN} more chains, up to {longest:.0f} frames")


class IKD_PT_constraints(_IKDPanel, bpy.types.Panel):
    bl_label = "Constraints"
    bl_parent_id = "IKD_PT_main"

    def draw(self, context: bpy.types.Context) -> None:
        settings = _armature(context).ikd
        layout = self.layout
        item = list_editor(
            layout,
            "IKD_UL_constraints",
            "",
            settings,
            "constraints",
            "active_constraint_index",
            "ikd.constraint_add",
            "ikd.constraint_remove",
        )
        if item is None:
            return
        col = layout.column()
        col.prop_search(item, "bone", _armature(context).pose, "bones")
        col.prop(item, "kind")
        row = col.row(align=True)
        row.active = not item.marker
        row.prop(item, "frame")
        row.operator(
            "ikd.constraint_jump", icon="TIME", text=""
        ).index = settings.active_constraint_index
        row = col.row(align=True)
        row.prop_search(item, "marker", context.scene, "timeline_markers", icon="MARKER")
        row.operator("ikd.constraint_marker", icon="MARKER_HLT", text="")
        if item.kind == "LOCATION":
            col.prop(item, "target")
            if item.target is None:
                col.prop(item, "use_target_location")
                if item.use_target_location:
                    col.prop(item, "target_location")
        elif item.kind == "VELOCITY":
            col.prop(item, "target_velocity")
        col.prop(item, "width")
        col.prop(item, "width_after")
        col.prop(item, "shape")
        col.prop(item, "chain_length")
        box = layout.box()
        result = constraint_outcome(_armature(context), item)
        box.label(text=f"Last result: {result.status}", icon=result.icon)
        if item.status != "NONE":
            unit = {"LOCATION": "mm", "POSE": "mrad", "VELOCITY": "mm/s"}.get(item.kind, "")
            steps = plural(item.iterations, "iteration")
            box.label(text=f"Error {item.error * 1e3:.4f} {unit}, {steps}")
            errors = history(item)
            if errors:
                box.label(text=history_text(errors, 1e3, unit), icon="GRAPH")
        if result.message:
            col = box.column(align=True)
            for line in _wrapped(result.message, 40):
                col.label(text=line)


classes = (IKD_UL_constraints, IKD_PT_main, IKD_PT_dynamics, IKD_PT_solver, IKD_PT_constraints)
register, unregister = bpy.utils.register_classes_factory(classes)
