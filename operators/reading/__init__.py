"""Reading what Blender plays into the core: rigs, keyed trajectories, played offsets, keyed
settings, shape-key values, and the KD pose computed from them. Nothing here writes user data."""
