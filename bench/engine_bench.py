"""KD engine tables for ``make bench``: accuracy against a fine integration, the kernel's numpy
calls per right-hand side, plan time, and speed over windows and rig sizes (the targets in
docs/performance.md)."""

from __future__ import annotations

import dataclasses
import time
import tracemalloc

import numpy as np

from bench.numpy_calls import count_calls, wrap
from bench.timing import best_time
from ikd_addon.dynamics import echo, integrator, simulation
from ikd_addon.dynamics.rig import Rig
from ikd_addon.dynamics.simulation import KDSettings, KDSimulator, make_plan
from ikd_addon.motion.trajectory import Trajectory
from ikd_addon.solver.constraints import Constraint
from ikd_addon.solver.solve import SolverSettings, solve
from scripts.demo_rigs import chain_rig, punch_arm

FPS = 24.0


def accuracy_table() -> None:
    """Hand-tail error of the relaxed punch arms against the same model at 1920 Hz."""
    print("\n## KD accuracy: punch hand against 1920 Hz (window 0.5 s, no gravity, frames 0-36)")
    print(f"{'arm':<12} {'deviation':>10} {'rate':>14} {'error mm':>10} {'of dev.':>8}")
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
            chain = sim.plan.chains[0]
            label = f"auto {1.0 / chain.dt:.0f} {chain.scheme}" if rate == 0.0 else f"{rate:.0f}"
            print(
                f"{frequency:.0f} Hz / {damping:<4} {deviation * 1e3:>8.0f}mm {label:>14} "
                f"{error * 1e3:>10.4f} {100 * error / deviation:>7.3f}%"
            )


def _integrator_arguments(sim: KDSimulator, trajectory: Trajectory, times: np.ndarray) -> tuple:
    """The arguments the simulator hands the integrator for its first group."""
    seen = []
    inner = simulation.integrate

    def grab(*args):
        seen.append(args)
        return inner(*args)

    simulation.integrate = grab
    try:
        sim.evaluate(trajectory, times, workers=1)
    finally:
        simulation.integrate = inner
    return seen[0]


def rhs_calls(rig: Rig, trajectory: Trajectory, frames: int = 5) -> tuple[float, float]:
    """Numpy calls per right-hand side (the RK4 step's own calls shared out over its four),
    without and with index operations, for ``frames`` windows of half a second."""
    sim = KDSimulator(rig, KDSettings(12 / FPS, frame_rate=FPS))
    params, *rest = _integrator_arguments(sim, trajectory, np.arange(frames) / FPS)
    counted = dataclasses.replace(
        params,
        **{
            f.name: wrap(getattr(params, f.name))
            for f in dataclasses.fields(params)
            if isinstance(getattr(params, f.name), np.ndarray)
        },
    )
    counter, _ = count_calls(integrator.integrate, counted, *rest)
    per = 4 * params.steps
    return counter.calls / per, counter.total / per


def calls_table() -> None:
    """The kernel's fixed cost: numpy calls per right-hand side by chain depth."""
    print("\n## Numpy calls per right-hand side (2 chains per rig, RK4 step's calls included)")
    print(f"{'rig':<18} {'calls':>7} {'with indexing':>14}")
    for depth in (1, 2, 3, 4, 5, 6, 8, 10):
        rig, trajectory = chain_rig(2, depth)
        calls, total = rhs_calls(rig, trajectory)
        print(f"{f'depth {depth}':<18} {calls:>7.1f} {total:>14.1f}")
    scene = punch_arm()
    calls, total = rhs_calls(scene.rig, scene.trajectory)
    print(f"{'punch arm (3)':<18} {calls:>7.1f} {total:>14.1f}")


def _clear_plan_caches() -> None:
    clear = getattr(echo, "clear_cache", None)
    if clear is not None:
        clear()


