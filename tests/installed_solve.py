"""Run in a fresh process: install the built zip into an isolated user folder, enable it, solve.

Used by test_packaging.py; prints one JSON line with what it found.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="ikd-user-")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import bpy  # noqa: E402, I001 - bpy first: it makes addon_utils importable
import addon_utils  # noqa: E402

zip_path = Path(sys.argv[1])
result = bpy.ops.extensions.package_install_files(
    filepath=str(zip_path), repo="user_default", enable_on_install=True
)
module = "bl_ext.user_default.ikd"
enabled = module in {a.module for a in bpy.context.preferences.addons}
if not enabled:
    addon_utils.enable(module, default_set=True)
    enabled = module in {a.module for a in bpy.context.preferences.addons}

from scripts.scenes import aim_hand, punch_scene  # noqa: E402

obj = punch_scene(reset=False)
item, _ = aim_hand(obj, [0.02, 0.0, -0.02])
solve = bpy.ops.ikd.solve()
operator_module = bpy.types.IKD_OT_solve.__module__
installed = Path(os.environ["BLENDER_USER_RESOURCES"]).rglob("blender_manifest.toml")
print(
    json.dumps(
        {
            "install": sorted(result),
            "enabled": enabled,
            "solve": sorted(solve),
            "status": item.status,
            "error": item.error,
            "module": operator_module,
            "installed_manifests": [str(p) for p in installed],
        }
    )
)
