"""How many frames a key-edit refill computes at once, from what computing frames has cost.

A batch of KD frames costs a fixed part (a window simulation costs its steps, batched or not)
plus a part per frame, so a few big batches refill faster than many small ones: measured at
60 bones, 74 frames took 0.41 s in one batch and 0.61 s in 16-frame chunks. But a batch holds
the interface while it runs, so it is only as big as fits the budget, and never so small that
its fixed part is more than a quarter of it (where one frame alone nearly fills the budget,
small batches would only repeat the fixed part and hold the interface as long). The costs are
learnt from
the batches the preview runs (the visible frame alone, the range at build, each refill): with
two batch sizes seen, a line through the latest of each; with one, that batch's cost with a
cautious share per frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

# Before two batch sizes are measured: each frame beyond the first is taken to cost this share
# of a one-frame batch (measured about 0.1 at 60 bones; the margin keeps a first guess short).
PRIOR_FRAME_SHARE = 0.25
# Frames per batch when nothing has been measured yet.
UNMEASURED_BATCH = 16
# The largest share of a batch's time its fixed part may take.
MAX_FIXED_SHARE = 0.25


@dataclass
class RefillCost:
    """Measured batch costs of one cached object: the latest seconds per batch size."""

    seconds: dict[int, float] = field(default_factory=dict)

    def record(self, frames: int, seconds: float) -> None:
        if frames > 0 and math.isfinite(seconds) and seconds >= 0.0:
            self.seconds[frames] = seconds

    def fixed_and_per_frame(self) -> tuple[float, float] | None:
        """The cost line ``fixed + per_frame * n`` (seconds), or None before any batch."""
        if not self.seconds:
            return None
        small = min(self.seconds)
        large = max(self.seconds)
        if large == small:
            t = self.seconds[small]
            per_frame = t / (1.0 / PRIOR_FRAME_SHARE + small - 1.0)
            return max(t - small * per_frame, 0.0), per_frame
        slope = (self.seconds[large] - self.seconds[small]) / (large - small)
        per_frame = max(slope, 0.0)
        return max(self.seconds[small] - small * per_frame, 0.0), per_frame

    def estimate(self, frames: int) -> float | None:
        line = self.fixed_and_per_frame()
        return None if line is None else line[0] + line[1] * frames

    def batch(self, dirty: int, budget: float) -> int:
        """Frames to compute next of ``dirty``: all of them if the estimate fits ``budget``
        (seconds, raised to four times the fixed part), else as many as fit, at least one."""
        if dirty <= 0:
            return 0
        line = self.fixed_and_per_frame()
        if line is None:
            return min(dirty, UNMEASURED_BATCH)
        fixed, per_frame = line
        budget = max(budget, fixed / MAX_FIXED_SHARE)
        if fixed + per_frame * dirty <= budget:
            return dirty
        if per_frame <= 0.0:
            return 1
        return int(min(dirty, max(1, math.floor((budget - fixed) / per_frame))))
