"""IKD on shape keys: bells on the keyed values so the KD values meet SHAPE constraints.

A shape key's KD value is linear in its keyed values (scalar_kd.py), so the KD value at each
constraint frame is an affine function of the bell amplitudes: one batch of window simulations
(the uncorrected values and one unit bell per constraint) gives it exactly, and one linear
solve meets every target. The amplitudes are capped; a target that needs more says so, and a
correction that would miss by more than the uncorrected motion is never kept.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConstraintError
from ..solver import status as st
from ..solver.bells import Bell
from .scalar_kd import ScalarSamples, ScalarSimulator, ScalarTrajectory

# Largest bell amplitude (shape key values usually run 0 to 1).
MAX_AMPLITUDE = 4.0


@dataclass(frozen=True)
class ShapeConstraint:
    """The KD value of ``shape_key`` at ``time`` (seconds) equals ``target`` (None: its keyed
    value there), corrected by a bell of ``width`` (and ``width_after``) seconds."""

    shape_key: str
    time: float
    width: float
    width_after: float = 0.0
    shape: str = "POLY"
    target: float | None = None

    def bell(self) -> Bell:
        if not (np.isfinite(self.time) and np.isfinite(self.width)):
            raise ConstraintError(f"Shape key '{self.shape_key}': frame and width must be finite")
        return Bell(self.time, self.width, self.width_after, self.shape)


@dataclass
class ShapeCorrection:
    """Bells added to keyed values: ``(channel, bell, amplitude)``."""

    terms: list[tuple[int, Bell, float]] = field(default_factory=list)

    def offset(self, times: np.ndarray, channels: int) -> np.ndarray:
        """The added values [T, C] at ``times`` (seconds)."""
        times = np.asarray(times, float)
        out = np.zeros((*times.shape, channels))
        for channel, bell, amplitude in self.terms:
            out[..., channel] += amplitude * bell(times)
        return out

    def apply(self, trajectory: ScalarTrajectory) -> ScalarTrajectory:
        return CorrectedValues(trajectory, self)


@dataclass
class CorrectedValues:
    """A scalar trajectory with a correction added to its keyed values."""

    base: ScalarTrajectory
    correction: ShapeCorrection

    @property
    def channel_count(self) -> int:
        return self.base.channel_count

    def sample(self, times: np.ndarray) -> ScalarSamples:
        s = self.base.sample(times)
        value = np.asarray(s.value, float) + self.correction.offset(times, self.channel_count)
        return ScalarSamples(value, s.inertia_head, s.inertia_rotation, s.dynamics)


@dataclass
class ShapeResult:
    constraint: ShapeConstraint
    status: str
    error: float
    initial_error: float
    iterations: int
    message: str = ""


@dataclass
class ShapeSolveReport:
    status: str
    results: list[ShapeResult]
    correction: ShapeCorrection
    time_seconds: float
    window_simulations: int
    message: str = ""

    @property
    def iterations(self) -> int:
        return max((r.iterations for r in self.results), default=0)


def solve_shapes(
    sim: ScalarSimulator,
    trajectory: ScalarTrajectory,
    constraints: list[ShapeConstraint],
    tolerance: float = 1e-4,
) -> ShapeSolveReport:
    """Meet every SHAPE constraint with one bell each, never worse than doing nothing."""
    started = time.perf_counter()
    runs = sim.simulations_run
    if not constraints:
        raise ConstraintError("No shape key constraint to solve")
    channels = [sim.channels.index(c.shape_key) for c in constraints]
    bells = [c.bell() for c in constraints]
    times = np.array([c.time for c in constraints])
    keyed = np.asarray(trajectory.sample(times).value, float)
    targets = np.array(
        [
            keyed[i, ch] if c.target is None else float(c.target)
            for i, (c, ch) in enumerate(zip(constraints, channels, strict=True))
        ]
    )
    if not np.all(np.isfinite(targets)):
        raise ConstraintError("A shape key target is NaN or infinite")
    n = len(constraints)

    def sampler(t: np.ndarray) -> ScalarSamples:
        base = trajectory.sample(t)
        value = np.repeat(np.asarray(base.value, float)[None], n + 1, axis=0)
        for j, (ch, bell) in enumerate(zip(channels, bells, strict=True)):
            value[j + 1, :, ch] += bell(t)
        return ScalarSamples(value, base.inertia_head, base.inertia_rotation, base.dynamics)

    variant = np.repeat(np.arange(n + 1), n)
    values = sim.evaluate_variants(sampler, variant, np.tile(times, n + 1))
    kd = values.reshape(n + 1, n, -1)[:, np.arange(n), channels]  # [variant, constraint]
    base = kd[0]
    response = (kd[1:] - base[None]).T  # [constraint i, bell j]
    same = np.equal.outer(channels, channels)
    response = np.where(same, response, 0.0)
    amplitudes = np.linalg.lstsq(response, targets - base, rcond=None)[0]
    capped = np.abs(amplitudes) > MAX_AMPLITUDE
    amplitudes = np.clip(amplitudes, -MAX_AMPLITUDE, MAX_AMPLITUDE)
    correction = ShapeCorrection(
        [(ch, bell, float(a)) for ch, bell, a in zip(channels, bells, amplitudes, strict=True)]
    )
    corrected = sim.evaluate(correction.apply(trajectory), times)[np.arange(n), channels]
    initial = np.abs(base - targets)
    error = np.abs(corrected - targets)
    message = ""
    if np.any(error > initial + 1e-12):
        correction, error = ShapeCorrection(), initial
        message = (
            "the correction would miss by more than the uncorrected motion, so nothing"
            " was written: widen the bell"
        )
    results = []
    for i, con in enumerate(constraints):
        status = st.from_error(float(error[i]), tolerance)
        hint = message
        if status != st.CONVERGED and not hint:
            hint = (
                "needs a wider bell (the correction is at its limit)"
                if capped[i]
                else "other constraints on the same shape key pull against it"
            )
        results.append(
            ShapeResult(
                con,
                status,
                float(error[i]),
                float(initial[i]),
                1,
                hint if status != st.CONVERGED else "",
            )
        )
    overall = st.combined(r.status for r in results)
    return ShapeSolveReport(
        overall,
        results,
        correction,
        time.perf_counter() - started,
        sim.simulations_run - runs,
        message,
    )
