"""Headless batch: solve and bake every armature with IKD constraints in a .blend.

    python scripts/batch.py shot.blend --solve --bake --output out.blend --report out.json
    blender -b shot.blend --python scripts/batch.py -- --solve --bake --output out.blend \
        --report out.json

With the bpy module the extension is loaded from this checkout unless an installed copy is
already enabled. Exit code 0 when every armature solved (CONVERGED or UNREACHABLE reported in
the JSON), 1 when an armature was refused or failed, 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import atexit
import importlib.util
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def ensure_extension() -> None:
    """Register IKD from this checkout if no installed copy provides it."""
    import bpy

    if hasattr(bpy.types.Object, "ikd"):
        return
    module = sys.modules.get("ikd")
    if module is None:
        spec = importlib.util.spec_from_file_location(
            "ikd", ROOT / "__init__.py", submodule_search_locations=[str(ROOT)])
        module = importlib.util.module_from_spec(spec)
        sys.modules["ikd"] = module
        spec.loader.exec_module(module)
    module.register()
    if not bpy.app.binary_path:
        # The bpy module shuts Blender down from an exit hook it installs on import; Python
        # handlers still registered then crash it on some versions (signal 11 on 4.2). Exit
        # hooks run last-in first-out, so this one unregisters IKD before that shutdown.
        atexit.register(_unregister_at_exit, module)


def _unregister_at_exit(module) -> None:
    import bpy

    if hasattr(bpy.types.Object, "ikd"):
        module.unregister()


def _solving():
    """The operators package of whichever copy of the extension is registered."""
    import bpy

    name = bpy.types.IKD_OT_solve.__module__.rsplit(".", 1)[0]
    return importlib.import_module(name + ".solving"), importlib.import_module(name + ".baking")


def armature_report(obj, outcome=None, baked=None, error: str = "") -> dict:
    """JSON-ready results of one armature: every constraint's result and the solve's numbers."""
    out = {
        "armature": obj.name,
        "action": obj.animation_data.action.name if obj.animation_data and
        obj.animation_data.action else None,
        "constraints": [
            {"name": c.name, "enabled": c.enabled, "bone": c.bone, "kind": c.kind,
             "frame": c.frame, "width": c.width, "status": c.status, "error": c.error,
             "iterations": c.iterations, "message": c.message}
            for c in obj.ikd.constraints
        ],
        "error": error,
    }
    if outcome is not None:
        report = outcome.report
        out["solve"] = {
            "status": outcome.status,
            "core_status": report.status,
            "iterations": report.iterations,
            "error_history": report.error_history,
            "core_seconds": report.time_seconds,
            "seconds": outcome.seconds,
            "window_simulations": report.window_simulations,
            "reread_errors": [float(e) for e in outcome.reread_errors],
            "channels_written": outcome.channels_written,
            "summary": outcome.summary(),
            "message": outcome.message,
        }
    if baked is not None:
        out["baked_action"] = baked.name
    return out


def process(do_solve: bool, do_bake: bool, pictures: Path | None = None
            ) -> tuple[list[dict], bool]:
    """Solve and/or bake every armature that has IKD constraints, in the open file; with
    ``pictures``, write each solved and baked armature's pictures there."""
    import bpy

    solving, baking = _solving()
    reports, ok = [], True
    context = bpy.context
    for obj in [o for o in bpy.data.objects if o.type == "ARMATURE" and len(o.ikd.constraints)]:
        outcome = baked = None
        error = ""
        unsolved = None
        try:
            if pictures is not None and do_solve and do_bake:
                unsolved = baking.bake_armature(obj, context.scene, name=obj.animation_data
                                                .action.name + ".KD_unsolved")
            if do_solve:
                outcome = solving.solve_armature(obj, context)
            if do_bake:
                baked = baking.bake_armature(obj, context.scene)
        except solving.IKDError as exc:
            error, ok = str(exc), False
        report = armature_report(obj, outcome, baked, error)
        if unsolved is not None:
            if outcome is not None and baked is not None:
                from scripts.pictures import armature_pictures

                report["pictures"] = [str(p) for p in armature_pictures(
                    pictures, obj, outcome.report.error_history, unsolved.name, baked.name)]
            bpy.data.actions.remove(unsolved)
        reports.append(report)
    return reports, ok


def arguments(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("blend", nargs="?", type=Path,
                        help="the .blend to process (not needed under blender -b file.blend)")
    parser.add_argument("--solve", action="store_true", help="solve every IKD constraint")
    parser.add_argument("--bake", action="store_true", help="bake the KD motion to <action>.KD")
    parser.add_argument("--output", type=Path, help="save the result here")
    parser.add_argument("--report", type=Path, help="write the JSON report here")
    parser.add_argument("--pictures", type=Path, metavar="DIR",
                        help="with --solve --bake: write each armature's convergence plot,"
                        " end-effector path and contact-frame still (PNG) here")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    args = arguments(argv)
    import bpy

    ensure_extension()
    if args.blend is not None:
        if not args.blend.exists():
            print(f"error: {args.blend} does not exist", file=sys.stderr)
            return 2
        bpy.ops.wm.open_mainfile(filepath=str(args.blend))
    elif not bpy.data.filepath:
        print("error: give a .blend file", file=sys.stderr)
        return 2
    if args.pictures is not None and not (args.solve and args.bake):
        print("error: --pictures needs --solve and --bake", file=sys.stderr)
        return 2
    reports, ok = process(args.solve, args.bake, args.pictures)
    if args.output:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        bpy.ops.wm.save_as_mainfile(filepath=str(args.output.resolve()), copy=True)
    document = {"file": bpy.data.filepath, "armatures": reports, "ok": ok}
    if args.report:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_text(json.dumps(document, indent=2))
    for rep in reports:
        line = rep.get("solve", {}).get("summary") or rep["error"] or "baked"
        print(f"{rep['armature']}: {line}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    from scripts.exit_code import leave

    leave(main())
