"""Writing IKD corrections into an action, and putting the animator's keys back.

The first solve keeps a copy of the untouched action (fake user, ``Action.ikd.original``);
every solve starts from it, so re-solving replaces the previous correction and ``ikd.clear``
restores the animator's keys bit for bit. Corrections are written as keys inside each bell's
support only: outside it the curves are the original ones, and the animator's own keys are
never moved or deleted.

The ledger (``Action.ikd.written``, JSON) says, per channel IKD wrote: the action slot (one
action can animate several armatures), the data path, whether IKD created the curve, a digest
of the keys as written, and the bone's rest head and tail. So the bookkeeping follows the data:

- a bone renamed after a solve is found again by its rest position, and the ledger and the kept
  original follow the new name;
- a written channel whose keys no longer match their digest was edited by the animator: the
  edit wins, the edited curve becomes that channel's original (``Ledger.edited`` names them);
- a channel the animator deleted stays deleted;
- Clear on one armature touches only its own slot's channels.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field

import bpy
import numpy as np

from ...ikd_addon.errors import IKDError
from ...ikd_addon.fcurves import FCurveKeys
from ...ikd_addon.motion.action_trajectory import ChannelCurve
from ..checks.context import require_editable
from ..curves import channels
from ..curves.fcurve_io import read_keys, write_keys
from ..reading.scene_data import ActionTrajectory, live_curve, read_trajectory
from .transaction import Transaction, atomic

ORIGINAL_SUFFIX = ".IKD_original"
_REST_MATCH = 1e-6


def slot_id(obj: bpy.types.Object) -> str:
    """The identifier of the slot ``obj`` plays ("" where actions have no slots)."""
    anim = obj.animation_data
    slot = getattr(anim, "action_slot", None) if anim is not None else None
    return slot.identifier if slot is not None else ""


def digest(fcurve) -> str:
    """A fingerprint of a curve's keys exactly as stored (any edit changes it)."""
    keys = read_keys(fcurve)
    h = hashlib.sha1(fcurve.extrapolation.encode())
    for name in (
        "co",
        "handle_left",
        "handle_right",
        "interpolation",
        "easing",
        "handle_left_type",
        "handle_right_type",
        "back",
        "amplitude",
        "period",
    ):
        h.update(getattr(keys, name).astype(np.float32).tobytes())
    return h.hexdigest()


def _bones(owner) -> bpy.types.ArmatureBones | None:
    """The bones of an armature object; None for other owners of curves (a mesh's shape
    keys, whose channels name key blocks, not bones)."""
    data = getattr(owner, "data", None)
    return data.bones if isinstance(data, bpy.types.Armature) else None


def rest_of(obj: bpy.types.Object, bone: str) -> list[float]:
    bones = _bones(obj)
    b = bones.get(bone) if bones is not None else None
    return [*b.head_local, *b.tail_local] if b is not None else []


def _bone_of(path: str) -> str:
    return path.split('"')[1] if '"' in path else ""


@dataclass
class Entry:
    """One channel IKD wrote."""

    slot: str
    path: str
    index: int
    created: bool
    digest: str = ""
    rest: list[float] = field(default_factory=list)

    def to_json(self) -> list:
        return [self.slot, self.path, self.index, self.created, self.digest, self.rest]

    @classmethod
    def from_json(cls, item: list) -> Entry:
        if len(item) == 3:  # files written before slots were kept: the action's only slot
            return cls("", item[0], int(item[1]), bool(item[2]))
        return cls(item[0], item[1], int(item[2]), bool(item[3]), item[4], list(item[5]))


def _entries(action: bpy.types.Action) -> list[Entry]:
    return [Entry.from_json(x) for x in json.loads(action.ikd.written or "[]")]


def _save(action: bpy.types.Action, entries: list[Entry]) -> None:
    action.ikd.written = json.dumps([e.to_json() for e in entries])


