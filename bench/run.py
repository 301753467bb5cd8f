"""IKD benchmark: run with ``make bench``. Prints the tables of docs/performance.md.

Core tables (numpy only): the paper's convergence table, the target grid, solve time per width,
the six hard punches, KD evaluation time. With ``--blender`` (the default when bpy imports) it
adds the Blender-side timings from bench/blender_bench.py.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench import conditioning_bench, engine_bench, limits_bench  # noqa: E402
from bench.timing import best_of  # noqa: E402
from ikd_addon.dynamics.simulation import KDSettings, KDSimulator  # noqa: E402
from ikd_addon.solver.constraints import Constraint  # noqa: E402
from ikd_addon.solver.solve import SolverSettings, solve  # noqa: E402
from scripts.demo_rigs import (  # noqa: E402
    HARD_PUNCH_WINDOW,
    HARD_PUNCHES,
    hard_punch_chain,
    punch_arm,
)

FPS = 24.0
WIDTHS = (4, 8, 12, 16, 20, 24)
TOLERANCE = 1e-5  # metres: 1e-3 cm


def punch_setup():
    scene = punch_arm()
    sim = KDSimulator(scene.rig, KDSettings(5.0 / FPS))
    return scene, sim


def convergence_table(dampings: tuple[float, ...] = (1.0, 0.8)) -> None:
    """The paper's table: iterations and error per iteration for each width and damping."""
    scene, sim = punch_setup()
    print("\n## Punch convergence (3-bone arm, one LOCATION constraint, error in cm)")
    print(f"{'damping':>8} {'width':>5} {'iters':>5} {'status':>11}  error per iteration (cm)")
    for damping in dampings:
        settings = SolverSettings(
            tolerance_location=TOLERANCE, step_damping=damping, max_iterations=12
        )
        for width in WIDTHS:
            con = Constraint("Hand", "LOCATION", scene.contact_time, width / FPS, chain_length=2)
            report = solve(sim, scene.trajectory, [con], settings)
            errors = " ".join(f"{e * 100:.1e}" for e in report.error_history)
            print(
                f"{damping:>8.1f} {width:>5} {report.iterations:>5} {report.status:>11}  "
                f"{errors}"
            )


def target_grid() -> None:
    scene, sim = punch_setup()
    kin = KDSimulator(scene.rig, KDSettings(0.0))
    contact = scene.rig.to_world(kin.evaluate(scene.trajectory, [scene.contact_time]).tail[0, 2])
    settings = SolverSettings(tolerance_location=TOLERANCE, max_iterations=6)
    offsets = np.array([-0.15, -0.1, -0.05, 0.0, 0.05, 0.1, 0.15])
    print(
        "\n## Target grid: error (cm) after at most 6 iterations, width 8 frames;"
        " targets offset in x (columns) and z (rows) from the keyed contact point;"
        " '*' = not met (UNREACHABLE)"
    )
    print(f"{'dz/dx':>8} " + " ".join(f"{dx * 100:>+9.0f}" for dx in offsets))
    worst_reachable = 0.0
    shoulder = scene.rig.to_world(scene.rig.rest_offset[0])
    reach = float(np.sum(scene.rig.length))
    missed = []
    for dz in offsets[::-1]:
        cells = []
        for dx in offsets:
            target = contact + np.array([dx, 0.0, dz])
            con = Constraint(
                "Hand", "LOCATION", scene.contact_time, 8 / FPS, chain_length=2, target=target
            )
            report = solve(sim, scene.trajectory, [con], settings)
            error = report.results[0].error
            if report.status == "CONVERGED":
                worst_reachable = max(worst_reachable, error)
                cells.append(f"{error * 100:>9.1e}")
            else:
                cells.append(f"{error * 100:>8.1e}*")
                missed.append(np.linalg.norm(target - shoulder) / reach)
        print(f"{dz * 100:>+8.0f} " + " ".join(cells))
    print(f"worst converged error: {worst_reachable * 100:.1e} cm")
    if missed:
        print(
            f"targets not met lie at {min(missed):.3f} to {max(missed):.3f} of the arm's full"
            " reach from the shoulder (the straight-arm edge of the workspace)"
        )


