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
        return argv[argv.index("--") + 1:]
    if Path(argv[0]).name == "run.py":
        return argv[1:]
    return []


def main() -> int:
    import pytest

    return int(pytest.main(["-q", "-c", str(TESTS / "pytest.ini"), "--rootdir", str(TESTS),
                            str(TESTS), *pytest_args()]))


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    bpy_module = sys.modules.get("bpy")
    if bpy_module is not None and bpy_module.app.binary_path:
        import os  # inside a Blender binary: leave with the code, not Blender's own

        os._exit(code)
    sys.exit(code)
