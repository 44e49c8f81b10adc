"""Coverage-guided fuzzing of every reader in ``models/io`` with atheris.

One harness per reader (the format is forced, so the bytes reach that reader and not the
detector), seeded with the real samples in ``samples/`` plus small valid files generated here
for formats without a sample. The contract checked is the one ``models.io`` documents: only
``InvalidInput`` leaves ``read_cloud`` / ``read_mesh``. Anything else, ``BaseException``
subclasses included (lazrs raises ``pyo3_runtime.PanicException``, which is not an
``Exception``), is a crash: the input is saved under ``--artifacts`` and the harness exits
non-zero. libFuzzer's ``-timeout`` and the per-input peak-RSS check (VmHWM, 2 GiB) turn a slow or huge input into a
failure too.

Each harness runs in its own process, because ``atheris.Fuzz()`` never returns (libFuzzer
exits the process when the run ends)::

    python -m tests.security.fuzz_readers --seconds 600            # every reader, long run
    python -m tests.security.fuzz_readers --format laz --seconds 60
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "samples"
REGRESSIONS = Path(__file__).resolve().parent / "fuzz_regressions"
"""inputs that once crashed a reader; replayed by the test and added to every seed corpus"""

READERS = ("ply", "xyz", "pts", "ptx", "pcd", "e57", "las", "laz", "npy", "npz", "obj", "stl", "off", "glb")
MESH_READERS = ("ply", "obj", "stl", "off", "glb")
"""formats read both as a cloud and as a mesh (two code paths each)"""

SAMPLE_SUFFIXES = {
    "xyz": (".xyz",),
    "pts": (".pts",),
    "ptx": (".ptx",),
    "pcd": (".pcd",),
    "e57": (".e57",),
    "las": (".las",),
    "laz": (".laz",),
    "stl": (".stl",),
}
MAX_SEED_BYTES = 700_000
"""larger samples are left out of the seeds: one parse of them would dominate a short run"""
INPUT_TIMEOUT_S = 10
RSS_LIMIT_MB = 2048
MAX_BYTES = 256 * 1024 * 1024
"""the reader's decompressed-size cap during fuzzing (the service passes its upload limit)"""
STATS_EVERY_S = 1.0


def sample_seeds(fmt: str) -> list[bytes]:
    suffixes = SAMPLE_SUFFIXES.get(fmt, ())
    return [
        p.read_bytes()
        for p in sorted(SAMPLES.iterdir())
        if p.is_file() and p.suffix.lower() in suffixes and p.stat().st_size <= MAX_SEED_BYTES
    ]


def generated_seeds(fmt: str) -> list[bytes]:
    """Small valid files for the formats ``samples/`` has none of, written by our own writers."""
    import numpy as np

    from models.io import CLOUD_WRITERS, MESH_WRITERS
    from models.structures import Mesh, PointCloud

    rng = np.random.default_rng(0)
    points = rng.normal(size=(40, 3)).astype(np.float32)
    cloud = PointCloud(
        points=points,
        normals=points / np.linalg.norm(points, axis=1, keepdims=True),
        colors=rng.integers(0, 256, size=(40, 3), dtype=np.uint8),
        intensity=rng.random(40).astype(np.float32),
    )
    tetra = Mesh(
        vertices=np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64),
        faces=np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int64),
    )

    def written(write) -> bytes:
        stream = io.BytesIO()
        write(stream)
        return stream.getvalue()

    seeds: list[bytes] = []
    if fmt == "ply":
        seeds.append(written(lambda s: CLOUD_WRITERS["ply"](cloud, s)))
        seeds.append(written(lambda s: MESH_WRITERS["ply"](tetra, s, {"units": "m"})))
        seeds.append(
            b"ply\nformat ascii 1.0\ncomment units mm\nelement vertex 4\nproperty float x\n"
            b"property float y\nproperty float z\nproperty uchar red\nproperty uchar green\n"
            b"property uchar blue\nelement face 4\nproperty list uchar int vertex_indices\n"
            b"end_header\n0 0 0 255 0 0\n1 0 0 0 255 0\n0 1 0 0 0 255\n0 0 1 9 9 9\n"
            b"3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"
        )
    elif fmt == "xyz":
        seeds.append(written(lambda s: CLOUD_WRITERS["xyz"](cloud, s)))
        seeds.append(b"x,y,z,intensity\n0,0,0,1\n1,0,0,2\n0,1,0,3\n0,0,1,4\n1,1,1,5\n")
    elif fmt == "npy":
        for array in (points, points.astype(np.float64), np.hstack([points, points])):
            stream = io.BytesIO()
            np.save(stream, array)
            seeds.append(stream.getvalue())
    elif fmt == "npz":
        seeds.append(written(lambda s: CLOUD_WRITERS["npz"](cloud, s)))
        stream = io.BytesIO()
        np.savez(stream, points=points)
        seeds.append(stream.getvalue())
    elif fmt == "obj":
        seeds.append(written(lambda s: MESH_WRITERS["obj"](tetra, s, None)))
    elif fmt == "glb":
        seeds.append(written(lambda s: MESH_WRITERS["glb"](tetra, s, {"job": "seed"})))
    elif fmt == "pcd":
        # small ones next to the samples: a mutated 100 kB LZF body costs about a second under
        # instrumentation, which would leave a short run a handful of inputs
        header = "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 8\nHEIGHT 1\n"
        header += "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 8\nDATA {}\n"
        few = points[:8]
        ascii_rows = "".join(f"{x:.4f} {y:.4f} {z:.4f}\n" for x, y, z in few)
        seeds.append(header.format("ascii").encode() + ascii_rows.encode())
        seeds.append(header.format("binary").encode() + few.tobytes())
        columns = np.ascontiguousarray(few.T).tobytes()  # binary_compressed stores fields column-wise
        # LZF with literal runs only (control byte 31 = 32 literals follow) is valid LZF
        lzf = b"".join(
            bytes([len(chunk) - 1]) + chunk
            for chunk in (columns[i : i + 32] for i in range(0, len(columns), 32))
        )
        sizes = np.array([len(lzf), len(columns)], dtype="<u4").tobytes()
        seeds.append(header.format("binary_compressed").encode() + sizes + lzf)
    elif fmt == "off":
        seeds.append(b"OFF\n4 4 6\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n")
    return seeds


