"""Dataset shards: one compressed ``.npz`` per synthetic part, and ``load_part`` to read one back.

``python -m models.data.generate`` writes the shards of a split (``data/train``, ``data/val``,
``data/test``; the fixed test split's manifest is ``models/data/test_manifest.json``); a shard
appears atomically under its final name, and ``load_part(path)`` reads one. The field list below
is stable: ``FORMAT_VERSION`` is bumped on any change.

Everything is stored in the part's own frame in **millimetres**, resting on the floor (z_min = 0)
and centred in x and y; normalisation (e.g. into the unit sphere) is the consumer's job, using
``bbox_min`` / ``bbox_max``. Points are float32, labels bit-packed.

Shard fields (npz keys)
-----------------------
format_version     ()   int64, ``FORMAT_VERSION``
family, split      ()   str, e.g. "flange", "train"
seed               ()   int64, the ``make_part`` seed (splits use disjoint seed ranges)
index              ()   int64, position of the part in its split
params_json        ()   str, JSON of the family's parameter dataclass
units              ()   str, always "mm"
bbox_min, bbox_max (3,) float64, the mesh's bounding box
mesh_vertices      (V, 3) float64;  mesh_faces (F, 3) int32 (watertight, outward winding)
surface_points     (Ns, 3) float32; surface_normals (Ns, 3) float32 (area-uniform, Ns = 100k)
occ_points         (M, 3) float32, M ~ 100k
occ_inside_bits    (ceil(M / 8),) uint8, ``np.packbits`` of the (M,) bool labels
occ_counts         (1 + K,) int64: uniform count, then one count per near-surface scale; points
                   are stored in this order (uniform first)
occ_sigmas         (K,) float64, near-surface Gaussian scales as fractions of the largest extent
occ_padding        () float64, padding of the uniform box, fraction of the largest extent
scan_presets       (P,) str, the scanner presets scanned
scan_counts        (P,) int64, scans stored per preset
scan__{preset}__{k}__points            (N, 3) float32, points in mm
scan__{preset}__{k}__scan_index        (N,) uint8, which scanner position saw each point
scan__{preset}__{k}__scanner_positions (S, 3) float32, in mm
scan__{preset}__{k}__flags             (N,) uint8: bit 0 synthetic outlier, bit 1 floor return
scan__{preset}__{k}__normals           (N, 3) float16, true normal of the face hit (0 for outliers)
scan__{preset}__{k}__seed              () int64, the ``scan_mesh`` seed that reproduces the scan

``load_part`` returns a ``PartSample`` with these decoded (labels as bool, scans as ``ScanArrays``).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np

from models.errors import InvalidInput
from models.structures import PointCloud

FORMAT_VERSION = 1
FLAG_OUTLIER = 1
FLAG_FLOOR = 2


@dataclass(frozen=True)
class ScanArrays:
    """One virtual scan of a part.

    points: (N, 3) float32 mm; scan_index: (N,) int32; scanner_positions: (S, 3) float32 mm;
    is_outlier, is_floor: (N,) bool; normals: (N, 3) float32 true face normals (0 for outliers);
    seed: the scanner seed.
    """

    points: np.ndarray
    scan_index: np.ndarray
    scanner_positions: np.ndarray
    is_outlier: np.ndarray
    is_floor: np.ndarray
    normals: np.ndarray
    seed: int

    def to_cloud(self) -> PointCloud:
        """The scan as the pipeline sees it (no normals, no ground-truth flags)."""
        return PointCloud(
            points=self.points,
            units="mm",
            scanner_positions=self.scanner_positions,
            scan_index=self.scan_index,
            source_format="virtual-scanner",
            meta={"seed": self.seed},
        )


@dataclass(frozen=True)
class PartSample:
    """One part with all its ground truth (fields as in the module docstring, decoded)."""

    family: str
    seed: int
    split: str
    index: int
    params: dict
    units: str
    bbox_min: np.ndarray
    bbox_max: np.ndarray
    mesh_vertices: np.ndarray
    mesh_faces: np.ndarray
    surface_points: np.ndarray
    surface_normals: np.ndarray
    occ_points: np.ndarray
    occ_inside: np.ndarray
    occ_counts: np.ndarray
    occ_sigmas: np.ndarray
    occ_padding: float
    scans: dict[str, list[ScanArrays]] = field(default_factory=dict)

    def mesh(self):
        """The ground-truth mesh as a ``trimesh.Trimesh`` (mm)."""
        import trimesh

        return trimesh.Trimesh(self.mesh_vertices, self.mesh_faces.astype(np.int64), process=False)


def encode_part(sample: PartSample) -> dict[str, np.ndarray | np.generic]:
    """The npz arrays of a sample (see the module docstring); scalars as numpy scalars."""
    arrays: dict[str, np.ndarray | np.generic] = {
        "format_version": np.int64(FORMAT_VERSION),
        "family": np.str_(sample.family),
        "split": np.str_(sample.split),
        "seed": np.int64(sample.seed),
        "index": np.int64(sample.index),
        "params_json": np.str_(json.dumps(sample.params, sort_keys=True)),
        "units": np.str_(sample.units),
        "bbox_min": np.asarray(sample.bbox_min, dtype=np.float64),
        "bbox_max": np.asarray(sample.bbox_max, dtype=np.float64),
        "mesh_vertices": np.asarray(sample.mesh_vertices, dtype=np.float64),
        "mesh_faces": np.asarray(sample.mesh_faces, dtype=np.int32),
        "surface_points": np.asarray(sample.surface_points, dtype=np.float32),
        "surface_normals": np.asarray(sample.surface_normals, dtype=np.float32),
        "occ_points": np.asarray(sample.occ_points, dtype=np.float32),
        "occ_inside_bits": np.packbits(np.asarray(sample.occ_inside, dtype=bool)),
        "occ_counts": np.asarray(sample.occ_counts, dtype=np.int64),
        "occ_sigmas": np.asarray(sample.occ_sigmas, dtype=np.float64),
        "occ_padding": np.float64(sample.occ_padding),
        "scan_presets": np.array(list(sample.scans), dtype=np.str_),
        "scan_counts": np.array([len(v) for v in sample.scans.values()], dtype=np.int64),
    }
    for preset, scans in sample.scans.items():
        for k, s in enumerate(scans):
            key = f"scan__{preset}__{k}__"
            flags = s.is_outlier.astype(np.uint8) * FLAG_OUTLIER | s.is_floor.astype(np.uint8) * FLAG_FLOOR
            arrays[key + "points"] = np.asarray(s.points, dtype=np.float32)
            arrays[key + "scan_index"] = np.asarray(s.scan_index, dtype=np.uint8)
            arrays[key + "scanner_positions"] = np.asarray(s.scanner_positions, dtype=np.float32)
            arrays[key + "flags"] = flags.astype(np.uint8)
            arrays[key + "normals"] = np.asarray(s.normals, dtype=np.float16)
            arrays[key + "seed"] = np.int64(s.seed)
    return arrays


def save_part(sample: PartSample, path: str | Path) -> None:
    """Write the shard atomically (temporary file, then rename), so a killed run leaves no half shard.

    The temporary file is hidden (``.name.npz.tmp``) so that folder listings skip it.
    """
    path = Path(path)
    tmp = path.with_name("." + path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **encode_part(sample))  # type: ignore[arg-type]  # numpy stub: **kwds could fill allow_pickle
    os.replace(tmp, path)


def content_hash(arrays: dict[str, np.ndarray]) -> str:
    """sha256 over every array's key, dtype, shape and bytes in sorted key order.

    Stable where the file hash is not (zip members carry timestamps).
    """
    h = hashlib.sha256()
    for key in sorted(arrays):
        a = np.ascontiguousarray(arrays[key])
        h.update(key.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def read_arrays(path: str | Path | BinaryIO) -> dict[str, np.ndarray]:
    """All arrays of a shard; InvalidInput(code="corrupt_file") if it cannot be read."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise InvalidInput(f"cannot read shard {path}: {e}", code="corrupt_file") from e


