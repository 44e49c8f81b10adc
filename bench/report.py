"""Regenerate ``docs/benchmarks.md`` (and its PNG plots in ``docs/figures/``) from every result.

    python -m bench.report                       # bench/results -> docs/benchmarks.md
    python -m bench.report --results DIR --doc OUT.md --figures DIR

Reads every ``bench/results/<name>.json`` (and ``<name>.jsonl``); for a bench that has only a
quick result (``bench/results/quick/<name>.json``, written by ``python -m bench <name> --quick``),
that one is shown, labelled "quick". Each section names the machine, the commit and the load
average the numbers were measured with, and where model numbers appear, their convention (unit
cube of the reference, or metres) and the baseline they are compared with. Sections come from a
registry of renderers (``RENDERERS``); a result nobody registered yet is still shown, as a
generic table of its rows. Nothing is computed here that a bench did not measure: the report
only formats and plots the JSON.

Commit of a result: the ``commit`` the bench recorded, else the run record of ``python -m bench``
(``runs.json``), else the commit that last changed the result file (``git log``), said as such.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from bench.env import FIGURES, RESULTS, ROOT, pyplot
from bench.registry import BENCHES

DOC = ROOT / "docs" / "benchmarks.md"
#: bench name -> the order of sections in the document (unknown names follow, sorted)
ORDER = (
    "real_meshes_grid",
    "real_meshes_grid_noposes",
    "real_meshes_grid_sight",
    "real_meshes_grid_misses",
    "real_meshes_c2r3d_sight",
    "quality_grid",
    "quality_grid_refine",
    "quality",
    "quality_network",
    "real_meshes",
    "real_meshes_default",
    "real_meshes_sight",
    "quality_grid_prior_sight",
    "quality_c2r3d_sight",
    "sight_lines",
    "sight_lines_misses",
    "sight_lines_misses_gap3",
    "sight_lines_returns",
    "quality_sight",
    "baselines",
    "robustness",
    "scale",
    "meshing",
    "decoder_speed",
    "parse_speed",
    "export_lod",
    "data_speed",
    "train_sweep",
    "completion",
    "scene_scale",
    "reliability_chaos",
)
#: figures that benches draw themselves, by result name (shown under their section); a result's
#: own ``docs/figures/<name>*.png`` are found without an entry here
OWN_FIGURES: dict[str, tuple[str, ...]] = {
    "reliability_chaos": ("reliability_kills.png", "reliability_broker.png"),
}
#: the methods the quality bench compares (the report names those not registered)
ISSUE_METHODS = (
    "c2r3d",
    "c2r3d-nocomplete",
    "ablation-no_dc",
    "ablation-no_lsa",
    "ablation-no_ba",
    "poisson",
    "ball-pivoting",
    "alpha",
)
#: the paper's speed figure: the number to beat, quoted with its card
PAPER_SECONDS = "13.2 s per object on an RTX 4070 (the paper)"


@dataclass(frozen=True)
class Result:
    """One bench's result file, read."""

    name: str
    path: Path
    data: dict | list
    mode: str
    """quick | full"""
    run: dict
    """its ``runs.json`` record, or {}"""


@dataclass(frozen=True)
class Section:
    """What a renderer returns."""

    title: str
    body: str
    """Markdown (tables, notes)"""
    figures: tuple[Path, ...] = ()
    convention: str = ""
    """the convention of its model numbers (unit cube / metres), empty when none"""
    baseline: str = ""
    """what its model numbers are compared with, empty when none"""


# ---------------------------------------------------------------------------- reading


def _read(path: Path) -> dict | list:
    if path.suffix == ".jsonl":
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return json.loads(path.read_text())


def collect(results: Path = RESULTS) -> list[Result]:
    """Every result under ``results`` (full ones first, quick ones where no full one exists)."""
    found: dict[str, Result] = {}
    quick_dir = results / "quick"
    for folder, mode in ((results, "full"), (quick_dir, "quick")):
        runs_path = folder / "runs.json"
        runs = json.loads(runs_path.read_text()) if runs_path.exists() else {}
        for path in sorted(folder.glob("*.json")) + sorted(folder.glob("*.jsonl")):
            name = path.stem
            if name == "runs" or name in found:
                continue
            try:
                data = _read(path)
            except (OSError, json.JSONDecodeError):
                continue
            declared = data.get("mode") if isinstance(data, dict) else None
            found[name] = Result(name, path, data, declared or mode, runs.get(name, {}))
    rank = {n: i for i, n in enumerate(ORDER)}
    return sorted(found.values(), key=lambda r: (rank.get(r.name, len(ORDER)), r.name))


