"""Dynamic shape keys: their KD, their keyed values and inertia, the SHAPE solve and its keys."""
