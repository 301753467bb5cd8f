"""Tier 2: ``batch.py --pictures DIR`` in a fresh process writes each solved armature's
pictures as valid PNGs of the stated sizes, and leaves no extra action in the saved file."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import bpy
import pytest
from png_read import not_blank, png_size, read_png

from scripts import pictures

pytestmark = pytest.mark.blender

ROOT = Path(__file__).resolve().parents[1]


def test_batch_writes_pictures(ikd, tmp_path):
    from scripts.showcase import grasp

    grasp.build(small=True)
    shot = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(shot))
    out_blend, out_json, folder = tmp_path / "out.blend", tmp_path / "out.json", tmp_path / "p"
    run = subprocess.run(
        [
            sys.executable,
            str(ROOT / "scripts" / "batch.py"),
            str(shot),
            "--solve",
            "--bake",
            "--output",
            str(out_blend),
            "--report",
            str(out_json),
            "--pictures",
            str(folder),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    (armature,) = json.loads(out_json.read_text())["armatures"]
    written = {Path(p).name for p in armature["pictures"]}
    expected = {"GraspArm_still.png"}
    try:
        import matplotlib  # noqa: F401

        expected |= {"GraspArm_convergence.png", "GraspArm_path.png"}
    except ImportError:
        pass
    assert written == expected
    for name in written:
        size = pictures.STILL_SIZE if name.endswith("_still.png") else pictures.PLOT_SIZE
        assert png_size(folder / name) == size
        assert not_blank(read_png(folder / name))
    bpy.ops.wm.open_mainfile(filepath=str(out_blend))
    assert not any(a.name.endswith(".KD_unsolved") for a in bpy.data.actions)
    refused = subprocess.run(
        [
            sys.executable,
            str(ROOT / "scripts" / "batch.py"),
            str(shot),
            "--solve",
            "--pictures",
            str(folder),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert refused.returncode == 2 and "--pictures needs --solve and --bake" in refused.stderr
