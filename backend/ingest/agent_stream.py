"""``/ws/agent``: each drone's frame and sighting stream (wire format in :mod:`drone_agent.protocol`).

Sightings are written first, then acknowledged by id, then broadcast: the agent forgets a sighting
only once it is in the database. Under load, sightings that queue up while a write runs go into the
next write together, and every connection's writes share the station's one
:class:`~backend.ingest.sighting_writer.SightingWriter`: a few larger transactions, not many small.
Updates of a raised sighting (more observations, a refined position) go the same way and are
acknowledged by the sighting's id. Coverage footprints feed the ground station's searched-area
grids (in memory) and go to the live hub as they come; the coverage summary is coalesced there.
Frames are never stored: they go straight to the live hub, where each browser keeps only the latest.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from pydantic import ValidationError

from backend.auth.deps import agent_refusal, origin_allowed
from backend.ingest.sighting_writer import Durable
from backend.live.hub import DETECTIONS_KEY, FRAME_KEY
from backend.station import GroundStation, StreamCounters
from drone_agent import protocol

log = logging.getLogger(__name__)

router = APIRouter()

MAX_BATCH = 200
QUEUE_LIMIT = 1000


@router.websocket("/ws/agent")
async def agent_stream(websocket: WebSocket) -> None:
    station: GroundStation = websocket.app.state.station
    if not origin_allowed(websocket):
        await websocket.close(code=1008, reason="origin not allowed")
        return
    await websocket.accept()
    refusal = agent_refusal(websocket)
    if refusal is not None:
        # Accepted first so the agent reads the reason in the close frame (a refused handshake
        # would say only "HTTP 403").
        client = websocket.client.host if websocket.client else "?"
        log.warning("agent stream from %s refused: %s", client, refusal)
        await websocket.close(code=1008, reason=refusal)
        return
    # The writer applies back-pressure: when the queue is full, reading stops until it drains.
    queue: asyncio.Queue[Durable | tuple[str, bytes] | None] = asyncio.Queue(QUEUE_LIMIT)
    writer = asyncio.create_task(_write(station, websocket, queue), name="agent-writer")
    counters: StreamCounters = station.agent_counters
    try:
        while not writer.done():
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                break
            if message.get("text") is not None:
                try:
                    parsed = protocol.agent_text.validate_json(message["text"])
                except ValidationError:
                    counters.malformed += 1
                    log.warning("malformed agent message dropped")
                    continue
                if isinstance(parsed, protocol.Hello):
                    log.info(
                        "agent of drone %d connected (version %s)", parsed.drone_id, parsed.agent_version
                    )
                    if parsed.protocol != protocol.PROTOCOL_VERSION:
                        await websocket.close(code=1002, reason=f"protocol {protocol.PROTOCOL_VERSION} only")
                        break
                elif isinstance(parsed, protocol.Coverage):
                    _coverage(station, parsed)
                else:
                    await queue.put(parsed)
            elif message.get("bytes") is not None:
                data: bytes = message["bytes"]
                try:
                    header, jpeg = protocol.unpack_binary(data)
                except (ValueError, ValidationError):
                    counters.malformed += 1
                    continue
                if isinstance(header, protocol.FrameMeta):
                    counters.frames += 1
                    _publish_frame(station, header, data)
                else:
                    await queue.put((header.sighting_id, jpeg))
    except WebSocketDisconnect:
        pass
    finally:
        # Whatever was received is still written (and acknowledged, if the socket is open).
        with contextlib.suppress(asyncio.QueueFull):
            queue.put_nowait(None)
        try:
            await asyncio.wait_for(writer, 10)
        except (TimeoutError, WebSocketDisconnect, RuntimeError):
            writer.cancel()


def _coverage(station: GroundStation, message: protocol.Coverage) -> None:
    flight_id = station.recorder.flight_of(message.drone_id)
    station.coverage.add(message, flight_id)
    station.hub.publish_json(
        {
            "type": "footprints",
            "data": {
                "drone": message.drone_id,
                "flight_id": flight_id,
                "home": message.home.model_dump() if message.home else None,
                "footprints": [f.model_dump() for f in message.footprints],
            },
        }
    )


def _publish_frame(station: GroundStation, header: protocol.FrameMeta, data: bytes) -> None:
    station.frame_sizes[header.drone_id] = (float(header.width), float(header.height))
    hub = station.hub
    # The browser gets the agent's own binary message: header (FrameMeta JSON) then the JPEG.
    hub.publish(data, coalesce_key=f"{FRAME_KEY}{header.drone_id}")
    hub.publish_json(
        {
            "type": "detections",
            "data": {
                "drone": header.drone_id,
                "frame_id": header.frame_id,
                "capture_time": header.capture_time,
                "width": header.width,
                "height": header.height,
                "detections": [d.model_dump() for d in header.detections],
            },
        },
        coalesce_key=f"{DETECTIONS_KEY}{header.drone_id}",
    )


async def _write(
    station: GroundStation,
    websocket: WebSocket,
    queue: asyncio.Queue[Durable | tuple[str, bytes] | None],
) -> None:
    done = False
    while not done:
        batch: list[Durable] = []
        snapshots: list[tuple[str, bytes]] = []
        item = await queue.get()
        while True:
            if item is None:
                done = True
            elif isinstance(item, tuple):
                snapshots.append(item)
            else:
                batch.append(item)
            if done or queue.empty() or len(batch) >= MAX_BATCH:
                break
            item = queue.get_nowait()
        if not batch and not snapshots:
            continue
        changed, attached = await station.sighting_writer.store(batch, snapshots)
        station.agent_counters.sightings += len(batch)
        if batch:
            ack = protocol.Ack(sighting_ids=list(dict.fromkeys(s.sighting_id for s in batch)))
            with contextlib.suppress(WebSocketDisconnect, RuntimeError):
                await websocket.send_text(ack.model_dump_json())
        for out in changed:
            station.hub.publish_json({"type": "sighting", "data": out.model_dump(mode="json")})
        for sighting_id in attached:
            log.debug("snapshot stored for sighting %s", sighting_id)
