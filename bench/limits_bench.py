"""Budget tables for ``make bench``: the estimate beside the measured cost, and how fast a
setting beyond the budget is refused (issue 10: a 10,000-frame window was accepted)."""

from __future__ import annotations

import time
import tracemalloc

import numpy as np

from ikd_addon.dynamics import budget
from ikd_addon.dynamics.simulation import KDSettings, KDSimulator
from ikd_addon.motion.trajectory import PoseSamples
from scripts.demo_rigs import chain_rig, punch_arm

FPS = 24.0


def _variants(trajectory, count: int):
    def sample(times):
        s = trajectory.sample(times)
        return PoseSamples(
            np.repeat(np.asarray(s.rotation)[None], count, 0),
            np.repeat(np.asarray(s.location)[None], count, 0),
        )

    return sample


def _measure(sim, trajectory, frames: int, variants: int) -> tuple[float, int]:
    """Best of two wall times, and the numpy peak (one more run under tracemalloc)."""
    times = np.tile(3.0 + np.arange(frames) / FPS, variants)
    variant = np.repeat(np.arange(variants), frames)
    sampler = _variants(trajectory, variants)
    best = float("inf")
    for _ in range(2):
        start = time.perf_counter()
        sim.evaluate_variants(sampler, variant, times)
        best = min(best, time.perf_counter() - start)
    tracemalloc.start()
    sim.evaluate_variants(sampler, variant, times)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return best, peak


def estimate_table() -> None:
    print("\n## Budget: estimate against measured (one evaluation, best of 2, numpy peak)")
    print(f"{'case':<44} {'est. s':>7} {'meas. s':>8} {'est. MB':>8} {'meas. MB':>9}")
    punch = punch_arm(frequency=5.0, damping_ratio=0.5)
    chains = chain_rig(6, 10)
    cases = (
        ("punch 3 bones, window 100, 37 frames", punch.rig, punch.trajectory, 100, 37, 1),
        ("punch 3 bones, window 400, 37 frames", punch.rig, punch.trajectory, 400, 37, 1),
        ("punch, window 100, solver batch of 10", punch.rig, punch.trajectory, 100, 1, 10),
        ("60 dynamic bones, window 24, 250 frames", *chains, 24, 250, 1),
        ("60 dynamic bones, window 24, batch of 20 x 2", *chains, 24, 2, 20),
    )
    for label, rig, trajectory, window, frames, variants in cases:
        sim = KDSimulator(rig, KDSettings(window / FPS, frame_rate=FPS))
        est = budget.batch_estimate(sim.plan, frames, (frames - 1) / FPS, variants)
        seconds, peak = _measure(sim, trajectory, frames, variants)
        print(
            f"{label:<44} {est.seconds:>7.2f} {seconds:>8.2f} {est.memory / 2**20:>8.0f}"
            f" {peak / 2**20:>9.0f}"
        )


def refusal_table() -> None:
    """The issue's case through the operators: how long a refusal takes, what it says."""
    import bpy

    from scripts.batch import ensure_extension
    from scripts.scenes import aim_hand, punch_scene

    ensure_extension()
    print("\n## Budget refusals: the punch (37 frames) with a 10,000-frame window")
    print(f"{'operator':<10} {'refused in':>11}  message")
    for name in ("bake", "solve"):
        obj = punch_scene()
        aim_hand(obj, [0.02, 0.0, -0.02])
        obj.ikd.window = 10_000
        start = time.perf_counter()
        try:
            getattr(bpy.ops.ikd, name)()
            message = "ACCEPTED"
        except RuntimeError as exc:
            message = str(exc).strip().removeprefix("Error: ")
        seconds = time.perf_counter() - start
        print(f"{name:<10} {seconds * 1e3:>8.0f} ms  {message}")
