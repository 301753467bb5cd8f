"""Inverse kinodynamics: constraints, bells, corrections and the solver that meets the targets."""
