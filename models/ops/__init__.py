"""Low-level geometric operations shared by preprocessing, meshing, metrics and the networks."""

from models.ops.knn import KnnIndex, KnnResult, knn

__all__ = ["KnnIndex", "KnnResult", "knn"]
