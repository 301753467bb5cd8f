"""Conditioning of deep chains: how far a baked rotation channel moves when the armature is
moved by 1 mm or 60 m (docs/physics.md, "Deep chains"). Roundoff only changes there; a
well-conditioned model keeps it at roundoff."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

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


if __name__ == "__main__":
    conditioning_table()
