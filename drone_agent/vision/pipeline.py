"""The vision process: capture → detect → annotate + JPEG, never blocking, latest frame wins.

    with VisionPipeline(RenderSource(SyntheticScene()), PipelineConfig(detector="ssdlite")) as vp:
        r = vp.wait_result(timeout_s=5)          # VisionResult: jpeg, detections, counters

Inside the vision process each stage is a thread (OpenCV and onnxruntime release the GIL), and
stages hand over through one-item slots: a producer overwrites what the consumer has not taken yet
and counts it as dropped, so a slow stage never makes a faster one wait and nothing ever queues.
The newest result is published to the agent process through shared memory, double-buffered under a
sequence lock: the writer never waits for the reader, and a reader never sees a half-written result.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import os
import queue
import resource
import signal
import threading
import time
from dataclasses import dataclass, field
from multiprocessing import shared_memory
from multiprocessing.synchronize import Event as EventType
from typing import Any, Generic, TypeVar

import numpy as np

from drone_agent.process_roles import name_process, nice_below_flight
from drone_agent.procutil import join_or_terminate, watch_parent
from drone_agent.vision.capture import FrameSource
from drone_agent.vision.detectors.base import Detection, Detector, Frame
from searchlight.errors import StartupError

log = logging.getLogger(__name__)
T = TypeVar("T")


@dataclass(frozen=True)
class PipelineConfig:
    detector: str = "ssdlite"
    detector_config: dict[str, Any] = field(default_factory=dict)
    tiles: tuple[int, int] | None = None
    """(tile, overlap) in pixels for tiled inference, or None for the whole frame only."""
    whole_frame: bool = True
    jpeg_quality: int = 80
    annotate: bool = True
    max_jpeg_bytes: int = 2 << 20
    max_detections: int = 256
    start_timeout_s: float = 60.0
    start_method: str = "spawn"
    """``spawn`` (safe with onnxruntime's threads) needs a picklable source; ``fork`` takes any."""
    log_level: int = logging.INFO
    """The vision process's log level (its lines go to the agent's stderr)."""
    nice: int = 0
    """Niceness added to the vision process: where the flight loop runs without real-time priority,
    the agent keeps the detector below it this way."""


class LatestSlot(Generic[T]):
    """A one-item hand-over between threads: ``put`` never waits; an untaken item is dropped and counted."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: T | None = None
        self.dropped = 0
        self.closed = False

    def put(self, item: T) -> None:
        with self._cond:
            if self._item is not None:
                self.dropped += 1
            self._item = item
            self._cond.notify_all()

    def take(self, timeout_s: float) -> T | None:
        with self._cond:
            self._cond.wait_for(lambda: self._item is not None or self.closed, timeout_s)
            item, self._item = self._item, None
            self._cond.notify_all()
            return item

    def wait_empty(self, timeout_s: float) -> bool:
        """For pull sources: wait until the consumer has taken the last item."""
        with self._cond:
            return self._cond.wait_for(lambda: self._item is None or self.closed, timeout_s)

    def close(self) -> None:
        with self._cond:
            self.closed = True
            self._cond.notify_all()


# Shared-memory layout. Global header (int64): latest buffer, publish count, finished flag.
# Each of the two buffers: int64 seq | float64 meta[META] | 32 bytes detector name |
# float64 detections[max_det x 5] | jpeg bytes.
META_FIELDS = (
    "frame_id",
    "capture_time",
    "width",
    "height",
    "jpeg_len",
    "n_det",
    "detect_ms",
    "captured",
    "dropped_capture",
    "detected",
    "dropped_encode",
    "published",
    "peak_rss_kb",
    "publish_time",
)
META = {n: i for i, n in enumerate(META_FIELDS)}
HEADER = 8 * 8
NAME_BYTES = 32


@dataclass(frozen=True, slots=True)
class Layout:
    max_det: int
    max_jpeg: int

    @property
    def buffer_bytes(self) -> int:
        return 8 + 8 * len(META_FIELDS) + NAME_BYTES + 8 * 5 * self.max_det + self.max_jpeg

    @property
    def total(self) -> int:
        return HEADER + 2 * self.buffer_bytes


@dataclass(frozen=True, slots=True)
class PipelineCounters:
    captured: int
    dropped_capture: int
    """Frames the camera delivered that detection never saw."""
    detected: int
    dropped_encode: int
    """Detected frames overwritten before the encoder took them."""
    published: int
    peak_rss_mb: float


@dataclass(frozen=True, slots=True)
class VisionResult:
    seq: int
    frame_id: int
    capture_time: float
    """time.time() when the frame was read."""
    width: int
    height: int
    jpeg: bytes
    detections: list[Detection]
    detector: str
    detect_ms: float
    counters: PipelineCounters


class SharedResult:
    """The double-buffered, seqlocked result block. The writer is the vision process."""

    def __init__(self, shm: shared_memory.SharedMemory, layout: Layout) -> None:
        self.shm = shm
        self.layout = layout
        self.header = np.ndarray((8,), np.int64, shm.buf, 0)
        self.bufs: list[tuple[Any, ...]] = []
        for b in range(2):
            off = HEADER + b * layout.buffer_bytes
            seq = np.ndarray((1,), np.int64, shm.buf, off)
            off += 8
            meta = np.ndarray((len(META_FIELDS),), np.float64, shm.buf, off)
            off += 8 * len(META_FIELDS)
            name = np.ndarray((NAME_BYTES,), np.uint8, shm.buf, off)
            off += NAME_BYTES
            dets = np.ndarray((layout.max_det, 5), np.float64, shm.buf, off)
            off += 8 * 5 * layout.max_det
            jpeg = np.ndarray((layout.max_jpeg,), np.uint8, shm.buf, off)
            self.bufs.append((seq, meta, name, dets, jpeg))

    def release(self) -> None:
        """Drop the views onto the block so that it can be closed."""
        self.header = np.zeros(8, np.int64)
        self.bufs = []

    def write(self, meta: dict[str, float], name: str, dets: list[Detection], jpeg: bytes) -> None:
        b = 1 - int(self.header[0])
        seq, m, nm, d, j = self.bufs[b]
        seq[0] += 1  # odd: being written
        n = min(len(dets), self.layout.max_det)
        jl = len(jpeg) if len(jpeg) <= self.layout.max_jpeg else 0  # an oversized frame is sent without image
        for k, v in meta.items():
            m[META[k]] = v
        m[META["n_det"]] = n
        m[META["jpeg_len"]] = jl
        raw = name.encode()[:NAME_BYTES]
        nm[:] = 0
        nm[: len(raw)] = np.frombuffer(raw, np.uint8)
        for i, det in enumerate(dets[:n]):
            d[i] = (det.x1, det.y1, det.x2, det.y2, det.score)
        j[:jl] = np.frombuffer(jpeg[:jl], np.uint8)
        seq[0] += 1  # even: complete
        self.header[0] = b
        self.header[1] += 1

    def read(self) -> VisionResult | None:
        for _ in range(20):
            count = int(self.header[1])
            if count == 0:
                return None
            b = int(self.header[0])
            seq, m, nm, d, j = self.bufs[b]
            s1 = int(seq[0])
            if s1 % 2:
                continue
            meta = m.copy()
            n = int(meta[META["n_det"]])
            dets = d[:n].copy()
            jpeg = j[: int(meta[META["jpeg_len"]])].tobytes()
            name = nm.tobytes().rstrip(b"\0").decode(errors="replace")
            if int(seq[0]) != s1:
                continue  # overwritten while copying: take the newer one
            return VisionResult(
                seq=count,
                frame_id=int(meta[META["frame_id"]]),
                capture_time=float(meta[META["capture_time"]]),
                width=int(meta[META["width"]]),
                height=int(meta[META["height"]]),
                jpeg=jpeg,
                detections=[
                    Detection(float(r[0]), float(r[1]), float(r[2]), float(r[3]), float(r[4]), detector=name)
                    for r in dets
                ],
                detector=name,
                detect_ms=float(meta[META["detect_ms"]]),
                counters=PipelineCounters(
                    captured=int(meta[META["captured"]]),
                    dropped_capture=int(meta[META["dropped_capture"]]),
                    detected=int(meta[META["detected"]]),
                    dropped_encode=int(meta[META["dropped_encode"]]),
                    published=int(meta[META["published"]]),
                    peak_rss_mb=float(meta[META["peak_rss_kb"]]) / 1024.0,
                ),
            )
        return None


def peak_rss_kb() -> float:
    """This process's peak resident memory. /proc's VmHWM is per address space; ru_maxrss is not
    reset by exec on Linux, so a spawned child would report its parent's peak."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1])
    except OSError:
        pass
    return float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


@dataclass
class _Captured:
    frame_id: int
    capture_time: float
    frame: Frame


@dataclass
class _Detected:
    cap: _Captured
    detections: list[Detection]
    detect_ms: float


def build_detector(cfg: PipelineConfig) -> Detector:
    """The detector ``cfg`` names, tiled when it says so; a StartupError when it cannot load."""
    from drone_agent.vision.detectors import create
    from drone_agent.vision.tiling import TiledDetector

    det = create(cfg.detector, **cfg.detector_config)
    if cfg.tiles is not None:
        det = TiledDetector(det, tile=cfg.tiles[0], overlap=cfg.tiles[1], whole_frame=cfg.whole_frame)
    return det


def _reconfigured(det: Detector, control: Any) -> Detector:
    """``det``, or the detector built from the newest settings waiting on ``control``. A setting that
    does not load keeps the running detector: a slip on the tuning screen must not blind the drone."""
    cfg: PipelineConfig | None = None
    with contextlib.suppress(queue.Empty):
        while True:
            cfg = control.get_nowait()
    if cfg is None:
        return det
    try:
        new = build_detector(cfg)
    except StartupError as e:
        log.error("vision: detector settings refused (%s); keeping the running ones", e)
        return det
    det.close()
    log.info("vision: detector now %s, settings %s, tiles %s", cfg.detector, cfg.detector_config, cfg.tiles)
    return new


def _map_large_buffers(threshold_bytes: int = 1 << 20) -> None:
    """Large buffers (a frame's float copy: 11 MB at 1280x720) straight from the kernel and back to it
    when freed. glibc otherwise raises its threshold to the largest buffer freed and serves the next
    from the heap, which keeps every frame's high-water mark resident. glibc only; elsewhere a no-op."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(name or "libc.so.6").mallopt(-3, threshold_bytes)  # -3: M_MMAP_THRESHOLD


def _vision_main(
    source: FrameSource,
    cfg: PipelineConfig,
    shm_name: str,
    layout: Layout,
    stop: EventType,
    new_result: EventType,
    status: Any,
    control: Any,
    agent_pid: int,
) -> None:
    """The vision process: three named stage threads, stopped by ``stop``, in reverse order.
    ``control`` brings new detector settings (a :class:`PipelineConfig`), taken between frames.

    It never outlives the agent (:func:`~drone_agent.procutil.watch_parent`). The agent's pid comes
    from the agent: read here with ``os.getppid()`` it would already be init's if the agent died meanwhile.
    """
    # Ctrl-C reaches the whole process group: the agent stops this process in its own order.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    name_process("sl-vision")
    if cfg.nice:
        nice_below_flight(cfg.nice)
    watch_parent(agent_pid, "vision", shm_name)
    _map_large_buffers()
    import cv2

    from searchlight.logs import log_to_stderr

    log_to_stderr(cfg.log_level)

    from drone_agent.jpeg import encode_jpeg
    from drone_agent.vision.annotate import annotate
    from drone_agent.vision.capture import CameraError

    # Decoding and encoding each stay on one core: OpenCV's own thread pool would otherwise spread
    # them over the core that inference is using. (OpenCV-based detectors set their own count.)
    cv2.setNumThreads(1)
    shm = shared_memory.SharedMemory(name=shm_name)
    out = SharedResult(shm, layout)
    try:
        det = build_detector(cfg)
        source.open()
    except StartupError as e:
        status.put(("camera" if isinstance(e, CameraError) else "error", str(e)))
        shm.close()
        return
    cap_slot: LatestSlot[_Captured] = LatestSlot()
    det_slot: LatestSlot[_Detected] = LatestSlot()
    counts = {"captured": 0, "detected": 0, "published": 0}
    ended = threading.Event()

    def capture() -> None:
        i = 0
        while not stop.is_set():
            if not source.live and not cap_slot.wait_empty(0.2):
                continue
            frame = source.read()
            if frame is None:
                break
            cap_slot.put(_Captured(i, time.time(), frame))
            counts["captured"] += 1
            i += 1
        ended.set()
        cap_slot.close()

    def detect() -> None:
        nonlocal det
        while not stop.is_set():
            det = _reconfigured(det, control)
            item = cap_slot.take(0.2)
            if item is None:
                if cap_slot.closed:
                    break
                continue
            t0 = time.perf_counter()
            dets = det.detect(item.frame)
            det_slot.put(_Detected(item, dets, (time.perf_counter() - t0) * 1000))
            counts["detected"] += 1
        det_slot.close()

    def encode() -> None:
        while not stop.is_set():
            item = det_slot.take(0.2)
            if item is None:
                if det_slot.closed:
                    break
                continue
            frame = item.cap.frame
            if cfg.annotate:
                frame = annotate(
                    frame, item.detections, f"#{item.cap.frame_id} {len(item.detections)} people"
                )
            jpeg = encode_jpeg(frame, cfg.jpeg_quality)[0]
            counts["published"] += 1
            h, w = frame.shape[:2]
            out.write(
                {
                    "frame_id": item.cap.frame_id,
                    "capture_time": item.cap.capture_time,
                    "width": w,
                    "height": h,
                    "detect_ms": item.detect_ms,
                    "captured": counts["captured"],
                    "dropped_capture": cap_slot.dropped,
                    "detected": counts["detected"],
                    "dropped_encode": det_slot.dropped,
                    "published": counts["published"],
                    "peak_rss_kb": peak_rss_kb(),
                    "publish_time": time.time(),
                },
                det.name,
                item.detections,
                jpeg,
            )
            new_result.set()

    threads = [
        threading.Thread(target=f, name=f"vision-{f.__name__}", daemon=True)
        for f in (capture, detect, encode)
    ]
    for t in threads:
        t.start()
    status.put(("ready", None))
    while not stop.wait(0.5):
        if not any(t.is_alive() for t in threads):
            break
    stop.set()
    for t in reversed(threads):
        t.join(timeout=5.0)
    out.header[2] = 1  # finished: nothing more will be published
    new_result.set()
    source.close()
    det.close()
    out.release()
    shm.close()


class VisionPipeline:
    """Owns the vision process and reads its newest result; every call returns within its timeout."""

    def __init__(self, source: FrameSource, config: PipelineConfig | None = None) -> None:
        self.source = source
        self.config = config or PipelineConfig()
        self.layout = Layout(self.config.max_detections, self.config.max_jpeg_bytes)
        self._ctx: Any = mp.get_context(self.config.start_method)
        self._shm: shared_memory.SharedMemory | None = None
        self._result: SharedResult | None = None
        self._proc: Any = None
        self._stop = self._ctx.Event()
        self._new = self._ctx.Event()
        self._control = self._ctx.Queue()
        # Settings the vision process never took (it stopped first) must not hold up the exit.
        self._control.cancel_join_thread()

    def start(self) -> None:
        self.source.start()
        self._shm = shared_memory.SharedMemory(create=True, size=self.layout.total)
        np.ndarray((8,), np.int64, self._shm.buf, 0)[:] = 0
        self._result = SharedResult(self._shm, self.layout)
        status = self._ctx.Queue()
        self._proc = self._ctx.Process(
            target=_vision_main,
            name="searchlight-vision",
            args=(
                self.source,
                self.config,
                self._shm.name,
                self.layout,
                self._stop,
                self._new,
                status,
                self._control,
                os.getpid(),
            ),
            daemon=True,
        )
        self._proc.start()
        try:
            kind, msg = status.get(timeout=self.config.start_timeout_s)
        except Exception as e:
            self.stop()
            raise StartupError(
                f"the vision process did not start within {self.config.start_timeout_s:.0f} s"
            ) from e
        if kind in ("error", "camera"):
            from drone_agent.vision.capture import CameraError

            self.stop()
            raise (CameraError if kind == "camera" else StartupError)(str(msg))

    def reconfigure(self, config: PipelineConfig) -> None:
        """New detector settings; the vision process builds the detector from them between two
        frames (frames keep flowing through the old one meanwhile). Never waits."""
        self.config = config
        self._control.put(config)

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else int(self._proc.pid)

    @property
    def finished(self) -> bool:
        """The source ended (or the process stopped): no newer result will come."""
        r = self._result
        return r is not None and bool(r.header[2])

    def latest(self) -> VisionResult | None:
        """The newest published result, without waiting."""
        return None if self._result is None else self._result.read()

    def wait_result(self, newer_than: int = 0, timeout_s: float = 1.0) -> VisionResult | None:
        """The newest result with ``seq > newer_than``, or None after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            self._new.clear()
            r = self.latest()
            if r is not None and r.seq > newer_than:
                return r
            remaining = deadline - time.monotonic()
            if remaining <= 0 or self.finished:
                return None
            self._new.wait(remaining)

    def stop(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        if self._proc is not None:
            join_or_terminate(self._proc, timeout_s, "vision process")
            self._proc = None
        if self._shm is not None:
            if self._result is not None:
                self._result.release()
            self._result = None
            self._shm.close()
            self._shm.unlink()
            self._shm = None
        self.source.stop()

    def __enter__(self) -> VisionPipeline:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
