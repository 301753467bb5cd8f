"""The bookkeeping of an in-place bake: which channels and bones it baked, where those bones
stood at rest (so a renamed bone is found again), the static value of every channel it created
(what the bone holds where no key sets it), and the action as it was before
(``<action>.IKD_before_bake``, fake user, ``Action.ikd.before_bake``).

The baked bones stop being dynamic, so the preview, a render or another bake do not add the
dynamics a second time. Clear, or the next in-place bake, puts the channels back from the kept
copy, the static poses back, and makes the bones dynamic again.
"""

from __future__ import annotations

import json

import bpy

from ...ikd_addon.errors import IKDError
from ..curves import channels
from ..curves.fcurve_io import read_keys, write_keys
from .keys import find_by_rest, rest_of
from .transaction import Transaction, atomic

BEFORE_BAKE_SUFFIX = ".IKD_before_bake"


def _record(action: bpy.types.Action) -> dict:
    return json.loads(action.ikd.baked or "{}")


def has_bake(action: bpy.types.Action) -> bool:
    """True while ``action`` holds an in-place bake."""
    return bool(_record(action))


def record(
    obj: bpy.types.Object,
    action: bpy.types.Action,
    bones: list[str],
    written: list[tuple[str, int, bool]],
    frames: tuple[int, int],
    static: list[tuple[str, int, float]],
) -> None:
    action.ikd.baked = json.dumps(
        {
            "bones": bones,
            "channels": written,
            "frames": list(frames),
            "rest": {bone: rest_of(obj, bone) for bone in bones},
            "static": static,
        }
    )


def _escape(name: str) -> str:
    return bpy.utils.escape_identifier(name)


def _renames(obj: bpy.types.Object, rec: dict) -> dict[str, str]:
    """Baked bones renamed since the bake (old name -> new), found by their rest position;
    one that is gone is refused before anything changes."""
    out = {}
    for bone in rec["bones"]:
        if bone in obj.data.bones:
            continue
        new = find_by_rest(obj, rec.get("rest", {}).get(bone, []))
        if new is None:
            raise IKDError(
                f"Bone '{bone}', which an in-place bake wrote, is no longer in '{obj.name}' and"
                " no bone stands where it stood: rename it back (or undo) so its keys can be"
                " given back"
            )
        out[bone] = new
    return out


def _renamed(path: str, renames: dict[str, str]) -> str:
    for old, new in renames.items():
        path = path.replace(f'["{_escape(old)}"]', f'["{_escape(new)}"]')
    return path


def baked_bone_names(obj: bpy.types.Object, action: bpy.types.Action) -> list[str]:
    """The bones the action's in-place bake wrote, by their names now."""
    rec = _record(action)
    if not rec:
        return []
    renames = _renames(obj, rec)
    return [renames.get(b, b) for b in rec["bones"]]


def put_back(obj: bpy.types.Object, action: bpy.types.Action, txn: Transaction) -> int:
    """The channels of an in-place bake put back from the kept copy, its bones dynamic again
    and their static poses back; the curves the bake created are held by ``txn`` (removed by
    the transaction's release). Returns the channels restored."""
    rec = _record(action)
    if not rec:
        return 0
    renames = _renames(obj, rec)
    txn.keep_action(action)
    txn.keep_curves(action, obj)
    txn.keep_pose(obj)
    kept = action.ikd.before_bake
    curves = channels.fcurve_collection(action, obj, create=True)
    for old_path, index, created in rec["channels"]:
        path = _renamed(old_path, renames)
        fcurve = curves.find(path, index=index)
        source = None
        if kept is not None:
            source = channels.find_fcurve(kept, obj, path, index) or channels.find_fcurve(
                kept, obj, old_path, index
            )
        if created:
            txn.hold(action, obj, path, index)
        elif source is not None:
            fcurve = fcurve or channels.new_fcurve(curves, path, index, path.split('"')[1])
            write_keys(fcurve, read_keys(source))
    for old_path, index, value in rec.get("static", []):
        _set_static(obj, _renamed(old_path, renames), index, value)
    for name in rec["bones"]:
        name = renames.get(name, name)
        if name in obj.pose.bones:
            obj.pose.bones[name].ikd.dynamic = True
    action.ikd.baked = ""
    return len(rec["channels"])


def _set_static(obj: bpy.types.Object, path: str, index: int, value: float) -> None:
    """A channel's static value back (where the preview keeps it aside, there too)."""
    bone, prop = path.split('"')[1], path.rsplit(".", 1)[-1]
    pb = obj.pose.bones.get(bone)
    if pb is None or prop != channels.rotation_channels(pb)[0].prop:
        return
    values = list(getattr(pb, prop))
    values[index] = value
    setattr(pb, prop, tuple(values))
    if pb.ikd.static_kept:
        static = list(pb.ikd.static_rotation)
        static[index] = value
        pb.ikd.static_rotation = static


def unbake(obj: bpy.types.Object, action: bpy.types.Action, txn: Transaction | None = None) -> int:
    """Put back the channels of an in-place bake, make its bones dynamic again and drop the
    kept copy: all of it, or (on any failure) nothing. Returns the channels restored."""
    if not has_bake(action):
        return 0
    with atomic(txn) as txn:
        count = put_back(obj, action, txn)
        kept = action.ikd.before_bake
        action.ikd.before_bake = None
        if kept is not None:
            txn.discard(kept)
    return count


def keep_copy(action: bpy.types.Action) -> bpy.types.Action:
    kept = action.copy()
    kept.name = action.name + BEFORE_BAKE_SUFFIX
    kept.use_fake_user = True
    for name, value in (("original", None), ("before_bake", None), ("bake_source", None)):
        setattr(kept.ikd, name, value)
    kept.ikd.written = "[]"
    kept.ikd.baked = ""
    return kept
