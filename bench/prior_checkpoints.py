"""Which step of a grid-prior training run to ship, chosen on meshes of the validation split.

    python -m bench.prior_checkpoints --run runs/grid_prior6 --steps 500,1000,1500 --shard 0/2 &
    python -m bench.prior_checkpoints --run runs/grid_prior6 --steps 500,1000,1500 --shard 1/2 & wait
    python -m bench.prior_checkpoints --run runs/grid_prior6     # publishes from the shards' rows

A run's query IoU (``models.train.grid_prior.train``) is a proxy: a step with a higher one can
still skin a solid part. Each candidate step's weights are exported to a cache folder and run as
``grid-prior-solid`` with the product's defaults (refinement, lines of sight) on the val split's
inputs of ``bench.unseen_bias`` (thin-walled and solid parts, tripod-2-views and single-view;
never trained on, never benchmarked), and on the quickstart carton (``samples/milk.pcd``, no
reference: its volume and genus). The shipped solid release runs in the same measurement as the
baseline (label ``shipped``). Unit-cube metrics of the reference, with ``hollow`` and ``genus_ok``.
Writes ``bench/results/prior_checkpoints.json`` and ``docs/prior_checkpoints.md``.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

from bench.env import RESULTS, ROOT, stamp, write_json
from bench.quality import FULL, group_table, parse_shard, run_case, summarise
from bench.unseen_bias import cases as val_cases

OUT = RESULTS / "prior_checkpoints.json"
DOC = ROOT / "docs" / "prior_checkpoints.md"
CACHE = RESULTS / "cache" / "prior_checkpoints"
METHOD = "grid-prior-solid"
CARTON = ROOT / "samples" / "milk.pcd"
COLUMNS = ("iou", "hollow", "volume_ratio", "genus_ok", "cd_l1", "f@1%", "nc", "watertight", "seconds")


@contextmanager
def release_at(folder: Path) -> Iterator[None]:
    """``grid-prior-solid`` loads the weights in ``folder`` while the block runs."""
    from models.nets.weights import GRID_RELEASES

    shipped = GRID_RELEASES["solid"]
    GRID_RELEASES["solid"] = Path(folder)
    try:
        yield
    finally:
        GRID_RELEASES["solid"] = shipped


def candidate_folder(run: Path, step: int, cache: Path = CACHE) -> Path:
    """The weights of ``step`` of ``run``, exported once into ``cache``."""
    from models.train.grid_prior import export

    folder = cache / run.name / f"step_{step:06d}"
    if not (folder / "grid_prior.json").is_file():
        export(run, folder, step)
    return folder


def carton_row(label: str, bias: float | None, method: str = METHOD, **options) -> dict:
    """Volume and genus of the quickstart carton's mesh (one Kinect view; no reference) by
    ``method`` with ``unseen_bias`` ``bias`` and ``options``.
    """
    from models.io import read_cloud
    from models.pipeline import ReconstructOptions
    from models.reconstruct import reconstruct
    from models.structures import METRES_PER_UNIT

    chosen = ReconstructOptions(method=method, unseen_bias=bias, **options)
    result = reconstruct(read_cloud(CARTON), chosen)
    summary = result.metrics["summary"]
    return {
        "candidate": label,
        "unseen_bias": bias,
        "volume_cm3": round(float(summary["volume"]) * (METRES_PER_UNIT[summary["units"]] * 100.0) ** 3, 1),
        "genus": summary["genus"],
        "watertight": bool(summary["watertight"]),
    }


def measure(
    run: Path,
    steps: list[int],
    bias: float,
    shard: tuple[int, int],
    rows_file: Path,
    quick: bool = False,
    cache: Path = CACHE,
) -> None:
    """Rows of this shard's (candidate, input) pairs appended to ``rows_file`` (rows there are kept);
    ``quick``: one thin-walled and one solid val input besides the carton.
    """
    config = replace(FULL, metric_points=30_000)
    done = set()
    if rows_file.exists():
        done = {
            (r["candidate"], r["case"], r["group"])
            for r in map(json.loads, rows_file.read_text().splitlines())
        }
    rows_file.parent.mkdir(parents=True, exist_ok=True)
    from models.nets.weights import GRID_RELEASES

    candidates = [("shipped", GRID_RELEASES["solid"])] + [
        (f"step {s}", candidate_folder(run, s, cache)) for s in steps
    ]
    inputs = val_cases(quick)
    index, count = shard
    jobs = [(label, folder, case) for label, folder in candidates for case in [None, *inputs]]
    with rows_file.open("a") as fh:
        for i, (label, folder, case) in enumerate(jobs):
            name, group = ("carton", "carton") if case is None else (case.name, case.group)
            if i % count != index or (label, name, group) in done:
                continue
            with release_at(folder):
                if case is None:
                    row = {"case": name, "group": group, **carton_row(label, bias)}
                else:
                    row = run_case(case, METHOD, config, refine="auto", method_values={"unseen_bias": bias})
            row["candidate"] = label
            row["method"] = f"{METHOD} {label}"
            fh.write(json.dumps(row) + "\n")
            fh.flush()


def markdown(result: dict) -> str:
    parts = [
        f"`{METHOD}` weights of `{result['run']}` at each candidate step against the shipped solid "
        f"release, unseen_bias {result['unseen_bias']:g}, val split (parts never trained on, never "
        f"benchmarked), unit cube of the reference; machine: {result['machine'].get('cpu', '?')}, "
        f"{result['machine'].get('cores', '?')} cores. Generated by `python -m bench.prior_checkpoints`."
    ]
    parts.append("**all val inputs**\n\n" + group_table(result["overall"], COLUMNS))
    for group, entries in result["by_group"].items():
        parts.append(f"**{group}**\n\n" + group_table(entries, COLUMNS))
    carton = ["| candidate | volume cm^3 | genus | watertight |", "|---|---|---|---|"]
    for row in result["carton"]:
        carton.append(f"| {row['candidate']} | {row['volume_cm3']} | {row['genus']} | {row['watertight']} |")
    parts.append(
        "**quickstart carton** (`samples/milk.pcd`, one Kinect view, no reference)\n\n" + "\n".join(carton)
    )
    return "\n\n".join(parts)


def summary_with_carton(rows: list[dict]) -> dict:
    """The result fields of a bench over val inputs and the carton: the measured rows, their
    means overall and per group, and the carton's rows apart (it has no reference).
    """
    measured = [r for r in rows if r["group"] != "carton"]
    return {
        "convention": "unit cube of the reference mesh (Occupancy Networks)",
        "rows": measured,
        "overall": summarise([{**r, "all": "all"} for r in measured], "all")["all"],
        "by_group": summarise(measured, "group"),
        "carton": [r for r in rows if r["group"] == "carton"],
    }


def publish(rows: list[dict], run: Path, bias: float, out: Path, doc: Path) -> dict:
    result = {
        "bench": "prior_checkpoints",
        **stamp(),
        "run": str(run),
        "method": METHOD,
        "unseen_bias": bias,
        **summary_with_carton(rows),
    }
    write_json(out, result)
    doc.write_text("# Grid-prior checkpoints on meshes (validation split)\n\n" + markdown(result) + "\n")
    print(markdown(result))
    return result


def main(argv: list[str] | None = None) -> dict | None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="the training run (its checkpoints/ folder)")
    parser.add_argument("--steps", default="", help="comma-separated candidate steps (measure only)")
    parser.add_argument("--unseen-bias", type=float, default=0.0, help="the bias every candidate runs at")
    parser.add_argument("--shard", help="i/n: measure every n-th (candidate, input) from the i-th, rows only")
    parser.add_argument("--quick", action="store_true", help="one thin-walled and one solid val input")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--doc", type=Path, default=DOC)
    args = parser.parse_args(argv)
    rows_file = CACHE / f"{args.run.name}-bias{args.unseen_bias:g}{'-quick' if args.quick else ''}.jsonl"
    steps = [int(s) for s in args.steps.split(",") if s.strip()]
    if steps:
        measure(
            args.run,
            steps,
            args.unseen_bias,
            parse_shard(parser, args.shard) if args.shard else (0, 1),
            rows_file,
            args.quick,
        )
    if args.shard:
        return None
    rows = [json.loads(line) for line in rows_file.read_text().splitlines() if line.strip()]
    return publish(rows, args.run, args.unseen_bias, args.out, args.doc)


if __name__ == "__main__":
    main()
