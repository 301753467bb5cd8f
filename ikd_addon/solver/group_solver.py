"""One group of constraints solved jointly: batched simulation of amplitude variants and the
outer iteration (trust region, fallback step, Jacobian updates, early UNREACHABLE).

Every iteration costs one batched simulation: the planned step and a shorter fallback (plus,
when the Jacobian needs a refresh, the finite differences around the planned step). A point is
accepted only if it lowers the cost, so the error never increases.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..dynamics.simulation import KDSimulator, SharedPrefix
from ..motion.trajectory import PoseSamples, Trajectory
from ..numerics.rotations import quat_conjugate, quat_multiply, quat_to_rotvec
from . import status as st
from .bells import Bell
from .constraints import Constraint
from .correction import BellTerm, apply_variants
from .joint_model import JointModel
from .step_planner import Plan, model_jacobian, plan_step, shortened

_FALLBACK_SCALE = 0.25  # the fallback plan's trust radius, relative to the step's
_LINEAR_ENOUGH = 0.02  # joints within 2% of the prediction: secant updates will do
_MIN_RADIUS = 1e-4  # radians
_MODEL_MET = 1.0  # scaled cost: the model meets every tolerance
_MODEL_GOAL = 1e-2  # scaled cost a plan aims for at least: 10% of every tolerance
_MODEL_ACCURACY = 0.01  # a plan aims for 1% of the current error (the model is no better)
_SLOW_GAIN = 0.1  # cost decrease of a slow iteration (the error falls less than 5%)
_FAR = 10.0  # errors beyond this many tolerances are far from the target
_SMALL_RADIUS = 0.1  # radians
_TWO_STEP_FALL = 0.8  # two iterations that leave more than this of the error, far from it
_SECANT_MIN = 1e-5  # radians: shorter secants are mostly finite-difference noise
_HOPELESS_GAIN = 0.3  # an iteration that improves the cost less than this...
_HOPELESS_MARGIN = 1.5  # ...while even the model's best stays this far above the tolerance


@dataclass(frozen=True)
class StepSettings:
    """What the group iteration needs from ``SolverSettings``."""

    tolerances: np.ndarray
    max_iterations: int
    step_damping: float
    max_amplitude: float
    fd_step: float
    trust_radius: float


@dataclass
class Unknowns:
    """Where each constraint's bell amplitudes sit in the group's parameter vector."""

    bells: list[Bell]
    bones: list[tuple[int, ...]]
    offsets: list[int]
    size: int

    def amplitude_tensor(self, params: np.ndarray, bone_count: int) -> np.ndarray:
        """``params [P, n]`` to amplitudes ``[P, C, B, 3]``."""
        out = np.zeros((params.shape[0], len(self.bells), bone_count, 3))
        for c, (bones, off) in enumerate(zip(self.bones, self.offsets, strict=True)):
            block = params[:, off : off + 3 * len(bones)].reshape(params.shape[0], len(bones), 3)
            out[:, c, list(bones), :] = block
        return out

    def terms(self, params: np.ndarray) -> list[BellTerm]:
        return [
            BellTerm(bell, bones, params[off : off + 3 * len(bones)].reshape(len(bones), 3).copy())
            for bell, bones, off in zip(self.bells, self.bones, self.offsets, strict=True)
        ]

    def block_bones(self) -> list[int]:
        """The rig bone of each 3-amplitude block."""
        return [b for bones in self.bones for b in bones]


@dataclass
class Simulated:
    """Raw residuals ``[P, C, 3]`` and the KD local rotations, rotations and heads
    ``[P, Q, B, k]`` of a batch of amplitude variants."""

    raw: np.ndarray
    local: np.ndarray
    rotation: np.ndarray
    head: np.ndarray
    placement: tuple[np.ndarray, np.ndarray, float]  # object rotation [Q, 4], location, scale


class Group:
    """Constraints solved jointly and the batched evaluation of amplitude variants."""

    def __init__(
        self,
        sim: KDSimulator,
        base: Trajectory,
        constraints: list[Constraint],
        targets: list[np.ndarray],
        bones: list[tuple[int, ...]],
        tolerances: np.ndarray,
    ) -> None:
        self.sim = sim
        self.base = base
        self.constraints = constraints
        self.targets = targets
        self.rig = sim.rig
        bells, offsets, size = [], [], 0
        for c, chain in zip(constraints, bones, strict=True):
            bells.append(Bell(c.time, c.width, c.width_after, c.shape, odd=c.kind == "VELOCITY"))
            offsets.append(size)
            size += 3 * len(chain)
        self.unknowns = Unknowns(bells, bones, offsets, size)
        self.query_times = np.concatenate([c.query_times for c in constraints])
        self.tolerances = tolerances
        self.scales = 1.0 / tolerances
        self.model = JointModel(self.rig, constraints, targets, self.scales)
        self._cache: tuple[bytes, PoseSamples, np.ndarray] | None = None
        # Every variant is the base trajectory before the first bell: the windows' steps there
        # are integrated once for the whole solve.
        self.prefix = SharedPrefix(min(b.support[0] for b in bells))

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

    def simulate(self, params: np.ndarray) -> Simulated:
        """KD poses and residuals for parameter sets ``params [P, n]``, one batch."""
        count = params.shape[0]
        q = len(self.query_times)
        variant = np.repeat(np.arange(count), q)
        times = np.tile(self.query_times, count)
        pose = self.sim.evaluate_variants(self._sampler(params), variant, times, self.prefix)
        shape = (count, q, self.rig.bone_count)
        tail = pose.world_tail.reshape(*shape, 3)
        local = pose.local_rotation.reshape(*shape, 4)
        placement = (pose.object_rotation[:q], pose.object_location[:q], pose.object_scale)
        return Simulated(
            self.measure(tail, local),
            local,
            pose.rotation.reshape(*shape, 4),
            pose.head.reshape(*shape, 3),
            placement,
        )

    def residuals(self, params: np.ndarray) -> np.ndarray:
        """Raw residual vectors ``[P, C, 3]`` for parameter sets ``params [P, n]``."""
        return self.simulate(params).raw

    def measure(self, tail: np.ndarray, local: np.ndarray) -> np.ndarray:
        """Residuals from world tails ``[P, Q, B, 3]`` and local rotations ``[P, Q, B, 4]``."""
        out = np.empty((tail.shape[0], len(self.constraints), 3))
        col = 0
        for c, (con, target) in enumerate(zip(self.constraints, self.targets, strict=True)):
            bone = self.rig.index(con.bone)
            if con.kind == "LOCATION":
                out[:, c] = tail[:, col, bone] - target
                col += 1
            elif con.kind == "VELOCITY":
                before = tail[:, col, bone]
                after = tail[:, col + 1, bone]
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


@dataclass
class Outcome:
    """How a group's iteration ended."""

    params: np.ndarray
    status: str
    iterations: int
    errors: np.ndarray
    initial: np.ndarray
    history: list[float]
    jacobian: np.ndarray
    message: str = ""
    jz: np.ndarray | None = field(default=None, repr=False)  # the final joint Jacobian


