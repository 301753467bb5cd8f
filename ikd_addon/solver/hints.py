"""What the animator can do about a constraint the solve could not meet.

Two causes have a number the animator can act on:

* the target lies beyond the chain: farther from the head of the highest corrected bone (which
  no correction moves) than the links from there to the tip can span;
* the corrections are pinned at the amplitude limit: a wider bell gives the dynamics more time
  to respond. A narrow bell's effect at its peak grows about like the square of its width (and
  more slowly for wide ones), so ``width * sqrt(needed / allowed amplitude)`` is a lower bound
  on the width that can do it, with the amplitudes the model needs without the limit.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..dynamics.colliders import deepest_collider
from ..wording import plural
from . import status as st
from .step_planner import plan_step

if TYPE_CHECKING:
    from .group_solver import Group, Outcome
    from .solve import SolverSettings


def explain(group: Group, outcome: Outcome, settings: SolverSettings) -> list[str]:
    """One message per constraint of the group ('' for a met one)."""
    tol = group.tolerances
    unmet = ~(outcome.errors <= tol)
    if outcome.status == st.FAILED:
        return [outcome.message] * len(tol)
    if not unmet.any() or outcome.jz is None:
        return [""] * len(tol)
    model = group.model
    cap = settings.max_amplitude
    floor = plan_step(model, outcome.params, outcome.jz, None, cap)
    free = None
    out = []
    for k, con in enumerate(group.constraints):
        if not unmet[k]:
            out.append("")
            continue
        chain = group.unknowns.bones[k]
        if con.kind == "LOCATION":
            inside = _inside_collider(group, k)
            if inside:
                out.append(inside)
                continue
            distance, span = model.chain_reach(k, chain[-1])
            if distance > span:
                top = group.rig.names[chain[-1]]
                out.append(
                    f"the target is {(distance - span) * 100:.0f} cm beyond the chain's"
                    f" reach (from the head of '{top}')"
                )
                continue
        blocks = _blocks_of(group, k)
        if floor.at_cap[blocks].any():
            if free is None:
                free = plan_step(model, outcome.params, outcome.jz, None, math.inf)
            free_error = float(np.linalg.norm(free.raw[k]))
            if free_error <= tol[k]:
                total = outcome.params + free.change
                needed = float(np.max(np.linalg.norm(total.reshape(-1, 3)[blocks], axis=1)))
                frames = math.ceil(
                    con.width * math.sqrt(max(needed / cap, 1.0)) * settings.fps - 1e-9
                )
                out.append(
                    f"needs a width of at least {plural(frames, 'frame')} (the corrections are"
                    f" at their {cap:g} rad limit)"
                )
                continue
            out.append("the corrections are at their limit; try a wider bell or a longer chain")
            continue
        if outcome.errors[k] > 10.0 * tol[k]:
            out.append(
                f"{outcome.message}; a wider bell or a longer chain gives the"
                " correction more leverage"
                if outcome.message
                else "far from the target; try a wider bell or a longer chain"
            )
            continue
        out.append(outcome.message or "not met")
    return out


def _inside_collider(group: Group, k: int) -> str:
    """'' unless constraint ``k``'s target lies inside a collider of the bone's capsule: then
    the collider keeps the tip from it, and the message says which and how deep."""
    contact = group.sim.plan.contact
    if contact is None:
        return ""
    con = group.constraints[k]
    bone = group.rig.index(con.bone)
    found = deepest_collider(
        contact.colliders, group.targets[k], con.time, float(contact.radius[bone])
    )
    if found is None or contact.radius[bone] <= 0.0:
        return ""
    name, depth = found
    return (
        f"the target is {depth * 100:.1f} cm inside the collider '{name}', which keeps the"
        f" bone out of it (move the target out, or lower the bone's Collision Radius)"
    )


def _blocks_of(group: Group, constraint: int) -> np.ndarray:
    """Indices of a constraint's 3-amplitude blocks in the group's parameter vector."""
    start = group.unknowns.offsets[constraint] // 3
    return np.arange(start, start + len(group.unknowns.bones[constraint]))