def _git_commit_of(path: Path) -> str | None:
    try:
        out = subprocess.run(
            ["git", "log", "-1", "--format=%h %cd", "--date=format:%Y-%m-%d %H:%M", "--", str(path)],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=20,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return out or None


def _meta(data) -> dict:
    """The dict holding a result's machine/commit/load: the result itself, or a nested record such
    as ``{"started": bench.env.stamp()}``.
    """
    if not isinstance(data, dict):
        return {}
    if "machine" in data or "commit" in data:
        return data
    for v in data.values():
        if isinstance(v, dict) and ("machine" in v or "commit" in v):
            return v
    return data


def machine_of(r: Result) -> str:
    """The machine a result names, in one line ('not recorded' when it names none)."""
    d = _meta(r.data) or r.data
    m = d.get("machine") if isinstance(d, dict) else None
    if m is None and isinstance(d, list) and d and isinstance(d[0], dict) and "cpu" in d[0]:
        m = {"cpu": d[0]["cpu"], "threads": d[0].get("threads")}
    if m is None and r.run.get("machine"):
        m = r.run["machine"]
    if isinstance(m, str):
        return m
    if isinstance(m, dict):
        parts = [m.get("cpu", "unknown CPU")]
        cores = m.get("cores", m.get("cpu_count"))
        if cores:
            parts.append(f"{cores} cores")
        if m.get("threads") or m.get("torch_threads"):
            parts.append(f"{m.get('threads') or m.get('torch_threads')} torch threads")
        if "gpu" in m:
            parts.append(m["gpu"] or "no GPU")
        return ", ".join(str(p) for p in parts)
    return "not recorded"


def commit_of(r: Result) -> str:
    d = _meta(r.data)
    if isinstance(d, dict) and d.get("commit"):
        return f"`{d['commit']}`"
    if r.run.get("commit"):
        return f"`{r.run['commit']}` (run record)"
    git = _git_commit_of(r.path)
    if git:
        h, _, when = git.partition(" ")
        return f"`{h}` (the commit that last changed the result file, {when} UTC)"
    return "not recorded (uncommitted result)"


def load_of(r: Result) -> str:
    d = _meta(r.data)
    m = d.get("machine") if isinstance(d.get("machine"), dict) else {}
    for before, after in (
        (d.get("load_average"), d.get("load_average_after")),
        (d.get("load_average_before"), d.get("load_average_after")),
        (m.get("load_average_before"), m.get("load_average_after")),
        (m.get("loadavg_1min_before"), m.get("loadavg_1min_after")),
        (r.run.get("load_average"), r.run.get("load_average_after")),
    ):
        if before is None:
            continue
        b = before[0] if isinstance(before, list) else before
        a = after[0] if isinstance(after, list) else after
        return f"{b:.1f}" + (f" -> {a:.1f}" if a is not None else "")
    return "not recorded"


# ---------------------------------------------------------------------------- formatting


def _cell(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if v == 0:
            return "0"
        if abs(v) >= 1e5 or abs(v) < 1e-3:
            return f"{v:.3g}"
        return f"{v:.4g}"
    if isinstance(v, int):
        return f"{v:,}"
    return str(v).replace("|", "/")


def table(rows: list[dict], columns: list[str] | None = None, limit: int = 14) -> str:
    """Markdown table of the scalar fields of ``rows`` (``columns`` or the first ``limit`` seen)."""
    if not rows:
        return "_no rows_"
    if columns is None:
        columns = []
        for r in rows:
            for k, v in r.items():
                if k not in columns and (v is None or isinstance(v, (str, int, float, bool))):
                    columns.append(k)
        columns = columns[:limit]
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for r in rows:
        lines.append("| " + " | ".join(_cell(r.get(c)) for c in columns) + " |")
    return "\n".join(lines)


def _rows_of(data) -> list[dict] | None:
    if isinstance(data, list) and data and isinstance(data[0], dict):
        return data
    if isinstance(data, dict):
        for key in ("rows", "results"):
            v = data.get(key)
            if isinstance(v, list) and v and isinstance(v[0], dict):
                return v
    return None


# ---------------------------------------------------------------------------- renderers


def _scalars(d: dict) -> dict:
    return {k: v for k, v in d.items() if isinstance(v, (str, int, float, bool)) or v is None}


def render_generic(r: Result, figures: Path) -> Section:
    """Every list of row dicts as a table, every dict of scalars as a list (no renderer needed)."""
    rows = _rows_of(r.data)
    if rows is not None and not (isinstance(r.data, dict) and len(r.data) > 2):
        body = table(rows)
    elif isinstance(r.data, dict):
        blocks = []
        top = _scalars(r.data)
        if top:
            blocks.append("\n".join(f"- {k}: {_cell(v)}" for k, v in top.items()))
        for key, v in r.data.items():
            if isinstance(v, list) and v and isinstance(v[0], dict):
                blocks.append(f"**{key}**\n\n" + table(v))
            elif isinstance(v, dict) and v is not _meta(r.data) and _scalars(v):
                blocks.append(
                    f"**{key}**\n\n" + "\n".join(f"- {k}: {_cell(x)}" for k, x in _scalars(v).items())
                )
        body = "\n\n".join(blocks) or "_no scalar fields_"
    else:
        body = "_unrecognised result format_"
    d = r.data if isinstance(r.data, dict) else {}
    own = sorted(figures.glob(f"{r.name}*.png")) + [
        figures / n for n in OWN_FIGURES.get(r.name, ()) if (figures / n).exists()
    ]
    return Section(
        r.name.replace("_", " "),
        body,
        tuple(own),
        convention=str(d.get("convention", "")),
        baseline=str(d.get("baseline", "")),
    )


#: section titles of the quality results (other ``quality_*`` files get their name)
QUALITY_TITLES = {
    "quality": "Quality: every method on the same inputs",
    "quality_default": "Quality with the product's defaults: c2r3d (4 views, anchored, refined) against the baselines",
    "quality_views": "Test-time views: c2r3d with 1 view and with the default",
    "quality_sight": "Lines of sight on the synthetic test split: with and without, and Poisson clipped by the depth hull",
    "quality_grid_prior_sight": "Lines of sight on the synthetic test split: grid-prior with and without (ADR 0003)",
    "quality_c2r3d_sight": "Lines of sight on the synthetic test split: c2r3d (the paper's networks) with and without (ADR 0003)",
    "real_meshes": "Real part meshes scanned like a tripod scanner: every classical method, with and without poses",
    "real_meshes_default": "Real part meshes: the default-method decision (tripod-2 with poses, ADR 0002)",
    "real_meshes_sight": "Lines of sight on the real-mesh set (scanner poses): with and without",
    "real_meshes_grid": "Real part meshes with poses: grid-prior against the baselines (ADR 0004)",
    "real_meshes_grid_noposes": "Real part meshes without poses: grid-prior against the baselines (ADR 0004)",
    "real_meshes_grid_sight": "Real part meshes with poses: grid-prior with and without lines of sight (ADR 0003)",
    "real_meshes_grid_misses": "Real part meshes with poses: grid-prior with the sweep's no-return rays (sight_lines=misses, ADR 0003)",
    "real_meshes_c2r3d_sight": "Real part meshes with poses: c2r3d (the paper's networks) with and without lines of sight (ADR 0003)",
    "real_meshes_grid_shipped": "Fine-tuning check, real meshes with poses: the shipped grid-prior weights (ADR 0004)",
    "real_meshes_grid_candidate": "Fine-tuning check, real meshes with poses: the fine-tuned candidate (ADR 0004)",
    "real_meshes_noposes_grid_shipped": "Fine-tuning check, real meshes without poses: the shipped weights (ADR 0004)",
    "real_meshes_noposes_grid_candidate": "Fine-tuning check, real meshes without poses: the candidate (ADR 0004)",
    "quality_grid_shipped": "Fine-tuning check, synthetic split: the shipped grid-prior weights (ADR 0004)",
    "quality_grid_candidate": "Fine-tuning check, synthetic split: the fine-tuned candidate (ADR 0004)",
    "quality_grid": "Synthetic test split: grid-prior against the baselines (ADR 0004, refine off)",
    "quality_grid_refine": "Synthetic test split: grid-prior with its default refinement",
    "solid_default": "Solid parts: grid-prior-solid, the default and implicit-hoppe (ADR 0037's decision run)",
}
#: headline metrics against Poisson (which way is better: ``bench.quality.LOWER_IS_BETTER``)
HEADLINE_METRICS = ("cd_l1", "f@1%", "nc", "iou")


def render_quality(r: Result, figures: Path) -> Section:
    from bench import quality

    d = r.data
    cfg = d.get("config", {})
    intro = (
        f"Methods: {', '.join(cfg.get('methods', []))}; parts {cfg.get('parts')}, presets "
        f"{', '.join(cfg.get('presets', []))}; resolution {cfg.get('resolution')}, "
        f"{cfg.get('metric_points')} metric samples, at most {cfg.get('max_points', 200_000)} points per scan "
        f"(seeded subsample); {_runs_line(d)}. Rows are means over the parts of a group; `ok/runs` "
        "counts the runs that produced a mesh. `watertight` is the watertight share; `fidelity@1%diag` "
        "the share of input points within 1 % of the scan's diagonal of the mesh. "
        "`python -m bench.quality` runs one part per family (full mode), `--parts all` the whole split."
    )
    absent = [m for m in ISSUE_METHODS if m not in cfg.get("methods", [])]
    if absent:
        intro += f" Not in this table because this run did not include them: {', '.join(absent)}."
    if cfg.get("refine") or cfg.get("views"):
        views = ", ".join("default" if v is None else str(v) for v in cfg.get("views", [None]))
        intro += (
            f" Refine modes {', '.join(cfg.get('refine', ['off']))} (rows `+refine` were refined), test-time "
            f"views of the learned methods: {views} (default = {cfg.get('default_views', '?')}; rows "
            "`+views<n>` name a count)."
        )
    if cfg.get("anchor"):
        intro += (
            f" Anchor modes of the learned methods: {', '.join(cfg['anchor'])} (rows `+anchor-<mode>` name a "
            "mode other than the default `auto`, `models.nets.anchor`)."
        )
    return Section(
        QUALITY_TITLES.get(r.name, f"Quality: {r.name}"),
        intro + "\n\n" + headline(d) + "\n\n" + quality.markdown(d),
        tuple(quality.plots(d, figures, r.name)),
        convention=d.get("convention", ""),
        baseline=d.get("baseline", ""),
    )


def render_sight_lines(r: Result, figures: Path) -> Section:
    from bench import sight_lines

    d = r.data
    intro = (
        "How conservative the lines of sight are (`models.preprocess.sight`): the share of grid points "
        "inside the true solid that they label free (the bound is at most 0.1 %), the share outside it "
        f"that they label free, and their speed; {_runs_line(d)}. `python -m bench.sight_lines`."
    )
    config = d.get("config", {})
    gap = config.get("no_return_gap_bins")
    gap_text = f"{gap:g} bins" if gap is not None else "the default distance"
    return Section(
        "Lines of sight: carved share of the true solid and speed"
        + (
            f" (with the sweeps' no-return rays {gap_text} from every return)"
            if config.get("no_return_rays")
            else ""
        ),
        intro + "\n\n" + sight_lines.markdown(d),
        convention=d.get("convention", ""),
    )


def render_refine_variants(r: Result, figures: Path) -> Section:
    from bench import refine_variants

    d = r.data
    cfg = d.get("config", {})
    intro = (
        f"`{cfg.get('method')}` (anchor {cfg.get('anchor', 'none: before scan anchoring')}) reconstructs each input "
        f"once, refine off; every variant post-processes that same mesh. {cfg.get('split')} split, parts "
        f"{cfg.get('parts')}, presets {', '.join(cfg.get('presets', []))}, resolution {cfg.get('resolution')}; "
        f"{len(d.get('rows', [])) // (len(cfg.get('variants', [])) + 1)} inputs, "
        f"{d.get('reused_inputs', 0)} of them measured by the shards and read from the row cache. "
        "`seconds` = the reconstruction plus the variant's post-processing (the reconstruction ran once)."
    )
    return Section(
        f"Refinement variants ({r.name})",
        intro + "\n\n" + refine_variants.markdown(d),
        (),
        convention=d.get("convention", ""),
        baseline=d.get("baseline", ""),
    )


def _runs_line(d: dict) -> str:
    """How many runs and how long: a resumed or sharded run reused cached rows, so its own wall
    time is not the measurement's; the rows' own seconds are.
    """
    rows = d.get("rows", [])
    reused = int(d.get("reused_rows", 0))
    if not reused:
        return f"{len(rows)} runs in {d.get('wall_seconds', 0):.0f} s"
    total = sum(float(r.get("seconds") or 0) for r in rows)
    return (
        f"{len(rows)} runs, {reused} of them measured by earlier shards or interrupted runs and "
        f"reused from the row cache; {total:.0f} s of reconstruction in all (the rows' own seconds)"
    )


def headline(d: dict) -> str:
    """Each learned method against Poisson on the synthetic groups (ratios from one run)."""
    from bench.quality import LOWER_IS_BETTER

    rows = d.get("rows", [])
    learned = {r["method"] for r in rows if r.get("learned")}
    lines = []
    for method in dict.fromkeys(r["method"] for r in rows):
        if method not in learned:
            continue
        mine = [r for r in rows if r["method"] == method]
        ok = [r for r in mine if r["status"] == "ok"]
        if not ok:
            lines.append(f"- **{method}**: {mine[0]['status']} at this commit: no number is reported for it.")
            continue
        pairs = [
            (
                r,
                next(
                    (
                        p
                        for p in rows
                        if p["method"] == "poisson" and p["case"] == r["case"] and p["group"] == r["group"]
                    ),
                    None,
                ),
            )
            for r in ok
        ]
        pairs = [
            (a, b) for a, b in pairs if b is not None and b["status"] == "ok" and a.get("f@1%") is not None
        ]
        if not pairs:
            continue
        parts = []
        for key in HEADLINE_METRICS:
            higher = key not in LOWER_IS_BETTER
            both = [(a[key], b[key]) for a, b in pairs if a.get(key) is not None and b.get(key) is not None]
            if not both:
                continue
            ma, mb = (sum(x[i] for x in both) / len(both) for i in (0, 1))
            wins = sum((x > y) if higher else (x < y) for x, y in both)
            label = "lower" if not higher else "higher"
            parts.append(f"{key} {ma:.4g} vs {mb:.4g} ({label} on {wins}/{len(both)})")
        watertight = (
            sum(bool(a.get("watertight")) for a, _ in pairs),
            sum(bool(b.get("watertight")) for _, b in pairs),
        )
        lines.append(
            f"- **{method} vs poisson**, same {len(pairs)} inputs, means: "
            + "; ".join(parts)
            + f"; watertight {watertight[0]} vs {watertight[1]} of {len(pairs)}."
        )
    best = []
    for group, entries in d.get("by_group", {}).items():
        scored = {m: e["f@1%"] for m, e in entries.items() if e.get("ok") and e.get("f@1%") is not None}
        if scored:
            top = max(scored, key=scored.get)
            best.append(f"{group}: **{top}** ({scored[top]:.3f})")
    if best:
        lines.append("- Highest mean F@1% per input group: " + "; ".join(best) + ".")
    return "\n".join(lines) if lines else ""


def render_robustness(r: Result, figures: Path) -> Section:
    from bench import robustness

    d = r.data
    cfg = d.get("config", {})
    intro = (
        f"Parts {cfg.get('parts')} (clean 4-view scans, {cfg.get('base_points')} points), levels "
        f"{cfg.get('levels')}; resolution {cfg.get('resolution')}. One plot per metric, one line per method."
    )
    figs = tuple(robustness.plots(d, figures, r.name))
    return Section(
        "Robustness: noise, outliers, missing data",
        intro + "\n\n" + robustness.markdown(d),
        figs,
        convention=d.get("convention", ""),
        baseline=d.get("baseline", ""),
    )


def render_scale(r: Result, figures: Path) -> Section:
    from bench import scale

    d = r.data
    intro = (
        f"Input: {d.get('input')}. Each row is a fresh process; peak memory is its VmHWM. "
        f"The figure to beat: {PAPER_SECONDS}; absolute seconds here are this machine's only."
    )
    learned = [
        r
        for r in d.get("rows", [])
        if r.get("status") == "ok"
        and r["method"].startswith("c2r3d")
        and r["threads"] == d.get("slope_threads")
    ]
    # one line per network: the size nearest the paper's 3000 input points
    nearest: dict[str, dict] = {}
    for row in learned:
        key = abs(math.log(row["points"] / 3000))
        if row["method"] not in nearest or key < abs(math.log(nearest[row["method"]]["points"] / 3000)):
            nearest[row["method"]] = row
    for row in nearest.values():
        intro += (
            f"\n- {row['method']}, {row['points']:,} points: {row['total']:.1f} s end to end (reconstruct "
            f"{row['reconstruct']:.1f} s) on this CPU, against the paper's 13.2 s on an RTX 4070: different "
            "hardware, so not a ratio."
        )
    return Section(
        "Speed and scale: input size, stages, memory, threads",
        intro + "\n\n" + scale.markdown(d),
        tuple(scale.plots(d, figures, r.name)),
        baseline=d.get("baseline", ""),
    )


def render_baselines(r: Result, figures: Path) -> Section:
    from bench.baselines import markdown

    d = r.data
    return Section(
        "Classical baselines on primitives, parts and the T-LESS sample",
        f"Resolution {d.get('resolution')}, {d.get('metric_points')} metric samples.\n\n"
        + markdown(d["rows"]),
        convention=d.get("convention", "unit cube of the reference"),
        baseline="the classical methods against each other (no learned method in this bench)",
    )


def render_quality_network(r: Result, figures: Path) -> Section:
    from bench.quality_network import family_table, markdown

    d = r.data
    s = d.get("settings", {})
    summary = d["summary"]
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(9, 3.6))
    names = list(summary)
    keys = (("iou", "IoU"), ("fscore@0.01", "F@1%"), ("normal_consistency", "NC"))
    width = 0.8 / len(keys)
    for i, (key, label) in enumerate(keys):
        vals = [summary[n]["mean"].get(key) or 0.0 for n in names]
        ax.bar([j + (i - 1) * width for j in range(len(names))], vals, width, label=label)
    ax.set_xticks(range(len(names)), names, rotation=20, ha="right", fontsize=8)
    ax.set_ylim(0, 1)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    ax.set_title(f"synthetic test split, {s.get('preset')} scans (higher is better)", fontsize=9)
    fig.tight_layout()
    figures.mkdir(parents=True, exist_ok=True)
    path = figures / "quality_network.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return Section(
        "Occupancy network, its ablations and the two-stage method vs Poisson and ball pivoting",
        f"Preset {s.get('preset')}, resolution {s.get('resolution')}, {s.get('n_samples')} samples; "
        f"machine: {d.get('machine', 'not recorded')}; bench wall time {d.get('wall_s', 0):.0f} s.\n\n"
        + markdown(summary)
        + "\n\nIoU per family:\n\n"
        + family_table(summary)
        + f"\n\n![quality_network](figures/{path.name})",
        convention=f"{s.get('normalise', 'unit_cube')} (Occupancy Networks), F-score at 1 %",
        baseline="screened Poisson and ball pivoting, same inputs, same run",
    )


