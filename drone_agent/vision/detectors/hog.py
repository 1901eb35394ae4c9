"""OpenCV's HOG + linear SVM people detector (Dalal & Triggs), a baseline from the paper's Table 2.

Its window is 64x128 px, so people smaller than about 100 px are found only if the frame is upscaled
(``upscale``), at a large cost in time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from drone_agent.errors import StartupError
from drone_agent.vision.detectors.base import Detection, Detector, Frame
from drone_agent.vision.detectors.nms import window_detections


@dataclass(frozen=True, slots=True)
class HogConfig:
    threshold: float = 0.5
    """Minimum score; score = sigmoid(SVM margin), so 0.5 is a margin of 0."""
    win_stride: int = 8
    """Window step in pixels (8 is OpenCV's usual)."""
    scale: float = 1.05
    """Image pyramid step."""
    upscale: float = 1.0
    """Resize the frame by this factor first (1..4); 2 finds people from about 50 px tall."""
    nms_iou: float = 0.5
    threads: int = 1
    warm_up: bool = True

    def __post_init__(self) -> None:
        if not 1.0 <= self.upscale <= 4.0:
            raise StartupError(f"hog upscale must be within 1..4, not {self.upscale}")
        if not 1.01 <= self.scale <= 2.0:
            raise StartupError(f"hog scale must be within 1.01..2, not {self.scale}")


class HogDetector(Detector):
    runtime = "opencv-hog"

    def __init__(self, cfg: HogConfig, name: str = "hog") -> None:
        super().__init__()
        if not hasattr(cv2, "HOGDescriptor"):
            raise StartupError(
                "this OpenCV build has no HOGDescriptor (OpenCV 5 moved it to the contrib package); "
                "install opencv-contrib-python-headless"
            )
        self.cfg = cfg
        self.name = name
        self.threads = cfg.threads
        self.hog = cv2.HOGDescriptor()
        self.hog.setSVMDetector(np.asarray(cv2.HOGDescriptor.getDefaultPeopleDetector(), np.float32))
        if cfg.warm_up:
            self.warm_up()

    def detect(self, frame_bgr: Frame) -> list[Detection]:
        cv2.setNumThreads(self.cfg.threads)
        with self.timer.stage("preprocess"):
            k = self.cfg.upscale
            img = frame_bgr if k == 1.0 else cv2.resize(frame_bgr, None, fx=k, fy=k)
            gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        with self.timer.stage("infer"):
            s = self.cfg.win_stride
            rects, weights = self.hog.detectMultiScale(
                gray, hitThreshold=0.0, winStride=(s, s), padding=(8, 8), scale=self.cfg.scale
            )
        with self.timer.stage("postprocess"):
            cfg = self.cfg
            return window_detections(
                rects, weights, scale=k, threshold=cfg.threshold, nms_iou=cfg.nms_iou, detector=self.name
            )


def create_hog(cfg: HogConfig, name: str = "hog") -> HogDetector:
    return HogDetector(cfg, name)


CONFIG: dict[str, Any] = {"create_hog": HogConfig}