@dataclass
class Ledger:
    """The channels IKD wrote for one armature, as the data stands now (read only: nothing
    changes until :meth:`commit`)."""

    mine: list[Entry]  # still as IKD wrote them (paths follow renames)
    edited: list[Entry]  # the animator edited them since: the edit wins
    deleted: list[Entry]  # the animator deleted them
    others: list[Entry]  # other slots' channels
    renames: dict[str, str]  # old bone name -> new

    @property
    def edited_labels(self) -> list[str]:
        return [f"{_bone_of(e.path)} {e.path.rsplit('.', 1)[-1]}[{e.index}]" for e in self.edited]

    def commit(self, action: bpy.types.Action, obj: bpy.types.Object) -> None:
        """Renames and edits into the kept original and the ledger."""
        original = action.ikd.original
        if original is not None and (self.renames or self.edited or self.deleted):
            curves = channels.fcurve_collection(original, obj, create=True)
            for entry in self.mine + self.edited + self.deleted:
                for old, new in self.renames.items():
                    old_path = entry.path.replace(f'["{_escape(new)}"]', f'["{_escape(old)}"]')
                    fc = curves.find(old_path, index=entry.index)
                    if (
                        old_path != entry.path
                        and fc is not None
                        and curves.find(entry.path, index=entry.index) is None
                    ):
                        fc.data_path = entry.path
            here = channels.fcurve_collection(action, obj)
            for entry in self.edited + self.deleted:
                _copy_curve(here, curves, entry.path, entry.index)
        _save(action, self.others + self.mine)


def _escape(name: str) -> str:
    return bpy.utils.escape_identifier(name)


def _copy_curve(source, target, path: str, index: int) -> None:
    """``target``'s curve for the channel made exactly ``source``'s (or removed)."""
    src = source.find(path, index=index) if source is not None else None
    dst = target.find(path, index=index)
    if src is None:
        if dst is not None:
            target.remove(dst)
        return
    if dst is None:
        dst = channels.new_fcurve(target, path, index, _bone_of(path))
    write_keys(dst, read_keys(src))


def ledger(action: bpy.types.Action, obj: bpy.types.Object) -> Ledger:
    """Where the channels IKD wrote for ``obj`` are now, and which the animator changed.

    A bone that is gone is looked for by its rest head and tail; if none matches, the
    operation is refused (nothing changes) rather than losing track of a correction."""
    slot = slot_id(obj)
    curves = channels.fcurve_collection(action, obj)
    mine, edited, deleted, others = [], [], [], []
    renames: dict[str, str] = {}
    bones = _bones(obj)
    for entry in _entries(action):
        if entry.slot not in ("", slot):
            others.append(entry)
            continue
        bone = _bone_of(entry.path)
        if bones is not None and bone and bone not in bones:
            new = renames.get(bone) or find_by_rest(obj, entry.rest)
            if new is None:
                raise IKDError(
                    f"Bone '{bone}', whose keys IKD corrected, is no longer in '{obj.name}' and"
                    " no bone stands where it stood: rename it back (or undo) so its keys can"
                    " be given back"
                )
            renames[bone] = new
            entry.path = entry.path.replace(f'["{_escape(bone)}"]', f'["{_escape(new)}"]')
        fc = curves.find(entry.path, index=entry.index) if curves is not None else None
        if fc is None:
            deleted.append(entry)
        elif entry.digest and digest(fc) != entry.digest:
            edited.append(entry)
        else:
            mine.append(entry)
    return Ledger(mine, edited, deleted, others, renames)


def find_by_rest(obj: bpy.types.Object, rest: list[float]) -> str | None:
    if len(rest) != 6:
        return None
    hits = [
        b.name
        for b in obj.data.bones
        if max(abs(a - b) for a, b in zip([*b.head_local, *b.tail_local], rest, strict=True))
        < _REST_MATCH
    ]
    return hits[0] if len(hits) == 1 else None


