"""Rotations, Blender's rotation modes and finite differences: the maths every other part uses."""
