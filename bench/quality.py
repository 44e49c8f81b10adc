"""Every registered method on the same inputs, through the same pipeline: reconstruction quality.

    python -m bench.quality --quick          # a few minutes on 2 cores: 2 parts, 5 presets, samples
    python -m bench.quality                  # full: one part per family (16 parts) x 5 presets + samples
    python -m bench.quality --parts all      # the whole test split (32 parts)
    python -m bench.quality --methods poisson,alpha --parts 0,1 --presets clean

Inputs (the same cloud for every method):

- **synthetic test split**: the parts of ``models/data/test_manifest.json``; each part's first
  scan (``k = 0``) with every scanner preset of ``models.data.scanner.SCANNER_PRESETS``. The shard
  in ``data/test/`` is read when present; otherwise part and scan are regenerated
  deterministically (``make_part(family, seed)`` and ``scan_mesh_detailed`` with the split's scan
  seed), so the bench runs on a fresh checkout. Floor returns (only the ``noisy`` preset has
  them) are removed with the scanner's ground-truth flags: floor removal is the scene stage's job
  (``bench/scene_scale.py``), and here only the reconstruction is compared. Outliers stay in.
  Millimetres; reference = the part's CAD mesh.
- **T-LESS obj_06** (``samples/4096_obj_06.pcd``, 4096 points sampled from the object, millimetres,
  normals dropped so every method works from points alone) against its CAD mesh
  ``samples/obj_06.stl``.
- **milk.pcd** (``samples/milk.pcd``, a real one-view Kinect scan in metres): no reference exists,
  so only input fidelity, watertightness and components are reported.

Every (input, method) goes through ``models.reconstruct.reconstruct`` with ``options.reference``, so
loading, cleaning, normalising, normals, metrics and their sampling are identical. Conventions:
``reference`` metrics in the Occupancy Networks unit cube (lengths divided by the reference's
longest bounding-box side; F-score at 0.5/1/2 % of it), ``reference_metric`` in real units for
scans whose units are known (F-score at 1/1.5/2 cm: the paper's Table 5), input fidelity as the
share of input points within 1 % of the scan's bounding-box diagonal of the mesh, and its mean
distance as a share of that diagonal. Seconds are wall seconds of the whole ``reconstruct`` call
on this (shared) machine: compare methods within one run only.

A full run takes hours on 2 cores, so it is resumable and can be split: every finished row is
appended to ``bench/results/cache/quality/*.jsonl`` under a key made of the input, the method,
the settings, ``bench.env.code_fingerprint()`` (the code and weights under ``models/``) and the
library versions (``models.versions``), and a
rerun reuses the rows whose key matches instead of measuring them again (``--fresh`` ignores
them). ``--shard i/n`` measures only every n-th input (from the i-th) and writes no result, so
two processes can share the work and a last unsharded run assembles the JSON:

    python -m bench.quality --shard 0/2 & python -m bench.quality --shard 1/2 & wait
    python -m bench.quality                  # every row is cached now: it only publishes

Learned methods load their weights from ``models/weights/``; when they are absent the row says
``weights unavailable`` and carries no number. Any other typed failure is recorded with its
code. Writes ``bench/results/quality.json`` (``--out``), plots ``docs/figures/quality_bars.png``
and prints the tables.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from bench.env import FIGURES, RESULTS, ROOT, code_fingerprint, publish, pyplot, resolve_device, stamp
from models.data.generate import part_of, scan_seed
from models.data.scanner import SCANNER_PRESETS
from models.errors import C2R3DError, WeightsUnavailable
from models.metrics.solidity import HOLLOW_VOLUME_RATIO
from models.structures import Mesh, PointCloud

MANIFEST = ROOT / "models" / "data" / "test_manifest.json"
TEST_DIR = ROOT / "data" / "test"
SAMPLES = ROOT / "samples"
OUT = RESULTS / "quality.json"
#: rows of finished (input, method) pairs, for resuming and sharding (git-ignored)
ROW_CACHE = RESULTS / "cache" / "quality"

#: row key -> (where in ``ReconstructionResult.metrics``, key there)
METRIC_KEYS: dict[str, tuple[str, str]] = {
    "cd_l1": ("reference", "chamfer_l1"),
    "cd_l2": ("reference", "chamfer_l2"),
    "f@0.5%": ("reference", "fscore@0.005"),
    "f@1%": ("reference", "fscore@0.01"),
    "f@2%": ("reference", "fscore@0.02"),
    "nc": ("reference", "normal_consistency"),
    "iou": ("reference", "iou"),
    "f@1cm": ("reference_metric", "fscore@1cm"),
    "f@1.5cm": ("reference_metric", "fscore@1.5cm"),
    "f@2cm": ("reference_metric", "fscore@2cm"),
    "fidelity@1%diag": ("input_fidelity", "share_within@1%diag"),
    "volume_ratio": ("reference_solidity", "volume_ratio"),
    "shell_rel": ("solidity", "shell_thickness_relative"),
}
#: columns of the per-input tables, in order (labels as printed)
TABLE_COLUMNS = (
    "cd_l1",
    "cd_l2",
    "f@0.5%",
    "f@1%",
    "f@2%",
    "f@1cm",
    "f@1.5cm",
    "f@2cm",
    "nc",
    "iou",
    "hollow",
    "volume_ratio",
    "genus_ok",
    "unseen_r@1%",
    "watertight",
    "components",
    "fidelity@1%diag",
    "fidelity_mean",
    "seconds",
)
#: lower is better for these (the plots say so)
LOWER_IS_BETTER = {"cd_l1", "cd_l2", "seconds", "components", "fidelity_mean", "hollow"}


@dataclass(frozen=True)
class QualityConfig:
    """Which inputs and methods one run covers."""

    parts: tuple[int, ...] | None = None
    """test-split part indices (manifest order); None: every part of the manifest"""
    presets: tuple[str, ...] = tuple(SCANNER_PRESETS)
    """scanner presets (each part's first scan with each)"""
    methods: tuple[str, ...] | None = None
    """method names; None: every registered method (``models.pipeline.available_methods``)"""
    samples: bool = True
    """also the real samples (T-LESS obj_06 vs CAD, milk.pcd fidelity)"""
    rescan: bool = False
    """scan the test parts again instead of reading the stored scans (the same scans, plus the
    sweeps' no-return directions, which the stored scans do not keep)"""
    resolution: int = 128
    """marching-cubes resolution / Poisson depth 2^d, the same for every method"""
    metric_points: int = 100_000
    """surface samples per mesh for the reference metrics (and IoU query points)"""
    device: str = "cpu"
    """torch device of the learned methods (``--device auto`` picks cuda when present)"""
    max_points: int | None = 200_000
    """the pipeline's seeded subsample cap (its default); the same cloud reaches every method"""
    refine: tuple[str, ...] = ("off",)
    """``ReconstructOptions.refine`` modes: every method runs once per mode (rows say which)"""
    views: tuple[int | None, ...] = (None,)
    """``ReconstructOptions.views`` for the learned methods, each run once per entry (None: the
    method's default); classical methods run once, unlabelled"""
    anchor: tuple[str, ...] = ("auto",)
    """``ReconstructOptions.anchor`` modes for the learned methods, each run once per entry (rows
    of a mode other than the default ``auto`` say ``+anchor-<mode>``)"""
    sight_lines: tuple[str, ...] = ("auto",)
    """``ReconstructOptions.sight_lines`` modes for the methods that take lines of sight, each run
    once per entry (rows of ``off`` say ``+sight-off``)"""
    sight_methods: tuple[str, ...] | None = None
    """the methods ``sight_lines`` modes apply to (None: every method that takes lines of sight);
    the others run with the product's ``auto``"""
    split: str = "test"
    """synthetic split: ``test`` (the manifest's parts) or ``val`` (for choosing settings without
    looking at the test split; shards in ``data/val`` or regenerated)"""


#: quick: two families of different character (plate, gear), every preset, at most 8000 points
#: per scan, coarser grid and metric sampling; sized for a few minutes on 2 shared cores
#: quick: the default, the solid release and the classical baselines on two parts and two presets;
#: the paper's networks (about a minute a row on a CPU) are ``bench.quality_network``'s
QUICK_METHODS = ("grid-prior", "grid-prior-solid", "implicit-hoppe", "poisson", "ball-pivoting")
QUICK = QualityConfig(
    parts=(0, 9),
    presets=("tripod-2-views", "single-view"),
    methods=QUICK_METHODS,
    resolution=64,
    metric_points=10_000,
    max_points=8_000,
)
#: full: the manifest's first 16 parts, one of each family (the whole split doubles the hours
#: and adds no family; ``--parts all`` runs it)
FULL = QualityConfig(parts=tuple(range(16)))


@dataclass(frozen=True)
class Case:
    """One input: a cloud and (optionally) the surface it was taken from."""

    name: str
    group: str
    """the table it belongs to: a scanner preset, or a sample's name"""
    family: str
    cloud: PointCloud
    reference: Mesh | None


def _manifest_parts(indices: tuple[int, ...] | None, split: str = "test") -> list[dict]:
    if split != "test":  # no manifest: the generator's own numbering and names
        from models.data.generate import shard_name

        return [
            {"index": i, "file": shard_name(split, i)} for i in (range(16) if indices is None else indices)
        ]
    parts = json.loads(MANIFEST.read_text())["parts"]
    if indices is None:
        return parts
    by_index = {p["index"]: p for p in parts}
    return [by_index[i] for i in indices]


def _scan_cloud(points, scan_index, positions, is_floor, seed: int, no_returns=None) -> PointCloud:
    keep = ~np.asarray(is_floor, bool)
    return PointCloud(
        points=np.asarray(points, np.float32)[keep],
        units="mm",
        scanner_positions=np.asarray(positions, np.float32),
        scan_index=np.asarray(scan_index, np.int32)[keep],
        source_format="virtual-scanner",
        meta={"seed": int(seed), "no_return_model": "spherical"},
        no_return_directions=None if no_returns is None else no_returns[0],
        no_return_scan_index=None if no_returns is None else no_returns[1],
    )


def synthetic_cases(config: QualityConfig) -> list[Case]:
    """The split's inputs (shards when present, regenerated otherwise; see the docstring)."""
    from models.data.dataset import load_part
    from models.data.parts import make_part
    from models.data.scanner import scan_mesh_detailed

    cases = []
    folder = TEST_DIR if config.split == "test" else ROOT / "data" / config.split
    for entry in _manifest_parts(config.parts, config.split):
        family, seed = part_of(config.split, entry["index"])
        shard = folder / entry["file"]
        name = f"{entry['index']:02d} {family}"
        if shard.exists() and not config.rescan:
            ps = load_part(shard)
            reference = Mesh(
                np.asarray(ps.mesh_vertices, np.float64), np.asarray(ps.mesh_faces, np.int64), units="mm"
            )
            for preset in config.presets:
                s = ps.scans[preset][0]
                cloud = _scan_cloud(s.points, s.scan_index, s.scanner_positions, s.is_floor, s.seed)
                cases.append(Case(name, preset, family, cloud, reference))
            continue
        mesh = make_part(family, seed)
        reference = Mesh.from_trimesh(mesh, units="mm")
        for preset in config.presets:
            s = scan_seed(seed, preset, 0)
            r = scan_mesh_detailed(mesh, preset, s, units="mm")
            c = r.cloud
            cases.append(
                Case(
                    name,
                    preset,
                    family,
                    _scan_cloud(
                        c.points,
                        c.scan_index,
                        c.scanner_positions,
                        r.is_floor,
                        s,
                        (c.no_return_directions, c.no_return_scan_index),
                    ),
                    reference,
                )
            )
    return cases


def sample_cases() -> list[Case]:
    """T-LESS obj_06 against its CAD mesh, and the milk carton scan without a reference."""
    from models.io import read_cloud, read_mesh

    tless = read_cloud(SAMPLES / "4096_obj_06.pcd", units="mm")
    cad = read_mesh(SAMPLES / "obj_06.stl", units="mm")
    milk = read_cloud(SAMPLES / "milk.pcd")
    return [
        Case("T-LESS obj_06 (4096 pts)", "T-LESS obj_06 vs CAD", "t-less", replace(tless, normals=None), cad),
        Case(
            "milk.pcd (Kinect, 1 view)", "milk.pcd (no reference)", "milk", replace(milk, normals=None), None
        ),
    ]


def _method_names(config: QualityConfig) -> list[str]:
    from models.pipeline import available_methods

    registered = [m.name for m in available_methods()]
    if config.methods is None:
        return registered
    return list(config.methods)


def row_label(
    method: str, refine: str = "off", views: int | None = None, anchor: str = "auto", sight: str = "auto"
) -> str:
    """How a run is named in the rows: ``<method>[+refine][+views<n>][+anchor-<mode>]``, by the
    refine mode that runs (``auto`` is ``+refine`` for a learned method, nothing for a classical
    one); the anchor mode only when not the default ``auto``.
    """
    from models.pipeline import get_method, resolved_refine

    refined = resolved_refine(refine, get_method(method)) == "observed"
    return (
        method
        + ("+refine" if refined else "")
        + ("" if views is None else f"+views{views}")
        + ("" if anchor == "auto" else f"+anchor-{anchor}")
        + ("" if sight == "auto" else f"+sight-{sight}")
    )


def run_case(
    case: Case,
    method: str,
    config: QualityConfig,
    refine: str = "off",
    views: int | None = None,
    anchor: str = "auto",
    sight: str = "auto",
    method_values: dict | None = None,
) -> dict:
    """One (input, method[, refine mode, views, anchor mode, sight-lines mode]): a row with every
    metric, or with ``status`` saying why there is none; its method is labelled by ``row_label``.
    ``method_values``: further ``ReconstructOptions`` fields (method options), recorded in the row.
    """
    from models.pipeline import ReconstructOptions, get_method
    from models.reconstruct import reconstruct

    row: dict = {
        "case": case.name,
        "group": case.group,
        "family": case.family,
        "method": row_label(method, refine, views, anchor, sight),
        "learned": get_method(method).learned,
        "points": len(case.cloud),
        "units": case.cloud.units,
    }
    options = ReconstructOptions(
        method=method,
        resolution=config.resolution,
        reference=case.reference,
        metric_points=config.metric_points,
        device=config.device,
        max_points=config.max_points,
        refine=refine,
        views=views,
        anchor=anchor,
        sight_lines=sight,
        **(method_values or {}),
    )
    row.update(method_values or {})
    t0 = time.perf_counter()
    try:
        result = reconstruct(case.cloud, options)
    except WeightsUnavailable as exc:
        row.update(status="weights unavailable", detail=str(exc)[:200])
        return row
    except C2R3DError as exc:
        row.update(status=f"failed: {exc.code}", detail=str(exc)[:200], seconds=time.perf_counter() - t0)
        return row
    m = result.metrics
    row["status"] = "ok"
    row["seconds"] = m["timings"]["total"]
    row["reconstruct_seconds"] = m["timings"]["reconstruct"]
    row["watertight"] = bool(m["mesh"]["watertight"])
    row["components"] = int(m["mesh"]["components"])
    row["faces"] = int(m["mesh"]["faces"])
    row["used_points"] = int(m["used_points"])
    for key, (section, name) in METRIC_KEYS.items():
        value = m.get(section, {}).get(name)
        row[key] = None if value is None else float(value)
    anchor_report = m.get("inference", {}).get("anchor")
    if anchor_report is not None:
        row["anchored"] = bool(anchor_report["anchored"])
    support_report = m.get("inference", {}).get("support")
    if support_report is not None:
        row["support_plane"] = bool(support_report["applied"])
    sight_report = m.get("sight_lines", {})
    row["sight_used"] = bool(sight_report.get("used"))
    for key in ("removed_share", "removed_face_share", "free_queries", "queries", "seconds"):
        if key in sight_report:
            row[f"sight_{key}"] = sight_report[key]
    solid = m.get("reference_solidity", {})
    if solid.get("volume_ratio") is not None:
        # as 0/1 so that the mean over inputs is the hollow share
        row["hollow"] = float(solid["volume_ratio"] < HOLLOW_VOLUME_RATIO)
    row["genus"] = solid.get("genus")
    row["reference_genus"] = solid.get("reference_genus")
    if solid.get("genus_error") is not None:
        row["genus_ok"] = float(abs(solid["genus_error"]) <= 2)
    elif solid.get("reference_genus") is not None:
        row["genus_ok"] = 0.0  # no single closed surface where the part has one
    for part in ("seen", "unseen"):
        block = solid.get(f"completeness_{part}") or {}
        if "recall@0.01" in block:
            row[f"{part}_r@1%"] = float(block["recall@0.01"])
    fid = m["input_fidelity"]
    diag = fid["taus"]["1%diag"] / 0.01
    row["fidelity_mean"] = float(fid["mean"]) / diag if diag > 0 else None
    return row


def _mean(values) -> float | None:
    v = [float(x) for x in values if x is not None]
    return float(np.mean(v)) if v else None


def summarise(rows: list[dict], key: str) -> dict:
    """``{group value: {method: {metric: mean, "ok": n, "runs": n, "status": ...}}}`` over ``key``
    (``group`` or ``family``); means over the rows that produced a mesh.
    """
    out: dict = {}
    for r in rows:
        out.setdefault(r[key], {}).setdefault(r["method"], []).append(r)
    summary: dict = {}
    for g, by_method in out.items():
        summary[g] = {}
        for method, rs in by_method.items():
            ok = [r for r in rs if r["status"] == "ok"]
            entry: dict = {"runs": len(rs), "ok": len(ok)}
            if not ok:
                entry["status"] = rs[0]["status"]
            else:
                for col in TABLE_COLUMNS:
                    entry[col] = _mean([float(r[col]) if r.get(col) is not None else None for r in ok])
                failed = sorted({r["status"] for r in rs if r["status"] != "ok"})
                if failed:
                    entry["status"] = ", ".join(failed)
            summary[g][method] = entry
    return summary


class RowCache:
    """Finished rows on disk, keyed by input, method, settings and code (see the module docstring).

    One JSON line per row in ``<folder>/<name>.jsonl``; every ``*.jsonl`` of the folder is read, so
    shards writing their own files share one cache. A torn last line (a killed run) is skipped.
    """

    def __init__(self, folder: Path, config: QualityConfig, name: str = "rows", *, read: bool = True):
        self.folder, self.path = folder, folder / f"{name}.jsonl"
        settings = {k: getattr(config, k) for k in ("resolution", "metric_points", "device", "max_points")}
        if config.split != "test":  # keys of test-split rows stay as they were
            settings["split"] = config.split
        from models.versions import library_versions

        # a row measured with other library versions is measured again (open3d, trimesh, torch, ...)
        fingerprint = {"code": code_fingerprint(), "libraries": library_versions(), **settings}
        self.prefix = json.dumps(fingerprint, sort_keys=True)
        self.rows: dict[str, dict] = {}
        for file in sorted(folder.glob("*.jsonl")) if folder.is_dir() and read else []:
            for line in file.read_text().splitlines():
                try:
                    entry = json.loads(line)
                except json.JSONDecodeError:
                    continue
                self.rows[entry["key"]] = entry["row"]

    def key(self, case: Case, method: str) -> str:
        """``method``: as labelled in the rows (``row_label``)."""
        return f"{self.prefix}|{case.group}|{case.name}|{method}"

    def get(self, case: Case, method: str) -> dict | None:
        return self.rows.get(self.key(case, method))

    def put(self, case: Case, method: str, row: dict) -> None:
        key = self.key(case, method)
        self.rows[key] = row
        self.folder.mkdir(parents=True, exist_ok=True)
        with self.path.open("a") as f:  # one write per line: a kill loses at most the line in flight
            f.write(json.dumps({"key": key, "row": row}, default=float) + "\n")


def _default_views() -> int | None:
    """The learned methods' own view count (what ``views: None`` rows ran with)."""
    try:
        from models.nets.occupancy_method import InferenceConfig
    except ImportError:  # no torch: no learned method ran
        return None
    return InferenceConfig().views


def _sight_modes_apply(method: str, config: QualityConfig) -> bool:
    from models.pipeline import get_method

    chosen = config.sight_methods is None or method in config.sight_methods
    return chosen and get_method(method).uses_sight_lines


def evaluate(
    config: QualityConfig,
    progress=print,
    cache: RowCache | None = None,
    shard: tuple[int, int] = (0, 1),
    every: int = 1,
    cases: list[Case] | None = None,
    bench: str = "quality",
) -> dict:
    """Run every method on every input of ``config`` (rows found in ``cache`` are reused, new
    ones added to it); ``every`` keeps every n-th input of the ordered list (a smaller set that
    still spans every part and preset), then ``shard`` (i, n) takes every n-th of those from the
    i-th. ``cases``: other inputs than the synthetic split and the samples (another bench's set,
    named by ``bench`` in the payload). The JSON payload (rows + summaries).
    """
    t0 = time.perf_counter()
    run_stamp = stamp()
    methods = _method_names(config)
    if cases is None:
        cases = synthetic_cases(config) + (sample_cases() if config.samples else [])
    cases = cases[::every]
    index, count = shard
    cases = cases[index::count]
    rows = []
    reused = 0
    from models.pipeline import get_method

    runs = [
        (m, r, v, a, s)
        for m in methods
        for r in config.refine
        for v in (config.views if get_method(m).learned else (None,))
        for a in (config.anchor if get_method(m).learned else ("auto",))
        for s in (config.sight_lines if _sight_modes_apply(m, config) else ("auto",))
    ]
    for case in cases:
        for method, refine, views, anchor, sight in runs:
            label = row_label(method, refine, views, anchor, sight)
            row = cache.get(case, label) if cache is not None else None
            if row is not None:
                rows.append(row)
                reused += 1
                continue
            row = run_case(case, method, config, refine, views, anchor, sight)
            if cache is not None:
                cache.put(case, label, row)
            rows.append(row)
            progress(
                f"{case.group:<22} {case.name:<28} {label:<24} {row['status']:<20} "
                + (f"{row['seconds']:6.1f} s " if row["status"] == "ok" else "")
                + (f"F@1%={row['f@1%']:.3f}" if row.get("f@1%") is not None else "")
            )
    return {
        "bench": bench,
        **run_stamp,
        "load_average_after": stamp()["load_average"],
        "wall_seconds": time.perf_counter() - t0,
        "reused_rows": reused,
        "config": {
            "parts": list(config.parts) if config.parts is not None else "all",
            "presets": list(config.presets),
            "methods": methods,
            "samples": config.samples,
            "resolution": config.resolution,
            "metric_points": config.metric_points,
            "device": config.device,
            "max_points": config.max_points,
            "refine": list(config.refine),
            "every": every,
            "views": list(config.views),
            "default_views": _default_views(),
            "anchor": list(config.anchor),
            "sight_lines": list(config.sight_lines),
            "sight_methods": None if config.sight_methods is None else list(config.sight_methods),
            "split": config.split,
        },
        "convention": (
            "reference metrics in the unit cube of the reference (Occupancy Networks: lengths / the "
            "reference's longest bbox side, F at 0.5/1/2 %); F at 1/1.5/2 cm in real units (scans in mm); "
            "fidelity = share of input points within 1 % of the scan's bbox diagonal, mean distance / diagonal"
        ),
        "baseline": "screened Poisson (poisson) is the baseline every method is compared with, same inputs, same run",
        "rows": rows,
        "overall": summarise([{**r, "all": "all inputs"} for r in rows], "all")["all inputs"] if rows else {},
        "by_group": summarise(rows, "group"),
        "by_family": summarise(rows, "family"),
    }


def _fmt(value, col: str) -> str:
    if value is None:
        return "–"
    if col in ("cd_l1", "cd_l2"):
        return f"{value:.2e}" if col == "cd_l2" else f"{value:.4f}"
    if col == "seconds":
        return f"{value:.1f}"
    if col == "components":
        return f"{value:.1f}"
    if col == "fidelity_mean":
        return f"{value:.4f}"
    return f"{value:.3f}"


def group_table(entries: dict, columns: tuple[str, ...] = TABLE_COLUMNS) -> str:
    """Markdown table: one row per method of one ``by_group`` / ``by_family`` entry."""
    head = "| method | ok/runs | " + " | ".join(columns) + " |"
    lines = [head, "|" + "---|" * (len(columns) + 2)]
    for method, e in entries.items():
        if e["ok"] == 0:
            lines.append(f"| {method} | 0/{e['runs']} | {e['status']} |" + " |" * (len(columns) - 1))
            continue
        cells = " | ".join(_fmt(e.get(c), c) for c in columns)
        note = f" ({e['status']})" if e.get("status") else ""
        lines.append(f"| {method} | {e['ok']}/{e['runs']}{note} | {cells} |")
    return "\n".join(lines)


def family_table(by_family: dict, metric: str = "f@1%") -> str:
    """Markdown table: families as rows, methods as columns, one metric (means over presets)."""
    methods: list[str] = []
    for entries in by_family.values():
        methods += [m for m in entries if m not in methods]
    lines = ["| family | " + " | ".join(methods) + " |", "|" + "---|" * (len(methods) + 1)]
    for fam, entries in by_family.items():
        cells = []
        for m in methods:
            e = entries.get(m)
            if e is None:
                cells.append("")
            elif e["ok"] == 0:
                cells.append(e["status"])
            else:
                cells.append(_fmt(e.get(metric), metric))
        lines.append(f"| {fam} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown(result: dict) -> str:
    """The overall, per-input-group and per-family tables of a quality result."""
    parts = []
    if result.get("overall"):
        parts.append("**All inputs of this run (means)**\n\n" + group_table(result["overall"]))
    for group, entries in result["by_group"].items():
        columns = TABLE_COLUMNS
        if group.startswith("milk"):
            columns = ("watertight", "components", "fidelity@1%diag", "fidelity_mean", "seconds")
        elif group.startswith("T-LESS"):
            columns = tuple(c for c in TABLE_COLUMNS)
        parts.append(f"**{group}**\n\n" + group_table(entries, columns))
    synthetic = {k: v for k, v in result["by_family"].items() if k not in ("t-less", "milk")}
    if synthetic:
        parts.append(
            "**F-score at 1 % (unit cube) per part family, mean over presets**\n\n" + family_table(synthetic)
        )
        parts.append(
            "**CD-L1 (unit cube) per part family, mean over presets**\n\n" + family_table(synthetic, "cd_l1")
        )
    return "\n\n".join(parts)


#: metrics drawn in the bar chart
BAR_METRICS = ("f@1%", "cd_l1", "nc", "iou", "watertight", "seconds")


def plots(result: dict, figures: Path = FIGURES, stem: str = "quality") -> list[Path]:
    """``quality_bars.png``: per metric, one group of bars per input group, one bar per method."""
    plt = pyplot()
    groups = [g for g in result["by_group"] if not g.startswith("milk")]
    methods: list[str] = []
    for g in groups:
        methods += [m for m in result["by_group"][g] if m not in methods]
    if not groups or not methods:
        return []
    fig, axes = plt.subplots(2, 3, figsize=(16, 8.5))
    width = 0.8 / len(methods)
    x = np.arange(len(groups))
    for ax, metric in zip(axes.flat, BAR_METRICS, strict=False):
        plotted = False
        for i, m in enumerate(methods):
            vals = []
            for g in groups:
                e = result["by_group"][g].get(m)
                v = e.get(metric) if e and e["ok"] else None
                vals.append(np.nan if v is None else v)
            ax.bar(x + (i - (len(methods) - 1) / 2) * width, vals, width, label=m)
            plotted |= any(v > 0 for v in vals)  # NaN compares False
        better = "lower" if metric in LOWER_IS_BETTER else "higher"
        ax.set_title(f"{metric} ({better} is better)")
        ax.set_xticks(x, groups, rotation=25, ha="right", fontsize=8)
        if metric in ("cd_l1", "seconds") and plotted:  # a log axis needs a positive value
            ax.set_yscale("log")
        ax.grid(axis="y", alpha=0.3)
    axes.flat[0].legend(fontsize=8)
    fig.suptitle(
        f"Quality per input group (mean over parts); unit-cube convention; commit {result.get('commit')}",
        fontsize=10,
    )
    fig.tight_layout()
    figures.mkdir(parents=True, exist_ok=True)
    path = figures / f"{stem}_bars.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return [path]


def _csv(value: str | None, cast=str):
    return None if value is None else tuple(cast(x) for x in value.split(",") if x)


def parse_shard(parser: argparse.ArgumentParser, text: str | None) -> tuple[int, int]:
    """``--shard i/n`` -> (i, n); (0, 1) when absent; a usage error for anything else."""
    if not text:
        return (0, 1)
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        parser.error(f"--shard must be i/n, got {text!r}")
    if not 0 <= i < n:
        parser.error(f"--shard i/n needs 0 <= i < n, got {text!r}")
    return (i, n)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the small quick configuration")
    parser.add_argument(
        "--parts", help="comma-separated test-split indices, or 'all' (default: the full / quick set)"
    )
    parser.add_argument("--presets", help="comma-separated scanner presets")
    parser.add_argument("--methods", help="comma-separated method names (default: every registered one)")
    parser.add_argument("--no-samples", action="store_true", help="skip the real samples")
    parser.add_argument("--resolution", type=int)
    parser.add_argument("--metric-points", type=int)
    parser.add_argument(
        "--refine",
        help="comma-separated refine modes (auto | off | observed), each run for every method "
        "(default: off; auto: the product's default, observed for learned methods only)",
    )
    parser.add_argument(
        "--views",
        help="comma-separated test-time view counts for the learned methods, each run for every "
        "learned method ('default': the method's own; default: default only)",
    )
    parser.add_argument(
        "--anchor",
        help="comma-separated anchor modes (auto | on | off) for the learned methods, each run for "
        "every learned method (default: auto, the product's)",
    )
    parser.add_argument(
        "--sight-lines",
        help="comma-separated sight-lines modes (auto | off) for the methods that take them, each run "
        "(default: auto, the product's)",
    )
    parser.add_argument("--sight-methods", help="comma-separated methods the --sight-lines modes apply to")
    parser.add_argument("--split", choices=("test", "val"), help="synthetic split (default: test)")
    parser.add_argument("--device", default="auto", help="cpu | cuda | auto (cuda when torch sees a GPU)")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--figures", type=Path, default=FIGURES)
    parser.add_argument(
        "--every",
        type=int,
        default=1,
        help="keep every n-th input of the ordered list (parts x presets, then samples); published",
    )
    parser.add_argument("--shard", help="i/n: measure every n-th input from the i-th into the cache only")
    parser.add_argument(
        "--fresh",
        action="store_true",
        help="measure every row again (cached rows are not read, new ones are written)",
    )
    parser.add_argument("--cache", type=Path, default=ROW_CACHE, help="folder of cached rows")
    args = parser.parse_args(argv)
    config = QUICK if args.quick else FULL
    shard = parse_shard(parser, args.shard)
    if args.parts == "all":
        config = replace(config, parts=None)
        args.parts = None
    overrides = {
        "parts": _csv(args.parts, int),
        "presets": _csv(args.presets),
        "methods": _csv(args.methods),
        "resolution": args.resolution,
        "metric_points": args.metric_points,
        "refine": _csv(args.refine),
        "views": _csv(args.views, lambda v: None if v == "default" else int(v)),
        "anchor": _csv(args.anchor),
        "sight_lines": _csv(args.sight_lines),
        "sight_methods": _csv(args.sight_methods),
        "split": args.split,
        "device": resolve_device(args.device),
    }
    config = replace(config, **{k: v for k, v in overrides.items() if v is not None})
    if args.no_samples:
        config = replace(config, samples=False)
    name = "rows" if shard == (0, 1) else f"shard-{shard[0]}-of-{shard[1]}"
    cache = RowCache(args.cache, config, name, read=not args.fresh)
    if args.every < 1:
        parser.error(f"--every must be >= 1, got {args.every}")
    result = evaluate(config, cache=cache, shard=shard, every=args.every)
    if shard != (0, 1):
        print(
            f"shard {args.shard}: {len(result['rows'])} rows in {args.cache} (run without --shard to publish)"
        )
        return result
    return publish(result, args, plots, markdown)


if __name__ == "__main__":
    main()
