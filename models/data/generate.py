"""Generate dataset shards: ``python -m models.data.generate --split train --count 2000 --out data/train``.

Part ``i`` of a split is family ``FAMILY_ORDER[i % len(FAMILY_ORDER)]`` (round-robin) with seed
``SPLIT_SEEDS[split] + i``; the ranges are a million apart, so splits never share a part. Runs on
``--workers`` processes (default 2, the machine's cores), prints progress to stderr, and resumes:
shards that already exist are skipped (shards are written atomically, so an existing one is
complete). ``--manifest FILE`` writes the split's manifest (seeds, parameters, content hashes)
after generation; the fixed test split's manifest is committed as ``models/data/test_manifest.json``.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import sys
import time
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from models.data.dataset import FORMAT_VERSION, PartSample, ScanArrays, content_hash, read_arrays, save_part
from models.data.parts import LEGACY_FAMILIES, make_part, params_dict, part_params
from models.data.sampling import NEAR_SIGMAS, occupancy_samples, surface_samples
from models.data.scanner import SCANNER_PRESETS, scan_mesh_detailed
from models.errors import InvalidInput
from models.versions import library_versions

#: first seed of each split; part i of a split has seed SPLIT_SEEDS[split] + i
SPLIT_SEEDS: dict[str, int] = {"train": 1_000_000, "val": 2_000_000, "test": 3_000_000}
#: families in round-robin order: the registry's thin-walled families, so the committed test
#: split's manifest stays valid when families are added (the grid prior draws from all of them)
FAMILY_ORDER: tuple[str, ...] = LEGACY_FAMILIES
#: the fixed test split: this many parts per family
TEST_PARTS_PER_FAMILY = 2


@dataclass(frozen=True)
class GenerateConfig:
    """What goes into each shard."""

    n_surface: int = 100_000
    """area-uniform surface samples with normals"""
    n_uniform: int = 50_000
    """occupancy samples uniform in the padded bounding box"""
    n_near: int = 50_000
    """occupancy samples near the surface, split between ``sigmas``"""
    sigmas: tuple[float, ...] = NEAR_SIGMAS
    """near-surface offset scales, fractions of the largest extent"""
    padding: float = 0.1
    """padding of the uniform box, fraction of the largest extent"""
    presets: tuple[str, ...] = tuple(SCANNER_PRESETS)
    """scanner presets to scan with"""
    scans_per_preset: int = 2
    """independent scans (new tripod positions) per preset"""


def part_of(split: str, index: int) -> tuple[str, int]:
    """(family, seed) of part ``index`` of ``split``."""
    if split not in SPLIT_SEEDS:
        raise InvalidInput(
            f"unknown split {split!r}", code="invalid_option", details={"valid": list(SPLIT_SEEDS)}
        )
    return FAMILY_ORDER[index % len(FAMILY_ORDER)], SPLIT_SEEDS[split] + index


def scan_seed(part_seed: int, preset: str, k: int) -> int:
    """Scanner seed of scan ``k`` with ``preset`` of a part (unique per part, preset, k)."""
    return part_seed * 1000 + list(SCANNER_PRESETS).index(preset) * 50 + k


def shard_name(split: str, index: int) -> str:
    family, _ = part_of(split, index)
    return f"{split}_{index:06d}_{family}.npz"


def make_sample(split: str, index: int, config: GenerateConfig = GenerateConfig()) -> PartSample:
    """Build every array of part ``index`` of ``split`` (deterministic)."""
    family, seed = part_of(split, index)
    mesh = make_part(family, seed)
    sp, sn = surface_samples(mesh, config.n_surface, seed * 1000 + 998)
    op, oi = occupancy_samples(
        mesh, config.n_uniform, config.n_near, config.sigmas, seed * 1000 + 999, config.padding
    )
    counts = [config.n_uniform] + [
        config.n_near // len(config.sigmas) + (1 if i < config.n_near % len(config.sigmas) else 0)
        for i in range(len(config.sigmas))
    ]
    scans: dict[str, list[ScanArrays]] = {}
    for preset in config.presets:
        lst = []
        for k in range(config.scans_per_preset):
            s = scan_seed(seed, preset, k)
            r = scan_mesh_detailed(mesh, preset, s, units="mm")
            # the virtual scanner records both for every cloud
            assert r.cloud.scan_index is not None and r.cloud.scanner_positions is not None
            lst.append(
                ScanArrays(
                    points=r.cloud.points,
                    scan_index=r.cloud.scan_index,
                    scanner_positions=r.cloud.scanner_positions,
                    is_outlier=r.is_outlier,
                    is_floor=r.is_floor,
                    normals=r.true_normals,
                    seed=s,
                )
            )
        scans[preset] = lst
    lo, hi = mesh.bounds
    return PartSample(
        family=family,
        seed=seed,
        split=split,
        index=index,
        params=mesh.metadata["params"],
        units="mm",
        bbox_min=lo,
        bbox_max=hi,
        mesh_vertices=np.asarray(mesh.vertices, dtype=np.float64),
        mesh_faces=np.asarray(mesh.faces, dtype=np.int32),
        surface_points=sp,
        surface_normals=sn,
        occ_points=op,
        occ_inside=oi,
        occ_counts=np.array(counts, dtype=np.int64),
        occ_sigmas=np.array(config.sigmas, dtype=np.float64),
        occ_padding=config.padding,
        scans=scans,
    )


def shard_is_complete(path: Path) -> bool:
    """True when ``path`` is a readable shard of the current format (cheap: zip directory only)."""
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
            if "format_version.npy" not in names or "scan_counts.npy" not in names:
                return False
            with z.open("format_version.npy") as f:
                return int(np.lib.format.read_array(f)) == FORMAT_VERSION
    except (OSError, zipfile.BadZipFile, ValueError):
        return False


def _work(job: tuple[str, int, str, GenerateConfig]) -> tuple[int, bool, float, str]:
    split, index, out, config = job
    t0 = time.perf_counter()
    try:
        save_part(make_sample(split, index, config), Path(out) / shard_name(split, index))
        return index, True, time.perf_counter() - t0, ""
    except Exception as e:  # noqa: BLE001 - one bad part must not stop a long run; it is reported
        return index, False, time.perf_counter() - t0, f"{type(e).__name__}: {e}"


def generate(
    split: str,
    count: int,
    out: Path,
    *,
    start: int = 0,
    workers: int = 2,
    config: GenerateConfig = GenerateConfig(),
) -> dict:
    """Write shards ``start .. start + count - 1`` of ``split`` into ``out``; returns a summary dict."""
    out.mkdir(parents=True, exist_ok=True)
    todo = [i for i in range(start, start + count) if not shard_is_complete(out / shard_name(split, i))]
    skipped = count - len(todo)
    t0 = time.perf_counter()
    done, failed = 0, []
    last_print = 0.0
    jobs = [(split, i, str(out), config) for i in todo]
    print(
        f"[{split}] {count} parts, {skipped} already there, {len(todo)} to make, {workers} workers",
        file=sys.stderr,
    )
    with mp.get_context("fork").Pool(workers) if workers > 1 else _Serial() as pool:
        for index, ok, _seconds, err in pool.imap_unordered(_work, jobs):
            done += 1
            if not ok:
                failed.append({"index": index, "error": err})
                print(f"[{split}] part {index} failed: {err}", file=sys.stderr)
            now = time.perf_counter()
            if now - last_print > 10 or done == len(jobs):
                rate = done / max(now - t0, 1e-9)
                eta = (len(jobs) - done) / max(rate, 1e-9)
                bar = "#" * int(30 * done / max(len(jobs), 1))
                print(
                    f"[{split}] [{bar:<30}] {done}/{len(jobs)} {60 * rate:.1f} parts/min ETA {eta / 60:.1f} min",
                    file=sys.stderr,
                    flush=True,
                )
                last_print = now
    return {"split": split, "made": done - len(failed), "skipped": skipped, "failed": failed,
            "seconds": time.perf_counter() - t0}  # fmt: skip


class _Serial:
    """A one-process stand-in for ``Pool`` (``--workers 1``)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        return None

    def imap_unordered(self, fn, jobs):
        return map(fn, jobs)


