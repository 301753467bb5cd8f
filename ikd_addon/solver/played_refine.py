"""Close the gap between the correction the solver meant and the one Blender plays.

The solver assumes a correction of a bone's keys turns its played rotation by the same amount.
Where a constraint at partial influence, an IK chain or action blending stands between the keys
and the pose, only part of it arrives (an IK at influence 0.5 passes about half). ``realize``
writes the keys and reads back what Blender plays; Gauss-Newton steps on that, with the
solver's Jacobians updated from every measured step (Broyden), learn the real gain in a couple
of rounds. A round is kept only if it lowers the worst error, so the result is never worse.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..dynamics.simulation import KDSimulator
from ..motion.trajectory import Trajectory
from .correction import BellTerm, Correction
from .solve import SolveReport, SolverSettings, _damped_step, constraint_residuals


def _copy(correction: Correction) -> Correction:
    return Correction([BellTerm(t.bell, t.bones, t.amplitude.copy()) for t in correction.terms])


def _flat(correction: Correction, members: list[list[int]]) -> list[np.ndarray]:
    out, index = [], 0
    for group in members:
        terms = correction.terms[index : index + len(group)]
        index += len(group)
        out.append(np.concatenate([t.amplitude.ravel() for t in terms]) if terms else np.zeros(0))
    return out


def _with(correction: Correction, members: list[list[int]], flats: list[np.ndarray]) -> Correction:
    out = _copy(correction)
    index = 0
    for group, flat in zip(members, flats, strict=True):
        off = 0
        for term in out.terms[index : index + len(group)]:
            size = term.amplitude.size
            term.amplitude = flat[off : off + size].reshape(term.amplitude.shape).copy()
            off += size
        index += len(group)
    return out


def refine_played(
    sim: KDSimulator,
    report: SolveReport,
    correction: Correction,
    realize: Callable[[Correction], Trajectory],
    settings: SolverSettings,
    played: Trajectory | None = None,
    rounds: int = 6,
) -> tuple[Correction, np.ndarray, Trajectory]:
    """The correction whose played trajectory meets the constraints best, its errors and
    that trajectory. ``played``: what ``realize(correction)`` gives, if already known."""
    constraints = [r.constraint for r in report.results]
    targets = report.targets
    tol = np.array([settings.tolerance(c.kind) for c in constraints])
    members = [m for m, _ in report.jacobians]
    jacobians = [jac.copy() for _, jac in report.jacobians]
    scales = [
        np.repeat([1.0 / settings.tolerance(constraints[i].kind) for i in m], 3) for m in members
    ]

    def measure(trajectory: Trajectory) -> tuple[np.ndarray, list[np.ndarray]]:
        """Errors and each group's scaled residuals, from one evaluation."""
        raw = constraint_residuals(sim, trajectory, constraints, targets, settings)
        res = [raw[list(m)].ravel() * s for m, s in zip(members, scales, strict=True)]
        return np.linalg.norm(raw, axis=-1), res

    best = correction
    best_played = played if played is not None else realize(best)
    best_errors, best_res = measure(best_played)
    for _ in range(rounds):
        if np.all(best_errors <= tol):
            break
        amplitudes = _flat(best, members)
        steps = [
            (_damped_step(j, r, 0.0) if j.size else np.zeros(a.size))
            for j, r, a in zip(jacobians, best_res, amplitudes, strict=True)
        ]
        trial = _with(best, members, [a + s for a, s in zip(amplitudes, steps, strict=True)])
        trial_played = realize(trial)
        trial_errors, trial_res = measure(trial_played)
        for k, (step, r0, r1) in enumerate(zip(steps, best_res, trial_res, strict=True)):
            norm = float(step @ step)
            if norm > 0.0 and jacobians[k].size:
                jacobians[k] += np.outer(r1 - r0 - jacobians[k] @ step, step) / norm
        if np.max(trial_errors / tol) < np.max(best_errors / tol):
            best, best_played, best_errors, best_res = trial, trial_played, trial_errors, trial_res
    return best, best_errors, best_played
