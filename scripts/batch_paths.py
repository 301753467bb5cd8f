"""Where the batch command may write: never over a file it reads nor one of its outputs over
another, and picture files named from armature names only inside their folder.

Armature names come from the file, which may be untrusted: ``../../x``, ``/etc/x``, ``a/b`` or a
reserved Windows name must not pick where a picture lands, and two names that sanitise alike
must not overwrite each other's pictures.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

RESERVED_NAMES = frozenset(
    ["CON", "PRN", "AUX", "NUL"] + [f"{kind}{n}" for kind in ("COM", "LPT") for n in range(10)]
)
MAX_STEM = 80  # characters, well under any file system's 255 with the picture suffixes
FALLBACK_STEM = "armature"


def real(path: Path | str) -> str:
    """The path with symbolic links and ``..`` resolved, in the file system's case."""
    return os.path.normcase(os.path.realpath(path))


def same_file(a: Path | str | None, b: Path | str | None) -> bool:
    """True when ``a`` and ``b`` name one file: the same resolved path, or two links (hard or
    symbolic) to it."""
    if a is None or b is None:
        return False
    if real(a) == real(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist yet: then only the resolved paths count
        return False


def clash(path: Path | None, others: Iterable[tuple[str, Path | None]]) -> str | None:
    """The label of the first of ``others`` that ``path`` names, or None."""
    if path is None:
        return None
    return next((label for label, other in others if same_file(path, other)), None)


def picture_stem(name: str) -> str:
    """A file name stem from an armature name: letters, digits, ``-``, ``_``, ``.`` and spaces
    kept, anything else (``/``, ``\\``, ``:``, NUL, control characters) replaced by ``_``; no
    leading or trailing dot or space (no ``..``, no hidden file), no reserved name."""
    kept = "".join(c if (c.isalnum() or c in "-_. ") and c.isprintable() else "_" for c in name)
    stem = kept.strip(" .")[:MAX_STEM].rstrip(" .") or FALLBACK_STEM
    if stem.split(".", 1)[0].upper() in RESERVED_NAMES:
        stem = "_" + stem
    return stem


def picture_stems(names: Iterable[str]) -> dict[str, str]:
    """Each name's stem, unique without regard to case (a case-insensitive file system would
    merge ``Rig`` and ``rig``): a later name that sanitises like an earlier one gets ``-2``,
    ``-3``..."""
    taken: set[str] = set()
    stems = {}
    for name in names:
        base = picture_stem(name)
        stem, n = base, 2
        while stem.casefold() in taken:
            stem, n = f"{base}-{n}", n + 1
        taken.add(stem.casefold())
        stems[name] = stem
    return stems


def inside(directory: Path, path: Path) -> bool:
    """True when ``path`` (resolved, links followed) is a file directly in ``directory``."""
    return os.path.dirname(real(path)) == real(directory)
