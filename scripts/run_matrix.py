"""Run the suite on every Blender version of the matrix (``make test-matrix``).

    python scripts/run_matrix.py 4.2.23 4.5.17 5.0.1 5.3.1

Each version runs in its own venv ``.venv-matrix/<version>/`` (the Makefile creates them), one
version at a time on ``WORKERS`` pytest-xdist workers (2 unless the environment says otherwise);
the full pytest output goes to ``.venv-matrix/<version>/pytest.log``. Every version runs the
Blender tiers (``-m "not core"``); the core tier runs too only where ``.venv-core`` (Python 3.11,
numpy 1.26) does not already cover it. Prints one line per version, ``bpy <version>: N passed``,
with its wall time on stderr, and exits non-zero if any version has a failure.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MATRIX = ROOT / ".venv-matrix"
COUNT = re.compile(r"(\d+) (passed|failed|errors?|skipped|xfailed|xpassed|deselected)")


RUN_TIMEOUT = 3600
"""Seconds one version's suite may take (5 to 6 minutes here on a loaded machine, far less on
an idle one): past it, a hang is a failure."""

WITH_CORE_TIER = ("5.3.",)
"""The versions (prefixes) that run the core tier as well: bpy 5.3 is built for Python 3.13
and comes with numpy 2 (requirements-matrix.txt); the others share .venv-core's Python 3.11 and
numpy 1.26, where ``make test`` has run the core tier already."""


def pytest_command(version: str) -> list[str]:
    """The pytest run of one version: its tiers, on ``WORKERS`` xdist workers, whole modules
    to a worker."""
    python = MATRIX / version / "bin" / "python"
    tiers = [] if version.startswith(WITH_CORE_TIER) else ["-m", "not core"]
    workers = ["-n", os.environ.get("WORKERS", "2"), "--dist", "loadfile"]
    return [str(python), "-m", "pytest", "-q", "-p", "no:cacheprovider", *tiers, *workers]


def outcome_counts(output: str) -> dict[str, int]:
    """The counts of pytest's closing line (``3 failed, 180 passed, 2 errors in 60.1s``)."""
    lines = [line for line in output.splitlines() if COUNT.search(line) and " in " in line]
    if not lines:
        return {}
    return {
        kind.rstrip("s") if kind.startswith("error") else kind: int(n)
        for n, kind in COUNT.findall(lines[-1])
    }


def run_version(version: str) -> tuple[bool, dict[str, int], list[str]]:
    try:
        out = subprocess.run(
            pytest_command(version),
            cwd=ROOT / "tests",
            capture_output=True,
            text=True,
            check=False,
            timeout=RUN_TIMEOUT,
        )
    except subprocess.TimeoutExpired as exc:
        text = (
            (exc.stdout or b"").decode(errors="replace")
            if isinstance(exc.stdout, bytes)
            else (exc.stdout or "")
        )
        (MATRIX / version / "pytest.log").write_text(text)
        return False, outcome_counts(text), [f"TIMEOUT after {RUN_TIMEOUT} s (a hang)"]
    (MATRIX / version / "pytest.log").write_text(out.stdout + out.stderr)
    problems = [line for line in out.stdout.splitlines() if line.startswith(("FAILED ", "ERROR "))]
    counts = outcome_counts(out.stdout)
    ok = out.returncode == 0 and counts.get("passed", 0) > 0
    return ok, counts, problems


def main(versions: list[str]) -> int:
    if not versions:
        print("give the bpy versions to run", file=sys.stderr)
        return 2
    total: dict[str, int] = {}
    failed_versions = []
    for version in versions:
        start = time.monotonic()
        ok, counts, problems = run_version(version)
        seconds = time.monotonic() - start
        for kind, n in counts.items():
            total[kind] = total.get(kind, 0) + n
        shown = ", ".join(f"{n} {kind}" for kind, n in counts.items()) or "no test ran"
        print(f"bpy {version}: {shown}", flush=True)
        if not ok:
            failed_versions.append(version)
            for line in problems:
                print(f"    {line}")
            print(f"    log: {(MATRIX / version / 'pytest.log').relative_to(ROOT)}", flush=True)
        print(f"stage bpy {version}: {seconds:.1f} s", file=sys.stderr, flush=True)
    failed = total.get("failed", 0) + total.get("error", 0)
    print(f"matrix: {total.get('passed', 0)} passed, {failed} failed")
    if failed_versions:
        print(f"failing on bpy {', '.join(failed_versions)}", file=sys.stderr)
    return 1 if failed_versions else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
