"""Inverse kinodynamics: bell corrections that make the KD motion meet its constraints.

Damped least squares (Levenberg-Marquardt) on the stacked, tolerance-scaled residuals of every
group of constraints whose windows overlap. The Jacobian comes from finite differences run as
one batch of window simulations (the paper's "boost", generalised to any chain and constraint
kind). Each iteration evaluates the full step, two shorter line-search steps and the finite
differences around the full step in a single batch, so a step costs one batched simulation and
the error never increases. See docs/solver.md.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .bells import Bell
from .constraints import Constraint, ConstraintError
from .correction import BellTerm, Correction, apply_variants
from .rig import Rig
from .rotations import quat_conjugate, quat_multiply, quat_to_rotvec
from .simulation import KDSimulator
from .trajectory import PoseSamples, Trajectory

log = logging.getLogger(__name__)

STATUSES = ("NONE", "CONVERGED", "UNREACHABLE", "FAILED")
_LINE_SEARCH = (0.5,)
_OVER_RELAXED = 1.2


@dataclass(frozen=True)
class SolverSettings:
    """Stopping rules and step control. Tolerances: metres, radians, metres per second."""

    tolerance_location: float = 1e-4
    tolerance_rotation: float = 1e-4
    tolerance_velocity: float = 1e-3
    max_iterations: int = 10
    step_damping: float = 1.0
    max_amplitude: float = 1.5
    fd_step: float = 1e-6

    def tolerance(self, kind: str) -> float:
        return {"LOCATION": self.tolerance_location, "POSE": self.tolerance_rotation,
                "VELOCITY": self.tolerance_velocity}[kind]


@dataclass
class ConstraintResult:
    """Outcome for one constraint; ``error`` in the constraint's own units."""

    constraint: Constraint
    status: str
    error: float
    iterations: int
    initial_error: float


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
        return (f"IKD {self.status.lower()}: {len(self.results)} constraint(s), "
                f"{self.iterations} iteration(s), max error {worst:.3g}, "
                f"{self.time_seconds * 1e3:.1f} ms")


@dataclass
class _Unknowns:
    """Where each constraint's bell amplitudes sit in the group's parameter vector."""

    bells: list[Bell]
    bones: list[tuple[int, ...]]
    offsets: list[int]
    size: int

    def amplitude_tensor(self, params: np.ndarray, bone_count: int) -> np.ndarray:
        """``params [P, n]`` to amplitudes ``[P, C, B, 3]``."""
        out = np.zeros((params.shape[0], len(self.bells), bone_count, 3))
        for c, (bones, off) in enumerate(zip(self.bones, self.offsets, strict=True)):
            block = params[:, off:off + 3 * len(bones)].reshape(params.shape[0], len(bones), 3)
            out[:, c, list(bones), :] = block
        return out

    def terms(self, params: np.ndarray) -> list[BellTerm]:
        return [
            BellTerm(bell, bones, params[off:off + 3 * len(bones)].reshape(len(bones), 3).copy())
            for bell, bones, off in zip(self.bells, self.bones, self.offsets, strict=True)
        ]

    def cap(self, params: np.ndarray, limit: float) -> np.ndarray:
        """Clip every per-bone amplitude vector to ``limit`` radians."""
        vec = params.reshape(-1, 3)
        norm = np.linalg.norm(vec, axis=1, keepdims=True)
        scale = np.minimum(1.0, limit / np.maximum(norm, 1e-300))
        return (vec * scale).reshape(params.shape)


