"""Preprocessing of scans: validation, cleaning, normalisation, resampling, normals."""

from models.preprocess.clean import CleanConfig, CleanReport, clean, statistical_outliers
from models.preprocess.normalize import normalize_unit_sphere
from models.preprocess.normals import (
    estimate_normals,
    noise_estimate,
    orient_consistently,
    orient_towards_viewpoints,
    pca_normals,
    view_noise_estimate,
)
from models.preprocess.sampling import farthest_point_sample, voxel_downsample
from models.preprocess.validate import validate_geometry

__all__ = [
    "CleanConfig",
    "CleanReport",
    "clean",
    "estimate_normals",
    "farthest_point_sample",
    "noise_estimate",
    "normalize_unit_sphere",
    "orient_consistently",
    "orient_towards_viewpoints",
    "pca_normals",
    "statistical_outliers",
    "validate_geometry",
    "view_noise_estimate",
    "voxel_downsample",
]
