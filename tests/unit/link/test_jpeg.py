"""The agent's JPEG and shrinking, without OpenCV: the same pictures OpenCV makes."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from drone_agent.jpeg import area_resize, decode_jpeg, encode_jpeg


def photo(h: int = 360, w: int = 640) -> np.ndarray:
    """Smooth structure plus noise, like a frame (pure noise would make every filter look alike)."""
    rng = np.random.default_rng(1)
    small = rng.uniform(0, 255, (h // 20, w // 20, 3)).astype(np.float32)
    base = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    return np.clip(base + rng.normal(0, 12, base.shape), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("size", [(480, 270), (320, 180), (160, 90), (383, 217), (427, 240), (7, 5), (1, 1)])
def test_area_resize_is_opencvs_inter_area(size: tuple[int, int]) -> None:
    img = photo()
    ours = area_resize(img, size)
    theirs = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    assert ours.shape == theirs.shape and ours.dtype == np.uint8
    assert np.abs(ours.astype(int) - theirs).max() <= 1  # rounding of exact halves


def test_area_resize_keeps_the_mean_and_refuses_to_enlarge() -> None:
    img = photo()
    assert area_resize(img, (640, 360)) is img
    assert abs(float(area_resize(img, (211, 97)).mean()) - float(img.mean())) < 0.5
    with pytest.raises(ValueError, match="shrinks only"):
        area_resize(img, (700, 360))


def test_jpeg_round_trip_and_scale() -> None:
    img = photo()
    data, w, h = encode_jpeg(img, 80)
    assert (w, h) == (640, 360) and data[:2] == b"\xff\xd8"
    back = decode_jpeg(data)
    assert back.shape == img.shape
    ok, theirs = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])
    their_error = float(np.abs(cv2.imdecode(theirs, cv2.IMREAD_COLOR).astype(int) - img).mean())
    assert float(np.abs(back.astype(int) - img).mean()) < 1.1 * their_error
    # Colour order is kept (a BGR/RGB swap would show as a large error on a coloured picture).
    red = np.zeros((64, 64, 3), np.uint8)
    red[..., 2] = 220
    assert decode_jpeg(encode_jpeg(red, 90)[0])[..., 2].mean() > 200
    _, w2, h2 = encode_jpeg(img, 60, 0.5)
    assert (w2, h2) == (320, 180)
    # About as large as OpenCV's JPEG at the same quality (the link's size model assumes it).
    assert ok and 0.8 < len(data) / len(theirs) < 1.25


@pytest.mark.parametrize("bad", [b"", b"not a jpeg", b"\xff\xd8\xff" + b"\x00" * 40])
def test_a_broken_jpeg_is_a_value_error(bad: bytes) -> None:
    with pytest.raises(ValueError, match="JPEG decoding failed"):
        decode_jpeg(bad)
