"""The ``c2r3d`` command line: scan in, mesh and metrics out, no server needed.

    c2r3d reconstruct SCAN -o OUT.glb [--method poisson] [--resolution 128] [--reference MESH]
                                      [--metrics OUT.json] [--max-points N] [--units mm] [--ply]
                                      [--crop X0,Y0,Z0,X1,Y1,Z1 | --crop-box CX,CY,CZ,HX,HY,HZ[,YAW[,PITCH,ROLL]]]
                                      [--roi X,Y,Z,R] [--mode single|largest|all] [--remove-floor]
                                      [--tiling auto|on|off --detail D]
    c2r3d info SCAN
    c2r3d evaluate PRED REFERENCE [--out OUT.json]
    c2r3d methods

Flags map one to one onto ``models.pipeline.ReconstructOptions``; this module only parses, loads,
writes and prints. Every error the project raises on purpose (``C2R3DError``: bad input, unknown
method, failed reconstruction, missing weights) becomes one line on stderr and exit code 2;
anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer

from models.errors import C2R3DError, InvalidInput
from models.export.artifacts import ExportOptions
from models.options import option_fields
from models.options_cli import with_option_flags
from models.pipeline import (
    DEFAULT_METHOD,
    OPTION_GROUPS,
    STAGES,
    ReconstructOptions,
    available_methods,
    unavailable_methods,
)
from models.registry import METHOD_OPTION_FIELDS
from models.scene.options import SCENE_DEFAULTS, scene_options_from

#: exit status for every error the user can fix (bad file, bad option, failed method)
EXIT_USER_ERROR = 2


app = typer.Typer(
    name="c2r3d",
    help="Scan-to-mesh for industrial digital twins.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _print_version(value: bool) -> None:
    if value:
        from models.versions import c2r3d_version

        typer.echo(f"c2r3d {c2r3d_version()}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_print_version, is_eager=True, help="print the version and exit"),
    ] = False,
) -> None:
    """Scan-to-mesh for industrial digital twins."""


@contextmanager
def user_errors() -> Iterator[None]:
    """Turn a ``C2R3DError`` into ``c2r3d: error: [code] message`` on stderr and exit code 2."""
    try:
        yield
    except C2R3DError as exc:
        typer.echo(f"c2r3d: error: {exc}", err=True)
        raise typer.Exit(EXIT_USER_ERROR) from None
    except OSError as exc:  # e.g. the output folder does not exist or is not writable
        typer.echo(f"c2r3d: error: [io_error] {exc}", err=True)
        raise typer.Exit(EXIT_USER_ERROR) from None


#: steps the command line adds around the pipeline's own stages, for the progress bar
_STEPS = ("load", *STAGES, "write")


@contextmanager
def progress_bar(enabled: bool) -> Iterator[Callable[[str, float], None]]:
    """A ``(stage, fraction)`` callback drawing one rich bar over every step on stderr, or a
    no-op when ``enabled`` is false (not a terminal, or ``--quiet``).
    """
    if not enabled:
        yield lambda stage, fraction: None
        return
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(
        TextColumn("{task.description:<12}"),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeElapsedColumn(),
        console=Console(stderr=True),
    ) as bar:
        task = bar.add_task("load", total=len(_STEPS))

        def update(stage: str, fraction: float) -> None:
            index = _STEPS.index(stage) if stage in _STEPS else _STEPS.index("reconstruct")
            bar.update(task, completed=index + min(max(fraction, 0.0), 1.0), description=stage)

        yield update
        bar.update(task, completed=len(_STEPS), description="done")


def _write_json(data: dict, path: Path | None) -> None:
    text = json.dumps(data, indent=2)
    if path is None:
        typer.echo(text)
    else:
        path.write_text(text + "\n")


def _output_formats(out: Path, ply: bool, extra: str) -> list[str]:
    """The formats to write: OUT's own (from its suffix), PLY with --ply, then --format's list."""
    from models.export import EXPORTERS

    main = out.suffix.lower().lstrip(".")
    if main not in EXPORTERS:
        raise InvalidInput(
            f"cannot write {out.name}: use one of .{', .'.join(sorted(EXPORTERS))}", code="invalid_option"
        )
    wanted = [main] + (["ply"] if ply else []) + [f.strip().lower() for f in extra.split(",") if f.strip()]
    return list(dict.fromkeys(wanted))


def _export_outputs(
    mesh, out: Path, *, formats: list[str], options: dict, metadata: dict
) -> tuple[list[Path], dict]:
    """Write ``mesh`` as OUT (and its siblings OUT.<ext>, OUT_lod<k>.<ext>) through ``models.export``.

    GLB/USD come out in metres as their specifications require (the scan's unit is recorded in
    the file); PLY/OBJ/STL keep the scan's units. Files appear only when complete.
    """
    import shutil
    import tempfile

    from models.export import ExportOptions, export

    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".c2r3d-", dir=out.parent) as scratch:
        result = export(mesh, Path(scratch), ExportOptions(formats=tuple(formats), **options), metadata)
        written = []
        for name, path in result.artifacts.items():
            target = out.parent / (out.stem + name.removeprefix("mesh"))
            shutil.move(path, target)
            written.append(target)
    written.sort(key=lambda p: (p != out, str(p)))
    return written, result.report


def _export_scene_outputs(
    result, out: Path, *, formats: list[str], options: dict, metadata: dict, floor_node: bool
) -> list[Path]:
    """A scene's per-object files under OUT_scene/ and, when OUT is a GLB, the scene GLB as OUT
    itself (replacing the merged mesh written there).
    """
    import os

    from models.export import ExportOptions
    from models.scene.export import export_scene, floor_mesh

    scene_dir = out.parent / f"{out.stem}_scene"
    floor = floor_mesh(result.metrics, result.objects) if floor_node else None
    exported = export_scene(
        result.objects, scene_dir, ExportOptions(formats=tuple(formats), **options), metadata, floor=floor
    )
    scene_glb = exported.artifacts.pop("scene.glb")
    if out.suffix.lower() == ".glb":
        os.replace(scene_glb, out)
    else:
        exported.artifacts["scene.glb"] = scene_glb
    return sorted(exported.artifacts.values())


def reconstruct(
    scan: Annotated[
        Path, typer.Argument(help="point cloud: PLY, XYZ/TXT/CSV, PTS, PTX, PCD, E57, LAS/LAZ, NPY/NPZ")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="output mesh (.glb; .ply and .obj also work)")],
    reference: Annotated[
        Path | None, typer.Option(help="ground-truth mesh in the scan's units and frame, for metrics")
    ] = None,
    metrics: Annotated[Path | None, typer.Option(help="write the metrics JSON here")] = None,
    units: Annotated[str | None, typer.Option(help="override the scan's unit label (m, mm, ft, ...)")] = None,
    ply: Annotated[bool, typer.Option("--ply", help="also write OUT.ply beside the mesh")] = False,
    formats: Annotated[
        str,
        typer.Option("--format", help="extra formats beside OUT, comma-separated: glb,ply,obj,stl,usdz,usd"),
    ] = "",
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress bar, no summary")] = False,
    floor_node: Annotated[
        bool, typer.Option("--floor-node", help="mode all: add the removed floor to the scene GLB as a node")
    ] = False,
    **options: Any,
) -> None:
    """Reconstruct a watertight mesh from a scan and write it (with metrics).

    With ``--mode all`` and a ``.glb`` OUT, OUT is the scene (one named node per object, its
    metrics in the node's extras); per-object files go to OUT_scene/objects/NN/, and the other
    formats of OUT (.ply, ...) hold the objects merged into one mesh.
    """
    from models.io import read_cloud, read_mesh
    from models.reconstruct import reconstruct as run_pipeline

    with user_errors():
        options_reference = read_mesh(reference) if reference is not None else None
        # the shared mapping (models.scene.options), also what the service's worker calls
        scene_fields = scene_options_from({k: options[k] for k in SCENE_DEFAULTS})
        export_fields = {o.name: options[o.name] for o in option_fields(ExportOptions)}
        max_points, seed = options["max_points"], options["seed"]
        pipeline_fields = {
            o.name: options[o.name] for o in (*option_fields(ReconstructOptions), *METHOD_OPTION_FIELDS)
        }
        run_options = ReconstructOptions(**scene_fields, **pipeline_fields, reference=options_reference)
        # a region or scene stage must see the whole scan: the pipeline subsamples after them
        scene_first = run_options.needs_scene_layer
        ignored = run_options.ignored_options()
        if ignored and not quiet:
            flags = ", ".join(f"--{name.replace('_', '-')}" for name in ignored)
            typer.echo(f"c2r3d: note: method {run_options.method} does not take {flags}; ignored", err=True)
        with progress_bar(not quiet and sys.stderr.isatty()) as progress:
            progress("load", 0.0)
            started = time.perf_counter()
            cloud = read_cloud(scan, max_points=None if scene_first else max_points, units=units, seed=seed)
            load_seconds = time.perf_counter() - started
            result = run_pipeline(cloud, run_options, progress)
            progress("write", 0.0)
            summary = {
                "method": result.metrics["method"],
                "units": result.metrics["units"],
                "watertight": result.metrics["mesh"]["watertight"],
                "source": scan.name,
            }
            written, export_report = _export_outputs(
                result.mesh,
                out,
                formats=_output_formats(out, ply, formats),
                options=dict(**export_fields, up=result.up),
                metadata={"source": scan.name, "method": summary["method"], "metrics": result.metrics},
            )
            if result.objects:
                written += _export_scene_outputs(
                    result,
                    out,
                    formats=_output_formats(out, ply, formats),
                    options=dict(**{**export_fields, "center": False}, up=result.up),
                    metadata={"source": scan.name, "method": summary["method"]},
                    floor_node=floor_node,
                )
            report = {
                **result.metrics,
                # file names, not machine paths: the metrics travel with the mesh to other machines
                "source": {"name": scan.name, "format": cloud.source_format, "load_seconds": load_seconds},
                "outputs": [p.name for p in written],
                "export": export_report,
            }
            if metrics is not None:
                _write_json(report, metrics)
            progress("write", 1.0)
    if not quiet:
        typer.echo(summary_line(report, written, result.timings["total"] + load_seconds))
        for warning in report["summary"]["warnings"]:
            typer.echo(f"c2r3d: warning: [{warning['code']}] {warning['message']}", err=True)


#: what each up source means, for ``info`` (models.export.frame.UP_SOURCES)
_UP_WHY = {
    "option": "as given",
    "floor": "the floor found under the scanners",
    "format": "the format's convention or the file's own metadata; pass --up if the scan was stored otherwise",
    "camera": "a depth camera's optical frame (Y down)",
    "default": "nothing says which way is up, +Z assumed; pass --up",
}


def summary_line(report: dict, written: list[Path], seconds: float) -> str:
    """The line ``reconstruct`` prints: what was written (faces after decimation), whether it is
    closed, its genus and volume, the method, the up direction and its source, and the reference
    scores when there was a reference.
    """
    summary, quality = report["summary"], report["mesh"]
    levels = report.get("export", {}).get("levels") or []
    faces = levels[0]["faces_out"] if levels else quality["faces"]
    parts = [
        f"{faces} faces",
        "watertight" if quality["watertight"] else "NOT watertight",
        f"{quality['components']} component(s)",
    ]
    if summary["genus"] is not None:
        parts.append(f"genus {summary['genus']}")
    if summary["volume"] is not None:
        parts.append(f"volume {summary['volume']:.4g} {summary['units']}^3")
    method = summary["method"]
    choice = report["method_choice"]
    parts.append(
        f"method {method}"
        + (f" (chosen for {choice['requested']})" if choice["used"] != choice["requested"] else "")
    )
    parts.append(f"units {summary['units']}")
    parts.append(
        f"up {summary['up']}"
        + (" (assumed)" if summary["up_source"] == "default" else f" ({summary['up_source']})")
    )
    reference = summary.get("reference")
    if reference:
        parts.append(
            f"vs reference: IoU {reference['iou']:.3f}, F@1% {reference['fscore@0.01']:.3f}, "
            f"CD-L1 {reference['chamfer_l1']:.4f}"
            + (f", volume x{reference['volume_ratio']:.2f}" if reference["volume_ratio"] is not None else "")
        )
    parts.append(f"{seconds:.1f} s")
    return f"wrote {', '.join(map(str, written))}: " + ", ".join(parts)


# one flag per option, in the help panels of ``models.pipeline.OPTION_GROUPS``
app.command("reconstruct")(with_option_flags(reconstruct, OPTION_GROUPS))


@app.command()
def info(
    scan: Annotated[Path, typer.Argument(help="point cloud or mesh file")],
    as_json: Annotated[bool, typer.Option("--json", help="print JSON instead of text")] = False,
) -> None:
    """Format, point count, bounding box, units of a scan, and the up direction a job would use."""
    from models.io import probe, read_cloud
    from models.preprocess.up import infer_up

    with user_errors():
        facts = probe(scan)
        up = infer_up(read_cloud(scan, max_points=20_000))
    data: dict[str, Any] = {
        "format": facts.format,
        "points": facts.point_count,
        "bbox_min": list(facts.bbox_min),
        "bbox_max": list(facts.bbox_max),
        "size": [hi - lo for lo, hi in zip(facts.bbox_min, facts.bbox_max, strict=True)],
        "units": facts.units,
        "scans": facts.scans,
        "extra": facts.extra,
        "up": {
            "axis": up.to_dict().get("up_axis"),
            "vector": list(up.up),
            "source": up.source,
            "why": _UP_WHY[up.source],
        },
    }
    if as_json:
        _write_json(data, None)
        return
    fmt = "  ".join
    typer.echo(f"file     {scan}")
    typer.echo(f"format   {data['format']}")
    typer.echo(f"points   {data['points']}")
    typer.echo(f"units    {data['units']}")
    typer.echo(f"bbox min {fmt(f'{v:.6g}' for v in data['bbox_min'])}")
    typer.echo(f"bbox max {fmt(f'{v:.6g}' for v in data['bbox_max'])}")
    typer.echo(f"size     {fmt(f'{v:.6g}' for v in data['size'])}")
    typer.echo(f"scans    {data['scans']}")
    typer.echo(f"up       {data['up']['axis'] or data['up']['vector']} ({up.source}: {data['up']['why']})")
    attributes = [name for name in ("normals", "colors", "intensity") if facts.extra.get(name)]
    typer.echo(f"has      {', '.join(attributes) or '-'}")


@app.command()
def evaluate(
    pred: Annotated[Path, typer.Argument(help="predicted mesh (GLB, PLY, OBJ, STL, OFF)")],
    reference: Annotated[
        Path, typer.Argument(help="reference mesh (its frame; units from --reference-units)")
    ],
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="write the JSON here instead of stdout")
    ] = None,
    units: Annotated[
        str | None,
        typer.Option(help="the prediction's unit (default: what the file records; a GLB is metres)"),
    ] = None,
    reference_units: Annotated[
        str | None,
        typer.Option(help="the reference's unit (default: what the file records; STL and OFF record none)"),
    ] = None,
    normalise: Annotated[
        str, typer.Option(help="unit_cube (Occupancy Networks) or none (the prediction's units)")
    ] = "unit_cube",
    samples: Annotated[int, typer.Option(help="surface samples per mesh")] = 100_000,
    seed: Annotated[int, typer.Option(help="sampling seed")] = 0,
) -> None:
    """Compare a mesh with a reference: Chamfer, F-score, normal consistency, IoU, volume ratio,
    genus error, shell thickness. Both are brought into one unit first; boxes an order of magnitude
    apart with a unit only assumed are refused (scale_mismatch).
    """
    from models.io import read_mesh, recorded_mesh_units
    from models.metrics.evaluate import evaluate_meshes

    with user_errors():
        predicted = read_mesh(pred, units=units)
        ref = read_mesh(reference, units=reference_units)
        data = {
            "prediction": pred.name,
            "reference": reference.name,
            **evaluate_meshes(
                predicted,
                ref,
                pred_known=units is not None or recorded_mesh_units(pred) is not None,
                ref_known=reference_units is not None or recorded_mesh_units(reference) is not None,
                samples=samples,
                seed=seed,
                normalise=normalise,
            ),
        }
        for warning in data["units"]["warnings"] + data["solidity"]["warnings"]:
            typer.echo(f"c2r3d: warning: [{warning['code']}] {warning['message']}", err=True)
        _write_json(data, out)


@app.command()
def methods() -> None:
    """List the registered reconstruction methods."""
    for spec in available_methods():
        flags = ", ".join(
            [f for f, on in (("default", spec.name == DEFAULT_METHOD), ("learned", spec.learned)) if on]
        )
        typer.echo(f"{spec.name:<18} {spec.description}{f'  [{flags}]' if flags else ''}")
        taken = [f"--{o.name.replace('_', '-')}" for o in option_fields(spec.options)]
        typer.echo(f"{'':<18} options: {' '.join(taken) or 'none of its own'}")
    for missing in unavailable_methods():
        typer.echo(f"unavailable: {missing['method']} ({missing['reason']})")


# the service commands (serve, worker, keys, submit, submit-batch) live with the service
from service.commands import register as _register_service_commands  # noqa: E402

_register_service_commands(app)

if __name__ == "__main__":
    app()
