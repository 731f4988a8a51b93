"""Command line: ``blender --background --command radiosity_bake -- [options] FILE.blend ...``

Examples::

    blender --background --command radiosity_bake -- scene.blend --output out.blend \\
        --report r.json
    blender --background --command radiosity_bake -- a.blend b.blend --output-dir baked/
    blender --background --command radiosity_bake -- a.blend b.blend --in-place

(``blender --background scene.blend --command radiosity_bake -- --output out.blend`` works
too: with no input file given, the file Blender already opened is baked.)

Each input is opened, baked with its own ``scene.radiosity`` settings (the options below
override them), and saved. Exit status: 0 when every file baked, 1 when any failed (each
failure prints one line ``radiosity_bake: FAILED <file>: <reason>`` to stderr; the remaining
files are still baked), 2 for bad arguments. With one input, ``--report`` gets that file's
report; with several, a JSON object ``{"files": [{"input", "output", "ok", "error",
"report"}, ...]}``.
"""
from __future__ import annotations

import argparse
import json
import os
import sys

import bpy

from ..blender.bake import BakeError, bake_scene

_handle = None


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="blender --background --command radiosity_bake --",
                                description="Bake radiosity into .blend files.")
    p.add_argument("inputs", nargs="*", metavar="FILE.blend",
                   help="files to bake (default: the file Blender has open)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--output", "-o", help="where to save the baked file (one input only)")
    out.add_argument("--output-dir", help="save each baked file into this folder under its "
                                          "own name")
    out.add_argument("--in-place", action="store_true", help="overwrite each input file")
    p.add_argument("--report", help="write the JSON report to this file")
    p.add_argument("--scene", help="scene to bake (default: the file's active scene)")
    p.add_argument("--quality", choices=("DRAFT", "MEDIUM", "HIGH", "CUSTOM"))
    p.add_argument("--method", choices=("LOCALISED", "HIERARCHICAL"))
    p.add_argument("--output-kind", dest="output_kind", choices=("RADIANCE", "IRRADIANCE"),
                   help="what to store (scene.radiosity.output)")
    p.add_argument("--attribute-name", help="colour attribute name")
    p.add_argument("--seed", type=int)
    return p


class _ArgError(Exception):
    pass


def _bake_one(path: str | None, out_path: str, args) -> dict:
    if path is not None:
        if not os.path.isfile(path):
            raise BakeError("file not found")
        try:
            bpy.ops.wm.open_mainfile(filepath=path, load_ui=False)
        except RuntimeError as e:
            raise BakeError(f"cannot open: {str(e).strip().splitlines()[-1]}") from None
    scene = bpy.data.scenes.get(args.scene) if args.scene else bpy.context.scene
    if scene is None:
        raise BakeError(f"no scene named '{args.scene}'")
    overrides = {"quality": args.quality, "method": args.method, "output": args.output_kind,
                 "attribute_name": args.attribute_name, "seed": args.seed}
    for key, value in overrides.items():
        if value is not None:
            setattr(scene.radiosity, key, value)
    if scene == bpy.context.scene:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    else:
        depsgraph = scene.view_layers[0].depsgraph
        depsgraph.update()
    # the CLI writes its own report (--report), not scene.radiosity.report_path
    report = bake_scene(scene, depsgraph, write_report=False)
    os.makedirs(os.path.dirname(os.path.abspath(out_path)) or ".", exist_ok=True)
    try:
        bpy.ops.wm.save_as_mainfile(filepath=out_path, copy=False)
    except RuntimeError as e:
        raise BakeError(f"cannot save to {out_path}: {str(e).strip().splitlines()[-1]}") \
            from None
    report["output_file"] = out_path
    return report


def run(argv: list[str]) -> int:
    """Entry point for ``--command radiosity_bake``; returns the process exit code."""
    parser = _parser()
    argv = list(argv)
    # Blender hands the command everything after its name, the ``--`` of the documented
    # usage included; to argparse a leading ``--`` would make every option an input file
    if argv[:1] == ["--"]:
        argv = argv[1:]
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse already printed the reason
        return 0 if e.code == 0 else 2
    inputs = [os.path.abspath(p) for p in args.inputs] or [None]
    if inputs == [None] and not bpy.data.filepath and not args.output:
        print("radiosity_bake: no input file (give FILE.blend or open one)", file=sys.stderr)
        return 2
    if len(inputs) > 1 and args.output:
        print("radiosity_bake: --output takes one input; use --output-dir or --in-place with "
              "several", file=sys.stderr)
        return 2
    if not (args.output or args.output_dir or args.in_place):
        print("radiosity_bake: say where to save: --output FILE, --output-dir DIR or "
              "--in-place", file=sys.stderr)
        return 2

    results = []
    for path in inputs:
        src = path or bpy.data.filepath
        if args.output:
            out_path = os.path.abspath(args.output)
        elif args.output_dir:
            out_path = os.path.join(os.path.abspath(args.output_dir), os.path.basename(src))
        else:
            out_path = src
        entry = {"input": src, "output": out_path, "ok": False, "error": None, "report": None}
        try:
            entry["report"] = _bake_one(path, out_path, args)
            entry["ok"] = True
            print(f"radiosity_bake: baked {src} -> {out_path}", flush=True)
        except BakeError as e:
            entry["error"] = str(e)
            print(f"radiosity_bake: FAILED {src}: {e}", file=sys.stderr, flush=True)
        results.append(entry)

    if args.report:
        doc = results[0]["report"] if len(results) == 1 and results[0]["ok"] \
            else {"files": results}
        try:
            with open(args.report, "w", encoding="utf-8") as f:
                json.dump(doc, f, indent=2, default=str)
        except OSError as e:
            print(f"radiosity_bake: cannot write report {args.report}: {e}", file=sys.stderr)
            return 1
    return 0 if all(r["ok"] for r in results) else 1


def register():
    global _handle
    if hasattr(bpy.utils, "register_cli_command"):  # Blender 4.2+
        _handle = bpy.utils.register_cli_command("radiosity_bake", run)


def unregister():
    global _handle
    if _handle is not None:
        bpy.utils.unregister_cli_command(_handle)
        _handle = None
