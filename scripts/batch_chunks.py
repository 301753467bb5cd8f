"""Farm bakes: each task bakes a chunk of frames into a chunk file, and one merge splices the
chunks into the whole ``<action>.KD``.

KD is history-free: every frame is its own window simulation of the keys, and rotations are made
continuous against each frame's keyed value, not against the frame before. A frame baked in any
process therefore has the keys of the one-process bake, bit for bit, and the merge is a splice.
The merge still lets ``ikd.bake``'s own code (``baking.bake_armature``) name, create and book
the action, from one frame, then writes the spliced samples with the bake's own writer.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import re
from pathlib import Path

import numpy as np

from scripts.batch_extension import operators

FORMAT = "ikd-bake-chunk"
VERSION = 1
SUFFIX = ".ikdchunk.json"
_FRAMES = re.compile(r"\s*(-?\d+)\s*(?:-\s*(-?\d+)\s*)?")


class ChunkError(Exception):
    """Chunk files that do not make one whole bake of this file."""


def parse_frames(text: str) -> tuple[int, int]:
    """``A-B`` (or ``A``: one frame), as OpenJD's CHUNK[INT] spells a contiguous chunk."""
    match = _FRAMES.fullmatch(text)
    if match is None:
        raise ValueError(f"frames '{text}' are not A-B (first and last frame)")
    first = int(match.group(1))
    last = int(match.group(2)) if match.group(2) is not None else first
    if last < first:
        raise ValueError(f"frames '{text}' end before they start")
    return first, last


def file_digest(path: Path) -> str:
    """SHA-256 of the file: chunks of another version of the shot are not merged."""
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        while block := stream.read(1 << 20):
            digest.update(block)
    return digest.hexdigest()


def baked_channels(obj) -> list:
    """The channels a bake of every dynamic bone writes (``ikd.bake``'s own listing)."""
    bake_targets, channels = operators("writing.bake_targets"), operators("curves.channels")
    return [
        ch
        for bone in bake_targets.baked_bones(obj, None)
        for ch in channels.rotation_channels(obj.pose.bones[bone])
    ]


def chunk_armature(obj, scene, frames: tuple[int, int]) -> dict:
    """Bake ``frames`` of one armature with ``ikd.bake``'s code and return its keys, one value
    per frame and channel (the baked action is not saved: this process writes no .blend)."""
    baking, channels, fcurve_io = (
        operators(n) for n in ("writing.baking", "curves.channels", "curves.fcurve_io")
    )
    baked = baking.bake_armature(obj, scene, frames=frames)
    curves = channels.fcurve_collection(baked, obj)
    expected = np.arange(frames[0], frames[1] + 1, dtype=float)
    out = []
    for ch in baked_channels(obj):
        keys = fcurve_io.read_keys(curves.find(ch.data_path, index=ch.index))
        if not np.array_equal(keys.co[:, 0], expected):
            raise ChunkError(f"'{obj.name}' {ch.data_path}[{ch.index}]: not one key per frame")
        out.append(
            {
                "data_path": ch.data_path,
                "index": ch.index,
                "bone": ch.bone,
                "values": keys.co[:, 1].tolist(),
            }
        )
    return {"armature": obj.name, "action": baked.name, "curves": out}


def chunk_document(blend: Path, frames: tuple[int, int], armatures: list[dict]) -> dict:
    return {
        "format": FORMAT,
        "version": VERSION,
        "file": str(blend),
        "file_sha256": file_digest(blend),
        "frames": list(frames),
        "armatures": armatures,
    }


def write_chunk(path: Path, document: dict) -> None:
    """Written whole or not at all (a task killed half-way leaves no half chunk)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    partial.write_text(json.dumps(document))
    os.replace(partial, path)


def chunk_files(paths: list[Path]) -> list[Path]:
    """The chunk files named, a folder standing for every ``*.ikdchunk.json`` in it."""
    out = []
    for path in paths:
        out += sorted(path.glob("*" + SUFFIX)) if path.is_dir() else [path]
    return out


def load_chunks(paths: list[Path]) -> list[dict]:
    chunks = []
    for path in chunk_files(paths):
        try:
            document = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise ChunkError(f"{path} cannot be read as a chunk: {exc}") from None
        if not isinstance(document, dict) or document.get("format") != FORMAT:
            raise ChunkError(f"{path} is not an IKD bake chunk")
        if document.get("version") != VERSION:
            raise ChunkError(f"{path} is chunk version {document.get('version')}, not {VERSION}")
        document["path"] = str(path)
        chunks.append(document)
    if not chunks:
        raise ChunkError("no chunk file given (or none in the folder)")
    return chunks


def spliced_range(chunks: list[dict], frames: tuple[int, int] | None) -> tuple[int, int]:
    """Sort the chunks by frame and check they tile ``frames`` (or one range) exactly."""
    chunks.sort(key=lambda c: c["frames"][0])
    for before, after in itertools.pairwise(chunks):
        end, start = before["frames"][1], after["frames"][0]
        if start <= end:
            raise ChunkError(f"chunks {before['path']} and {after['path']} overlap")
        if start > end + 1:
            raise ChunkError(f"frames {end + 1}-{start - 1} are in no chunk")
    whole = (chunks[0]["frames"][0], chunks[-1]["frames"][1])
    if frames is not None and whole != tuple(frames):
        raise ChunkError(
            f"the chunks cover frames {whole[0]}-{whole[1]}, not {frames[0]}-{frames[1]}"
        )
    return whole


def check_source(chunks: list[dict], blend: Path, names: list[str]) -> None:
    """Every chunk was baked from this very file and holds the armatures it bakes."""
    digest = file_digest(blend)
    for chunk in chunks:
        if chunk["file_sha256"] != digest:
            raise ChunkError(f"{chunk['path']} was baked from another file ({chunk['file']})")
        held = sorted(a["armature"] for a in chunk["armatures"])
        if held != sorted(names):
            raise ChunkError(f"{chunk['path']} holds armatures {held}, the file bakes {names}")


def merge_armature(obj, scene, chunks: list[dict], frames: tuple[int, int]):
    """The whole ``<action>.KD`` of one armature from the chunks: ``ikd.bake``'s code makes the
    action from the first frame, then each baked curve gets every frame's key."""
    baking, channels, fcurve_io = (
        operators(n) for n in ("writing.baking", "curves.channels", "curves.fcurve_io")
    )
    pieces = [next(a for a in c["armatures"] if a["armature"] == obj.name) for c in chunks]
    baked = baking.bake_armature(obj, scene, frames=(frames[0], frames[0]))
    if any(p["action"] != baked.name for p in pieces):
        raise ChunkError(f"the chunks of '{obj.name}' were baked into another action")
    curves = channels.fcurve_collection(baked, obj)
    times = np.arange(frames[0], frames[1] + 1, dtype=float)
    wanted = [(ch.data_path, ch.index) for ch in baked_channels(obj)]
    for piece in pieces:
        if [(c["data_path"], c["index"]) for c in piece["curves"]] != wanted:
            raise ChunkError(f"a chunk of '{obj.name}' bakes other channels than this file")
    for k, (data_path, index) in enumerate(wanted):
        values = np.concatenate([np.asarray(p["curves"][k]["values"], float) for p in pieces])
        if len(values) != len(times):
            raise ChunkError(f"a chunk of '{obj.name}' has not one key per frame")
        fcurve_io.write_samples(curves.find(data_path, index=index), times, values)
    return baked
