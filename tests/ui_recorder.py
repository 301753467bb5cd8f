"""A recording layout for running panels' and lists' ``draw`` headless: every ``prop``,
``prop_search``, ``template_list`` and ``operator`` is checked against Blender's own RNA, so a
misspelt property or operator name fails here instead of only in a real window."""

from __future__ import annotations

import bpy


class UIError(AssertionError):
    """A layout call names something Blender does not have."""


def check_property(data, name: str, call: str) -> None:
    if data is None:
        raise UIError(f"{call}: no data for property {name!r}")
    if name not in data.bl_rna.properties:
        raise UIError(f"{call}: {type(data).__name__} has no property {name!r}")


def operator_type(idname: str):
    """The RNA of a registered operator ``module.name``; UIError if there is none."""
    module, _, name = idname.partition(".")
    try:
        return getattr(getattr(bpy.ops, module), name).get_rna_type()
    except (AttributeError, KeyError) as exc:
        raise UIError(f"operator {idname!r} is not registered") from exc


class OperatorProperties:
    """What ``layout.operator`` returns: only the operator's own properties can be set."""

    def __init__(self, idname: str) -> None:
        object.__setattr__(self, "_rna", operator_type(idname))
        object.__setattr__(self, "_idname", idname)

    def __setattr__(self, name: str, value) -> None:
        if name not in self._rna.properties:
            raise UIError(f"operator {self._idname!r} has no property {name!r}")


class RecordingLayout:
    """Stands in for ``UILayout``; ``calls`` lists what was drawn, in order."""

    def __init__(self, calls: list | None = None) -> None:
        object.__setattr__(self, "calls", [] if calls is None else calls)

    def __setattr__(self, name: str, value) -> None:
        if name not in bpy.types.UILayout.bl_rna.properties:
            raise UIError(f"UILayout has no attribute {name!r}")

    def _child(self, kind: str) -> RecordingLayout:
        self.calls.append((kind,))
        return RecordingLayout(self.calls)

    def row(self, **_kw) -> RecordingLayout:
        return self._child("row")

    def column(self, **_kw) -> RecordingLayout:
        return self._child("column")

    def box(self) -> RecordingLayout:
        return self._child("box")

    def split(self, **_kw) -> RecordingLayout:
        return self._child("split")

    def separator(self, **_kw) -> None:
        self.calls.append(("separator",))

    def label(self, text: str = "", icon: str = "NONE", **_kw) -> None:
        _check_icon(icon)
        self.calls.append(("label", text))

    def prop(self, data, name: str, icon: str = "NONE", **_kw) -> None:
        _check_icon(icon)
        check_property(data, name, "prop")
        self.calls.append(("prop", type(data).__name__, name))

    def prop_search(
        self, data, name: str, search_data, search_name: str, icon: str = "NONE", **_kw
    ) -> None:
        _check_icon(icon)
        check_property(data, name, "prop_search")
        check_property(search_data, search_name, "prop_search")
        self.calls.append(("prop_search", name, search_name))

    def template_list(
        self, list_type: str, list_id: str, data, name: str, active_data, active_name: str, **_kw
    ) -> None:
        if not hasattr(bpy.types, list_type):
            raise UIError(f"template_list: no UIList {list_type!r}")
        check_property(data, name, "template_list")
        check_property(active_data, active_name, "template_list")
        self.calls.append(("template_list", list_type, name))

    def operator(self, idname: str, icon: str = "NONE", **_kw) -> OperatorProperties:
        _check_icon(icon)
        self.calls.append(("operator", idname))
        return OperatorProperties(idname)


def _check_icon(icon: str) -> None:
    icons = bpy.types.UILayout.bl_rna.functions["prop"].parameters["icon"].enum_items
    if icon not in icons:
        raise UIError(f"no icon {icon!r}")


def draw_panel(panel_type, context) -> list:
    """Run ``panel_type.draw`` with a recording layout; the calls it made."""
    layout = RecordingLayout()
    panel = type("RecordedPanel", (), {"layout": layout})()
    panel_type.draw(panel, context)
    return layout.calls


def draw_list_item(list_type, context, data, item, active_name: str) -> list:
    layout = RecordingLayout()
    list_type.draw_item(list_type, context, layout, data, item, 0, data, active_name, 0)
    return layout.calls
