"""Writes ``kd_reference.npz``: KD poses from the engine as it was before the constant-call kernel
(commit 31e4cd0), so that the kernel can be checked against it (test_kernel_reference.py).

Run from ``tests/``: ``../.venv-core/bin/python data/make_kd_reference.py``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE.parents[1]))

from kd_reference_cases import CASES  # noqa: E402


def main() -> None:
    arrays = {}
    for name, (sim, trajectory, times) in CASES.items():
        pose = sim().evaluate(trajectory, times, workers=1)
        arrays[f"{name}.rotation"] = pose.rotation
        arrays[f"{name}.tail"] = pose.tail
    np.savez_compressed(HERE / "kd_reference.npz", **arrays)


if __name__ == "__main__":
    main()
