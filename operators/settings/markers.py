"""Constraints that follow a timeline marker: when ``marker`` is set, ``frame`` is the
marker's frame, so dragging the marker moves the constraint in time."""

from __future__ import annotations

import bpy
from bpy.app.handlers import persistent

from ...ikd_addon.errors import IKDError
from .. import app_handlers


def follow_marker(item, scene: bpy.types.Scene) -> bool:
    """Set ``item.frame`` from its marker; False when it has none or the marker is gone."""
    if not item.marker or scene is None:
        return False
    marker = scene.timeline_markers.get(item.marker)
    if marker is None:
        return False
    if item.frame != float(marker.frame):
        item.frame = float(marker.frame)
    return True


def sync_markers(obj: bpy.types.Object, scene: bpy.types.Scene) -> None:
    """Every enabled constraint of ``obj`` takes its marker's frame; a constraint whose
    marker was deleted or renamed is refused (before anything is solved)."""
    for item in obj.ikd.constraints:
        if item.enabled and item.marker and not follow_marker(item, scene):
            raise IKDError(
                f"Constraint '{item.name or item.bone}': marker '{item.marker}' is"
                " not in the scene's timeline"
            )


@persistent
def on_depsgraph_update(scene: bpy.types.Scene, depsgraph=None) -> None:
    """Markers moved in the timeline: the constraints that follow them move too."""
    for obj in scene.objects:
        if obj.type == "ARMATURE":
            for item in obj.ikd.constraints:
                if item.marker:
                    follow_marker(item, scene)


_HANDLERS = (("depsgraph_update_post", on_depsgraph_update),)


def register() -> None:
    app_handlers.add(_HANDLERS)


def unregister() -> None:
    app_handlers.remove(_HANDLERS)
