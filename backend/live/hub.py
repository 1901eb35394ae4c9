"""Fan-out of live events to every connected browser.

Each client has its own bounded outbox. Telemetry-like messages carry a coalescing key and replace
the older message with the same key (latest wins), so a slow client gets fewer updates, never a
growing backlog. Durable messages (sightings, link events) are kept in order; a client that falls
so far behind that they overflow is disconnected and re-syncs over REST when it reconnects.
"""

from __future__ import annotations

import asyncio
import json
import logging
import threading
from collections import OrderedDict, deque
from dataclasses import dataclass, field
from typing import Any

log = logging.getLogger(__name__)

# A dict (sent as JSON), a str already encoded as JSON, or bytes (a binary frame).
Message = dict[str, Any] | str | bytes
FRAME_KEY = "frame:"  # the coalescing key of drone N's video is frame:N
DETECTIONS_KEY = "detections:"  # and of the boxes in that video, detections:N
_VIDEO = (FRAME_KEY, DETECTIONS_KEY)


class ClientTooSlowError(Exception):
    """The client's durable backlog overflowed; it must reconnect and re-sync."""


@dataclass(eq=False)  # identity semantics: outboxes live in a set
class Outbox:
    max_durable: int = 1000
    _coalesced: OrderedDict[str, Message] = field(default_factory=OrderedDict)
    _durable: deque[Message] = field(default_factory=deque)
    _ready: asyncio.Event = field(default_factory=asyncio.Event)
    overflowed: bool = False
    coalesced_away: int = 0
    # Video (frames and their detections) only of these drones' keys; None: every drone's.
    video_keys: frozenset[str] | None = None

    def watch_frames(self, drones: list[int] | None) -> None:
        self.video_keys = None if drones is None else frozenset(f"{p}{d}" for p in _VIDEO for d in drones)
        for key in [k for k in self._coalesced if not self._wanted(k)]:
            del self._coalesced[key]

    def _wanted(self, coalesce_key: str) -> bool:
        keys = self.video_keys
        return keys is None or coalesce_key in keys or not coalesce_key.startswith(_VIDEO)

    def put(self, message: Message, coalesce_key: str | None) -> None:
        if coalesce_key is not None and not self._wanted(coalesce_key):
            return
        if coalesce_key is None:
            if len(self._durable) >= self.max_durable:
                self.overflowed = True
            else:
                self._durable.append(message)
        else:
            if coalesce_key in self._coalesced:
                self.coalesced_away += 1
                del self._coalesced[coalesce_key]
            self._coalesced[coalesce_key] = message
        self._ready.set()

    async def get(self) -> Message:
        return (await self.get_many(1))[0]

    async def get_many(self, limit: int) -> list[Message]:
        """Everything ready, up to ``limit`` (at least one: waits for it), durable messages first."""
        return [message for message, _key in await self.get_many_with_keys(limit)]

    async def get_many_with_keys(self, limit: int) -> list[tuple[Message, str | None]]:
        """Like :meth:`get_many`, with each coalescing key (None: durable); for relays to other
        instances."""
        while not (self._durable or self._coalesced):
            if self.overflowed:
                raise ClientTooSlowError
            self._ready.clear()
            await self._ready.wait()
        if self.overflowed:
            raise ClientTooSlowError
        out: list[tuple[Message, str | None]] = []
        while len(out) < limit and (self._durable or self._coalesced):
            # Durable messages first: an alert must not wait behind telemetry.
            if self._durable:
                out.append((self._durable.popleft(), None))
            else:
                key, message = self._coalesced.popitem(last=False)
                out.append((message, key))
        return out

    def reset(self) -> int:
        """Forget the durable backlog after an overflow; returns how many messages were dropped."""
        dropped = len(self._durable)
        self._durable.clear()
        self.overflowed = False
        return dropped

    def __len__(self) -> int:
        return len(self._durable) + len(self._coalesced)


class LiveHub:
    """Publish from any thread; clients consume on the event loop that ``bind`` was given."""

    def __init__(self) -> None:
        self._clients: set[Outbox] = set()
        # Consumers of this instance's own messages only (the Redis bridge), not of relayed ones.
        self._relays: set[Outbox] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._lock = threading.Lock()

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop

    def connect(self) -> Outbox:
        outbox = Outbox()
        with self._lock:
            self._clients.add(outbox)
        return outbox

    def connect_relay(self, max_durable: int) -> Outbox:
        outbox = Outbox(max_durable=max_durable)
        with self._lock:
            self._relays.add(outbox)
        return outbox

    def disconnect(self, outbox: Outbox) -> None:
        with self._lock:
            self._clients.discard(outbox)
            self._relays.discard(outbox)

    @property
    def client_count(self) -> int:
        return len(self._clients)

    def publish_json(
        self, message: dict[str, Any], coalesce_key: str | None = None, relay: bool = True
    ) -> None:
        """Encode once here rather than once per client."""
        self.publish(json.dumps(message, separators=(",", ":"), default=str), coalesce_key, relay)

    def publish(self, message: Message, coalesce_key: str | None = None, relay: bool = True) -> None:
        """Thread-safe. Hands the message to the event loop; never blocks the caller.

        ``relay=False``: for this instance's browsers only (its own health, say), not the others'.
        """
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        try:
            running = asyncio.get_running_loop()
        except RuntimeError:
            running = None
        if running is loop:
            self._deliver(message, coalesce_key, relay)
        else:
            loop.call_soon_threadsafe(self._deliver, message, coalesce_key, relay)

    def deliver_remote(self, message: Message, coalesce_key: str | None) -> None:
        """On the event loop: a message another instance published, for this instance's browsers."""
        self._deliver(message, coalesce_key, relay=False)

    def _deliver(self, message: Message, coalesce_key: str | None, relay: bool = True) -> None:
        with self._lock:
            clients = list(self._clients)
            if relay:
                clients += self._relays
        for outbox in clients:
            outbox.put(message, coalesce_key)