def decode_part(a: dict[str, np.ndarray]) -> PartSample:
    if int(a.get("format_version", -1)) != FORMAT_VERSION:
        raise InvalidInput(
            f"shard format {a.get('format_version')} is not {FORMAT_VERSION}", code="unsupported_format"
        )
    m = int(a["occ_counts"].sum())
    scans: dict[str, list[ScanArrays]] = {}
    for preset, n in zip(a["scan_presets"].tolist(), a["scan_counts"].tolist()):
        lst = []
        for k in range(int(n)):
            key = f"scan__{preset}__{k}__"
            flags = a[key + "flags"]
            lst.append(
                ScanArrays(
                    points=a[key + "points"],
                    scan_index=a[key + "scan_index"].astype(np.int32),
                    scanner_positions=a[key + "scanner_positions"],
                    is_outlier=(flags & FLAG_OUTLIER) > 0,
                    is_floor=(flags & FLAG_FLOOR) > 0,
                    normals=a[key + "normals"].astype(np.float32),
                    seed=int(a[key + "seed"]),
                )
            )
        scans[str(preset)] = lst
    return PartSample(
        family=str(a["family"]),
        seed=int(a["seed"]),
        split=str(a["split"]),
        index=int(a["index"]),
        params=json.loads(str(a["params_json"])),
        units=str(a["units"]),
        bbox_min=a["bbox_min"],
        bbox_max=a["bbox_max"],
        mesh_vertices=a["mesh_vertices"],
        mesh_faces=a["mesh_faces"],
        surface_points=a["surface_points"],
        surface_normals=a["surface_normals"],
        occ_points=a["occ_points"],
        occ_inside=np.unpackbits(a["occ_inside_bits"], count=m).astype(bool),
        occ_counts=a["occ_counts"],
        occ_sigmas=a["occ_sigmas"],
        occ_padding=float(a["occ_padding"]),
        scans=scans,
    )


def load_part(path: str | Path | BinaryIO) -> PartSample:
    """Read one shard written by ``models.data.generate``.

    Raises InvalidInput (codes ``corrupt_file``, ``unsupported_format``) for unreadable shards.
    """
    a = read_arrays(path)
    try:
        return decode_part(a)
    except KeyError as e:
        raise InvalidInput(f"shard {path} lacks field {e}", code="corrupt_file") from e


def load_bytes(data: bytes) -> PartSample:
    """``load_part`` for shard bytes in memory."""
    return load_part(io.BytesIO(data))
