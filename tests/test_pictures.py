"""Tier 2: the pictures of ``make demo`` and ``batch.py --pictures``: each is a valid PNG (or
GIF) of the stated size and more than a blank frame; the comparison pictures show each way of
playing the motion in its own panel. The plots need matplotlib, the comparisons Pillow (both
in the dev venv). Small sizes, the demo's code path."""

from __future__ import annotations

import numpy as np
import pytest
from png_read import png_size, read_png

from scripts import animation, pictures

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


def panel_colours(image: np.ndarray, count: int) -> list[tuple[int, int]]:
    """(orange, blue) pixel counts in each of ``count`` panels, the label and legend bands
    left out."""
    rgb = image[animation.HEADER : image.shape[0] - animation.FOOTER, :, :3].astype(int)
    width = image.shape[1] // count
    out = []
    for k in range(count):
        panel = rgb[:, k * width : (k + 1) * width]
        orange = (panel[..., 0] > panel[..., 2] + 60) & (panel[..., 1] > panel[..., 2] + 20)
        blue = panel[..., 2] > panel[..., 0] + 60
        out.append((int(orange.sum()), int(blue.sum())))
    return out


def test_comparison_still_puts_each_pose_in_its_own_panel(solved_grasp, tmp_path):
    import bpy

    from scripts.comparisons import shot_comparison

    objects_before = set(bpy.data.objects.keys())
    comparison = shot_comparison(solved_grasp)
    assert [v.label for v in comparison.variants] == ["keyed", "KD without IKD", "KD with IKD"]
    size = (300, 200)
    path = animation.still(tmp_path / "grasp_still.png", comparison, size=size)
    image = check_picture(path, size)
    (keyed, kd, ikd) = panel_colours(image, 3)
    assert keyed == (0, 0), "the keyed panel is grey"
    assert kd[0] > 20 and kd[1] == 0, "the KD panel shows orange only"
    assert ikd[1] > 20 and ikd[0] == 0, "the IKD panel shows blue only"
    legend = image[-animation.FOOTER :, :, :3].astype(int)
    assert ((legend[..., 0] > 200) & (legend[..., 1] < 40)).any(), "the legend shows red"
    assert set(bpy.data.objects.keys()) == objects_before, "the still leaves nothing behind"
    assert bpy.context.scene.render.engine != "BLENDER_WORKBENCH"


def test_animation_frames_sizes_and_order(solved_grasp, tmp_path):
    """A GIF of every frame of the shot at 24 frames per second; KD is history-free, so the
    frames rendered in reverse order are the same pictures."""
    from PIL import Image, ImageChops

    from scripts.comparisons import shot_comparison

    comparison = shot_comparison(solved_grasp)
    frames = list(comparison.frames)
    assert len(frames) >= 24
    panel = (40, 36)
    path = animation.animation(tmp_path / "grasp.gif", comparison, panel=panel)
    size = (3 * panel[0], animation.HEADER + panel[1] + animation.FOOTER)
    with Image.open(path) as gif:
        assert gif.size == size and gif.n_frames == len(frames)
        assert gif.info["duration"] == animation.FRAME_MS and gif.info["loop"] == 0
        played = []
        for k in range(gif.n_frames):
            gif.seek(k)
            played.append(gif.convert("RGB"))
    moving = [ImageChops.difference(played[0], p).getbbox() is not None for p in played]
    assert sum(moving) > len(frames) // 2, "the arm moves"
    comparison.frames = frames[::-1]
    reverse = animation.animation(tmp_path / "reverse.gif", comparison, panel=panel)
    with Image.open(reverse) as gif:
        for k in range(gif.n_frames):
            gif.seek(k)
            forward = played[len(frames) - 1 - k]
            assert ImageChops.difference(gif.convert("RGB"), forward).getbbox() is None, k


def test_braid_copies_follow_their_own_rigify_controls(ikd, tmp_path):
    """The Rigify braid (``basic.copy_chain``) converges; in the panels, the IKD copy's braid
    tip is on the target at the contact and the KD copy's is not: each copy's deform bones
    follow its own controls."""
    from scripts.comparisons import shot_comparison
    from scripts.panels import staged
    from scripts.scenes import world_tail
    from scripts.showcase import braid
    from scripts.showcase.common import solve_shot

    result = solve_shot(braid.build(small=True))
    assert result.converged
    comparison = shot_comparison(result)
    (target,) = comparison.variants[-1].targets
    tip = f"DEF-{braid.BRAID[-1]}"
    with staged(comparison.variants, comparison.view, [braid.CONTACT], (32, 32)) as stage:
        stage.render(braid.CONTACT)
        # Each copy stands in its own panel, its target marker with it.
        (marker,) = stage.copies[-1].markers
        assert np.linalg.norm(np.array(marker.location) - target) > 0.05
        misses = [
            np.linalg.norm(world_tail(c.arm, tip) - np.array(c.markers[0].location))
            for c in stage.copies
        ]
    keyed, kd, ikd_miss = misses
    assert keyed < 1e-4 and ikd_miss < 1e-3, misses
    assert kd > 0.01, misses
    path = animation.still(tmp_path / "braid.png", comparison, size=(240, 160))
    (_, kd_colours, ikd_colours) = panel_colours(check_picture(path, (240, 160)), 3)
    assert kd_colours[0] > 20 and ikd_colours[1] > 20


def test_face_panels_play_their_own_shape_keys(ikd, tmp_path):
    """The face's panels: keyed, KD and IKD shape key values at the smile's constraint frame,
    each mesh copy playing its own action (last here: it opens the face.blend it writes)."""
    from PIL import Image

    from scripts.comparisons import face_comparison
    from scripts.face_scenes import SMILE_FRAME, write_face_demo
    from scripts.panels import staged

    write_face_demo(tmp_path)
    comparison = face_comparison(tmp_path / "face.blend")
    with staged(comparison.variants, comparison.view, [SMILE_FRAME], (32, 32)) as stage:
        stage.render(SMILE_FRAME)
        keyed, kd, ikd_value = (stage.shape_value(k, "Smile") for k in range(3))
    assert keyed == pytest.approx(1.0, abs=1e-6)
    assert abs(kd - 1.0) > 0.05
    assert ikd_value == pytest.approx(1.0, abs=1e-3)
    comparison.frames = [SMILE_FRAME - 1, SMILE_FRAME]
    path = animation.animation(tmp_path / "face.gif", comparison, panel=(60, 60))
    with Image.open(path) as gif:
        assert gif.n_frames == 2 and gif.size == (180, animation.HEADER + 60 + animation.FOOTER)
