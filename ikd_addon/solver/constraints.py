"""IKD constraints: what the animator asks the KD motion to hit, and when."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConstraintError
from .bells import SHAPES, check_widths, width_after_of

KINDS = ("POSE", "LOCATION", "VELOCITY")


@dataclass
class Constraint:
    """One target for the KD motion of ``bone`` at ``time`` (seconds).

    ``target`` is a world position (LOCATION, default: where the keys put the tail), a world
    velocity (VELOCITY, default zero) or a local rotation quaternion (POSE, default: the keyed
    rotation). ``width``/``width_after`` (seconds) shape the correction bell; ``chain_length``
    counts keyed ancestors that are corrected too. ``velocity_step`` is the time between the
    visible frames used to measure velocity (one frame).
    """

    bone: str | int
    kind: str
    time: float
    width: float
    width_after: float = 0.0
    shape: str = "POLY"
    chain_length: int = 0
    target: np.ndarray | None = None
    velocity_step: float = 1.0 / 24.0
    name: str = ""

    def validate(self) -> None:
        label = self.name or str(self.bone)
        if self.kind not in KINDS:
            raise ConstraintError(f"Constraint '{label}': unknown kind '{self.kind}'")
        if self.shape not in SHAPES:
            raise ConstraintError(f"Constraint '{label}': unknown shape '{self.shape}'")
        if not (np.isfinite(self.time)):
            raise ConstraintError(f"Constraint '{label}': the frame is not a number")
        check_widths(self.width, self.width_after, f"Constraint '{label}'")
        if self.chain_length < 0:
            raise ConstraintError(f"Constraint '{label}': the chain length cannot be negative")
        if not (np.isfinite(self.velocity_step) and self.velocity_step > 0.0):
            raise ConstraintError(f"Constraint '{label}': the velocity step must be positive")
        if self.target is not None:
            target = np.asarray(self.target, float)
            expected = 4 if self.kind == "POSE" else 3
            if target.shape != (expected,) or not np.all(np.isfinite(target)):
                raise ConstraintError(
                    f"Constraint '{label}': the target must be {expected} finite numbers"
                )

    @property
    def support(self) -> tuple[float, float]:
        return self.time - self.width, self.time + width_after_of(self.width, self.width_after)

    @property
    def query_times(self) -> np.ndarray:
        """Times whose KD state this constraint measures."""
        if self.kind == "VELOCITY":
            h = self.velocity_step
            return np.array([self.time - h, self.time + h])
        return np.array([self.time])
