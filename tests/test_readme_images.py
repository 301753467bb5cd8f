"""Tier 1: the README's pictures under docs/images: the stills and plots are valid PNGs of the
sizes the picture code states, the animations are GIFs wide, long and small enough for a
README; the README shows every picture the demo makes for it, and links no other."""

from __future__ import annotations

import ast
import re
import struct
from pathlib import Path

import pytest
from png_read import not_blank, png_size, read_png

pytestmark = pytest.mark.core

ROOT = Path(__file__).resolve().parents[1]
IMAGES = ROOT / "docs" / "images"
README = ROOT / "README.md"


def stated(module: str, name: str) -> tuple:
    """A constant of ``scripts/<module>.py``, read without importing it (tier 1 has no
    matplotlib, Pillow or bpy)."""
    tree = ast.parse((ROOT / "scripts" / f"{module}.py").read_text(encoding="utf-8"))
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == name:
            return ast.literal_eval(node.value)
    raise LookupError(name)


def readme_images() -> list[str]:
    return list(stated("demo", "README_IMAGES"))


def gif_frames(path: Path) -> tuple[tuple[int, int], list[int]]:
    """(width, height) of a GIF and the delay of each of its frames (1/100 s), read block by
    block; ValueError if the file is not a whole GIF."""
    data = Path(path).read_bytes()
    if data[:6] not in (b"GIF87a", b"GIF89a"):
        raise ValueError(f"{path} is not a GIF")
    width, height, flags = struct.unpack("<HHB", data[6:11])
    pos = 13 + (3 << ((flags & 7) + 1) if flags & 0x80 else 0)
    delays, delay = [], 0

    def skip_sub_blocks(pos: int) -> int:
        while data[pos]:
            pos += data[pos] + 1
        return pos + 1

    while True:
        kind = data[pos]
        if kind == 0x3B:  # trailer
            break
        if kind == 0x21:  # extension: graphic control (0xF9) carries the delay
            if data[pos + 1] == 0xF9:
                (delay,) = struct.unpack("<H", data[pos + 4 : pos + 6])
            pos = skip_sub_blocks(pos + 2)
        elif kind == 0x2C:  # image descriptor, optional local colour table, LZW data
            local = data[pos + 9]
            pos += 10 + (3 << ((local & 7) + 1) if local & 0x80 else 0)
            pos = skip_sub_blocks(pos + 1)
            delays.append(delay)
        else:
            raise ValueError(f"{path}: unknown GIF block {kind:#x} at {pos}")
    return (width, height), delays


@pytest.mark.parametrize("name", [n for n in readme_images() if n.endswith(".png")])
def test_readme_still_or_plot(name):
    path = IMAGES / name
    still = name.endswith("_still.png")
    size = stated("animation", "STILL_SIZE") if still else stated("pictures", "PLOT_SIZE")
    assert png_size(path) == size
    image = read_png(path)
    assert image.shape[:2] == (size[1], size[0])
    assert not_blank(image)
    assert path.stat().st_size < 200_000, "keep the README's pictures small"


@pytest.mark.parametrize("name", [n for n in readme_images() if n.endswith(".gif")])
def test_readme_animation(name):
    path = IMAGES / name
    (width, height), delays = gif_frames(path)
    assert width >= 480 and height >= 240
    assert len(delays) >= 24, f"{name}: {len(delays)} frames"
    # The scenes' 24 frames per second, as GIF delays count them (hundredths of a second).
    assert set(delays) == {stated("animation", "FRAME_MS") // 10}
    assert path.stat().st_size < 2_000_000, "keep the README's animations under 2 MB"


def test_readme_shows_what_the_demo_makes():
    """Every picture the README links exists and is one ``scripts/demo.py --images`` writes;
    every one the demo writes for it is linked, and docs/images holds nothing else."""
    linked = re.findall(r"\(docs/images/([^)\s]+)\)", README.read_text(encoding="utf-8"))
    made = readme_images()
    assert linked and len(set(made)) == len(made)
    assert sorted(set(linked)) == sorted(made)
    assert all((IMAGES / name).is_file() for name in linked)
    assert sorted(p.name for p in IMAGES.iterdir()) == sorted(made)


def test_gif_reader_reads_frames_and_refuses_others(tmp_path):
    """The reader the animation checks rely on: two frames of 4 x 2 with their delays, and
    a PNG is not taken for a GIF."""
    colour_table = bytes([0, 0, 0, 255, 255, 255])
    frame = (
        b"\x21\xf9\x04\x00"
        + struct.pack("<H", 7)
        + b"\x00\x00"
        + b"\x2c"
        + struct.pack("<HHHH", 0, 0, 4, 2)
        + b"\x00"
        + b"\x02\x02\x44\x01\x00"
    )
    gif = b"GIF89a" + struct.pack("<HHBBB", 4, 2, 0x80, 0, 0) + colour_table
    path = tmp_path / "two.gif"
    path.write_bytes(gif + frame + frame + b"\x3b")
    assert gif_frames(path) == ((4, 2), [7, 7])
    png = tmp_path / "not.gif"
    png.write_bytes(b"\x89PNG\r\n\x1a\n")
    with pytest.raises(ValueError, match="not a GIF"):
        gif_frames(png)
