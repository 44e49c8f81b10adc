"""Occupancy providers' speed for the tile pre-flight: seconds to build one tile's provider and
occupancy queries per second, for every method in ``models.scene.providers.OCCUPANCY_PROVIDERS``.

    nice -n 10 python -m bench.scene_provider_rate            # writes bench/results/scene_provider_rate.json

One tile = 20 000 points of a 40 mm bar segment with true normals, put into the unit sphere as
``models.scene.tiling`` does; the provider is built once for its imports and weights, then
``--repeats`` times more, kept alive (median seconds; resident-memory growth per provider =
``provider_bytes``) and queried with ``--queries`` points in batches of 4 096 (the size of a refined block's calls).
``models.scene.providers.QUERIES_PER_SECOND``, ``BUILD_SECONDS`` and ``PROVIDER_BYTES`` quote these numbers: the
machine is shared (2 cores, a training run beside it), so the load average is recorded too.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from bench.env import RESULTS, stamp, write_json
from bench.quality import _csv


def tile_cloud(n: int = 20_000):
    """A 120 x 40 x 40 mm bar's surface points (and normals) in the unit sphere."""
    import trimesh

    from models.data.sampling import surface_samples
    from models.preprocess import normalize_unit_sphere
    from models.structures import PointCloud

    bar = trimesh.creation.box(extents=[120.0, 40.0, 40.0])
    p, nrm = surface_samples(bar, n, 0)
    unit, _ = normalize_unit_sphere(
        PointCloud(points=p.astype(np.float32), normals=nrm.astype(np.float32), units="mm")
    )
    return unit


def _rss() -> int:
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) * 1024 for line in fh if line.startswith("VmRSS:"))


def measure(name: str, queries: int, repeats: int) -> dict:
    from models.registry import get_method
    from models.scene.providers import get_provider

    cloud = tile_cloud()
    factory = get_provider(name, get_method(name).options(resolution=64))
    factory(cloud)(np.zeros((8, 3), dtype=np.float32))  # first-use imports and weights, not counted
    builds, kept = [], []
    rss = _rss()
    for _ in range(repeats):
        t = time.perf_counter()
        kept.append(factory(cloud))  # kept alive, as a slab of tiles keeps its providers
        builds.append(time.perf_counter() - t)
    provider_bytes = max(_rss() - rss, 0) / repeats
    occupancy = kept[-1]
    q = np.random.default_rng(0).uniform(-1, 1, (queries, 3)).astype(np.float32)
    t = time.perf_counter()
    for s in range(0, queries, 4096):
        occupancy(q[s : s + 4096])
    seconds = time.perf_counter() - t
    return {
        "method": name,
        "build_seconds": float(np.median(builds)),
        "provider_bytes": int(provider_bytes),
        "queries": queries,
        "query_seconds": seconds,
        "queries_per_second": queries / seconds,
    }


def main(argv: list[str] | None = None) -> dict:
    from models.scene.providers import OCCUPANCY_PROVIDERS

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--queries", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=4)
    parser.add_argument("--methods", help="comma-separated (default: every method with a field)")
    parser.add_argument("--out", type=Path, default=RESULTS / "scene_provider_rate.json")
    args = parser.parse_args(argv)
    started = stamp()
    rows = [measure(name, args.queries, args.repeats) for name in _csv(args.methods) or OCCUPANCY_PROVIDERS]
    result = {"started": started, "finished": stamp(), "rows": rows}
    write_json(args.out, result)
    print(json.dumps(rows, indent=1))
    return result


if __name__ == "__main__":
    main()
