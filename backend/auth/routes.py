from __future__ import annotations

from fastapi import APIRouter, Request, Response

from backend.auth import service
from backend.auth.deps import COOKIE_NAME, identify, token_of
from backend.auth.schemas import LoginRequest, LoginResponse, OperatorOut, SessionInfo
from backend.deps import SessionDep, StationDep
from backend.errors import UnauthorizedError

router = APIRouter(tags=["auth"])


@router.post("/api/auth/login", response_model=LoginResponse)
def login(
    body: LoginRequest, request: Request, response: Response, session: SessionDep, station: StationDep
) -> LoginResponse:
    """A token for ``Authorization: Bearer``; the same token is set as an HTTP-only session cookie.

    Failed attempts are limited per address and per name (429 once over the budget).
    """
    hours = station.settings.session_hours
    client = request.client.host if request.client else None
    station.login_limiter.check(client, body.username)
    try:
        token, operator = service.login(session, body.username, body.password, hours)
    except UnauthorizedError:
        station.login_limiter.failed(client, body.username)
        raise
    station.login_limiter.succeeded(client, body.username)
    response.set_cookie(
        COOKIE_NAME, token, max_age=int(hours * 3600), httponly=True, samesite="strict", path="/"
    )
    return LoginResponse(token=token, operator=OperatorOut(username=operator.username, role=operator.role))  # type: ignore[arg-type]


@router.post("/api/auth/logout", status_code=204)
def logout(request: Request, response: Response, session: SessionDep, station: StationDep) -> None:
    token = token_of(request)
    if token:
        service.logout(session, token)
        station.logins.forget(token)
    response.delete_cookie(COOKIE_NAME, path="/")


@router.get("/api/session", response_model=SessionInfo)
def session_info(request: Request, session: SessionDep) -> SessionInfo:
    """How this station is protected and who is asking.

    ``open-localhost``: the page says "open demo mode".
    """
    mode, operator = identify(request, session)
    return SessionInfo(auth=mode, operator=operator)
