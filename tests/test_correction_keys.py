"""Tier 1: the keys written for a correction play the corrected trajectory, and only there."""

from __future__ import annotations

import numpy as np
import pytest
from curve_rigs import FPS, trajectory

from ikd_addon.errors import FCurveError
from ikd_addon.keys.correction_keys import corrected_keys, merged_intervals
from ikd_addon.numerics.rotations import quat_angle_between
from ikd_addon.solver.bells import Bell
from ikd_addon.solver.correction import BellTerm, Correction

pytestmark = pytest.mark.core


def punch_correction() -> Correction:
    """Two overlapping bells on bones 1 (quaternion) and 2 (Euler ZXY), one on bone 4 alone."""
    return Correction(
        [
            BellTerm(
                Bell(15 / FPS, 6 / FPS), (1, 2), np.array([[0.2, -0.1, 0.15], [0.05, 0.3, 0.1]])
            ),
            BellTerm(Bell(19 / FPS, 5 / FPS), (2,), np.array([[-0.1, 0.05, 0.2]])),
            BellTerm(Bell(30 / FPS, 4 / FPS, shape="GAUSS"), (4,), np.array([[0.1, 0.1, -0.2]])),
        ]
    )


def test_merged_intervals():
    assert merged_intervals([(5.0, 9.0), (0.0, 2.0), (8.0, 12.0), (12.0, 13.0)]) == [
        (0.0, 2.0),
        (5.0, 13.0),
    ]
    assert merged_intervals([]) == []


def test_corrected_keys_play_the_corrected_trajectory():
    traj = trajectory()
    correction = punch_correction()
    new_keys = corrected_keys(traj, correction)
    touched = {path for path, _ in new_keys}
    assert touched == {traj.bones[b].rotation[0].channel.data_path for b in (1, 2, 4)}
    assert len(new_keys) == 4 + 3 + 4
    written = traj.with_keys(new_keys)
    times = np.arange(-10.0, 45.0, 0.25) / FPS
    expected = correction.apply(traj).sample(times)
    got = written.sample(times)
    error = quat_angle_between(got.rotation, expected.rotation)
    on_frames = np.arange(len(times)) % 4 == 0
    # Keys sit on whole frames: there the corrected motion is met (up to 1e-5 rad where an
    # animator's key 0.011 frames off a whole frame is kept in place), between them the
    # keys' interpolation is within 2 mrad.
    assert error[on_frames].max() < 1e-5
    assert 1e-5 < error.max() < 2e-3
    np.testing.assert_array_equal(got.location, expected.location)
    # Outside every bell's support the curves are the animator's (to rounding: a segment
    # reaching into a support is split there).
    frames = times * FPS
    outside = (frames < 9 - 1) | ((frames > 24 + 1) & (frames < 26 - 1)) | (frames > 34 + 1)
    before = traj.sample(times)
    assert quat_angle_between(got.rotation[outside], before.rotation[outside]).max() < 1e-9
    inside = (frames > 12) & (frames < 18)
    assert quat_angle_between(got.rotation[inside, 1], before.rotation[inside, 1]).min() > 0.05
    # The animator's keys are all still there, on the same frames.
    for (path, index), keys in new_keys.items():
        bone = next(b for b in traj.bones if b.rotation[0].channel.data_path == path)
        original = bone.rotation[index].keys
        assert set(original.frames) <= set(keys.frames)


def test_a_curve_with_modifiers_is_refused():
    traj = trajectory()
    curve = traj.bones[2].rotation[1]
    curve.has_modifiers = True
    with pytest.raises(FCurveError, match="modifiers"):
        corrected_keys(traj, punch_correction())
