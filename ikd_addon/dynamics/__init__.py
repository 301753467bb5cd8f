"""Kinodynamics: the rig, its dynamic chains, their windows and the window simulation (KD)."""
