"""``/ws/live``: one WebSocket per browser for everything that changes."""

from __future__ import annotations

import asyncio
import contextlib
import logging

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from backend.live.hub import ClientTooSlowError
from backend.station import GroundStation

log = logging.getLogger(__name__)

router = APIRouter()

SEND_TIMEOUT_S = 5.0


@router.websocket("/ws/live")
async def live(websocket: WebSocket) -> None:
    station: GroundStation = websocket.app.state.station
    await websocket.accept()
    outbox = station.hub.connect()
    try:
        # A fresh client first gets the whole picture, then changes.
        await websocket.send_json(
            {"type": "snapshot", "data": {"drones": [d.model_dump() for d in station.registry.all_live()]}}
        )
        receiver = asyncio.create_task(_drain_incoming(websocket))
        try:
            while not receiver.done():
                getter = asyncio.create_task(outbox.get())
                done, _ = await asyncio.wait({getter, receiver}, return_when=asyncio.FIRST_COMPLETED)
                if getter not in done:
                    getter.cancel()
                    break
                # A client that stops reading must not hold its sender forever.
                await asyncio.wait_for(websocket.send_json(getter.result()), SEND_TIMEOUT_S)
        finally:
            receiver.cancel()
            with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect):
                await receiver
    except ClientTooSlowError:
        log.warning("live client too slow; closing so it re-syncs")
        with contextlib.suppress(Exception):
            await websocket.close(code=1013, reason="too slow: reconnect and re-sync")
    except (WebSocketDisconnect, TimeoutError, RuntimeError):
        pass
    finally:
        station.hub.disconnect(outbox)


async def _drain_incoming(websocket: WebSocket) -> None:
    """The browser sends nothing yet; reading notices when it goes away."""
    while True:
        await websocket.receive_text()