class _Group:
    """Constraints solved jointly and the batched residual evaluation for them."""

    def __init__(self, sim: KDSimulator, base: Trajectory, constraints: list[Constraint],
                 targets: list[np.ndarray], bones: list[tuple[int, ...]],
                 settings: SolverSettings) -> None:
        self.sim = sim
        self.base = base
        self.constraints = constraints
        self.targets = targets
        self.settings = settings
        self.rig = sim.rig
        bells, offsets, size = [], [], 0
        for c, chain in zip(constraints, bones, strict=True):
            bells.append(Bell(c.time, c.width, c.width_after, c.shape, odd=c.kind == "VELOCITY"))
            offsets.append(size)
            size += 3 * len(chain)
        self.unknowns = _Unknowns(bells, bones, offsets, size)
        self.query_times = np.concatenate([c.query_times for c in constraints])
        self.scales = np.array([1.0 / settings.tolerance(c.kind) for c in constraints])
        self._cache: tuple[bytes, PoseSamples, np.ndarray] | None = None

    def _sampler(self, params: np.ndarray) -> Callable[[np.ndarray], PoseSamples]:
        amps = self.unknowns.amplitude_tensor(params, self.rig.bone_count)

        def sample(times: np.ndarray) -> PoseSamples:
            key = times.tobytes()
            if self._cache is None or self._cache[0] != key:
                bells = np.stack([b(times) for b in self.unknowns.bells])
                self._cache = (key, self.base.sample(times), bells)
            _, base, bells = self._cache
            return apply_variants(base, bells, amps)

        return sample

    def residuals(self, params: np.ndarray) -> np.ndarray:
        """Raw residual vectors ``[P, C, 3]`` for parameter sets ``params [P, n]``."""
        count = params.shape[0]
        q = len(self.query_times)
        variant = np.repeat(np.arange(count), q)
        times = np.tile(self.query_times, count)
        pose = self.sim.evaluate_variants(self._sampler(params), variant, times)
        return self.measure(pose.tail.reshape(count, q, -1, 3),
                            pose.local_rotation.reshape(count, q, -1, 4))

    def measure(self, tail: np.ndarray, local: np.ndarray) -> np.ndarray:
        """Residuals from tails ``[P, Q, B, 3]`` and local rotations ``[P, Q, B, 4]``."""
        out = np.empty((tail.shape[0], len(self.constraints), 3))
        col = 0
        for c, (con, target) in enumerate(zip(self.constraints, self.targets, strict=True)):
            bone = self.rig.index(con.bone)
            if con.kind == "LOCATION":
                out[:, c] = self.rig.to_world(tail[:, col, bone]) - target
                col += 1
            elif con.kind == "VELOCITY":
                before = self.rig.to_world(tail[:, col, bone])
                after = self.rig.to_world(tail[:, col + 1, bone])
                out[:, c] = (after - before) / (2.0 * con.velocity_step) - target
                col += 2
            else:
                diff = quat_multiply(quat_conjugate(target)[None], local[:, col, bone])
                out[:, c] = quat_to_rotvec(diff)
                col += 1
        return out

    def errors(self, raw: np.ndarray) -> np.ndarray:
        """Per constraint error norms ``[P, C]`` in each constraint's units."""
        return np.linalg.norm(raw, axis=-1)

    def scaled(self, raw: np.ndarray) -> np.ndarray:
        return (raw * self.scales[None, :, None]).reshape(raw.shape[0], -1)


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


def default_targets(sim: KDSimulator, trajectory: Trajectory,
                    constraints: list[Constraint]) -> list[np.ndarray]:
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
            out.append(sim.rig.to_world(pose.tail[0, bone]))
        else:
            out.append(pose.local_rotation[0, bone])
    return out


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
    statuses = []
    jacobians = []
    message = ""
    for members in _groups(constraints, sim.settings.window):
        group = _Group(sim, trajectory, [constraints[i] for i in members],
                       [targets[i] for i in members], [chains[i] for i in members], settings)
        outcome = _solve_group(group, settings, progress)
        correction.terms.extend(group.unknowns.terms(outcome.params))
        jacobians.append((members, outcome.jacobian))
        statuses.append(outcome.status)
        iterations = max(iterations, outcome.iterations)
        message = message or outcome.message
        for k, i in enumerate(members):
            status = outcome.status
            if status == "UNREACHABLE" and outcome.errors[k] <= group.settings.tolerance(
                    constraints[i].kind):
                status = "CONVERGED"
            results[i] = ConstraintResult(constraints[i], status, float(outcome.errors[k]),
                                          outcome.iterations, float(outcome.initial[k]))
        if not history:
            history = list(outcome.history)
        else:
            length = max(len(history), len(outcome.history))
            pad = [*history, *[history[-1]] * (length - len(history))]
            other = [*outcome.history, *[outcome.history[-1]] * (length - len(outcome.history))]
            history = [max(a, b) for a, b in zip(pad, other, strict=True)]
    status = "CONVERGED"
    for candidate in ("UNREACHABLE", "FAILED"):
        if candidate in statuses:
            status = candidate
    log.info("IKD solve %s: %d constraint(s), %d iteration(s), %d window simulations",
             status, len(constraints), iterations, sim.simulations_run - sims_before)
    return SolveReport(
        status=status,
        iterations=iterations,
        error_history=history,
        time_seconds=time.perf_counter() - started,
        window_simulations=sim.simulations_run - sims_before,
        results=[r for r in results if r is not None],
        correction=correction,
        message=message,
        jacobians=jacobians,
        targets=targets,
    )


