"""What a window simulation will cost before it runs: memory and time from the plan alone.

A window of 10,000 frames or a substep rate of a megahertz is a typing slip, not a shot: run
as asked it holds Blender for minutes and can take gigabytes. Every operation therefore
estimates its cost from the plan (each chain group's step count and size) and the batch it
will run, and refuses beyond a stated budget with the figures, before anything changes.

The model follows what ``simulation.evaluate_plan`` allocates and runs:

- memory: the per-window index arrays (``[windows, samples per window]``: the sample times,
  their unique inverse, the flat indices) and the per-sample arrays of every variant
  (keyed samples, forward kinematics, the packed kinematic rows and their rates);
- time: each RK4 stage costs a fixed overhead per integration block and per dynamic level
  (numpy calls) plus a cost per bone-window, and sampling the keys a cost per bone-sample.

The constants were fitted on the development machine (2 cores; docs/limits.md, "The budget");
``make bench`` prints the estimate beside the measured figures. An estimate is good to a
factor of about two, which is what a refusal needs.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .integrator import BLOCK_ELEMENTS
from .simulation import KDPlan

# Bytes per element of the per-window index arrays (several int64/float64 arrays alive at once).
BYTES_PER_WINDOW_SAMPLE = 64.0
# Bytes per sample and bone of every variant (keyed samples, kinematics) and per sample and
# dynamic bone (the packed kinematic rows, their contiguous copy and the rate stencils).
BYTES_PER_BONE_SAMPLE = 330.0
BYTES_PER_DYNAMIC_SAMPLE = 420.0
# Seconds per RK4 stage and integration block, per dynamic level of a stage, per bone-window
# of a stage, and per bone-sample of the keys.
SECONDS_PER_STAGE = 500e-6
SECONDS_PER_LEVEL = 200e-6
SECONDS_PER_BONE_STAGE = 1.1e-6
SECONDS_PER_BONE_SAMPLE = 2.0e-6

GIB = float(2**30)


@dataclass(frozen=True)
class Budget:
    """The most one operation may take: peak memory (bytes) and time (seconds).

    Frames of a long shot may take longer in all, as long as each frame costs no more than
    ``seconds / reference_frames`` (a 10-second shot at 24 fps within the time budget): a big
    rig over a long shot is work, a window of 10,000 frames is a slip.
    """

    memory: float = 2.0 * GIB
    seconds: float = 60.0
    reference_frames: int = 250

    @property
    def seconds_per_frame(self) -> float:
        return self.seconds / self.reference_frames

    def allows(self, estimate: Estimate) -> bool:
        return estimate.memory <= self.memory and estimate.seconds <= self.seconds

    def allows_frames(self, estimate: Estimate, frames: int) -> bool:
        """For ``frames`` frames: within the memory, and within the time or the time a frame."""
        return estimate.memory <= self.memory and (
            estimate.seconds <= self.seconds or estimate.seconds <= self.seconds_per_frame * frames
        )

    def describe(self) -> str:
        return f"{_bytes(self.memory)} and {_seconds(self.seconds)}"

    def describe_frames(self) -> str:
        return (
            f"{_bytes(self.memory)} and {_seconds(self.seconds)}, or"
            f" {_seconds(self.seconds_per_frame)} a frame"
        )


@dataclass(frozen=True)
class Estimate:
    """Peak memory (bytes) and time (seconds) of an operation, and the windows it simulates."""

    memory: float
    seconds: float
    windows: int

    def describe(self) -> str:
        return f"{_bytes(self.memory)} and {_seconds(self.seconds)}"

    def then(self, other: Estimate) -> Estimate:
        """This and then ``other``: the larger peak, the sum of the times."""
        return Estimate(
            max(self.memory, other.memory),
            self.seconds + other.seconds,
            self.windows + other.windows,
        )


NOTHING = Estimate(0.0, 0.0, 0)


def _bytes(value: float) -> str:
    if value >= 0.1 * GIB:
        return f"{value / GIB:.1f} GB"
    return f"{value / 2**20:.0f} MB"


def _seconds(value: float) -> str:
    if value >= 120.0:
        return f"{value / 60.0:.0f} min"
    if value >= 1.0:
        return f"{value:.0f} s"
    return f"{value * 1e3:.0f} ms"


def samples_per_window(plan: KDPlan) -> int:
    """Sample times one query reads: itself and every group's half-step grid."""
    return 1 + sum(2 * g.params.steps + 1 for g in plan.groups)


def unique_samples(plan: KDPlan, queries: int, span: float) -> float:
    """Distinct sample times of ``queries`` queries spread over ``span`` seconds: windows
    that overlap share the samples of their common half-step grid."""
    if not plan.groups:
        return float(queries)
    spread = queries
    for g in plan.groups:
        half = 0.5 * g.params.dt
        spread += (span + g.window) / half + 1.0
    return float(min(queries * samples_per_window(plan), spread))


