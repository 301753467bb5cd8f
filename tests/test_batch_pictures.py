"""Tier 2: ``batch.py --pictures DIR`` in a fresh process writes each solved armature's
pictures as valid PNGs of the stated sizes, and leaves no extra action in the saved file."""

from __future__ import annotations

import json
import re
from pathlib import Path

import bpy
import pytest
from batch_command import run_batch
from png_read import not_blank, png_size, read_png

from scripts import pictures

pytestmark = pytest.mark.blender
README = Path(__file__).resolve().parents[1] / "README.md"


def readme_report() -> dict:
    """The JSON example of the README's "Headless batch" section."""
    section = README.read_text(encoding="utf-8").split("## Headless batch", 1)[1]
    return json.loads(re.search(r"```json\n(.*?)```", section, re.S).group(1))


def test_batch_writes_pictures(ikd, tmp_path):
    from scripts.showcase import grasp

    grasp.build(small=True)
    shot = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(shot))
    out_blend, out_json, folder = tmp_path / "out.blend", tmp_path / "out.json", tmp_path / "p"
    code, report, stderr = run_batch(
        str(shot),
        "--solve",
        "--bake",
        "--output",
        str(out_blend),
        "--pictures",
        str(folder),
        report=out_json,
    )
    assert code == 0, stderr[-2000:]
    (armature,) = report["armatures"]
    assert report["picture_names"] == {"GraspArm": "GraspArm"}
    example = readme_report()  # the README shows what the command writes
    assert example.keys() == report.keys()
    assert example["armatures"][0].keys() == armature.keys()
    assert report["file"] == str(shot) and report["output"] == str(out_blend)
    written = {Path(p).name for p in armature["pictures"]}
    assert written == {"GraspArm_still.png", "GraspArm_convergence.png", "GraspArm_path.png"}
    for name in written:
        size = pictures.STILL_SIZE if name.endswith("_still.png") else pictures.PLOT_SIZE
        assert png_size(folder / name) == size
        assert not_blank(read_png(folder / name))
    bpy.ops.wm.open_mainfile(filepath=str(out_blend))
    assert not any(a.name.endswith(".KD_unsolved") for a in bpy.data.actions)
    code, _, stderr = run_batch(str(shot), "--solve", "--pictures", str(folder))
    assert code == 2 and "--pictures needs --solve and --bake" in stderr