def constraint_errors(sim: KDSimulator, trajectory: Trajectory, constraints: list[Constraint],
                      targets: list[np.ndarray], settings: SolverSettings | None = None
                      ) -> np.ndarray:
    """Each constraint's error (its own units) on a trajectory, in one batched evaluation."""
    settings = settings or SolverSettings()
    chains = [(sim.rig.index(c.bone),) for c in constraints]
    group = _Group(sim, trajectory, constraints, targets, chains, settings)
    return group.errors(group.residuals(np.zeros((1, group.unknowns.size))))[0]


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
    """
    settings = settings or SolverSettings()
    constraints = [r.constraint for r in report.results]
    correction = Correction([BellTerm(t.bell, t.bones, t.amplitude.copy())
                             for t in report.correction.terms])
    errors = constraint_errors(sim, realize(correction), constraints, report.targets, settings)
    tol = np.array([settings.tolerance(c.kind) for c in constraints])
    for _ in range(steps):
        if np.all(errors <= tol):
            break
        trial = Correction([BellTerm(t.bell, t.bones, t.amplitude.copy())
                            for t in correction.terms])
        realized = realize(correction)
        term_index = 0
        for members, jac in report.jacobians:
            terms = trial.terms[term_index:term_index + len(members)]
            term_index += len(members)
            if jac.size == 0:
                continue
            group_cons = [constraints[i] for i in members]
            raw = np.array([
                _raw_residual(sim, realized, constraints[i], report.targets[i], settings)
                for i in members
            ])
            scales = np.array([1.0 / settings.tolerance(c.kind) for c in group_cons])
            res = (raw * scales[:, None]).ravel()
            step = _damped_step(jac, res, 0.0)
            off = 0
            for term in terms:
                size = term.amplitude.size
                term.amplitude = term.amplitude + step[off:off + size].reshape(
                    term.amplitude.shape)
                off += size
        trial_errors = constraint_errors(sim, realize(trial), constraints, report.targets,
                                         settings)
        if np.max(trial_errors / tol) >= np.max(errors / tol):
            break
        correction, errors = trial, trial_errors
    return correction, errors


def _raw_residual(sim: KDSimulator, trajectory: Trajectory, con: Constraint, target: np.ndarray,
                  settings: SolverSettings) -> np.ndarray:
    group = _Group(sim, trajectory, [con], [target], [(sim.rig.index(con.bone),)], settings)
    return group.residuals(np.zeros((1, group.unknowns.size)))[0, 0]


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


@dataclass
class _Outcome:
    params: np.ndarray
    status: str
    iterations: int
    errors: np.ndarray
    initial: np.ndarray
    history: list[float]
    jacobian: np.ndarray
    message: str = ""


def _solve_group(group: _Group, settings: SolverSettings,
                 progress: Callable[[int, float], None] | None) -> _Outcome:
    n = group.unknowns.size
    tol = np.array([settings.tolerance(c.kind) for c in group.constraints])
    eps = settings.fd_step
    params = np.zeros(n)
    probe = np.vstack([params, params + eps * np.eye(n)])
    raw = group.residuals(probe)
    if not np.all(np.isfinite(raw)):
        return _Outcome(params, "FAILED", 0, np.full(len(tol), np.inf), np.full(len(tol), np.inf),
                        [float("inf")], np.zeros((0, n)), "The simulation produced NaN")
    res_all = group.scaled(raw)
    res = res_all[0]
    jac = (res_all[1:] - res[None]).T / eps
    errors = group.errors(raw)[0]
    initial = errors.copy()
    cost = float(res @ res)
    history = [float(np.max(errors))]
    lam = 0.0
    iterations = 0
    stalls = 0
    status = "UNREACHABLE"
    message = ""
    while True:
        if np.all(errors <= tol):
            status = "CONVERGED"
            break
        if iterations >= settings.max_iterations:
            message = f"not converged within {settings.max_iterations} iterations"
            break
        iterations += 1
        step = _damped_step(jac, res, lam)
        step *= settings.step_damping
        full = group.unknowns.cap(params + step, settings.max_amplitude)
        delta = full - params
        # With full steps, a slightly longer step rides along in the batch (narrow bells make
        # the first steps fall short); with the paper's fixed damping, steps stay as asked.
        longer = ([group.unknowns.cap(params + _OVER_RELAXED * delta, settings.max_amplitude)]
                  if settings.step_damping >= 1.0 else [])
        shorter = [params + f * delta for f in _LINE_SEARCH]
        batch = np.vstack([full, full + eps * np.eye(n), *longer, *shorter])
        raw_b = group.residuals(batch)
        res_b = group.scaled(raw_b)
        costs = np.einsum("ij,ij->i", res_b, res_b)
        costs[~np.all(np.isfinite(res_b), axis=1)] = np.inf
        # The full step (the probes around it give the next Jacobian exactly there), or the
        # longer one when it at least halves the cost (its Jacobian is then the one taken a
        # fifth of a step away); otherwise the first shorter step that lowers the cost.
        points = {0: full}
        rows = [0]
        if longer:
            points[n + 1] = longer[0]
            rows = [n + 1, 0] if costs[n + 1] < 0.5 * costs[0] else [0, n + 1]
        first_short = n + 1 + len(longer)
        for k, x in enumerate(shorter):
            points[first_short + k] = x
            rows.append(first_short + k)
        row = next((r for r in rows if costs[r] < cost), None)
        if row is None:
            lam = lam * 10.0 if lam > 0 else 1e-4
            stalls += 1
            history.append(history[-1])
            if lam > 1e4:
                message = "no further progress"
                break
            continue
        new_cost = float(costs[row])
        improvement = (cost - new_cost) / max(cost, 1e-300)
        params = points[row]
        res = res_b[row]
        errors = group.errors(raw_b)[row]
        if row <= n + len(longer):
            jac = (res_b[1:n + 1] - res_b[0][None]).T / eps
            lam = lam / 3.0 if lam > 1e-9 else 0.0
        else:
            lam = max(lam * 4.0, 1e-4)
        cost = new_cost
        history.append(float(np.max(errors)))
        if progress is not None:
            progress(iterations, float(np.max(errors)))
        stalls = stalls + 1 if improvement < 1e-4 else 0
        if stalls >= 3:
            message = "no further progress"
            break
    return _Outcome(params, status, iterations, errors, initial, history, jac, message)
