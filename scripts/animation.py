"""The README's comparison pictures: panels of ``scripts/panels.py`` side by side, labelled,
as an animated GIF of the whole shot and as a 960 x 540 still of one frame with a legend.
Pillow composes them (dev venv only; the extension never imports it)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from scripts.panels import TARGET_COLOUR, WORLD_COLOUR, Variant, staged

STILL_SIZE = (960, 540)  # pixels, the whole picture
ANIMATION_PANEL = (240, 300)  # pixels of one panel of an animation
FRAME_MS = 40  # 24 frames per second, the scenes' rate (GIF delays count in 10 ms)
HEADER = 30  # pixels of the label band above the panels
FOOTER = 30  # pixels of the legend or frame band below them

KEYED = (0.45, 0.45, 0.45, 1.0)
KD = (0.92, 0.45, 0.12, 1.0)
IKD = (0.12, 0.42, 0.85, 1.0)
LEGEND = (
    ("grey: keyed", KEYED),
    ("orange: KD without IKD", KD),
    ("blue: KD with IKD", IKD),
    ("red: target", TARGET_COLOUR),
)


@dataclass
class Comparison:
    """What one picture shows: its variants (one panel each), the camera side, the frames of
    the animation, the frame of the still, and the frames worth a note ("contact")."""

    name: str
    variants: list[Variant]
    view: tuple[float, float, float]
    frames: Sequence[int]
    still_frame: int
    notes: dict[int, str]
    focus: tuple[str, ...] = ()
    marker_radius: float = 0.02
    readout: tuple[str, ...] = ()  # shape keys whose played values are printed per panel
    panel: tuple[int, int] = ANIMATION_PANEL  # pixels of one panel of the animation
    props: Sequence = ()  # objects every panel shows and frames (buttons, a cup)


def _rgb(colour) -> tuple[int, int, int]:
    return tuple(int(round(255 * c)) for c in colour[:3])


def _font(size: int):
    from PIL import ImageFont

    return ImageFont.load_default(size=size)


def _compose(
    panels: list, labels: list[str], colours: list, captions: list[str], footer: Callable
) -> object:
    """Panels side by side under their labels, each with its caption at its foot, and
    ``footer(draw, width, top)`` below them all."""
    from PIL import Image, ImageDraw

    width, height = panels[0].size
    picture = Image.new("RGB", (width * len(panels), HEADER + height + FOOTER), _rgb(WORLD_COLOUR))
    draw = ImageDraw.Draw(picture)
    font = _font(16)
    small = _font(13)
    for k, (panel, label, colour) in enumerate(zip(panels, labels, colours, strict=True)):
        picture.paste(panel, (k * width, HEADER))
        if captions[k]:
            draw.text(
                (k * width + width // 2, HEADER + height - 12),
                captions[k],
                fill=(40, 40, 40),
                font=small,
                anchor="mm",
            )
        draw.text(
            (k * width + width // 2, HEADER // 2), label, fill=_rgb(colour), font=font, anchor="mm"
        )
        if k:
            draw.line([(k * width, 0), (k * width, HEADER + height)], fill=(190, 190, 185), width=1)
    footer(draw, picture.size[0], HEADER + height)
    return picture


def _legend(draw, width: int, top: int) -> None:
    font = _font(14)
    step = width // len(LEGEND)
    for k, (text, colour) in enumerate(LEGEND):
        x, y = k * step + 12, top + FOOTER // 2
        draw.rectangle([x, y - 6, x + 12, y + 6], fill=_rgb(colour))
        draw.text((x + 18, y), text, fill=(40, 40, 40), font=font, anchor="lm")


def _panels(stage, comparison: Comparison, frame: int) -> tuple[list, list[str]]:
    """Every variant's panel at ``frame`` (one render, cut at the panel edges) and its
    caption (the shape keys' played values)."""
    from PIL import Image

    width = stage.panel_width
    with Image.open(stage.render(frame)) as image:
        picture = image.convert("RGB")
    panels = [
        picture.crop((k * width, 0, (k + 1) * width, picture.size[1]))
        for k in range(len(comparison.variants))
    ]
    captions = [
        "  ".join(f"{name} {stage.shape_value(k, name):.2f}" for name in comparison.readout)
        for k in range(len(comparison.variants))
    ]
    return panels, captions


def animation(path: Path, comparison: Comparison, panel: tuple[int, int] | None = None) -> Path:
    """An animated GIF of ``comparison`` over its frames (panels of ``panel`` pixels, the
    comparison's own size by default), at the scene's 24 frames per second, looping; each
    frame says its number and its note."""
    pictures = []
    labels = [v.label for v in comparison.variants]
    colours = [v.colour for v in comparison.variants]
    with staged(
        comparison.variants,
        comparison.view,
        comparison.frames,
        panel or comparison.panel,
        comparison.focus,
        comparison.marker_radius,
        anti_aliasing="FXAA",
        props=comparison.props,
    ) as stage:
        for frame in comparison.frames:
            panels, captions = _panels(stage, comparison, frame)
            note = comparison.notes.get(frame, "")

            def footer(draw, width, top, frame=frame, note=note):
                text = f"frame {frame}" + (f": {note}" if note else "")
                draw.text(
                    (10, top + FOOTER // 2), text, fill=(40, 40, 40), font=_font(15), anchor="lm"
                )

            pictures.append(_compose(panels, labels, colours, captions, footer))
    first, *rest = pictures
    first.save(
        path,
        save_all=True,
        append_images=rest,
        duration=FRAME_MS,
        loop=0,
        optimize=True,
        disposal=1,
    )
    return path


def still(path: Path, comparison: Comparison, size: tuple[int, int] = STILL_SIZE) -> Path:
    """A PNG of ``comparison`` at its still frame, ``size`` in all, with the colour legend."""
    count = len(comparison.variants)
    panel = (size[0] // count, size[1] - HEADER - FOOTER)
    labels = [v.label for v in comparison.variants]
    colours = [v.colour for v in comparison.variants]
    frame = comparison.still_frame
    with staged(
        comparison.variants,
        comparison.view,
        [frame],
        panel,
        comparison.focus,
        comparison.marker_radius,
        props=comparison.props,
    ) as stage:
        panels, captions = _panels(stage, comparison, frame)
    picture = _compose(panels, labels, colours, captions, _legend)
    if picture.size != size:  # a width that does not divide: pad on the right
        from PIL import Image

        padded = Image.new("RGB", size, _rgb(WORLD_COLOUR))
        padded.paste(picture, (0, 0))
        picture = padded
    picture.save(path, optimize=True)
    return path
