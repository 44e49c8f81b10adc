from __future__ import annotations

import numpy as np
import trimesh
from PIL import Image

from worker.preview import render_preview


def test_render_preview_draws_the_mesh_on_the_background(tmp_path):
    box = trimesh.creation.icosphere(subdivisions=2)
    render_preview(box.vertices, box.faces, tmp_path / "p.png", size=128)
    image = np.asarray(Image.open(tmp_path / "p.png"))
    assert image.shape == (128, 128, 3)
    centre, corner = image[64, 64], image[2, 2]
    assert tuple(corner) == (245, 246, 248) and tuple(centre) != tuple(corner)


def test_render_preview_empty_mesh_writes_a_blank_image(tmp_path):
    render_preview(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), tmp_path / "e.png", size=32)
    assert np.unique(np.asarray(Image.open(tmp_path / "e.png")).reshape(-1, 3), axis=0).shape == (1, 3)
