"""The rig as the core sees it: bone hierarchy, rest frames and per-bone dynamics parameters.

Everything is in armature space; ``world_*`` place the armature in the world (glTF imports often
sit under a scaled parent), so the physics runs in world units whatever the rig's own units are.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import RigError
from ..numerics.rotations import matrix_to_quat, quat_conjugate, quat_multiply, quat_rotate

STANDARD_GRAVITY = (0.0, 0.0, -9.81)


@dataclass
class Rig:
    """Bones in parents-first order.

    ``rest_rotation[i]`` and ``rest_offset[i]`` are the bone's rest frame relative to its parent's
    rest frame (Blender's ``parent.matrix_local.inverted() @ bone.matrix_local``); for a root bone
    they are relative to the armature. ``keyed`` marks bones whose rotation is animated.
    ``keyed_range`` ``[B, 3]`` (lowest and highest frequency, lowest damping ratio over the
    shot), for bones whose dynamics settings are keyed: the plan takes each chain's window from
    the loosest and its substep rate from the stiffest values.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    rest_rotation: np.ndarray
    rest_offset: np.ndarray
    length: np.ndarray
    dynamic: np.ndarray
    keyed: np.ndarray
    frequency: np.ndarray
    damping_ratio: np.ndarray
    gravity_factor: np.ndarray
    world_rotation: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    world_translation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    world_scale: float = 1.0
    gravity: np.ndarray = field(default_factory=lambda: np.array(STANDARD_GRAVITY))
    rod_length: np.ndarray | None = None
    keyed_range: np.ndarray | None = None
    angle_limit: np.ndarray | float = 0.0  # radians around the keyed direction, 0 = off
    drag: np.ndarray | float = 0.0  # 1/s relative to the world, 0 = off
    wind_factor: np.ndarray | float = 1.0  # how much the force fields push the bone
    force_fields: tuple = ()  # fields.ForceField: the air the dynamic bones feel

    def __post_init__(self) -> None:
        n = len(self.names)
        if self.rod_length is None:
            self.rod_length = self.length
        self.rod_length = np.asarray(self.rod_length, dtype=float).reshape(n)
        self.parents = np.asarray(self.parents, dtype=int).reshape(n)
        self.rest_rotation = np.asarray(self.rest_rotation, dtype=float).reshape(n, 4)
        self.rest_offset = np.asarray(self.rest_offset, dtype=float).reshape(n, 3)
        self.length = np.asarray(self.length, dtype=float).reshape(n)
        self.dynamic = np.asarray(self.dynamic, dtype=bool).reshape(n)
        self.keyed = np.asarray(self.keyed, dtype=bool).reshape(n)
        for name in (
            "frequency",
            "damping_ratio",
            "gravity_factor",
            "angle_limit",
            "drag",
            "wind_factor",
        ):
            setattr(self, name, np.broadcast_to(np.asarray(getattr(self, name), float), n).copy())
        self.world_rotation = np.asarray(self.world_rotation, dtype=float).reshape(4)
        self.world_translation = np.asarray(self.world_translation, dtype=float).reshape(3)
        self.world_scale = float(self.world_scale)
        self.gravity = np.asarray(self.gravity, dtype=float).reshape(3)
        self.force_fields = tuple(self.force_fields)

    @property
    def bone_count(self) -> int:
        return len(self.names)

    def index(self, bone: str | int) -> int:
        """Bone index from a name or an index, with a clear error for a missing bone."""
        if isinstance(bone, (int, np.integer)):
            if not 0 <= bone < self.bone_count:
                raise RigError(f"Bone index {bone} is outside the rig")
            return int(bone)
        try:
            return self.names.index(bone)
        except ValueError:
            raise RigError(f"Bone '{bone}' is not in the armature") from None

    def validate(self) -> None:
        """Raise :class:`RigError` for data the simulation would turn into NaN or nonsense."""
        for i, p in enumerate(self.parents):
            if p >= i:
                raise RigError("Bones must be ordered parents first")
        arrays = (
            self.rest_rotation,
            self.rest_offset,
            self.length,
            self.rod_length,
            self.frequency,
            self.damping_ratio,
            self.gravity_factor,
            self.angle_limit,
            self.drag,
            self.wind_factor,
            self.world_rotation,
            self.world_translation,
            self.gravity,
        )
        if not all(np.all(np.isfinite(a)) for a in arrays) or not np.isfinite(self.world_scale):
            raise RigError("The rig has NaN or infinite values")
        if self.world_scale <= 0.0:
            raise RigError("The armature's world scale must be positive")
        dyn = self.dynamic
        if np.any(self.rod_length[dyn] <= 0.0):
            bad = self.names[int(np.flatnonzero(dyn & (self.rod_length <= 0.0))[0])]
            raise RigError(f"Dynamic bone '{bad}' has zero length")
        if np.any(self.frequency[dyn] <= 0.0):
            bad = self.names[int(np.flatnonzero(dyn & (self.frequency <= 0.0))[0])]
            raise RigError(f"Dynamic bone '{bad}' needs a frequency above 0 Hz")
        if np.any(self.damping_ratio[dyn] < 0.0):
            bad = self.names[int(np.flatnonzero(dyn & (self.damping_ratio < 0.0))[0])]
            raise RigError(f"Dynamic bone '{bad}' has a negative damping ratio")
        for name, value in (("angle limit", self.angle_limit), ("drag", self.drag)):
            if np.any(value[dyn] < 0.0):
                bad = self.names[int(np.flatnonzero(dyn & (value < 0.0))[0])]
                raise RigError(f"Dynamic bone '{bad}' has a negative {name}")
        if self.keyed_range is not None:
            check_keyed_settings(self, self.keyed_range[None, :, [0, 2, 2]])
            check_keyed_settings(self, self.keyed_range[None, :, [1, 2, 2]])

    def loosest(self) -> Rig:
        """The rig with each keyed bone at its lowest frequency and damping (for windows)."""
        return self._with_range(0)

    def stiffest(self) -> Rig:
        """The rig with each keyed bone at its highest frequency (for substep rates)."""
        return self._with_range(1)

    def _with_range(self, column: int) -> Rig:
        if self.keyed_range is None:
            return self
        return replace(
            self,
            frequency=self.keyed_range[:, column].copy(),
            damping_ratio=self.keyed_range[:, 2].copy(),
            keyed_range=None,
        )

    def gravity_in_armature(self) -> np.ndarray:
        """World gravity expressed in armature units and axes."""
        inv = quat_conjugate(self.world_rotation)
        return quat_rotate(inv, self.gravity) / self.world_scale

    def to_world(self, points: np.ndarray) -> np.ndarray:
        """Armature-space points ``[..., 3]`` to world space."""
        return quat_rotate(self.world_rotation, points) * self.world_scale + self.world_translation

    def ancestors(self, bone: int) -> list[int]:
        """Parent, grandparent, ... of ``bone``."""
        out = []
        p = int(self.parents[bone])
        while p >= 0:
            out.append(p)
            p = int(self.parents[p])
        return out

    @classmethod
    def from_rest_matrices(
        cls,
        names: tuple[str, ...] | list[str],
        parents: np.ndarray | list[int],
        rest_matrices: np.ndarray,
        length: np.ndarray | list[float],
        **kwargs: object,
    ) -> Rig:
        """Build from armature-space rest matrices ``[B, 4, 4]`` (Blender ``bone.matrix_local``)."""
        rest = np.asarray(rest_matrices, dtype=float)
        parents = np.asarray(parents, dtype=int)
        world_q = matrix_to_quat(rest[:, :3, :3])
        heads = rest[:, :3, 3]
        rel_q = world_q.copy()
        rel_t = heads.copy()
        for i, p in enumerate(parents):
            if p >= 0:
                inv = quat_conjugate(world_q[p])
                rel_q[i] = quat_multiply(inv, world_q[i])
                rel_t[i] = quat_rotate(inv, heads[i] - heads[p])
        return cls(
            names=tuple(names),
            parents=parents,
            rest_rotation=rel_q,
            rest_offset=rel_t,
            length=length,
            **kwargs,
        )


def check_keyed_settings(rig: Rig, settings: np.ndarray) -> None:
    """Refuse keyed dynamics settings ``[T, B, 3]`` (frequency, damping ratio, gravity factor)
    that the simulation cannot run: NaN, or a dynamic bone's frequency at or below 0 Hz or
    damping below 0."""
    settings = np.asarray(settings, float)
    if not np.all(np.isfinite(settings)):
        raise RigError("The keyed dynamics settings have NaN or infinite values")
    dyn = rig.dynamic
    for column, label in (
        (0, "keyed frequency must stay above 0 Hz"),
        (1, "keyed damping ratio must stay at 0 or above"),
    ):
        values = settings[..., dyn, column]
        bad = values <= 0.0 if column == 0 else values < 0.0
        if np.any(bad):
            bone = rig.names[
                int(
                    np.flatnonzero(dyn)[
                        np.flatnonzero(np.any(bad.reshape(-1, values.shape[-1]), axis=0))[0]
                    ]
                )
            ]
            raise RigError(f"Dynamic bone '{bone}': the {label}")
