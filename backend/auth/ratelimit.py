"""Failed logins are limited per client address and per user name, in memory.

A sliding window: after ``max_failures`` failed attempts within ``window_s`` a key is refused with
429 until its oldest failure leaves the window. A success clears the name's and the address's
failures. Each instance counts its own; behind N instances an attacker gets N times the budget,
which Argon2's cost per attempt still keeps slow.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable

from backend.errors import ApiError

MAX_FAILURES = 10
WINDOW_S = 60.0
MAX_KEYS = 10_000  # bounded memory under a spray of names


class TooManyAttemptsError(ApiError):
    status_code = 429

    def __init__(self, retry_after_s: float) -> None:
        super().__init__(f"too many failed logins; try again in {math.ceil(retry_after_s)} s")
        self.retry_after_s = retry_after_s


class LoginLimiter:
    def __init__(
        self,
        max_failures: int = MAX_FAILURES,
        window_s: float = WINDOW_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.max_failures, self.window_s, self.clock = max_failures, window_s, clock
        self._failures: dict[str, deque[float]] = {}
        self._lock = threading.Lock()

    def _keys(self, client: str | None, username: str) -> tuple[str, str]:
        return f"ip:{client or '?'}", f"user:{username.lower()}"

    def check(self, client: str | None, username: str) -> None:
        """Raises :class:`TooManyAttemptsError` if either key is over its budget."""
        now = self.clock()
        with self._lock:
            for key in self._keys(client, username):
                times = self._failures.get(key)
                if times is None:
                    continue
                while times and now - times[0] >= self.window_s:
                    times.popleft()
                if len(times) >= self.max_failures:
                    raise TooManyAttemptsError(self.window_s - (now - times[0]))

    def failed(self, client: str | None, username: str) -> None:
        now = self.clock()
        with self._lock:
            if len(self._failures) >= MAX_KEYS:
                fresh = {k: v for k, v in self._failures.items() if v and now - v[-1] < self.window_s}
                if len(fresh) >= MAX_KEYS:  # a spray of names: keep limiting the addresses
                    fresh = {k: v for k, v in fresh.items() if k.startswith("ip:")}
                self._failures = fresh
            for key in self._keys(client, username):
                self._failures.setdefault(key, deque(maxlen=self.max_failures)).append(now)

    def succeeded(self, client: str | None, username: str) -> None:
        with self._lock:
            for key in self._keys(client, username):
                self._failures.pop(key, None)
