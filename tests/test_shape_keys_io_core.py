"""Tier 1: shape key values from F-curve keys, the keys that carry a SHAPE correction, and
keyed bone settings sampled from curves (numpy only)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from ikd_addon.dynamics.simulation import KDSettings
from ikd_addon.fcurves import FCurveKeys, evaluate
from ikd_addon.motion.action_trajectory import ActionTrajectory, ChannelCurve
from ikd_addon.numerics.rotations import quat_from_rotvec
from ikd_addon.shapes.scalar_kd import ScalarChannels, ScalarSimulator
from ikd_addon.shapes.shape_correction_keys import corrected_shape_keys
from ikd_addon.shapes.shape_solver import ShapeConstraint, solve_shapes
from ikd_addon.shapes.shape_trajectory import ShapeKeyTrajectory, inertia_motion

pytestmark = pytest.mark.core

FPS = 24.0


@dataclass(frozen=True)
class Channel:
    bone: str
    prop: str = "value"
    index: int = 0

    @property
    def data_path(self) -> str:
        return f'key_blocks["{self.bone}"].value'


def smile_keys() -> FCurveKeys:
    return FCurveKeys.from_points([8.0, 18.0, 40.0, 50.0], [0.0, 1.0, 1.0, 0.0])


def face(inertia=None, settings=None) -> ShapeKeyTrajectory:
    curves = [
        ChannelCurve(Channel("Smile"), smile_keys(), object()),
        ChannelCurve(Channel("Puff"), FCurveKeys.empty(0.0), None),
    ]
    return ShapeKeyTrajectory(curves, FPS, inertia, settings)


def channels(gain: float = 0.0, keyed_range=None) -> ScalarChannels:
    return ScalarChannels(
        ("Smile", "Puff"),
        frequency=np.array([2.0, 4.0]),
        damping_ratio=np.array([0.3, 0.2]),
        inertia_gain=np.array([0.0, gain]),
        keyed_range=keyed_range,
    )


def test_values_are_the_curves_as_the_model_evaluates_them():
    frames = np.array([0.0, 10.5, 18.0, 33.0, 60.0])
    samples = face().sample(frames / FPS)
    np.testing.assert_array_equal(samples.value[:, 0], evaluate(smile_keys(), frames))
    np.testing.assert_array_equal(samples.value[:, 1], 0.0)
    assert samples.inertia_head is None and samples.dynamics is None


def test_inertia_samples_are_interpolated_between_frames_and_held_at_the_ends():
    frames = np.arange(-2.0, 30.0)
    heads = np.zeros((len(frames), 2, 3))
    heads[:, 1, 0] = 0.01 * frames  # sideways at a constant 0.24 m/s
    rotations = np.broadcast_to(quat_from_rotvec(np.zeros(3)), (len(frames), 2, 4)).copy()
    motion = inertia_motion(frames[0], FPS, heads, rotations)
    samples = face(inertia=motion).sample(np.array([3.5, 100.0]) / FPS)
    np.testing.assert_allclose(samples.inertia_head[0, 1, 0], 0.035, atol=1e-12)
    np.testing.assert_allclose(samples.inertia_head[1, 1, 0], 0.29, atol=1e-12)
    np.testing.assert_allclose(samples.inertia_rotation[..., 0], 1.0)


def test_keyed_settings_are_sampled_per_channel():
    settings = [
        [
            ChannelCurve(
                Channel("Smile", "frequency"),
                FCurveKeys.from_points([0.0, 24.0], [2.0, 6.0], interpolation="LINEAR"),
                object(),
            ),
            ChannelCurve(Channel("Smile", "damping_ratio"), FCurveKeys.empty(0.3), None),
        ],
        [
            ChannelCurve(Channel("Puff", "frequency"), FCurveKeys.empty(4.0), None),
            ChannelCurve(Channel("Puff", "damping_ratio"), FCurveKeys.empty(0.2), None),
        ],
    ]
    samples = face(settings=settings).sample(np.array([12.0]) / FPS)
    np.testing.assert_allclose(samples.dynamics[0], [[4.0, 0.3], [4.0, 0.2]], atol=1e-12)


def test_correction_keys_carry_the_solved_correction():
    trajectory = face()
    sim = ScalarSimulator(channels(), KDSettings(1.0, frame_rate=FPS))
    report = solve_shapes(sim, trajectory, [ShapeConstraint("Smile", 18.0 / FPS, 6.0 / FPS)])
    assert report.status == "CONVERGED"
    written = corrected_shape_keys(trajectory, report.correction)
    assert list(written) == [('key_blocks["Smile"].value', 0)]
    keys = written[('key_blocks["Smile"].value', 0)]
    frames = np.arange(0.0, 61.0, 0.25)
    wanted = evaluate(smile_keys(), frames) + report.correction.offset(frames / FPS, 2)[:, 0]
    got = evaluate(keys, frames)
    outside = (frames <= 12.0) | (frames >= 24.0)
    # Outside the bell the curve is the animator's (split segments agree to rounding).
    np.testing.assert_allclose(
        got[outside], evaluate(smile_keys(), frames[outside]), rtol=0.0, atol=1e-12
    )
    assert np.max(np.abs(got - wanted)) < 1e-4, "the keys follow the corrected curve"
    assert set(smile_keys().co[:, 0]) <= set(keys.co[:, 0]), "the animator's keys stay"
    replayed = trajectory.with_keys({0: keys})
    kd = sim.evaluate(replayed, np.array([18.0 / FPS]))[0, 0]
    assert abs(kd - 1.0) < 1e-4, "the written keys meet the constraint"


def test_an_unkeyed_channel_gets_a_curve_of_its_own():
    trajectory = face()
    sim = ScalarSimulator(channels(), KDSettings(1.0, frame_rate=FPS))
    report = solve_shapes(
        sim, trajectory, [ShapeConstraint("Puff", 30.0 / FPS, 6.0 / FPS, target=0.5)]
    )
    keys = corrected_shape_keys(trajectory, report.correction)[('key_blocks["Puff"].value', 0)]
    kd = sim.evaluate(trajectory.with_keys({1: keys}), np.array([30.0 / FPS]))[0, 1]
    assert abs(kd - 0.5) < 1e-4
    assert evaluate(keys, np.array([0.0, 60.0])).tolist() == [0.0, 0.0]


@dataclass(frozen=True)
class BoneChannel:
    bone: str
    prop: str
    index: int = 0

    @property
    def data_path(self) -> str:
        return f'pose.bones["{self.bone}"].{self.prop}'


def test_an_action_trajectory_samples_keyed_bone_settings():
    from curve_rigs import trajectory

    base = trajectory()
    rows = []
    for bone in base.bones:
        ramp = FCurveKeys.from_points([0.0, 24.0], [1.5, 6.0], interpolation="LINEAR")
        rows.append(
            [
                ChannelCurve(BoneChannel(bone.name, "ikd.frequency"), ramp, object()),
                ChannelCurve(
                    BoneChannel(bone.name, "ikd.damping_ratio"), FCurveKeys.empty(0.3), None
                ),
                ChannelCurve(
                    BoneChannel(bone.name, "ikd.gravity_factor"), FCurveKeys.empty(0.0), None
                ),
            ]
        )
    keyed = ActionTrajectory(base.bones, base.fps, dynamics=rows)
    samples = keyed.sample(np.array([0.0, 0.5, 2.0]))
    assert samples.dynamics.shape == (3, base.bone_count, 3)
    np.testing.assert_allclose(samples.dynamics[:, 0, 0], [1.5, 3.75, 6.0])
    np.testing.assert_array_equal(samples.rotation, base.sample(np.array([0.0, 0.5, 2.0])).rotation)
    assert base.sample(np.array([0.0])).dynamics is None
    assert keyed.with_keys({}).dynamics is rows, "corrections keep the keyed settings"
