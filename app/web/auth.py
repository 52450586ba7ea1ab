"""Bearer-token check for every endpoint that changes state (constant-time compare)."""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from app.config import Settings


def token_ok(settings: Settings, header: str | None) -> bool:
    """True when no token is configured, or ``header`` is ``Bearer <the token>``."""
    if settings.auth_token is None:
        return True
    if not header or not header.startswith("Bearer "):
        return False
    given = header.removeprefix("Bearer ").strip().encode()
    return hmac.compare_digest(given, settings.auth_token.get_secret_value().encode())


bearer = HTTPBearer(auto_error=False, description="the server's auth_token (only when set)")
"""Declares the scheme in the OpenAPI (the docs page's Authorize button); checked below."""


def require_token(request: Request,
                  _declared: Annotated[HTTPAuthorizationCredentials | None,
                                       Depends(bearer)]) -> None:
    """FastAPI dependency: 401 with a message saying what to send."""
    settings: Settings = request.app.state.service.settings
    header = request.headers.get("authorization")
    if token_ok(settings, header):
        return
    message = ("missing bearer token: send 'Authorization: Bearer <token>' (the auth_token "
               "configured on the server)" if not header else "wrong bearer token")
    raise HTTPException(status_code=401, detail=message,
                        headers={"WWW-Authenticate": "Bearer"})