def render_meshing(r: Result, figures: Path) -> Section:
    rows = r.data["rows"]
    cols = [
        "shape",
        "resolution",
        "dense_queries",
        "c2f_queries",
        "query_ratio",
        "dense_seconds",
        "c2f_seconds",
        "speedup",
        "chamfer_l1_c2f_vs_dense",
    ]
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(9, 3.8))
    labels = [f"{x['shape']} {x['resolution']}³" for x in rows]
    ax.bar(range(len(rows)), [x["query_ratio"] for x in rows], label="queries dense / c2f")
    ax.plot(range(len(rows)), [x["speedup"] for x in rows], "ko", label="seconds dense / c2f")
    ax.set_xticks(range(len(rows)), labels, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("ratio (dense / coarse-to-fine)")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    figures.mkdir(parents=True, exist_ok=True)
    path = figures / "meshing_ratio.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return Section(
        "Meshing: dense vs coarse-to-fine",
        "Query counts are exact; seconds are contended. CD-L1 between the two meshes as a share of "
        "the dense mesh's bounding box (0 = identical).\n\n" + table(rows, cols),
        (path,),
        convention="CD-L1 in the dense mesh's bounding box",
        baseline="dense extraction (the reference)",
    )


def render_decoder_speed(r: Result, figures: Path) -> Section:
    from bench.decoder_speed import markdown

    return Section(
        "Occupancy decoding: pass size and precision (CPU)",
        "One run, same inputs, weights and grid for every setting; the shipped default is "
        f"`{r.data['config']['defaults']}`.\n\n" + markdown(r.data),
        convention="metrics in the unit cube of the reference part (Occupancy Networks)",
        baseline="the same network decoded in one float32 pass of 65 536 queries (the old default)",
    )


