"""KD engine tables for ``make bench``: accuracy against a fine integration, and speed over
windows and rig sizes (the targets in docs/performance.md)."""

from __future__ import annotations

import time
import tracemalloc

import numpy as np

from bench.timing import best_time
from ikd_addon.dynamics.simulation import KDSettings, KDSimulator
from scripts.demo_rigs import chain_rig, punch_arm

FPS = 24.0


def accuracy_table() -> None:
    """Hand-tail error of the relaxed punch arms against the same model at 1920 Hz."""
    print("\n## KD accuracy: punch hand against 1920 Hz (window 0.5 s, no gravity, frames 0-36)")
    print(f"{'arm':<12} {'deviation':>10} {'rate':>8} {'error mm':>10} {'of dev.':>8}")
    times = np.arange(0, 37) / FPS
    for frequency, damping in ((2.0, 0.3), (5.0, 0.2)):
        scene = punch_arm(frequency=frequency, damping_ratio=damping, gravity_factor=0.0)
        ref = (
            KDSimulator(scene.rig, KDSettings(0.5, substep_hz=1920.0))
            .evaluate(scene.trajectory, times)
            .tail[:, 2]
        )
        kin = KDSimulator(scene.rig, KDSettings(0.0)).evaluate(scene.trajectory, times).tail
        deviation = float(np.max(np.linalg.norm(ref - kin[:, 2], axis=-1)))
        for rate in (0.0, 24.0, 48.0, 96.0, 240.0):
            sim = KDSimulator(scene.rig, KDSettings(0.5, substep_hz=rate, frame_rate=FPS))
            got = sim.evaluate(scene.trajectory, times).tail[:, 2]
            error = float(np.max(np.linalg.norm(got - ref, axis=-1)))
            label = f"auto {1.0 / sim.plan.chains[0].dt:.0f}" if rate == 0.0 else f"{rate:.0f}"
            print(
                f"{frequency:.0f} Hz / {damping:<4} {deviation * 1e3:>8.0f}mm {label:>8} "
                f"{error * 1e3:>10.4f} {100 * error / deviation:>7.3f}%"
            )


def speed_table(frames: int = 250) -> None:
    """KD evaluation of every frame (what a bake computes) over windows and rig sizes."""
    print(
        f"\n## KD evaluation speed: {frames} frames, chains of 10 bones, automatic rate,"
        " best of 3"
    )
    print(f"{'bones':>6} {'window':>7} {'rate':>6} {'ms':>9} {'ns/bone-frame-window':>21}")
    times = np.arange(frames) / FPS
    for bones in (60, 100, 400):
        rig, trajectory = chain_rig(bones // 10, 10)
        for window in (8, 12, 24, 48):
            if bones == 400 and window == 48:
                continue  # about a minute on two cores; the trend is linear
            sim = KDSimulator(rig, KDSettings(window / FPS, frame_rate=FPS))
            seconds = best_time(
                3 if bones < 400 else 1, lambda s=sim, t=trajectory: s.evaluate(t, times)
            )
            rate = 1.0 / sim.plan.chains[0].dt
            per = seconds / (bones * frames * window) * 1e9
            print(f"{bones:>6} {window:>7} {rate:>6.0f} {seconds * 1e3:>9.1f} {per:>21.0f}")


def hair_point(chains: int = 100, depth: int = 10, frames: int = 1000, window: int = 8) -> None:
    """The hair rig: many long chains over a long shot, with the peak memory it takes."""
    rig, trajectory = chain_rig(chains, depth)
    sim = KDSimulator(rig, KDSettings(window / FPS, frame_rate=FPS))
    times = np.arange(frames) / FPS
    tracemalloc.start()
    start = time.perf_counter()
    sim.evaluate(trajectory, times)
    seconds = time.perf_counter() - start
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(
        f"\n## Hair rig: {chains * depth} dynamic bones ({chains} chains of {depth}) x {frames}"
        f" frames, window {window} frames"
    )
    print(f"KD evaluation {seconds:.1f} s, peak numpy memory {peak / 2**30:.2f} GiB")


def main(hair: bool = True) -> None:
    accuracy_table()
    speed_table()
    if hair:
        hair_point()
