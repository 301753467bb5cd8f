"""Headless batch: solve every armature with IKD constraints and bake every armature with
dynamic bones in a .blend; or bake one chunk of frames, or merge chunks (a farm bake).

    python scripts/batch.py shot.blend --solve --bake --output out.blend --report out.json
    blender -b -Y --python scripts/batch.py -- shot.blend --solve --bake --output out.blend
    python scripts/batch.py shot.blend --bake --frames 1-60 --chunk-out c1.ikdchunk.json
    python scripts/batch.py shot.blend --merge c1.ikdchunk.json c2.ikdchunk.json --output out.blend

The file is always opened with its scripts off (its text blocks, handlers and Python drivers
never run, whatever the Auto Run preference). With the bpy module the extension is loaded from
this checkout unless an installed copy is already enabled. The JSON report (``--report``) is
written in every case below, except when it would overwrite the input or an output. Exit codes:

- 0: everything asked was done, every constraint CONVERGED (see the JSON);
- 1: an armature was refused or failed (its ``error`` in the JSON), or the run failed;
- 2: bad arguments, a file that cannot be read, or an output that names an input;
- 3: nothing to do: no armature has enabled IKD constraints (--solve) or dynamic bones (--bake);
- 4: a target was missed (a constraint not CONVERGED) and --allow-missed-targets was not given;
- 5: --merge: the chunks do not make one whole bake of this file (a gap, an overlap, another
  file or other armatures).
"""

from __future__ import annotations

import json
import sys
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script (python scripts/batch.py, blender --python)
    sys.path.insert(0, str(ROOT))

from scripts import batch_args  # noqa: E402
from scripts.batch_chunks import (  # noqa: E402
    ChunkError,
    check_source,
    chunk_armature,
    chunk_document,
    load_chunks,
    merge_armature,
    parse_frames,
    spliced_range,
    write_chunk,
)
from scripts.batch_extension import core, ensure_extension, operators  # noqa: E402
from scripts.batch_paths import picture_stems  # noqa: E402

DONE, FAILED, USAGE, NOTHING_TO_DO, MISSED, CHUNKS_MISMATCH = 0, 1, 2, 3, 4, 5
OPENED_BEFORE = (
    "Blender opened the file before this script, with its own Auto Run setting; it was opened"
    " again with scripts off. Pass the file after -- (blender -b -Y --python scripts/batch.py"
    " -- shot.blend) so that its scripts never run."
)


def _solving():
    """The solving and baking modules of whichever copy of the extension is registered."""
    return operators("sides.armature"), operators("writing.baking")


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


def missed_targets(reports: list[dict]) -> list[dict]:
    """Every enabled constraint of a solved armature that is not CONVERGED."""
    return [
        {"armature": r["armature"], "constraint": c["name"], "status": c["status"]}
        for r in reports
        if "solve" in r
        for c in r["constraints"]
        if c["enabled"] and c["status"] != "CONVERGED"
    ]


