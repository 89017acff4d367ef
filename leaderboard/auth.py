"""Tokens and sessions: shown once, stored as a keyed hash, compared in constant time, revocable.

A token reads `rlm_<id>_<secret>`: the id (public, 12 hex digits) finds the row, the secret (32 random bytes,
url-safe base64) is checked against HMAC-SHA256(site key, secret) with `hmac.compare_digest`. A browser
session is a signed cookie naming a token id and an expiry; it dies with its token.
"""

import asyncio
import datetime as dt
import hashlib
import hmac
import secrets
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Final

from sqlalchemy import select
from sqlalchemy.orm import Session

from realim.leaderboard.models import Scope, Team, Token, utcnow

__all__ = [
    "PREFIX",
    "SESSION_DAYS",
    "AuthError",
    "Caller",
    "SlowDown",
    "create_token",
    "revoke_token",
    "session_cookie",
    "team_tokens",
    "verify_cookie",
    "verify_token",
]

PREFIX: Final = "rlm"
SESSION_DAYS: Final = 7


class AuthError(Exception):
    """A token or session was refused; the message is the one line the client gets."""


@dataclass(frozen=True)
class Caller:
    """Who a valid token belongs to."""

    token_id: str
    team_id: int
    team: str
    scope: Scope

    @property
    def admin(self) -> bool:
        """Whether the token has the admin scope."""
        return self.scope is Scope.ADMIN


def _hash(key: bytes, secret: str) -> str:
    return hmac.new(key, secret.encode(), hashlib.sha256).hexdigest()


def create_token(session: Session, key: bytes, team: Team, scope: Scope, label: str = "") -> str:
    """Make a token for a team; the returned text is the only time the secret exists outside the client."""
    token_id, secret = secrets.token_hex(6), secrets.token_urlsafe(32)
    session.add(Token(id=token_id, team_id=team.id, scope=scope.value, secret_hash=_hash(key, secret), label=label))
    return f"{PREFIX}_{token_id}_{secret}"


def _parse(token: str) -> tuple[str, str]:
    prefix, _, rest = token.partition("_")
    token_id, _, secret = rest.partition("_")
    if prefix != PREFIX or len(token_id) != 12 or not secret:
        msg = "malformed token: expected rlm_<id>_<secret> as the host gave it"
        raise AuthError(msg)
    return token_id, secret


def verify_token(session: Session, key: bytes, token: str) -> Caller:
    """The caller a token belongs to.

    Raises:
        AuthError: malformed, unknown, wrong secret, or revoked (one line, never echoing the token).
    """
    token_id, secret = _parse(token)
    row = session.get(Token, token_id)
    # compare even when the id is unknown, so timing does not tell known ids from unknown ones
    expected = row.secret_hash if row is not None else _hash(key, "")
    if not hmac.compare_digest(expected, _hash(key, secret)) or row is None:
        msg = "invalid token: ask the host for a new one"
        raise AuthError(msg)
    if row.revoked_at is not None:
        msg = f"token {token_id} was revoked on {row.revoked_at:%Y-%m-%d %H:%M} UTC; ask the host for a new one"
        raise AuthError(msg)
    team = session.get_one(Team, row.team_id)
    return Caller(token_id=token_id, team_id=team.id, team=team.name, scope=Scope(row.scope))


def revoke_token(session: Session, token_id: str) -> Token:
    """Revoke a token by its id (the part after `rlm_`).

    Raises:
        AuthError: no such token.
    """
    row = session.get(Token, token_id)
    if row is None:
        msg = f"no token '{token_id}' (realim leaderboard admin tokens SITE lists them)"
        raise AuthError(msg)
    if row.revoked_at is None:
        row.revoked_at = utcnow()
    return row


def team_tokens(session: Session) -> list[tuple[Token, str]]:
    """Every token with its team's name (never a secret: only hashes are stored)."""
    rows = session.execute(select(Token, Team.name).join(Team, Team.id == Token.team_id).order_by(Token.created_at))
    return [(t, name) for t, name in rows]


def session_cookie(key: bytes, token_id: str, now: dt.datetime | None = None) -> str:
    """A signed cookie value naming a token, valid for SESSION_DAYS."""
    expires = int(((now or utcnow()) + dt.timedelta(days=SESSION_DAYS)).timestamp())
    body = f"{token_id}.{expires}"
    return f"{body}.{_hash(key, 'session:' + body)}"


def verify_cookie(session: Session, key: bytes, cookie: str) -> Caller:
    """The caller of a session cookie.

    Raises:
        AuthError: forged, expired, or its token revoked.
    """
    token_id, _, rest = cookie.partition(".")
    expires, _, sig = rest.partition(".")
    if not hmac.compare_digest(sig, _hash(key, f"session:{token_id}.{expires}")) or not expires.isdigit():
        msg = "invalid session: log in again with your token"
        raise AuthError(msg)
    if int(expires) < time.time():
        msg = "session expired: log in again with your token"
        raise AuthError(msg)
    row = session.get(Token, token_id)
    if row is None or row.revoked_at is not None:
        msg = "the token of this session was revoked: log in with a new one"
        raise AuthError(msg)
    team = session.get_one(Team, row.team_id)
    return Caller(token_id=token_id, team_id=team.id, team=team.name, scope=Scope(row.scope))


class SlowDown:
    """Delays the refusals of a client that keeps sending bad tokens: guessing is slowed, honest typos are not,
    and a valid token from the same address is never delayed.

    After `free` failures within `window_s`, each further refusal to that client waits `base_s * 2**n` seconds
    (n = failures beyond `free`), at most `max_s`, before it is sent.
    """

    def __init__(self, *, free: int = 5, window_s: float = 600.0, base_s: float = 0.5, max_s: float = 8.0) -> None:
        self.free, self.window_s, self.base_s, self.max_s = free, window_s, base_s, max_s
        self._failures: dict[str, deque[float]] = {}
        self._lock = threading.Lock()

    def delay_s(self, client: str) -> float:
        """How long to hold this client's next token check."""
        with self._lock:
            recent = self._recent(client)
            over = len(recent) - self.free - 1
            return 0.0 if over < 0 else min(self.max_s, self.base_s * 2.0**over)

    def failed(self, client: str) -> None:
        """Record a bad token from a client."""
        with self._lock:
            self._recent(client).append(time.monotonic())

    async def penalise(self, client: str) -> None:
        """Record a bad token and hold the refusal as long as this client has earned."""
        self.failed(client)
        if delay := self.delay_s(client):
            await asyncio.sleep(delay)

    def _recent(self, client: str) -> deque[float]:
        q = self._failures.setdefault(client, deque())
        while q and q[0] < time.monotonic() - self.window_s:
            q.popleft()
        if not q and len(self._failures) > 10_000:  # bounded memory under many clients
            self._failures.clear()
            q = self._failures.setdefault(client, deque())
        return q
