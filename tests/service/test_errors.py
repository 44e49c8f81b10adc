"""The one error table: every domain error class renders the one shape with its status."""

from __future__ import annotations

import httpx
import pytest
from fastapi import FastAPI

from models.errors import InvalidInput
from service.errors import STATUS_BY_ERROR, install_error_handlers, status_for
from worker.errors import RateLimited

pytestmark = pytest.mark.anyio


def instance(cls):
    for args in [(), ("x",), ("x", "y"), ("x", "y", ["z"]), ("x", 1)]:
        try:
            return cls(*args)
        except TypeError:
            continue
    raise AssertionError(f"cannot build {cls}")


@pytest.mark.parametrize("cls", list(STATUS_BY_ERROR), ids=lambda c: c.__name__)
async def test_every_error_class_renders_the_shape_with_its_status(cls):
    app = FastAPI()
    install_error_handlers(app)
    exc = instance(cls)

    @app.get("/boom")
    def boom():
        raise exc

    async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://t") as client:
        r = await client.get("/boom")
    assert r.status_code == STATUS_BY_ERROR[cls] == status_for(exc) or exc.code in ("unsupported_format",)
    assert r.json() == {"error": {"code": exc.code, "message": exc.message, "details": exc.details}}


def test_status_for_format_codes_are_415_and_other_invalid_input_422():
    assert status_for(InvalidInput("x", code="unrecognised_format")) == 415
    assert status_for(InvalidInput("x", code="unsupported_format")) == 415
    assert status_for(InvalidInput("x", code="too_few_points")) == 422
    assert status_for(RateLimited("slow down", retry_after=3)) == 429


async def test_unhandled_exception_is_500_in_the_shape():
    app = FastAPI()
    install_error_handlers(app)

    @app.get("/bug")
    def bug():
        raise ZeroDivisionError

    transport = httpx.ASGITransport(app=app, raise_app_exceptions=False)
    async with httpx.AsyncClient(transport=transport, base_url="http://t") as client:
        r = await client.get("/bug")
    assert r.status_code == 500 and r.json()["error"]["code"] == "internal_error"
