"""The IKD layer: the KD motion added on top of the pose Blender plays, past a bone's
constraint stack (a Child Of at its end, whose target an IKD-owned empty keyed per frame)."""
