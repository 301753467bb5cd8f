"""The checks every entry point shares: an active armature, an action, one that can be edited.

Operators, the sidebar and the batch command all come through here, so a refusal reads the same
wherever it happens.
"""

from __future__ import annotations

import logging

import bpy

from ...ikd_addon.errors import IKDError
from ...ikd_addon.solver.bells import check_widths

log = logging.getLogger(__name__)


# Object name -> (operator label, why it refused) of the last IKD operator run on it. Kept in
# the session only, outside the file and undo: a refused operator changes nothing there.
last_refusal: dict[str, tuple[str, str]] = {}


class RefusingOperator:
    """Runs ``run``; an ``IKDError`` becomes an error report and the operator is cancelled.
    Every IKD operator comes through here, so a refusal reads the same wherever it happens,
    and the sidebar shows the last one (:data:`last_refusal`)."""

    bl_idname: str
    bl_label: str

    def execute(self, context: bpy.types.Context) -> set[str]:
        obj = context.active_object
        name = obj.name if obj is not None else ""
        try:
            result = self.run(context)
        except IKDError as exc:
            log.info("%s refused: %s", self.bl_idname, exc)
            self.report({"ERROR"}, str(exc))
            last_refusal[name] = (getattr(self, "bl_label", self.bl_idname), str(exc))
            return {"CANCELLED"}
        last_refusal.pop(name, None)
        return result

    def run(self, context: bpy.types.Context) -> set[str]:
        raise NotImplementedError


def armature_or_none(context: bpy.types.Context) -> bpy.types.Object | None:
    """The active object if it is an armature (for ``poll`` and the sidebar)."""
    obj = context.active_object
    return obj if obj is not None and obj.type == "ARMATURE" else None


def ikd_object_or_none(context: bpy.types.Context) -> bpy.types.Object | None:
    """The active object if IKD works on it: an armature, or a mesh (its shape keys)."""
    obj = context.active_object
    return obj if obj is not None and obj.type in ("ARMATURE", "MESH") else None


def active_armature(context: bpy.types.Context) -> bpy.types.Object:
    obj = armature_or_none(context)
    if obj is None:
        raise IKDError("Select an armature (the active object is not one)")
    return obj


def animated_action(obj: bpy.types.Object) -> bpy.types.Action:
    anim = obj.animation_data
    if anim is None or anim.action is None:
        raise IKDError(f"'{obj.name}' has no action to work on")
    return anim.action


def action_editable(action: bpy.types.Action) -> bool:
    """False for linked (library) actions that cannot be written."""
    return action.library is None and not getattr(action, "override_library", None)


def require_editable(action: bpy.types.Action) -> bpy.types.Action:
    """``action``, refused if it is linked from a library (IKD would have to write into it)."""
    if not action_editable(action):
        raise IKDError(f"Action '{action.name}' is linked from a library and cannot be edited")
    return action


def check_constraint_timing(item, label: str, start: float, end: float) -> None:
    """A constraint's bell must have a width and its frame must lie within the action's
    frames ``start`` to ``end`` (bone and shape-key constraints alike)."""
    check_widths(item.width, item.width_after, f"Constraint '{label}'")
    if not (start - 1e-6 <= item.frame <= end + 1e-6):
        raise IKDError(
            f"Constraint '{label}': frame {item.frame:g} is outside the action"
            f" ({start:g} to {end:g})"
        )
