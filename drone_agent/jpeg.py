"""JPEG in and out, and pictures made smaller, without OpenCV.

The agent's process handles pictures only to send them: it decodes the camera's JPEG, shrinks it
for a slow link, encodes it again, and cuts sightings out of it. OpenCV would cost it about 40 MB
of its memory for that (the vision process, which draws and detects, has it anyway), so these
use libjpeg-turbo through simplejpeg and an area filter in numpy.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

Image = npt.NDArray[np.uint8]
"""H x W x 3, BGR, as the camera gives it."""


def encode_jpeg(image: Image, quality: int = 80, scale: float = 1.0) -> tuple[bytes, int, int]:
    """``image`` as JPEG (4:2:0, as cameras write it), shrunk by ``scale`` first; with the encoded
    width and height in pixels."""
    import simplejpeg

    out = image
    if scale != 1.0:
        h, w = image.shape[:2]
        out = area_resize(image, (max(1, int(w * scale)), max(1, int(h * scale))))
    data = simplejpeg.encode_jpeg(
        np.ascontiguousarray(out), quality=int(quality), colorspace="BGR", colorsubsampling="420"
    )
    return bytes(data), int(out.shape[1]), int(out.shape[0])


def decode_jpeg(jpeg: bytes) -> Image:
    """A JPEG as a BGR picture; ValueError if it is not one."""
    import simplejpeg

    try:
        return np.asarray(simplejpeg.decode_jpeg(jpeg, colorspace="BGR"), np.uint8)
    except (ValueError, TypeError) as e:
        raise ValueError(f"JPEG decoding failed: {e}") from e


def area_resize(image: Image, size_wh: tuple[int, int]) -> Image:
    """``image`` shrunk to ``size_wh`` (width, height), each output pixel the mean of the input
    area it covers (OpenCV's INTER_AREA). Only shrinks: the link never sends more than it has."""
    w, h = size_wh
    if (h, w) == image.shape[:2]:
        return image
    if not (0 < h <= image.shape[0] and 0 < w <= image.shape[1]):
        raise ValueError(f"area_resize shrinks only: {image.shape[1]}x{image.shape[0]} to {w}x{h}")
    out = _area_axis(_area_axis(image.astype(np.float32), h, 0), w, 1)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def area_weights(n_in: int, n_out: int) -> npt.NDArray[np.float32]:
    """n_out x n_in: how much of each input pixel each output pixel averages (rows sum to 1)."""
    lo = np.arange(n_out)[:, None] * (n_in / n_out)
    j = np.arange(n_in)[None, :]
    overlap = np.clip(np.minimum(lo + n_in / n_out, j + 1) - np.maximum(lo, j), 0.0, None)
    weights: npt.NDArray[np.float32] = (overlap * (n_out / n_in)).astype(np.float32)
    return weights


MAX_PERIOD = 64
"""Scales whose ratio has a denominator up to this (every ladder level: 3/4, 1/2, 1/4) repeat one
small weight pattern along the axis; others add up each output pixel's few input pixels."""


def _area_axis(a: npt.NDArray[np.float32], n_out: int, axis: int) -> npt.NDArray[np.float32]:
    """Area resampling along one axis. The weights repeat every q input pixels (p output pixels)
    for a scale p/q, so the axis is cut into groups of q and each multiplied by a p x q matrix."""
    n_in = a.shape[axis]
    g = math.gcd(n_in, n_out)
    p, q = n_out // g, n_in // g
    x = np.moveaxis(a, axis, 0)
    rest = x.shape[1:]
    if q <= MAX_PERIOD:
        out = area_weights(q, p) @ x.reshape(g, q, -1)
    else:
        flat = x.reshape(n_in, -1)
        weights = area_weights(n_in, n_out)
        taps = math.ceil(n_in / n_out) + 1  # input pixels an output pixel can overlap
        first = np.minimum(np.floor(np.arange(n_out) * (n_in / n_out)).astype(np.intp), n_in - taps)
        first = np.maximum(first, 0)
        out = np.zeros((n_out, flat.shape[1]), np.float32)
        for t in range(min(taps, n_in)):
            j = first + t
            out += weights[np.arange(n_out), j][:, None] * flat[j]
    resampled: npt.NDArray[np.float32] = np.moveaxis(out.reshape(n_out, *rest), 0, axis)
    return resampled
