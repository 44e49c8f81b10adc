"""Coarse-to-fine vs dense meshing: occupancy queries and seconds, in the same run.

    python -m bench.meshing                      # 128^3 and 256^3, every shape
    python -m bench.meshing --resolutions 128 --shapes sphere,mlp

Shapes: three analytic occupancies (cheap: the cost is the grid bookkeeping and marching
cubes) and two "expensive" ones whose per-point cost is like a network's:

- ``mlp``: a bumpy sphere whose radius is perturbed by a fixed random torch MLP
  (3 -> 64 -> 64 -> 64 -> 1, seed 0, torch threads as set by the environment) evaluated on every query;
- ``knn-implicit``: a Hoppe-style implicit of 50k oriented samples of a torus knot: each query
  averages the signed plane distances to its 8 nearest samples (pykdtree), occupancy
  = sigmoid(-d / 0.01).

Both methods use ``MeshingConfig(resolution, base_resolution=32)``; the table reports queries,
seconds (total and inside the occupancy), their ratios, and the Chamfer-L1 between the two
meshes (fraction of the dense mesh's bounding box; identical surfaces give 0). The machine is
shared: compare rows of one run. Writes ``bench/results/meshing.json`` and prints a markdown table.
"""

from __future__ import annotations

import itertools
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch
import trimesh
import typer

from models.meshing import MeshingConfig, extract_coarse_to_fine, extract_dense, is_watertight
from models.metrics import compare_meshes
from models.ops.knn import KnnIndex
from models.versions import cpu_model


def sphere(p: np.ndarray) -> np.ndarray:
    return (np.linalg.norm(p, axis=1) < 0.8).astype(np.float32)


def torus(p: np.ndarray) -> np.ndarray:
    ring = np.sqrt(p[:, 0] ** 2 + p[:, 1] ** 2) - 0.6
    return (np.sqrt(ring**2 + p[:, 2] ** 2) < 0.2).astype(np.float32)


def box(p: np.ndarray) -> np.ndarray:
    return (np.abs(p) < np.array([0.7, 0.5, 0.3])).all(axis=1).astype(np.float32)


class MlpBumpySphere:
    """occupancy = sigmoid(40 * (0.7 + 0.08 * tanh(mlp(p)) - |p|)) with a fixed random MLP."""

    def __init__(self) -> None:
        g = torch.Generator().manual_seed(0)
        dims = [3, 64, 64, 64, 1]
        self.weights = [
            (torch.randn(a, b, generator=g) * (2.0 / a) ** 0.5, torch.randn(b, generator=g) * 0.1)
            for a, b in itertools.pairwise(dims)
        ]

    @torch.no_grad()
    def __call__(self, p: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(p) * 3.0
        h = x
        for i, (w, b) in enumerate(self.weights):
            h = h @ w + b
            if i < len(self.weights) - 1:
                h = torch.relu(h)
        r = torch.linalg.norm(x / 3.0, dim=1)
        occ = torch.sigmoid(40.0 * (0.7 + 0.08 * torch.tanh(h[:, 0]) - r))
        return occ.numpy()


class KnnImplicit:
    """Averaged signed plane distance to the 8 nearest oriented samples of a torus knot."""

    def __init__(self, n: int = 50_000, k: int = 8) -> None:
        knot = trimesh.creation.torus(0.5, 0.15, major_sections=256, minor_sections=64)
        # a torus knot would need a sweep; a bent torus keeps it simple and closed
        knot.vertices[:, 2] += 0.25 * np.sin(2 * np.arctan2(knot.vertices[:, 1], knot.vertices[:, 0]))
        pts, face = trimesh.sample.sample_surface(knot, n, seed=0)
        self.points = pts.astype(np.float32)
        self.normals = knot.face_normals[face].astype(np.float32)
        self.index = KnnIndex(self.points)
        self.k = k

    def __call__(self, p: np.ndarray) -> np.ndarray:
        res = self.index.query(p, self.k)
        d = np.einsum("mkj,mkj->mk", p[:, None, :] - self.points[res.idx], self.normals[res.idx]).mean(axis=1)
        return (1.0 / (1.0 + np.exp(np.clip(d / 0.01, -50, 50)))).astype(np.float32)


SHAPES = {
    "sphere": lambda: sphere,
    "torus": lambda: torus,
    "box": lambda: box,
    "mlp": MlpBumpySphere,
    "knn-implicit": KnnImplicit,
}


class Timed:
    """Counts the seconds spent inside the occupancy."""

    def __init__(self, fn) -> None:
        self.fn = fn
        self.seconds = 0.0

    def __call__(self, p: np.ndarray) -> np.ndarray:
        t = time.perf_counter()
        out = self.fn(p)
        self.seconds += time.perf_counter() - t
        return out


def run_one(name: str, fn, resolution: int) -> dict:
    cfg = MeshingConfig(resolution=resolution, base_resolution=32)
    row: dict = {"shape": name, "resolution": resolution, "base_resolution": 32}
    meshes = {}
    for method, extract in (("dense", extract_dense), ("c2f", extract_coarse_to_fine)):
        timed = Timed(fn)
        res = extract(timed, cfg)
        meshes[method] = res.mesh
        row[f"{method}_queries"] = res.n_queries
        row[f"{method}_seconds"] = round(res.seconds, 3)
        row[f"{method}_occupancy_seconds"] = round(timed.seconds, 3)
        row[f"{method}_watertight"] = is_watertight(res.mesh)
        row[f"{method}_faces"] = len(res.mesh.faces)
    row["query_ratio"] = round(row["dense_queries"] / row["c2f_queries"], 2)
    row["speedup"] = round(row["dense_seconds"] / row["c2f_seconds"], 2)
    m = compare_meshes(meshes["c2f"], meshes["dense"], n_samples=100_000, iou_points=0)
    row["chamfer_l1_c2f_vs_dense"] = m["chamfer_l1"]
    return row


def main(
    resolutions: str = "128,256",
    shapes: str = ",".join(SHAPES),
    out: Path = Path("bench/results/meshing.json"),
) -> None:
    rows = []
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    for name in shapes.split(","):
        fn = SHAPES[name]()
        for r in (int(x) for x in resolutions.split(",")):
            row = run_one(name, fn, r)
            print(json.dumps(row), flush=True)
            rows.append(row)
    machine = {
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "python": platform.python_version(),
        # the machine is shared: the 1-minute load average says how contended the seconds are
        "loadavg_1min_before": round(load_before[0], 2),
        "loadavg_1min_after": round(os.getloadavg()[0], 2),
        "bench_seconds": round(time.perf_counter() - t0, 1),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": machine, "rows": rows}, indent=2) + "\n")
    print(
        f"\nMachine: {machine['cpu']}, {machine['cpu_count']} cores, torch threads "
        f"{machine['torch_threads']}, load average {machine['loadavg_1min_before']} -> "
        f"{machine['loadavg_1min_after']}, bench {machine['bench_seconds']} s\n"
    )
    print(
        "| shape | res | dense queries | c2f queries | ratio | dense s | c2f s | speedup | c2f occupancy s | CD-L1 c2f vs dense | watertight |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['shape']} | {r['resolution']}^3 | {r['dense_queries']:,} | {r['c2f_queries']:,} | "
            f"{r['query_ratio']}x | {r['dense_seconds']:.2f} | {r['c2f_seconds']:.2f} | {r['speedup']}x | "
            f"{r['c2f_occupancy_seconds']:.2f} | {r['chamfer_l1_c2f_vs_dense']:.2e} | "
            f"{r['dense_watertight'] and r['c2f_watertight']} |"
        )


if __name__ == "__main__":
    typer.run(main)
