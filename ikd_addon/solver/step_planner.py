"""The inner loop of the solver: the best amplitude change under the joint-space model.

The model (``JointModel``) is the exact forward kinematics of joint rotations that depend
linearly on the amplitudes, so this loop runs no simulation. It is a small Gauss-Newton
iteration in which every step

* goes to the smallest total correction that meets the linearised residuals (a projection onto
  the solution set, so amplitude that does nothing is given back);
* respects each corrected bone's trust radius on the change and the amplitude cap on the total:
  a bone that would leave either ball is put on its boundary and frozen there, and the other
  bones are solved again without it, so the step's direction is not bent by clipping it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .joint_model import JointModel

_FD_STEP = 1e-7  # radians, on the model (no simulation noise)
_MODEL_GOAL = 1e-2  # scaled cost: errors at 10% of the tolerance count as met in the model
_HESSIAN_STEP = 1e-4  # radians
_CRAWL = 0.02  # an inner iteration that lowers the model's cost by less than this stops it
_NEWTON_DAMPING = (1e-4, 1e-3, 1e-2, 1e-1)  # relative to the Hessian's largest eigenvalue


@dataclass
class Plan:
    """An amplitude change, its predicted residuals, and the bones left at the cap."""

    change: np.ndarray
    raw: np.ndarray  # [C, 3]
    cost: float
    at_cap: np.ndarray  # [blocks] bool


def model_jacobian(model: JointModel, jz: np.ndarray) -> np.ndarray:
    """Scaled residuals' Jacobian ``[R, n]`` with respect to the amplitudes at the base point."""
    n = jz.shape[1]
    points = np.vstack([np.zeros(n), _FD_STEP * np.eye(n)])
    _, res = model.residuals(points @ jz.T)
    return (res[1:] - res[0]).T / _FD_STEP


