"""Which dynamic bone drives which: the structure the window simulation is planned from.

A dynamic bone is driven by its nearest dynamic ancestor (its *driver*), through any keyed,
non-dynamic bones in between, or by the world when it hangs from keyed bones only. Dynamic bones
that share a top-most dynamic ancestor form one independent *chain*: no force crosses between
chains, so each gets its own window and substep rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .rig import Rig


@dataclass(frozen=True)
class ChainStructure:
    """Dynamic bones (rig indices, parents first) and how they hang together.

    ``driver[k]`` is the position (in ``bones``) of bone k's driver, -1 for the world;
    ``chain[k]`` the chain it belongs to; ``level[k]`` its depth counted in dynamic bones
    (0 for a chain's top bone); ``path[k]`` the rig bones from below the driver down to the
    bone itself (keyed in-between bones first).
    """

    bones: np.ndarray
    driver: np.ndarray
    chain: np.ndarray
    level: np.ndarray
    path: tuple[tuple[int, ...], ...]

    @property
    def count(self) -> int:
        return int(self.bones.size)

    @property
    def chain_count(self) -> int:
        return int(self.chain.max()) + 1 if self.bones.size else 0

    def members(self, chain: int) -> np.ndarray:
        """Positions (in ``bones``) of the chain's bones, parents first."""
        return np.flatnonzero(self.chain == chain)

    def leaves(self, chain: int) -> list[int]:
        """Positions of the chain's bones that drive no other bone (the tips)."""
        members = self.members(chain)
        driving = set(int(d) for d in self.driver[members] if d >= 0)
        return [int(k) for k in members if int(k) not in driving]


def chain_structure(rig: Rig) -> ChainStructure:
    """Drivers, chains, dynamic depth and keyed paths of the rig's dynamic bones."""
    bones = np.flatnonzero(rig.dynamic)
    position = {int(b): k for k, b in enumerate(bones)}
    driver = np.full(bones.size, -1, dtype=int)
    chain = np.full(bones.size, -1, dtype=int)
    level = np.zeros(bones.size, dtype=int)
    paths: list[tuple[int, ...]] = []
    chains = 0
    for k, b in enumerate(bones):
        path = [int(b)]
        p = int(rig.parents[b])
        while p >= 0 and not rig.dynamic[p]:
            path.append(p)
            p = int(rig.parents[p])
        if p < 0:
            chain[k] = chains
            chains += 1
            paths.append((int(b),))
        else:
            d = position[p]
            driver[k] = d
            chain[k] = chain[d]
            level[k] = level[d] + 1
            paths.append(tuple(path[::-1]))
    return ChainStructure(bones, driver, chain, level, tuple(paths))