def render_parse_speed(r: Result, figures: Path) -> Section:
    d = r.data
    rows = []
    for fmt, x in d.get("results", {}).items():
        rows.append(
            {
                "format": fmt,
                "points": x.get("points"),
                "file MB": x.get("file_bytes", 0) / 1e6,
                "best s": x.get("seconds_best"),
                "M points/s": x.get("points_per_s", 0) / 1e6,
                "peak MB": x.get("peak_rss_bytes", 0) / 1e6,
            }
        )
    goals = d.get("goals", {})
    return Section(
        "I/O: parse speed and peak memory",
        f"Goals: >= {goals.get('points_per_s', 0) / 1e6:.0f} M points/s, <= "
        f"{goals.get('peak_rss_bytes', 0) / 1e9:.1f} GB peak.\n\n" + table(rows),
    )


def render_export_lod(r: Result, figures: Path) -> Section:
    from bench.export_lod import markdown

    d = r.data
    return Section(
        "Export and LODs",
        markdown(d["results"], tuple(d.get("formats", ()))),
        convention=str(d.get("chamfer", "")),
        baseline="the full-resolution mesh",
    )


def render_data_speed(r: Result, figures: Path) -> Section:
    d = r.data
    rows = [
        {"what": "parts per minute, one core", "value": d.get("parts", {}).get("parts_per_min_one_core")},
        {"what": "shards per minute, one core", "value": d.get("shards", {}).get("shards_per_min_one_core")},
        {
            "what": "shards per minute, two workers",
            "value": d.get("shards", {}).get("shards_per_min_two_workers"),
        },
        {"what": "MB per shard", "value": d.get("shards", {}).get("mb_per_shard")},
    ]
    for k, v in d.get("sampling", {}).items():
        rows.append({"what": k, "value": v})
    return Section("Synthetic data generation speed", table(rows, ["what", "value"]))


