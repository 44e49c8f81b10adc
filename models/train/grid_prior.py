"""Training data and training loop of the grid prior (``models.nets.grid_prior``).

An *example* is one virtual scan of one synthetic part, taken the way real tripod scanners take
them (``random_scanner``: 1-4 stations, ranging noise 0.1-1 % of the part's size, 0-5 %
outliers, 3k-120k points, the floor in view or not, poses kept or dropped) and passed through
the service's own preparation (``models.pipeline.prepare_input``: subsample, clean, unit
sphere, oriented normals, lines of sight), so the network trains on exactly what it is given in
service. Stored per example (``.npz``, float16 where lossless enough):

- ``grid``: (C, R, R, R) the rasterised input (``grid_inputs``);
- ``queries``: (Q, 3) unit sphere (``QUERY_MIXES``): near the true surface, uniform in the
  meshing box, in the space the scan cannot see (behind the first return along a line of sight,
  or far from every point without poses), and either deep inside the part (``interior``: the
  shipped releases' mix) or uniform in the part's own box, inside or not (``label_blind``), so
  that the prior is taught what lies on the unseen side and not only next to the seen surface.
  Interior queries lean the prior towards filling ambiguous space; the label-blind mix does not,
  and was measured to bring hollow meshes back (docs/solid_parts.md);
- ``terms``: (Q, T) the decoder's local terms at the queries (``QUERY_TERMS``);
- ``inside``: (Q,) bool labels by winding number on the part's mesh in the unit frame.

Parts come from every family of ``models.data.parts.FAMILIES`` (``prior_part_of``): half of the
examples from the solid families (``models.data.solids``), half from the thin-walled ones, so that
the prior meets the whole thickness range of real parts.

Examples are written by ``python -m models.train.grid_prior generate`` (one part index each,
deterministic, resumable: existing files are skipped) and read by ``train``, which rescans the
folder between epochs so that it can start while generation goes on. Floor returns are removed
with the scanner's ground-truth flags before preparation (floor removal is the scene stage's
job); the floor's occlusion of the part's underside stays.
"""

from __future__ import annotations

import json
import os
import time
import zlib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from models.data.generate import SPLIT_SEEDS
from models.data.parts import FAMILIES, LEGACY_FAMILIES, make_part
from models.data.scanner import SCANNER_PRESETS, ScannerConfig, scan_mesh_detailed
from models.nets.grid_prior import (
    GRID_CHANNELS,
    QUERY_TERMS,
    GridPriorConfig,
    GridPriorNet,
    LocalTerms,
    get_grid_config,
    grid_inputs,
    query_terms,
    widen_state,
)
from models.structures import PointCloud
from models.train.data import inside_mesh

#: point budgets are drawn log-uniformly from this range
POINT_BUDGET = (3_000, 120_000)
#: share of an example's queries per kind: near the true surface, uniform in the meshing box,
#: in the space the scan cannot see, inside the part, uniform in the part's box (a tenth wider
#: on each side)
QUERY_MIXES = {
    "interior": {"near": 0.4, "uniform": 0.2, "unseen": 0.2, "interior": 0.2},
    "label_blind": {"near": 0.4, "uniform": 0.2, "unseen": 0.2, "part_box": 0.2},
}
#: the mix of the shipped releases' examples
DEFAULT_QUERY_MIX = "interior"


