from __future__ import annotations

from datetime import UTC, datetime, timedelta

from backend.auth.cache import MAX_TOKENS, LoginCache
from backend.auth.schemas import OperatorOut
from tests.conftest import FakeClock

ANNA = OperatorOut(username="anna", role="operator")
NOW = datetime(2026, 6, 1, 12, 0, tzinfo=UTC)


class WallClock:
    def __init__(self) -> None:
        self.now = NOW

    def __call__(self) -> datetime:
        return self.now


def test_a_checked_token_is_trusted_for_the_ttl_then_looked_up_again() -> None:
    clock = FakeClock()
    cache = LoginCache(ttl_s=5.0, clock=clock, wall_clock=WallClock())
    assert cache.operator("t") is None
    cache.remember("t", ANNA, NOW + timedelta(hours=1))
    assert cache.operator("t") == ANNA
    assert cache.operator("other") is None
    clock.now += 4.9
    assert cache.operator("t") == ANNA
    clock.now += 0.2
    assert cache.operator("t") is None


def test_never_past_the_tokens_own_expiry() -> None:
    wall = WallClock()
    cache = LoginCache(ttl_s=5.0, clock=FakeClock(), wall_clock=wall)
    cache.remember("t", ANNA, NOW + timedelta(seconds=1))
    assert cache.operator("t") == ANNA
    wall.now = NOW + timedelta(seconds=1)
    assert cache.operator("t") is None


def test_logout_forgets_at_once_and_memory_is_bounded() -> None:
    cache = LoginCache(clock=FakeClock(), wall_clock=WallClock())
    cache.remember("t", ANNA, NOW + timedelta(hours=1))
    cache.forget("t")
    assert cache.operator("t") is None
    for i in range(MAX_TOKENS + 10):
        cache.remember(f"t{i}", ANNA, NOW + timedelta(hours=1))
    assert len(cache._tokens) <= MAX_TOKENS
    assert cache.operator(f"t{MAX_TOKENS + 9}") == ANNA


def test_accounts_exist_only_while_recently_seen() -> None:
    clock = FakeClock()
    cache = LoginCache(ttl_s=5.0, clock=clock)
    assert not cache.accounts_exist()
    cache.remember_accounts()
    assert cache.accounts_exist()
    clock.now += 5.0
    assert not cache.accounts_exist()
