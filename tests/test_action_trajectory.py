"""Tier 1: sampling an action's curves into poses (``ikd_addon.motion.action_trajectory``)."""

from __future__ import annotations

import numpy as np
import pytest
from curve_rigs import FPS, trajectory

from ikd_addon.fcurves import FCurveKeys, evaluate
from ikd_addon.motion.action_trajectory import ActionTrajectory, ChannelCurve, evaluate_channels
from ikd_addon.numerics import rotation_modes as rm

pytestmark = pytest.mark.core


class LiveCurve:
    """Stands in for a curve the model cannot represent: evaluated through its own method."""

    def __init__(self, keys: FCurveKeys, offset: float) -> None:
        self.keys, self.offset, self.calls = keys, offset, 0

    def evaluate(self, frame: float) -> float:
        self.calls += 1
        return float(evaluate(self.keys, [frame])[0]) + self.offset


def bone_by_bone(traj: ActionTrajectory, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    frames = times * FPS
    rot = np.stack(
        [
            rm.channels_to_quaternion(
                bone.mode, np.stack([c.evaluate(frames) for c in bone.rotation], -1)
            )
            for bone in traj.bones
        ],
        -2,
    )
    loc = np.stack(
        [np.stack([c.evaluate(frames) for c in bone.location], -1) for bone in traj.bones], -2
    )
    return rot, loc


def test_sample_is_each_channel_evaluated_and_each_bone_converted_on_its_own():
    traj = trajectory()
    times = np.linspace(-0.5, 2.0, 60).reshape(3, 20)
    pose = traj.sample(times)
    rot, loc = bone_by_bone(traj, times)
    assert pose.rotation.shape == (3, 20, 6, 4)
    np.testing.assert_allclose(pose.rotation, rot, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(pose.location, loc)
    # The unkeyed bone holds its static channel values (Euler XYZ 0.1 rad about each axis).
    np.testing.assert_allclose(
        pose.rotation[:, :, 3],
        np.broadcast_to(rm.channels_to_quaternion("XYZ", np.full(3, 0.1)), (3, 20, 4)),
        atol=1e-15,
    )
    assert [b.keyed for b in traj.bones] == [True, True, True, False, True, True]


def test_rotation_values_are_the_channels_of_each_bone():
    traj = trajectory()
    frames = np.linspace(-10.0, 40.0, 17)
    values = traj.rotation_values([4, 0, 1], frames)
    for b, v in zip([4, 0, 1], values, strict=True):
        expected = np.stack([evaluate(c.keys, frames) for c in traj.bones[b].rotation], -1)
        np.testing.assert_array_equal(v, expected)
    np.testing.assert_array_equal(
        traj.channel_values(2, frames), traj.rotation_values([2], frames)[0]
    )


def test_a_curve_the_model_cannot_represent_is_evaluated_through_its_own_curve():
    traj = trajectory()
    assert traj.thread_safe
    keyed = traj.bones[0].location[1]
    live = LiveCurve(keyed.keys, offset=0.25)
    traj.bones[0].location[1] = ChannelCurve(keyed.channel, keyed.keys, live, use_blender=True)
    assert not traj.thread_safe
    frames = np.arange(5.0)
    values = evaluate_channels(traj.bones[0].location, frames)
    assert live.calls == len(frames)
    np.testing.assert_array_equal(values[1], evaluate(keyed.keys, frames) + 0.25)
    np.testing.assert_array_equal(values[0], evaluate(traj.bones[0].location[0].keys, frames))


def test_with_keys_replaces_only_the_named_channels():
    traj = trajectory()
    old = traj.bones[2].rotation[1]
    traj.bones[2].rotation[1] = ChannelCurve(old.channel, old.keys, old.fcurve, has_modifiers=True)
    new_keys = FCurveKeys.from_points([0.0, 30.0], [0.5, -0.5])
    replaced = traj.with_keys({(old.channel.data_path, 1): new_keys})
    frames = np.linspace(0.0, 30.0, 7)
    np.testing.assert_array_equal(
        replaced.channel_values(2, frames)[:, 1], evaluate(new_keys, frames)
    )
    assert replaced.bones[2].rotation[1].has_modifiers
    np.testing.assert_array_equal(
        traj.channel_values(2, frames)[:, 1], evaluate(old.keys, frames)
    )  # the source is unchanged
    for b in (0, 1, 3, 4, 5):
        np.testing.assert_array_equal(
            replaced.channel_values(b, frames), traj.channel_values(b, frames)
        )
    np.testing.assert_array_equal(
        replaced.channel_values(2, frames)[:, [0, 2]], traj.channel_values(2, frames)[:, [0, 2]]
    )
