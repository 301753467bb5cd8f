"""Each constraint's error per iteration from the last solve, stored for the sidebar."""

from __future__ import annotations

import json

import bpy


def store_histories(obj: bpy.types.Object, outcome) -> None:
    """The solve's error per iteration onto each enabled constraint it solved: the errors of
    the constraints solved together (one group), per iteration, as the solver measured them."""
    history = [float(e) for e in outcome.report.error_history]
    for item in obj.ikd.constraints:
        if item.enabled:
            item.error_history = json.dumps(history)


def clear_histories(obj: bpy.types.Object) -> None:
    for item in obj.ikd.constraints:
        item.error_history = "[]"


def history(item) -> list[float]:
    try:
        values = json.loads(item.error_history)
    except ValueError:
        return []
    return [float(v) for v in values] if isinstance(values, list) else []