def batch_estimate(plan: KDPlan, queries: int, span: float = 0.0, variants: int = 1) -> Estimate:
    """One ``evaluate`` call: ``queries`` times spread over ``span`` seconds, on each of
    ``variants`` trajectory variants (the solver's finite differences); with colliders, as if
    every window came near one (the collider-free pass and then the contacts)."""
    if queries <= 0 or variants <= 0:
        return NOTHING
    if plan.touching is not None:
        free = batch_estimate(dataclasses.replace(plan, touching=None), queries, span, variants)
        both = free.then(batch_estimate(plan.touching, queries, span, variants))
        return Estimate(both.memory, both.seconds, free.windows)
    windows = queries * variants
    bones = plan.rig.bone_count
    dynamic = int(sum(g.members.size for g in plan.groups))
    samples = variants * unique_samples(plan, queries, span)
    memory = BYTES_PER_WINDOW_SAMPLE * windows * samples_per_window(plan) + samples * (
        BYTES_PER_BONE_SAMPLE * bones + BYTES_PER_DYNAMIC_SAMPLE * dynamic
    )
    seconds = SECONDS_PER_BONE_SAMPLE * samples * bones
    for g in plan.groups:
        members = int(g.members.size)
        per_block = max(1, BLOCK_ELEMENTS // max(members, 1))
        blocks = math.ceil(windows / per_block)
        stage = (
            blocks * (SECONDS_PER_STAGE + SECONDS_PER_LEVEL * len(g.params.levels))
            + SECONDS_PER_BONE_STAGE * windows * members
        )
        seconds += 4 * g.params.steps * stage
    return Estimate(memory, seconds, windows if plan.groups else 0)


def chunk_size(plan: KDPlan, frames: int, fps: float, budget: Budget) -> int:
    """The most frames one batch may hold within the memory budget (0: not even one)."""

    def fits(count: int) -> bool:
        return batch_estimate(plan, count, (count - 1) / fps).memory <= budget.memory

    if frames <= 0 or fits(frames):
        return max(frames, 0)
    if not fits(1):
        return 0
    low, high = 1, frames
    while high - low > 1:
        middle = (low + high) // 2
        low, high = (middle, high) if fits(middle) else (low, middle)
    return low


def frames_estimate(plan: KDPlan, frames: int, fps: float, budget: Budget) -> Estimate:
    """``frames`` consecutive frames (a bake, the preview's range) in batches that fit the
    memory budget."""
    size = chunk_size(plan, frames, fps, budget)
    if size == 0:
        return batch_estimate(plan, 1)
    full, rest = divmod(frames, size)
    one = batch_estimate(plan, size, (size - 1) / fps)
    total = Estimate(one.memory, one.seconds * full, one.windows * full)
    return total.then(batch_estimate(plan, rest, (rest - 1) / fps)) if rest else total


def solve_estimate(
    plan: KDPlan, queries: int, unknowns: int, max_iterations: int, span: float = 0.0
) -> Estimate:
    """The most a solve can take: its first Jacobian (``unknowns + 1`` variants of the
    ``queries`` constraint times), then per iteration two trial steps and a Jacobian refresh
    (``unknowns + 2`` variants), and a few single evaluations (targets, the written keys)."""
    first = batch_estimate(plan, queries, span, unknowns + 1)
    step = batch_estimate(plan, queries, span, unknowns + 2)
    single = batch_estimate(plan, queries, span)
    total = first
    for _ in range(max(max_iterations, 0)):
        total = total.then(step)
    for _ in range(4):
        total = total.then(single)
    return total


def refusal(
    task: str,
    estimate: Estimate,
    budget: Budget,
    settings: str,
    bound: str = "about",
    frames: int = 0,
    advice: str = "",
) -> str:
    """The message of a refused operation: what it would take, the budget, what to change
    (``bound``: "about", or "up to" for a solve that may stop early; ``frames``: a task over
    that many frames, which the budget allows by the frame too; ``advice``: what to change,
    in the words of the settings the caller has)."""
    if frames:
        cost = (
            f"{estimate.describe()}, {_seconds(estimate.seconds / frames)} a frame"
            f" ({estimate.windows} window simulations)"
        )
        limit = budget.describe_frames()
    else:
        cost = f"{estimate.describe()} ({estimate.windows} window simulations)"
        limit = budget.describe()
    advice = advice or (
        "shorten the window (or use the automatic window) or lower the substep rate"
        " (0 = automatic)"
    )
    return f"{task} with {settings} would take {bound} {cost}; the budget is {limit}: {advice}"
