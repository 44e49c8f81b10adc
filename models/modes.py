"""The reconstruction's mode options, each defined once: the pipeline validates against them, the
service's schema and the CLI offer their values. Light: the standard library and
``models.errors`` only, so that the API process can use them without loading the models.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Any

from models.errors import InvalidInput


class CompletionMode(StrEnum):
    """Fill the scan's missing parts with the completion network first (auto: where the method
    benefits and the scan is partial).
    """

    AUTO = "auto"
    ON = "on"
    OFF = "off"


class AnchorMode(StrEnum):
    """Learned methods: the scan's own field where the scan saw the surface, the network's elsewhere
    (auto: unless the scan is noisy); off: the network alone.
    """

    AUTO = "auto"
    ON = "on"
    OFF = "off"


class RefineMode(StrEnum):
    """Move the mesh onto the scan where the scan saw it (auto: observed for learned methods, off
    for classical ones).
    """

    AUTO = "auto"
    OFF = "off"
    OBSERVED = "observed"


class SightMode(StrEnum):
    """The scanners' lines of sight as a constraint where the scan has usable poses. auto: the
    space in front of every return; misses: also the whole ray of a gridded scan's no-return
    directions far from every return (opt-in: docs/adr/0003-lines-of-sight.md); off: not used.
    """

    AUTO = "auto"
    MISSES = "misses"
    OFF = "off"


class OrientMode(StrEnum):
    """How estimated normals are oriented (``models.pipeline.estimate_oriented_normals``)."""

    AUTO = "auto"
    SCANNER = "scanner"
    OUTWARD = "outward"


class SceneMode(StrEnum):
    """How many meshes a scene gives: one of the whole scan, the largest object's, or one per object."""

    SINGLE = "single"
    LARGEST = "largest"
    ALL = "all"


class TilingMode(StrEnum):
    """Tiled reconstruction of a large object by an occupancy method (auto: when the detail needs it)."""

    AUTO = "auto"
    ON = "on"
    OFF = "off"


def checked(mode_type: type[StrEnum], value: Any, name: str) -> StrEnum:
    """``value`` as a member of ``mode_type``; ``InvalidInput(invalid_option)`` naming the valid
    values otherwise.
    """
    try:
        return mode_type(value)
    except ValueError:
        valid = ", ".join(m.value for m in mode_type)
        raise InvalidInput(f"{name} must be one of {valid}, got {value!r}", code="invalid_option") from None


def values(mode_type: type[StrEnum]) -> tuple[str, ...]:
    """The mode's values in declaration order (for help texts and listings)."""
    return tuple(m.value for m in mode_type)
