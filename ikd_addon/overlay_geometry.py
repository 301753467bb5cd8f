"""What the viewport and timeline overlays draw, as plain arrays (numpy only, so it is tested
without Blender): line segments per path, the part of each path under a bell, target points,
and the timeline's frame lines and bell spans."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .solver.bells import width_after_of

PATHS = ("kinematic", "before", "after")


@dataclass(frozen=True)
class OverlayConstraint:
    """One constraint as the overlays see it (frames, world target or None)."""

    bone: str
    frame: float
    width: float
    width_after: float = 0.0
    target: tuple[float, float, float] | None = None
    active: bool = False

    @property
    def span(self) -> tuple[float, float]:
        return self.frame - self.width, self.frame + width_after_of(self.width, self.width_after)


@dataclass
class OverlayGeometry:
    """Segment endpoints ``[2S, 3]`` per layer and ``[P, 3]`` points: ready for LINES and
    POINTS batches."""

    lines: dict[str, np.ndarray] = field(default_factory=dict)
    points: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def segment_count(self) -> int:
        return sum(len(v) // 2 for v in self.lines.values())


def segments(points: np.ndarray, keep: np.ndarray | None = None) -> np.ndarray:
    """A polyline ``[N, 3]`` as segment endpoints ``[2(N-1), 3]``; with ``keep`` (``[N]``
    bools) only segments whose both ends are kept."""
    points = np.asarray(points, float)
    if len(points) < 2:
        return np.zeros((0, 3))
    pairs = np.stack((points[:-1], points[1:]), axis=1)
    if keep is not None:
        keep = np.asarray(keep, bool)
        pairs = pairs[keep[:-1] & keep[1:]]
    return pairs.reshape(-1, 3)


def in_span(frames: np.ndarray, con: OverlayConstraint) -> np.ndarray:
    start, end = con.span
    frames = np.asarray(frames, float)
    return (frames >= start - 1e-9) & (frames <= end + 1e-9)


def viewport_geometry(
    frames: np.ndarray,
    tails: dict[str, dict[str, np.ndarray]],
    constraints: list[OverlayConstraint],
) -> OverlayGeometry:
    """``tails[path][bone]``: the bone tail's world positions over ``frames`` for each of
    ``PATHS`` (missing paths are skipped). Each constrained bone's paths become segments;
    the solved path under each bell is a layer of its own ("span"); targets and the solved
    tail at each constraint frame are points."""
    frames = np.asarray(frames, float)
    bones = sorted({con.bone for con in constraints})
    geometry = OverlayGeometry()
    for path in PATHS:
        parts = [
            segments(tails[path][bone]) for bone in bones if path in tails and bone in tails[path]
        ]
        geometry.lines[path] = np.concatenate(parts) if parts else np.zeros((0, 3))
    solved = tails.get("after", {})
    spans, targets, contacts = [], [], []
    for con in constraints:
        if con.bone in solved:
            spans.append(segments(solved[con.bone], in_span(frames, con)))
            contacts.append(_at_frame(frames, solved[con.bone], con.frame))
        if con.target is not None:
            targets.append(np.asarray(con.target, float))
    geometry.lines["span"] = np.concatenate(spans) if spans else np.zeros((0, 3))
    geometry.points["target"] = np.array(targets).reshape(-1, 3)
    geometry.points["contact"] = np.array(contacts).reshape(-1, 3)
    return geometry


def _at_frame(frames: np.ndarray, points: np.ndarray, frame: float) -> np.ndarray:
    """``points`` linearly interpolated at ``frame`` (held at the ends)."""
    return np.array([np.interp(frame, frames, points[:, k]) for k in range(3)])


def timeline_geometry(
    constraints: list[OverlayConstraint], bottom: float, top: float
) -> dict[str, np.ndarray]:
    """2D geometry in (frame, y) view coordinates: ``spans`` (two triangles per bell span,
    ``[6n, 2]``), ``lines`` (each constraint frame, ``[2n, 2]``) and ``active`` (the active
    constraint's frame line)."""
    rects, lines, active = [], [], []
    for con in constraints:
        start, end = con.span
        rects += [
            (start, bottom),
            (end, bottom),
            (end, top),
            (start, bottom),
            (end, top),
            (start, top),
        ]
        line = [(con.frame, bottom), (con.frame, top)]
        (active if con.active else lines).extend(line)
    return {
        "spans": np.array(rects, float).reshape(-1, 2),
        "lines": np.array(lines, float).reshape(-1, 2),
        "active": np.array(active, float).reshape(-1, 2),
    }
