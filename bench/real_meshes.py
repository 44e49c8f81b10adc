"""Real part meshes scanned the way a factory's tripod scanner sees them: reconstruction quality.

    python -m bench.real_meshes --quick      # 3 meshes x 2 presets, classical methods: minutes
    python -m bench.real_meshes              # 16 meshes x 10 presets, every registered method
    python -m bench.real_meshes --methods poisson,implicit-hoppe --presets tripod-2
    python -m bench.real_meshes --shard 0/2 & python -m bench.real_meshes --shard 1/2 & wait

Inputs. The meshes of ``bench/data/real_meshes.json``: T-LESS objects, machined parts, ABC CAD
parts and the fandisk, each with its source, licence and SHA-256 (checked before use). Files whose
licence allows it are copied into ``bench/data/meshes/``; the others are read from the shared data
folder (``--data-root``, default ``../shared/data``); a mesh that is in neither place is skipped
and counted in the result. Each mesh is scaled so that its longest side is ``size_m`` (0.15-1 m,
the parts a tripod scanner is used on) and stood on the floor (z = 0), then scanned in metres by
``models.data.scanner`` with the presets of ``REAL_PRESETS``: ranging noise of 0.5 or 1 mm (not a
share of the part's size: a scanner's noise does not shrink with the part), 1-4 stations looking
down 15-35 degrees, 1-3 % outliers, 30k points (3k for ``sparse``). Every preset is run with the
scanner poses and again without them (``<preset>, no poses``: the positions and scan index
dropped, as in a bare XYZ export).

Every method runs with the product's defaults (``refine=auto``: learned methods refine onto the
scan, classical ones do not). Scored like the synthetic split (``bench.quality``: same pipeline,
same metrics, same row cache machinery): unit-cube metrics of the reference plus F-score at 1/1.5/2 cm in metres. Writes
``bench/results/real_meshes.json`` and ``docs/figures/real_meshes_bars.png``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench.env import FIGURES, RESULTS, ROOT, publish, resolve_device
from bench.quality import Case as QualityCase
from bench.quality import (
    QualityConfig,
    RowCache,
    _csv,
    evaluate,
    markdown,
    parse_shard,
    plots,
)
from models.data.scanner import ScannerConfig
from models.structures import Mesh, PointCloud

MANIFEST = ROOT / "bench" / "data" / "real_meshes.json"
IN_REPO = ROOT / "bench" / "data"
DATA_ROOT = ROOT.parent / "shared" / "data"
OUT = RESULTS / "real_meshes.json"
ROW_CACHE = RESULTS / "cache" / "real_meshes"


@dataclass(frozen=True)
class RealPreset:
    """A scanner setting of the real-mesh set and the point budget of its clouds."""

    scanner: ScannerConfig
    max_points: int


def _scanner(views: int, noise_mm: float, outliers: float) -> ScannerConfig:
    return ScannerConfig(
        views=views,
        sigma_m=noise_mm / 1000.0,
        sigma_per_m=0.0,
        elevation_deg=(15.0, 35.0),
        outlier_share=outliers,
    )


#: the scanner settings that match real tripod scanners on 0.15-1 m parts
REAL_PRESETS: dict[str, RealPreset] = {
    "tripod-2": RealPreset(_scanner(2, 1.0, 0.01), 30_000),
    "tripod-4": RealPreset(_scanner(4, 0.5, 0.01), 30_000),
    "single-view": RealPreset(_scanner(1, 1.0, 0.01), 30_000),
    "sparse": RealPreset(_scanner(2, 1.0, 0.01), 3_000),
    "outliers": RealPreset(_scanner(2, 0.5, 0.03), 30_000),
}
NO_POSES = ", no poses"


def load_manifest(path: Path = MANIFEST) -> list[dict]:
    return json.loads(Path(path).read_text())["meshes"]


def mesh_file(entry: dict, data_root: Path = DATA_ROOT) -> Path | None:
    """The copy in the repo when there is one, else the shared data folder's; None when neither
    exists. Raises ValueError when the file's SHA-256 is not the manifest's.
    """
    for folder in (IN_REPO, Path(data_root)):
        path = folder / entry["path"]
        if path.is_file():
            digest = hashlib.sha256(path.read_bytes()).hexdigest()
            if digest != entry["sha256"]:
                raise ValueError(f"{path}: SHA-256 {digest} is not the manifest's {entry['sha256']}")
            return path
    return None


def reference_mesh(entry: dict, path: Path):
    """The part as a trimesh in metres, longest side ``size_m``, centred in x/y, base at z = 0."""
    import trimesh

    from models.io import read_mesh

    mesh = read_mesh(path)
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
    lo, hi = tm.bounds
    tm.apply_translation([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    tm.apply_scale(entry["size_m"] / float(np.max(hi - lo)))
    return tm


def scan_seed(name: str, preset: str) -> int:
    """A fixed seed per (mesh, preset): the same cloud on every machine and run."""
    return zlib.crc32(f"{name}|{preset}".encode())


def scan_case(entry: dict, tm, preset: str, poses: bool) -> QualityCase:
    """One input: the mesh scanned with ``preset`` (same scan with and without poses)."""
    from models.data.scanner import scan_mesh_detailed

    spec = REAL_PRESETS[preset]
    seed = scan_seed(entry["name"], preset)
    cloud = scan_mesh_detailed(tm, spec.scanner, seed, units="m").cloud
    if len(cloud) > spec.max_points:
        pick = np.random.default_rng(seed).choice(len(cloud), spec.max_points, replace=False)
        cloud = cloud.select(np.sort(pick))
    if not poses:
        cloud = PointCloud(points=cloud.points, units="m", source_format="virtual-scanner", meta=cloud.meta)
    reference = Mesh.from_trimesh(tm, units="m")
    group = preset if poses else preset + NO_POSES
    return QualityCase(entry["name"], group, entry["family"], cloud, reference)


def real_cases(
    meshes: tuple[str, ...] | None = None,
    presets: tuple[str, ...] = tuple(REAL_PRESETS),
    poses: tuple[bool, ...] = (True, False),
    data_root: Path = DATA_ROOT,
    manifest: Path = MANIFEST,
) -> tuple[list[QualityCase], list[str]]:
    """(cases ordered mesh-major, names of the manifest's meshes that were not found)."""
    cases, missing = [], []
    for entry in load_manifest(manifest):
        if meshes is not None and entry["name"] not in meshes:
            continue
        path = mesh_file(entry, data_root)
        if path is None:
            missing.append(entry["name"])
            continue
        tm = reference_mesh(entry, path)
        for preset in presets:
            for with_poses in poses:
                cases.append(scan_case(entry, tm, preset, with_poses))
    return cases, missing


#: quick: three meshes of different character, two presets, the classical methods
QUICK_MESHES = ("obj_06", "plate_holes", "abc5")
QUICK_PRESETS = ("tripod-2", "single-view")


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 meshes x 2 presets, 64^3, classical methods")
    parser.add_argument("--meshes", help="comma-separated mesh names of the manifest (default: all)")
    parser.add_argument("--presets", help=f"comma-separated presets of {', '.join(REAL_PRESETS)}")
    parser.add_argument("--poses", choices=("both", "with", "without"), default="both")
    parser.add_argument("--methods", help="comma-separated method names (default: every registered one)")
    parser.add_argument(
        "--sight-lines", help="comma-separated sight-lines modes (auto | off), each run (default: auto)"
    )
    parser.add_argument("--sight-methods", help="comma-separated methods the --sight-lines modes apply to")
    parser.add_argument("--every", type=int, default=1, help="keep every n-th input of the ordered list")
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--metric-points", type=int, default=100_000)
    parser.add_argument("--device", default="auto", help="cpu | cuda | auto")
    parser.add_argument("--data-root", type=Path, default=DATA_ROOT, help="the shared data folder")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--figures", type=Path, default=FIGURES)
    parser.add_argument("--shard", help="i/n: measure every n-th input from the i-th into the cache only")
    parser.add_argument("--fresh", action="store_true", help="measure every row again")
    parser.add_argument("--cache", type=Path, default=ROW_CACHE, help="folder of cached rows")
    args = parser.parse_args(argv)
    shard = parse_shard(parser, args.shard)
    meshes = _csv(args.meshes) or (QUICK_MESHES if args.quick else None)
    presets = _csv(args.presets) or (QUICK_PRESETS if args.quick else tuple(REAL_PRESETS))
    unknown = [p for p in presets if p not in REAL_PRESETS]
    if unknown:
        parser.error(f"unknown presets {unknown}; known: {list(REAL_PRESETS)}")
    methods = _csv(args.methods) or (("poisson", "implicit-hoppe") if args.quick else None)
    poses = {"both": (True, False), "with": (True,), "without": (False,)}[args.poses]
    config = QualityConfig(
        parts=(),
        presets=presets,
        methods=methods,
        samples=False,
        resolution=64 if args.quick else args.resolution,
        metric_points=10_000 if args.quick else args.metric_points,
        device=resolve_device(args.device),
        max_points=None,
        refine=("auto",),
        sight_lines=_csv(args.sight_lines) or ("auto",),
        sight_methods=_csv(args.sight_methods),
    )
    cases, missing = real_cases(meshes, presets, poses, args.data_root)
    if not cases:
        parser.error(f"no mesh of the manifest was found (looked in {IN_REPO} and {args.data_root})")
    name = "rows" if shard == (0, 1) else f"shard-{shard[0]}-of-{shard[1]}"
    cache = RowCache(args.cache, config, name, read=not args.fresh)
    result = evaluate(config, cache=cache, shard=shard, every=args.every, cases=cases, bench="real_meshes")
    result["config"].update(
        meshes=sorted({c.name for c in cases}),
        missing_meshes=missing,
        poses=args.poses,
        presets={p: {"max_points": REAL_PRESETS[p].max_points, **_preset_facts(p)} for p in presets},
    )
    result["convention"] = (
        "reference metrics in the unit cube of the reference (lengths / its longest bbox side, F at "
        "0.5/1/2 %); F at 1/1.5/2 cm in metres (parts 0.15-1 m); fidelity = share of input points "
        "within 1 % of the scan's bbox diagonal"
    )
    if shard != (0, 1):
        print(
            f"shard {args.shard}: {len(result['rows'])} rows in {args.cache} (run without --shard to publish)"
        )
        return result
    return publish(result, args, plots, markdown)


def _preset_facts(preset: str) -> dict:
    s = REAL_PRESETS[preset].scanner
    return {"views": s.views, "noise_mm": s.sigma_m * 1000, "outliers": s.outlier_share}


if __name__ == "__main__":
    main()