def regression_inputs(fmt: str | None = None) -> list[Path]:
    if not REGRESSIONS.is_dir():
        return []
    return sorted(p for p in REGRESSIONS.iterdir() if fmt is None or p.name.startswith(f"{fmt}-"))


def write_seed_corpus(fmt: str, corpus: Path) -> int:
    corpus.mkdir(parents=True, exist_ok=True)
    seeds = sample_seeds(fmt) + generated_seeds(fmt) + [p.read_bytes() for p in regression_inputs(fmt)]
    for data in seeds:
        (corpus / hashlib.sha1(data).hexdigest()).write_bytes(data)
    return max(len(s) for s in seeds)


class EscapedError(AssertionError):
    """A reader let something other than ``InvalidInput`` out (the fuzzing contract is broken)."""


def read_once(fmt: str, data: bytes) -> str:
    """Feed ``data`` to the ``fmt`` reader(s); the outcome's name, or ``EscapedError``."""
    from models.errors import InvalidInput
    from models.io import read_cloud, read_mesh

    outcomes = []
    calls = [lambda: read_cloud(data, format=fmt, max_bytes=MAX_BYTES)]
    if fmt in MESH_READERS:
        calls.append(lambda: read_mesh(data, format=fmt, max_bytes=MAX_BYTES))
    for call in calls:
        try:
            call()
            outcomes.append("ok")
        except InvalidInput as exc:
            # corrupt_file around an unexpected exception is within the contract, but which
            # exception it was says where a reader lacks its own check
            wrapped = exc.code == "corrupt_file" and exc.__cause__ is not None
            outcomes.append(f"{exc.code}({type(exc.__cause__).__name__})" if wrapped else exc.code)
        except BaseException as exc:
            raise EscapedError(
                f"{fmt} reader let {type(exc).__module__}.{type(exc).__name__} out: {exc!r}"
            ) from exc
    return "/".join(outcomes)


class InjectedPanic(BaseException):
    """Stands in for ``pyo3_runtime.PanicException`` when the harness checks itself."""


def reset_peak_rss() -> None:
    """Reset this process's VmHWM (Linux >= 4.0: ``5`` to /proc/self/clear_refs); no-op elsewhere."""
    with contextlib.suppress(OSError):
        Path("/proc/self/clear_refs").write_text("5")