class _Iterate:
    """The state of one group's iteration: the accepted point and its linearisation."""

    def __init__(self, group: Group, settings: StepSettings) -> None:
        self.group = group
        self.settings = settings
        self.model = group.model
        n = group.unknowns.size
        self.params = np.zeros(n)
        self.radius = np.full(n // 3, settings.trust_radius)
        self.jz = np.zeros((self.model.size, n))
        self.cost = np.inf
        self.errors = np.zeros(len(group.constraints))
        self.target: np.ndarray | None = None  # where the last plan wanted to go

    def model_plan(self, change: np.ndarray) -> Plan:
        """What the model predicts for an amplitude change."""
        raw, res = self.model.residuals((self.jz @ change)[None])
        total = np.linalg.norm((self.params + change).reshape(-1, 3), axis=1)
        return Plan(
            change,
            raw[0],
            float(res[0] @ res[0]),
            total >= self.settings.max_amplitude * (1.0 - 1e-6),
        )

    def remaining(self) -> np.ndarray | None:
        """The rest of the last plan from the current point: the next plan's first guess."""
        return None if self.target is None else self.target - self.params

    def accept(self, params: np.ndarray, sim: Simulated, row: int) -> None:
        """Move to a simulated point and re-linearise around it."""
        self.params = params
        self.model.set_base(sim.rotation[row], sim.head[row], sim.local[row], sim.placement)
        res = self.group.scaled(sim.raw[row : row + 1])[0]
        self.cost = float(res @ res)
        self.errors = self.group.errors(sim.raw[row : row + 1])[0]

    def refresh(self, sim: Simulated, first: int) -> None:
        """Jacobian from the finite-difference rows ``first..first+n`` around row ``first-1``."""
        n = self.params.size
        z = self.model.joint_offsets(
            self.model.reduce(sim.local[first - 1 : first + n], sim.raw[first - 1 : first + n])
        )
        self.jz = (z[1:] - z[0]).T / self.settings.fd_step

    def update_jacobian(
        self, sim: Simulated, steps: list[np.ndarray], accepted: int | None, refreshed: bool
    ) -> float:
        """The joint Jacobian at the point the iteration ends on, from a batch of the planned
        step (row 0), the fallback (row 1) and, if ``refreshed``, finite differences around
        the planned step (rows 2..). Returns how far (relative) the joints of the accepted
        step moved from the prediction (1 if none was accepted).

        Planned step accepted: the finite differences there, or a Broyden update. Fallback
        accepted: the nearest Jacobian known (at the planned step, or the current one),
        Broyden-updated along the way to the fallback. None accepted: the same, back to the
        current point.
        """
        n = self.params.size
        eps = self.settings.fd_step
        rows = [0, 1, *range(2, 2 + n)] if refreshed else [0, 1]
        z = self.model.joint_offsets(self.model.reduce(sim.local[rows], sim.raw[rows]))
        if not np.all(np.isfinite(z)):
            return 1.0  # a trial blew up: learn nothing from it, keep the Jacobian
        mismatch = 1.0
        if accepted is not None:
            predicted = self.jz @ steps[accepted]
            mismatch = float(
                np.linalg.norm(z[accepted] - predicted) / max(np.linalg.norm(predicted), 1e-12)
            )
        if refreshed:
            jac, at_z, at_s = (z[2:] - z[0]).T / eps, z[0], steps[0]
        else:
            jac, at_z, at_s = self.jz, np.zeros(self.model.size), np.zeros(n)
        if accepted == 0 and refreshed:
            self.jz = jac
            return mismatch
        to_z, to_s = (
            (z[accepted], steps[accepted])
            if accepted is not None
            else (np.zeros(self.model.size), np.zeros(n))
        )
        if not refreshed and accepted is None:
            # Nothing known beyond the current Jacobian: learn from both trial points.
            for k in (0, 1):
                self.jz = _broyden(self.jz, steps[k], z[k])
            return mismatch
        self.jz = _broyden(jac, to_s - at_s, to_z - at_z)
        return mismatch

    def adapt_radius(self, step: np.ndarray, ratio: float) -> None:
        """Per bone: shrink to half the step it took (between 2 and 8 times) when the model
        over-promised, widen when it was right and the step used the bone's whole radius."""
        size = np.linalg.norm(step.reshape(-1, 3), axis=1)
        cap = 2.0 * self.settings.max_amplitude
        if ratio < 0.25:
            shrunk = 0.5 * np.minimum(self.radius, np.maximum(size, 0.25 * self.radius))
            self.radius = np.maximum(shrunk, _MIN_RADIUS)
        elif ratio > 0.75:
            on_edge = size >= 0.9 * self.radius
            self.radius = np.where(on_edge, np.minimum(2.0 * self.radius, cap), self.radius)


def solve_group(
    group: Group, settings: StepSettings, progress: Callable[[int, float], None] | None
) -> Outcome:
    """Iterate one group from the zero correction; see the module docstring."""
    n = group.unknowns.size
    tol = settings.tolerances
    eps = settings.fd_step
    state = _Iterate(group, settings)
    sim = group.simulate(np.vstack([state.params, eps * np.eye(n)]))
    if not np.all(np.isfinite(sim.raw)):
        return Outcome(
            state.params,
            st.FAILED,
            0,
            np.full(len(tol), np.inf),
            np.full(len(tol), np.inf),
            [float("inf")],
            np.zeros((0, n)),
            "the simulation produced NaN",
        )
    state.accept(state.params, sim, 0)
    state.refresh(sim, 1)
    initial = state.errors.copy()
    beyond_reach = _beyond_reach(group)
    history = [float(np.max(state.errors))]
    iterations = 0
    stalls = 0
    slow = 0
    refresh = True
    message = ""
    cap = settings.max_amplitude
    damping = settings.step_damping
    while not np.all(state.errors <= tol):
        if iterations >= settings.max_iterations:
            message = f"not converged within {settings.max_iterations} iterations"
            break
        iterations += 1
        # The model is good to a few percent of the step at best: solving it far finer than
        # that is wasted work.
        goal = max(_MODEL_GOAL, _MODEL_ACCURACY**2 * state.cost)
        full = plan_step(
            state.model,
            state.params,
            state.jz,
            state.radius,
            cap,
            start=state.remaining(),
            goal=goal,
        )
        if full.cost > _MODEL_MET and not np.any(np.abs(full.change) > _MIN_RADIUS):
            # The model's best is where we are, and it misses.
            message = "even the largest allowed correction misses"
            break
        fallback = state.model_plan(
            shortened(state.params, full.change, _FALLBACK_SCALE * state.radius)
        )
        plans = (full, fallback)
        steps = [damping * full.change, damping * fallback.change]
        points = [state.params + step for step in steps]
        rows = [*points, *(points[0] + eps * np.eye(n))] if refresh else points
        sim = group.simulate(np.vstack(rows))
        res = group.scaled(sim.raw[:2])
        costs = np.einsum("ij,ij->i", res, res)
        costs[~np.all(np.isfinite(res), axis=1)] = np.inf
        best = int(np.argmin(costs))
        before = state.cost
        accepted = bool(costs[best] < before)
        mismatch = state.update_jacobian(sim, steps, best if accepted else None, refresh)
        if accepted:
            promised = before - (plans[best].cost if damping >= 1.0 else 0.0)
            ratio = (before - costs[best]) / promised if promised > 0.0 else 1.0
            # Taking the fallback means the planned step went too far: shrink as for a
            # rejection of it.
            state.adapt_radius(steps[0], 0.0) if best == 1 else state.adapt_radius(steps[0], ratio)
            state.accept(points[best], sim, best)
            gain = (before - state.cost) / before
            stalls = stalls + 1 if gain < 1e-4 else 0
            refresh = mismatch > _LINEAR_ENOUGH
        else:
            state.adapt_radius(steps[0], 0.0)
            gain = 0.0
            stalls += 1
            refresh = True
        history.append(float(np.max(state.errors)))
        if progress is not None:
            progress(iterations, history[-1])
        if np.all(state.errors <= tol):
            break
        # A rejected step only counts once the trust region is already small: rejections
        # while it adapts are part of the method.
        small = bool(np.all(state.radius < _SMALL_RADIUS))
        slow = slow + 1 if gain < _SLOW_GAIN and (accepted or small) else 0
        far = bool(np.any(state.errors > _FAR * tol))
        if far and (slow >= 2 or (iterations >= 2 and history[-1] > _TWO_STEP_FALL * history[-3])):
            message = "two iterations barely moved the tip, far from the target"
            break
        # Hopeless: the model, freshly linearised, says even its best within the amplitude
        # limit misses (pinned at the limit, or the target out of the chain's reach), and the
        # last step gained little.
        if full.cost > max(goal, _MODEL_MET) or not accepted:
            floor = plan_step(
                state.model,
                state.params,
                state.jz,
                None,
                cap,
                start=state.remaining(),
                goal=max(_MODEL_GOAL, _MODEL_ACCURACY**2 * state.cost),
            )
            state.target = state.params + floor.change
            floor_errors = np.linalg.norm(floor.raw, axis=-1)
            pinned = bool(floor.at_cap.any()) or beyond_reach
            if (
                accepted
                and pinned
                and gain < _HOPELESS_GAIN
                and iterations >= 2
                and np.any(floor_errors > _HOPELESS_MARGIN * tol)
            ):
                message = "even the largest allowed correction misses"
                break
        else:
            state.target = points[0] if accepted and best == 0 else state.params + full.change
        if stalls >= 3 or np.all(state.radius <= _MIN_RADIUS):
            message = "no further progress"
            break
    status = st.CONVERGED if np.all(state.errors <= tol) else st.UNREACHABLE
    jacobian = model_jacobian(state.model, state.jz)
    return Outcome(
        state.params,
        status,
        iterations,
        state.errors,
        initial,
        history,
        jacobian,
        message,
        state.jz,
    )


def _beyond_reach(group: Group) -> bool:
    """True if some LOCATION target lies farther than its chain can span."""
    for k, con in enumerate(group.constraints):
        if con.kind == "LOCATION":
            distance, span = group.model.chain_reach(k, group.unknowns.bones[k][-1])
            if distance > span:
                return True
    return False


def _broyden(jac: np.ndarray, step: np.ndarray, moved: np.ndarray) -> np.ndarray:
    """Rank-one (good Broyden) update so that ``jac @ step == moved``."""
    ss = float(step @ step)
    if ss < _SECANT_MIN**2:
        return jac
    return jac + np.outer(moved - jac @ step, step) / ss
