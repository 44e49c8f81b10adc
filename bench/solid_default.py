"""Does the solid grid prior close parts, and does it pass the rule for the default (ADR 0037)?

    python -m bench.solid_default                       # the decision run (one VM, every row)
    python -m bench.solid_default --shard 0/2 & python -m bench.solid_default --shard 1/2 & wait
    python -m bench.solid_default                       # then: publishes from the row cache
    python -m bench.solid_default --quick               # 4 real meshes, tripod-2 and single-view
    python -m bench.solid_default --candidate-weights DIR --cache ... --out ...   # other weights

With ``--candidate-weights`` the grid-prior weights in ``DIR`` (an exported run step) are the
candidate, registered for the run as the method ``grid-prior-candidate`` (the solid release's
spec), and the solid release joins the baselines (ADR 0040).

Candidates, in one run on the same inputs: ``grid-prior-solid`` (the solid release), ``grid-prior``
(the default's weights, the first release, trained on thin-walled parts) and ``implicit-hoppe`` (the
classical field), each with the product's defaults (``refine=auto``, lines of sight when the scan has
poses).

Inputs (ADR 0037's rule):

- the real-mesh set of ``bench.real_meshes`` (T-LESS, machined and ABC parts, and the solid group:
  T-LESS obj_05, the bunny, the knight, 3holes, abc1, abc7), presets tripod-2, single-view and
  sparse, each with and without poses (metres, 0.15-1 m parts, 1 mm noise);
- the synthetic test split (``bench.quality``), tripod-2, one part per family;
- solid synthetic parts of the test split's seed range (never trained on), tripod-2 and single-view,
  reported apart (``solid synthetic, <preset>``) and not part of the rule.

Scored as every quality bench (unit-cube metrics of the reference) plus the solidity columns:
``hollow`` (share of inputs whose mesh encloses under 80 % of the reference's volume), volume ratio,
``genus_ok`` (genus within the reference's +-2), ``unseen_r@1%`` (share of the reference surface no
scanner saw that lies within 1 % of the mesh). Writes ``bench/results/solid_default.json`` with the
rule's verdict per group, and ``docs/figures/solid_default_bars.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bench.env import FIGURES, RESULTS, ROOT, publish
from bench.quality import (
    FULL,
    Case,
    QualityConfig,
    RowCache,
    _csv,
    evaluate,
    group_table,
    parse_shard,
    plots,
    row_label,
    scan_seed,
    summarise,
)
from bench.real_meshes import DATA_ROOT, real_cases
from models.structures import Mesh

OUT = RESULTS / "solid_default.json"
DOC = ROOT / "docs" / "solid_default.md"
ROW_CACHE = RESULTS / "cache" / "solid_default"
CANDIDATE, BASELINES = "grid-prior-solid", ("grid-prior", "implicit-hoppe")
RULE_PRESETS = ("tripod-2", "single-view", "sparse")
#: the largest loss of CD-L1 and F@1 % against today's weights the rule allows
SURFACE_TOLERANCE = 0.05
SOLID_PRESETS = ("tripod-2-views", "single-view")
QUICK_MESHES = ("obj_06", "plate_holes", "bunny", "abc7")
COLUMNS = (
    "cd_l1",
    "f@1%",
    "nc",
    "iou",
    "hollow",
    "volume_ratio",
    "genus_ok",
    "unseen_r@1%",
    "watertight",
    "seconds",
)


def solid_synthetic_cases(
    seeds_per_family: int = 2,
    split: str = "test",
    presets: tuple[str, ...] = SOLID_PRESETS,
    group: str = "solid synthetic",
    family_label: str = "solid-synthetic",
) -> list[Case]:
    """Solid parts of ``split``'s seed range (never trained on) scanned with ``presets``, in the
    group ``"<group>, <preset>"``.
    """
    import numpy as np

    from models.data.generate import SPLIT_SEEDS
    from models.data.parts import make_part
    from models.data.scanner import scan_mesh_detailed
    from models.data.solids import SOLID_FAMILIES

    cases = []
    for family in SOLID_FAMILIES:
        for k in range(seeds_per_family):
            seed = SPLIT_SEEDS[split] + 500_000 + k
            mesh = make_part(family, seed)
            reference = Mesh.from_trimesh(mesh, units="mm")
            for preset in presets:
                scan = scan_mesh_detailed(mesh, preset, scan_seed(seed, preset, 0), units="mm")
                cloud = scan.cloud.select(np.flatnonzero(~scan.is_floor))
                cases.append(Case(f"{family} {k}", f"{group}, {preset}", family_label, cloud, reference))
    return cases


CANDIDATE_METHOD = "grid-prior-candidate"


def register_candidate(folder: Path) -> str:
    """Registers the grid-prior weights in ``folder`` as the method ``CANDIDATE_METHOD`` (the solid
    release's spec with those weights) in this process; returns its name.
    """
    from dataclasses import replace

    from models.methods import LazyCallable
    from models.registry import METHODS

    folder = Path(folder).resolve()
    METHODS[CANDIDATE_METHOD] = replace(
        METHODS[CANDIDATE],
        name=CANDIDATE_METHOD,
        run=LazyCallable(
            "models.nets.grid_method:reconstruct_grid_prior", release="solid", checkpoint_dir=folder
        ),
        ready=LazyCallable("models.nets.weights:grid_prior_record", checkpoint_dir=folder),
        description=f"grid-prior weights in {folder.name} (a bench candidate)",
    )
    return CANDIDATE_METHOD


def verdict(by_group: dict, candidate_method: str = CANDIDATE) -> dict:
    """ADR 0037's rule per rule group: the candidate's mean IoU above both baselines', its hollow
    share no higher than theirs, every mesh watertight, CD-L1 and F@1 % within
    ``SURFACE_TOLERANCE`` of the default's (``BASELINES[0]``). ``passed``: every group passes.
    """
    candidate = row_label(candidate_method, "auto")
    baselines = [row_label(b, "auto") for b in BASELINES]
    groups: dict = {}
    for group, entries in by_group.items():
        if group.startswith("solid synthetic") or candidate not in entries:
            continue
        c = entries[candidate]
        if not c.get("ok") or any(not entries.get(b, {}).get("ok") for b in baselines):
            groups[group] = {"passed": False, "why": "a candidate produced no mesh"}
            continue
        v1 = entries[baselines[0]]
        checks = {
            "iou": all(c["iou"] > entries[b]["iou"] for b in baselines),
            "hollow": all((c["hollow"] or 0.0) <= (entries[b]["hollow"] or 0.0) for b in baselines),
            "watertight": c["watertight"] == 1.0 and c["ok"] == c["runs"],
            "cd_l1": c["cd_l1"] <= v1["cd_l1"] * (1 + SURFACE_TOLERANCE),
            "f@1%": c["f@1%"] >= v1["f@1%"] * (1 - SURFACE_TOLERANCE),
        }
        groups[group] = {"passed": all(checks.values()), "checks": checks}
    return {"passed": bool(groups) and all(g["passed"] for g in groups.values()), "groups": groups}


def markdown(result: dict) -> str:
    parts = [f"**Rule (ADR 0037): {'passed' if result['verdict']['passed'] else 'not passed'}**"]
    for group, entries in result["by_group"].items():
        g = result["verdict"]["groups"].get(group)
        head = f"**{group}**" + ("" if g is None else f" — rule {'passed' if g['passed'] else 'not passed'}")
        if g is not None and "checks" in g:
            head += " (" + ", ".join(f"{k} {'ok' if ok else 'no'}" for k, ok in g["checks"].items()) + ")"
        parts.append(head + "\n\n" + group_table(entries, COLUMNS))
    for family, entries in result["by_family"].items():
        parts.append(f"**family {family}, all presets**\n\n" + group_table(entries, COLUMNS))
    return "\n\n".join(parts)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="4 real meshes, tripod-2 and single-view, 64^3")
    parser.add_argument("--methods", help=f"comma-separated (default: {CANDIDATE},{','.join(BASELINES)})")
    parser.add_argument("--metric-points", type=int, default=50_000)
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--data-root", type=Path, default=DATA_ROOT)
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--figures", type=Path, default=FIGURES)
    parser.add_argument("--doc", type=Path, default=DOC, help="the generated tables page")
    parser.add_argument("--shard", help="i/n: measure every n-th input from the i-th into the cache only")
    parser.add_argument("--fresh", action="store_true", help="measure every row again")
    parser.add_argument("--cache", type=Path, default=ROW_CACHE)
    parser.add_argument(
        "--presets",
        help=f"comma-separated real-mesh presets, real meshes only (default: {','.join(RULE_PRESETS)})",
    )
    parser.add_argument("--with-poses-only", action="store_true", help="real meshes with scanner poses only")
    parser.add_argument(
        "--candidate-weights",
        type=Path,
        help="a grid-prior weights folder to judge instead of the solid release",
    )
    args = parser.parse_args(argv)
    shard = parse_shard(parser, args.shard)
    candidate = CANDIDATE
    if args.candidate_weights is not None:
        candidate = register_candidate(args.candidate_weights)
    default_methods = (
        (candidate, *BASELINES) if candidate == CANDIDATE else (candidate, CANDIDATE, *BASELINES)
    )
    methods = _csv(args.methods) or default_methods
    presets = ("tripod-2", "single-view") if args.quick else (_csv(args.presets) or RULE_PRESETS)
    config = QualityConfig(
        parts=FULL.parts,
        presets=("tripod-2-views",),
        methods=methods,
        samples=False,
        resolution=64 if args.quick else args.resolution,
        metric_points=10_000 if args.quick else args.metric_points,
        max_points=None,
        refine=("auto",),
    )
    poses = (True,) if args.with_poses_only else (True, False)
    real, missing = real_cases(QUICK_MESHES if args.quick else None, presets, poses, args.data_root)
    cases = real
    if not args.quick and not args.presets:
        from bench.quality import synthetic_cases

        cases = real + synthetic_cases(config) + solid_synthetic_cases()
    name = "rows" if shard == (0, 1) else f"shard-{shard[0]}-of-{shard[1]}"
    cache = RowCache(args.cache, config, name, read=not args.fresh)
    result = evaluate(config, cache=cache, shard=shard, cases=cases, bench="solid_default")
    result["config"].update(missing_meshes=missing, real_presets=list(presets), real_poses=list(poses))
    result["convention"] = (
        "unit cube of the reference (lengths / its longest bbox side; F at 1 %); hollow = share of "
        "inputs whose mesh encloses under 80 % of the reference's volume (winding numbers); genus_ok = "
        "share with genus within the reference's +-2; unseen_r@1% = share of the reference surface no "
        "scanner saw within 1 % of the mesh"
    )
    result["baseline"] = "grid-prior (the default's weights) and implicit-hoppe, same inputs, same run"
    if shard != (0, 1):
        print(
            f"shard {args.shard}: {len(result['rows'])} rows in {args.cache} (run without --shard to publish)"
        )
        return result
    result["verdict"] = verdict(result["by_group"], candidate)
    result["by_family"] = summarise(result["rows"], "family")
    published = publish(result, args, plots, markdown)
    if not args.quick:
        write_tables(published, args.doc)
    return published


def write_tables(result: dict, path: Path) -> Path:
    """The run's tables as a markdown page (generated: rerun the bench to change it)."""
    machine = result.get("machine", {})
    head = (
        "# Solid parts: the decision run of ADR 0037 (generated)\n\n"
        f"Written by `python -m bench.solid_default` from `bench/results/solid_default.json`: commit "
        f"{result.get('commit')}, {result.get('utc')}, machine {machine}, "
        f"{len(result['rows'])} rows, {result['config']['resolution']}^3, "
        f"{result['config']['metric_points']} metric samples. Convention: {result['convention']}. "
        f"Baselines: {result['baseline']}. Prose and decision: [solid_parts.md](solid_parts.md).\n\n"
    )
    path.write_text(head + markdown(result) + "\n")
    return path


if __name__ == "__main__":
    main()
