"""Pivot accelerations of every bone of every chain at once, whatever the chains' depth.

A rod's pivot (head) accelerates with its driver's head, plus the driver's angular acceleration
turning the offset between the two heads; the driver's angular acceleration in turn depends on
its own pivot's acceleration (docs/physics.md):

    a_k = acc_k + a_d + alpha_d x r_k,        alpha_d = free_d - p_d u_d x a_d

Substituting the second into the first makes each bone's pivot acceleration an affine map of
its driver's: ``a_k = M_k a_d + c_k`` with ``M_k = I + [r_k]x [p_d u_d]x`` and
``c_k = acc_k + free_d x r_k``. The maps along a chain are composed by doubling: each round
composes every bone's map with the one of the bone ``2^n`` levels above it, so
``ceil(log2(depth))`` rounds of three numpy calls reach the world, whose pivot does not
accelerate. The world is a column of its own (the last one), its map the identity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .bilinear import GATHER_MAX


@dataclass(frozen=True)
class Round:
    """One doubling round: every column's ancestor ``2^round`` levels up (``jump``; the world
    column, its own driver, once past the top), the columns not yet composed down to the world
    (``update``) and those among them whose matrix a later round still needs (``matrix``)."""

    jump: np.ndarray
    update: int  # first column of ``update``: columns go by depth, so it runs to the world
    matrix: int


def rounds(driver: np.ndarray) -> tuple[Round, ...]:
    """The doubling rounds for columns with these drivers (the world column last)."""
    world = driver.size - 1
    level = np.full(driver.size, -1)
    for k in range(world):  # columns go by depth: a driver comes before what it drives
        level[k] = 0 if driver[k] == world else level[driver[k]] + 1
    out = []
    jump, span = driver, 1
    while np.any(jump[:world] != world):
        update, matrix = (int(np.argmax(level[:world] >= n)) for n in (span, 2 * span))
        if not np.any(level[:world] >= 2 * span):
            matrix = world
        out.append(Round(jump, update, matrix))
        jump, span = jump[jump], 2 * span
    return tuple(out)


@dataclass(frozen=True)
class AffineMaps:
    """Every column's map in homogeneous coordinates [4 matrix columns, 4 rows, D, S]; the
    constant last row is set once, so one work array serves every right-hand side."""

    work: np.ndarray
    diagonal: np.ndarray  # a view of the matrix part's diagonal [3, D, S]

    @staticmethod
    def empty(columns: int, windows: int) -> AffineMaps:
        work = np.zeros((4, 4, columns, windows))
        work[:, 3] = 0.0
        work[3, 3] = 1.0
        return AffineMaps(work, work.reshape(16, columns, windows)[0:11:5])

    @property
    def translation(self) -> np.ndarray:
        """``c`` [3, D, S]: fill it before :meth:`solve`; it holds the result after."""
        return self.work[3, :3]

    def solve(self, r: np.ndarray, driver_pu: np.ndarray, rounds: tuple[Round, ...]) -> np.ndarray:
        """Pivot accelerations [3, D, S] from the offsets ``r`` from each driver's head, each
        driver's bone axis times its pivot constant ``3 / (2 l)``, and the translations."""
        maps = self.work[:, :3]  # maps[j, i]: row i of matrix column j (column 3: c)
        np.multiply(r[:, None], driver_pu[None], out=maps[:3])
        diagonal = self.diagonal
        diagonal -= np.add.reduce(driver_pu * r, axis=0)
        diagonal += 1.0
        big = r[0].size > GATHER_MAX
        for step in rounds:
            if big:
                _compose_by_rows(maps, step)
            else:
                above = self.work.take(step.jump, axis=2)
                np.add.reduce(maps[None] * above[:, :, None], axis=1, out=maps)
        return maps[3]


def _compose_by_rows(maps: np.ndarray, step: Round) -> None:
    """The gathered round's operations, row by row and only where they matter: translations of
    the columns not yet at the world, matrices of those a later round composes again (the
    gathered round's terms with the constant last row's zeros change no value)."""
    world = maps.shape[2] - 1
    own = maps[:, :, step.update : world]
    above = maps[3].take(step.jump[step.update : world], axis=1)
    translation = np.empty((3, *own.shape[2:]))
    for i in range(3):
        target = np.multiply(own[0, i], above[0], out=translation[i])
        target += own[1, i] * above[1]
        target += own[2, i] * above[2]
        target += own[3, i]
    if step.matrix < world:
        own = maps[:, :, step.matrix : world]
        above = maps[:3].take(step.jump[step.matrix : world], axis=2)
        matrix = np.empty((3, 3, *own.shape[2:]))
        for j in range(3):
            for i in range(3):
                target = np.multiply(own[0, i], above[j, 0], out=matrix[j, i])
                target += own[1, i] * above[j, 1]
                target += own[2, i] * above[j, 2]
        maps[:3, :, step.matrix : world] = matrix
    maps[3, :, step.update : world] = translation
