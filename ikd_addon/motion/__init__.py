"""The keyed motion: trajectories sampled from curves, what Blender plays besides the keys, and
which frames an edit of the keys reaches."""
