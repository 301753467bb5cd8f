"""What a solve did, bones and shape keys alike: for the operator's report, the sidebar and the
batch JSON."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...ikd_addon.shapes.shape_solver import ShapeSolveReport
from ...ikd_addon.solver import status as st
from ...ikd_addon.solver.solve import SolveReport


@dataclass
class SolveOutcome:
    report: SolveReport | ShapeSolveReport
    errors: np.ndarray  # per constraint, where the core's solve ended
    reread_errors: np.ndarray  # per constraint, as Blender plays the written keys
    seconds: float
    channels_written: int
    status: str = st.NONE
    message: str = ""
    subject: str = "constraint"
    unitless: bool = False  # shape-key values; else metres
    simulated: tuple[str, ...] = ()  # the dynamic bones the solve simulated

    def summary(self) -> str:
        worst = float(np.max(self.reread_errors)) if self.reread_errors.size else 0.0
        return st.summary(
            self.status,
            len(self.reread_errors),
            self.report.iterations,
            worst,
            self.seconds,
            self.message,
            source="re-read from the keys",
            subject=self.subject,
            unitless=self.unitless,
        )
