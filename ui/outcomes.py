"""What the sidebar and the viewport say happened, as data (the panels and the overlay draw
it; tests read it without drawing): each constraint's last outcome and its message, a refused
solve included, and the line the viewport shows while the preview is stopped by an error."""

from __future__ import annotations

from dataclasses import dataclass

import bpy

from ..operators.checks.context import last_refusal
from ..operators.ops.ikd_ops import IKD_OT_solve
from ..operators.preview import bones as bone_preview

ICONS = {"CONVERGED": "CHECKMARK", "UNREACHABLE": "ERROR", "FAILED": "CANCEL", "REFUSED": "ERROR"}


@dataclass(frozen=True)
class Outcome:
    """One constraint's last outcome: a status name people read, why, and its icon."""

    status: str
    message: str
    icon: str


def constraint_outcome(obj: bpy.types.Object, item) -> Outcome:
    """The last outcome of constraint ``item`` of ``obj``: a refused solve (the latest word
    on every constraint of the armature, nothing changed), else the stored status and the
    solve's message (or what the status means)."""
    refused = last_refusal.get(obj.name)
    if refused is not None and refused[0] == IKD_OT_solve.bl_label:
        return Outcome("Refused", f"{refused[1]} (nothing changed)", ICONS["REFUSED"])
    enum = item.bl_rna.properties["status"].enum_items[item.status]
    return Outcome(enum.name, item.message or enum.description, ICONS.get(item.status, "DOT"))


def stopped_preview(obj: bpy.types.Object | None) -> str | None:
    """The viewport's line while the live preview of ``obj`` is stopped by an error (it
    shows the keyed motion then); None while it runs or is off."""
    if obj is None or obj.type != "ARMATURE" or not obj.ikd.live_preview:
        return None
    why = bone_preview.PREVIEW.errors.get(obj.name)
    if not why:
        return None
    return f"IKD live preview of {obj.name} stopped, showing the keys: {why}"
