"""The batch command's arguments, the combinations it refuses, and the files it must not write
over (compared as resolved real paths: a symbolic link, ``..`` or a hard link to the input is
the input)."""

from __future__ import annotations

import argparse
from pathlib import Path

from scripts.batch_chunks import chunk_files, parse_frames
from scripts.batch_paths import clash


def parser(description: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description=description, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "blend",
        nargs="?",
        type=Path,
        help="the .blend to process (not needed under blender -b file.blend)",
    )
    parser.add_argument("--solve", action="store_true", help="solve every IKD constraint")
    parser.add_argument("--bake", action="store_true", help="bake the KD motion to <action>.KD")
    parser.add_argument("--output", type=Path, help="save the result here (never the input)")
    parser.add_argument(
        "--report", type=Path, help="write the JSON report here (never the input nor --output)"
    )
    parser.add_argument(
        "--time-budget",
        type=float,
        default=None,
        metavar="SECONDS",
        help="refuse settings whose solve or bake of one armature would take"
        " longer (default: each armature's own Time Budget, Object.ikd.time_budget, 60"
        " unless set; 0: no limit); the memory budget stays 2 GB",
    )
    parser.add_argument(
        "--pictures",
        type=Path,
        metavar="DIR",
        help="with --solve --bake: write each armature's convergence plot,"
        " end-effector path and contact-frame still (PNG) here, under file names made"
        " safe from the armature names",
    )
    parser.add_argument(
        "--allow-missed-targets",
        action="store_true",
        help="exit 0 even when a constraint is not CONVERGED after the solve (default: exit 4)",
    )
    parser.add_argument(
        "--frames",
        metavar="A-B",
        help="bake frames A to B (default: the scene range)",
    )
    parser.add_argument(
        "--chunk-out",
        type=Path,
        metavar="FILE",
        help="with --bake: write the baked keys of --frames to this chunk file"
        " (*.ikdchunk.json) instead of saving a .blend (a farm task)",
    )
    parser.add_argument(
        "--merge",
        type=Path,
        nargs="+",
        metavar="CHUNK",
        help="splice chunk files (a folder: every *.ikdchunk.json in it) into the whole"
        " <action>.KD and save it to --output (the farm's last step)",
    )
    return parser


def report_only(argv: list[str]) -> Path | None:
    """The ``--report`` of arguments the full parser rejected, to say why in the JSON."""
    loose = argparse.ArgumentParser(add_help=False)
    loose.add_argument("--report", type=Path)
    try:
        known, rest = loose.parse_known_args(argv)
    except SystemExit:
        return None
    named = [Path(a) for a in rest if not a.startswith("-")]
    if known.report is None or clash(known.report, [("argument", p) for p in named if p.exists()]):
        return None  # the report would land on a file named on the command line
    return known.report


def usage_error(args: argparse.Namespace) -> str | None:
    """What is wrong with this combination of options, or None."""
    if args.merge is not None:
        if args.solve or args.bake or args.pictures or args.chunk_out:
            return "--merge runs alone: no --solve, --bake, --pictures or --chunk-out"
        if args.output is None:
            return "--merge needs --output (the .blend the whole bake is saved to)"
    elif not (args.solve or args.bake):
        return "nothing asked: give --solve, --bake or both (or --merge)"
    if args.chunk_out is not None:
        if not args.bake or args.solve:
            return "--chunk-out needs --bake without --solve (a chunk bakes the file as it is)"
        if args.output is not None or args.pictures is not None:
            return "--chunk-out writes no .blend nor pictures: drop --output and --pictures"
    if args.pictures is not None and not (args.solve and args.bake):
        return "--pictures needs --solve and --bake"
    if args.frames is not None:
        if not (args.bake or args.merge):
            return "--frames needs --bake or --merge"
        try:
            parse_frames(args.frames)
        except ValueError as exc:
            return str(exc)
    return None


def inputs(args: argparse.Namespace, blend: Path | None) -> list[tuple[str, Path | None]]:
    """The files the run reads, which nothing may write over."""
    named = [("input file", blend)]
    if args.merge is not None:
        named += [(f"chunk file {p}", p) for p in chunk_files(args.merge)]
    return named


def outputs(args: argparse.Namespace) -> list[tuple[str, Path | None]]:
    return [("--output", args.output), ("--chunk-out", args.chunk_out)]


def report_clash(args: argparse.Namespace, blend: Path | None) -> str | None:
    """Why the JSON report cannot be written where asked, or None."""
    label = clash(args.report, inputs(args, blend) + outputs(args))
    return None if label is None else f"--report names the {label}: nothing written"


def output_clash(args: argparse.Namespace, blend: Path | None) -> str | None:
    for flag, path in outputs(args):
        label = clash(path, inputs(args, blend))
        if label is not None:
            return f"{flag} names the {label}: it is left untouched"
    return None