def _derivatives(
    model: JointModel, jz: np.ndarray, change: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Model residuals, their Jacobian and the cost's Hessian at ``change``, from one model
    evaluation of forward differences (first and second order)."""
    n = change.size
    eye = _HESSIAN_STEP * np.eye(n)
    upper = np.triu_indices(n)
    pairs = change[None] + eye[upper[0]] + eye[upper[1]]
    raw, res = model.residuals(np.vstack([change, change + eye, pairs]) @ jz.T)
    r0, ri, rij = res[0], res[1 : n + 1], res[n + 1 :]
    jac = (ri - r0).T / _HESSIAN_STEP
    second = np.zeros((n, n))
    curvature = (rij - ri[upper[0]] - ri[upper[1]] + r0) @ r0 / _HESSIAN_STEP**2
    second[upper] = curvature
    second = second + np.triu(second, 1).T
    return raw[0], r0, jac, jac.T @ jac + second


def plan_step(
    model: JointModel,
    amplitudes: np.ndarray,
    jz: np.ndarray,
    radius: np.ndarray | None,
    cap: float,
    iterations: int = 12,
    start: np.ndarray | None = None,
    goal: float = _MODEL_GOAL,
) -> Plan:
    """Minimise the model's cost over the change ``d`` of ``amplitudes`` (blocks of 3 per
    corrected bone), with ``|d_b| <= radius[b]`` (None: no trust region) and
    ``|amplitudes_b + d_b| <= cap``. ``start`` (a change, e.g. another plan's) is pulled
    into the balls and used as a first guess when it beats no change. ``goal``: the scaled
    cost that counts as met (finer than the model's own accuracy is wasted work)."""
    n = amplitudes.size
    change = np.zeros(n)
    guesses = [change]
    if start is not None:
        guesses.append(_inside(amplitudes, start, radius, cap))
    raw_g, res_g = model.residuals(np.vstack(guesses) @ jz.T)
    costs = np.einsum("ij,ij->i", res_g, res_g)
    k = int(np.argmin(costs))
    change, raw, cost = guesses[k], raw_g[k], float(costs[k])
    for _ in range(iterations):
        if cost < 1e-2 * goal:
            break
        _, r, jac, hessian = _derivatives(model, jz, change)
        steps = _candidates(jac, r, hessian, amplitudes, change, radius, cap)
        trials = change[None] + steps
        raw_t, res_t = model.residuals(trials @ jz.T)
        costs = np.einsum("ij,ij->i", res_t, res_t)
        met = np.flatnonzero(costs <= goal)
        k = int(met[0]) if met.size else int(np.argmin(costs))
        if costs[k] > max(cost, goal) or (not met.size and costs[k] >= cost):
            break
        moved = float(np.max(np.abs(steps[k])))
        was_met = cost <= goal
        crawling = costs[k] > (1.0 - _CRAWL) * cost
        change, raw, cost = trials[k], raw_t[k], float(costs[k])
        if crawling and not cost <= goal:
            break  # sliding along the amplitude limit: the rest is not worth the time
        # Met, and projected to the smallest correction (or tried to, once): done.
        if moved < 1e-10 or (cost <= goal and (k == 0 or was_met)):
            break
    total = np.linalg.norm((amplitudes + change).reshape(-1, 3), axis=1)
    return Plan(change, raw, cost, total >= cap * (1.0 - 1e-6))


def _candidates(
    jac: np.ndarray,
    res: np.ndarray,
    hessian: np.ndarray,
    amplitudes: np.ndarray,
    change: np.ndarray,
    radius: np.ndarray | None,
    cap: float,
) -> np.ndarray:
    """Trial steps for one inner iteration, all evaluated in one model call:

    * the projected Gauss-Newton step (to the smallest total correction) and a damped one,
      both with the active set for the balls;
    * Newton steps on the cost with its full Hessian, damped at several strengths and pulled
      into the balls. Near a straight arm one direction has almost no first-order gain and
      the Gauss-Newton step overshoots along it; the second-order term knows the tip only
      moves like the square of that rotation there.
    """
    total = amplitudes + change
    svds: dict[bytes, tuple] = {}
    out = [
        _constrained_step(jac, res, total, change, radius, cap, True, 0.0, svds),
        _constrained_step(jac, res, total, change, radius, cap, False, 1e-2, svds),
    ]
    gradient = jac.T @ res
    values, vectors = np.linalg.eigh(hessian)
    scale = max(float(np.max(np.abs(values))), 1e-300)
    along = vectors.T @ gradient
    for lam in _NEWTON_DAMPING:
        shift = max(lam * scale, -float(values[0]) + 1e-9 * scale)
        step = -(vectors @ (along / (values + shift)))
        out.append(_inside_both(amplitudes, change, step, radius, cap))
    return np.vstack(out)


def _inside_both(
    amplitudes: np.ndarray,
    change: np.ndarray,
    step: np.ndarray,
    radius: np.ndarray | None,
    cap: float,
) -> np.ndarray:
    """``step`` with each block shortened so the change stays in its trust radius and the
    total under the cap."""
    out = step.reshape(-1, 3)
    t = _block_limits(amplitudes + change, step, radius, change, cap)
    return (out * t[:, None]).ravel()


def shortened(amplitudes: np.ndarray, change: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """``change`` scaled down as a whole (same direction) until every block is within its
    ``radius``: the fallback step."""
    size = np.linalg.norm(change.reshape(-1, 3), axis=1)
    t = float(np.min(np.where(size > radius, radius / np.maximum(size, 1e-300), 1.0)))
    return t * change


def _inside(
    amplitudes: np.ndarray, change: np.ndarray, radius: np.ndarray | None, cap: float
) -> np.ndarray:
    """``change`` with each block shortened until it is inside both balls."""
    t = _block_limits(amplitudes, change, radius, np.zeros_like(change), cap)
    return (change.reshape(-1, 3) * t[:, None]).ravel()


def _block_limits(
    total: np.ndarray, step: np.ndarray, radius: np.ndarray | None, change: np.ndarray, cap: float
) -> np.ndarray:
    """Per block, the largest t in [0, 1] with ``|total_b + t step_b| <= cap`` and (with a
    radius) ``|change_b + t step_b| <= radius_b``."""
    t = _ball_limits(total.reshape(-1, 3), step.reshape(-1, 3), cap)
    if radius is not None:
        t = np.minimum(t, _ball_limits(change.reshape(-1, 3), step.reshape(-1, 3), radius))
    return t


def _ball_limits(start: np.ndarray, step: np.ndarray, limit: float | np.ndarray) -> np.ndarray:
    """Per row, the largest t in [0, 1] with ``|start + t step| <= limit`` (``start``
    inside; 0 if it is not)."""
    vv = np.einsum("ij,ij->i", step, step)
    sv = np.einsum("ij,ij->i", start, step)
    room = np.asarray(limit, float) ** 2 - np.einsum("ij,ij->i", start, start)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-sv + np.sqrt(sv * sv + vv * np.maximum(room, 0.0))) / vv
    t = np.where(vv == 0.0, 1.0, np.where(room <= 0.0, 0.0, t))
    return np.minimum(t, 1.0)


def _constrained_step(
    jac: np.ndarray,
    res: np.ndarray,
    total: np.ndarray,
    change: np.ndarray,
    radius: np.ndarray | None,
    cap: float,
    project: bool,
    damping: float,
    svds: dict,
) -> np.ndarray:
    """Gauss-Newton step on the linearised residuals, with bones that would leave their balls
    frozen on the boundary (active set). With ``project`` the step goes to the smallest total
    that zeroes them (the null-space part gives back amplitude that does nothing)."""
    blocks = total.size // 3
    fixed = np.zeros(blocks, bool)
    step = np.zeros(total.size)
    for _ in range(blocks + 1):
        free = np.repeat(~fixed, 3)
        if not free.any():
            break
        r_eff = res + jac[:, ~free] @ step[~free]
        key = fixed.tobytes()
        if key not in svds:
            svds[key] = np.linalg.svd(jac[:, free], full_matrices=False)
        u, s, vt = svds[key]
        if s.size == 0 or s[0] <= 0.0:
            step[free] = 0.0
            break
        gain = s / (s * s + (damping + 1e-18) * s[0] * s[0])
        if project:
            xf = total[free]
            step[free] = vt.T @ (gain * (u.T @ (jac[:, free] @ xf - r_eff))) - xf
        else:
            step[free] = -(vt.T @ (gain * (u.T @ r_eff)))
        limits = np.where(fixed, 1.0, _block_limits(total, step, radius, change, cap))
        over = ~fixed & (limits < 1.0 - 1e-9)
        if not over.any():
            break
        for b in np.flatnonzero(over):
            step[3 * b : 3 * b + 3] *= limits[b]
        fixed |= over
    return step
