"""The OpenAPI document as clients see it: one error schema everywhere.

FastAPI documents its own ``HTTPValidationError`` for every 422, but this service answers
invalid input with an :class:`~app.web.errors.ErrorBody` (``main.py``'s handler), so the
document is rewritten once to say so: every 422 refers to ``ErrorBody`` and FastAPI's
validation schemas are gone. A client, and schemathesis, then validate every error answer
against the one schema the service really sends.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

ERROR_REF = "#/components/schemas/ErrorBody"
FASTAPI_VALIDATION_SCHEMAS = ("HTTPValidationError", "ValidationError")


def _one_error_schema(spec: dict[str, Any]) -> None:
    for path in spec.get("paths", {}).values():
        for operation in path.values():
            invalid = operation.get("responses", {}).get("422")
            if invalid is None:
                continue
            schema = invalid.get("content", {}).get("application/json", {}).get("schema", {})
            if schema.get("$ref", "").endswith("/HTTPValidationError"):
                invalid["description"] = "invalid input; the field is named"
                invalid["content"] = {"application/json": {"schema": {"$ref": ERROR_REF}}}
    schemas = spec.get("components", {}).get("schemas", {})
    for name in FASTAPI_VALIDATION_SCHEMAS:
        schemas.pop(name, None)


def install_openapi(app: FastAPI) -> None:
    """Make ``app.openapi()`` (and ``/openapi.json``) the rewritten document, built once."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            spec = get_openapi(title=app.title, version=app.version,
                               description=app.description, routes=app.routes)
            _one_error_schema(spec)
            app.openapi_schema = spec
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
