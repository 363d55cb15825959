#!/usr/bin/env python3
"""Batch CLI of the Advanced Graphics Toolkit: one subcommand per operator family.

Run with the ``bpy`` module::

    python scripts/advgfx.py invariants mesh.obj other.blend
    python scripts/advgfx.py invariants scene.blend --object Suzanne -o checked.blend

or inside a real Blender::

    blender -b --python scripts/advgfx.py -- invariants mesh.obj

Inputs: .obj, .ply, .stl (Blender's importers, axes left as in the file) and .blend (every mesh
object, or ``--object NAME``; no scripts stored in the file are run). Outputs: .obj / .ply (the
project's float32-exact writers) or .blend (keeps attributes). Without ``-o`` it only reports.

Many files on a Dask cluster, resumable: ``advgfx.py batch JOBS.jsonl [--workers N |
--scheduler ADDRESS] [-o RESULTS.jsonl] [--resume]`` (scripts/batch.py; it runs each job
through :func:`run_job`, the per-file path of this CLI).

Prints one JSON object per processed object per line on stdout; progress on stderr.
Exit status: 0 success, 2 bad input or usage (a one-line reason on stderr, no output written),
1 internal error.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _loader  # noqa: E402

INPUTS = (".obj", ".ply", ".stl", ".blend")
OUTPUTS = (".obj", ".ply", ".blend")


class BadInput(Exception):
    """Bad input or usage: exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse that raises :class:`BadInput` instead of printing usage and exiting, so a bad
    job in a batch is that job's failure, not the worker's."""

    def error(self, message):
        raise BadInput(f"{self.prog}: {message}")


# -- families ------------------------------------------------------------------------------
# Each operator family module defines cli_family() -> (name, help, add_arguments, run), with
# run(obj, args) -> report dict. A family that changes the mesh does so only after its
# computation succeeded (compute first, write last). A scene-level family sets
# run.scene_outputs (e.g. (".png",)): run(scene, args) is then called once per input file and
# writes -o itself. Objects go through operators._common.each_report (out of Edit Mode, once per
# shared data block, library data refused) with run.each_options(args) (default: {}).

def _families():
    """(name, help, add_arguments, run, object types) of every family with a subcommand.

    A family processes mesh objects unless its module sets ``CLI_OBJECT_TYPES``."""
    from advanced_graphics_toolkit.operators import family_modules

    return [m.cli_family() + (getattr(m, "CLI_OBJECT_TYPES", ("MESH",)),)
            for m in family_modules() if hasattr(m, "cli_family")]


# -- input / output --------------------------------------------------------------------------
def _forget_caches():
    """Drop the engine's caches (refinements, ray engines): each input starts cold, exactly as a
    fresh process would, so a warm batch worker gives the same bytes as one CLI call."""
    from advanced_graphics_toolkit.addon.geometry.occlusion import raycast
    from advanced_graphics_toolkit.addon.geometry.subdivision import clear_cache

    clear_cache()
    raycast.clear_engine_cache()


def _import(path, bpy):
    """Replace the whole session with ``path``: a .blend is opened, a mesh file is imported into a
    fresh factory scene; nothing of an earlier input survives."""
    _forget_caches()
    ext = path.suffix.lower()
    if ext == ".blend":
        bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False, use_scripts=False)
        return
    bpy.ops.wm.read_factory_settings(use_empty=True)
    axes = {"forward_axis": "Y", "up_axis": "Z"}  # identity: coordinates exactly as in the file
    if ext == ".obj":
        bpy.ops.wm.obj_import(filepath=str(path), **axes)
    elif ext == ".ply":
        bpy.ops.wm.ply_import(filepath=str(path), **axes)
    elif ext == ".stl":
        bpy.ops.wm.stl_import(filepath=str(path), **axes)


def _check_paths(args):
    outputs = args.scene_outputs or OUTPUTS
    for raw in args.inputs:
        path = Path(raw)
        if path.suffix.lower() not in INPUTS:
            raise BadInput(f"{raw}: unsupported input type '{path.suffix}' (use {', '.join(INPUTS)})")
        if not path.is_file():
            raise BadInput(f"{raw}: no such file")
    if args.output:
        out = Path(args.output)
        if out.suffix.lower() not in outputs:
            raise BadInput(f"{args.output}: unsupported output type '{out.suffix}' (use {', '.join(outputs)})")
        if len(args.inputs) > 1:
            raise BadInput("-o takes one input file; run once per input to write several outputs")
        if not out.resolve().parent.is_dir():
            raise BadInput(f"{args.output}: directory {out.resolve().parent} does not exist")


def _write(path, objects, bpy):
    from advanced_graphics_toolkit.addon import bridge, meshio
    from advanced_graphics_toolkit.operators._common import object_mode

    ext = Path(path).suffix.lower()
    if ext == ".blend":
        with meshio.atomic_path(path) as tmp:
            # Blender renames a file it overwrites to <name>1 (a backup): remove the placeholder
            # mkstemp made, or an empty ".tmp.blend1" is left beside the output
            os.remove(tmp)
            bpy.ops.wm.save_as_mainfile(filepath=tmp, copy=True, compress=False)
        return
    not_meshes = [o.name for o in objects if o.type != "MESH"]
    if not_meshes:
        raise BadInput(f"{path}: {', '.join(not_meshes)} are not meshes; write a .blend instead")
    with object_mode():
        meshes = [(o.name, bridge.read_object(o), [list(r) for r in o.matrix_world]) for o in objects]
    if ext == ".obj":
        meshio.write_obj(path, meshes)
    else:
        if len(meshes) != 1:
            raise BadInput(f"{path}: PLY holds one mesh but {len(meshes)} objects were processed "
                           f"(pick one with --object or write .obj/.blend)")
        meshio.write_ply(path, meshes[0][1], meshes[0][2])


def _run_objects(objects, args, input_name):
    """The report of every object (each shared data block processed once, see
    ``operators._common.each_report``); the first refusal (ValueError) stops the file."""
    from contextlib import closing

    from advanced_graphics_toolkit.operators._common import each_report

    options = getattr(args.run, "each_options", lambda _args: {})(args)
    reports = []
    with closing(each_report(objects, lambda obj: args.run(obj, args), **options)) as runs:
        for _obj, report, err in runs:
            if err is not None:
                raise err
            report["input"] = input_name
            reports.append(report)
    return reports


def _objects(bpy, path, name, types):
    kinds = "/".join(t.lower() for t in types)
    objects = [o for o in bpy.data.objects if o.type in types]
    if name is not None:
        objects = [o for o in objects if o.name == name]
        if not objects:
            raise BadInput(f"{path}: no {kinds} object named '{name}'")
    if not objects:
        raise BadInput(f"{path}: no {kinds} objects (empty or unreadable file)")
    return sorted(objects, key=lambda o: o.name)


def _parser(families):
    parser = _Parser(prog="advgfx.py", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("batch", help="run a manifest of jobs on a Dask cluster (scripts/batch.py)",
                   add_help=False)
    for name, help_text, add_arguments, run, types in families:
        p = sub.add_parser(name, help=help_text)
        p.add_argument("inputs", nargs="+", metavar="INPUT", help="mesh files (.obj .ply .stl .blend)")
        p.add_argument("-o", "--output", help="output file (.obj .ply .blend)")
        p.add_argument("--object", help="only this object of a .blend input")
        add_arguments(p)
        # a scene-level family (run.scene_outputs: the output types it writes itself) runs once
        # per input file with the scene, instead of once per object
        p.set_defaults(run=run, object_types=types, scene_outputs=getattr(run, "scene_outputs", None))
    return parser


def process(args, raw, bpy):
    """Run the parsed subcommand ``args`` on one input file in this process.

    Returns the report dicts (one per processed object, or one for a scene-level family) and
    writes ``args.output`` when given. Raises BadInput / ValueError on bad input (nothing is
    written then), anything else on an internal error."""
    path = Path(raw)
    _import(path, bpy)
    if args.scene_outputs:
        report = args.run(bpy.context.scene, args)
        report["input"] = str(path)
        return [report]
    objects = _objects(bpy, raw, args.object, args.object_types)
    reports = _run_objects(objects, args, str(path))
    if args.output:
        _write(args.output, objects, bpy)
    return reports


_PARSER = None


def run_job(op, op_args, input, output=None):
    """One (subcommand, arguments, input, output) in this process, as ``advgfx.py op *op_args
    input [-o output]`` would run it; bpy must be importable (it is imported here).

    Returns ``(reports, status, reason)``: the JSON dicts the CLI prints, ``"ok"``,
    ``"bad-input"`` (exit 2 of the CLI; ``reason`` says why) or ``"error"`` (exit 1; ``reason``
    is the last line of the trace, the whole trace goes to stderr). The batch workers call this
    in a warm interpreter; :func:`process` gives each job a fresh scene."""
    global _PARSER
    import bpy

    if _PARSER is None:
        _loader.load_package()
        _PARSER = _parser(_families())
    argv = [op, *map(str, op_args), str(input)] + (["-o", str(output)] if output else [])
    try:
        if op == "batch":
            raise BadInput("a batch job cannot itself be a batch")
        args = _PARSER.parse_args(argv)
        _check_paths(args)
        return process(args, args.inputs[0], bpy), "ok", None
    except (BadInput, ValueError) as err:
        reason = str(err)
        return [], "bad-input", reason if reason.startswith(str(input)) else f"{input}: {reason}"
    except SystemExit:  # --help inside a job
        return [], "bad-input", f"{input}: not a job: {' '.join(argv)}"
    except Exception as err:  # an internal error: the trace to stderr, its last line as reason
        traceback.print_exc()
        return [], "error", f"{type(err).__name__}: {err}"


def main(argv=None):
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    # The CLI owns stdout: only its JSON lines go there. Everything else that writes to file
    # descriptor 1 -- Blender's C code from the moment bpy is imported (e.g. "color_management |
    # Using OCIO=..." wherever $OCIO is set), importers, add-ons, libraries -- goes to stderr.
    sys.stdout.flush()
    json_out = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    if argv and argv[0] == "batch":  # the batch runner needs Dask, not bpy, in this process
        import batch

        return batch.main(argv[1:], json_out)
    try:
        import bpy
    except ImportError:
        print("advgfx: the bpy module is not importable (pip install bpy, or run inside "
              "blender -b --python scripts/advgfx.py -- ...)", file=sys.stderr)
        return 2
    _loader.load_package()
    parser = _parser(_families())
    try:
        args = parser.parse_args(argv)
    except BadInput as err:
        parser.print_usage(sys.stderr)
        print(err, file=sys.stderr)
        return 2
    except SystemExit as exit_:
        return 0 if exit_.code == 0 else 2
    try:
        _check_paths(args)
        bad = 0
        for i, raw in enumerate(args.inputs):
            print(f"[{i + 1}/{len(args.inputs)}] {raw}", file=sys.stderr)
            try:
                for report in process(args, raw, bpy):
                    print(json.dumps(report), file=json_out, flush=True)
            except (BadInput, ValueError) as err:
                print(f"advgfx: {raw}: {err}", file=sys.stderr)
                bad += 1
        return 2 if bad else 0
    except BadInput as err:
        print(f"advgfx: {err}", file=sys.stderr)
        return 2
    except Exception:  # an internal error: say so with the trace, exit 1
        traceback.print_exc()
        return 1


if __name__ == "__main__":
    _loader.leave(main())
