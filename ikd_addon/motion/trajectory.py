"""Kinematic trajectories: the keyed local pose of every bone as a function of time (seconds).

The simulation only asks a trajectory for samples at given times, so analytic motions, sampled
arrays and F-curves (evaluated on the Blender side) all plug in the same way.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass
class PoseSamples:
    """Local poses: ``rotation [T, B, 4]`` (w, x, y, z) and ``location [T, B, 3]``.

    ``object_rotation [T, 4]`` and ``object_location [T, 3]``, when given, are the armature
    object's world placement at each sample (an animated armature object): its world motion
    then drives the dynamics. Without them the rig's fixed world placement is used.
    ``dynamics [T, B, 3]``, when given, are keyed dynamics settings per bone and sample
    (frequency in Hz, damping ratio, gravity factor): tension and relaxation over the shot.
    """

    rotation: np.ndarray
    location: np.ndarray
    object_rotation: np.ndarray | None = None
    object_location: np.ndarray | None = None
    dynamics: np.ndarray | None = None

    def with_pose(self, rotation: np.ndarray, location: np.ndarray) -> PoseSamples:
        """The same samples (object placement and settings included) with other poses."""
        return PoseSamples(
            rotation, location, self.object_rotation, self.object_location, self.dynamics
        )


class Trajectory(Protocol):
    """Anything that gives the keyed local pose at many times at once."""

    bone_count: int

    def sample(self, times: np.ndarray) -> PoseSamples: ...


@dataclass
class FunctionTrajectory:
    """A trajectory from a vectorised function ``times -> PoseSamples``."""

    bone_count: int
    function: Callable[[np.ndarray], PoseSamples]

    def sample(self, times: np.ndarray) -> PoseSamples:
        samples = self.function(np.asarray(times, dtype=float))
        return samples.with_pose(
            np.asarray(samples.rotation, float), np.asarray(samples.location, float)
        )


@dataclass
class SampledTrajectory:
    """Uniform samples ``start + k * step`` interpolated with Catmull-Rom, held at the ends.

    Quaternions are interpolated componentwise in a sign-continuous sequence and renormalised.
    ``object_rotation [K, 4]`` / ``object_location [K, 3]`` (optional) sample the armature
    object's world placement the same way.
    """

    start: float
    step: float
    rotation: np.ndarray
    location: np.ndarray
    object_rotation: np.ndarray | None = None
    object_location: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.rotation = _sign_continuous(np.array(self.rotation, dtype=float))
        self.location = np.asarray(self.location, dtype=float)
        if self.object_rotation is not None:
            self.object_rotation = _sign_continuous(np.array(self.object_rotation, float))
            self.object_location = np.asarray(self.object_location, dtype=float)

    @property
    def bone_count(self) -> int:
        return self.rotation.shape[1]

    def sample(self, times: np.ndarray) -> PoseSamples:
        times = np.asarray(times, dtype=float)
        n = len(self.rotation)
        x = np.clip((times - self.start) / self.step, 0.0, n - 1.0)
        i1 = np.minimum(np.floor(x).astype(int), n - 2) if n > 1 else np.zeros_like(x, int)
        u = x - i1
        i0, i2, i3 = np.maximum(i1 - 1, 0), np.minimum(i1 + 1, n - 1), np.minimum(i1 + 2, n - 1)

        def spline(v: np.ndarray) -> np.ndarray:
            w = u.reshape(u.shape + (1,) * (v.ndim - 1))
            p0, p1, p2, p3 = v[i0], v[i1], v[i2], v[i3]
            return 0.5 * (
                2.0 * p1
                + (p2 - p0) * w
                + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * w * w
                + (3.0 * p1 - p0 - 3.0 * p2 + p3) * w * w * w
            )

        rot = spline(self.rotation)
        rot /= np.linalg.norm(rot, axis=-1, keepdims=True)
        if self.object_rotation is None:
            return PoseSamples(rot, spline(self.location))
        obj = spline(self.object_rotation)
        obj /= np.linalg.norm(obj, axis=-1, keepdims=True)
        return PoseSamples(rot, spline(self.location), obj, spline(self.object_location))


def _sign_continuous(q: np.ndarray) -> np.ndarray:
    """Quaternion samples along axis 0 with each sign picked to continue the previous one."""
    for k in range(1, len(q)):
        flip = np.sum(q[k] * q[k - 1], axis=-1) < 0.0
        q[k, flip] *= -1.0
    return q