def written_channels(
    action: bpy.types.Action, obj: bpy.types.Object | None = None
) -> list[tuple[str, int, bool]]:
    """(path, index, created) of the channels IKD wrote for ``obj`` (all slots if None)."""
    slot = slot_id(obj) if obj is not None else None
    return [
        (e.path, e.index, e.created)
        for e in _entries(action)
        if slot is None or e.slot in ("", slot)
    ]


def check_not_shared(action: bpy.types.Action, obj: bpy.types.Object) -> None:
    """Two armatures playing one slot would share one set of corrections: refused."""
    slot = slot_id(obj)
    for other in bpy.data.objects:
        anim = other.animation_data
        if other is obj or anim is None or anim.action != action:
            continue
        if slot_id(other) == slot:
            raise IKDError(
                f"'{other.name}' plays the same action{' slot' if slot else ''} as"
                f" '{obj.name}' ('{action.name}'): a correction for one would move the other;"
                " give each armature its own action or slot first"
            )


def animator_trajectory(
    obj: bpy.types.Object,
    action: bpy.types.Action,
    bones: set[str] | None = None,
    span: tuple[float, float] | None = None,
    book: Ledger | None = None,
) -> ActionTrajectory:
    """The animator's motion: the action as it is now, with IKD's channels as they were.

    Edits made after a solve count, on channels IKD wrote too (the edit wins); the other
    channels IKD wrote come from the kept original (a channel IKD created held the constant
    its boundary keys carry). ``bones`` and ``span`` limit what is read and sampled (see
    ``read_trajectory``); Blender evaluates every curve, and the keys of only the channels a
    correction writes are read.
    """
    trajectory = read_trajectory(obj, action, use_blender=True, bones=bones, span=span)
    original = action.ikd.original
    if original is None:
        return trajectory
    book = book or ledger(action, obj)
    by_path = {
        (c.channel.data_path, c.channel.index): c
        for bone in trajectory.bones
        for c in bone.rotation
    }
    replaced: dict[tuple[str, int], FCurveKeys | ChannelCurve] = {}
    for entry in book.mine:
        path, index = entry.path, entry.index
        old_path = path
        for old, new in book.renames.items():
            old_path = old_path.replace(f'["{_escape(new)}"]', f'["{_escape(old)}"]')
        source = None
        if not entry.created:
            source = channels.find_fcurve(original, obj, path, index) or channels.find_fcurve(
                original, obj, old_path, index
            )
        here = by_path.get((path, index))
        if source is not None and here is not None:
            kept = live_curve(source, here.channel, 0.0, span)
            kept.has_modifiers = here.has_modifiers  # a loop's Cycles modifier is no obstacle
            replaced[(path, index)] = kept
            continue
        current = channels.find_fcurve(action, obj, path, index)
        points = current.keyframe_points if current is not None else []
        replaced[(path, index)] = FCurveKeys.empty(points[0].co[1] if len(points) else 0.0)
    return trajectory.with_keys(replaced)


def ensure_original(action: bpy.types.Action) -> bpy.types.Action:
    """The untouched copy of ``action``, made on the first solve."""
    original = action.ikd.original
    if original is None:
        original = action.copy()
        original.name = action.name + ORIGINAL_SUFFIX
        original.use_fake_user = True
        original.ikd.original = None
        original.ikd.written = "[]"
        action.ikd.original = original
    return original


def restore(
    action: bpy.types.Action,
    obj: bpy.types.Object,
    book: Ledger | None = None,
    spare: set[tuple[str, int]] | frozenset = frozenset(),
) -> tuple[int, list[tuple[str, int]]]:
    """Put the animator's keys back on every channel IKD wrote for ``obj`` (edited channels
    keep the edit). The curves IKD created are not removed here but returned, except those in
    ``spare`` (about to be written again): a caller removes them after its last write, so a
    rollback finds every curve still there. Returns the channels restored and those to
    remove."""
    original = action.ikd.original
    if original is None:
        return 0, []
    book = book or ledger(action, obj)
    book.commit(action, obj)
    curves = channels.fcurve_collection(action, obj)
    count = 0
    removed = []
    for entry in book.mine:
        fcurve = curves.find(entry.path, index=entry.index) if curves is not None else None
        if fcurve is None:
            continue
        source = channels.find_fcurve(original, obj, entry.path, entry.index)
        if entry.created or source is None:
            if (entry.path, entry.index) not in spare:
                removed.append((entry.path, entry.index))
        else:
            write_keys(fcurve, read_keys(source))
        count += 1
    _save(action, book.others)
    _tag(action)
    return count, removed


