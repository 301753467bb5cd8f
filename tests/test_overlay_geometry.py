"""Tier 1: what the viewport and timeline overlays draw, computed without Blender."""

from __future__ import annotations

import numpy as np
import pytest

from ikd_addon.overlay_geometry import (
    OverlayConstraint,
    segments,
    timeline_geometry,
    viewport_geometry,
)

pytestmark = pytest.mark.core


def test_segments_pair_consecutive_points_and_respect_the_mask():
    points = np.arange(12, dtype=float).reshape(4, 3)
    out = segments(points)
    assert out.shape == (6, 3)
    np.testing.assert_array_equal(out[0], points[0])
    np.testing.assert_array_equal(out[1], points[1])
    np.testing.assert_array_equal(out[4], points[2])
    np.testing.assert_array_equal(out[5], points[3])
    kept = segments(points, np.array([False, True, True, True]))
    assert kept.shape == (4, 3)
    np.testing.assert_array_equal(kept[0], points[1])
    assert segments(points[:1]).shape == (0, 3)


def test_viewport_geometry_layers():
    frames = np.arange(0.0, 21.0)
    line = np.stack([frames, np.zeros_like(frames), np.zeros_like(frames)], axis=1)
    tails = {
        "kinematic": {"Hand": line},
        "before": {"Hand": line + np.array([0.0, 0.0, 1.0])},
        "after": {"Hand": line + np.array([0.0, 0.0, 2.0]), "Other": line},
    }
    con = OverlayConstraint("Hand", 10.0, 4.0, 2.0, target=(10.0, 0.0, 2.0))
    geometry = viewport_geometry(frames, tails, [con])
    for path in ("kinematic", "before", "after"):
        assert geometry.lines[path].shape == (40, 3), "20 segments of the one constrained bone"
    np.testing.assert_allclose(geometry.lines["before"][:, 2], 1.0)
    span = geometry.lines["span"]
    assert span.shape == (12, 3), "frames 6 to 12: six segments under the bell"
    assert span[:, 0].min() == 6.0 and span[:, 0].max() == 12.0
    np.testing.assert_allclose(geometry.points["target"], [[10.0, 0.0, 2.0]])
    np.testing.assert_allclose(geometry.points["contact"], [[10.0, 0.0, 2.0]])
    assert geometry.segment_count == 66


def test_contact_point_between_frames_and_missing_paths():
    frames = np.array([0.0, 1.0, 2.0])
    path = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    con = OverlayConstraint("B", 1.5, 1.0)
    geometry = viewport_geometry(frames, {"after": {"B": path}}, [con])
    np.testing.assert_allclose(geometry.points["contact"], [[2.0, 0.0, 0.0]])
    assert geometry.lines["kinematic"].shape == (0, 3)
    assert geometry.points["target"].shape == (0, 3)


def test_timeline_geometry_spans_and_active_line():
    cons = [OverlayConstraint("A", 12.0, 8.0), OverlayConstraint("B", 30.0, 4.0, 10.0, active=True)]
    out = timeline_geometry(cons, 0.0, 5.0)
    assert out["spans"].shape == (12, 2)
    assert out["spans"][:6, 0].min() == 4.0 and out["spans"][:6, 0].max() == 20.0
    assert out["spans"][6:, 0].min() == 26.0 and out["spans"][6:, 0].max() == 40.0
    np.testing.assert_allclose(out["lines"], [[12.0, 0.0], [12.0, 5.0]])
    np.testing.assert_allclose(out["active"], [[30.0, 0.0], [30.0, 5.0]])
    empty = timeline_geometry([], 0.0, 1.0)
    assert all(v.shape[0] == 0 for v in empty.values())
