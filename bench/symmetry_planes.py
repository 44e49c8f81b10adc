"""What the mirror-symmetry cue predicts on real scans: planes found, and how much of the unseen
part their mirror image covers.

    python -m bench.symmetry_planes                      # single-view, with scanner poses
    python -m bench.symmetry_planes --preset tripod-2

For every mesh of the real-mesh set (``bench.real_meshes``) scanned with ``--preset`` (scanner poses
kept): the scan is prepared as the grid prior's method prepares it (unit sphere, oriented normals,
lines of sight), ``models.preprocess.symmetry`` finds its planes with the tolerance the grid
channels use, and its mirror image (points a scanner saw empty dropped) is scored against the
reference surface in the same frame: ``precision`` is the share of mirrored points within half a
grid cell of the reference, ``unseen_covered`` the share of the reference surface farther than a
cell from every scan point (what no scanner saw) that lies within half a cell of a mirrored point.
Writes ``bench/results/symmetry_planes_<preset>.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics

import numpy as np

from bench.env import RESULTS, stamp, write_json


def measure(case) -> dict:
    """Planes, precision and unseen coverage of one real-mesh case."""
    from models.data.sampling import surface_samples
    from models.nets.grid_prior import GridPriorConfig, LocalTerms, scan_mirror_image
    from models.ops.knn import KnnIndex
    from models.pipeline import ReconstructOptions, get_method, prepare_input

    config = GridPriorConfig()
    prepared = prepare_input(
        case.cloud, ReconstructOptions(method="grid-prior-solid"), get_method("grid-prior-solid")
    )
    unit, sight, transform = prepared.unit, prepared.params.sight, prepared.transform
    normals = unit.require_normals()
    terms = LocalTerms(unit.points, normals, config.hoppe_k, config.hoppe_bandwidth)
    planes, mirrored, _ = scan_mirror_image(unit.points, normals, sight, config, terms)
    reference = case.reference.to_trimesh()
    reference.vertices = (np.asarray(reference.vertices) - transform.center) * transform.scale
    surface = surface_samples(reference, 30_000, 0)[0].astype(np.float32)
    unseen = KnnIndex(unit.points).query(surface, 1).dists[:, 0] > config.cell
    row = {
        "case": case.name,
        "planes": [{"support": p.support, "violation": p.violation} for p in planes],
        "mirrored_points": len(mirrored),
        "unseen_share": float(unseen.mean()),
        "precision": None,
        "unseen_covered": 0.0,
    }
    if len(mirrored):
        row["precision"] = float((KnnIndex(surface).query(mirrored, 1).dists[:, 0] < config.cell / 2).mean())
        if unseen.any():
            near = KnnIndex(mirrored).query(surface[unseen], 1).dists[:, 0] < config.cell / 2
            row["unseen_covered"] = float(near.mean())
    return row


def main(argv: list[str] | None = None) -> dict:
    from bench.real_meshes import real_cases

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="single-view")
    args = parser.parse_args(argv)
    cases, missing = real_cases(None, (args.preset,), (True,))
    rows = []
    for case in cases:
        row = measure(case)
        rows.append(row)
        print(json.dumps(row), flush=True)
    covered = [r["unseen_covered"] for r in rows]
    result = {
        "bench": "symmetry_planes",
        **stamp(),
        "preset": args.preset,
        "missing_meshes": missing,
        "convention": "unit sphere of the scan; half a grid-prior cell (0.033) is the distance tolerance",
        "rows": rows,
        "with_planes": sum(bool(r["planes"]) for r in rows),
        "median_unseen_covered": statistics.median(covered) if covered else None,
    }
    write_json(RESULTS / f"symmetry_planes_{args.preset}.json", result)
    return result


if __name__ == "__main__":
    main()
