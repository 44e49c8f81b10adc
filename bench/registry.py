"""The registered benchmarks: what each measures, where it writes and its quick and full settings
(run by ``python -m bench``, listed by ``bench/report.py``).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Bench:
    """One registered benchmark."""

    module: str
    """``bench.<module>`` is run as ``python -m``"""
    summary: str
    """what it measures, one line"""
    result: str
    """its JSON file name under ``bench/results/``"""
    quick_args: tuple[str, ...] | None
    """arguments of the quick mode (without the output option); None: no quick mode"""
    full_args: tuple[str, ...] = ()
    """arguments of the full mode (its own defaults when empty)"""
    out_option: str | None = "--out"
    """the option that sets its JSON path (quick mode redirects it); None: fixed path"""
    skip_quick: str = ""
    """why it has no quick mode (printed and recorded when skipped)"""
    quick_timeout_s: float = 900.0
    full_timeout_s: float = 6 * 3600.0


BENCHES: dict[str, Bench] = {
    "parse_speed": Bench(
        "parse_speed",
        "I/O: PLY and LAS parse speed and peak memory",
        "parse_speed.json",
        quick_args=("--points", "200000", "--repeats", "1"),
    ),
    "meshing": Bench(
        "meshing",
        "dense vs coarse-to-fine meshing: queries and seconds",
        "meshing.json",
        quick_args=("--resolutions", "64", "--shapes", "sphere,mlp"),
    ),
    "baselines": Bench(
        "baselines",
        "classical methods on primitives, synthetic parts and the T-LESS sample",
        "baselines.json",
        # alpha is left out of the quick run: its ladder costs ~15 s per 20k-point primitive here,
        # and bench.quality runs it on the same parts anyway
        quick_args=(
            "--parts",
            "1",
            "--presets",
            "clean",
            "--resolution",
            "64",
            "--metric-points",
            "10000",
            "--methods",
            "poisson",
            "ball-pivoting",
        ),
    ),
    "quality": Bench(
        "quality",
        "every registered method on the test split x scanner presets and the real samples "
        "(quick: the default, the solid release and the classical baselines)",
        "quality.json",
        quick_args=("--quick", "--figures", "bench/results/quick"),  # figures beside the quick JSON
    ),
    "robustness": Bench(
        "robustness",
        "metrics as noise, outliers and missing data grow, per method",
        "robustness.json",
        quick_args=("--quick",),
    ),
    "scale": Bench(
        "scale",
        "load -> preprocess -> reconstruct seconds and peak memory, 1k to 10M points; threads 1 vs 2",
        "scale.json",
        quick_args=("--quick",),
    ),
    "quality_network": Bench(
        "quality_network",
        "the occupancy network against screened Poisson on the test split (network engineer's)",
        "quality_network.json",
        quick_args=("--limit", "2", "--n-samples", "20000", "--resolution", "64"),
    ),
    "refine_variants": Bench(
        "refine_variants",
        "post-processing variants of one learned reconstruction per input (val split), with Poisson",
        "refine_variants.json",
        quick_args=("--quick",),
    ),
    "decoder_speed": Bench(
        "decoder_speed",
        "occupancy decoding on the CPU: pass size and bf16 vs fp32, seconds and mesh metrics",
        "decoder_speed.json",
        quick_args=("--parts", "0", "--resolution", "64", "--metric-points", "10000"),
    ),
    "export_lod": Bench(
        "export_lod",
        "LOD faces, file sizes, Chamfer to full resolution, export seconds",
        "export_lod.json",
        quick_args=("--resolutions", "64", "--samples", "obj_06.stl", "--n-samples", "20000"),
    ),
    "data_speed": Bench(
        "data_speed",
        "synthetic parts, scans and shards per minute",
        "data_speed.json",
        quick_args=None,
        out_option=None,
        skip_quick="its main has no size options (2-3 minutes of both cores)",
    ),
    "train_sweep": Bench(
        "train_sweep",
        "seconds per training step of the network presets, fp32 vs bf16",
        "train_sweep.json",
        quick_args=None,
        full_args=("--out", "bench/results/train_sweep.json"),
        out_option=None,
        skip_quick="trains eight fixed configurations; it would compete with a training run",
    ),
    "completion": Bench(
        "completion",
        "stage 1: completion Chamfer per preset; two-stage vs one-stage reconstruction (network engineer's)",
        "completion.json",
        quick_args=("--quick", "--limit", "2", "--pairs-per-preset", "1", "--reconstruct", "0"),
    ),
    "scene_scale": Bench(
        "scene_scale",
        "scene stages vs scan size, tiled reconstruction vs asset size, object separation",
        "scene_scale.json",
        quick_args=("--quick", "--figures", "bench/results/quick"),  # figures beside the quick JSON
    ),
    "chaos": Bench(
        "chaos",
        "worker kills and broker restarts under load, every job audited (writes docs/reliability.md)",
        "reliability_chaos.json",
        quick_args=(
            "--jobs",
            "20",
            "--clients",
            "4",
            "--kills",
            "2",
            "--kill-every",
            "3",
            "--broker-jobs",
            "10",
            "--no-write",
        ),
        out_option=None,
    ),
    "service_load": Bench(
        "service_load",
        "jobs per minute, latency percentiles, overhead over the CLI (writes docs/service.md)",
        "",
        quick_args=None,
        out_option=None,
        skip_quick="it writes its table into docs/service.md; a quick run would replace the full numbers there",
    ),
}
