"""Inverse kinodynamics: bell corrections that make the KD motion meet its constraints.

Constraints whose windows overlap are solved together on their stacked, tolerance-scaled
residuals. The solver linearises in joint space: finite differences, run as one batch of window
simulations (the paper's "boost", generalised), give the Jacobian of the joints' KD rotations
at the constraint times with respect to the bell amplitudes; the kinematics from those rotations
to the targets stay exact (``joint_model``) and are minimised in an inner loop with no
simulation (``step_planner``), inside a trust region per corrected bone. Each iteration then
simulates that step and a shorter fallback in one batch, keeps the better one only if it lowers
the cost, and updates the Jacobian by a secant (Broyden) update, refreshed by finite
differences when the joints moved unlike the prediction. See docs/solver.md.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..dynamics.rig import Rig
from ..dynamics.simulation import KDSimulator
from ..motion.trajectory import Trajectory
from . import hints
from . import status as st
from .constraints import Constraint, ConstraintError
from .correction import BellTerm, Correction
from .group_solver import Group, StepSettings, solve_group

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SolverSettings:
    """Stopping rules and step control. Tolerances: metres, radians, metres per second.

    ``step_damping`` scales every step (1.0: the planned step, with its fallback; the IKD
    paper's fixed 0.8 is available). ``trust_radius`` is each corrected bone's first trust
    radius on the amplitude change (radians). ``fps`` only turns widths into frames in
    messages.
    """

    tolerance_location: float = 1e-4
    tolerance_rotation: float = 1e-4
    tolerance_velocity: float = 1e-3
    max_iterations: int = 10
    step_damping: float = 1.0
    max_amplitude: float = 1.5
    fd_step: float = 1e-6
    trust_radius: float = 1.0
    fps: float = 24.0

    def tolerance(self, kind: str) -> float:
        return {
            "LOCATION": self.tolerance_location,
            "POSE": self.tolerance_rotation,
            "VELOCITY": self.tolerance_velocity,
        }[kind]


@dataclass
class ConstraintResult:
    """Outcome for one constraint; ``error`` in the constraint's own units. ``message`` says
    what the animator can do about an unmet constraint."""

    constraint: Constraint
    status: str
    error: float
    iterations: int
    initial_error: float
    message: str = ""


@dataclass
class SolveReport:
    """What a solve did: per constraint results, per iteration errors, cost, the correction."""

    status: str
    iterations: int
    error_history: list[float]
    time_seconds: float
    window_simulations: int
    results: list[ConstraintResult]
    correction: Correction
    message: str = ""
    jacobians: list[tuple[list[int], np.ndarray]] = field(default_factory=list, repr=False)
    targets: list[np.ndarray] = field(default_factory=list, repr=False)

    def summary(self) -> str:
        worst = max((r.error for r in self.results), default=0.0)
        return st.summary(
            self.status, len(self.results), self.iterations, worst, self.time_seconds, self.message
        )


def _influence_window(sim: KDSimulator) -> float:
    """How far back (seconds) a constraint's KD state looks into the keys: the longest chain
    window."""
    return sim.window


def sample_span(constraints: list[Constraint], window: float) -> tuple[float, float]:
    """The time range (seconds) of keys a solve of ``constraints`` reads: every window that
    ends at a measured time (``window``: the longest of any chain) and every bell."""
    starts, ends = [], []
    for con in constraints:
        times = con.query_times
        starts.append(min(float(times.min()) - window, con.support[0]))
        ends.append(max(float(times.max()), con.support[1]))
    return min(starts), max(ends)


def _chain_for(rig: Rig, con: Constraint) -> tuple[int, ...]:
    """Bones whose keys a constraint corrects: the bone if keyed, plus keyed ancestors."""
    bone = rig.index(con.bone)
    chain: list[int] = [bone] if rig.keyed[bone] else []
    wanted = con.chain_length if chain else max(con.chain_length, 1)
    for anc in rig.ancestors(bone):
        if wanted <= 0:
            break
        if rig.keyed[anc]:
            chain.append(anc)
            wanted -= 1
    if not chain:
        label = con.name or rig.names[bone]
        raise ConstraintError(
            f"Constraint '{label}': bone '{rig.names[bone]}' and its ancestors have no keys to "
            "correct"
        )
    return tuple(chain)


def _groups(constraints: list[Constraint], window: float) -> list[list[int]]:
    """Indices of constraints whose corrections reach each other's windows, joined."""
    n = len(constraints)
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    spans = []
    for c in constraints:
        qt = c.query_times
        spans.append((c.support, (qt.min() - window, qt.max())))
    for i in range(n):
        for j in range(i + 1, n):
            (si, mi), (sj, mj) = spans[i], spans[j]
            reach = (si[0] < mj[1] and si[1] > mj[0]) or (sj[0] < mi[1] and sj[1] > mi[0])
            if reach:
                parent[find(i)] = find(j)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return list(groups.values())


def default_targets(
    sim: KDSimulator, trajectory: Trajectory, constraints: list[Constraint]
) -> list[np.ndarray]:
    """The targets the animator gets without setting one: the keyed tail / pose, zero speed."""
    kin = sim.kinematic()
    out = []
    for con in constraints:
        if con.target is not None:
            target = np.asarray(con.target, float)
            if con.kind == "POSE":
                target = target / np.linalg.norm(target)
            out.append(target)
            continue
        bone = sim.rig.index(con.bone)
        if con.kind == "VELOCITY":
            out.append(np.zeros(3))
            continue
        pose = kin.evaluate(trajectory, [con.time])
        if con.kind == "LOCATION":
            out.append(pose.world_tail[0, bone])
        else:
            out.append(pose.local_rotation[0, bone])
    return out


def _step_settings(settings: SolverSettings, constraints: list[Constraint]) -> StepSettings:
    return StepSettings(
        tolerances=np.array([settings.tolerance(c.kind) for c in constraints]),
        max_iterations=settings.max_iterations,
        step_damping=settings.step_damping,
        max_amplitude=settings.max_amplitude,
        fd_step=settings.fd_step,
        trust_radius=settings.trust_radius,
    )


def solve(
    sim: KDSimulator,
    trajectory: Trajectory,
    constraints: list[Constraint],
    settings: SolverSettings | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> SolveReport:
    """Solve all constraints; never returns a result worse than the uncorrected motion."""
    settings = settings or SolverSettings()
    started = time.perf_counter()
    sims_before = sim.simulations_run
    for con in constraints:
        con.validate()
    chains = [_chain_for(sim.rig, con) for con in constraints]
    targets = default_targets(sim, trajectory, constraints)
    correction = Correction()
    results: list[ConstraintResult | None] = [None] * len(constraints)
    history: list[float] = []
    iterations = 0
    jacobians = []
    for members in _groups(constraints, _influence_window(sim)):
        cons = [constraints[i] for i in members]
        step = _step_settings(settings, cons)
        group = Group(
            sim,
            trajectory,
            cons,
            [targets[i] for i in members],
            [chains[i] for i in members],
            step.tolerances,
        )
        outcome = solve_group(group, step, progress)
        correction.terms.extend(group.unknowns.terms(outcome.params))
        jacobians.append((members, outcome.jacobian))
        iterations = max(iterations, outcome.iterations)
        notes = hints.explain(group, outcome, settings)
        for k, i in enumerate(members):
            status = st.from_error(
                float(outcome.errors[k]),
                float(step.tolerances[k]),
                failed=outcome.status == st.FAILED,
            )
            results[i] = ConstraintResult(
                constraints[i],
                status,
                float(outcome.errors[k]),
                outcome.iterations,
                float(outcome.initial[k]),
                notes[k] if status != st.CONVERGED else "",
            )
        history = _merged_history(history, outcome.history)
    done = [r for r in results if r is not None]
    status = st.combined(r.status for r in done)
    message = next((f"{_label(r.constraint)}: {r.message}" for r in done if r.message), "")
    log.info(
        "IKD solve %s: %d constraint(s), %d iteration(s), %d window simulations%s",
        status,
        len(constraints),
        iterations,
        sim.simulations_run - sims_before,
        f"; {message}" if message else "",
    )
    return SolveReport(
        status=status,
        iterations=iterations,
        error_history=history,
        time_seconds=time.perf_counter() - started,
        window_simulations=sim.simulations_run - sims_before,
        results=done,
        correction=correction,
        message=message,
        jacobians=jacobians,
        targets=targets,
    )


def _label(con: Constraint) -> str:
    return con.name or str(con.bone)


def _merged_history(history: list[float], other: list[float]) -> list[float]:
    """Worst error per iteration over groups (a finished group keeps its last error)."""
    if not history:
        return list(other)
    length = max(len(history), len(other))
    pad = [*history, *[history[-1]] * (length - len(history))]
    more = [*other, *[other[-1]] * (length - len(other))]
    return [max(a, b) for a, b in zip(pad, more, strict=True)]


def constraint_errors(
    sim: KDSimulator,
    trajectory: Trajectory,
    constraints: list[Constraint],
    targets: list[np.ndarray],
    settings: SolverSettings | None = None,
) -> np.ndarray:
    """Each constraint's error (its own units) on a trajectory, in one batched evaluation."""
    return np.linalg.norm(
        constraint_residuals(sim, trajectory, constraints, targets, settings), axis=-1
    )


def constraint_residuals(
    sim: KDSimulator,
    trajectory: Trajectory,
    constraints: list[Constraint],
    targets: list[np.ndarray],
    settings: SolverSettings | None = None,
) -> np.ndarray:
    """Each constraint's raw residual vector [C, 3] on a trajectory, one batched evaluation."""
    settings = settings or SolverSettings()
    chains = [(sim.rig.index(c.bone),) for c in constraints]
    group = Group(
        sim,
        trajectory,
        constraints,
        targets,
        chains,
        _step_settings(settings, constraints).tolerances,
    )
    return group.residuals(np.zeros((1, group.unknowns.size)))[0]


def refine(
    sim: KDSimulator,
    report: SolveReport,
    realize: Callable[[Correction], Trajectory],
    settings: SolverSettings | None = None,
    steps: int = 3,
) -> tuple[Correction, np.ndarray]:
    """Correct for how the correction is stored (keys on frames instead of the exact bells).

    ``realize`` turns a correction into the trajectory that will actually play (for example,
    keys written and read back). Gauss-Newton steps with the solve's Jacobians close the gap;
    a step is kept only if it lowers the worst error. Returns the correction and its errors.
    Each correction is evaluated once: its residuals give both its errors and the next step.
    """
    settings = settings or SolverSettings()
    constraints = [r.constraint for r in report.results]
    correction = Correction(
        [BellTerm(t.bell, t.bones, t.amplitude.copy()) for t in report.correction.terms]
    )
    raw = constraint_residuals(sim, realize(correction), constraints, report.targets, settings)
    errors = np.linalg.norm(raw, axis=-1)
    tol = np.array([settings.tolerance(c.kind) for c in constraints])
    for _ in range(steps):
        if np.all(errors <= tol):
            break
        trial = Correction(
            [BellTerm(t.bell, t.bones, t.amplitude.copy()) for t in correction.terms]
        )
        term_index = 0
        for members, jac in report.jacobians:
            terms = trial.terms[term_index : term_index + len(members)]
            term_index += len(members)
            if jac.size == 0:
                continue
            group_cons = [constraints[i] for i in members]
            scales = np.array([1.0 / settings.tolerance(c.kind) for c in group_cons])
            res = (raw[list(members)] * scales[:, None]).ravel()
            step = _damped_step(jac, res, 0.0)
            off = 0
            for term in terms:
                size = term.amplitude.size
                term.amplitude = term.amplitude + step[off : off + size].reshape(
                    term.amplitude.shape
                )
                off += size
        trial_raw = constraint_residuals(sim, realize(trial), constraints, report.targets, settings)
        trial_errors = np.linalg.norm(trial_raw, axis=-1)
        if np.max(trial_errors / tol) >= np.max(errors / tol):
            break
        correction, errors, raw = trial, trial_errors, trial_raw
    return correction, errors


def _damped_step(jac: np.ndarray, res: np.ndarray, lam: float) -> np.ndarray:
    """Minimum-norm damped least-squares step ``-V S/(S^2 + mu^2) U^T r``.

    The dual form keeps under-determined problems (more bell amplitudes than residuals, the
    usual case) from drifting in the null space: the smallest correction that does the job.
    """
    u, s, vt = np.linalg.svd(jac, full_matrices=False)
    if s.size == 0 or s[0] <= 0.0:
        return np.zeros(jac.shape[1])
    mu2 = lam * s[0] * s[0] + (1e-12 * s[0]) ** 2
    gain = s / (s * s + mu2)
    return -(vt.T * gain) @ (u.T @ res)
