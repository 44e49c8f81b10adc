"""``preview.png``: a headless, dependency-light render of a result mesh (no GPU, no display).

Orthographic view from a fixed three-quarter direction, Lambert shading with one light, faces
painted back to front (painter's algorithm) with Pillow. Good enough for a thumbnail in a job
list; not a viewer.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

VIEW = np.array([1.0, -1.2, 0.9])
"""direction from the object towards the camera"""
LIGHT = np.array([0.4, -0.5, 1.0])
MAX_FACES = 200_000
"""larger meshes are drawn from an evenly spaced subset of faces (a thumbnail needs no more)"""


def _basis(view: np.ndarray) -> np.ndarray:
    """(3, 3) rows: screen x, screen y (up), towards-camera axis."""
    w = view / np.linalg.norm(view)
    up = np.array([0.0, 0.0, 1.0])
    x = np.cross(up, w)
    x /= np.linalg.norm(x)
    y = np.cross(w, x)
    return np.stack([x, y, w])


def render_preview(vertices: np.ndarray, faces: np.ndarray, path: Path, size: int = 512) -> None:
    """vertices: (V, 3) float, faces: (F, 3) int; writes a ``size``² PNG to ``path``."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) > MAX_FACES:
        faces = faces[np.linspace(0, len(faces) - 1, MAX_FACES).astype(np.int64)]
    image = Image.new("RGB", (size, size), (245, 246, 248))
    if len(faces):
        basis = _basis(VIEW)
        centred = vertices - vertices.mean(axis=0)
        screen = centred @ basis.T  # (V, 3): x, y, depth (towards camera)
        extent = np.ptp(screen[:, :2], axis=0).max() or 1.0
        scale = 0.9 * size / extent
        xy = np.empty((len(screen), 2))
        xy[:, 0] = size / 2 + screen[:, 0] * scale
        xy[:, 1] = size / 2 - screen[:, 1] * scale
        tri = vertices[faces]
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normals /= np.linalg.norm(normals, axis=1, keepdims=True) + 1e-12
        light = LIGHT / np.linalg.norm(LIGHT)
        # two-sided: open scans have inconsistently wound faces
        shade = 0.25 + 0.75 * np.abs(normals @ light)
        order = np.argsort(screen[faces, 2].mean(axis=1))  # far to near
        draw = ImageDraw.Draw(image)
        pts = xy[faces]
        for i in order:
            g = int(40 + 180 * shade[i])
            draw.polygon([tuple(p) for p in pts[i]], fill=(g, g, min(255, g + 20)))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    image.save(path, format="PNG")
