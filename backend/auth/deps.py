"""Who is asking, and may they: ``CurrentOperator`` for any logged-in role, ``require(role)`` for more.

Open demo mode: while no operator account exists and the station serves only this machine (bound to
a loopback address), every request acts as an engineer named ``demo``. Once an account exists, or
on any other address, every request needs a login (a Bearer token or the session cookie).
"""

from __future__ import annotations

import hmac
import ipaddress
from collections.abc import Awaitable, Callable
from typing import Annotated

from fastapi import Depends
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool
from starlette.requests import HTTPConnection

from backend.auth import service
from backend.auth.schemas import AuthMode, OperatorOut, Role
from backend.errors import ForbiddenError, UnauthorizedError
from backend.station import GroundStation

COOKIE_NAME = "searchlight_session"
ROLE_RANK: dict[str, int] = {"viewer": 0, "operator": 1, "engineer": 2}
DEMO_OPERATOR = OperatorOut(username="demo", role="engineer")


def is_loopback(host: str | None) -> bool:
    if host in ("localhost", "testclient"):
        return True
    try:
        return host is not None and ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def auth_mode(station: GroundStation, session: Session) -> AuthMode:
    if not is_loopback(station.settings.host) or station.logins.accounts_exist():
        return "accounts"
    if not service.has_operators(session):
        return "open-localhost"
    station.logins.remember_accounts()
    return "accounts"


def operator_of(station: GroundStation, session: Session, token: str) -> OperatorOut | None:
    """Whose token this is (None: nobody's, or expired); a recently checked one from the cache.

    The session connects only if the database is asked, so a cached login costs no round trip."""
    cached = station.logins.operator(token)
    if cached is not None:
        return cached
    found = service.operator_for_token(session, token)
    if found is None:
        return None
    row, expires_at = found
    operator = OperatorOut(username=row.username, role=row.role)  # type: ignore[arg-type]
    station.logins.remember(token, operator, expires_at)
    return operator


def token_of(conn: HTTPConnection, allow_query: bool = False) -> str | None:
    """Browsers cannot set headers on a WebSocket: there (only) ``?token=`` is accepted too."""
    header = conn.headers.get("authorization", "")
    scheme, _, value = header.partition(" ")
    if scheme.lower() == "bearer" and value.strip():
        return value.strip()
    cookie = conn.cookies.get(COOKIE_NAME)
    if cookie:
        return cookie
    return conn.query_params.get("token") if allow_query else None


def identify(
    conn: HTTPConnection, session: Session, allow_query: bool = False
) -> tuple[AuthMode, OperatorOut | None]:
    """The mode and the operator (None: nobody logged in)."""
    station: GroundStation = conn.app.state.station
    token = token_of(conn, allow_query)
    if token:
        operator = operator_of(station, session, token)
        if operator is not None:
            return auth_mode(station, session), operator
    mode = auth_mode(station, session)
    client = conn.client.host if conn.client else None
    if mode == "open-localhost" and is_loopback(client):
        return mode, DEMO_OPERATOR
    return mode, None


def _identify_in_session(conn: HTTPConnection) -> OperatorOut | None:
    # Its own short session: a request that then waits on a drone must not hold a connection.
    station: GroundStation = conn.app.state.station
    with station.sessions() as session, session.begin():
        return identify(conn, session)[1]


async def _current(conn: HTTPConnection) -> OperatorOut:
    # On the event loop when the login was checked moments ago: under load, a hop to a worker
    # thread and back costs more than the check.
    station: GroundStation = conn.app.state.station
    token = token_of(conn)
    operator = station.logins.operator(token) if token else None
    if operator is None:
        operator = await run_in_threadpool(_identify_in_session, conn)
    if operator is None:
        raise UnauthorizedError("log in first (POST /api/auth/login)")
    return operator


CurrentOperator = Annotated[OperatorOut, Depends(_current)]


def require(role: Role) -> Callable[[OperatorOut], Awaitable[OperatorOut]]:
    async def check(operator: CurrentOperator) -> OperatorOut:
        if ROLE_RANK[operator.role] < ROLE_RANK[role]:
            raise ForbiddenError(f"this needs the {role} role; {operator.username} is a {operator.role}")
        return operator

    return check


ReviewerDep = Annotated[OperatorOut, Depends(require("operator"))]
EngineerDep = Annotated[OperatorOut, Depends(require("engineer"))]


def origin_allowed(conn: HTTPConnection) -> bool:
    """A WebSocket from a browser must come from this station's own page (or a configured origin).

    Browsers always send ``Origin`` on a WebSocket; agents and scripts send none and are let through.
    """
    origin = conn.headers.get("origin")
    if origin is None:
        return True
    station: GroundStation = conn.app.state.station
    if origin in station.settings.allowed_origins:
        return True
    _scheme, _, rest = origin.partition("://")
    return rest.rstrip("/") == conn.headers.get("host", "")


def agent_refusal(conn: HTTPConnection) -> str | None:
    """Why an agent may not stream to this station (None: it may). With an agent token configured,
    every agent presents it (``Authorization: Bearer``); without one, only agents on this machine
    connect (the demo), so nobody on the field network can inject sightings."""
    station: GroundStation = conn.app.state.station
    expected = station.settings.agent_token
    if expected is None:
        client = conn.client.host if conn.client else None
        if is_loopback(client):
            return None
        return "agents from other machines need the station's agent token (SEARCHLIGHT_AGENT_TOKEN)"
    scheme, _, value = conn.headers.get("authorization", "").partition(" ")
    presented = value.strip() if scheme.lower() == "bearer" else ""
    if not hmac.compare_digest(presented.encode(), expected.get_secret_value().encode()):
        return "wrong or missing agent token"
    return None