def prior_part_of(split: str, index: int) -> tuple[str, int]:
    """(family, seed) of the grid prior's example ``index`` of ``split``: even indices take the
    solid families, odd ones the thin-walled ones, each round-robin; seeds as in the synthetic
    splits (``SPLIT_SEEDS[split] + index``), so the prior's splits never share a part either.
    """
    solids = [name for name in FAMILIES if name not in LEGACY_FAMILIES]
    seed = SPLIT_SEEDS[split] + index
    if index % 2 == 0:
        return solids[(index // 2) % len(solids)], seed
    return LEGACY_FAMILIES[(index // 2) % len(LEGACY_FAMILIES)], seed


@dataclass(frozen=True)
class ExampleSpec:
    """The random choices behind one example (recorded in its file)."""

    split: str
    index: int
    scanner: str
    """a ``SCANNER_PRESETS`` name, or ``random`` for ``random_scanner``'s draw"""
    budget: int
    poses: bool
    rotation_deg: float


def random_scanner(rng: np.random.Generator, size_m: float) -> ScannerConfig:
    """A tripod scanner as found in factories, for a part whose longest side is ``size_m``."""
    return ScannerConfig(
        views=int(rng.integers(1, 5)),
        sigma_m=float(rng.uniform(0.001, 0.01)) * size_m,
        sigma_per_m=0.0,
        elevation_deg=(10.0, 45.0),
        outlier_share=float(rng.uniform(0.0, 0.05)),
        floor=bool(rng.random() < 0.5),
        grazing_start_deg=float(rng.uniform(50.0, 70.0)),
        grazing_stop_deg=85.0,
    )


def example_seed(split: str, index: int) -> int:
    """The seed of example ``index`` of ``split``: a CRC of both, stable across processes and machines."""
    return zlib.crc32(f"grid-prior|{split}|{index}".encode())


def draw_spec(split: str, index: int) -> tuple[ExampleSpec, np.random.Generator]:
    """The random choices of example ``index`` of ``split`` (scanner, point budget, poses,
    rotation) and the generator that drew them, for the example's remaining draws.
    """
    rng = np.random.default_rng(example_seed(split, index))
    presets = list(SCANNER_PRESETS)
    scanner = presets[int(rng.integers(len(presets)))] if rng.random() < 0.4 else "random"
    lo, hi = np.log(POINT_BUDGET[0]), np.log(POINT_BUDGET[1])
    spec = ExampleSpec(
        split=split,
        index=index,
        scanner=scanner,
        budget=int(np.exp(rng.uniform(lo, hi))),
        poses=bool(rng.random() < 0.7),
        rotation_deg=float(rng.uniform(0.0, 360.0)),
    )
    return spec, rng


def _rotate_z(mesh, degrees: float):
    import trimesh

    out = mesh.copy()
    out.apply_transform(trimesh.transformations.rotation_matrix(np.radians(degrees), [0, 0, 1]))
    return out


def make_example(
    split: str,
    index: int,
    config: GridPriorConfig | None = None,
    queries: int = 6000,
    query_mix: str = DEFAULT_QUERY_MIX,
) -> tuple[dict, ExampleSpec]:
    """Part ``index`` of ``split`` scanned once -> the arrays of one example (module docstring)."""
    from models.pipeline import ReconstructOptions, get_method, prepare_input

    config = config or GridPriorConfig()
    spec, rng = draw_spec(split, index)
    family, part_seed = prior_part_of(split, index)
    mesh = _rotate_z(make_part(family, part_seed), spec.rotation_deg)
    size_m = float(np.max(mesh.extents)) / 1000.0
    scanner = random_scanner(rng, size_m) if spec.scanner == "random" else SCANNER_PRESETS[spec.scanner]
    views = scanner.views
    scanner = replace(scanner, max_rays=max(2_000, int(1.3 * spec.budget / views)), min_rays=1_000)
    scan = scan_mesh_detailed(mesh, scanner, int(rng.integers(2**31)), units="mm")
    cloud = scan.cloud.select(np.flatnonzero(~scan.is_floor))
    if len(cloud) > spec.budget:
        cloud = cloud.select(np.sort(rng.choice(len(cloud), spec.budget, replace=False)))
    if not spec.poses:
        cloud = PointCloud(points=cloud.points, units="mm", source_format="virtual-scanner")
    prepared = prepare_input(cloud, ReconstructOptions(method="grid-prior"), get_method("grid-prior"))
    unit = prepared.unit
    normals = unit.normals
    assert normals is not None  # the grid-prior method needs normals, so prepare_input sets them
    terms = LocalTerms(unit.points, normals, config.hoppe_k, config.hoppe_bandwidth)
    grid = grid_inputs(unit.points, normals, prepared.params.sight, config, terms)

    t = prepared.transform
    vertices = (np.asarray(mesh.vertices) - t.center) * t.scale
    faces = np.asarray(mesh.faces)
    q = _draw_queries(
        vertices, faces, terms, prepared.params.sight, config, queries, rng, QUERY_MIXES[query_mix]
    )
    inside = inside_mesh(vertices, faces, q)
    arrays = {
        "grid": grid.astype(np.float16),
        "queries": q.astype(np.float16),
        "terms": query_terms(terms, q, config).astype(np.float16),
        "inside": inside,
        "spec": np.frombuffer(json.dumps(spec.__dict__).encode(), dtype=np.uint8),
        "config": np.frombuffer(json.dumps(config.to_dict()).encode(), dtype=np.uint8),
    }
    return arrays, spec


def _draw_queries(
    vertices: np.ndarray,
    faces: np.ndarray,
    terms: LocalTerms,
    sight,
    config: GridPriorConfig,
    queries: int,
    rng: np.random.Generator,
    mix: dict[str, float],
) -> np.ndarray:
    """(queries, 3) float32 unit-sphere queries in the proportions of ``mix`` (a ``QUERY_MIXES`` value).

    Unseen: uniform draws kept where the lines of sight say behind the surface or never looked at
    (without poses: farther than two cells from every point). Interior: uniform draws in the
    part's box kept where they are inside it. Part box: uniform in the part's box widened by a
    tenth of its size on each side, inside or not. A kind whose draws come up short is topped up
    uniformly.
    """
    h = config.half_extent
    counts = {k: 0 for every in QUERY_MIXES.values() for k in every}
    counts.update({k: int(round(v * queries)) for k, v in mix.items()})
    counts["uniform"] += queries - sum(counts.values())
    surface, _ = _surface_samples(vertices, faces, counts["near"], rng)
    sigma = np.where(rng.random(counts["near"]) < 0.5, 0.01, 0.04)[:, None]
    parts = [surface + rng.normal(size=surface.shape) * sigma, rng.uniform(-h, h, (counts["uniform"], 3))]

    pool = rng.uniform(-h, h, (8 * counts["unseen"], 3)).astype(np.float32)
    if sight is not None:
        from models.preprocess.sight import BEHIND, UNKNOWN

        label = sight.classify(pool)
        keep = (label == BEHIND) | (label == UNKNOWN)
    else:
        keep = terms(pool)[1] > 2.0 * config.cell
    parts.append(pool[keep][: counts["unseen"]])

    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    if counts["interior"]:
        box_pool = rng.uniform(lo, hi, (4 * counts["interior"], 3))
        parts.append(box_pool[inside_mesh(vertices, faces, box_pool)][: counts["interior"]])
    margin = 0.1 * (hi - lo)
    parts.append(rng.uniform(lo - margin, hi + margin, (counts["part_box"], 3)))

    short = queries - sum(len(p) for p in parts)
    if short > 0:
        parts.append(rng.uniform(-h, h, (short, 3)))
    return np.clip(np.concatenate(parts), -h, h).astype(np.float32)


def _surface_samples(vertices: np.ndarray, faces: np.ndarray, n: int, rng: np.random.Generator):
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    pick = rng.choice(len(faces), n, p=area / area.sum())
    u, v = rng.random((2, n))
    flip = u + v > 1
    u, v = np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)
    t = tri[pick]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0]), pick


def example_path(folder: Path, split: str, index: int) -> Path:
    """The file of example ``index`` of ``split`` under ``folder``."""
    return Path(folder) / split / f"{split}_{index:06d}.npz"


def generate(
    folder: Path,
    split: str,
    start: int,
    count: int,
    preset: str = "small",
    step: int = 1,
    query_mix: str = DEFAULT_QUERY_MIX,
) -> None:
    """Write examples ``start, start + step, ...`` (``count`` of them), skipping existing files."""
    config = get_grid_config(preset)
    done = 0
    for index in range(start, start + count * step, step):
        path = example_path(folder, split, index)
        if path.exists():
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        try:
            arrays, spec = make_example(split, index, config, query_mix=query_mix)
        except Exception as exc:  # a part or scan the pipeline rejects is skipped, not fatal
            print(json.dumps({"index": index, "skipped": f"{type(exc).__name__}: {exc}"}), flush=True)
            continue
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
        done += 1
        print(
            json.dumps(
                {"index": index, "scanner": spec.scanner, "seconds": round(time.perf_counter() - t0, 2)}
            ),
            flush=True,
        )


def load_example(path: Path) -> dict:
    """The arrays of one example file; ValueError when it was written for other inputs."""
    with np.load(path) as z:
        example = {k: z[k] for k in ("grid", "queries", "terms", "inside")}
    if example["grid"].shape[0] != len(GRID_CHANNELS) or example["terms"].shape[1] != len(QUERY_TERMS):
        raise ValueError(
            f"{path} holds {example['grid'].shape[0]} channels and {example['terms'].shape[1]} "
            f"terms, the grid prior takes {len(GRID_CHANNELS)} and {len(QUERY_TERMS)}: regenerate it"
        )
    return example


@dataclass(frozen=True)
class TrainConfig:
    """Settings of a grid-prior training run (written into the run's checkpoints)."""

    preset: str = "small"
    """network preset (``models.nets.grid_prior.GRID_PRESETS``)"""
    batch: int = 8
    """examples per optimiser step"""
    queries: int = 2048
    """occupancy queries drawn per example and step"""
    lr: float = 1e-3
    """Adam's learning rate, times 0.3 at each step of ``lr_decay_at``"""
    steps: int = 8_000
    """total optimiser steps (a resumed run continues up to this count)"""
    val_every: int = 250
    """steps between validations (each writes the resumable last checkpoint)"""
    lr_decay_at: tuple[int, ...] = (5_500, 7_200)
    """steps where the learning rate is multiplied by 0.3"""
    seed: int = 0
    """seed of the example order and the query draws"""
    init: Path | None = None
    """start a new run from these weights (a ``grid_prior.pt`` state dict: fine-tuning the
    shipped prior on more examples; a narrower network's weights are widened with
    ``widen_state``) instead of from scratch; ignored when the run resumes"""


class ExampleSet:
    """The example files of one split; rescanned on ``refresh`` (generation may still run)."""

    def __init__(self, folder: Path, split: str):
        self.folder, self.split = Path(folder), split
        self.paths: list[Path] = []
        self.refresh()

    def refresh(self) -> None:
        """Lists the split's finished example files again (temporary files of a running generation excluded)."""
        self.paths = sorted(
            p for p in (self.folder / self.split).glob(f"{self.split}_*.npz") if ".tmp" not in p.name
        )


def batch_of(examples: list[dict], queries: int, rng: np.random.Generator) -> tuple[torch.Tensor, ...]:
    """One batch of (grids (B, C, R, R, R), queries (B, Q, 3), terms (B, Q, T), labels (B, Q))
    float32 tensors, ``queries`` random queries per example (drawn with replacement only when an
    example has fewer).
    """
    grids, qs, ts, ys = [], [], [], []
    for e in examples:
        pick = rng.choice(len(e["queries"]), queries, replace=len(e["queries"]) < queries)
        grids.append(e["grid"].astype(np.float32))
        qs.append(e["queries"][pick].astype(np.float32))
        ts.append(e["terms"][pick].astype(np.float32))
        ys.append(e["inside"][pick].astype(np.float32))
    return tuple(torch.from_numpy(np.stack(a)) for a in (grids, qs, ts, ys))


def hoppe_iou(examples: list[dict]) -> float:
    """Query IoU of ``implicit-hoppe``'s inside test (Hoppe distance intersected with the points'
    box): the classical reference the network's val IoU is read against.
    """
    inter = union = 0
    hoppe, box = QUERY_TERMS.index("hoppe"), QUERY_TERMS.index("box")
    for e in examples:
        t = e["terms"].astype(np.float32)
        pred, truth = np.maximum(t[:, hoppe], t[:, box]) < 0, e["inside"]
        inter += int((pred & truth).sum())
        union += int((pred | truth).sum())
    return inter / max(union, 1)


def evaluate(net: GridPriorNet, examples: list[dict]) -> dict:
    """Query IoU, accuracy and BCE over whole examples (every stored query)."""
    net.eval()
    inter = union = correct = total = 0
    bce = 0.0
    with torch.no_grad():
        for e in examples:
            g = torch.from_numpy(e["grid"].astype(np.float32))[None]
            q = torch.from_numpy(e["queries"].astype(np.float32))[None]
            t = torch.from_numpy(e["terms"].astype(np.float32))[None]
            y = torch.from_numpy(e["inside"].astype(np.float32))[None]
            logits = net(g, q, t)
            bce += float(F.binary_cross_entropy_with_logits(logits, y, reduction="sum"))
            p = logits > 0
            yb = y > 0.5
            inter += int((p & yb).sum())
            union += int((p | yb).sum())
            correct += int((p == yb).sum())
            total += y.numel()
    net.train()
    return {"iou": inter / max(union, 1), "accuracy": correct / max(total, 1), "bce": bce / max(total, 1)}


def train(folder: Path, run_dir: Path, config: TrainConfig = TrainConfig(), max_val: int = 64) -> None:
    """Train (or resume from ``run_dir/last.pt``) until ``config.steps``; every ``val_every``
    steps the val split's IoU goes to ``run_dir/log.jsonl``, the step's weights to
    ``snapshot_path(run_dir, step)`` and the best ones by query IoU to ``best.pt``.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    net_config = get_grid_config(config.preset)
    torch.manual_seed(config.seed)
    net = GridPriorNet(net_config)
    opt = torch.optim.Adam(net.parameters(), lr=config.lr)
    step, best = 0, -1.0
    last = run_dir / "last.pt"
    if last.exists():
        state = torch.load(last, map_location="cpu", weights_only=False)
        net.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        step, best = state["step"], state["best_iou"]
    elif config.init is not None:
        net.load_state_dict(widen_state(torch.load(config.init, map_location="cpu", weights_only=True), net))
    rng = np.random.default_rng(config.seed + step)
    train_set, val_set = ExampleSet(folder, "train"), ExampleSet(folder, "val")
    val = [load_example(p) for p in val_set.paths[:max_val]]
    reference = hoppe_iou(val) if val else None
    cache: dict[Path, dict] = {}
    log = (run_dir / "log.jsonl").open("a")
    t_start = time.perf_counter()
    while step < config.steps:
        if step % 100 == 0:
            train_set.refresh()
        for group in opt.param_groups:
            group["lr"] = config.lr * 0.3 ** sum(step >= s for s in config.lr_decay_at)
        paths = [train_set.paths[i] for i in rng.choice(len(train_set.paths), config.batch)]
        examples = []
        for p in paths:
            if p not in cache:
                cache[p] = load_example(p)
            examples.append(cache[p])
        grid, queries, terms, labels = batch_of(examples, config.queries, rng)
        loss = F.binary_cross_entropy_with_logits(net(grid, queries, terms), labels)
        opt.zero_grad()
        loss.backward()
        opt.step()
        step += 1
        if step % 50 == 0:
            seconds = time.perf_counter() - t_start
            print(
                json.dumps(
                    {"step": step, "loss": round(float(loss.detach()), 4), "seconds": round(seconds, 1)}
                ),
                flush=True,
            )
        if step % config.val_every == 0 or step == config.steps:
            metrics = evaluate(net, val) if val else {}
            row = {
                "step": step,
                "loss": float(loss.detach()),
                "train_examples": len(train_set.paths),
                "val_examples": len(val),
                "seconds": round(time.perf_counter() - t_start, 1),
                **{f"val_{k}": v for k, v in metrics.items()},
                "val_hoppe_iou": reference,
            }
            log.write(json.dumps(row) + "\n")
            log.flush()
            print(json.dumps(row), flush=True)
            state = {
                "model": net.state_dict(),
                "optimizer": opt.state_dict(),
                "step": step,
                "best_iou": best,
                "config": net_config.to_dict(),
                "train": config.__dict__,
            }
            snapshot = {
                "model": net.state_dict(),
                "config": net_config.to_dict(),
                "step": step,
                "val": metrics,
            }
            # query IoU is a proxy: the mesh-level choice among the snapshots is a bench's
            # (bench.prior_checkpoints), so every validated step is kept
            snapshot_path(run_dir, step).parent.mkdir(exist_ok=True)
            torch.save(snapshot, snapshot_path(run_dir, step))
            if metrics and metrics["iou"] > best:
                best = state["best_iou"] = metrics["iou"]
                torch.save(snapshot, run_dir / "best.pt")
            torch.save(state, run_dir / "last.tmp")
            os.replace(run_dir / "last.tmp", last)


def snapshot_path(run_dir: Path, step: int) -> Path:
    """The weights of ``step`` of a run (written at every validation)."""
    return Path(run_dir) / "checkpoints" / f"step_{step:06d}.pt"


def export(run_dir: Path, checkpoint_dir: Path, step: int | None = None) -> dict:
    """``run_dir/best.pt`` (or the snapshot of ``step``) -> the shipped weights and record, with
    the run's provenance.
    """
    from models.nets.grid_method import save_grid_weights
    from models.versions import library_versions

    run_dir = Path(run_dir)
    source = run_dir / "best.pt" if step is None else snapshot_path(run_dir, step)
    best = torch.load(source, map_location="cpu", weights_only=False)
    net = GridPriorNet(GridPriorConfig.from_dict(best["config"]))
    net.load_state_dict(best["model"])
    rows = [json.loads(line) for line in (run_dir / "log.jsonl").read_text().splitlines() if line.strip()]
    at_best = next((r for r in rows if r["step"] == best["step"]), rows[-1])
    provenance = {
        "step": best["step"],
        "train_seconds": at_best["seconds"],
        "train_examples": at_best["train_examples"],
        "val_examples": at_best["val_examples"],
        "val": best["val"],
        "data": "models.train.grid_prior examples of the synthetic train split; val split disjoint",
        "libraries": library_versions(),
    }
    return save_grid_weights(net, checkpoint_dir, provenance)


def main(argv: list[str] | None = None) -> None:
    """Command line: ``generate`` examples, ``train`` (or resume) a run, or ``export`` its best weights."""
    import typer

    from models.options import option_fields
    from models.options_cli import config_values, with_option_flags

    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False, no_args_is_help=True)

    @app.command("generate")
    def generate_command(
        folder: Path = typer.Option(Path("data/grid_prior"), help="where the example files go"),
        split: str = typer.Option("train", help="the synthetic split the parts come from"),
        start: int = typer.Option(0, help="first part index"),
        count: int = typer.Option(1000, help="examples to write"),
        step: int = typer.Option(1, help="part index stride"),
        preset: str = typer.Option("small", help="network preset the examples are rasterised for"),
        query_mix: str = typer.Option(DEFAULT_QUERY_MIX, help=f"query mix: {', '.join(QUERY_MIXES)}"),
    ) -> None:
        """Write examples (one part index each; existing files are kept, so a stopped run resumes)."""
        if query_mix not in QUERY_MIXES:
            raise typer.BadParameter(f"unknown query mix {query_mix!r}; known: {', '.join(QUERY_MIXES)}")
        torch.set_num_threads(1)
        generate(folder, split, start, count, preset, step, query_mix)

    def train_command(
        folder: Path = typer.Option(Path("data/grid_prior"), help="the examples (generate's folder)"),
        run: Path = typer.Option(Path("runs/grid_prior"), help="run directory; an existing run is resumed"),
        threads: int = typer.Option(1, help="torch threads"),
        **options: Any,
    ) -> None:
        """Train or resume a run; every option but --folder, --run and --threads is a field of TrainConfig."""
        torch.set_num_threads(threads)
        train(folder, run, TrainConfig(**config_values(TrainConfig, options)))

    app.command("train")(with_option_flags(train_command, {"Options": option_fields(TrainConfig)}))

    @app.command("export")
    def export_command(
        run: Path = typer.Option(Path("runs/grid_prior"), help="the run whose best checkpoint ships"),
        to: Path = typer.Option(Path("models/weights"), help="the weights folder"),
        step: int | None = typer.Option(None, help="ship this validated step instead of the best one"),
    ) -> None:
        """Best checkpoint (or a chosen step) -> shipped weights (``grid_prior.pt`` and its record)."""
        print(json.dumps(export(run, to, step), indent=2))

    app(args=argv, prog_name="python -m models.train.grid_prior")


if __name__ == "__main__":
    main()
