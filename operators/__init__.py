"""Blender side of IKD: property groups, reading what Blender plays, writing keys and bakes, the
preview and the thin operators (one folder each)."""

from __future__ import annotations

from .layer import carriers
from .ops import collider_ops, ikd_ops, shape_ops, timeline_ops
from .preview import bones, engine, shapes  # noqa: F401 (the adapters join the engine)
from .settings import markers, properties

_modules = (
    properties,
    ikd_ops,
    shape_ops,
    timeline_ops,
    collider_ops,
    engine,
    carriers,
    markers,
)


def register() -> None:
    for module in _modules:
        module.register()


def unregister() -> None:
    for module in reversed(_modules):
        module.unregister()
