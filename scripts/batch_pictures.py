"""``batch.py --pictures DIR``: one solved armature's convergence plot, end-effector path and
contact-frame still, under a file name stem made safe by ``batch_paths`` (never the raw
armature name, which comes from the file)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from scripts import pictures
from scripts.batch_paths import clash, inside

KINDS = ("convergence", "path", "still")


def picture_paths(directory: Path, stem: str) -> dict[str, Path]:
    return {kind: directory / f"{stem}_{kind}.png" for kind in KINDS}


def checked_paths(
    directory: Path, stem: str, protected: Iterable[tuple[str, Path | None]]
) -> dict[str, Path]:
    """The picture files of ``stem``, refused (ValueError) if one would land outside
    ``directory`` (a link planted there) or on a file the run reads or writes."""
    paths = picture_paths(directory, stem)
    protected = list(protected)
    for path in paths.values():
        if not inside(directory, path):
            raise ValueError(f"picture '{path.name}' would be written outside {directory}")
        label = clash(path, protected)
        if label is not None:
            raise ValueError(f"picture '{path.name}' names the {label}")
    return paths


def armature_pictures(
    paths: dict[str, Path], obj, history: list[float], unsolved: str, baked: str
) -> list[Path]:
    """The pictures of one solved armature at ``paths``: the plots when matplotlib is
    installed, and the still of its first enabled constraint's frame."""
    import bpy

    next(iter(paths.values())).parent.mkdir(parents=True, exist_ok=True)
    item = next(c for c in obj.ikd.constraints if c.enabled)
    frame = int(round(item.frame))
    actions = {
        "kinematic": pictures.animator_action(obj),
        "KD before": unsolved,
        "KD after": baked,
    }
    written = []
    try:
        import matplotlib
    except ImportError:
        matplotlib = None
    if matplotlib is not None:
        title = f"{obj.name}: error per iteration"
        written.append(
            pictures.history_plot(
                paths["convergence"], {obj.name: history}, title, 1.0, "m, rad or m/s"
            )
        )
        scene = bpy.context.scene
        frames = np.arange(scene.frame_start, scene.frame_end + 1)
        tracks = pictures.effector_paths(obj, item.bone, frames, actions)
        target = tracks["kinematic"][min(max(frame - scene.frame_start, 0), len(frames) - 1)]
        if item.kind == "LOCATION" and item.target is not None:
            scene.frame_set(frame)
            target = np.array(item.target.matrix_world.translation)
        written.append(
            pictures.path_plot(
                paths["path"], frames, tracks, target, frame, f"{obj.name}: {item.bone}"
            )
        )
    written.append(pictures.still(paths["still"], [(obj, actions)], frame, (1.0, -0.5, 0.3)))
    return written
