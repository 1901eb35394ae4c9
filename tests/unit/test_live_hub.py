from __future__ import annotations

import asyncio

import pytest

from backend.live.hub import ClientTooSlowError, LiveHub, Outbox


def test_telemetry_coalesces_latest_wins_and_durable_comes_first() -> None:
    async def scenario() -> list[dict[str, int]]:
        box = Outbox()
        for i in range(100):
            box.put({"t": i}, coalesce_key="drone:1")
        box.put({"s": 1}, coalesce_key=None)
        box.put({"s": 2}, coalesce_key=None)
        assert len(box) == 3
        return [await box.get() for _ in range(3)]

    assert asyncio.run(scenario()) == [{"s": 1}, {"s": 2}, {"t": 99}]


def test_durable_overflow_disconnects_instead_of_growing() -> None:
    async def scenario() -> None:
        box = Outbox(max_durable=10)
        for i in range(11):
            box.put({"s": i}, coalesce_key=None)
        assert len(box) == 10
        await box.get()

    with pytest.raises(ClientTooSlowError):
        asyncio.run(scenario())


def test_publish_from_another_thread_reaches_every_client() -> None:
    async def scenario() -> tuple[dict[str, str], dict[str, str]]:
        hub = LiveHub()
        hub.bind(asyncio.get_running_loop())
        a, b = hub.connect(), hub.connect()
        await asyncio.to_thread(hub.publish, {"type": "x"})
        return await asyncio.wait_for(a.get(), 1), await asyncio.wait_for(b.get(), 1)

    assert asyncio.run(scenario()) == ({"type": "x"}, {"type": "x"})
