"""Count the numpy calls a piece of engine code makes: its fixed cost per call, whatever the batch.

Inputs are viewed as a counting ndarray subclass, and numpy's array constructors return it while
counting, so every ufunc (operators included), array function, array method and index operation
the code runs on them is counted. The values computed are the same as without counting.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

import numpy as np

_METHODS = (
    "take",
    "copy",
    "reshape",
    "transpose",
    "sum",
    "any",
    "all",
    "max",
    "min",
    "astype",
    "ravel",
    "fill",
    "put",
    "dot",
    "swapaxes",
    "repeat",
)
_CONSTRUCTORS = ("empty", "zeros", "ones", "full")


class CallCounter:
    """Counts of numpy calls by kind."""

    def __init__(self) -> None:
        self.ufuncs = 0
        self.functions = 0
        self.methods = 0
        self.indexing = 0

    @property
    def calls(self) -> int:
        """Everything that goes through numpy's dispatch: ufuncs, functions and methods."""
        return self.ufuncs + self.functions + self.methods

    @property
    def total(self) -> int:
        """Calls plus index operations (``a[i]``, ``a[i] = v``)."""
        return self.calls + self.indexing


_active: list[CallCounter] = []


def _plain(value: object) -> object:
    if isinstance(value, Counted):
        return value.view(np.ndarray)
    if isinstance(value, tuple):
        return tuple(_plain(v) for v in value)
    return value


def wrap(value: object) -> object:
    if type(value) is np.ndarray:
        return value.view(Counted)
    if isinstance(value, tuple):
        return tuple(wrap(v) for v in value)
    if isinstance(value, list):
        return [wrap(v) for v in value]
    return value


def _count(kind: str) -> None:
    if _active:
        counter = _active[-1]
        setattr(counter, kind, getattr(counter, kind) + 1)


class Counted(np.ndarray):
    """An ndarray whose numpy operations are counted while a counter is active."""

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        _count("ufuncs")
        if "out" in kwargs:
            kwargs["out"] = _plain(kwargs["out"])
        result = getattr(ufunc, method)(*_plain(inputs), **kwargs)
        return wrap(result)

    def __array_function__(self, func, types, args, kwargs):
        _count("functions")
        plain_args = tuple(
            _plain(a) if not isinstance(a, list) else [_plain(v) for v in a] for a in args
        )
        plain_kwargs = {k: _plain(v) for k, v in kwargs.items()}
        return wrap(func(*plain_args, **plain_kwargs))

    def __getitem__(self, key):
        _count("indexing")
        return wrap(np.ndarray.__getitem__(self.view(np.ndarray), _plain(key)))

    def __setitem__(self, key, value):
        _count("indexing")
        np.ndarray.__setitem__(self.view(np.ndarray), _plain(key), _plain(value))


def _method(name: str) -> Callable:
    base = getattr(np.ndarray, name)

    def counted(self, *args, **kwargs):
        _count("methods")
        kwargs = {k: _plain(v) for k, v in kwargs.items()}
        return wrap(base(self.view(np.ndarray), *_plain(args), **kwargs))

    counted.__name__ = name
    return counted


for _name in _METHODS:
    setattr(Counted, _name, _method(_name))


@contextlib.contextmanager
def counting() -> Iterator[CallCounter]:
    """Count numpy calls on Counted arrays, and make numpy's constructors return them."""
    counter = CallCounter()
    saved = {name: getattr(np, name) for name in _CONSTRUCTORS}

    def constructor(original: Callable) -> Callable:
        def build(*args, **kwargs):
            _count("functions")
            return original(*args, **kwargs).view(Counted)

        return build

    _active.append(counter)
    try:
        for name, original in saved.items():
            setattr(np, name, constructor(original))
        yield counter
    finally:
        for name, original in saved.items():
            setattr(np, name, original)
        _active.pop()


def count_calls(function: Callable, *args: object) -> tuple[CallCounter, object]:
    """Run ``function`` on ``args`` (arrays viewed as Counted) and count its numpy calls."""
    wrapped = [wrap(a) if isinstance(a, np.ndarray) else a for a in args]
    with counting() as counter:
        result = function(*wrapped)
    return counter, _plain(result)
