"""Capture sources: files, folders, renderers; clear errors for what is not there."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from drone_agent.errors import StartupError
from drone_agent.vision.capture import (
    ImageFolderSource,
    RenderSource,
    SyntheticScene,
    VideoCaptureSource,
    open_source,
)


def test_video_file_reads_to_the_end_then_loops(tmp_path: Path) -> None:
    path = tmp_path / "v.avi"
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 10.0, (64, 48))
    for i in range(3):
        vw.write(np.full((48, 64, 3), 40 * i, np.uint8))
    vw.release()
    src = VideoCaptureSource(str(path))
    assert not src.live  # a file is a pull source unless paced
    src.open()
    frames = [src.read() for _ in range(4)]
    src.close()
    assert [f is None for f in frames] == [False, False, False, True]
    looping = VideoCaptureSource(str(path), loop=True)
    looping.open()
    assert all(looping.read() is not None for _ in range(7))
    looping.close()


def test_missing_sources_name_themselves(tmp_path: Path) -> None:
    with pytest.raises(StartupError, match=r"video file not found: .*nope\.mp4"):
        VideoCaptureSource(str(tmp_path / "nope.mp4")).open()
    with pytest.raises(StartupError, match="no images in"):
        ImageFolderSource(str(tmp_path)).open()


def test_render_source_and_spec_strings(tmp_path: Path) -> None:
    src = RenderSource(SyntheticScene(160, 120, person_height=60), fps=None, frames=2)
    src.open()
    f = src.read()
    assert f is not None and f.shape == (120, 160, 3) and f.dtype == np.uint8
    assert src.read() is not None and src.read() is None
    assert isinstance(open_source("synthetic"), RenderSource)
    assert isinstance(open_source("0"), VideoCaptureSource)
    assert isinstance(open_source("rtsp://camera/stream"), VideoCaptureSource)
    assert isinstance(open_source(str(tmp_path)), ImageFolderSource)
