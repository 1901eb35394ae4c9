"""The frame and detection stream to the ground station: a WebSocket client in its own thread.

    detector thread --offer()--> [latest frames, bounded] ----\
                        \\--> spool (disk, before sending) --+--> uplink thread --> /ws/agent (GCS)
                                                              <-- Ack {sighting_ids} -- removes from spool

- ``offer`` never blocks: frames wait in a small buffer; the sender takes the newest and drops
  (and counts) the older ones, so a slow link costs frames, never capture time or memory.
- Sightings are durable: written to the :class:`~drone_agent.link.spool.Spool` first, sent oldest
  first, resent after a reconnect (or when unacknowledged for a while), removed only on an Ack.
  Each send round carries a few backlog sightings and then a live frame, so neither starves.
- A record the station rejects (it can never be stored) goes to the spool's dead-letter folder.
- Sighting updates (a raised sighting seen again) carry the whole current state: only the newest
  per sighting is kept, sent once the sighting itself is acknowledged, and forgotten on its ack.
- Coverage footprints queue (bounded) and go in batches, so a short outage costs none of them.
- Video is delay-bounded (:mod:`drone_agent.link.pacing`): the station acknowledges each frame on
  arrival; no more is in flight than the measured rate delivers within the target delay, and the
  picture (size, quality, frame rate) is chosen from that rate. Sightings go first in every round.
- Reconnects with capped exponential backoff; pings detect a link that is silently dead.

Wire format: :mod:`searchlight.protocol`.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import os
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from websockets.exceptions import ConnectionClosed
from websockets.frames import CloseCode

from drone_agent.jpeg import decode_jpeg, encode_jpeg
from drone_agent.link.pacing import DeliveryEstimator, LevelHold, PacingConfig, SizeModel, decide
from drone_agent.link.spool import Spool
from drone_agent.link.video_codec import Codec, Encoded, JpegLadder, make_encoder, resize
from searchlight.protocol import (
    Ack,
    Coverage,
    Detection,
    Footprint,
    FrameAck,
    FrameMeta,
    Hello,
    Home,
    KeyframeRequest,
    Pose,
    Reject,
    Sighting,
    SightingSnapshot,
    SightingUpdate,
    gcs_text,
    pack_binary,
)
from searchlight.stages import ThreadStage

log = logging.getLogger(__name__)

AGENT_VERSION = "0.1.0"
BACKOFF_S = (0.25, 5.0)  # first retry, cap
SIGHTINGS_PER_ROUND = 4
RESEND_AFTER_S = 10.0
PING_S = (2.0, 4.0)  # interval, timeout
START_LEVEL = 3  # before the first ack: a small picture, one at a time
OCCUPIED_MAX_S = 1.0  # the longest a sighting's pictures hold the video back
PROBE_EVERY_S = 1.0  # a ping over an empty link: the propagation round trip
SIGHTING_COOLDOWN_S = 2.0
KEYFRAME_ON_REQUEST_EVERY_S = 1.0  # a keyframe the station asks for is tens of kB: one a second at most
FRAME_JPEG_QUALITY = 80  # the whole frame of a sighting, for the review's detail view
FOOTPRINTS_HELD = 4096  # about 15 minutes of frames at 4-5 Hz through an outage
FOOTPRINTS_PER_MESSAGE = 200

Image = npt.NDArray[np.uint8]


@dataclass
class UplinkCounters:
    frames_offered: int = 0
    frames_sent: int = 0
    frames_dropped: int = 0
    bytes_sent: int = 0
    sightings_sent: int = 0
    updates_sent: int = 0
    footprints_sent: int = 0
    footprints_dropped: int = 0
    connects: int = 0
    keyframes_requested: int = 0  # by the station (a viewer or a recording started)
    keyframes_granted: int = 0
    quality_level: int = 0
    rate_kbps: float = 0.0  # the delivery rate video is paced by (kB/s)


@dataclass(frozen=True, slots=True)
class Captured:
    frame_id: int
    capture_time: float
    image: Image | None
    detections: tuple[Detection, ...]
    pose: Pose | None
    jpeg: bytes | None = None  # already encoded (the vision process's frame), with its size
    size: tuple[int, int] = (0, 0)


def _iou(a: Detection, b: Detection) -> float:
    ix = max(0.0, min(a.x2, b.x2) - max(a.x1, b.x1))
    iy = max(0.0, min(a.y2, b.y2) - max(a.y1, b.y1))
    inter = ix * iy
    union = (a.x2 - a.x1) * (a.y2 - a.y1) + (b.x2 - b.x1) * (b.y2 - b.y1) - inter
    return inter / union if union > 0 else 0.0


class SightingFilter:
    """A detection is a new sighting unless it overlaps one reported in the last few seconds."""

    def __init__(self, cooldown_s: float = SIGHTING_COOLDOWN_S) -> None:
        self.cooldown_s = cooldown_s
        self.recent: list[tuple[float, Detection]] = []

    def new(self, now_s: float, detections: tuple[Detection, ...]) -> list[Detection]:
        self.recent = [(t, d) for t, d in self.recent if now_s - t < self.cooldown_s]
        fresh = []
        for det in detections:
            if all(_iou(det, d) < 0.3 for _, d in self.recent):
                fresh.append(det)
            self.recent.append((now_s, det))
        return fresh


def ws_url(gcs: str) -> str:
    base = gcs.rstrip("/")
    for http, ws in (("https://", "wss://"), ("http://", "ws://")):
        if base.startswith(http):
            base = ws + base.removeprefix(http)
    return base + "/ws/agent"


class Uplink(ThreadStage):
    def __init__(
        self,
        gcs: str,
        drone_id: int,
        spool: Spool,
        *,
        frame_hz: float = 5.0,
        frame_buffer: int = 4,
        jpeg_quality: int = 80,
        max_width: int = 640,
        token: str | None = None,
        target_delay_s: float = 0.2,
        codec: Codec = "jpeg",
        clock: Callable[[], float] = time.time,
    ) -> None:
        super().__init__("uplink", stop_timeout_s=5.0)
        self.url = ws_url(gcs)
        self._headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.drone_id = drone_id
        self.spool = spool
        self.frame_hz = frame_hz
        self.frame_interval_s = 1.0 / frame_hz
        self.pacing = PacingConfig(target_delay_s=target_delay_s)
        self.estimator = DeliveryEstimator(self.pacing)
        self.encoder = make_encoder(codec, jpeg_quality)
        h264 = self.encoder.codec == "h264"
        # A video codec's delta frames are a fraction of a JPEG; its keyframes about one.
        relative = self.encoder.relative_sizes
        self.sizes = SizeModel(relative, first_guess_bytes=4_000 if h264 else 40_000)
        self.key_sizes = SizeModel(relative, first_guess_bytes=40_000) if h264 else None
        self.hold = LevelHold(up_after_s=1.0 if h264 else 0.0)
        self._probes: set[asyncio.Task[None]] = set()
        self._probed_at = float("-inf")
        self._busy_until = float("-inf")  # other traffic fills the link until then (monotonic s)
        self._key_granted_at = float("-inf")  # monotonic s
        self._previous_frame_id: int | None = None
        self.jpeg_quality = jpeg_quality
        self.max_width = max_width
        self.clock = clock
        self.counters = UplinkCounters()
        self.filter = SightingFilter()
        self._frames: deque[Captured] = deque(maxlen=frame_buffer)
        self._lock = threading.Lock()
        self._frame_ids = itertools.count(1)
        self._updates: dict[str, SightingUpdate] = {}
        self._updates_sent: dict[str, tuple[SightingUpdate, float]] = {}
        self._footprints: deque[Footprint] = deque(maxlen=FOOTPRINTS_HELD)
        self.home: Home | None = None
        self._boot = secrets.token_hex(3)
        self._sighting_seq = itertools.count(1)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._wake: asyncio.Event | None = None
        self.connected = threading.Event()

    # --- producer side (any thread, never blocks on the network) --------------------------------
    def offer(
        self, image: Image, detections: tuple[Detection, ...], pose: Pose | None, capture_time: float
    ) -> int:
        """Hand over a captured frame; detection events are spooled before this returns."""
        frame_id = next(self._frame_ids)
        self.counters.frames_offered += 1
        for det in self.filter.new(capture_time, detections):
            self._record_sighting(frame_id, capture_time, det, pose, image)
        with self._lock:
            if len(self._frames) == self._frames.maxlen:
                self.counters.frames_dropped += 1
            self._frames.append(Captured(frame_id, capture_time, image, detections, pose))
        self.wake()
        return frame_id

    def offer_jpeg(
        self,
        jpeg: bytes,
        size: tuple[int, int],
        detections: tuple[Detection, ...],
        pose: Pose | None,
        capture_time: float,
    ) -> int:
        """Hand over a frame the camera process already encoded (``size`` = width, height in px).
        Sightings are not derived from it: the caller reports them (:meth:`record_sighting`)."""
        frame_id = next(self._frame_ids)
        self.counters.frames_offered += 1
        with self._lock:
            if len(self._frames) == self._frames.maxlen:
                self.counters.frames_dropped += 1
            self._frames.append(Captured(frame_id, capture_time, None, detections, pose, jpeg, size))
        self.wake()
        return frame_id

    def record_sighting(self, sighting: Sighting, snapshot: bytes | None, frame: bytes | None = None) -> None:
        """Spool a sighting with its crop and whole frame (durable before this returns) and wake
        the sender."""
        with contextlib.suppress(OSError):  # counted as lost by the spool, logged there
            self.spool.add(sighting, snapshot, frame)
        self.wake()

    def update_sighting(self, update: SightingUpdate) -> None:
        """The newest state of a raised sighting; replaces any unsent older one."""
        with self._lock:
            self._updates[update.sighting_id] = update
        self.wake()

    def add_footprint(self, footprint: Footprint) -> None:
        with self._lock:
            if len(self._footprints) == self._footprints.maxlen:
                self.counters.footprints_dropped += 1
            self._footprints.append(footprint)

    def _record_sighting(
        self, frame_id: int, t: float, det: Detection, pose: Pose | None, image: Image
    ) -> None:
        from drone_agent.vision.observer import sighting_id  # the one id format

        sid = sighting_id(self.drone_id, self._boot, next(self._sighting_seq))
        h, w = image.shape[:2]
        x1, y1 = max(0, int(det.x1)), max(0, int(det.y1))
        x2, y2 = min(w, max(x1 + 1, int(det.x2))), min(h, max(y1 + 1, int(det.y2)))
        crop = encode_jpeg(np.ascontiguousarray(image[y1:y2, x1:x2]), 85)[0] if x2 > x1 and y2 > y1 else None
        frame = encode_jpeg(image, FRAME_JPEG_QUALITY)[0]
        sighting = Sighting(
            sighting_id=sid,
            drone_id=self.drone_id,
            frame_id=frame_id,
            capture_time=t,
            detection=det,
            pose=pose,
        )
        with contextlib.suppress(OSError):  # counted as lost by the spool, logged there
            self.spool.add(sighting, crop, frame)

    def wake(self) -> None:
        """The sender's next round now: something to send, or a stop."""
        loop, wake = self._loop, self._wake
        if loop is not None and wake is not None:
            with contextlib.suppress(RuntimeError):  # loop closing
                loop.call_soon_threadsafe(wake.set)

    # --- the sender ---------------------------------------------------------------------------
    def stats(self) -> dict[str, Any]:
        return {**asdict(self.counters), **asdict(self.spool.counters), "sightings_pending": len(self.spool)}

    def run(self) -> None:
        asyncio.run(self._main())

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._wake = asyncio.Event()
        backoff = BACKOFF_S[0]
        while not self._stop.is_set():
            started = time.monotonic()
            try:
                await self._session()
            except ConnectionClosed as e:
                refused = e.rcvd is not None and e.rcvd.code == CloseCode.POLICY_VIOLATION
                # A refusal (wrong token, wrong origin) is the operator's to fix: always said.
                level = logging.WARNING if refused else logging.INFO
                log.log(level, "uplink: %s", e.rcvd.reason if refused and e.rcvd else e)
            except Exception as e:  # any failure of one connection: log, back off, reconnect
                log.log(
                    logging.INFO if self.counters.connects else logging.DEBUG,
                    "uplink: %s (%s)",
                    type(e).__name__,
                    e,
                )
            self.connected.clear()
            if time.monotonic() - started > 10.0:
                backoff = BACKOFF_S[0]
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._stopped(), backoff)
            backoff = min(BACKOFF_S[1], backoff * 2)

    async def _stopped(self) -> None:
        while not self._stop.is_set():
            await asyncio.sleep(0.05)

    async def _session(self) -> None:
        from websockets.asyncio.client import connect

        async with connect(
            self.url, open_timeout=5, ping_interval=PING_S[0], ping_timeout=PING_S[1], close_timeout=1,
            max_size=1 << 20, additional_headers=self._headers,
        ) as ws:  # fmt: skip
            await ws.send(Hello(drone_id=self.drone_id, agent_version=AGENT_VERSION).model_dump_json())
            self.counters.connects += 1
            self.connected.set()
            log.info("uplink: connected to %s (%d sightings to send)", self.url, len(self.spool))
            in_flight: dict[str, float] = {}
            self.estimator.reset_in_flight()  # frames of a closed connection are never acked
            self.encoder.restart()  # the station starts this connection's video at a keyframe
            reader = asyncio.create_task(self._read_acks(ws, in_flight))
            try:
                await self._send_loop(ws, in_flight, reader)
            finally:
                reader.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await reader

    async def _read_acks(self, ws: Any, in_flight: dict[str, float]) -> None:
        async for raw in ws:
            if isinstance(raw, bytes):
                continue
            try:
                answer = gcs_text.validate_json(raw)
            except ValueError:
                log.warning("uplink: unexpected message from the GCS: %.80s", raw)
                continue
            if isinstance(answer, FrameAck):
                self.estimator.acked(answer.frame_id, time.monotonic())
                if self._wake is not None:
                    self._wake.set()
                continue
            if isinstance(answer, KeyframeRequest):
                self._keyframe_requested(time.monotonic())
                continue
            self._answered(answer, in_flight)

    def _keyframe_requested(self, now: float) -> None:
        self.counters.keyframes_requested += 1
        if now - self._key_granted_at < KEYFRAME_ON_REQUEST_EVERY_S:
            return
        self._key_granted_at = now
        self.counters.keyframes_granted += 1
        self.encoder.restart()

    def _answered(self, answer: Ack | Reject, in_flight: dict[str, float]) -> None:
        if isinstance(answer, Reject):
            # Never storable: set aside (kept on disk), so the rest of the spool flows.
            self.spool.dead_letter(answer.sighting_ids, answer.reason)
        else:
            self.spool.remove(answer.sighting_ids)
        with self._lock:
            for sid in answer.sighting_ids:
                in_flight.pop(sid, None)
                sent = self._updates_sent.get(sid)
                # Only the update that was sent is done; a newer one still has to go.
                if sent is not None and self._updates.get(sid) is sent[0]:
                    del self._updates[sid]
                    del self._updates_sent[sid]

    async def _send_loop(self, ws: Any, in_flight: dict[str, float], reader: asyncio.Task[None]) -> None:
        assert self._wake is not None
        next_frame = 0.0
        while not self._stop.is_set():
            if reader.done():
                reader.result()  # raises the connection's error
                return
            self._wake.clear()  # before the work: what arrives meanwhile wakes the next round
            now = time.monotonic()
            sent = 0
            for sid in self.spool.pending():
                if sent >= SIGHTINGS_PER_ROUND:
                    break
                if sid in in_flight and now - in_flight[sid] < RESEND_AFTER_S:
                    continue
                loaded = self.spool.load(sid)
                if loaded is None:
                    continue
                sighting, snapshot = loaded
                messages: list[str | bytes] = [sighting.model_dump_json()]
                if snapshot is not None:
                    messages.append(pack_binary(SightingSnapshot(sighting_id=sid), snapshot))
                whole = self.spool.load_frame(sid) if sighting.has_frame else None
                if whole is not None:
                    messages.append(pack_binary(SightingSnapshot(sighting_id=sid, kind="frame"), whole))
                for message in messages:
                    await ws.send(message)
                self._occupy(sum(len(m) for m in messages), now)
                in_flight[sid] = now
                self.counters.sightings_sent += 1
                sent += 1
            await self._send_updates(ws, now)
            await self._send_coverage(ws)
            if now >= next_frame:
                next_frame = await self._pace_frame(ws, now, next_frame)
            # Due and not sent: waiting for an ack or a frame, and either wakes the loop.
            until_due = next_frame - time.monotonic()
            timeout = 0.02 if sent == SIGHTINGS_PER_ROUND else (min(0.1, until_due) if until_due > 0 else 0.1)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._wake.wait(), timeout)

    async def _send_updates(self, ws: Any, now: float) -> None:
        pending = set(self.spool.pending())
        with self._lock:
            due = [
                u
                for sid, u in self._updates.items()
                if sid not in pending  # the sighting itself first: the GCS must know it
                and not (
                    sid in self._updates_sent
                    and self._updates_sent[sid][0] is u
                    and now - self._updates_sent[sid][1] < RESEND_AFTER_S
                )
            ]
            for u in due:
                self._updates_sent[u.sighting_id] = (u, now)
        for u in due:
            await ws.send(u.model_dump_json())
            self.counters.updates_sent += 1

    async def _send_coverage(self, ws: Any) -> None:
        with self._lock:
            batch = [
                self._footprints.popleft() for _ in range(min(FOOTPRINTS_PER_MESSAGE, len(self._footprints)))
            ]
        if not batch:
            return
        try:
            await ws.send(
                Coverage(drone_id=self.drone_id, home=self.home, footprints=batch).model_dump_json()
            )
        except BaseException:
            with self._lock:  # not sent: back to the front, in order
                self._footprints.extendleft(reversed(batch))
            raise
        self.counters.footprints_sent += len(batch)

    def _take_frame(self) -> Captured | None:
        with self._lock:
            if not self._frames:
                return None
            frame = self._frames.pop()
            self.counters.frames_dropped += len(self._frames)  # older than the newest: stale
            self._frames.clear()
        return frame

    def _occupy(self, size_bytes: int, now: float) -> None:
        """``size_bytes`` other than video went into the link: no frame is sent until they have
        passed at the measured rate, so that none waits behind them (a sighting's whole frame
        takes half a second of a 100 kB/s link) and no ping measures their queue as distance.
        Never more than ``OCCUPIED_MAX_S`` ahead: held frames bring no acks, so a rate estimate
        too low (or sightings faster than it carries them) would otherwise stop the video."""
        rate = self.estimator.rate_bps
        if rate:
            busy = max(self._busy_until, now) + size_bytes / rate
            self._busy_until = min(busy, now + OCCUPIED_MAX_S)

    async def _pace_frame(self, ws: Any, now: float, next_frame: float) -> float:
        """Send the newest frame if the delay budget has room; returns when the next may go."""
        if now < self._busy_until:
            return max(next_frame, self._busy_until)
        est = self.estimator
        est.expire(now)
        if est.in_flight_bytes == 0 and now - self._probed_at > PROBE_EVERY_S:
            await self._probe(ws, now)
        key_sizes = self.key_sizes.sizes() if self.key_sizes is not None else None
        key_due = self.encoder.key_due(self.clock())
        decision = decide(est, self.sizes.sizes(), self.frame_hz, START_LEVEL, key_sizes, key_due)
        self.counters.rate_kbps = round((est.rate_bps or 0.0) / 1000, 1)
        if not decision.send:
            return next_frame  # woken again by the next ack
        frame = self._take_frame()
        if frame is None:
            return next_frame
        # Before the first ack the start level is a guess, not a level to hold.
        level = self.hold(decision.level, now) if est.rate_bps is not None else decision.level
        self.counters.quality_level = level
        size, keyframe = await self._send_frame(ws, frame, level)
        model = self.key_sizes if keyframe and self.key_sizes is not None else self.sizes
        model.observe(level, size)
        gap = max(self.frame_interval_s, decision.next_after_s)
        # From the previous due time, not from now: a camera at the frame rate is not made to wait
        # a little longer each frame (half a frame of credit, no more).
        return max(next_frame, now - gap / 2) + gap

    async def _probe(self, ws: Any, now: float) -> None:
        self._probed_at = now
        pong = await ws.ping()

        async def measure() -> None:
            with contextlib.suppress(Exception):  # the connection closed first: no sample
                latency_s = await asyncio.wait_for(pong, PING_S[1])
                self.estimator.probed(float(latency_s), time.monotonic())

        task = asyncio.create_task(measure())
        self._probes.add(task)
        task.add_done_callback(self._probes.discard)

    async def _send_frame(self, ws: Any, frame: Captured, level: int) -> tuple[int, bool]:
        """Encode at ``level`` and send; returns the bytes sent and whether it was a keyframe."""
        image = frame.image
        keyframe = True
        if image is None and frame.jpeg is not None:
            w = frame.size[0]
            if self.encoder.codec == "jpeg" and level == 0 and w <= self.max_width:
                # The camera's own JPEG is good enough for this link.
                data_out, width, height = frame.jpeg, frame.size[0], frame.size[1]
            else:
                image = await asyncio.to_thread(decode_jpeg, frame.jpeg)
        if image is not None:
            w = image.shape[1]
            if isinstance(self.encoder, JpegLadder):
                self.encoder.quality = self.jpeg_quality
            encoded = await asyncio.to_thread(self._encode, image, level, frame.capture_time)
            data_out, width, height, keyframe = encoded.data, encoded.width, encoded.height, encoded.keyframe
        sx = width / w
        meta = FrameMeta(
            drone_id=self.drone_id,
            frame_id=frame.frame_id,
            capture_time=frame.capture_time,
            width=width,
            height=height,
            pose=frame.pose,
            detections=[
                d.model_copy(update={"x1": d.x1 * sx, "y1": d.y1 * sx, "x2": d.x2 * sx, "y2": d.y2 * sx})
                for d in frame.detections
            ],
            frames_dropped=self.counters.frames_dropped,
            codec=self.encoder.codec,
            keyframe=keyframe,
            previous_frame_id=None if keyframe else self._previous_frame_id,
        )
        data = pack_binary(meta, data_out)
        # In flight from the moment it enters the socket: the ack may come before send() returns.
        self.estimator.sent(frame.frame_id, len(data), time.monotonic())
        await ws.send(data)
        self._previous_frame_id = frame.frame_id
        self.counters.frames_sent += 1
        self.counters.bytes_sent += len(data)
        return len(data), keyframe

    def _encode(self, image: Image, level: int, capture_time: float) -> Encoded:
        w = image.shape[1]
        if w > self.max_width:  # the widest picture streamed: the ladder scales from there
            image = resize(image, self.max_width / w)
        return self.encoder.encode(image, level, capture_time)


def rss_mb(pid: int | None = None) -> float:
    """Resident memory of a process (this one by default), from /proc."""
    try:
        with open(f"/proc/{pid or os.getpid()}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")