def render_train_sweep(r: Result, figures: Path) -> Section:
    rows = r.data if isinstance(r.data, list) else r.data.get("rows", [])
    cols = [
        "preset",
        "batch",
        "points",
        "queries",
        "bf16",
        "parameters",
        "median_s_per_step",
        "min_s_per_step",
    ]
    return Section("Training step time (fp32 vs bf16)", table(rows, cols))


#: bench name -> renderer (result, figures folder) -> Section
RENDERERS: dict[str, Callable[[Result, Path], Section]] = {
    "decoder_speed": render_decoder_speed,
    "quality": render_quality,
    "robustness": render_robustness,
    "scale": render_scale,
    "baselines": render_baselines,
    "quality_network": render_quality_network,
    "meshing": render_meshing,
    "parse_speed": render_parse_speed,
    "export_lod": render_export_lod,
    "data_speed": render_data_speed,
    "train_sweep": render_train_sweep,
    "refine_variants": render_refine_variants,
    "real_meshes": render_quality,
    "solid_default": render_quality,
    "sight_lines": render_sight_lines,
}


def _family(name: str) -> str:
    """``scale_gpu`` -> ``scale``: a variant of a registered bench (e.g. a GPU run written with
    ``--out bench/results/scale_gpu.json``) is drawn by that bench's renderer.
    """
    best = ""
    for known in RENDERERS:
        if name.startswith(known + "_") and len(known) > len(best):
            best = known
    return best