def plan_table() -> None:
    """make_plan time (best of 5): cold (caches cleared) and warm (a rebuild of the same rig)."""
    print("\n## Plan time (make_plan, best of 5)")
    print(f"{'rig':<34} {'window':>8} {'cold ms':>9} {'warm ms':>9} {'windows s':>10}")
    punch = punch_arm().rig
    rigs = (
        ("punch arm (3 bones)", punch),
        ("10 chains x 10 bones", chain_rig(10, 10)[0]),
        ("100 chains x 10 bones (hair)", chain_rig(100, 10)[0]),
    )
    for name, rig in rigs:
        for label, settings in (
            ("auto", KDSettings(0.0, auto_window=True, frame_rate=FPS)),
            ("8 frames", KDSettings(8 / FPS, frame_rate=FPS)),
        ):

            def cold(r=rig, s=settings):
                _clear_plan_caches()
                return make_plan(r, s)

            cold_s = best_time(5, cold)
            warm_s = best_time(5, lambda r=rig, s=settings: make_plan(r, s))
            windows = sorted({round(c.window, 4) for c in make_plan(rig, settings).chains})
            shown = ",".join(f"{w:g}" for w in windows)
            print(f"{name:<34} {label:>8} {cold_s * 1e3:>9.1f} {warm_s * 1e3:>9.1f} {shown:>10}")


def auto_window_bake(frames: int = 250) -> None:
    """What a bake of 100 dynamic bones computes at the automatic window: plan and every frame."""
    rig, trajectory = chain_rig(10, 10)
    times = np.arange(frames) / FPS
    settings = KDSettings(0.0, auto_window=True, frame_rate=FPS)

    def bake():
        _clear_plan_caches()
        return KDSimulator(rig, settings).evaluate(trajectory, times)

    seconds = best_time(5, bake)
    sim = KDSimulator(rig, settings)
    print(
        f"\n## Bake at the automatic window: 100 dynamic bones (10 x 10) x {frames} frames,"
        f" window {sim.window * FPS:.0f} frames, rate {1.0 / sim.plan.chains[0].dt:.0f} Hz,"
        f" best of 5: {seconds * 1e3:.0f} ms (plan included)"
    )


def fixed_cost_table() -> None:
    """Small batches, where numpy's per-call cost dominates: what a solve and a preview frame
    cost in the core at the automatic window (plan included, its caches cleared)."""
    print("\n## Fixed costs at the automatic window (core, best of 5, plan included)")
    print(f"{'what':<58} {'ms':>8}")
    auto = KDSettings(0.0, auto_window=True, frame_rate=FPS)
    scene = punch_arm(frequency=2.0, damping_ratio=0.3)
    con = Constraint("Hand", "LOCATION", scene.contact_time, 8 / FPS, chain_length=2)

    def punch_solve():
        _clear_plan_caches()
        return solve(KDSimulator(scene.rig, auto), scene.trajectory, [con], SolverSettings())

    seconds = best_time(5, punch_solve)
    print(f"{'punch solve, relaxed 2 Hz / 0.3 arm, width 8':<58} {seconds * 1e3:>8.1f}")
    stiff = punch_arm(frequency=5.0, damping_ratio=0.2)
    stiff_con = Constraint("Hand", "LOCATION", stiff.contact_time, 8 / FPS, chain_length=2)

    def stiff_solve():
        _clear_plan_caches()
        sim = KDSimulator(stiff.rig, auto)
        return solve(sim, stiff.trajectory, [stiff_con], SolverSettings())

    seconds = best_time(5, stiff_solve)
    what = "punch solve, stiff 5 Hz / 0.2 arm (ETDRK4), width 8"
    print(f"{what:<58} {seconds * 1e3:>8.1f}")
    rig, trajectory = chain_rig(6, 10)

    def frame():
        _clear_plan_caches()
        return KDSimulator(rig, auto).evaluate(trajectory, np.array([100 / FPS]))

    seconds = best_time(5, frame)
    print(f"{'one frame, 60 dynamic bones (6 chains of 10), uncached':<58} {seconds * 1e3:>8.1f}")
    sim = KDSimulator(rig, auto)
    seconds = best_time(5, lambda: sim.evaluate(trajectory, np.array([100 / FPS])))
    print(f"{'one frame, 60 dynamic bones, plan made':<58} {seconds * 1e3:>8.1f}")


def speed_table(frames: int = 250) -> None:
    """KD evaluation of every frame (what a bake computes) over windows and rig sizes."""
    print(
        f"\n## KD evaluation speed: {frames} frames, chains of 10 bones, automatic rate,"
        " best of 5 (400 bones: one run)"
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
                5 if bones < 400 else 1, lambda s=sim, t=trajectory: s.evaluate(t, times)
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
    calls_table()
    plan_table()
    fixed_cost_table()
    auto_window_bake()
    speed_table()
    if hair:
        hair_point()
