"""The paper's examples as scenes anyone can open: each module builds one procedurally
(``build(small)`` returns a ``Shot``); ``SCENES`` lists them in the demo's order."""

from __future__ import annotations

from . import control_panel, grasp, hat, punch_widths, robot_punch, ymca_c

SCENES = {
    module.__name__.rsplit(".", 1)[1]: module.build
    for module in (punch_widths, hat, control_panel, ymca_c, grasp, robot_punch)
}
