"""Run the whole test suite inside Blender or with the bpy module.

    blender --background --factory-startup --python tests/run.py [-- pytest args]
    .venv/bin/python tests/run.py [pytest args]

Exits non-zero when a test fails (Blender itself would exit 0 after a script error otherwise).
"""

from __future__ import annotations

import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def pytest_args() -> list[str]:
    argv = sys.argv
    if "--" in argv:
        return argv[argv.index("--") + 1 :]
    if Path(argv[0]).name == "run.py":
        return argv[1:]
    return []


def main() -> int:
    import pytest

    return int(
        pytest.main(
            [
                "-q",
                "-c",
                str(TESTS / "pytest.ini"),
                "--rootdir",
                str(TESTS),
                str(TESTS),
                *pytest_args(),
            ]
        )
    )


if __name__ == "__main__":
    sys.path.insert(0, str(TESTS.parent))
    from scripts.exit_code import leave

    leave(main())
