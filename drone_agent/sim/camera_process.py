"""The simulator's camera as a device of its own: a process that renders, a shared frame it reads.

On the drone the camera is hardware: its frames arrive in a driver's buffer and the vision
process only reads them. The simulated camera used to render inside the vision process, so its
world (the default mission's field at 2.5 cm a pixel: 75 MB resident, and 218 MB more while it
is built) counted as the detector's memory and its rendering took the detector's CPU. Here it
runs beside the agent's processes, as ``sl-simcam``, and hands each frame over through shared
memory:

- the agent's process starts it (:meth:`ProcessRenderSource.start`, before the vision process)
  and stops it; it exits by itself when the agent is gone, even while blocked on the frame event
  that a killed vision process left locked (:func:`~drone_agent.procutil.watch_parent`);
- the vision process reads the newest frame (:meth:`ProcessRenderSource.read`), waiting for the
  next one like a camera; a frame is copied out under a sequence number, so a frame being
  written is never read half old, half new.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import os
import signal
import time
from dataclasses import dataclass, field
from multiprocessing import shared_memory
from typing import Any

import numpy as np
import numpy.typing as npt

from drone_agent.process_roles import name_process, nice_below_flight
from drone_agent.procutil import join_or_terminate, watch_parent
from drone_agent.vision.capture import CameraError, FrameSource, Renderer
from drone_agent.vision.detectors.base import Frame

log = logging.getLogger(__name__)

HEADER = 4
"""int64 words before the pixels: sequence (odd while a frame is written), height, width, ended."""
READ_WAIT_S = 0.5
"""A read re-checks whether the camera still runs this often while it waits for a frame."""
FIRST_FRAME_S = 60.0
"""The first frame: the world is built on it (a few seconds for a large field)."""
STALL_S = 10.0
"""A camera that sends nothing for this long has failed: the stream ends, as a camera's would."""


def _header(shm: shared_memory.SharedMemory) -> npt.NDArray[np.int64]:
    return np.ndarray((HEADER,), np.int64, shm.buf, 0)


def _pixels(shm: shared_memory.SharedMemory, size: int) -> npt.NDArray[np.uint8]:
    return np.ndarray((size,), np.uint8, shm.buf, HEADER * 8)


def _camera_main(
    renderer: Renderer,
    fps: float,
    shm_name: str,
    size: int,
    new_frame: Any,
    stop: Any,
    owner_pid: int,
    log_level: int,
) -> None:
    """Render at ``fps`` into the shared frame until ``stop``, or until the agent is gone."""
    from searchlight.logs import log_to_stderr

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the agent stops this process in its own order
    name_process("sl-simcam")
    nice_below_flight()
    log_to_stderr(log_level)
    watch_parent(owner_pid, "simulated camera")
    shm = shared_memory.SharedMemory(name=shm_name)
    head, pixels = _header(shm), _pixels(shm, size)
    period = 1.0 / fps
    t_next = time.monotonic()
    i = 0
    try:
        while not stop.is_set():
            frame = np.ascontiguousarray(renderer(i))
            n = frame.size
            if n > size:
                log.error("simulated camera: a %s frame does not fit its %d-byte buffer", frame.shape, size)
                break
            head[0] += 1  # odd: being written
            head[1], head[2] = frame.shape[:2]
            pixels[:n] = frame.reshape(-1)
            head[0] += 1
            new_frame.set()
            i += 1
            t_next = max(t_next + period, time.monotonic())
            stop.wait(max(0.0, t_next - time.monotonic()))
    except Exception:
        log.exception("simulated camera failed; its stream ends")
    finally:
        head[3] = 1
        new_frame.set()
        del head, pixels
        shm.close()


@dataclass
class ProcessRenderSource(FrameSource):
    """A renderer run as its own camera process (see the module's docstring).

    ``start``/``stop`` belong to the process that owns the vision pipeline; ``open``, ``read`` and
    ``close`` to the vision process, which gets this object pickled.
    """

    renderer: Renderer
    width: int
    height: int
    fps: float = 30.0
    log_level: int = logging.INFO
    _shm_name: str | None = field(default=None, init=False)
    _new: Any = field(default=None, init=False, repr=False)
    _stop: Any = field(default=None, init=False, repr=False)
    _proc: Any = field(default=None, init=False, repr=False)
    _created: Any = field(default=None, init=False, repr=False)
    """The owner's handle on the shared frame (it removes it)."""
    _shm: Any = field(default=None, init=False, repr=False)
    """The reader's."""
    _seen: int = field(default=0, init=False, repr=False)

    def __post_init__(self) -> None:
        self.live = True
        self._size = self.width * self.height * 3

    def __getstate__(self) -> dict[str, Any]:
        # The vision process gets the shared frame's name and its event, not the process handle.
        state = self.__dict__.copy()
        state["_proc"] = state["_created"] = state["_shm"] = None
        return state

    # The owner's side.

    def start(self) -> None:
        if self._proc is not None:
            return
        ctx = mp.get_context("spawn")
        shm = shared_memory.SharedMemory(create=True, size=HEADER * 8 + self._size)
        _header(shm)[:] = 0
        self._created, self._shm_name = shm, shm.name
        self._new, self._stop = ctx.Event(), ctx.Event()
        self._proc = ctx.Process(
            target=_camera_main,
            name="searchlight-simcam",
            args=(
                self.renderer,
                self.fps,
                shm.name,
                self._size,
                self._new,
                self._stop,
                os.getpid(),
                self.log_level,
            ),
            daemon=True,
        )
        self._proc.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        if self._stop is not None:
            self._stop.set()
        if self._proc is not None:
            join_or_terminate(self._proc, timeout_s, "simulated camera")
            self._proc = None
        if self._created is not None:
            self._created.close()
            with contextlib.suppress(FileNotFoundError):
                self._created.unlink()
            self._created = None

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else int(self._proc.pid)

    # The reader's side.

    def open(self) -> None:
        if self._shm_name is None:
            raise CameraError("the simulated camera was not started (ProcessRenderSource.start)")
        try:
            self._shm = shared_memory.SharedMemory(name=self._shm_name)
        except FileNotFoundError as e:
            raise CameraError("the simulated camera is gone (its shared frame no longer exists)") from e

    def read(self) -> Frame | None:
        """The next frame the camera renders after the last one read; None once it has stopped."""
        assert self._shm is not None, "open() first"
        head, pixels = _header(self._shm), _pixels(self._shm, self._size)
        wait_s = FIRST_FRAME_S if self._seen == 0 else STALL_S
        deadline = time.monotonic() + wait_s
        while True:
            self._new.clear()
            seq = int(head[0])
            if seq % 2 == 0 and seq > self._seen:
                h, w = int(head[1]), int(head[2])
                frame = pixels[: h * w * 3].copy().reshape(h, w, 3)
                if int(head[0]) == seq:  # not overwritten while copied
                    self._seen = seq
                    return frame
                continue
            if head[3]:
                return None
            if time.monotonic() > deadline:
                log.error("simulated camera: no frame for %.0f s; ending the stream", wait_s)
                return None
            self._new.wait(READ_WAIT_S)

    def close(self) -> None:
        if self._shm is not None:
            self._shm.close()
            self._shm = None
