"""Headless batch: solve every armature with IKD constraints and bake every armature with
dynamic bones in a .blend.

    python scripts/batch.py shot.blend --solve --bake --output out.blend --report out.json
    blender -b shot.blend --python scripts/batch.py -- --solve --bake --output out.blend \
        --report out.json

With the bpy module the extension is loaded from this checkout unless an installed copy is
already enabled. The JSON report (``--report``) is written in every case below, with ``ok`` and
an ``error`` or ``nothing_to_do`` message. Exit codes:

- 0: every armature asked for was solved (CONVERGED or UNREACHABLE, see the JSON) and baked;
- 1: an armature was refused or failed (its ``error`` in the JSON);
- 2: bad arguments (neither --solve nor --bake, no file) or a file that cannot be read;
- 3: nothing to do: no armature has enabled IKD constraints (--solve) or dynamic bones (--bake).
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
            "ikd", ROOT / "__init__.py", submodule_search_locations=[str(ROOT)]
        )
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

    root = _extension_root()
    return (
        importlib.import_module(root + ".operators.sides.armature"),
        importlib.import_module(root + ".operators.writing.baking"),
    )


def _extension_root() -> str:
    """The package name of whichever copy of the extension is registered (``bl_ext...``)."""
    import bpy

    return bpy.types.IKD_OT_solve.__module__.split(".operators.")[0]


def armature_report(obj, outcome=None, baked=None, error: str = "") -> dict:
    """JSON-ready results of one armature: every constraint's result and the solve's numbers."""
    out = {
        "armature": obj.name,
        "action": obj.animation_data.action.name
        if obj.animation_data and obj.animation_data.action
        else None,
        "constraints": [
            {
                "name": c.name,
                "enabled": c.enabled,
                "bone": c.bone,
                "kind": c.kind,
                "frame": c.frame,
                "width": c.width,
                "status": c.status,
                "error": c.error,
                "iterations": c.iterations,
                "message": c.message,
            }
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


def _solvable(obj) -> bool:
    return any(c.enabled for c in obj.ikd.constraints)


def _bakeable(obj) -> bool:
    return any(pb.ikd.dynamic for pb in obj.pose.bones)


def _armatures(do_solve: bool, do_bake: bool) -> list:
    """The armatures with something asked of them: constraints to solve, bones to bake."""
    import bpy

    return [
        o
        for o in bpy.data.objects
        if o.type == "ARMATURE" and ((do_solve and _solvable(o)) or (do_bake and _bakeable(o)))
    ]


def nothing_to_do(do_solve: bool, do_bake: bool) -> list[str]:
    """What was asked but has nothing to work on in the open file."""
    import bpy

    armatures = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    notes = []
    if do_solve and not any(_solvable(o) for o in armatures):
        notes.append("--solve: no armature has an enabled IKD constraint")
    if do_bake and not any(_bakeable(o) for o in armatures):
        notes.append("--bake: no armature has a dynamic bone")
    return notes


def process(do_solve: bool, do_bake: bool, pictures: Path | None = None) -> tuple[list[dict], bool]:
    """Solve every armature with enabled IKD constraints and bake every armature with dynamic
    bones, in the open file; with ``pictures``, write each solved and baked armature's pictures
    there."""
    import bpy

    solving, baking = _solving()
    reports, ok = [], True
    context = bpy.context
    for obj in _armatures(do_solve, do_bake):
        outcome = baked = None
        error = ""
        unsolved = None
        try:
            if pictures is not None and do_solve and do_bake and _solvable(obj):
                unsolved = baking.bake_armature(
                    obj, context.scene, name=obj.animation_data.action.name + ".KD_unsolved"
                )
            if do_solve and _solvable(obj):
                outcome = solving.solve_armature(obj, context)
            if do_bake and _bakeable(obj):
                baked = baking.bake_armature(obj, context.scene)
        except solving.IKDError as exc:
            error, ok = str(exc), False
        report = armature_report(obj, outcome, baked, error)
        if unsolved is not None:
            if outcome is not None and baked is not None:
                from scripts.pictures import armature_pictures

                report["pictures"] = [
                    str(p)
                    for p in armature_pictures(
                        pictures, obj, outcome.report.error_history, unsolved.name, baked.name
                    )
                ]
            bpy.data.actions.remove(unsolved)
        reports.append(report)
    return reports, ok


def arguments(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "blend",
        nargs="?",
        type=Path,
        help="the .blend to process (not needed under blender -b file.blend)",
    )
    parser.add_argument("--solve", action="store_true", help="solve every IKD constraint")
    parser.add_argument("--bake", action="store_true", help="bake the KD motion to <action>.KD")
    parser.add_argument("--output", type=Path, help="save the result here")
    parser.add_argument("--report", type=Path, help="write the JSON report here")
    parser.add_argument(
        "--time-budget",
        type=float,
        default=None,
        metavar="SECONDS",
        help="refuse settings whose solve or bake of one armature would take"
        " longer (default 60; 0: no limit); the memory budget stays 2 GB",
    )
    parser.add_argument(
        "--pictures",
        type=Path,
        metavar="DIR",
        help="with --solve --bake: write each armature's convergence plot,"
        " end-effector path and contact-frame still (PNG) here",
    )
    return parser.parse_args(argv)


def _write_report(path: Path | None, document: dict) -> None:
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(document, indent=2))


def _refused(path: Path | None, blend, message: str, code: int = 2) -> int:
    """An error before any armature was processed: stderr, and the JSON if asked for."""
    print(f"error: {message}", file=sys.stderr)
    _write_report(
        path,
        {"file": str(blend) if blend else None, "armatures": [], "ok": False, "error": message},
    )
    return code


def _budget(seconds: float | None):
    """The time budget asked for on the command line (a context manager)."""
    import contextlib

    if seconds is None:
        return contextlib.nullcontext()
    root = _extension_root()
    limits = importlib.import_module(root + ".operators.checks.limits")
    budget = importlib.import_module(root + ".ikd_addon.dynamics.budget")
    return limits.budget(budget.Budget(seconds=seconds if seconds > 0 else float("inf")))


def main(argv: list[str] | None = None) -> int:
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    try:
        args = arguments(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2), already printed
        return int(exc.code or 0)
    if not (args.solve or args.bake):
        return _refused(args.report, args.blend, "nothing asked: give --solve, --bake or both")
    import bpy

    ensure_extension()
    if args.blend is not None:
        if not args.blend.exists():
            return _refused(args.report, args.blend, f"{args.blend} does not exist")
        try:
            bpy.ops.wm.open_mainfile(filepath=str(args.blend))
        except RuntimeError as exc:
            reason = str(exc).strip().removeprefix("Error: ")
            return _refused(args.report, args.blend, f"{args.blend} cannot be read: {reason}")
    elif not bpy.data.filepath:
        return _refused(args.report, None, "give a .blend file")
    if args.pictures is not None and not (args.solve and args.bake):
        return _refused(args.report, args.blend, "--pictures needs --solve and --bake")
    notes = nothing_to_do(args.solve, args.bake)
    with _budget(args.time_budget):
        reports, ok = process(args.solve, args.bake, args.pictures)
    if args.output:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        bpy.ops.wm.save_as_mainfile(filepath=str(args.output.resolve()), copy=True)
    document = {"file": bpy.data.filepath, "armatures": reports, "ok": ok and bool(reports)}
    if notes:
        document["nothing_to_do"] = notes
    _write_report(args.report, document)
    for rep in reports:
        parts = [rep["solve"]["summary"]] if "solve" in rep else []
        if "baked_action" in rep:
            parts.append(f"baked '{rep['baked_action']}'")
        print(f"{rep['armature']}: {rep['error'] or '; '.join(parts)}")
    for note in notes:
        print(f"nothing to do: {note}", file=sys.stderr)
    if not reports:
        return 3
    return 0 if ok else 1


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    from scripts.exit_code import leave

    leave(main())
