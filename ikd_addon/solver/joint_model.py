"""The solver's model of one constraint group in joint space.

Why joint space: the window dynamics from bell amplitudes to the joints' KD local rotations at
the constraint times are close to linear, while the forward kinematics from those rotations to
a hand position are strongly non-linear near a straight arm. So the solver linearises only the
dynamics (``z = J a``, from finite differences or secant updates) and keeps the kinematics
exact: :meth:`JointModel.residuals` runs forward kinematics from the modelled joint rotations,
with no simulation, and :mod:`.step_planner` minimises it.

Joints are the bones the residuals depend on: for LOCATION and VELOCITY the whole path from the
root to the constrained bone, for POSE the bone itself. ``z`` is each joint's local rotation
change (rotation vector, right-multiplied) relative to the linearisation point, per query time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dynamics.rig import Rig
from ..numerics.rotations import qconj, qexp, qlog, qmul, qrot, to_cm
from .constraints import Constraint


@dataclass
class Measured:
    """A batch of simulated variants, reduced to what the model needs: per variant the
    joints' local rotations ``[4, P, Q, J]`` and the raw residuals ``[P, C, 3]``."""

    local: np.ndarray
    raw: np.ndarray


class JointModel:
    """Exact kinematics of a group's joints around a linearisation point."""

    def __init__(
        self, rig: Rig, constraints: list[Constraint], targets: list[np.ndarray], scales: np.ndarray
    ) -> None:
        self.rig = rig
        self.constraints = constraints
        self.targets = [np.asarray(t, float) for t in targets]
        self.scales = scales
        wanted: set[int] = set()
        for con in constraints:
            bone = rig.index(con.bone)
            wanted.add(bone)
            if con.kind != "POSE":
                wanted.update(rig.ancestors(bone))
        self.bones = np.array(sorted(wanted), dtype=int)
        col = {int(b): k for k, b in enumerate(self.bones)}
        self.parent_col = np.array([col.get(int(rig.parents[b]), -1) for b in self.bones])
        self.rest = to_cm(rig.rest_rotation[self.bones])  # [4, J]
        self.length = rig.length[self.bones]
        self.columns: list[tuple[str, int, int]] = []
        q = 0
        for con in constraints:
            self.columns.append((con.kind, col[rig.index(con.bone)], q))
            q += len(con.query_times)
        self.query_count = q
        # The armature's world placement per query time (set with the base pose).
        self.place_q = np.tile(to_cm(rig.world_rotation)[:, None], (1, q))
        self.place_t = np.tile(rig.world_translation[:, None], (1, q))
        self.place_s = rig.world_scale
        self._needs_local = any(con.kind == "POSE" for con in constraints)
        self.local0 = np.zeros((4, self.query_count, self.bones.size))
        self.offset = np.zeros((3, self.query_count, self.bones.size))
        self.outer_q = np.zeros((4, self.query_count, self.bones.size))
        self.outer_p = np.zeros((3, self.query_count, self.bones.size))
        self.rest_local = np.zeros((4, self.query_count, self.bones.size))

    @property
    def size(self) -> int:
        """Length of the flattened joint vector ``z``."""
        return 3 * self.query_count * self.bones.size

    def reduce(self, local: np.ndarray, raw: np.ndarray) -> Measured:
        """Keep the joints of simulated local rotations ``[P, Q, B, 4]`` and the residuals."""
        return Measured(to_cm(local[:, :, self.bones]), raw)

    def set_base(
        self,
        rotation: np.ndarray,
        head: np.ndarray,
        local: np.ndarray,
        placement: tuple[np.ndarray, np.ndarray, float] | None = None,
    ) -> None:
        """Linearise around one simulated pose (arrays ``[Q, B, k]``, armature space), with
        the armature's world placement at each query time (rotation [Q, 4], location, scale)."""
        if placement is not None:
            self.place_q, self.place_t = to_cm(placement[0]), to_cm(placement[1])
            self.place_s = float(placement[2])
        bones = self.bones
        self.local0 = to_cm(local[:, bones])
        rot = to_cm(rotation)
        pos = to_cm(head)
        parents = self.rig.parents[bones]
        outer_q = np.zeros((4, self.query_count, bones.size))
        outer_q[0] = 1.0
        outer_p = np.zeros((3, self.query_count, bones.size))
        has = parents >= 0
        outer_q[:, :, has] = rot[:, :, parents[has]]
        outer_p[:, :, has] = pos[:, :, parents[has]]
        # Each joint's head in its parent's frame (location keys included), fixed by the keys.
        self.offset = qrot(qconj(outer_q), pos[:, :, bones] - outer_p)
        self.outer_q, self.outer_p = outer_q, outer_p
        # rest * local at the base, so a modelled joint is one product away: rest_local exp(z).
        self.rest_local = qmul(self.rest[:, None, :], self.local0)

    def joint_offsets(self, measured: Measured) -> np.ndarray:
        """``z [P, size]`` of measured variants relative to the linearisation point."""
        z = qlog(qmul(qconj(self.local0)[:, None], measured.local))  # [3, P, Q, J]
        return np.moveaxis(z, 0, -1).reshape(z.shape[1], -1)

    def residuals(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Raw ``[P, C, 3]`` and scaled ``[P, 3C]`` residuals for joint vectors ``z [P, size]``."""
        count = z.shape[0]
        zc = np.moveaxis(z.reshape(count, self.query_count, self.bones.size, 3), -1, 0)
        turn = qexp(zc)  # [4, P, Q, J]
        local = qmul(self.local0[:, None], turn) if self._needs_local else None
        joint = qmul(self.rest_local[:, None], turn)  # rest * local, per joint
        world = np.empty_like(joint)
        head = np.empty((3, count, self.query_count, self.bones.size))
        for j, pc in enumerate(self.parent_col):
            if pc >= 0:
                parent_q, parent_p = world[:, :, :, pc], head[:, :, :, pc]
            else:
                parent_q = np.broadcast_to(self.outer_q[:, None, :, j], world.shape[:-1])
                parent_p = np.broadcast_to(self.outer_p[:, None, :, j], head.shape[:-1])
            world[:, :, :, j] = qmul(parent_q, joint[:, :, :, j])
            head[:, :, :, j] = parent_p + qrot(parent_q, self.offset[:, None, :, j])
        raw = np.empty((count, len(self.constraints), 3))
        for c, (kind, j, q) in enumerate(self.columns):
            if kind == "POSE":
                target = to_cm(self.targets[c])[:, None]
                raw[:, c] = np.moveaxis(qlog(qmul(qconj(target), local[:, :, q, j])), 0, -1)
                continue
            tails = [
                self._world_tail(world[:, :, q + k, j], head[:, :, q + k, j], j, q + k)
                for k in range(2 if kind == "VELOCITY" else 1)
            ]
            if kind == "LOCATION":
                raw[:, c] = tails[0] - self.targets[c]
            else:
                step = self.constraints[c].velocity_step
                raw[:, c] = (tails[1] - tails[0]) / (2.0 * step) - self.targets[c]
        scaled = (raw * self.scales[None, :, None]).reshape(count, -1)
        return raw, scaled

    def _world_tail(self, world: np.ndarray, head: np.ndarray, j: int, query: int) -> np.ndarray:
        """World tail ``[P, 3]`` of joint ``j`` from its armature rotation and head ``[k, P]``
        at query time ``query``."""
        y = np.zeros_like(head)
        y[1] = self.length[j]
        tail = head + qrot(world, y)
        tail = qrot(np.broadcast_to(self.place_q[:, query, None], world.shape), tail)
        return np.moveaxis(tail * self.place_s, 0, -1) + self.place_t[:, query]

    def chain_reach(self, constraint: int, top_bone: int) -> tuple[float, float]:
        """For a LOCATION constraint: the distance from ``top_bone``'s head (which the
        corrections cannot move) to the target, and the most the chain from there to the
        constrained tail can span (sum of its links), both in world units."""
        kind, j, q = self.columns[constraint]
        col = {int(b): k for k, b in enumerate(self.bones)}
        k = col[top_bone]
        head = qrot(self.outer_q[:, q, k], self.offset[:, q, k]) + self.outer_p[:, q, k]
        world_head = qrot(self.place_q[:, q], head) * self.place_s + self.place_t[:, q]
        span = float(self.length[j])
        walk = j
        while walk != k and walk >= 0:
            span += float(np.linalg.norm(self.offset[:, q, walk]))
            walk = int(self.parent_col[walk])
        span *= self.place_s
        return float(np.linalg.norm(self.targets[constraint] - world_head)), span
