"""Kinodynamics: the dynamic pose at time t is a short simulation over the window [t - W, t].

Every query time gets its own window simulation started from the kinematic state at ``t - W``,
so the result depends only on the keys inside that window (history-free). All windows of a call,
and all trajectory variants the solver asks for, run as one numpy batch; dynamic bones update
together at each substep, each driven by its nearest dynamic ancestor's state at that substep.

Physics per dynamic bone (a rigid rod pivoting about its moving head, see docs/physics.md)::

    alpha = -w0^2 theta - 2 zeta w0 (omega - omega*) + 3 / (2 l) * u x (g_f g - a_head)

integrated with substeps set in seconds: symplectic in the spring (no numerical damping, so the
decay is the animator's damping ratio) and implicit in the damper.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .rig import Rig, RigError
from .rotations import (
    cross,
    qaxis_y,
    qconj,
    qexp,
    qlog,
    qmul,
    qmul_conj,
    qnormalize,
    qrot,
    to_aos,
    to_cm,
)
from .trajectory import PoseSamples, Trajectory

# Highest spring rate per substep (w0 * dt) the integrator is trusted with.
MAX_STIFFNESS_PER_SUBSTEP = 1.0

VariantSampler = Callable[[np.ndarray], PoseSamples]
"""times [J] -> PoseSamples with rotation [P, J, B, 4] and location [P, J, B, 3]."""


@dataclass(frozen=True)
class KDSettings:
    """Window length and substep rate, both in seconds-based units."""

    window: float
    substep_hz: float = 240.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.window) and self.window >= 0.0):
            raise RigError("The window must be 0 or more seconds")
        if not (np.isfinite(self.substep_hz) and self.substep_hz > 0.0):
            raise RigError("The substep rate must be above 0 Hz")

    @property
    def substeps(self) -> int:
        if self.window == 0.0:
            return 0
        return max(1, math.ceil(self.window * self.substep_hz - 1e-9))

    @property
    def dt(self) -> float:
        n = self.substeps
        return self.window / n if n else 0.0


@dataclass
class KDPose:
    """KD poses at the query times, armature space. Arrays are ``[Q, B, ...]``."""

    times: np.ndarray
    rotation: np.ndarray
    head: np.ndarray
    tail: np.ndarray
    local_rotation: np.ndarray


def recommended_window(frequency: float, damping_ratio: float) -> float:
    """Shortest window (seconds) that keeps the window-start echo small: 3 / (zeta * w0)."""
    return 3.0 / (max(damping_ratio, 1e-3) * 2.0 * math.pi * frequency)


class KDSimulator:
    """Evaluates the KD state of a rig for a trajectory at any set of times."""

    def __init__(self, rig: Rig, settings: KDSettings) -> None:
        rig.validate()
        self.rig = rig
        self.settings = settings
        self.simulations_run = 0
        dyn = np.flatnonzero(rig.dynamic)
        w0 = 2.0 * math.pi * rig.frequency[dyn]
        if settings.substeps and dyn.size:
            worst = float(np.max(w0)) * settings.dt
            if worst > MAX_STIFFNESS_PER_SUBSTEP:
                bone = rig.names[int(dyn[int(np.argmax(w0))])]
                limit = MAX_STIFFNESS_PER_SUBSTEP / (2.0 * math.pi * settings.dt)
                raise RigError(
                    f"Bone '{bone}' is too stiff for the substep rate: frequency "
                    f"{rig.frequency[dyn].max():.1f} Hz needs at most {limit:.1f} Hz at "
                    f"{settings.substep_hz:.0f} substeps per second (raise the substep rate)"
                )
        self._dyn = dyn
        self._dyn_pos = {int(b): k for k, b in enumerate(dyn)}
        self._drivers = self._find_drivers()
        dt = settings.dt
        k = w0 * w0
        c = 2.0 * rig.damping_ratio[dyn] * w0
        inv = 1.0 / (1.0 + dt * c)
        self._c_keep = inv
        self._c_theta = dt * k * inv
        self._c_target = dt * c * inv
        self._c_force = dt * inv
        self._c_pivot = 1.5 / np.where(rig.length[dyn] > 0, rig.length[dyn], 1.0)
        g = rig.gravity_in_armature()
        self._gravity = (g[:, None] * rig.gravity_factor[dyn][None, :])[:, None, :]

    # ---- structure ----

    def _find_drivers(self) -> list[tuple[int, list[int]]]:
        """Per dynamic bone: (index of its nearest dynamic ancestor in the dynamic list or -1,
        the bones from below that ancestor down to the bone itself)."""
        rig = self.rig
        out = []
        for b in self._dyn:
            path = [int(b)]
            p = int(rig.parents[b])
            while p >= 0 and not rig.dynamic[p]:
                path.append(p)
                p = int(rig.parents[p])
            if p < 0:
                out.append((-1, [int(b)]))
            else:
                out.append((self._dyn_pos[p], path[::-1]))
        return out

    # ---- public API ----

    def evaluate(self, trajectory: Trajectory, times: np.ndarray) -> KDPose:
        """KD pose at every time in ``times`` (seconds)."""
        times = np.atleast_1d(np.asarray(times, dtype=float))

        def sampler(t: np.ndarray) -> PoseSamples:
            s = trajectory.sample(t)
            return PoseSamples(s.rotation[None], s.location[None])

        return self.evaluate_variants(sampler, np.zeros(len(times), dtype=int), times)

    def evaluate_variants(
        self, sampler: VariantSampler, variant: np.ndarray, times: np.ndarray
    ) -> KDPose:
        """KD poses for query ``s`` at ``times[s]`` on trajectory variant ``variant[s]``."""
        times = np.asarray(times, dtype=float)
        variant = np.asarray(variant, dtype=int)
        if not np.all(np.isfinite(times)):
            raise RigError("Query times must be finite")
        n = self.settings.substeps
        dt = self.settings.dt
        sample_times = self._window_times(times, n, dt)
        unique, inverse = np.unique(sample_times, return_inverse=True)
        inverse = inverse.reshape(sample_times.shape)
        samples = sampler(unique)
        rot = np.asarray(samples.rotation, float)
        if not (np.all(np.isfinite(rot)) and np.all(np.isfinite(samples.location))):
            raise RigError("The keyed motion has NaN or infinite values")
        variants, j_count = rot.shape[0], rot.shape[1]
        local_q = qnormalize(to_cm(rot.reshape(variants * j_count, -1, 4)))
        local_t = to_cm(np.asarray(samples.location, float).reshape(variants * j_count, -1, 3))
        flat = variant[:, None] * j_count + inverse
        self.simulations_run += len(times)
        if n == 0 or self._dyn.size == 0:
            state = None
        else:
            state = self._simulate(local_q, local_t, flat, inverse, j_count, variants, n, dt)
        return self._final_pose(local_q, local_t, flat[:, -1], state, times)

    # ---- internals ----

    @staticmethod
    def _window_times(times: np.ndarray, n: int, dt: float) -> np.ndarray:
        """Substep times ``[S, n + 1]``, from the window start to the query time.

        Windows that start on the global substep grid share sample times exactly, so samples are
        taken once for all of them.
        """
        if n == 0:
            return times[:, None].copy()
        k = np.arange(0, n + 1, dtype=float)
        grid = times / dt - n
        start = np.round(grid)
        on_grid = np.abs(grid - start) < 1e-7
        snapped = (start[:, None] + k[None, :]) * dt
        free = (times - n * dt)[:, None] + k[None, :] * dt
        return np.where(on_grid[:, None], snapped, free)

    def _simulate(
        self,
        local_q: np.ndarray,
        local_t: np.ndarray,
        flat: np.ndarray,
        inverse: np.ndarray,
        j_count: int,
        variants: int,
        n: int,
        dt: float,
    ) -> np.ndarray:
        rig = self.rig
        count = local_q.shape[1]
        world_q, world_p = self._kinematic_fk(local_q, local_t, count)
        dyn = self._dyn
        d_count = dyn.size
        # Finite differences use only samples inside each window: backward differences, and
        # forward ones at the window start. Neighbours are found per unique time, so a value
        # never depends on which other windows share the batch.
        back = np.arange(j_count)
        fwd = np.arange(j_count)
        fwd2 = np.arange(j_count)
        back[inverse[:, 1:]] = inverse[:, :-1]
        fwd[inverse[:, :-1]] = inverse[:, 1:]
        if n >= 2:
            fwd2[inverse[:, :-2]] = inverse[:, 2:]
        offs = (np.arange(variants) * j_count)[:, None]
        back_flat = (offs + back[None, :]).ravel()
        fwd_flat = (offs + fwd[None, :]).ravel()
        fwd2_flat = (offs + fwd2[None, :]).ravel()
        has_back = back_flat != np.arange(count)
        has_fwd2 = fwd2_flat != np.arange(count)
        inv_dt2 = 1.0 / (dt * dt)

        frame_q = np.empty((4, count, d_count))
        frame_t = np.zeros((3, count, d_count))
        acc_kin = np.zeros((3, count, d_count))
        acc_kin_start = np.zeros((3, count, d_count))
        for d, (drv, path) in enumerate(self._drivers):
            b = int(dyn[d])
            if drv < 0:
                frame_q[:, :, d] = world_q[:, :, b]
                p = world_p[:, :, b]
                acc_kin[:, :, d] = np.where(
                    has_back, (p[:, fwd_flat] - 2.0 * p + p[:, back_flat]) * inv_dt2, 0.0)
                acc_kin_start[:, :, d] = np.where(
                    has_fwd2, (p[:, fwd2_flat] - 2.0 * p[:, fwd_flat] + p) * inv_dt2, 0.0)
            else:
                q = None
                t = np.zeros((3, count))
                for bone in path:
                    rest_q = rig.rest_rotation[bone][:, None]
                    off = rig.rest_offset[bone][:, None] + qrot(rest_q, local_t[:, :, bone])
                    bone_q = qmul(rest_q, local_q[:, :, bone])
                    if q is None:
                        t = off
                        q = bone_q
                    else:
                        t = t + qrot(q, off)
                        q = qmul(q, bone_q)
                frame_q[:, :, d] = q
                frame_t[:, :, d] = t
        frame_w = qlog(qmul_conj(frame_q, frame_q[:, back_flat])) / dt
        start = flat[:, 0]
        start_next = fwd_flat[start]
        # Initial state: the kinematic pose and angular velocity at the window start.
        q = np.empty((4, len(start), d_count + 1))
        w = np.zeros((3, len(start), d_count + 1))
        alpha = np.zeros((3, len(start), d_count + 1))
        acc = np.zeros((3, len(start), d_count + 1))
        q[:, :, d_count] = np.array([1.0, 0.0, 0.0, 0.0])[:, None]
        for d in range(d_count):
            b = int(dyn[d])
            wq = world_q[:, :, b]
            q[:, :, d] = wq[:, start]
            w[:, :, d] = qlog(qmul_conj(wq[:, start_next], wq[:, start])) / dt
            p = world_p[:, :, b]
            if n >= 2:
                acc[:, :, d] = (p[:, fwd_flat[start_next]] - 2.0 * p[:, start_next]
                                + p[:, start]) * inv_dt2
        drv_idx = np.array([drv if drv >= 0 else d_count for drv, _ in self._drivers])
        has_driver = drv_idx < d_count
        c_keep, c_theta = self._c_keep, self._c_theta
        c_target, c_force, c_pivot = self._c_target, self._c_force, self._c_pivot
        gravity = self._gravity
        inv_dt = 1.0 / dt
        for k in range(n):
            idx = flat[:, k]
            idx_next = flat[:, k + 1]
            fq = q[:, :, drv_idx]
            fw = w[:, :, drv_idx]
            target_q = qmul(fq, frame_q[:, idx])
            target_w = fw + qrot(fq, frame_w[:, idx_next])
            a_head = acc_kin[:, idx] if k else acc_kin_start[:, idx]
            if has_driver.any():
                r = qrot(fq, frame_t[:, idx])
                a_head = (a_head + acc[:, :, drv_idx]
                          + cross(alpha[:, :, drv_idx], r) + cross(fw, cross(fw, r)))
            cur_q = q[:, :, :d_count]
            cur_w = w[:, :, :d_count]
            theta = qlog(qmul_conj(cur_q, target_q))
            axis = qaxis_y(cur_q)
            force = c_pivot * cross(axis, gravity - a_head)
            new_w = c_keep * cur_w - c_theta * theta + c_target * target_w + c_force * force
            alpha[:, :, :d_count] = (new_w - cur_w) * inv_dt
            acc[:, :, :d_count] = a_head
            w[:, :, :d_count] = new_w
            q[:, :, :d_count] = qnormalize(qmul(qexp(new_w * dt), cur_q))
        return q[:, :, :d_count]

    def _kinematic_fk(
        self, local_q: np.ndarray, local_t: np.ndarray, count: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """World (armature-space) rotation and head of every bone for every sample."""
        rig = self.rig
        b_count = rig.bone_count
        world_q = np.empty((4, count, b_count))
        world_p = np.empty((3, count, b_count))
        for b in range(b_count):
            rest_q = rig.rest_rotation[b][:, None]
            off = rig.rest_offset[b][:, None] + qrot(rest_q, local_t[:, :, b])
            bone_q = qmul(rest_q, local_q[:, :, b])
            p = int(rig.parents[b])
            if p < 0:
                world_q[:, :, b] = bone_q
                world_p[:, :, b] = off
            else:
                world_q[:, :, b] = qmul(world_q[:, :, p], bone_q)
                world_p[:, :, b] = world_p[:, :, p] + qrot(world_q[:, :, p], off)
        return world_q, world_p

    def _final_pose(
        self,
        local_q: np.ndarray,
        local_t: np.ndarray,
        sample: np.ndarray,
        state: np.ndarray | None,
        times: np.ndarray,
    ) -> KDPose:
        """Forward kinematics at the query times, with dynamic bones taken from the state."""
        rig = self.rig
        s_count = len(sample)
        b_count = rig.bone_count
        rot = np.empty((4, s_count, b_count))
        local = np.empty((4, s_count, b_count))
        head = np.empty((3, s_count, b_count))
        lq = local_q[:, sample]
        lt = local_t[:, sample]
        for b in range(b_count):
            rest_q = np.broadcast_to(rig.rest_rotation[b][:, None], (4, s_count))
            off = rig.rest_offset[b][:, None] + qrot(rest_q, lt[:, :, b])
            p = int(rig.parents[b])
            if p < 0:
                base_q = rest_q
                head[:, :, b] = off
            else:
                base_q = qmul(rot[:, :, p], rest_q)
                head[:, :, b] = head[:, :, p] + qrot(rot[:, :, p], off)
            if state is not None and rig.dynamic[b]:
                q = state[:, :, self._dyn_pos[b]]
                rot[:, :, b] = q
                local[:, :, b] = qnormalize(qmul(qconj(base_q), q))
            else:
                local[:, :, b] = lq[:, :, b]
                rot[:, :, b] = qmul(base_q, lq[:, :, b])
        y_axis = qaxis_y(rot)
        tail = head + y_axis * rig.length[None, None, :]
        return KDPose(times, to_aos(rot), to_aos(head), to_aos(tail), to_aos(local))

