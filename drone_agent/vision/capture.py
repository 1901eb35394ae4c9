"""Frame sources: a camera (V4L2/USB, picamera2 on the Pi), a video file, RTSP, a folder of images,
or a renderer such as the simulator's camera.

A *live* source produces frames at its own rate whether or not anyone is ready for them (the
pipeline reads it continuously and drops what detection cannot take). A *pull* source (a file, a
folder, an unpaced renderer) has no clock of its own: the pipeline reads its next frame when the
detector has taken the last one, so nothing is decoded only to be thrown away.

Sources are small picklable objects: the pipeline builds them in its own process by calling ``open``.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drone_agent.errors import StartupError
from drone_agent.vision.detectors.base import Frame

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp"}


class FrameSource(ABC):
    live: bool = True

    def open(self) -> None:  # noqa: B027 - most sources open lazily
        """Acquire the device or file; raise StartupError with one clear line if it cannot be had."""

    @abstractmethod
    def read(self) -> Frame | None:
        """The next frame (BGR uint8), or None at the end of a finite source."""

    def close(self) -> None:  # noqa: B027
        """Release the device."""


@dataclass
class VideoCaptureSource(FrameSource):
    """``cv2.VideoCapture``: a device index (V4L2/USB), a video file or an RTSP/HTTP URL."""

    target: int | str
    width: int | None = None
    height: int | None = None
    loop: bool = False
    """For files: start again at the end (benchmarks, demos)."""
    realtime: bool = False
    """For files: deliver frames at the file's frame rate, as a camera would."""
    _cap: object = field(default=None, init=False, repr=False)
    _t_next: float = field(default=0.0, init=False, repr=False)
    _period: float = field(default=0.0, init=False, repr=False)

    def __post_init__(self) -> None:
        t = self.target
        self.is_file = isinstance(t, str) and "://" not in t and not t.isdigit()
        self.live = not self.is_file or self.realtime

    def open(self) -> None:
        import cv2

        target: int | str = (
            int(self.target) if isinstance(self.target, str) and self.target.isdigit() else self.target
        )
        if self.is_file and not Path(str(target)).is_file():
            raise StartupError(f"video file not found: {target}")
        cap = cv2.VideoCapture(target)
        if not cap.isOpened():
            raise StartupError(f"cannot open video source {target!r}")
        if self.width and self.height:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
        if not self.is_file:
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # a camera's own queue would make frames stale
        fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
        self._period = 1.0 / fps
        self._t_next = time.monotonic()
        self._cap = cap

    def read(self) -> Frame | None:
        import cv2

        cap = self._cap
        assert isinstance(cap, cv2.VideoCapture), "open() first"
        if self.is_file and self.realtime:
            delay = self._t_next - time.monotonic()
            if delay > 0:
                time.sleep(delay)  # pacing a file like a camera, not synchronisation
            self._t_next = max(self._t_next + self._period, time.monotonic() - self._period)
        ok, frame = cap.read()
        if not ok and self.is_file and self.loop:
            cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, frame = cap.read()
        return np.asarray(frame, dtype=np.uint8) if ok else None

    def close(self) -> None:
        import cv2

        if isinstance(self._cap, cv2.VideoCapture):
            self._cap.release()
        self._cap = None


@dataclass
class ImageFolderSource(FrameSource):
    """Every image in a folder, in name order."""

    folder: str
    loop: bool = False
    live: bool = False
    _files: list[Path] = field(default_factory=list, init=False, repr=False)
    _i: int = field(default=0, init=False, repr=False)

    def open(self) -> None:
        p = Path(self.folder)
        if not p.is_dir():
            raise StartupError(f"image folder not found: {p}")
        self._files = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
        if not self._files:
            raise StartupError(f"no images in {p}")

    def read(self) -> Frame | None:
        import cv2

        if self._i >= len(self._files):
            if not self.loop:
                return None
            self._i = 0
        f = self._files[self._i]
        self._i += 1
        img = cv2.imread(str(f))
        if img is None:
            raise StartupError(f"cannot read image {f}")
        return np.asarray(img, dtype=np.uint8)


