"""IKD core: kinodynamics window simulation and the inverse-kinodynamics solver.

Pure numpy (never imports bpy or mathutils), so it runs under plain pytest, in pipelines and
inside Blender alike. Times are in seconds, angles in radians, positions in armature units.
"""

from .dynamics.rig import Rig
from .dynamics.simulation import KDPose, KDSettings, KDSimulator, recommended_window
from .errors import ConstraintError, FCurveError, IKDError, RigError
from .motion.trajectory import FunctionTrajectory, PoseSamples, SampledTrajectory
from .solver.constraints import Constraint
from .solver.correction import CorrectedTrajectory, Correction
from .solver.solve import SolveReport, SolverSettings, solve

__all__ = [
    "Constraint",
    "ConstraintError",
    "CorrectedTrajectory",
    "Correction",
    "FCurveError",
    "FunctionTrajectory",
    "IKDError",
    "KDPose",
    "KDSettings",
    "KDSimulator",
    "PoseSamples",
    "Rig",
    "RigError",
    "SampledTrajectory",
    "SolveReport",
    "SolverSettings",
    "recommended_window",
    "solve",
]