def render(r: Result, figures: Path) -> Section:
    """The registered renderer, or the generic one when it is missing or the format changed."""
    fn = RENDERERS.get(r.name) or RENDERERS.get(_family(r.name), render_generic)
    try:
        return fn(r, figures)
    except (KeyError, TypeError, ValueError, AttributeError, ImportError) as exc:
        # a bench changed its JSON: still show its rows, and say the renderer needs an update
        s = render_generic(r, figures)
        return Section(
            s.title, f"_(renderer fell back to a generic table: {type(exc).__name__}: {exc})_\n\n" + s.body
        )


#: bench/service_load.py writes its table into docs/service.md between these markers (no JSON)
SERVICE_DOC = ROOT / "docs" / "service.md"
SERVICE_MARKS = ("<!-- bench:service -->", "<!-- /bench:service -->")


def service_section(doc: Path = SERVICE_DOC) -> Section | None:
    """The service bench's table, copied from ``docs/service.md`` (None when it is not there)."""
    if not doc.exists():
        return None
    text = doc.read_text()
    start, end = SERVICE_MARKS
    if start not in text or end not in text:
        return None
    block = text[text.index(start) + len(start) : text.index(end)].strip()
    git = _git_commit_of(doc)
    where = f"commit `{git.split()[0]}` of docs/service.md" if git else "docs/service.md (uncommitted)"
    return Section(
        "Service: throughput, latency, overhead over the CLI",
        f"_Copied from docs/service.md ({where}), written by `python bench/service_load.py`, which "
        "names its machine below._\n\n" + block,
        baseline="the same job through the CLI and the library",
    )