def process(
    do_solve: bool,
    do_bake: bool,
    pictures: Path | None = None,
    *,
    frames: tuple[int, int] | None = None,
    chunks: list[dict] | None = None,
    protected: list = (),
) -> tuple[list[dict], bool]:
    """Solve every armature with enabled IKD constraints and bake every armature with dynamic
    bones (over ``frames``, the scene range by default), in the open file. With ``pictures``,
    write each solved and baked armature's pictures there (never over ``protected``); with
    ``chunks``, bake into chunk data appended there instead of an action that is kept.
    Returns the reports and whether no armature failed."""
    import bpy

    from scripts import batch_pictures

    solving, baking = _solving()
    reports, ok = [], True
    context = bpy.context
    armatures = _armatures(do_solve, do_bake)
    stems = picture_stems(o.name for o in armatures if _solvable(o)) if pictures else {}
    for obj in armatures:
        outcome = baked = None
        error = ""
        unsolved = None
        try:
            if obj.name in stems:
                paths = batch_pictures.checked_paths(pictures, stems[obj.name], protected)
                if do_bake and _bakeable(obj):
                    name = obj.animation_data.action.name + ".KD_unsolved"
                    unsolved = baking.bake_armature(obj, context.scene, name=name, frames=frames)
            if do_solve and _solvable(obj):
                outcome = solving.solve_armature(obj, context)
            if do_bake and _bakeable(obj):
                if chunks is not None:
                    chunks.append(chunk_armature(obj, context.scene, frames))
                    baked = bpy.data.actions[chunks[-1]["action"]]
                else:
                    baked = baking.bake_armature(obj, context.scene, frames=frames)
        except (core("errors").IKDError, ChunkError, ValueError) as exc:
            error, ok = str(exc), False
        report = armature_report(obj, outcome, baked, error)
        if unsolved is not None:
            if outcome is not None and baked is not None:
                history = outcome.report.error_history
                try:
                    written = batch_pictures.armature_pictures(
                        paths, obj, history, unsolved.name, baked.name
                    )
                    report["picture_name"] = stems[obj.name]
                    report["pictures"] = [str(p) for p in written]
                except Exception as exc:  # a picture failing is this armature's error
                    report["error"], ok = f"pictures: {type(exc).__name__}: {exc}", False
            bpy.data.actions.remove(unsolved)
        reports.append(report)
    return reports, ok


def arguments(argv: list[str]):
    return batch_args.parser(__doc__).parse_args(argv)


def _write_report(path: Path | None, document: dict) -> None:
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(document, indent=2))


def _budget(seconds: float | None):
    """The time budget asked for on the command line (a context manager)."""
    import contextlib

    if seconds is None:
        return contextlib.nullcontext()
    budget = core("dynamics.budget")
    return operators("checks.limits").budget(
        budget.Budget(seconds=seconds if seconds > 0 else float("inf"))
    )


class RefusedError(Exception):
    """The run stops before (or instead of) any work: its message and exit code."""

    def __init__(self, message: str, code: int = USAGE):
        super().__init__(message)
        self.code = code


def open_without_scripts(blend: Path) -> None:
    """Open ``blend`` with Auto Run off for this load, whatever the preference says."""
    import bpy

    if "use_scripts" not in bpy.ops.wm.open_mainfile.get_rna_type().properties:
        raise RefusedError("this Blender cannot open a file with its scripts off")
    try:
        bpy.ops.wm.open_mainfile(filepath=str(blend), use_scripts=False)
    except RuntimeError as exc:
        reason = str(exc).strip().removeprefix("Error: ")
        raise RefusedError(f"{blend} cannot be read: {reason}") from None


def _save(output: Path) -> None:
    import bpy

    output.parent.mkdir(parents=True, exist_ok=True)
    bpy.ops.wm.save_as_mainfile(filepath=str(output.resolve()), copy=True)


def solve_and_bake(args, blend: Path, document: dict) -> int:
    """--solve and --bake (and --chunk-out) on the open file; fills ``document``."""
    frames = parse_frames(args.frames) if args.frames else None
    chunks = [] if args.chunk_out is not None else None
    if chunks is not None and frames is None:
        import bpy

        frames = (bpy.context.scene.frame_start, bpy.context.scene.frame_end)
    if frames is not None:
        document["frames"] = list(frames)
    notes = nothing_to_do(args.solve, args.bake)
    protected = batch_args.inputs(args, blend) + batch_args.outputs(args)
    protected.append(("--report", args.report))
    with _budget(args.time_budget):
        reports, ok = process(
            args.solve, args.bake, args.pictures, frames=frames, chunks=chunks, protected=protected
        )
    document["armatures"] = reports
    if args.pictures is not None:
        document["picture_names"] = {
            r["armature"]: r["picture_name"] for r in reports if "picture_name" in r
        }
    if notes:
        document["nothing_to_do"] = notes
    missed = missed_targets(reports)
    if args.solve:
        document["missed_targets"] = missed
    for rep in reports:
        parts = [rep["solve"]["summary"]] if "solve" in rep else []
        if "baked_action" in rep:
            parts.append(f"baked '{rep['baked_action']}'")
        print(f"{rep['armature']}: {rep['error'] or '; '.join(parts)}")
    for note in notes:
        print(f"nothing to do: {note}", file=sys.stderr)
    for miss in missed:
        print(f"missed target: {miss['armature']} '{miss['constraint']}' {miss['status']}")
    if not ok:
        code = FAILED
    elif not reports:
        code = NOTHING_TO_DO
    elif missed and not args.allow_missed_targets:
        code = MISSED
    else:
        code = DONE
    if chunks is not None and code == DONE:
        write_chunk(args.chunk_out, chunk_document(blend, frames, chunks))
        document["chunk"] = str(args.chunk_out)
    if args.output:
        _save(args.output)
        document["output"] = str(args.output.resolve())
    return code


