"""Conditioning of deep chains: how far a baked rotation channel moves when the armature is
moved by 1 mm or 60 m (docs/physics.md, "Deep chains"). Roundoff only changes there; a
well-conditioned model keeps it at roundoff. Beside it, what one Wind field costs a bake
(docs/physics.md, "Force fields")."""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ikd_addon.dynamics.fields import ForceField  # noqa: E402
from ikd_addon.dynamics.simulation import KDSettings, KDSimulator  # noqa: E402
from scripts.demo_rigs import chain_rig  # noqa: E402

FPS = 24.0
TIMES = 1.0 + np.arange(48) / FPS
CASES = (
    ("10 x 3 bones, 3 Hz / 0.3", 10, 3, 0.3, {}),
    ("10 x 10 bones, 3 Hz / 0.3 (the bench's)", 10, 10, 0.3, {}),
    ("10 x 10, drag 20/s", 10, 10, 0.3, {"drag": 20.0}),
    ("10 x 10, drag 20/s, cone 0.5 rad", 10, 10, 0.3, {"drag": 20.0, "angle_limit": 0.5}),
    ("1 x 20 bones, 3 Hz / 0.6", 1, 20, 0.6, {}),
    ("1 x 20, 3 Hz / 0.6, drag 40/s, cone 0.3", 1, 20, 0.6, {"drag": 40.0, "angle_limit": 0.3}),
)


def _baked(chains: int, depth: int, damping: float, shift: float, limits: dict) -> np.ndarray:
    rig, trajectory = chain_rig(chains, depth, frequency=3.0, damping_ratio=damping)
    rig = dataclasses.replace(rig, world_translation=np.array([shift, 0.0, 0.0]), **limits)
    sim = KDSimulator(rig, KDSettings(0.0, auto_window=True, frame_rate=FPS))
    return sim.evaluate(trajectory, TIMES, workers=1).local_rotation


def conditioning_table() -> None:
    print("\n## Conditioning: largest change of a baked rotation channel (48 frames)")
    print(f"{'chains':<44} {'moved 1 mm':>11} {'moved 60 m':>11}")
    with np.errstate(over="ignore", invalid="ignore"):
        for name, chains, depth, damping, limits in CASES:
            base = _baked(chains, depth, damping, 0.0, limits)
            moved = [
                np.abs(_baked(chains, depth, damping, s, limits) - base).max()
                for s in (0.001, 60.0)
            ]
            print(f"{name:<44} {moved[0]:>11.1e} {moved[1]:>11.1e}", flush=True)


def _wind(**settings) -> ForceField:
    """A Wind field blowing along +X from (0, -1, 1), strength 8, sampled once a frame."""
    times = np.arange(0.0, 4.01, 1.0 / FPS)
    n = times.size
    return ForceField(
        "WIND",
        times,
        np.tile([0.0, -1.0, 1.0], (n, 1)),
        np.tile([1.0, 0.0, 0.0], (n, 1)),
        np.full(n, 8.0),
        **settings,
    )


def fields_table() -> None:
    print("\n## Force fields: a bake of 60 dynamic bones (6 x 10), 250 frames, best of 3")
    print(f"{'air':<44} {'seconds':>8} {'ratio':>6}")
    rig, trajectory = chain_rig(6, 10, frequency=3.0, damping_ratio=0.3)
    times = 1.0 + np.arange(250) / FPS
    cases = (
        ("no field", ()),
        ("one Wind field (flow 1, no falloff)", (_wind(flow=1.0),)),
        ("one Wind field, falloff 2, noise 0.5", (_wind(flow=1.0, power=2.0, noise=0.5),)),
    )
    base = None
    for name, fields in cases:
        sim = KDSimulator(
            dataclasses.replace(rig, force_fields=fields),
            KDSettings(0.0, auto_window=True, frame_rate=FPS),
        )
        best = float("inf")
        for _ in range(3):
            start = time.perf_counter()
            sim.evaluate(trajectory, times, workers=1)
            best = min(best, time.perf_counter() - start)
        base = base or best
        print(f"{name:<44} {best:>8.3f} {best / base:>6.2f}", flush=True)


if __name__ == "__main__":
    conditioning_table()
    fields_table()
