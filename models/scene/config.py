"""What the scene stages do before per-object reconstruction (a declaration the per-object
options carry, importing nothing of the scene path itself).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from models.errors import InvalidInput
from models.scene.cleanup import SceneCleanConfig
from models.scene.cluster import ClusterConfig

SCENE_MODES = ("single", "largest", "all")


@dataclass(frozen=True)
class SceneConfig:
    """What the scene stages do before per-object reconstruction."""

    mode: str = "single"
    """single: one mesh of everything kept; largest: the biggest object; all: one mesh per object"""
    clean: SceneCleanConfig = field(default_factory=SceneCleanConfig)
    """floor/wall/outlier/far-point removal"""
    cluster: ClusterConfig = field(default_factory=ClusterConfig)
    """object separation (modes largest and all)"""
    max_points: int | None = 2_000_000
    """the scene stages see at most this many points (seeded subsample); None: all"""

    def __post_init__(self) -> None:
        if self.mode not in SCENE_MODES:
            raise InvalidInput(
                f"mode must be one of {', '.join(SCENE_MODES)}, got {self.mode!r}", code="invalid_option"
            )
        if self.max_points is not None and self.max_points < 16:
            raise InvalidInput(
                f"scene max_points must be >= 16, got {self.max_points}", code="invalid_option"
            )

    @property
    def active(self) -> bool:
        """Whether the scene stages change anything: a mode other than ``single``, or some clean-up."""
        return self.mode != "single" or self.clean.enabled
