"""Tier 2: a whole session (preview on, key edits, a re-solve, a save) run as its own process
ends with status 0 on the running Blender: nothing of IKD is left for Blender's shutdown,
which runs after Python is gone (on 4.2 a Python UI class still registered then crashed
it, status 139)."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.blender

SESSION = Path(__file__).resolve().parent / "exit_session.py"


def test_a_session_exits_cleanly(ikd):
    env = dict(os.environ, BLENDER_USER_RESOURCES=tempfile.mkdtemp(prefix="ikd-exit-user-"))
    env.pop("PYTEST_XDIST_WORKER", None)
    out = subprocess.run(
        [sys.executable, str(SESSION)],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
        env=env,
    )
    assert "session done" in out.stdout, out.stderr[-2000:]
    assert out.returncode == 0, (out.returncode, out.stderr[-2000:])
