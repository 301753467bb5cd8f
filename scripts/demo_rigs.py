"""Procedural rigs and motions shared by the demo, the benchmark and the tests."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ikd_addon.dynamics.rig import Rig
from ikd_addon.motion.trajectory import FunctionTrajectory, PoseSamples
from ikd_addon.numerics.rotations import quat_from_rotvec, quat_multiply

PUNCH_FPS = 24.0


def smoothstep(x: np.ndarray) -> np.ndarray:
    """C2 ease from 0 to 1 over [0, 1], held outside."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


@dataclass
class PunchScene:
    """A 3-bone arm keyed to punch forward; contact (full extension) at ``contact_time``."""

    rig: Rig
    trajectory: FunctionTrajectory
    contact_time: float
    fps: float
    frame_range: tuple[int, int]


# Key poses (rotation vectors, radians): chambered, extended at contact, recovered.
_UPPER = np.array([[-0.9, 0.0, 0.35], [0.25, 0.0, -0.05], [-0.3, 0.0, 0.2]])
_FORE = np.array([[-1.9, 0.0, 0.0], [-0.45, 0.0, 0.0], [-1.2, 0.0, 0.0]])
_HAND = np.array([[0.5, 0.0, 0.0], [0.0, 0.0, 0.0], [0.3, 0.0, 0.0]])
_KEY_FRAMES = (2.0, 12.0, 24.0)


def punch_arm(
    frequency: float = 5.0,
    damping_ratio: float = 0.5,
    gravity_factor: float = 1.0,
    scale: float = 1.0,
    fps: float = PUNCH_FPS,
) -> PunchScene:
    """The punch used throughout: upper arm, forearm and hand, all dynamic and keyed."""
    names = ("UpperArm", "Forearm", "Hand")
    length = np.array([0.30, 0.28, 0.09]) * scale
    offsets = np.array([[0.0, 0.0, 1.4], [0.0, 0.30, 0.0], [0.0, 0.28, 0.0]]) * scale
    rig = Rig(
        names=names,
        parents=np.array([-1, 0, 1]),
        rest_rotation=np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)),
        rest_offset=offsets,
        length=length,
        dynamic=np.ones(3, bool),
        keyed=np.ones(3, bool),
        frequency=frequency,
        damping_ratio=damping_ratio,
        gravity_factor=gravity_factor,
    )
    key_times = np.array(_KEY_FRAMES) / PUNCH_FPS
    poses = np.stack((_UPPER, _FORE, _HAND), axis=1)  # [key, bone, 3]

    def motion(times: np.ndarray) -> PoseSamples:
        t = np.asarray(times, float)
        a = smoothstep((t - key_times[0]) / (key_times[1] - key_times[0]))[..., None, None]
        b = smoothstep((t - key_times[1] - 2.0 / PUNCH_FPS) / (key_times[2] - key_times[1]))
        b = b[..., None, None]
        rv = poses[0] * (1 - a) + poses[1] * a
        rv = rv * (1 - b) + poses[2] * b
        rot = quat_from_rotvec(rv)
        loc = np.zeros((*t.shape, 3, 3))
        return PoseSamples(rot, loc)

    return PunchScene(rig, FunctionTrajectory(3, motion), key_times[1], fps, (0, 36))


def _solve_smoothstep(fraction: float) -> float:
    """The x in [0, 1] where ``smoothstep(x) == fraction`` (bisection: smoothstep is monotone)."""
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if smoothstep(np.array(mid)) < fraction else (lo, mid)
    return 0.5 * (lo + hi)


HARD_PUNCH_WINDOW = 0.5  # seconds: the relaxed arms below need about this much to settle
_CLAVICLE = np.array([[0.1, 0.0, -0.15], [-0.05, 0.0, 0.25], [0.05, 0.0, 0.0]])


