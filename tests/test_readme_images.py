"""Tier 1: the README's pictures under docs/images are valid PNGs of the sizes the picture
code states, not blank, small, and each one is shown by the README."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from png_read import not_blank, png_size, read_png

pytestmark = pytest.mark.core

ROOT = Path(__file__).resolve().parents[1]
IMAGES = ROOT / "docs" / "images"


def stated(name: str) -> tuple[int, int]:
    """PLOT_SIZE or STILL_SIZE as scripts/pictures.py states them (read without importing:
    tier 1 has no matplotlib or bpy)."""
    tree = ast.parse((ROOT / "scripts" / "pictures.py").read_text(encoding="utf-8"))
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == name:
            return tuple(ast.literal_eval(node.value))
    raise LookupError(name)


def readme_images() -> list[str]:
    tree = ast.parse((ROOT / "scripts" / "demo.py").read_text(encoding="utf-8"))
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "README_IMAGES":
            return list(ast.literal_eval(node.value))
    raise LookupError("README_IMAGES")


@pytest.mark.parametrize("name", readme_images())
def test_readme_image(name):
    path = IMAGES / name
    size = stated("STILL_SIZE" if name.endswith("_still.png") else "PLOT_SIZE")
    assert png_size(path) == size
    image = read_png(path)
    assert image.shape[:2] == (size[1], size[0])
    assert not_blank(image)
    assert path.stat().st_size < 120_000, "keep the README's pictures small"
    assert f"docs/images/{name}" in (ROOT / "README.md").read_text(encoding="utf-8")
