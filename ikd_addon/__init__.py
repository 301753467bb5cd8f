"""IKD core: kinodynamics window simulation and the inverse-kinodynamics solver.

Pure numpy (never imports bpy or mathutils), so it runs under plain pytest, in pipelines and
inside Blender alike. Times are in seconds, angles in radians, positions in armature units.
"""

from .constraints import Constraint
from .correction import CorrectedTrajectory, Correction
from .errors import ConstraintError, FCurveError, IKDError, RigError
from .rig import Rig
from .simulation import KDPose, KDSettings, KDSimulator, recommended_window
from .solver import SolveReport, SolverSettings, solve
from .trajectory import FunctionTrajectory, PoseSamples, SampledTrajectory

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
