"""Faults injected at the extension's write points: the Nth call of ``fcurve_io.write_keys``,
``fcurve_io.write_samples`` or ``channels.new_fcurve`` (wherever a module of the extension
imported them) raises, once or from then on.

These are the extension's own functions, not Blender's: Blender runs for real underneath, so a
fault leaves whatever the operator had written until then in the file, as an interrupt would.
The rollback's own writers (``writing.transaction``) are bound apart and never fail here: they
are what puts the file back.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

WRITE_POINTS = (
    ("curves.fcurve_io", "write_keys"),
    ("curves.fcurve_io", "write_samples"),
    ("curves.channels", "new_fcurve"),
)


@dataclass
class Counter:
    """Write calls seen, and the one (or the first of those) that fails."""

    fail_at: int | None = None
    error: type[BaseException] = RuntimeError
    persistent: bool = False
    calls: int = 0
    raised: int = 0
    where: list[str] = field(default_factory=list)

    def hit(self, name: str) -> None:
        self.calls += 1
        if self.fail_at is None:
            return
        if self.calls == self.fail_at or (self.persistent and self.calls > self.fail_at):
            self.raised += 1
            self.where.append(name)
            raise self.error(f"fault injected at write {self.calls} ({name})")


def _originals() -> dict[str, object]:
    out = {}
    for module, name in WRITE_POINTS:
        out[name] = getattr(sys.modules[f"ikd.operators.{module}"], name)
    return out


@contextmanager
def faults(
    fail_at: int | None = None,
    error: type[BaseException] = RuntimeError,
    persistent: bool = False,
) -> Iterator[Counter]:
    """Count the write calls inside; the ``fail_at``-th raises ``error`` (and every later one
    when ``persistent``). ``fail_at`` None only counts."""
    counter = Counter(fail_at, error, persistent)
    originals = _originals()
    wrapped = {}
    for name, function in originals.items():

        def wrapper(*args, _function=function, _name=name, **kwargs):
            counter.hit(_name)
            return _function(*args, **kwargs)

        wrapped[name] = wrapper
    patched = []
    for module_name, module in list(sys.modules.items()):
        if not module_name.startswith("ikd.operators") or module is None:
            continue
        for name, function in originals.items():
            if module.__dict__.get(name) is function:
                setattr(module, name, wrapped[name])
                patched.append((module, name, function))
    try:
        yield counter
    finally:
        for module, name, function in patched:
            setattr(module, name, function)