def relaxed_punch(
    frequency: float,
    damping_ratio: float,
    extension_seconds: float = 10.0 / PUNCH_FPS,
    contact_fraction: float = 1.0,
    travel: float = 1.0,
    clavicle: bool = False,
    wrist: float = 1.5,
    fps: float = PUNCH_FPS,
) -> PunchScene:
    """A loose punch: the arm of :func:`punch_arm` held chambered, then extended in
    ``extension_seconds`` and recovered; no gravity. Contact is where the keys have covered
    ``contact_fraction`` of the extension (1 = full extension, the hand at rest); ``travel``
    scales the chambered pose's distance from the extended one. The hand is held firmer than
    the arm, at ``wrist`` times its frequency and a damping ratio of at least 0.5.

    With ``clavicle`` a keyed, non-dynamic ``Clavicle`` bone carries the arm and shrugs
    forward during the punch; it is one of the corrected bones (chain length 3).
    """
    names: tuple[str, ...] = ("UpperArm", "Forearm", "Hand")
    parents = [-1, 0, 1]
    length = [0.30, 0.28, 0.09]
    offsets = [[0.0, 0.0, 1.4], [0.0, 0.30, 0.0], [0.0, 0.28, 0.0]]
    dynamic = [True, True, True]
    key_poses = [_UPPER, _FORE, _HAND]
    if clavicle:
        names = ("Clavicle", *names)
        parents = [-1, 0, 1, 2]
        length = [0.15, *length]
        offsets = [[0.0, -0.15, 1.4], [0.0, 0.15, 0.0], *offsets[1:]]
        dynamic = [False, *dynamic]
        key_poses = [_CLAVICLE, *key_poses]
    count = len(names)
    rig = Rig(
        names=names,
        parents=np.array(parents),
        rest_rotation=np.tile([1.0, 0.0, 0.0, 0.0], (count, 1)),
        rest_offset=np.array(offsets),
        length=np.array(length),
        dynamic=np.array(dynamic),
        keyed=np.ones(count, bool),
        frequency=np.where(np.array(names) == "Hand", wrist * frequency, frequency),
        damping_ratio=np.where(np.array(names) == "Hand", max(damping_ratio, 0.5), damping_ratio),
        gravity_factor=0.0,
    )
    start = HARD_PUNCH_WINDOW + 4.0 / PUNCH_FPS
    end = start + extension_seconds
    hold = 2.0 / PUNCH_FPS
    recovery = 12.0 / PUNCH_FPS
    poses = np.stack(key_poses, axis=1)  # [key, bone, 3]
    poses[0] = poses[1] + travel * (poses[0] - poses[1])

    def motion(times: np.ndarray) -> PoseSamples:
        t = np.asarray(times, float)
        a = smoothstep((t - start) / extension_seconds)[..., None, None]
        b = smoothstep((t - end - hold) / recovery)[..., None, None]
        rv = poses[0] * (1 - a) + poses[1] * a
        rv = rv * (1 - b) + poses[2] * b
        return PoseSamples(quat_from_rotvec(rv), np.zeros((*t.shape, count, 3)))

    contact = start + extension_seconds * _solve_smoothstep(contact_fraction)
    last = int(np.ceil((end + hold + recovery + 0.25) * fps))
    return PunchScene(rig, FunctionTrajectory(count, motion), contact, fps, (0, last))


def punch_2hz() -> PunchScene:
    """Relaxed arm, 2 Hz, damping ratio 0.3 (uncorrected miss 34 cm)."""
    return relaxed_punch(2.0, 0.3, travel=0.6)


def punch_1p5hz() -> PunchScene:
    """Very loose arm, 1.5 Hz, damping ratio 0.2 (miss 29 cm)."""
    return relaxed_punch(1.5, 0.2, travel=0.8)


def punch_1p5hz_clavicle() -> PunchScene:
    """The 1.5 Hz / 0.2 arm on a keyed, non-dynamic clavicle that is corrected too (25 cm)."""
    return relaxed_punch(1.5, 0.2, travel=0.8, clavicle=True)


