"""What every result of ``bench/`` records about where and when it was measured.

``stamp()`` returns the machine (``lscpu`` model name, logical cores, GPU if torch sees one),
the commit (short hash, ``+dirty`` when the working tree differs from it), the versions of the
libraries that can change a result (``models.versions``), the 1/5/15-minute
load average and the UTC time. The machine is shared with other work, so the load average is
part of every number's context: compare rows of one run, quote absolute seconds only with the
machine named.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import subprocess
from pathlib import Path

from models.versions import cpu_model

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"
#: results of ``--quick`` runs of benches owned by others go here, so a smoke run never replaces
#: a full run's committed numbers (``bench/report.py`` falls back to them, labelled "quick")
QUICK_RESULTS = RESULTS / "quick"
FIGURES = ROOT / "docs" / "figures"


def gpu_name() -> str | None:
    """The first CUDA device's name, or None (torch is imported only if it is already loaded or
    importable; a CPU-only torch answers None).
    """
    try:
        import torch
    except ImportError:
        return None
    if not torch.cuda.is_available():
        return None
    return f"{torch.cuda.get_device_name(0)} (x{torch.cuda.device_count()})"


def resolve_device(device: str) -> str:
    """``auto`` -> ``cuda`` when torch sees a GPU, else ``cpu``; any other name unchanged."""
    if device != "auto":
        return device
    return "cuda" if gpu_name() else "cpu"


def machine() -> dict:
    """cpu, cores, gpu (None without one), python version."""
    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "gpu": gpu_name(),
        "python": platform.python_version(),
    }


def machine_line(m: dict) -> str:
    """One human line for a ``machine()`` dict, e.g. ``Intel(R) Xeon(R) Processor, 2 cores, no GPU``."""
    gpu = m.get("gpu") or "no GPU"
    return f"{m.get('cpu', 'unknown CPU')}, {m.get('cores', '?')} cores, {gpu}"


#: the paths whose uncommitted changes can change a number (others edit the same working tree:
#: a change to the service or the docs does not make a quality number "dirty")
DIRTY_PATHS = ("models", "bench", "pyproject.toml")


def commit() -> str:
    """Short commit hash of HEAD, ``+dirty`` when tracked files under ``DIRTY_PATHS`` differ from it;
    ``unknown`` outside git.
    """
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", *DIRTY_PATHS],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=30,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    if not head:
        return "unknown"
    return head + ("+dirty" if dirty else "")


def code_fingerprint(paths: tuple[str, ...] = ("models",)) -> str:
    """The git trees of ``paths`` at HEAD plus a hash of their uncommitted changes: two results
    with the same fingerprint were measured with the same code and weights (``unknown`` outside git).
    """
    import hashlib

    try:
        trees = [
            subprocess.run(
                ["git", "rev-parse", f"HEAD:{p}"], cwd=ROOT, capture_output=True, text=True, timeout=10
            ).stdout.strip()
            for p in paths
        ]
        diff = subprocess.run(
            ["git", "diff", "HEAD", "--binary", "--", *paths], cwd=ROOT, capture_output=True, timeout=60
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    if not all(trees):
        return "unknown"
    tag = hashlib.sha256("".join(trees).encode()).hexdigest()[:12]
    return tag + (f"+{hashlib.sha256(diff).hexdigest()[:12]}" if diff else "")


def load_average() -> list[float]:
    """The 1, 5 and 15 minute load averages."""
    return [round(x, 2) for x in os.getloadavg()]


def stamp() -> dict:
    """machine, commit, library versions, load average and UTC time of a run (see the module
    docstring).
    """
    from models.versions import library_versions

    return {
        "machine": machine(),
        "commit": commit(),
        "libraries": library_versions(),
        "load_average": load_average(),
        "utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }


def write_json(path: Path, payload: dict) -> Path:
    """Write ``payload`` as indented JSON (atomically: temporary file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name("." + path.name + ".tmp")
    tmp.write_text(json.dumps(payload, indent=2, default=_jsonable) + "\n")
    os.replace(tmp, path)
    return path


def publish(result: dict, args, plots, markdown) -> dict:
    """The common end of a bench's ``main``: tag the mode, write the JSON, draw the plots, print
    the markdown table. ``args`` carries ``quick``, ``out`` and ``figures``.
    """
    result["mode"] = "quick" if args.quick else "full"
    write_json(args.out, result)
    plots(result, args.figures, args.out.stem)
    print()
    print(markdown(result))
    return result


def _jsonable(x):
    # numpy scalars and arrays appear in metric dicts
    if hasattr(x, "tolist"):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def pyplot():
    """matplotlib.pyplot on the off-screen Agg backend (no display on servers and CI)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
