"""Sidebar panel and constraint list of IKD."""

from __future__ import annotations

from . import panels

register = panels.register
unregister = panels.unregister