# ---------------------------------------------------------------------------- document


def build(results: Path = RESULTS, doc: Path = DOC, figures: Path = FIGURES) -> str:
    """Render every result into ``doc`` (plots into ``figures``); returns the Markdown."""
    found = collect(results)
    rel = Path("figures") if figures.parent == doc.parent else figures
    out = [
        "# C2R3D benchmarks",
        "",
        "Generated by `python -m bench.report` from `bench/results/*.json`; do not edit by hand. "
        "Rerun a bench with `python -m bench <name> [--quick]` (list: `python -m bench list`) or all of "
        "them with `python -m bench all [--quick]`; every section names the machine, commit and load "
        "it was measured with. The machine is shared with other work (2 cores, load average often "
        "above 10): compare rows of one run, read absolute seconds as this machine's only.",
        "",
        "## Contents",
        "",
    ]
    sections = []
    for r in found:
        s = render(r, figures)
        sections.append((r, s))
        out.append(f"- [{s.title}](#{_anchor(s.title.lower())}) ({r.mode})")
    service = service_section()
    if service is not None:
        out.append(f"- [{service.title}](#{_anchor(service.title.lower())}) (full)")
    missing = [
        n for n, b in BENCHES.items() if b.result and Path(b.result).stem not in {r.name for r in found}
    ]
    if missing:
        out.append(f"- not yet run: {', '.join(missing)}")
    out.append("- [The benches](#the-benches): what each one measures and its quick settings")
    gpus = sorted({g for r in found if (g := _gpu_of(r))})
    out += [
        "",
        f"GPU results: {', '.join(gpus)}."
        if gpus
        else "GPU: no GPU result yet (no GPU machine was available to this suite). The speed bench runs "
        "unchanged on one, bounded, results to a folder: `timeout 900 python -m bench.scale --quick "
        "--device cuda --out OUT/scale_gpu.json --figures OUT` (likewise `bench.quality --device cuda`); "
        "copied into bench/results/, a `scale_gpu.json` is drawn like `scale` with the card named.",
        "",
    ]
    for r, s in sections:
        out.append(f"## {s.title}")
        out.append("")
        meta = [
            f"Machine: {machine_of(r)}",
            f"commit {commit_of(r)}",
            f"load average {load_of(r)}",
            f"mode: {r.mode}",
            f"source: `{r.path.relative_to(ROOT) if r.path.is_relative_to(ROOT) else r.path}`",
        ]
        out.append("_" + "; ".join(meta) + "._")
        out.append("")
        if s.convention or s.baseline:
            out.append(
                "Convention: " + (s.convention or "n/a") + ". Baseline: " + (s.baseline or "n/a") + "."
            )
            out.append("")
        out.append(s.body)
        out.append("")
        for f in s.figures:
            name = Path(f).name
            out.append(f"![{name}]({(rel / name).as_posix()})")
            out.append("")
    if service is not None:
        out += [f"## {service.title}", "", f"Baseline: {service.baseline}.", "", service.body, ""]
    runs_path = results / "quick" / "runs.json"
    quick_runs = json.loads(runs_path.read_text()) if runs_path.exists() else {}
    out += ["## The benches", "", bench_table(BENCHES, found, quick_runs), ""]
    text = "\n".join(out).rstrip() + "\n"
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(text)
    return text


