"""OpenCV's Haar cascades (full body by default, from ``cv2.data``), a baseline from the paper's Table 2."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2

from drone_agent.errors import StartupError
from drone_agent.vision.detectors.base import Detection, Detector, Frame
from drone_agent.vision.detectors.nms import window_detections

CASCADES = {
    "fullbody": "haarcascade_fullbody.xml",
    "upperbody": "haarcascade_upperbody.xml",
    "lowerbody": "haarcascade_lowerbody.xml",
}


@dataclass(frozen=True, slots=True)
class HaarConfig:
    cascade: str = "fullbody"
    """One of CASCADES."""
    threshold: float = 0.0
    """Minimum score; score = sigmoid(last stage's weight)."""
    scale_factor: float = 1.1
    min_neighbors: int = 3
    min_size: int = 14
    """Smallest window height in pixels (the full-body cascade's window is 14x28)."""
    upscale: float = 1.0
    nms_iou: float = 0.5
    threads: int = 1
    warm_up: bool = True

    def __post_init__(self) -> None:
        if self.cascade not in CASCADES:
            raise StartupError(f"haar cascade must be one of {', '.join(CASCADES)}, not {self.cascade!r}")
        if not 1.01 <= self.scale_factor <= 2.0:
            raise StartupError(f"haar scale_factor must be within 1.01..2, not {self.scale_factor}")


class HaarDetector(Detector):
    runtime = "opencv-haar"

    def __init__(self, cfg: HaarConfig, name: str = "haar") -> None:
        super().__init__()
        if not hasattr(cv2, "CascadeClassifier"):
            raise StartupError(
                "this OpenCV build has no CascadeClassifier (OpenCV 5 moved it to the contrib package); "
                "install opencv-contrib-python-headless"
            )
        path = Path(cv2.__file__).parent / "data" / CASCADES[cfg.cascade]  # cv2.data.haarcascades
        if not path.is_file():
            raise StartupError(f"cascade file not found: {path}")
        self.cascade = cv2.CascadeClassifier(str(path))
        if self.cascade.empty():
            raise StartupError(f"cascade file cannot be loaded: {path}")
        self.cfg = cfg
        self.name = name
        self.threads = cfg.threads
        if cfg.warm_up:
            self.warm_up()

    def detect(self, frame_bgr: Frame) -> list[Detection]:
        cv2.setNumThreads(self.cfg.threads)
        with self.timer.stage("preprocess"):
            k = self.cfg.upscale
            img = frame_bgr if k == 1.0 else cv2.resize(frame_bgr, None, fx=k, fy=k)
            gray = cv2.equalizeHist(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
        with self.timer.stage("infer"):
            ms = int(self.cfg.min_size * k)
            rects, _levels, weights = self.cascade.detectMultiScale3(
                gray,
                scaleFactor=self.cfg.scale_factor,
                minNeighbors=self.cfg.min_neighbors,
                minSize=(ms // 2, ms),
                outputRejectLevels=True,
            )
        with self.timer.stage("postprocess"):
            cfg = self.cfg
            return window_detections(
                rects, weights, scale=k, threshold=cfg.threshold, nms_iou=cfg.nms_iou, detector=self.name
            )


def create_haar(cfg: HaarConfig, name: str = "haar") -> HaarDetector:
    return HaarDetector(cfg, name)


CONFIG: dict[str, Any] = {"create_haar": HaarConfig}