@dataclass
class Picamera2Source(FrameSource):
    """The Raspberry Pi camera; picamera2 is imported only here, on the Pi."""

    width: int = 640
    height: int = 480
    _cam: object = field(default=None, init=False, repr=False)

    def open(self) -> None:
        try:
            from picamera2 import Picamera2  # type: ignore[import-not-found]
        except ImportError as e:
            raise StartupError("picamera2 is not installed (it comes with Raspberry Pi OS)") from e
        cam = Picamera2()
        cam.configure(
            cam.create_video_configuration(main={"size": (self.width, self.height), "format": "BGR888"})
        )
        cam.start()
        self._cam = cam

    def read(self) -> Frame | None:
        return np.asarray(self._cam.capture_array(), dtype=np.uint8)  # type: ignore[attr-defined]

    def close(self) -> None:
        if self._cam is not None:
            self._cam.stop()  # type: ignore[attr-defined]
            self._cam = None


Renderer = Callable[[int], Frame]
"""Frame number → image; e.g. the simulator rendering the ground from the drone's pose."""


@dataclass
class RenderSource(FrameSource):
    """Frames from a renderer (the simulator's camera). With ``fps`` it is paced like a camera."""

    renderer: Renderer
    fps: float | None = 30.0
    frames: int | None = None
    """Stop after this many frames (None: forever)."""
    free_running: bool = False
    """Without ``fps``: render as fast as possible without waiting for the detector (a stress test)."""
    _i: int = field(default=0, init=False, repr=False)
    _t_next: float = field(default=0.0, init=False, repr=False)

    def __post_init__(self) -> None:
        self.live = self.fps is not None or self.free_running

    def open(self) -> None:
        self._t_next = time.monotonic()

    def read(self) -> Frame | None:
        if self.frames is not None and self._i >= self.frames:
            return None
        if self.fps:
            delay = self._t_next - time.monotonic()
            if delay > 0:
                time.sleep(delay)  # the simulated camera's frame clock
            self._t_next = max(self._t_next + 1.0 / self.fps, time.monotonic())
        frame = self.renderer(self._i)
        self._i += 1
        return frame


@dataclass(frozen=True)
class SyntheticScene:
    """A demo renderer: scikit-image's astronaut and camera-man walking across textured ground."""

    width: int = 640
    height: int = 480
    person_height: int = 240
    seed: int = 0

    def __call__(self, i: int) -> Frame:
        import cv2

        ground, people = _scene_assets(self.width, self.height, self.person_height, self.seed)
        frame = ground.copy()
        for k, person in enumerate(people):
            ph, pw = person.shape[:2]
            span = max(self.width - pw, 1)
            x = int((i * (3 + 2 * k) + k * span // 2) % span)
            y = int((self.height - ph) * (0.2 + 0.5 * k))
            frame[y : y + ph, x : x + pw] = person
        cv2.putText(frame, f"sim {i}", (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1)
        return frame


_ASSETS: dict[tuple[int, int, int, int], tuple[Frame, list[Frame]]] = {}


def _scene_assets(width: int, height: int, person_h: int, seed: int) -> tuple[Frame, list[Frame]]:
    key = (width, height, person_h, seed)
    if key not in _ASSETS:
        import cv2
        import skimage.data

        rng = np.random.default_rng(seed)
        noise = rng.normal(0, 1, (height // 8 + 1, width // 8 + 1, 3))
        ground = cv2.resize(noise, (width, height), interpolation=cv2.INTER_CUBIC)
        ground = np.clip(np.array([60, 110, 70]) + 25 * ground, 0, 255).astype(np.uint8)
        people = []
        for name in ("astronaut", "camera"):
            img = getattr(skimage.data, name)()
            img = (
                cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
                if img.ndim == 2
                else cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
            )
            scale = person_h / img.shape[0]
            people.append(np.asarray(cv2.resize(img, None, fx=scale, fy=scale), dtype=np.uint8))
        _ASSETS[key] = (np.ascontiguousarray(ground), people)
    return _ASSETS[key]


def open_source(spec: str, width: int | None = None, height: int | None = None) -> FrameSource:
    """A source from a command-line string: ``0`` (camera), ``picamera``, ``synthetic``, a video
    file, an image folder, or an ``rtsp://`` URL."""
    if spec == "picamera":
        return Picamera2Source(width or 640, height or 480)
    if spec == "synthetic":
        return RenderSource(SyntheticScene(width or 640, height or 480), fps=30.0)
    if spec.isdigit() or "://" in spec:
        return VideoCaptureSource(spec, width, height)
    if Path(spec).is_dir():
        return ImageFolderSource(spec, loop=True)
    return VideoCaptureSource(spec, width, height, loop=True, realtime=True)
