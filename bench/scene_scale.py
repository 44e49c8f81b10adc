"""Scene scale: peak memory and seconds of the scene stages against scan size, of tiled
reconstruction against asset size, and object-separation accuracy on synthetic scenes.

    nice -n 10 python -m bench.scene_scale            # 1M, 2M, 5M, 10M points; rods 150-1200 mm; 6 scenes
    nice -n 10 python -m bench.scene_scale --sizes 1000000,50000000 --scenes 2 --rods 150,300

1. **scan size** (``scan``): a synthetic cell in metres, a 20 x 20 m floor (half the points) and
   12 boxes 0.3-1.5 m on a grid (the other half), 2 mm Gaussian noise. Each size runs in its own
   child process: the cloud is built, the resident high-water mark is reset
   (``/proc/self/clear_refs`` = 5), then ``models.scene.run.prepare_scene`` runs (roi, RANSAC
   floor removal with a 2 cm inlier threshold, voxel clustering) with
   ``SceneConfig.max_points=None`` so the stages see every
   point. Peak = ``VmHWM`` after the stages, input = the cloud's own bytes.
2. **asset size** (``tiling``): a closed cylinder r = 20 mm of growing length sampled at 60
   points/mm with true normals, tiled at 2 mm detail (``tile_cells`` 32, Hoppe provider); the
   high-water mark is reset after sampling; seconds, tiles, faces, peak RSS.
3. **separation** (``separation``): synthetic scenes of 3-5 parts (``models.data.make_part``,
   chunky families) in a row on a floor, scanned from two tripods by the virtual scanner with
   the floor in view; floor removal + clustering; object count right or wrong, purity (share of
   an object's points from its majority part), floor points left in objects, and the IoU of
   each object's ``implicit-hoppe`` mesh (resolution 64) with its part.

Writes ``bench/results/scene_scale.json`` and prints a table. The machine is shared (2 cores,
a training run beside it): the load average is recorded with the numbers.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import numpy as np

from bench.env import RESULTS, machine_line, stamp, write_json

CHUNKY = ("flange", "bearing_block", "shaft", "housing", "valve_body", "gear", "reducer", "tee")


def _hwm_reset() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def _status(key: str) -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    return 0


def synthetic_cell(n: int, seed: int = 0):
    """(PointCloud in metres, (N,) int true object id with -1 = floor, 12 boxes)."""
    from models.structures import PointCloud

    rng = np.random.default_rng(seed)
    n_floor = n // 2
    floor = np.c_[rng.uniform(-10, 10, (n_floor, 2)), np.zeros(n_floor)]
    boxes = []
    for i in range(12):
        cx, cy = -7.5 + 5 * (i % 4), -5 + 5 * (i // 4)
        size = rng.uniform(0.3, 1.5, 3)
        boxes.append((np.array([cx, cy, size[2] / 2]), size))
    n_box = n - n_floor
    which = rng.integers(0, 12, n_box)
    pts = np.empty((n_box, 3))
    face_axis = rng.integers(0, 3, n_box)
    face_side = rng.choice([-0.5, 0.5], n_box)
    uv = rng.uniform(-0.5, 0.5, (n_box, 3))
    for i, (c, s) in enumerate(boxes):
        sel = which == i
        u = uv[sel].copy()
        u[np.arange(sel.sum()), face_axis[sel]] = face_side[sel]
        pts[sel] = c + u * s
    pts = np.concatenate([floor, pts]) + rng.normal(0, 0.002, (n, 3))
    truth = np.concatenate([np.full(n_floor, -1), which])
    return PointCloud(points=pts.astype(np.float32), units="m"), truth


def child_scan(n: int) -> dict:
    from models.pipeline import ReconstructOptions
    from models.scene.cleanup import SceneCleanConfig
    from models.scene.region import Ball
    from models.scene.run import SceneConfig, prepare_scene

    cloud, truth = synthetic_cell(n)
    rss_input = _status("VmRSS")
    reset = _hwm_reset()
    options = ReconstructOptions(
        roi=Ball((0.0, 0.0, 0.0), 30.0),
        scene=SceneConfig(
            mode="all",
            clean=SceneCleanConfig(remove_floor=True, up=(0, 0, 1), plane_threshold=0.02),
            max_points=None,
        ),
    )
    t = time.perf_counter()
    parts, report = prepare_scene(cloud, options)
    seconds = time.perf_counter() - t
    return {
        "points": n,
        "seconds": seconds,
        "stage_seconds": report["seconds"],
        "peak_rss": _status("VmHWM"),
        "rss_before": rss_input,
        "hwm_reset": reset,
        "input_bytes": int(cloud.points.nbytes),
        "objects": len(parts),
        "floor_removed": report["clean"]["planes"][0]["removed"] if report["clean"]["planes"] else 0,
        "true_floor": int((truth < 0).sum()),
        "gap": report["cluster"]["gap"],
    }


def child_rod(length: float) -> dict:
    import trimesh

    from models.data.sampling import surface_samples
    from models.meshing import is_watertight
    from models.scene.implicit import hoppe_provider
    from models.scene.tiling import TilingConfig, plan_tiles, tiled_mesh
    from models.structures import PointCloud

    m = trimesh.creation.cylinder(radius=20, height=length, sections=48)
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    p, nrm = surface_samples(m, int(60 * length), 0)
    cloud = PointCloud(points=p.astype(np.float32), normals=nrm.astype(np.float32), units="mm")
    cfg = TilingConfig(mode="on", detail=2.0, tile_cells=32)
    plan = plan_tiles(cloud.points, 64, cfg)
    rss0 = _status("VmRSS")
    _hwm_reset()
    t = time.perf_counter()
    mesh, report = tiled_mesh(cloud, hoppe_provider, plan, cfg)
    return {
        "length_mm": length,
        "points": len(cloud),
        "tiles": plan.tiles,
        "occupied_tiles": plan.occupied_tiles,
        "seconds": time.perf_counter() - t,
        "queries": report["queries"],
        "faces": int(len(mesh.faces)),
        "watertight": bool(is_watertight(mesh)),
        "peak_rss": _status("VmHWM"),
        "rss_before": rss0,
        "dense_grid_bytes_untiled": int(np.prod(np.ceil((m.bounds[1] - m.bounds[0]) / 2.0) + 1) * 4),
    }


def build_scene(families, seed):
    from dataclasses import replace

    import trimesh

    from models.data.parts import make_part
    from models.data.scanner import SCANNER_PRESETS, scan_mesh_detailed

    parts, x = [], 0.0
    for i, family in enumerate(families):
        m = make_part(family, seed * 10 + i)
        m.apply_translation([x - m.bounds[0, 0], -m.bounds[:, 1].mean(), 0.0])
        x = m.bounds[1, 0] + 120.0
        parts.append(m)
    scene = trimesh.util.concatenate(parts)
    part_of_face = np.concatenate([np.full(len(p.faces), k) for k, p in enumerate(parts)])
    cx = float(scene.bounds[:, 0].mean())
    tripods = np.array([[cx, -1400.0, 900.0], [cx + 200.0, 1400.0, 900.0]])
    config = replace(
        SCANNER_PRESETS["tripod-2-views"], floor=True, floor_size=0.6, max_rays=60_000, min_rays=30_000
    )
    return (
        parts,
        part_of_face,
        scan_mesh_detailed(scene, config, seed=seed, units="mm", scanner_positions=tripods),
    )


def separation(seed: int) -> dict:
    from dataclasses import replace

    from models.metrics import compare_meshes
    from models.pipeline import ReconstructOptions, reconstruct
    from models.scene.cleanup import SceneCleanConfig, clean_scene
    from models.scene.cluster import segment_objects
    from models.scene.run import SceneConfig
    from models.structures import Mesh

    rng = np.random.default_rng(seed)
    families = list(rng.choice(CHUNKY, size=int(rng.integers(3, 6)), replace=False))
    parts, part_of_face, scan = build_scene(families, seed)
    cloud = replace(scan.cloud, intensity=np.arange(len(scan.cloud), dtype=np.float32))
    t = time.perf_counter()
    cleaned, _ = clean_scene(cloud, SceneCleanConfig(remove_floor=True))
    objects, index, report = segment_objects(cleaned)
    seconds = time.perf_counter() - t
    original = cleaned.intensity.astype(np.int64)
    faces = scan.face_index[original]
    purity = []
    for obj in objects:
        mine = (index == obj.index) & (faces >= 0)
        labels = part_of_face[faces[mine]]
        purity.append(float(np.bincount(labels).max() / max(len(labels), 1)) if len(labels) else 0.0)
    floor_left = float(scan.is_floor[original[index >= 0]].mean()) if (index >= 0).any() else 0.0
    result = reconstruct(
        scan.cloud,
        ReconstructOptions(
            method="implicit-hoppe",
            resolution=64,
            scene=SceneConfig(mode="all", clean=SceneCleanConfig(remove_floor=True)),
        ),
    )
    ious = []
    for obj in result.objects:
        centre = np.asarray(obj.record.centroid)
        k = int(np.argmin([np.linalg.norm(p.bounds.mean(axis=0)[:2] - centre[:2]) for p in parts]))
        m = compare_meshes(
            obj.mesh, Mesh.from_trimesh(parts[k], units="mm"), n_samples=20000, iou_points=20000
        )
        ious.append({"family": families[k], "iou": m["iou"], "watertight": obj.metrics["mesh"]["watertight"]})
    return {
        "seed": seed,
        "families": families,
        "points": len(scan.cloud),
        "true_objects": len(parts),
        "found_objects": len(objects),
        "count_right": len(objects) == len(parts),
        "purity_min": min(purity) if purity else 0.0,
        "floor_share_left": floor_left,
        "separation_seconds": seconds,
        "objects": ious,
    }


def _child(kind: str, value: float) -> dict:
    code = f"import json, bench.scene_scale as s; print(json.dumps(s.child_{kind}({value!r})))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=3600)
    if done.returncode != 0:
        return {
            "error": done.stderr.strip().splitlines()[-1]
            if done.stderr.strip()
            else f"exit {done.returncode}",
            kind: value,
        }
    return json.loads(done.stdout.strip().splitlines()[-1])


def _slope(x, y) -> float | None:
    x, y = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    return float(np.polyfit(x, y, 1)[0]) if len(x) >= 2 else None


def plot(payload: dict):
    """docs/figures/scene_scale_loglog.png: seconds and peak RSS against scan size and rod length."""
    from bench.env import FIGURES, pyplot

    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    scan = [r for r in payload["scan"] if "error" not in r]
    rods = [r for r in payload["tiling"] if "error" not in r]
    for ax, rows, x, label in (
        (axes[0], scan, "points", "scan points (scene stages)"),
        (axes[1], rods, "length_mm", "rod length, mm (tiled, 2 mm detail)"),
    ):
        if not rows:
            continue
        xs = [r[x] for r in rows]
        ax.loglog(xs, [r["seconds"] for r in rows], "o-", label="seconds")
        ax.loglog(xs, [r["peak_rss"] / 1e6 for r in rows], "s--", label="peak RSS, MB")
        ax.set_xlabel(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.suptitle(f"bench/scene_scale.py on {machine_line(payload['started']['machine'])}")
    FIGURES.mkdir(parents=True, exist_ok=True)
    path = FIGURES / "scene_scale_loglog.png"
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", default="1000000,2000000,5000000,10000000")
    parser.add_argument("--rods", default="150,300,600,1200")
    parser.add_argument("--scenes", type=int, default=6)
    parser.add_argument("--plot", action="store_true", help="only redraw the figure from the last results")
    args = parser.parse_args()
    if args.plot:
        print(plot(json.loads((RESULTS / "scene_scale.json").read_text())))
        return
    started = stamp()
    scan = [_child("scan", int(n)) for n in args.sizes.split(",") if n]
    rods = [_child("rod", float(n)) for n in args.rods.split(",") if n]
    sep = [separation(seed) for seed in range(args.scenes)]
    ok_scan = [r for r in scan if "error" not in r]
    ok_rods = [r for r in rods if "error" not in r]
    all_ious = [o["iou"] for s in sep for o in s["objects"] if o["iou"] is not None]
    summary = {
        "scan_seconds_slope": _slope([r["points"] for r in ok_scan], [r["seconds"] for r in ok_scan]),
        "scan_peak_slope": _slope([r["points"] for r in ok_scan], [r["peak_rss"] for r in ok_scan]),
        "tiling_seconds_slope": _slope([r["length_mm"] for r in ok_rods], [r["seconds"] for r in ok_rods]),
        "tiling_peak_slope": _slope([r["length_mm"] for r in ok_rods], [r["peak_rss"] for r in ok_rods]),
        "separation_count_right": f"{sum(s['count_right'] for s in sep)}/{len(sep)}",
        "separation_purity_min": min((s["purity_min"] for s in sep), default=None),
        "separation_floor_left_max": max((s["floor_share_left"] for s in sep), default=None),
        "iou_mean": float(np.mean(all_ious)) if all_ious else None,
        "iou_min": float(np.min(all_ious)) if all_ious else None,
    }
    payload = {
        "started": started,
        "finished": stamp(),
        "scan": scan,
        "tiling": rods,
        "separation": sep,
        "summary": summary,
    }
    path = write_json(RESULTS / "scene_scale.json", payload)
    print(f"# scene scale on {machine_line(started['machine'])}, load {started['load_average']}")
    print("\n| points | scene stages s | peak RSS MB | input MB | objects | floor removed / true |")
    print("|---|---|---|---|---|---|")
    for r in scan:
        if "error" in r:
            print(f"| {r.get('scan')} | error: {r['error']} |")
            continue
        print(
            f"| {r['points']:,} | {r['seconds']:.1f} | {r['peak_rss'] / 1e6:.0f} | {r['input_bytes'] / 1e6:.0f} | "
            f"{r['objects']} | {r['floor_removed']:,} / {r['true_floor']:,} |"
        )
    print("\n| rod length mm | tiles (occupied) | seconds | peak RSS MB | faces | watertight |")
    print("|---|---|---|---|---|---|")
    for r in rods:
        if "error" in r:
            print(f"| {r.get('rod')} | error: {r['error']} |")
            continue
        print(
            f"| {r['length_mm']:.0f} | {r['tiles']} ({r['occupied_tiles']}) | {r['seconds']:.1f} | "
            f"{r['peak_rss'] / 1e6:.0f} | {r['faces']:,} | {r['watertight']} |"
        )
    print("\n| seed | parts | found | purity min | floor left | IoU per object |")
    print("|---|---|---|---|---|---|")
    for s in sep:
        ious = ", ".join(f"{o['family']} {o['iou']:.2f}" for o in s["objects"] if o["iou"] is not None)
        print(
            f"| {s['seed']} | {s['true_objects']} | {s['found_objects']} | {s['purity_min']:.3f} | "
            f"{s['floor_share_left']:.4f} | {ious} |"
        )
    print("\nsummary:", json.dumps(summary))
    print(f"wrote {path} and {plot(payload)}")


if __name__ == "__main__":
    main()
