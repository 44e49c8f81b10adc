"""LODs and exports of pipeline-like meshes: faces, file sizes, Chamfer to full resolution, seconds.

    python -m bench.export_lod                         # samples obj_06.stl + plate_holes.STL at 128^3 and 256^3
    python -m bench.export_lod --resolutions 128 --samples obj_06.stl

Inputs look like the pipeline's output: each CAD sample in samples/ is normalised into the
unit sphere, its exact occupancy (libigl fast winding number > 0.5) is meshed with
``models.meshing.extract_coarse_to_fine`` at the given resolution, and the mesh is mapped back
to millimetres. Then ``models.export.export`` runs with ``lod=True`` (100 / 25 / 5 %) and every
format; per LOD the table gives faces, watertightness, the decimation backend and seconds, the
size of each file, and the distance to the full-resolution mesh as a share of the part's
longest side: Chamfer-L1 of ``compare_meshes`` (100k samples; it cannot go below its sampling
noise floor, listed per mesh) and the exact point-to-surface distance of the same number of
samples, both ways (mean and max; 0 for a perfect copy). The meshing time is
not part of the export time. The machine is shared: compare rows of one run.
Writes ``bench/results/export_lod.json`` and prints a markdown table.
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Annotated

import igl
import numpy as np
import trimesh
import typer

from models.export import EXPORTERS, ExportOptions, export
from models.meshing import MeshingConfig, extract_coarse_to_fine
from models.metrics import compare_meshes, sample_surface
from models.ops.knn import KnnIndex
from models.structures import Mesh
from models.versions import cpu_model

ROOT = Path(__file__).resolve().parents[1]
FORMATS = ("glb", "ply", "obj", "stl", "usdz")


def pipeline_like_mesh(path: Path, resolution: int) -> tuple[Mesh, dict]:
    """Marching-cubes mesh (mm) of the exact occupancy of the CAD mesh at ``path``."""
    tm = trimesh.load(path, force="mesh")
    center = tm.bounds.mean(axis=0)
    scale = 1.0 / float(np.linalg.norm(tm.vertices - center, axis=1).max())
    v = np.asarray((tm.vertices - center) * scale, dtype=np.float64)
    f = np.asarray(tm.faces, dtype=np.int64)

    def occupancy(points: np.ndarray) -> np.ndarray:
        return igl.fast_winding_number(v, f, np.asarray(points, dtype=np.float64)).astype(np.float32)

    t = time.perf_counter()
    result = extract_coarse_to_fine(occupancy, MeshingConfig(resolution=resolution))
    mesh = result.mesh
    mm = Mesh(
        np.asarray(mesh.vertices, dtype=np.float64) / scale + center, np.asarray(mesh.faces), units="mm"
    )
    return mm, {"queries": result.n_queries, "meshing_seconds": time.perf_counter() - t}


def noise_floor(mesh: Mesh, n_samples: int) -> float:
    """Chamfer-L1 of two independent samplings of the same mesh (share of the longest side)."""
    a, _ = sample_surface(mesh, n_samples, seed=10)
    b, _ = sample_surface(mesh, n_samples, seed=11)
    length = float((mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0)).max())
    d_ab = KnnIndex(b).query(a, 1).dists[:, 0].astype(np.float64)
    d_ba = KnnIndex(a).query(b, 1).dists[:, 0].astype(np.float64)
    return float(0.5 * (d_ab.mean() + d_ba.mean())) / length


def surface_distance(a: Mesh, b: Mesh, n_samples: int) -> tuple[float, float]:
    """Exact point-to-triangle distances (libigl AABB), both ways, of ``n_samples`` surface samples.

    Returns (mean, max) over both directions as a share of ``b``'s longest side. Unlike the
    sampled Chamfer, a perfect copy scores exactly 0: there is no sampling floor.
    """
    length = float((b.vertices.max(axis=0) - b.vertices.min(axis=0)).max())
    pa, _ = sample_surface(a, n_samples, seed=3)
    pb, _ = sample_surface(b, n_samples, seed=4)
    d_ab = np.sqrt(
        igl.point_mesh_squared_distance(pa.astype(np.float64), b.vertices, b.faces.astype(np.int64))[0]
    )
    d_ba = np.sqrt(
        igl.point_mesh_squared_distance(pb.astype(np.float64), a.vertices, a.faces.astype(np.int64))[0]
    )
    return float(0.5 * (d_ab.mean() + d_ba.mean())) / length, float(max(d_ab.max(), d_ba.max())) / length


def run_case(name: str, mesh: Mesh, formats: tuple[str, ...], n_samples: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench-export-") as tmp:
        options = ExportOptions(formats=formats, lod=True)
        result = export(mesh, Path(tmp), options, {"source": name, "method": "bench"})
        levels = []
        for rep in result.report["levels"]:
            k = rep["level"]
            suffix = "" if k == 0 else f"_lod{k}"
            lod_mesh = trimesh.load(Path(tmp) / f"mesh{suffix}.ply", process=False)
            lod = Mesh(np.asarray(lod_mesh.vertices), np.asarray(lod_mesh.faces), units="mm")
            cmp = compare_meshes(lod, mesh, n_samples=n_samples, iou_points=0) if k > 0 else None
            surf_mean, surf_max = surface_distance(lod, mesh, n_samples) if k > 0 else (0.0, 0.0)
            levels.append(
                {
                    "level": k,
                    "fraction": rep["fraction"],
                    "faces": rep["faces_out"],
                    "watertight": rep["watertight_out"],
                    "backend": rep["backend"],
                    "decimate_seconds": rep["seconds"],
                    "chamfer_l1": 0.0 if cmp is None else cmp["chamfer_l1"],
                    "hausdorff": 0.0 if cmp is None else cmp["hausdorff"],
                    "surface_distance_mean": surf_mean,
                    "surface_distance_max": surf_max,
                    "bytes": {
                        f: result.report["bytes"][f"mesh{suffix}.{EXPORTERS[f].extension}"] for f in formats
                    },
                    "write_seconds": sum(
                        result.report["seconds"]["write"][f"mesh{suffix}.{EXPORTERS[f].extension}"]
                        for f in formats
                    ),
                }
            )
        return {
            "name": name,
            "faces_full": len(mesh.faces),
            "chamfer_noise_floor": noise_floor(mesh, n_samples),
            "postprocess_seconds": result.report["seconds"]["postprocess"],
            "export_seconds": result.report["seconds"]["total"],
            "levels": levels,
        }


def markdown(results: list[dict], formats: tuple[str, ...]) -> str:
    head = (
        "| mesh | LOD | faces | watertight | backend | Chamfer-L1 | surface dist. mean | surface dist. max | "
    )
    head += " | ".join(f"{f} kB" for f in formats) + " | decimate s | write s |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for case in results:
        for lv in case["levels"]:
            sizes = " | ".join(f"{lv['bytes'][f] / 1024:.0f}" for f in formats)
            lines.append(
                f"| {case['name']} | {lv['level']} ({lv['fraction']:.0%}) | {lv['faces']} | {lv['watertight']} | "
                f"{lv['backend'] or '-'} | {lv['chamfer_l1']:.5f} | {lv['surface_distance_mean']:.1e} | "
                f"{lv['surface_distance_max']:.1e} | {sizes} | "
                f"{lv['decimate_seconds']:.2f} | {lv['write_seconds']:.2f} |"
            )
    lines += [
        "",
        "| mesh | full faces | Chamfer noise floor | meshing s (not export) | export total s (post-process + all files) |",
        "|---|---|---|---|---|",
    ]
    for case in results:
        lines.append(
            f"| {case['name']} | {case['faces_full']} | {case['chamfer_noise_floor']:.5f} | "
            f"{case['meshing_seconds']:.1f} | {case['export_seconds']:.2f} |"
        )
    lines += ["", "LOD 0's glb size includes the coarser levels embedded as MSFT_lod nodes."]
    return "\n".join(lines)


def main(
    resolutions: Annotated[str, typer.Option(help="marching-cubes resolutions")] = "128,256",
    samples: Annotated[str, typer.Option(help="CAD meshes in samples/")] = "obj_06.stl,plate_holes.STL",
    n_samples: Annotated[int, typer.Option(help="surface samples per mesh for Chamfer")] = 100_000,
    out: Annotated[Path, typer.Option(help="JSON results")] = ROOT / "bench" / "results" / "export_lod.json",
) -> None:
    results = []
    for sample in samples.split(","):
        for res in (int(r) for r in resolutions.split(",")):
            mesh, info = pipeline_like_mesh(ROOT / "samples" / sample, res)
            case = run_case(f"{sample}@{res}", mesh, FORMATS, n_samples)
            case.update(info)
            results.append(case)
            typer.echo(
                f"{case['name']}: {case['faces_full']} faces, export {case['export_seconds']:.2f} s", err=True
            )
    payload = {
        "machine": {"cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version()},
        "formats": list(FORMATS),
        "lod_fractions": [1.0, 0.25, 0.05],
        "chamfer": "compare_meshes chamfer_l1, unit_cube normalisation (share of the longest side), vs full resolution",
        "results": results,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(payload, indent=2))
    typer.echo(f"machine: {payload['machine']}")
    typer.echo(markdown(results, FORMATS))


if __name__ == "__main__":
    typer.run(main)