def merge(args, blend: Path, document: dict) -> int:
    """--merge: the chunks spliced into each armature's whole ``<action>.KD``, saved."""
    import bpy

    chunks = load_chunks(args.merge)
    document["chunks"] = [c["path"] for c in chunks]
    frames = spliced_range(chunks, parse_frames(args.frames) if args.frames else None)
    document["frames"] = list(frames)
    armatures = _armatures(False, True)
    check_source(chunks, blend, [o.name for o in armatures])
    if not armatures:
        document["nothing_to_do"] = ["--merge: no armature has a dynamic bone"]
        return NOTHING_TO_DO
    reports, ok = [], True
    for obj in armatures:
        baked, error = None, ""
        try:
            baked = merge_armature(obj, bpy.context.scene, chunks, frames)
        except core("errors").IKDError as exc:
            error, ok = str(exc), False
        reports.append(armature_report(obj, baked=baked, error=error))
        print(f"{obj.name}: {error or f'merged {len(chunks)} chunks into {baked.name!r}'}")
    document["armatures"] = reports
    _save(args.output)
    document["output"] = str(args.output.resolve())
    return DONE if ok else FAILED


def run(args, blend: Path | None, document: dict) -> int:
    """Everything after the report's own place was checked; raises ``RefusedError``."""
    message = batch_args.usage_error(args) or batch_args.output_clash(args, blend)
    if message:
        raise RefusedError(message)
    if blend is None:
        raise RefusedError("give a .blend file")
    if not blend.exists():
        raise RefusedError(f"{blend} does not exist")
    ensure_extension()
    open_without_scripts(blend)
    document["scripts"] = "off"
    if args.merge is not None:
        return merge(args, blend, document)
    return solve_and_bake(args, blend, document)


def main(argv: list[str] | None = None) -> int:
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    try:
        args = arguments(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2), already printed
        code = int(exc.code or 0)
        if code:
            message = "bad arguments (see the usage above)"
            _write_report(batch_args.report_only(argv), _document(None, USAGE, message))
        return code
    import bpy

    blend = args.blend
    document = _document(blend, USAGE)
    if blend is None and bpy.data.filepath:  # blender -b shot.blend --python batch.py
        blend = Path(bpy.data.filepath)
        document = _document(blend, USAGE)
        document["warnings"] = [OPENED_BEFORE]
    refusal = batch_args.report_clash(args, blend)
    if refusal:
        print(f"error: {refusal}", file=sys.stderr)
        return USAGE
    try:
        code = run(args, blend, document)
    except RefusedError as exc:
        code, document["error"] = exc.code, str(exc)
        print(f"error: {exc}", file=sys.stderr)
    except ChunkError as exc:
        code, document["error"] = CHUNKS_MISMATCH, str(exc)
        print(f"error: {exc}", file=sys.stderr)
    except Exception as exc:  # whatever else fails, the JSON says so
        code, document["error"] = FAILED, f"{type(exc).__name__}: {exc}"
        traceback.print_exc()
    document["ok"] = code == DONE
    document["exit_code"] = code
    _write_report(args.report, document)
    return code


def _document(blend: Path | None, code: int, error: str = "") -> dict:
    document = {
        "file": str(blend.absolute()) if blend else None,
        "armatures": [],
        "ok": False,
        "exit_code": code,
    }
    if error:
        document["error"] = error
    return document


if __name__ == "__main__":
    from scripts.exit_code import leave

    leave(main())
