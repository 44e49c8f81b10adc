"""Shared route declarations: the error responses every call documents, header parameters."""

from __future__ import annotations

from typing import Annotated

from fastapi import Header

from service.schemas import ErrorBody

IdempotencyKey = Annotated[
    str | None,
    Header(
        alias="Idempotency-Key",
        max_length=256,
        description="same key + same body returns the same job; same key + another body answers 409",
    ),
]


def errors(*statuses: int) -> dict:
    """OpenAPI ``responses`` entries for error statuses, all with the one error body."""
    examples = {
        400: "bad_request",
        401: "unauthorized",
        404: "job_not_found",
        409: "idempotency_conflict",
        413: "upload_too_large",
        415: "unrecognised_format",
        416: "range_not_satisfiable",
        422: "validation_error",
        429: "rate_limited",
        503: "not_ready",
    }
    return {
        s: {
            "model": ErrorBody,
            "content": {
                "application/json": {
                    "example": {"error": {"code": examples.get(s, "error"), "message": "...", "details": {}}}
                }
            },
        }
        for s in statuses
    }