def punch_2hz_early_contact() -> PunchScene:
    """The 2 Hz / 0.3 arm meeting its target at 80% of the extension, the keyed hand still
    moving at 4.2 m/s (miss 20 cm)."""
    return relaxed_punch(2.0, 0.3, contact_fraction=0.8)


def punch_2p5hz_fast() -> PunchScene:
    """2.5 Hz / 0.4, a fast extension met at 92%, the keyed hand at 4.8 m/s (miss 23 cm)."""
    return relaxed_punch(2.5, 0.4, extension_seconds=0.24, contact_fraction=0.92)


def punch_3hz() -> PunchScene:
    """3 Hz, damping ratio 0.5 (miss 34 cm)."""
    return relaxed_punch(3.0, 0.5)


HARD_PUNCHES = {
    "2 Hz / 0.3": punch_2hz,
    "1.5 Hz / 0.2": punch_1p5hz,
    "1.5 Hz / 0.2 + clavicle": punch_1p5hz_clavicle,
    "2 Hz / 0.3, contact at 80%": punch_2hz_early_contact,
    "2.5 Hz / 0.4, 4.8 m/s": punch_2p5hz_fast,
    "3 Hz / 0.5": punch_3hz,
}
"""The six hard punches of the benchmark and the tests, by label."""


def hard_punch_chain(scene: PunchScene) -> int:
    """Keyed ancestors of the hand corrected with it: the whole arm (and the clavicle)."""
    return scene.rig.bone_count - 1


def chain_rig(
    chains: int,
    depth: int,
    frequency: float = 3.0,
    damping_ratio: float = 0.5,
    bone_length: float = 0.1,
) -> tuple[Rig, FunctionTrajectory]:
    """``chains`` dynamic chains of ``depth`` bones under one keyed root that swings and moves."""
    names = ["Root"]
    parents = [-1]
    offsets = [[0.0, 0.0, 1.0]]
    rest = [[1.0, 0.0, 0.0, 0.0]]
    for c in range(chains):
        angle = 2.0 * np.pi * c / max(chains, 1)
        tilt = quat_from_rotvec(np.array([0.0, 0.0, angle]))
        for d in range(depth):
            names.append(f"Chain{c}.{d}")
            parents.append(0 if d == 0 else len(names) - 2)
            offsets.append([0.0, 0.1 if d == 0 else bone_length, 0.0])
            rest.append(tilt if d == 0 else [1.0, 0.0, 0.0, 0.0])
    count = len(names)
    dynamic = np.ones(count, bool)
    dynamic[0] = False
    keyed = np.zeros(count, bool)
    keyed[0] = True
    rig = Rig(
        names=tuple(names),
        parents=np.array(parents),
        rest_rotation=np.array(rest),
        rest_offset=np.array(offsets),
        length=np.full(count, bone_length),
        dynamic=dynamic,
        keyed=keyed,
        frequency=frequency,
        damping_ratio=damping_ratio,
        gravity_factor=1.0,
    )

    def motion(times: np.ndarray) -> PoseSamples:
        t = np.asarray(times, float)
        rot = np.zeros((*t.shape, count, 4))
        rot[..., 0] = 1.0
        swing = 0.6 * np.sin(2.0 * np.pi * 0.8 * t)
        rot[..., 0, :] = quat_multiply(
            quat_from_rotvec(np.stack((0.0 * t, 0.0 * t, swing), -1)),
            quat_from_rotvec(np.stack((0.3 * np.sin(2.0 * np.pi * 1.3 * t), 0.0 * t, 0.0 * t), -1)),
        )
        loc = np.zeros((*t.shape, count, 3))
        loc[..., 0, 1] = 0.4 * np.sin(2.0 * np.pi * 0.5 * t)
        return PoseSamples(rot, loc)

    return rig, FunctionTrajectory(count, motion)
