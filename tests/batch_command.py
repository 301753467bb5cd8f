"""The documented headless batch command (``scripts/batch.py``) in a fresh process."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_batch(*args: str, report: Path | None = None) -> tuple[int, dict | None, str]:
    """The batch command in a fresh process: exit code, JSON report (if written), stderr."""
    command = [sys.executable, str(ROOT / "scripts" / "batch.py"), *args]
    if report is not None:
        command += ["--report", str(report)]
    run = subprocess.run(command, capture_output=True, text=True, timeout=600, check=False)
    document = json.loads(report.read_text()) if report is not None and report.exists() else None
    return run.returncode, document, run.stderr
