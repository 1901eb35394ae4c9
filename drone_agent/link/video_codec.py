"""Streamed video encoders: one ladder of pictures, best first, that pacing picks a level from.

- :class:`JpegLadder`: every frame on its own (the fallback, and what snapshots use): a level is a
  scale and a JPEG quality; any frame may be dropped.
- :class:`H264Ladder` (PyAV's libx264): consecutive aerial frames are nearly the same, so a
  delta frame costs a fraction of a JPEG. A level is a scale and a constant rate factor; a new
  level starts a new stream at a keyframe, and a keyframe also comes every ``keyframe_every_s`` and
  on request (a new connection), so a viewer or a recording can start there. Once encoded, a frame
  must be sent: the ones after it depend on it (pacing decides before encoding).

The output is an H.264 access unit in Annex B byte stream format with the parameter sets repeated
before each keyframe, which WebCodecs' ``VideoDecoder`` and an MP4 muxer take as they are.
"""

from __future__ import annotations

import fractions
import math
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np
import numpy.typing as npt

from drone_agent.jpeg import area_resize, encode_jpeg

Image = npt.NDArray[np.uint8]
Codec = Literal["jpeg", "h264"]


@dataclass(frozen=True, slots=True)
class Encoded:
    data: bytes
    width: int
    height: int
    keyframe: bool


class VideoEncoder(Protocol):
    codec: Codec
    # Each level's expected size relative to the best's (before any was measured on this camera).
    relative_sizes: list[float]

    def encode(self, image: Image, level: int, capture_time: float) -> Encoded: ...

    def restart(self) -> None:
        """The next frame is a keyframe (a new connection: nobody holds the frames before)."""

    def key_due(self, capture_time: float) -> bool:
        """Whether a frame captured then would be a keyframe (at the current level)."""


def resize(image: Image, scale: float, even: bool = False) -> Image:
    """``image`` shrunk by ``scale`` (at least 2x2; ``even``: both sides even, as H.264 needs)."""
    h, w = image.shape[:2]
    size = (max(2, int(w * scale)), max(2, int(h * scale)))
    if even:
        size = (size[0] // 2 * 2, size[1] // 2 * 2)
    return area_resize(image, (min(size[0], w), min(size[1], h)))


# (scale, Δ quality from the best): the JPEG pictures, best first.
JPEG_LADDER = (
    (1.0, 0), (1.0, -20), (0.75, -25), (0.5, -30), (0.5, -45), (0.25, -45), (0.25, -60),
)  # fmt: skip
# (scale, constant rate factor): the H.264 pictures, best first.
H264_LADDER = ((1.0, 23), (1.0, 28), (0.75, 28), (0.5, 28), (0.5, 33), (0.25, 30), (0.25, 36))


def jpeg_relative_size(scale: float, dq: int) -> float:
    """A JPEG's size relative to the best level's: pixels, times about 2 % less per quality step
    lost (libjpeg, qualities 20–80, measured on the synthetic camera and on aerial photos: q60
    keeps 62–69 %, q35 42–50 %)."""
    return scale**2 * math.exp(0.02 * dq)


def h264_relative_size(scale: float, crf: int, best_crf: int) -> float:
    """Pixels, times half the bits for every 6 steps of constant rate factor (x264's scale)."""
    return float(scale**2 * 2.0 ** ((best_crf - crf) / 6))


class JpegLadder:
    codec: Codec = "jpeg"

    def __init__(self, quality: int = 80) -> None:
        self.quality = quality
        self.relative_sizes = [jpeg_relative_size(s, dq) for s, dq in JPEG_LADDER]

    def encode(self, image: Image, level: int, capture_time: float) -> Encoded:
        scale, dq = JPEG_LADDER[level]
        data, w, h = encode_jpeg(image, max(10, self.quality + dq), scale)
        return Encoded(data, w, h, keyframe=True)

    def restart(self) -> None:
        pass

    def key_due(self, capture_time: float) -> bool:
        return True


def h264_available() -> bool:
    try:
        import av
    except ImportError:
        return False
    return "libx264" in av.codecs_available


class H264Ladder:
    codec: Codec = "h264"

    def __init__(self, keyframe_every_s: float = 4.0) -> None:
        if not h264_available():
            raise RuntimeError("H.264 video needs PyAV with libx264 (pip install av)")
        self.keyframe_every_s = keyframe_every_s
        self.relative_sizes = [h264_relative_size(s, crf, H264_LADDER[0][1]) for s, crf in H264_LADDER]
        self._context: Any = None
        self._level = -1
        self._shape: tuple[int, int] = (0, 0)
        self._last_key_s = float("-inf")
        self._first_pts_s: float | None = None

    def restart(self) -> None:
        self._last_key_s = float("-inf")

    def key_due(self, capture_time: float) -> bool:
        return self._context is None or capture_time - self._last_key_s >= self.keyframe_every_s

    def encode(self, image: Image, level: int, capture_time: float) -> Encoded:
        import av

        picture = resize(image, H264_LADDER[level][0], even=True)
        h, w = picture.shape[:2]
        if self._context is None or level != self._level or (w, h) != self._shape:
            self._open(level, w, h)
        if self._first_pts_s is None:
            self._first_pts_s = capture_time
        frame = av.VideoFrame.from_ndarray(picture, format="bgr24")
        frame.pts = max(0, round((capture_time - self._first_pts_s) * 1000))
        key = self.key_due(capture_time)
        if key:
            frame.pict_type = av.video.frame.PictureType.I
            self._last_key_s = capture_time
        data = b"".join(bytes(p) for p in self._context.encode(frame))
        return Encoded(data, w, h, keyframe=key)

    def _open(self, level: int, width: int, height: int) -> None:
        import av

        ctx = av.CodecContext.create("libx264", "w")
        ctx.width, ctx.height, ctx.pix_fmt = width, height, "yuv420p"
        ctx.time_base = fractions.Fraction(1, 1000)
        ctx.options = {
            "preset": "ultrafast",
            "tune": "zerolatency",  # no lookahead, no B-frames: each frame out as it goes in
            "profile": "baseline",  # what every browser's decoder takes
            "crf": str(H264_LADDER[level][1]),
            # Keyframes only when asked (above); parameter sets before each, so any keyframe starts a stream.
            "x264-params": "keyint=100000:min-keyint=100000:scenecut=0:repeat-headers=1",
        }
        ctx.open()
        self._context, self._level, self._shape = ctx, level, (width, height)
        self._last_key_s = float("-inf")  # a new stream starts with a keyframe
        self._first_pts_s = None


def make_encoder(codec: Codec, jpeg_quality: int = 80) -> VideoEncoder:
    return H264Ladder() if codec == "h264" else JpegLadder(jpeg_quality)
