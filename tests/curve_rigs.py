"""Trajectories of F-curve keys for the core tests: six bones in mixed rotation modes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ikd_addon.fcurves import FCurveKeys
from ikd_addon.motion.action_trajectory import ActionTrajectory, BoneCurves, ChannelCurve
from ikd_addon.numerics import rotation_modes as rm

FPS = 24.0
MODES = ["XYZ", "QUATERNION", "ZXY", "XYZ", "AXIS_ANGLE", "QUATERNION"]


@dataclass(frozen=True)
class Channel:
    bone: str
    prop: str
    index: int

    @property
    def data_path(self) -> str:
        return f'pose.bones["{self.bone}"].{self.prop}'


def random_keys(rng: np.random.Generator, default: float) -> FCurveKeys:
    frames = np.cumsum(rng.uniform(2.0, 9.0, 5)) - 4.0
    return FCurveKeys.from_points(
        frames,
        rng.normal(default, 0.4, 5),
        interpolation=rng.choice(["BEZIER", "LINEAR"], 5),
        extrapolation="LINEAR",
        default_value=default,
    )


def trajectory(seed: int = 3, unkeyed_bone: int = 3) -> ActionTrajectory:
    """Six bones in mixed rotation modes (bones of one mode not next to each other); one bone
    without keys holds its static pose."""
    rng = np.random.default_rng(seed)
    bones = []
    for b, mode in enumerate(MODES):
        name = f"B{b}"
        prop = rm.data_path(mode)
        rest = {"QUATERNION": [1.0, 0.0, 0.0, 0.0], "AXIS_ANGLE": [0.0, 0.0, 1.0, 0.0]}.get(
            mode, [0.0, 0.0, 0.0]
        )
        rotation, location = [], []
        for i in range(rm.channel_count(mode)):
            keyed = b != unkeyed_bone
            keys = random_keys(rng, rest[i]) if keyed else FCurveKeys.empty(rest[i] + 0.1)
            rotation.append(ChannelCurve(Channel(name, prop, i), keys, object() if keyed else None))
        for i in range(3):
            location.append(
                ChannelCurve(Channel(name, "location", i), random_keys(rng, 0.0), object())
            )
        bones.append(BoneCurves(name, mode, rotation, location))
    return ActionTrajectory(bones, FPS)
