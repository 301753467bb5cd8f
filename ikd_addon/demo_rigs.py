"""Procedural rigs and motions shared by the demo, the benchmark and the tests."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .rig import Rig
from .rotations import quat_from_rotvec, quat_multiply
from .trajectory import FunctionTrajectory, PoseSamples

PUNCH_FPS = 24.0


def smoothstep(x: np.ndarray) -> np.ndarray:
    """C2 ease from 0 to 1 over [0, 1], held outside."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


@dataclass
class PunchScene:
    """A 3-bone arm keyed to punch forward; contact (full extension) at ``contact_time``."""

    rig: Rig
    trajectory: FunctionTrajectory
    contact_time: float
    fps: float
    frame_range: tuple[int, int]


# Key poses (rotation vectors, radians): chambered, extended at contact, recovered.
_UPPER = np.array([[-0.9, 0.0, 0.35], [0.25, 0.0, -0.05], [-0.3, 0.0, 0.2]])
_FORE = np.array([[-1.9, 0.0, 0.0], [-0.45, 0.0, 0.0], [-1.2, 0.0, 0.0]])
_HAND = np.array([[0.5, 0.0, 0.0], [0.0, 0.0, 0.0], [0.3, 0.0, 0.0]])
_KEY_FRAMES = (2.0, 12.0, 24.0)


def punch_arm(
    frequency: float = 5.0,
    damping_ratio: float = 0.5,
    gravity_factor: float = 1.0,
    scale: float = 1.0,
    fps: float = PUNCH_FPS,
) -> PunchScene:
    """The punch used throughout: upper arm, forearm and hand, all dynamic and keyed."""
    names = ("UpperArm", "Forearm", "Hand")
    length = np.array([0.30, 0.28, 0.09]) * scale
    offsets = np.array([[0.0, 0.0, 1.4], [0.0, 0.30, 0.0], [0.0, 0.28, 0.0]]) * scale
    rig = Rig(
        names=names,
        parents=np.array([-1, 0, 1]),
        rest_rotation=np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)),
        rest_offset=offsets,
        length=length,
        dynamic=np.ones(3, bool),
        keyed=np.ones(3, bool),
        frequency=frequency,
        damping_ratio=damping_ratio,
        gravity_factor=gravity_factor,
    )
    key_times = np.array(_KEY_FRAMES) / PUNCH_FPS
    poses = np.stack((_UPPER, _FORE, _HAND), axis=1)  # [key, bone, 3]

    def motion(times: np.ndarray) -> PoseSamples:
        t = np.asarray(times, float)
        a = smoothstep((t - key_times[0]) / (key_times[1] - key_times[0]))[..., None, None]
        b = smoothstep((t - key_times[1] - 2.0 / PUNCH_FPS) / (key_times[2] - key_times[1]))
        b = b[..., None, None]
        rv = poses[0] * (1 - a) + poses[1] * a
        rv = rv * (1 - b) + poses[2] * b
        rot = quat_from_rotvec(rv)
        loc = np.zeros((*t.shape, 3, 3))
        return PoseSamples(rot, loc)

    return PunchScene(rig, FunctionTrajectory(3, motion), key_times[1], fps, (0, 36))


def chain_rig(
    chains: int,
    depth: int,
    frequency: float = 3.0,
    damping_ratio: float = 0.5,
    bone_length: float = 0.1,
) -> tuple[Rig, FunctionTrajectory]:
    """``chains`` dynamic chains of ``depth`` bones under one keyed root that swings and moves."""
    names = ["Root"]
    parents = [-1]
    offsets = [[0.0, 0.0, 1.0]]
    rest = [[1.0, 0.0, 0.0, 0.0]]
    for c in range(chains):
        angle = 2.0 * np.pi * c / max(chains, 1)
        tilt = quat_from_rotvec(np.array([0.0, 0.0, angle]))
        for d in range(depth):
            names.append(f"Chain{c}.{d}")
            parents.append(0 if d == 0 else len(names) - 2)
            offsets.append([0.0, 0.1 if d == 0 else bone_length, 0.0])
            rest.append(tilt if d == 0 else [1.0, 0.0, 0.0, 0.0])
    count = len(names)
    dynamic = np.ones(count, bool)
    dynamic[0] = False
    keyed = np.zeros(count, bool)
    keyed[0] = True
    rig = Rig(
        names=tuple(names), parents=np.array(parents), rest_rotation=np.array(rest),
        rest_offset=np.array(offsets), length=np.full(count, bone_length), dynamic=dynamic,
        keyed=keyed, frequency=frequency, damping_ratio=damping_ratio, gravity_factor=1.0,
    )

    def motion(times: np.ndarray) -> PoseSamples:
        t = np.asarray(times, float)
        rot = np.zeros((*t.shape, count, 4))
        rot[..., 0] = 1.0
        swing = 0.6 * np.sin(2.0 * np.pi * 0.8 * t)
        rot[..., 0, :] = quat_multiply(
            quat_from_rotvec(np.stack((0.0 * t, 0.0 * t, swing), -1)),
            quat_from_rotvec(np.stack((0.3 * np.sin(2.0 * np.pi * 1.3 * t), 0.0 * t, 0.0 * t),
                                      -1)),
        )
        loc = np.zeros((*t.shape, count, 3))
        loc[..., 0, 1] = 0.4 * np.sin(2.0 * np.pi * 0.5 * t)
        return PoseSamples(rot, loc)

    return rig, FunctionTrajectory(count, motion)