def peak_rss_mb() -> float:
    """VmHWM of this process in MB since the last ``reset_peak_rss`` (0.0 where /proc is absent)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def fuzz_main(
    fmt: str, seconds: int, runs: int, corpus: Path, artifacts: Path, stats: Path, inject_panic: bool
) -> None:
    """The child process: instrument ``models``, then hand control to libFuzzer (never returns)."""
    import atheris

    with atheris.instrument_imports(include=["models"]):
        import models.io  # imported here so that its code is coverage-instrumented

    if inject_panic:  # the self-check: a reader that panics must fail the harness

        def panicking_reader(source, **kwargs):
            raise InjectedPanic("injected")

        models.io.CLOUD_READERS[fmt] = panicking_reader

    artifacts.mkdir(parents=True, exist_ok=True)
    max_len = write_seed_corpus(fmt, corpus)
    # a read of the first seeds before the clock starts: the lazy imports (trimesh, laspy, lazrs)
    # would otherwise eat a short run's whole budget inside its first input
    for seed in sorted(corpus.iterdir())[:3]:
        with contextlib.suppress(EscapedError):  # the fuzzer meets this seed again and reports it
            read_once(fmt, seed.read_bytes())
    counts: Counter[str] = Counter()
    last_write = [0.0]

    def one_input(data: bytes) -> None:
        reset_peak_rss()
        try:
            counts[read_once(fmt, data)] += 1
        except EscapedError:
            crash = artifacts / f"{fmt}-escaped-{hashlib.sha1(data).hexdigest()}"
            crash.write_bytes(data)
            print(f"CRASHING INPUT SAVED: {crash}", file=sys.stderr, flush=True)
            raise
        peak = peak_rss_mb()
        if peak > RSS_LIMIT_MB:
            crash = artifacts / f"{fmt}-oom-{hashlib.sha1(data).hexdigest()}"
            crash.write_bytes(data)
            print(f"INPUT OVER {RSS_LIMIT_MB} MB ({peak:.0f} MB) SAVED: {crash}", file=sys.stderr, flush=True)
            raise MemoryError(f"{fmt}: one input took {peak:.0f} MB")
        now = time.monotonic()
        if now - last_write[0] > STATS_EVERY_S:
            last_write[0] = now
            stats.write_text(json.dumps(dict(counts)))

    libfuzzer_args = [
        sys.argv[0],
        str(corpus),
        f"-max_total_time={seconds}",
        f"-runs={runs}",
        f"-timeout={INPUT_TIMEOUT_S}",
        # libFuzzer's own RSS limit reads getrusage's maxrss, which Linux carries across exec from
        # the parent: under a long pytest run every harness started "over" 2 GB before any input.
        # The per-input peak (VmHWM, reset before each input) is checked in one_input instead.
        "-rss_limit_mb=0",
        f"-max_len={max(max_len, 4096)}",
        f"-artifact_prefix={artifacts}/{fmt}-",
        "-print_final_stats=1",
    ]
    atheris.Setup(libfuzzer_args, one_input)
    atheris.Fuzz()


@dataclass
class HarnessResult:
    fmt: str
    returncode: int
    executions: int
    seconds: float
    outcomes: dict = field(default_factory=dict)
    artifacts: list[Path] = field(default_factory=list)
    log_tail: str = ""


def run_harness(
    fmt: str, seconds: int, workdir: Path, runs: int = 10_000_000, inject_panic: bool = False
) -> HarnessResult:
    """Fuzz one reader in a child process for ``seconds``; what it did and what it left."""
    workdir.mkdir(parents=True, exist_ok=True)
    artifacts, stats = workdir / "artifacts", workdir / "outcomes.json"
    command = [sys.executable, "-m", "tests.security.fuzz_readers", "--child", "--format", fmt]
    command += ["--seconds", str(seconds), "--runs", str(runs), "--corpus", str(workdir / "corpus")]
    command += ["--artifacts", str(artifacts), "--stats", str(stats)]
    command += ["--inject-panic"] if inject_panic else []
    started = time.monotonic()
    env = {**os.environ, "PYTHONPATH": f"{REPO}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    try:
        done = subprocess.run(
            command,
            cwd=REPO,
            env=env,
            capture_output=True,
            text=True,
            errors="replace",
            timeout=seconds + INPUT_TIMEOUT_S + 60,
        )
        returncode, log = done.returncode, done.stdout + done.stderr
    except subprocess.TimeoutExpired as exc:
        returncode = -9
        log = f"harness did not stop within {exc.timeout} s\n{exc.stdout or ''}{exc.stderr or ''}"
    elapsed = time.monotonic() - started
    found = re.findall(r"stat::number_of_executed_units:\s*(\d+)", log) or re.findall(r"Done (\d+) runs", log)
    outcomes = json.loads(stats.read_text()) if stats.is_file() else {}
    return HarnessResult(
        fmt=fmt,
        returncode=returncode,
        executions=int(found[-1]) if found else 0,
        seconds=elapsed,
        outcomes=outcomes,
        artifacts=sorted(artifacts.iterdir()) if artifacts.is_dir() else [],
        log_tail=log[-4000:],
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--format", choices=READERS, action="append", help="default: every reader")
    parser.add_argument("--seconds", type=int, default=60, help="fuzzing time per reader")
    parser.add_argument("--runs", type=int, default=10_000_000, help="input cap per reader")
    parser.add_argument("--workdir", type=Path, help="corpora and crashes (default: a temp dir, kept)")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--corpus", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--artifacts", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--stats", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--inject-panic", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        fuzz_main(
            args.format[0],
            args.seconds,
            args.runs,
            args.corpus,
            args.artifacts,
            args.stats,
            args.inject_panic,
        )
        return 0
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="c2r3d-fuzz-"))
    failed = 0
    print(f"{'reader':6} {'rc':>4} {'execs':>9} {'s':>6}  outcomes", flush=True)
    for fmt in args.format or READERS:
        result = run_harness(fmt, args.seconds, workdir / fmt, args.runs)
        failed += result.returncode != 0
        top = ", ".join(f"{k} {v}" for k, v in sorted(result.outcomes.items(), key=lambda kv: -kv[1])[:4])
        print(
            f"{fmt:6} {result.returncode:>4} {result.executions:>9} {result.seconds:>6.1f}  {top}", flush=True
        )
        for path in result.artifacts:
            print(f"       crash input: {path}", flush=True)
    print(f"work dir: {workdir}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
