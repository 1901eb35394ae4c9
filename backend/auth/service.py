"""Operator accounts and logins, in one place. Passwords are hashed with Argon2id."""

from __future__ import annotations

import hashlib
import secrets
from datetime import datetime, timedelta

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from sqlalchemy import delete, exists, select
from sqlalchemy.orm import Session

from backend.errors import ApiError, ConflictError, UnauthorizedError
from backend.models import ROLES, Operator, OperatorToken
from backend.models.base import utcnow

_hasher = PasswordHasher()
# Verified against when the name is unknown, so a wrong name costs as long as a wrong password.
_DUMMY_HASH = _hasher.hash("not a password")


def token_digest(token: str) -> str:
    """Tokens are stored (and cached) only as their digest."""
    return hashlib.sha256(token.encode()).hexdigest()


def has_operators(session: Session) -> bool:
    return bool(session.scalar(select(exists().where(Operator.id.is_not(None)))))


def add_operator(session: Session, username: str, password: str, role: str) -> Operator:
    if role not in ROLES:
        raise ApiError(f"role must be one of {', '.join(ROLES)}")
    if not username or len(username) > 64:
        raise ApiError("username must be 1 to 64 characters")
    if len(password) < 8:
        raise ApiError("password must be at least 8 characters")
    if session.scalar(select(Operator).where(Operator.username == username)) is not None:
        raise ConflictError(f"operator {username!r} already exists")
    operator = Operator(username=username, password_hash=_hasher.hash(password), role=role)
    session.add(operator)
    session.flush()
    return operator


def login(session: Session, username: str, password: str, hours: float) -> tuple[str, Operator]:
    operator = session.scalar(select(Operator).where(Operator.username == username))
    try:
        _hasher.verify(operator.password_hash if operator else _DUMMY_HASH, password)
    except (VerificationError, InvalidHashError):
        operator = None
    if operator is None:
        raise UnauthorizedError("wrong username or password")
    if _hasher.check_needs_rehash(operator.password_hash):
        operator.password_hash = _hasher.hash(password)
    token = secrets.token_urlsafe(32)
    now = utcnow()
    session.add(
        OperatorToken(
            token_sha256=token_digest(token),
            operator_id=operator.id,
            created_at=now,
            expires_at=now + timedelta(hours=hours),
        )
    )
    return token, operator


def operator_for_token(session: Session, token: str) -> tuple[Operator, datetime] | None:
    """The operator a live token belongs to, and when the token expires."""
    query = (
        select(Operator, OperatorToken.expires_at)
        .join(OperatorToken, OperatorToken.operator_id == Operator.id)
        .where(OperatorToken.token_sha256 == token_digest(token), OperatorToken.expires_at > utcnow())
    )
    row = session.execute(query).first()
    return None if row is None else (row[0], row[1])


def logout(session: Session, token: str) -> None:
    session.execute(delete(OperatorToken).where(OperatorToken.token_sha256 == token_digest(token)))
