"""The batch command as the OpenJD template finds it: a PATH parameter's default is relative to
the template's folder, so this runs ``scripts/batch.py`` of the checkout around that folder
(pass ``-p BatchScript=...`` to use another copy)."""

from __future__ import annotations

import runpy
from pathlib import Path

runpy.run_path(
    str(Path(__file__).resolve().parents[2] / "scripts" / "batch.py"), run_name="__main__"
)
