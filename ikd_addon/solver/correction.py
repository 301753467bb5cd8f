"""Bell-shaped corrections of the keyed trajectory: ``K'(t) = K(t) * exp(sum_c B_c(t) a_c)``."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..motion.trajectory import PoseSamples, Trajectory
from ..numerics.rotations import quat_from_rotvec, quat_multiply
from .bells import Bell


@dataclass
class BellTerm:
    """One bell and the rotation-vector amplitude it carries on each corrected bone."""

    bell: Bell
    bones: tuple[int, ...]
    amplitude: np.ndarray  # [len(bones), 3] radians

    def support(self) -> tuple[float, float]:
        return self.bell.support


@dataclass
class Correction:
    """All bell terms of a solve; ``rotvec`` gives the local offset per bone at any time."""

    terms: list[BellTerm] = field(default_factory=list)

    @property
    def bones(self) -> list[int]:
        return sorted({b for term in self.terms for b in term.bones})

    def rotvec(self, times: np.ndarray, bone_count: int) -> np.ndarray:
        """Summed correction rotation vectors ``[T, B, 3]`` at ``times``."""
        times = np.asarray(times, float)
        out = np.zeros((*times.shape, bone_count, 3))
        for term in self.terms:
            weight = term.bell(times)[..., None]
            for k, bone in enumerate(term.bones):
                out[..., bone, :] += weight * term.amplitude[k]
        return out

    def bone_support(self, bone: int) -> list[tuple[float, float]]:
        """Time intervals (seconds) where the bone's correction is non-zero."""
        return [term.support() for term in self.terms if bone in term.bones]

    def apply(self, trajectory: Trajectory) -> CorrectedTrajectory:
        return CorrectedTrajectory(trajectory, self)


@dataclass
class CorrectedTrajectory:
    """The keyed trajectory with a correction composed on the local rotations."""

    base: Trajectory
    correction: Correction

    @property
    def bone_count(self) -> int:
        return self.base.bone_count

    def sample(self, times: np.ndarray) -> PoseSamples:
        samples = self.base.sample(times)
        if not self.correction.terms:
            return samples
        rv = self.correction.rotvec(times, self.bone_count)
        return samples.with_pose(
            quat_multiply(samples.rotation, quat_from_rotvec(rv)), samples.location
        )


def apply_variants(
    base: PoseSamples, bell_values: np.ndarray, amplitudes: np.ndarray
) -> PoseSamples:
    """Many corrected variants of one sampled trajectory at once.

    ``bell_values [C, T]`` are the bells at the sample times, ``amplitudes [P, C, B, 3]`` the
    per-variant amplitudes; returns rotation ``[P, T, B, 4]`` and location ``[P, T, B, 3]``.
    """
    variants = amplitudes.shape[0]
    rot = np.empty((variants, *base.rotation.shape))
    rot[...] = base.rotation[None]
    # Only corrected bones are composed (a real rig has many bones and few corrected ones);
    # the others keep their samples unchanged.
    bones = np.flatnonzero(np.any(amplitudes != 0.0, axis=(0, 1, 3)))
    if bones.size:
        rv = np.einsum("ct,pcbx->ptbx", bell_values, amplitudes[:, :, bones])
        rot[:, :, bones] = quat_multiply(base.rotation[None, :, bones], quat_from_rotvec(rv))
    loc = np.broadcast_to(base.location[None], (variants, *base.location.shape))
    return base.with_pose(rot, loc)
