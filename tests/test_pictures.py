"""Tier 2: the pictures of ``make demo`` and ``batch.py --pictures``: each is a valid PNG of the
stated size and more than a blank frame. The plots need matplotlib (in the dev venv)."""

from __future__ import annotations

import numpy as np
import pytest
from png_read import png_size, read_png

from scripts import pictures

pytestmark = pytest.mark.blender


def background_share(image: np.ndarray) -> float:
    """The share of pixels that have the most common colour (the background)."""
    colours, counts = np.unique(image.reshape(-1, image.shape[2]), axis=0, return_counts=True)
    return float(counts.max() / counts.sum())


def check_picture(path, size) -> np.ndarray:
    assert png_size(path) == size
    image = read_png(path)
    assert image.shape[:2] == (size[1], size[0])
    from png_read import not_blank

    assert not_blank(image), f"{path.name} is blank"
    return image


@pytest.fixture(scope="module")
def solved_grasp(ikd):
    from scripts.showcase import grasp
    from scripts.showcase.common import solve_shot

    return solve_shot(grasp.build(small=True))


def test_still_shows_the_three_poses(solved_grasp, tmp_path):
    import bpy

    shot = solved_grasp.shot
    (obj,) = shot.armatures
    objects_before = set(bpy.data.objects.keys())
    scene = bpy.context.scene
    scene.frame_set(3)
    actions = {
        "kinematic": pictures.animator_action(obj),
        "KD before": solved_grasp.unsolved[obj.name],
        "KD after": solved_grasp.baked[obj.name],
    }
    size = (96, 72)
    path = pictures.still(
        tmp_path / "grasp.png", [(obj, actions)], shot.contact, shot.view, shot.props, size=size
    )
    image = check_picture(path, size)
    assert background_share(image) < 0.97, "the figure must cover part of the frame"
    rgb = image[..., :3].astype(int)
    orange = (rgb[..., 0] > rgb[..., 2] + 40).sum()
    blue = (rgb[..., 2] > rgb[..., 0] + 40).sum()
    assert orange > 5 and blue > 5, "both the KD before (orange) and after (blue) show"
    assert set(bpy.data.objects.keys()) == objects_before, "the still leaves nothing behind"
    assert scene.frame_current == 3 and scene.render.engine != "BLENDER_WORKBENCH"


def test_plots_have_the_stated_size(solved_grasp, tmp_path):
    import bpy

    shot = solved_grasp.shot
    (obj,) = shot.armatures
    scene = bpy.context.scene
    frames = np.arange(scene.frame_start, scene.frame_end + 1)
    paths = pictures.effector_paths(
        obj,
        "Hand",
        frames,
        {
            "kinematic": pictures.animator_action(obj),
            "KD before": solved_grasp.unsolved[obj.name],
            "KD after": solved_grasp.baked[obj.name],
        },
    )
    assert not np.allclose(paths["KD before"], paths["KD after"])
    # The grasp's target is where the animator's keys put the hand: the solved KD path meets
    # the kinematic path there (the corrected keys' own path does not).
    at = shot.contact - scene.frame_start
    np.testing.assert_allclose(paths["KD after"][at], paths["kinematic"][at], atol=1e-4)
    corrected = pictures.effector_paths(
        obj, "Hand", frames, {"keys": obj.animation_data.action.name}
    )["keys"]
    assert np.linalg.norm(corrected[at] - paths["kinematic"][at]) > 1e-3
    size = (320, 180)
    path = pictures.path_plot(
        tmp_path / "path.png",
        frames,
        paths,
        paths["kinematic"][shot.contact],
        shot.contact,
        "grasp",
        size,
    )
    check_picture(path, size)
    history = pictures.history_plot(
        tmp_path / "history.png", solved_grasp.histories, "grasp", 100.0, "cm", 1e-4, size
    )
    check_picture(history, size)
    figure = pictures.convergence_figure(
        tmp_path / "convergence.png", widths=(8,), dampings=(1.0,), size=size
    )
    check_picture(figure, size)


def test_blank_frames_are_told_apart(tmp_path):
    """The check the picture tests rely on fails on a flat frame."""
    import struct
    import zlib

    from png_read import not_blank

    width, height = 8, 6
    rows = b"".join(b"\x00" + bytes([200, 200, 200]) * width for _ in range(height))

    def chunk(kind: bytes, body: bytes) -> bytes:
        return (
            struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
        )

    png = (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(rows))
        + chunk(b"IEND", b"")
    )
    path = tmp_path / "flat.png"
    path.write_bytes(png)
    image = read_png(path)
    assert image.shape == (height, width, 3) and not not_blank(image)
    path.write_bytes(png[:-5] + b"x" + png[-4:])
    with pytest.raises(ValueError, match="CRC"):
        read_png(path)
