"""Scene scale: peak memory and seconds of the scene stages against scan size, of tiled
reconstruction against asset size, and object-separation accuracy on synthetic scenes.

    nice -n 10 python -m bench.scene_scale            # 1M-50M points; rods 150-2400 mm; 6 scenes
    nice -n 10 python -m bench.scene_scale --quick    # 100k, 300k points; rods 150, 300; 1 scene
    nice -n 10 python -m bench.scene_scale --sizes 1000000,50000000 --scenes 2 --rods 150,300
    python -m bench.scene_scale --plot                # redraw the figure from the last result

1. **scan size** (``scan``): a synthetic cell in metres, a 20 x 20 m floor (half the points) and
   12 boxes 0.3-1.5 m on a grid (the other half), 2 mm Gaussian noise, generated in 1 M point
   chunks into one float32 array (the generator's temporaries do not grow with the scan). Each
   size runs in its own
   child process: the cloud is built, the resident high-water mark is reset
   (``/proc/self/clear_refs`` = 5), then ``models.scene.run.prepare_scene`` runs (roi, RANSAC
   floor removal with a 2 cm inlier threshold, voxel clustering) with
   ``SceneConfig.max_points=None`` so the stages see every
   point. Peak = ``VmHWM`` after the stages, input = the cloud's own bytes, working memory =
   peak minus the RSS before the stages (interpreter, imports and the cloud excluded).
2. **asset size** (``tiling``): a closed cylinder r = 20 mm of growing length sampled at 60
   points/mm with true normals, tiled at 2 mm detail (``tile_cells`` 32, Hoppe provider); the
   high-water mark is reset after sampling; seconds, tiles, faces, peak RSS.
3. **separation** (``separation``): synthetic scenes of 3-5 parts (``models.data.make_part``,
   chunky families) in a row on a floor, scanned from two tripods by the virtual scanner with
   the floor in view; floor removal + clustering; object count right or wrong, purity (share of
   an object's points from its majority part), floor points left in objects, and the IoU of
   each object's ``implicit-hoppe`` mesh (resolution 64) with its part.

Writes ``bench/results/scene_scale.json`` (``--out``) and ``docs/figures/scene_scale_loglog.png``
(``--figures``; log-log with the fitted slopes) through ``bench.env.publish`` and prints the
tables; ``python -m bench.report`` renders the JSON into ``docs/benchmarks.md``. Slopes are
fitted over every size and again from 5 M points up (a fixed interpreter cost dominates the small
sizes). The machine is shared (2 cores, a training run beside it): the load average is recorded
with the numbers.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bench.env import FIGURES, RESULTS, machine_line, publish, pyplot, stamp
from bench.scale import fit_slope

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


#: points generated per chunk of ``synthetic_cell``: the generator's float64 temporaries stay at
#: ~100 MB whatever the scan size, so a 50 M point cell costs its 600 MB of float32 points and no more
CELL_CHUNK = 1_000_000


def cell_boxes(seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """The 12 boxes (centre, size) of the synthetic cell, metres, standing on z = 0."""
    rng = np.random.default_rng(seed)
    boxes = []
    for i in range(12):
        cx, cy = -7.5 + 5 * (i % 4), -5 + 5 * (i // 4)
        size = rng.uniform(0.3, 1.5, 3)
        boxes.append((np.array([cx, cy, size[2] / 2]), size))
    return boxes


def synthetic_cell(n: int, seed: int = 0):
    """(PointCloud of ``n`` points in metres, number of floor points): a 20 x 20 m floor (the first
    half of the points) and 12 boxes (the other half), 2 mm noise, generated in ``CELL_CHUNK``
    chunks straight into one float32 array.
    """
    from models.structures import PointCloud

    boxes = cell_boxes(seed)
    centres = np.stack([c for c, _ in boxes])
    sizes = np.stack([s for _, s in boxes])
    n_floor = n // 2
    pts = np.empty((n, 3), dtype=np.float32)
    for k, start in enumerate(range(0, n, CELL_CHUNK)):
        stop = min(start + CELL_CHUNK, n)
        rng = np.random.default_rng([seed, k])
        m = stop - start
        chunk = np.empty((m, 3))
        is_floor = np.arange(start, stop) < n_floor
        f = int(is_floor.sum())
        chunk[:f, :2] = rng.uniform(-10, 10, (f, 2))
        chunk[:f, 2] = 0.0
        b = m - f
        which = rng.integers(0, 12, b)
        u = rng.uniform(-0.5, 0.5, (b, 3))
        u[np.arange(b), rng.integers(0, 3, b)] = rng.choice([-0.5, 0.5], b)  # onto one face
        chunk[f:] = centres[which] + u * sizes[which]
        chunk += rng.normal(0, 0.002, (m, 3))
        pts[start:stop] = chunk
    return PointCloud(points=pts, units="m"), n_floor


def child_scan(n: int) -> dict:
    from models.pipeline import ReconstructOptions
    from models.scene.cleanup import SceneCleanConfig
    from models.scene.config import SceneConfig
    from models.scene.region import Ball
    from models.scene.run import prepare_scene

    cloud, n_floor = synthetic_cell(n)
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
    parts, report, _ = prepare_scene(cloud, options)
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
        "true_floor": n_floor,
        "gap": report["cluster"]["gap"],
    }


def child_rod(length: float) -> dict:
    import trimesh

    from models.baselines.implicit import hoppe_provider
    from models.data.sampling import surface_samples
    from models.meshing import is_watertight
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
    from models.pipeline import ReconstructOptions
    from models.reconstruct import reconstruct
    from models.scene.cleanup import SceneCleanConfig, clean_scene
    from models.scene.cluster import segment_objects
    from models.scene.config import SceneConfig
    from models.structures import Mesh

    rng = np.random.default_rng(seed)
    families = list(rng.choice(CHUNKY, size=int(rng.integers(3, 6)), replace=False))
    parts, part_of_face, scan = build_scene(families, seed)
    cloud = replace(scan.cloud, intensity=np.arange(len(scan.cloud), dtype=np.float32))
    t = time.perf_counter()
    cleaned, _ = clean_scene(cloud, SceneCleanConfig(remove_floor=True))
    objects, index, _report = segment_objects(cleaned)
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


#: scan slopes are also fitted from this size up: below it a fixed ~400 MB of interpreter and
#: imports and ~1 s of set-up dominate, and the slope over every size understates the growth
TAIL_FROM = 5_000_000


def summarise(scan: list[dict], rods: list[dict], sep: list[dict]) -> dict:
    """Fitted log-log slopes (seconds, peak RSS, working memory = peak minus the RSS before the
    stages) and the separation totals.
    """
    ok_scan = [r for r in scan if "error" not in r]
    tail = [r for r in ok_scan if r["points"] >= TAIL_FROM]
    ok_rods = [r for r in rods if "error" not in r]
    all_ious = [o["iou"] for s in sep for o in s["objects"] if o["iou"] is not None]

    def slopes(rows, x, prefix):
        xs = [r[x] for r in rows]
        return {
            f"{prefix}_seconds_slope": fit_slope(xs, [r["seconds"] for r in rows]),
            f"{prefix}_peak_slope": fit_slope(xs, [r["peak_rss"] for r in rows]),
            f"{prefix}_working_slope": fit_slope(xs, [max(r["peak_rss"] - r["rss_before"], 1) for r in rows]),
        }

    return {
        "scan_points_max": max((r["points"] for r in ok_scan), default=None),
        **slopes(ok_scan, "points", "scan"),
        **slopes(tail, "points", f"scan_from_{TAIL_FROM // 1_000_000}M"),
        "rod_length_max_mm": max((r["length_mm"] for r in ok_rods), default=None),
        **slopes(ok_rods, "length_mm", "tiling"),
        "separation_scenes": len(sep),
        "separation_count_right": f"{sum(s['count_right'] for s in sep)}/{len(sep)}",
        "separation_purity_min": min((s["purity_min"] for s in sep), default=None),
        "separation_floor_left_max": max((s["floor_share_left"] for s in sep), default=None),
        "iou_objects": len(all_ious),
        "iou_mean": float(np.mean(all_ious)) if all_ious else None,
        "iou_median": float(np.median(all_ious)) if all_ious else None,
        "iou_min": float(np.min(all_ious)) if all_ious else None,
    }


def plots(result: dict, figures: Path = FIGURES, stem: str = "scene_scale") -> list[Path]:
    """``<figures>/<stem>_loglog.png``: seconds and peak RSS against scan size and rod length,
    log-log, each line labelled with its fitted slope.
    """
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    scan = [r for r in result["scan"] if "error" not in r]
    rods = [r for r in result["tiling"] if "error" not in r]
    for ax, rows, x, label in (
        (axes[0], scan, "points", "scan points (roi + RANSAC floor + clustering, every point)"),
        (axes[1], rods, "length_mm", "rod length, mm (tiled, 2 mm detail, Hoppe provider)"),
    ):
        if not rows:
            continue
        xs = np.array([r[x] for r in rows], float)
        for key, style, name, scale in (
            ("seconds", "o-", "seconds", 1.0),
            ("peak_rss", "s--", "peak RSS, MB", 1e-6),
        ):
            ys = np.array([r[key] for r in rows], float) * scale
            k = fit_slope(xs, ys)
            ax.loglog(xs, ys, style, label=f"{name} (slope {k:.2f})" if k is not None else name)
        ax.set_xlabel(label, fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(
        f"bench/scene_scale.py on {machine_line(result['started']['machine'])}, "
        f"commit {result['started']['commit']}, load {result['started']['load_average'][0]}",
        fontsize=9,
    )
    figures.mkdir(parents=True, exist_ok=True)
    path = figures / f"{stem}_loglog.png"
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return [path]


def markdown(result: dict) -> str:
    """The three tables and the summary, as printed at the end of a run."""
    lines = [
        f"# scene scale on {machine_line(result['started']['machine'])}, "
        f"load {result['started']['load_average']}, mode {result.get('mode')}",
        "",
        "| points | scene stages s | peak RSS MB | RSS before MB | input MB | objects | floor removed / true |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in result["scan"]:
        if "error" in r:
            lines.append(f"| {r.get('scan')} | error: {r['error']} |")
            continue
        lines.append(
            f"| {r['points']:,} | {r['seconds']:.1f} | {r['peak_rss'] / 1e6:.0f} | {r['rss_before'] / 1e6:.0f} | "
            f"{r['input_bytes'] / 1e6:.0f} | {r['objects']} | {r['floor_removed']:,} / {r['true_floor']:,} |"
        )
    lines += [
        "",
        "| rod length mm | tiles (occupied) | seconds | peak RSS MB | faces | watertight |",
        "|---|---|---|---|---|---|",
    ]
    for r in result["tiling"]:
        if "error" in r:
            lines.append(f"| {r.get('rod')} | error: {r['error']} |")
            continue
        lines.append(
            f"| {r['length_mm']:.0f} | {r['tiles']} ({r['occupied_tiles']}) | {r['seconds']:.1f} | "
            f"{r['peak_rss'] / 1e6:.0f} | {r['faces']:,} | {r['watertight']} |"
        )
    lines += [
        "",
        "| seed | parts | found | purity min | floor left | IoU per object |",
        "|---|---|---|---|---|---|",
    ]
    for s in result["separation"]:
        ious = ", ".join(f"{o['family']} {o['iou']:.2f}" for o in s["objects"] if o["iou"] is not None)
        lines.append(
            f"| {s['seed']} | {s['true_objects']} | {s['found_objects']} | {s['purity_min']:.3f} | "
            f"{s['floor_share_left']:.4f} | {ious} |"
        )
    lines += ["", "summary: " + json.dumps(result["summary"])]
    return "\n".join(lines)


#: the full run's sizes, and the quick run's (``python -m bench scene_scale --quick``)
FULL = {
    "sizes": "1000000,2000000,5000000,10000000,20000000,50000000",
    "rods": "150,300,600,1200,2400",
    "scenes": 6,
}
QUICK = {"sizes": "100000,300000", "rods": "150,300", "scenes": 1}


def main(argv: list[str] | None = None) -> dict | None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help=f"small sizes: {QUICK}")
    parser.add_argument("--sizes", help=f"comma-separated scan sizes (default {FULL['sizes']})")
    parser.add_argument("--rods", help=f"comma-separated rod lengths in mm (default {FULL['rods']})")
    parser.add_argument(
        "--scenes", type=int, help=f"synthetic scenes for separation (default {FULL['scenes']})"
    )
    parser.add_argument("--out", type=Path, default=RESULTS / "scene_scale.json")
    parser.add_argument("--figures", type=Path, default=FIGURES)
    parser.add_argument("--plot", action="store_true", help="only redraw the figure from --out")
    args = parser.parse_args(argv)
    if args.plot:
        print(plots(json.loads(args.out.read_text()), args.figures, args.out.stem))
        return None
    preset = QUICK if args.quick else FULL
    sizes = args.sizes or preset["sizes"]
    rod_lengths = args.rods or preset["rods"]
    n_scenes = preset["scenes"] if args.scenes is None else args.scenes
    started = stamp()
    scan = []
    for n in (int(x) for x in sizes.split(",") if x):
        scan.append(_child("scan", n))
        print(f"scan {n:,}: {json.dumps(scan[-1])}", flush=True)
    rods = []
    for length in (float(x) for x in rod_lengths.split(",") if x):
        rods.append(_child("rod", length))
        print(f"rod {length:.0f} mm: {json.dumps(rods[-1])}", flush=True)
    sep = []
    for seed in range(n_scenes):
        sep.append(separation(seed))
        print(f"scene {seed}: {sep[-1]['found_objects']}/{sep[-1]['true_objects']} objects", flush=True)
    result = {
        "started": started,
        "finished": stamp(),
        "command": "python -m bench.scene_scale " + " ".join(argv if argv is not None else sys.argv[1:]),
        "scan": scan,
        "tiling": rods,
        "separation": sep,
        # flat, so the report's generic renderer shows every object's IoU as a table row
        "separation_objects": [{"seed": s["seed"], **o} for s in sep for o in s["objects"]],
        "summary": summarise(scan, rods, sep),
    }
    return publish(result, args, plots, markdown)


if __name__ == "__main__":
    main()
