"""The mesh side of the IKD operators: what ``ikd.solve``, ``ikd.clear``, ``ikd.bake`` and
``ikd.constraint_add`` do with a mesh active, and the operators that list dynamic shape keys."""

from __future__ import annotations

import bpy

from ...ikd_addon.errors import IKDError
from ..checks.context import RefusingOperator
from ..preview import shapes as shape_preview
from ..sides.mesh import bake_mesh, clear_mesh, solve_mesh
from ..sides.outcome import SolveOutcome


def mesh_or_none(context: bpy.types.Context) -> bpy.types.Object | None:
    """The active object if it is a mesh (IKD works on its shape keys)."""
    obj = context.active_object
    return obj if obj is not None and obj.type == "MESH" else None


def active_mesh(context: bpy.types.Context) -> bpy.types.Object:
    obj = mesh_or_none(context)
    if obj is None:
        raise IKDError("Select a mesh (the active object is not one)")
    if obj.mode == "EDIT":
        raise IKDError(
            f"'{obj.name}' is in Edit Mode: leave Edit Mode first (shape key values"
            " are not played there)"
        )
    return obj


def solve(context: bpy.types.Context) -> SolveOutcome:
    outcome = solve_mesh(active_mesh(context), context)
    shape_preview.invalidate()
    return outcome


def clear(context: bpy.types.Context) -> int:
    count = clear_mesh(active_mesh(context))
    shape_preview.invalidate()
    return count


def bake(context: bpy.types.Context, name: str, assign: bool) -> bpy.types.Action:
    return bake_mesh(active_mesh(context), context.scene, name, assign)


def _active_shape_key(obj: bpy.types.Object) -> bpy.types.ShapeKey:
    key = obj.data.shape_keys
    block = obj.active_shape_key
    if key is None or block is None or block == key.reference_key:
        raise IKDError("Make a shape key (not the basis) active first")
    return block


def constraint_add(context: bpy.types.Context) -> None:
    """A SHAPE constraint on the active shape key at the current frame."""
    obj = active_mesh(context)
    block = _active_shape_key(obj)
    frame = context.scene.frame_current
    item = obj.ikd.constraints.add()
    item.kind = "SHAPE"
    item.shape_key = block.name
    item.frame = frame
    item.name = f"{block.name} @ {frame}"
    obj.ikd.active_constraint_index = len(obj.ikd.constraints) - 1


class _MeshOperator(RefusingOperator):
    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return mesh_or_none(context) is not None


class IKD_OT_shape_key_add(_MeshOperator, bpy.types.Operator):
    """Make the active shape key dynamic: it lags its keys and settles"""

    bl_idname = "ikd.shape_key_add"
    bl_label = "Add Dynamic Shape Key"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context: bpy.types.Context) -> set[str]:
        obj = active_mesh(context)
        block = _active_shape_key(obj)
        settings = obj.ikd
        for k, item in enumerate(settings.shape_keys):
            if item.name == block.name:
                settings.active_shape_key_index = k
                raise IKDError(f"'{block.name}' is already a dynamic shape key")
        item = settings.shape_keys.add()
        item.name = block.name
        settings.active_shape_key_index = len(settings.shape_keys) - 1
        shape_preview.invalidate(obj.name)
        return {"FINISHED"}


class IKD_OT_shape_key_remove(_MeshOperator, bpy.types.Operator):
    """Stop the active dynamic shape key's dynamics (its keys are left as they are)"""

    bl_idname = "ikd.shape_key_remove"
    bl_label = "Remove Dynamic Shape Key"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context: bpy.types.Context) -> set[str]:
        obj = active_mesh(context)
        settings = obj.ikd
        index = settings.active_shape_key_index
        if not 0 <= index < len(settings.shape_keys):
            raise IKDError("No dynamic shape key selected")
        shape_preview.restore_static(obj)
        settings.shape_keys.remove(index)
        settings.active_shape_key_index = max(0, min(index, len(settings.shape_keys) - 1))
        shape_preview.invalidate(obj.name)
        return {"FINISHED"}


classes = (IKD_OT_shape_key_add, IKD_OT_shape_key_remove)
register, unregister = bpy.utils.register_classes_factory(classes)
