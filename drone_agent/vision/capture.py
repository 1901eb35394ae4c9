"""Frame sources: a camera (picamera2 on the Pi, V4L2), a video file, RTSP, a folder of images, or a
renderer such as the simulator's camera; :func:`camera_source` builds one from the ``camera`` setting.

A *live* source produces frames at its own rate whether or not anyone is ready for them (the
pipeline reads it continuously and drops what detection cannot take). A *pull* source (a file, a
folder, an unpaced renderer) has no clock of its own: the pipeline reads its next frame when the
detector has taken the last one, so nothing is decoded only to be thrown away.

Sources are small picklable objects: the pipeline builds them in its own process by calling ``open``.
"""

from __future__ import annotations

import logging
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from drone_agent.vision.detectors.base import Frame
from searchlight.errors import StartupError

log = logging.getLogger(__name__)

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

    # A source may own a producer that runs beside the vision process, as hardware would (the
    # simulator's camera): the process that owns the pipeline starts it before the vision process
    # and stops it after. The vision process only opens, reads and closes.

    def start(self) -> None:  # noqa: B027
        """Start the producer, in the pipeline owner's process."""

    def stop(self) -> None:  # noqa: B027
        """Stop the producer, in the pipeline owner's process."""


class CameraError(StartupError):
    """The camera or recording could not be opened: the message names the device or file."""


@dataclass
class VideoCaptureSource(FrameSource):
    """``cv2.VideoCapture`` on a video file or an RTSP/HTTP URL."""

    target: str
    width: int | None = None
    height: int | None = None
    loop: bool = False
    """For files: start again at the end (replays, benchmarks, demos)."""
    realtime: bool = False
    """For files: deliver frames at the file's frame rate, as a camera would."""
    _cap: object = field(default=None, init=False, repr=False)
    _t_next: float = field(default=0.0, init=False, repr=False)
    _period: float = field(default=0.0, init=False, repr=False)

    def __post_init__(self) -> None:
        self.is_file = "://" not in self.target
        self.live = not self.is_file or self.realtime

    def open(self) -> None:
        import cv2

        if self.is_file and not Path(self.target).is_file():
            raise CameraError(f"video file not found: {self.target}")
        cap = cv2.VideoCapture(self.target)
        if not cap.isOpened():
            raise CameraError(f"cannot open video source {self.target!r}")
        if self.width and self.height:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
        if not self.is_file:
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # a stream's own queue would make frames stale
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
class V4L2Source(FrameSource):
    """A V4L2 camera (USB, CSI through libcamera's V4L2 compatibility) through OpenCV."""

    device: str
    width: int | None = None
    height: int | None = None
    fps: float | None = None
    _cap: object = field(default=None, init=False, repr=False)
    _failed: int = field(default=0, init=False, repr=False)

    MAX_FAILED_READS: ClassVar[int] = 30
    """Consecutive failed reads (about a second) before the camera counts as gone."""

    def open(self) -> None:
        import cv2

        if not Path(self.device).exists():
            raise CameraError(f"camera {self.device} not found (is it plugged in? ls /dev/video*)")
        cap = cv2.VideoCapture(self.device, cv2.CAP_V4L2)
        if not cap.isOpened():
            raise CameraError(
                f"cannot open camera {self.device} (in use by another program, or not a capture device)"
            )
        if self.width and self.height:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
        if self.fps:
            cap.set(cv2.CAP_PROP_FPS, self.fps)
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # the driver's own queue would make frames stale
        self._cap = cap

    def read(self) -> Frame | None:
        cap: Any = self._cap
        assert cap is not None, "open() first"
        while self._failed < self.MAX_FAILED_READS:
            ok, frame = cap.read()
            if ok and frame is not None:
                self._failed = 0
                return np.asarray(frame, dtype=np.uint8)
            self._failed += 1
        log.error("camera %s: %d reads failed in a row; it is gone", self.device, self._failed)
        return None

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()  # type: ignore[attr-defined]
            self._cap = None


@dataclass
class ImageFolderSource(FrameSource):
    """Every image in a folder, in name order; with ``fps`` delivered at that rate, as a camera."""

    folder: str
    loop: bool = False
    fps: float | None = None
    _files: list[Path] = field(default_factory=list, init=False, repr=False)
    _i: int = field(default=0, init=False, repr=False)
    _t_next: float = field(default=0.0, init=False, repr=False)

    def __post_init__(self) -> None:
        self.live = self.fps is not None

    def open(self) -> None:
        p = Path(self.folder)
        if not p.is_dir():
            raise CameraError(f"image folder not found: {p}")
        self._files = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
        if not self._files:
            raise CameraError(f"no images in {p}")
        self._t_next = time.monotonic()

    def read(self) -> Frame | None:
        import cv2

        if self._i >= len(self._files):
            if not self.loop:
                return None
            self._i = 0
        if self.fps:
            delay = self._t_next - time.monotonic()
            if delay > 0:
                time.sleep(delay)  # pacing a recording like a camera, not synchronisation
            self._t_next = max(self._t_next + 1.0 / self.fps, time.monotonic())
        f = self._files[self._i]
        self._i += 1
        img = cv2.imread(str(f))
        if img is None:
            raise CameraError(f"cannot read image {f}")
        return np.asarray(img, dtype=np.uint8)