def solve_times() -> None:
    scene, sim = punch_setup()
    settings = SolverSettings(tolerance_location=TOLERANCE)
    print("\n## Punch solve time (best of 5)")
    print(f"{'width':>5} {'ms':>8} {'iters':>5} {'window sims':>11}")
    for width in WIDTHS:
        con = Constraint("Hand", "LOCATION", scene.contact_time, width / FPS, chain_length=2)
        seconds, report = best_of(5, lambda c=con: solve(sim, scene.trajectory, [c], settings))
        print(
            f"{width:>5} {seconds * 1e3:>8.1f} {report.iterations:>5} "
            f"{report.window_simulations:>11}"
        )


class SimulationClock:
    """Time spent in a simulator's batched evaluations (the rest of a solve is planning)."""

    def __init__(self, sim: KDSimulator) -> None:
        self.seconds = 0.0
        self.batches = 0
        inner = sim.evaluate_variants

        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - start
                self.batches += 1

        sim.evaluate_variants = timed


def hard_punches(widths: tuple[float, ...] = (0.25, 0.4, 0.1), repeats: int = 3) -> None:
    """The six loose, fast punches: iterations, final error and time per width."""
    settings = SolverSettings(max_iterations=10)
    print(
        "\n## Hard punches (window 0.5 s, no gravity, LOCATION on the hand, whole arm"
        " corrected; target: 1e-4 m within 8 iterations at 0.25 and 0.4 s, hopeless"
        " widths flagged within 4; time best of 3)"
    )
    print(
        f"{'rig':<28} {'miss cm':>7} {'width s':>7} {'status':>11} {'iters':>5} "
        f"{'error mm':>9} {'ms':>6} {'sim ms':>6} {'batches':>7}  message"
    )
    for name, build in HARD_PUNCHES.items():
        scene = build()
        sim = KDSimulator(scene.rig, KDSettings(HARD_PUNCH_WINDOW))
        clock = SimulationClock(sim)
        for width in widths:
            con = Constraint(
                "Hand", "LOCATION", scene.contact_time, width, chain_length=hard_punch_chain(scene)
            )
            best, sim_part, report = float("inf"), 0.0, None
            for _ in range(repeats):
                clock.seconds, clock.batches = 0.0, 0
                start = time.perf_counter()
                report = solve(sim, scene.trajectory, [con], settings)
                took = time.perf_counter() - start
                if took < best:
                    best, sim_part = took, clock.seconds
            result = report.results[0]
            print(
                f"{name:<28} {result.initial_error * 100:>7.1f} {width:>7.2f} "
                f"{report.status:>11} {report.iterations:>5} {result.error * 1e3:>9.4f} "
                f"{best * 1e3:>6.0f} {sim_part * 1e3:>6.0f} {clock.batches:>7}  "
                f"{result.message}"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--core-only", action="store_true", help="skip the Blender timings")
    parser.add_argument(
        "--no-hair",
        action="store_true",
        help="skip the 1,000-bone x 1,000-frame hair rig (about a minute)",
    )
    args = parser.parse_args()
    print("# IKD benchmark")
    convergence_table()
    target_grid()
    solve_times()
    hard_punches()
    engine_bench.main(hair=not args.no_hair)
    conditioning_bench.conditioning_table()
    limits_bench.estimate_table()
    if not args.core_only:
        try:
            import bpy  # noqa: F401
        except ImportError:
            print("\n(bpy not importable: Blender timings skipped)")
            return
        from bench import blender_bench, collider_bench, overlay_bench, rigs_bench

        blender_bench.main()
        rigs_bench.main()
        limits_bench.refusal_table()
        overlay_bench.main()
        collider_bench.main()


if __name__ == "__main__":
    main()
