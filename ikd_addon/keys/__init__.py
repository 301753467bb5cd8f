"""The keys IKD writes: correction keys that make Blender play a corrected trajectory, and baked
keys spliced into a curve."""