def write_manifest(
    split: str, count: int, out: Path, manifest: Path, config: GenerateConfig = GenerateConfig()
) -> dict:
    """Manifest of shards ``0 .. count - 1``: seeds, parameters, content and mesh hashes."""
    entries = []
    for i in range(count):
        family, seed = part_of(split, i)
        path = out / shard_name(split, i)
        a = read_arrays(path)
        mesh_hash = content_hash({"v": a["mesh_vertices"], "f": a["mesh_faces"]})
        entries.append(
            {
                "index": i,
                "family": family,
                "seed": seed,
                "file": path.name,
                "params": params_dict(part_params(family, seed)),
                "content_sha256": content_hash(a),
                "mesh_sha256": mesh_hash,
                "faces": int(len(a["mesh_faces"])),
                "bbox_min": [round(float(x), 4) for x in a["bbox_min"]],
                "bbox_max": [round(float(x), 4) for x in a["bbox_max"]],
            }
        )
    doc = {
        "format_version": FORMAT_VERSION,
        "split": split,
        "seed_base": SPLIT_SEEDS[split],
        "count": count,
        "families": list(FAMILY_ORDER),
        "config": asdict(config),
        "command": f"python -m models.data.generate --split {split} --count {count} --out DIR",
        "libraries": library_versions(),
        "hash_note": "content_sha256 hashes every array (key, dtype, shape, bytes) in key order; "
        "mesh_sha256 only mesh_vertices and mesh_faces. Ray casting (embree) may differ in the last "
        "bits across CPUs; the mesh hash is the portable check.",
        "parts": entries,
    }
    manifest.write_text(json.dumps(doc, indent=1) + "\n")
    return doc


def main(
    split: Annotated[str, typer.Option(help="train, val or test")],
    out: Annotated[Path, typer.Option(help="output folder for the shards")],
    count: Annotated[
        int, typer.Option(help="number of parts (0: the fixed size for test, else required)")
    ] = 0,
    start: Annotated[int, typer.Option(help="index of the first part")] = 0,
    workers: Annotated[int, typer.Option(help="worker processes")] = 2,
    manifest: Annotated[
        Path | None, typer.Option(help="write the split's manifest JSON here afterwards")
    ] = None,
) -> None:
    if count <= 0:
        if split != "test":
            raise typer.BadParameter("--count is required for train and val")
        count = TEST_PARTS_PER_FAMILY * len(FAMILY_ORDER)
    summary = generate(split, count, out, start=start, workers=workers)
    print(json.dumps({k: v for k, v in summary.items() if k != "failed"} | {"failed": len(summary["failed"])}),
          file=sys.stderr)  # fmt: skip
    if manifest is not None:
        write_manifest(split, start + count, out, manifest)
    if summary["failed"]:
        raise typer.Exit(code=1)


if __name__ == "__main__":
    typer.run(main)
