"""Fan-out between ground station instances through Redis pub/sub.

Several instances behind one address share one PostgreSQL; each drone's stream reaches only one of
them. Every message an instance publishes to its own :class:`~backend.live.hub.LiveHub` also goes
to one Redis channel, and every instance delivers what the others published to its own browsers, so
an operator connected anywhere sees every drone.

The bridge is one more consumer of the hub, with an outbox like a browser's: telemetry and frames
coalesce (latest wins) while Redis is slow or away, durable messages queue up to a bound. Each
message carries the instance id of its sender; an instance skips its own (it delivered them
locally already), so nothing reaches a browser twice. While Redis is unreachable the instance keeps
serving its own drones and reconnects with back-off; what others published meanwhile is gone, and
browsers re-sync over REST as they do after any reconnect.

Wire format, one Redis message: ``instance \\0 kind \\0 coalesce-key \\0 payload`` where kind is
``j`` (UTF-8 JSON text) or ``b`` (a binary frame) and an empty key means durable.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import uuid
from dataclasses import dataclass
from typing import Any, Literal

import redis.asyncio as aioredis
from redis.exceptions import RedisError

from backend.live.hub import ClientTooSlowError, LiveHub, Message, Outbox

log = logging.getLogger(__name__)

DEFAULT_CHANNEL = "searchlight:live"
RELAY_MAX_DURABLE = 10_000
PUBLISH_BATCH = 500
RECONNECT_MIN_S = 0.2
RECONNECT_MAX_S = 5.0

BridgeState = Literal["off", "connecting", "ok", "unreachable"]


@dataclass
class BridgeCounters:
    published: int = 0
    received: int = 0
    own_skipped: int = 0
    malformed: int = 0
    dropped: int = 0  # durable messages lost while Redis was away


def encode(instance: str, message: Message, coalesce_key: str | None) -> bytes:
    if isinstance(message, bytes):
        kind, payload = b"b", message
    else:
        text = message if isinstance(message, str) else json.dumps(message, separators=(",", ":"))
        kind, payload = b"j", text.encode()
    return b"\0".join((instance.encode(), kind, (coalesce_key or "").encode(), payload))


def decode(data: bytes) -> tuple[str, Message, str | None]:
    """The inverse of :func:`encode`; raises ValueError on anything else."""
    parts = data.split(b"\0", 3)
    if len(parts) != 4 or parts[1] not in (b"j", b"b") or not parts[0]:
        raise ValueError("not a live-hub message")
    instance, kind, key, payload = parts
    message: Message = payload if kind == b"b" else payload.decode()
    return instance.decode(), message, key.decode() or None


class RedisBridge:
    """Relays this instance's hub messages to Redis and the other instances' ones back."""

    def __init__(
        self,
        url: str,
        hub: LiveHub,
        instance_id: str | None = None,
        channel: str = DEFAULT_CHANNEL,
    ) -> None:
        self.url = url
        self.hub = hub
        self.instance_id = instance_id or uuid.uuid4().hex[:12]
        self.channel = channel
        self.counters = BridgeCounters()
        self.state: BridgeState = "connecting"
        self._outbox: Outbox | None = None
        self._tasks: list[asyncio.Task[None]] = []

    async def start(self) -> None:
        self._outbox = self.hub.connect_relay(RELAY_MAX_DURABLE)
        self._tasks = [
            asyncio.create_task(self._publish_loop(), name="redis-publish"),
            asyncio.create_task(self._subscribe_loop(), name="redis-subscribe"),
        ]
        log.info("live events shared through Redis as instance %s", self.instance_id)

    async def stop(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._tasks.clear()
        if self._outbox is not None:
            self.hub.disconnect(self._outbox)

    def status(self) -> dict[str, Any]:
        return {"state": self.state, "instance": self.instance_id, **self.counters.__dict__}

    def _set_state(self, state: BridgeState, reason: str = "") -> None:
        if state != self.state:
            if state == "unreachable":
                log.warning("Redis unreachable (%s): live events from other instances paused", reason)
            elif state == "ok":
                log.info("Redis connected: live events shared with other instances")
            self.state = state

    def _client(self) -> aioredis.Redis:
        return aioredis.Redis.from_url(  # type: ignore[no-any-return]
            self.url, socket_connect_timeout=2, socket_timeout=None, health_check_interval=10
        )

    async def _publish_loop(self) -> None:
        assert self._outbox is not None
        outbox = self._outbox
        delay = RECONNECT_MIN_S
        while True:
            client = self._client()
            try:
                while True:
                    try:
                        ready = await outbox.get_many_with_keys(PUBLISH_BATCH)
                    except ClientTooSlowError:
                        # Redis was away for long: what overflowed is gone, browsers re-sync over REST.
                        self.counters.dropped += outbox.reset()
                        continue
                    # Everything ready in one round trip: one PUBLISH each, in a pipeline.
                    pipe = client.pipeline(transaction=False)
                    for message, key in ready:
                        pipe.publish(self.channel, encode(self.instance_id, message, key))
                    await pipe.execute()
                    self.counters.published += len(ready)
                    delay = RECONNECT_MIN_S
            except (RedisError, OSError) as e:
                self._set_state("unreachable", str(e) or type(e).__name__)
            finally:
                with contextlib.suppress(Exception):
                    await client.aclose()
            await asyncio.sleep(delay)
            delay = min(RECONNECT_MAX_S, delay * 2)

    async def _subscribe_loop(self) -> None:
        delay = RECONNECT_MIN_S
        while True:
            client = self._client()
            pubsub = client.pubsub(ignore_subscribe_messages=True)
            try:
                await pubsub.subscribe(self.channel)
                self._set_state("ok")
                delay = RECONNECT_MIN_S
                while True:
                    item = await pubsub.get_message(timeout=1.0)
                    if item is not None and item.get("type") == "message":
                        self._receive(item["data"])
            except (RedisError, OSError) as e:
                self._set_state("unreachable", str(e) or type(e).__name__)
            finally:
                with contextlib.suppress(Exception):
                    await pubsub.aclose()  # type: ignore[no-untyped-call]
                    await client.aclose()
            await asyncio.sleep(delay)
            delay = min(RECONNECT_MAX_S, delay * 2)

    def _receive(self, data: Any) -> None:
        try:
            instance, message, key = decode(data if isinstance(data, bytes) else str(data).encode())
        except (ValueError, UnicodeDecodeError):
            self.counters.malformed += 1
            return
        if instance == self.instance_id:
            self.counters.own_skipped += 1
            return
        self.counters.received += 1
        self.hub.deliver_remote(message, key)