def bench_table(benches: dict, found: list[Result], quick_runs: dict | None = None) -> str:
    """One row per registered bench: what it measures, its quick settings, the result shown, and
    its last quick run (``bench/results/quick/runs.json``).
    """
    by_name = {r.name: r for r in found}
    quick_runs = quick_runs or {}
    lines = [
        "| bench | measures | quick mode | result shown | last quick run |",
        "|---|---|---|---|---|",
    ]
    for name, b in benches.items():
        quick = "`" + " ".join(b.quick_args) + "`" if b.quick_args is not None else f"none: {b.skip_quick}"
        stem = Path(b.result).stem if b.result else ""
        r = by_name.get(stem)
        shown = f"{r.mode}, `{r.path.name}`" if r else ("docs/service.md" if not b.result else "not run yet")
        run = quick_runs.get(name, {})
        last = ""
        if run:
            status = run["status"].split(":")[0]
            secs = f", {run['wall_seconds']:.0f} s" if "wall_seconds" in run else ""
            last = f"{status}{secs} ({run.get('utc', '')}, load {run.get('load_average', ['?'])[0]})"
        lines.append(f"| `{name}` | {b.summary} | {quick} | {shown} | {last} |")
    timed = [r for r in quick_runs.values() if "wall_seconds" in r]
    if timed:
        total = sum(r["wall_seconds"] for r in timed)
        lines += [
            "",
            f"The last quick runs took {total:.0f} s in all ({len(timed)} benches run; the skipped ones "
            "cost nothing). A bench marked failed says why in its own output, e.g. weights not shipped yet.",
        ]
    return "\n".join(lines)


def _gpu_of(r: Result) -> str | None:
    m = r.data.get("machine") if isinstance(r.data, dict) else None
    return m.get("gpu") if isinstance(m, dict) else None


def _anchor(title: str) -> str:
    keep = "".join(c for c in title if c.isalnum() or c in " -_")
    return keep.strip().replace(" ", "-")


def main(argv: list[str] | None = None) -> str:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=RESULTS)
    parser.add_argument("--doc", type=Path, default=DOC)
    parser.add_argument("--figures", type=Path, default=FIGURES)
    args = parser.parse_args(argv)
    text = build(args.results, args.doc, args.figures)
    print(f"wrote {args.doc} ({len(text.splitlines())} lines), figures in {args.figures}")
    return text


if __name__ == "__main__":
    main()
