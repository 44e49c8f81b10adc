"""Analytic occupancies for the meshing tests: (M, 3) float32 -> (M,) float32 in {0, 1}."""

import numpy as np


def sphere(p, radius=0.8):
    return (np.linalg.norm(p, axis=1) < radius).astype(np.float32)


def torus(p, big=0.6, small=0.2):
    ring = np.sqrt(p[:, 0] ** 2 + p[:, 1] ** 2) - big
    return (np.sqrt(ring**2 + p[:, 2] ** 2) < small).astype(np.float32)


def box(p, half=(0.7, 0.5, 0.3)):
    return (np.abs(p) < np.asarray(half)).all(axis=1).astype(np.float32)


SHAPES = {"sphere": sphere, "torus": torus, "box": box}


class Counting:
    """Wraps an occupancy and records every call's size."""

    def __init__(self, fn):
        self.fn = fn
        self.calls: list[int] = []

    def __call__(self, p):
        assert p.dtype == np.float32 and p.ndim == 2 and p.shape[1] == 3
        self.calls.append(len(p))
        return self.fn(p)


def thin_plate(p, thickness=0.03):
    """A tilted disc thinner than half a 32^3 base cell (0.066): it slips between coarse grid
    points in places, so only the dilation around detected crossings finds all of it.
    """
    n = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
    return ((np.abs(p @ n - 0.01) < thickness / 2) & (np.linalg.norm(p, axis=1) < 0.9)).astype(np.float32)
