"""Zero-shot reconstructions of real scans from the shared data: the scan beside each method's mesh.

    python -m bench.zero_shot [--methods grid-prior,implicit-hoppe,poisson] [--data-root ../shared/data]

Inputs (none of them trained on; sources and licences in ../shared/data/INVENTORY.md):

- **Stanford bunny range scans** (Cyberware, ``rangescans/stanford_bunny``): bun000, bun045,
  bun090, bun180 and bun270 aligned with ``bun.conf`` (translation + quaternion per scan), no
  scanner poses; reference ``meshes/stanford_bunny/bun_zipper.ply`` (open at the base, so Chamfer
  and F-score only, no IoU);
- **bunny E57** (``pointclouds/e57/bunnyDouble.e57``): one scan with the E57 pose;
- **milk carton** (``pointclouds/pcl/milk.pcd``): one Kinect view, sensor frame, no reference.

Every input goes through ``models.reconstruct.reconstruct`` with the product's defaults. Writes
``bench/results/zero_shot.json`` (seconds, watertight, components, input fidelity, reference
metrics in the unit cube where a reference exists) and ``docs/figures/zero_shot.png``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from bench.env import FIGURES, RESULTS, ROOT, pyplot, stamp, write_json
from models.errors import C2R3DError
from models.structures import PointCloud

DATA_ROOT = ROOT.parent / "shared" / "data"
BUNNY_SCANS = ("bun000", "bun045", "bun090", "bun180", "bun270")


def _quaternion_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    n = np.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def aligned_range_scans(folder: Path, names: tuple[str, ...] = BUNNY_SCANS) -> PointCloud:
    """The named scans of a Stanford ``.conf`` folder in the common frame (``bmesh`` lines:
    file, translation t, quaternion x y z w giving R; the point is ``R^T p + t``: with ``R p + t``
    three of the five bunny scans miss the zippered mesh by 16-41 mm, with ``R^T p + t`` every scan
    lies within a median 0.6 mm of it).
    """
    from models.io import read_cloud

    poses = {}
    for line in (folder / "bun.conf").read_text().splitlines():
        parts = line.split()
        if parts and parts[0] == "bmesh":
            t = np.array([float(v) for v in parts[2:5]])
            poses[Path(parts[1]).stem] = (_quaternion_matrix(*map(float, parts[5:9])), t)
    clouds = []
    for name in names:
        rotation, translation = poses[name]
        p = read_cloud(folder / f"{name}.ply").points.astype(np.float64)
        clouds.append(p @ rotation + translation)
    return PointCloud(points=np.concatenate(clouds).astype(np.float32), units="m", source_format="ply")


def inputs(data_root: Path) -> list[tuple[str, PointCloud, object]]:
    """(name, cloud, reference mesh or None) for each input whose files exist."""
    from models.io import read_cloud, read_mesh

    out = []
    bunny = data_root / "rangescans" / "stanford_bunny"
    if (bunny / "bun.conf").is_file():
        reference = read_mesh(data_root / "meshes" / "stanford_bunny" / "bun_zipper.ply")
        out.append(("bunny, 5 range scans", aligned_range_scans(bunny), reference))
    e57 = data_root / "pointclouds" / "e57" / "bunnyDouble.e57"
    if e57.is_file():
        out.append(("bunny E57", read_cloud(e57), None))
    milk = data_root / "pointclouds" / "pcl" / "milk.pcd"
    if milk.is_file():
        out.append(("milk carton, one Kinect view", read_cloud(milk), None))
    return out


def run(methods: tuple[str, ...], data_root: Path, resolution: int = 128) -> dict:
    from models.pipeline import ReconstructOptions
    from models.reconstruct import reconstruct

    rows, meshes = [], {}
    cases = inputs(data_root)
    for name, cloud, reference in cases:
        for method in methods:
            options = ReconstructOptions(method=method, resolution=resolution, reference=reference)
            t0 = time.perf_counter()
            try:
                result = reconstruct(cloud, options)
            except C2R3DError as exc:
                rows.append({"input": name, "method": method, "error": exc.code, "message": str(exc)})
                continue
            m = result.metrics
            row = {
                "input": name,
                "method": method,
                "points": len(cloud),
                "seconds": round(time.perf_counter() - t0, 2),
                "watertight": m["mesh"]["watertight"],
                "components": m["mesh"]["components"],
                "fidelity@1%diag": m["input_fidelity"]["share_within@1%diag"],
                "sight_lines": m["sight_lines"].get("used"),
            }
            if "reference" in m:
                ref = m["reference"]
                row.update(cd_l1=ref["chamfer_l1"], **{"f@1%": ref["fscore@0.01"]})
            rows.append(row)
            meshes[(name, method)] = result.mesh
    return {"rows": rows, "meshes": meshes, "clouds": {n: c for n, c, _ in cases}}


def plot(result: dict, methods: tuple[str, ...], out: Path) -> Path:
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    plt = pyplot()
    names = list(result["clouds"])
    fig = plt.figure(figsize=(3.2 * (len(methods) + 1), 3.2 * len(names)), dpi=100)
    light = np.array([0.3, -0.4, 0.86])
    light /= np.linalg.norm(light)
    for i, name in enumerate(names):
        p = result["clouds"][name].points
        # view along the cloud's principal axes so every input is seen from its broad side
        centre = p.mean(axis=0)
        _, _, vt = np.linalg.svd(p[:: max(1, len(p) // 5000)] - centre, full_matrices=False)
        basis = vt
        local = (p - centre) @ basis.T
        lo, hi = local.min(axis=0), local.max(axis=0)
        radius = float((hi - lo).max()) / 2 * 1.1
        mid = (lo + hi) / 2

        def frame(ax, radius=radius, mid=mid):
            for axis, set_lim in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
                set_lim(mid[axis] - radius, mid[axis] + radius)
            ax.set_box_aspect((1, 1, 1))
            ax.view_init(elev=20, azim=-60)
            ax.set_axis_off()

        ax = fig.add_subplot(len(names), len(methods) + 1, i * (len(methods) + 1) + 1, projection="3d")
        q = (p[np.random.default_rng(0).permutation(len(p))[:8000]] - centre) @ basis.T
        ax.scatter(
            q[:, 0], q[:, 1], q[:, 2], s=0.3, c=q[:, 2], cmap="viridis", depthshade=False, linewidths=0
        )
        frame(ax)
        ax.set_title(f"{name}\n{len(p)} points", fontsize=8)
        for j, method in enumerate(methods):
            ax = fig.add_subplot(
                len(names), len(methods) + 1, i * (len(methods) + 1) + j + 2, projection="3d"
            )
            mesh = result["meshes"].get((name, method))
            row = next(r for r in result["rows"] if r["input"] == name and r["method"] == method)
            if mesh is not None:
                v = (mesh.vertices - centre) @ basis.T
                tri = v[mesh.faces]
                normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
                normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
                shade = 0.35 + 0.65 * np.abs(normal @ light)
                colours = np.column_stack([0.55 * shade, 0.62 * shade, 0.72 * shade, np.ones_like(shade)])
                ax.add_collection3d(Poly3DCollection(tri, facecolors=colours, edgecolors="none"))
                label = f"{method}: {row['seconds']:.1f} s, {'watertight' if row['watertight'] else 'open'}"
            else:
                label = f"{method}: {row['error']}"
            frame(ax)
            ax.set_title(label, fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default="grid-prior,implicit-hoppe,poisson")
    parser.add_argument("--data-root", type=Path, default=DATA_ROOT)
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--out", type=Path, default=RESULTS / "zero_shot.json")
    parser.add_argument("--figure", type=Path, default=FIGURES / "zero_shot.png")
    args = parser.parse_args(argv)
    methods = tuple(m for m in args.methods.split(",") if m)
    result = run(methods, args.data_root, args.resolution)
    if not result["rows"]:
        parser.error(f"no input found under {args.data_root}")
    figure = plot(result, methods, args.figure)
    payload = {
        "env": stamp(),
        "methods": list(methods),
        "resolution": args.resolution,
        "rows": result["rows"],
    }
    write_json(args.out, payload)
    for row in result["rows"]:
        print(row)
    print(figure)
    return payload


if __name__ == "__main__":
    main()
