"""The one family of domain errors raised by ``models/``.

Every error has a stable machine-readable ``code`` (part of the public API: the service puts it
in its JSON error body, clients switch on it) and a human message. Layers above map the
classes to HTTP statuses in one table; nothing here knows about HTTP.
"""

from __future__ import annotations


class C2R3DError(Exception):
    """Base of every error the pipeline raises on purpose."""

    code: str = "c2r3d_error"

    def __init__(self, message: str, *, code: str | None = None, details: dict | None = None):
        super().__init__(message)
        if code is not None:
            self.code = code
        self.message = message
        self.details = details or {}

    def __str__(self) -> str:
        return f"[{self.code}] {self.message}"


class InvalidInput(C2R3DError):
    """The caller's data cannot be used. Codes in use:

    ``unsupported_format``, ``unrecognised_format``, ``truncated_file``, ``header_mismatch``,
    ``corrupt_file``, ``no_points``, ``too_few_points``, ``all_non_finite``, ``degenerate_points``
    (all identical), ``collinear_points``, ``coplanar_points``, ``too_large``, ``unsafe_file``,
    ``invalid_option``, ``no_faces`` (a mesh reader got a file without faces), ``unreadable_file``
    (the path is missing or not a regular file).
    """

    code = "invalid_input"


class UnknownComponent(C2R3DError):
    """A registry was asked for a name it does not hold; ``details['valid']`` lists the keys."""

    code = "unknown_component"

    def __init__(self, kind: str, name: str, valid: list[str]):
        super().__init__(
            f"unknown {kind} {name!r}; valid: {', '.join(sorted(valid))}",
            details={"kind": kind, "name": name, "valid": sorted(valid)},
        )


class ReconstructionFailed(C2R3DError):
    """A method ran but produced no usable surface (e.g. Poisson returned an empty mesh)."""

    code = "reconstruction_failed"


class MethodUnavailable(C2R3DError):
    """A registered method's module cannot be imported here (a missing or broken torch, open3d)."""

    code = "method_unavailable"


class WeightsUnavailable(C2R3DError):
    """Network weights are missing, corrupt (hash mismatch) or do not fit the architecture."""

    code = "weights_unavailable"