@dataclass
class Picamera2Source(FrameSource):
    """The Raspberry Pi camera through picamera2 (imported only here, on the Pi)."""

    width: int = 1280
    height: int = 720
    fps: float = 4.0
    _cam: Any = field(default=None, init=False, repr=False)

    def open(self) -> None:
        try:
            from picamera2 import Picamera2  # type: ignore[import-not-found]
        except ImportError as e:
            raise CameraError(
                "camera picamera2: the picamera2 package is not installed (apt install python3-picamera2)"
            ) from e
        if not Picamera2.global_camera_info():
            raise CameraError(
                "camera picamera2: no Raspberry Pi camera found (libcamera lists none; check the cable)"
            )
        try:
            cam = Picamera2(0)
            # picamera2's "RGB888" is stored B, G, R per pixel: OpenCV's BGR order, no conversion.
            cam.configure(
                cam.create_video_configuration(
                    main={"size": (self.width, self.height), "format": "RGB888"},
                    controls={"FrameRate": float(self.fps)},
                    buffer_count=2,  # a deeper queue would only make frames stale
                )
            )
            cam.start()
        except Exception as e:  # libcamera raises RuntimeError/IndexError for a busy or absent camera
            raise CameraError(f"camera picamera2: cannot start the Raspberry Pi camera ({e})") from e
        self._cam = cam

    def read(self) -> Frame | None:
        frame = self._cam.capture_array("main")
        return np.ascontiguousarray(np.asarray(frame, dtype=np.uint8)[..., :3])

    def close(self) -> None:
        if self._cam is not None:
            self._cam.stop()
            self._cam.close()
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

# Where each sample photograph lies inside its package (scikit-image's ``data``, matplotlib's
# ``mpl-data``): read with OpenCV, since ``skimage.data``'s loaders import scikit-image's I/O stack
# (scipy, PIL, imageio: about 450 modules) into the process that renders.
SAMPLE_PHOTOS: dict[str, tuple[str, str]] = {
    "astronaut": ("skimage", "data/astronaut.png"),
    "camera": ("skimage", "data/camera.png"),
    "grass": ("skimage", "data/grass.png"),
    "gravel": ("skimage", "data/gravel.png"),
    "grace_hopper": ("matplotlib", "mpl-data/sample_data/grace_hopper.jpg"),
}


def sample_photo(name: str, grey: bool = False) -> Frame:
    """One of :data:`SAMPLE_PHOTOS` as OpenCV holds it (BGR, or one channel with ``grey``), found
    beside its package without importing it; a FileNotFoundError naming the file when it is absent."""
    import importlib.util

    import cv2

    package, rel = SAMPLE_PHOTOS[name]
    spec = importlib.util.find_spec(package)
    roots = list(spec.submodule_search_locations or []) if spec is not None else []
    path = Path(roots[0]) / rel if roots else Path(package) / rel
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR)
    if img is None:
        raise FileNotFoundError(f"sample photograph {name!r} not found: {path}")
    return np.asarray(img, np.uint8)


def _scene_assets(width: int, height: int, person_h: int, seed: int) -> tuple[Frame, list[Frame]]:
    key = (width, height, person_h, seed)
    if key not in _ASSETS:
        import cv2

        rng = np.random.default_rng(seed)
        noise = rng.normal(0, 1, (height // 8 + 1, width // 8 + 1, 3))
        ground = cv2.resize(noise, (width, height), interpolation=cv2.INTER_CUBIC)
        ground = np.clip(np.array([60, 110, 70]) + 25 * ground, 0, 255).astype(np.uint8)
        people = []
        for name in ("astronaut", "camera"):
            img = sample_photo(name)
            scale = person_h / img.shape[0]
            people.append(np.asarray(cv2.resize(img, None, fx=scale, fy=scale), dtype=np.uint8))
        _ASSETS[key] = (np.ascontiguousarray(ground), people)
    return _ASSETS[key]


CAMERA_CHOICES = "picamera2, v4l2:/dev/video0, rtsp://HOST/PATH, a video file or a folder of images"


def camera_source(spec: str, width: int, height: int, fps: float) -> FrameSource:
    """The source the ``camera`` setting names (``sim`` is the simulator's, built by it).

    Recordings (a file, a folder) loop and are delivered at their own frame rate (a folder's at
    ``fps``), as a camera would, so that a pose log replayed beside them stays in step."""
    if spec == "picamera2":
        return Picamera2Source(width, height, fps)
    if spec.startswith("v4l2:"):
        return V4L2Source(spec.removeprefix("v4l2:"), width, height, fps)
    if spec.startswith(("rtsp://", "rtsps://", "http://", "https://")):
        return VideoCaptureSource(spec, width, height)
    path = Path(spec)
    if path.is_dir():
        return ImageFolderSource(spec, loop=True, fps=fps)
    if path.is_file():
        return VideoCaptureSource(spec, loop=True, realtime=True)
    raise CameraError(f"camera {spec!r}: no such file, folder or device; use {CAMERA_CHOICES}")