def remove_curves(
    txn: Transaction, action: bpy.types.Action, owner: bpy.types.ID, removed: list
) -> None:
    """The curves of ``removed`` out of play, removed when ``txn`` is released."""
    for path, index in removed:
        txn.hold(action, owner, path, index)


def keep(txn: Transaction, action: bpy.types.Action, obj: bpy.types.ID, wanted=None) -> None:
    """What a correction or Clear of ``obj`` can touch, into ``txn``: the channels IKD wrote
    and ``wanted`` (all of the slot when None), here and in the kept original."""
    channels_now = None
    if wanted is not None:
        channels_now = list(
            dict.fromkeys([*wanted, *((p, i) for p, i, _ in written_channels(action, obj))])
        )
    txn.keep_action(action)
    txn.keep_curves(action, obj, channels_now)
    original = action.ikd.original
    if original is not None:
        # A rename moves the original's curves to new paths: keep all of them then.
        renamed = any(
            _bone_of(p) and _bones(obj) is not None and _bone_of(p) not in _bones(obj)
            for p, _, _ in written_channels(action, obj)
        )
        txn.keep_curves(original, obj, None if renamed else channels_now)


def clear(action: bpy.types.Action, obj: bpy.types.Object, txn: Transaction | None = None) -> int:
    """Remove ``obj``'s IKD corrections: its keys are the animator's again. The kept copy
    goes once no slot has a correction left. On any failure nothing changes."""
    with atomic(txn) as txn:
        keep(txn, action, obj)
        count, removed = restore(action, obj)
        remove_curves(txn, action, obj, removed)
        original = action.ikd.original
        if original is not None and not _entries(action):
            action.ikd.original = None
            txn.discard(original)
    return count


def write_correction(
    action: bpy.types.Action,
    obj: bpy.types.Object,
    new_keys: dict[tuple[str, int], FCurveKeys],
    txn: Transaction | None = None,
) -> None:
    """Replace the previous correction with ``new_keys``; on any failure nothing changes
    (inside ``txn``, its rollback puts everything back)."""
    require_editable(action)
    with atomic(txn) as txn:
        keep(txn, action, obj, list(new_keys))
        ensure_original(action)
        book = ledger(action, obj)
        keep(txn, action, obj, list(new_keys))  # the original made just now
        _, removed = restore(action, obj, book, spare=set(new_keys))
        curves = channels.fcurve_collection(action, obj, create=True)
        kept = channels.fcurve_collection(action.ikd.original, obj, create=True)
        slot = slot_id(obj)
        written = []
        created_before = {(p, i) for p, i in removed}
        created_before |= {(e.path, e.index) for e in book.mine if e.created}
        for (path, index), keys in new_keys.items():
            fcurve = curves.find(path, index=index)
            created = fcurve is None or (path, index) in created_before
            if fcurve is None:
                fcurve = channels.new_fcurve(curves, path, index, _bone_of(path))
            elif not created:
                # The animator's keys of this channel as they are now are its original
                # (the copy may predate them: another slot's solve made it, or an edit).
                _copy_curve(curves, kept, path, index)
            write_keys(fcurve, keys)
            written.append(
                Entry(slot, path, index, created, digest(fcurve), rest_of(obj, _bone_of(path)))
            )
        _save(action, book.others + written)
        remove_curves(txn, action, obj, [c for c in removed if c not in new_keys])
        _tag(action)


def _tag(action: bpy.types.Action) -> None:
    """Keys written in bulk reach what Blender plays only once the action is tagged (4.2
    plays its evaluated copy of the action until then)."""
    action.update_tag()
