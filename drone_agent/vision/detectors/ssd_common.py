"""What every SSDLite backend shares: the manifest, anchors, pre- and post-processing."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from drone_agent.errors import StartupError
from drone_agent.vision.detectors.base import (
    Detection,
    Detector,
    Frame,
    check_model_file,
    load_manifest,
    models_dir,
)
from drone_agent.vision.detectors.nms import nms
from drone_agent.vision.detectors.ssd import AnchorSpec, decode_boxes, sigmoid, ssd_anchors

MANIFEST = "ssdlite_mobilenet_v2_person.json"


@dataclass(frozen=True, slots=True)
class SsdliteConfig:
    """Settings of the stock SSDLite person detector (any runtime)."""

    variant: str = "fp32"
    """``fp32`` or ``int8`` (static QDQ)."""
    threshold: float = 0.5
    """Minimum person score, 0..1."""
    nms_iou: float = 0.6
    """Boxes overlapping a better one by more than this IoU are dropped (the graph's own value)."""
    threads: int = 1
    """Intra-op threads of the runtime, 1..16."""
    max_detections: int = 100
    model_path: str | None = None
    """Another ONNX file with the same inputs and outputs (e.g. a fine-tuned one)."""
    manifest_path: str | None = None
    warm_up: bool = True

    def __post_init__(self) -> None:
        check_ssd_settings("ssdlite", self.variant, self.threshold, self.nms_iou, self.threads)


def check_ssd_settings(
    detector: str, variant: str, threshold: float | None, nms_iou: float, threads: int
) -> None:
    """The settings every SSD detector shares; a :class:`StartupError` naming the bad one."""
    if variant not in ("fp32", "int8"):
        raise StartupError(f"{detector} variant must be fp32 or int8, not {variant!r}")
    if threshold is not None and not 0.0 <= threshold <= 1.0:
        raise StartupError(f"threshold must be within 0..1, not {threshold}")
    if not 0.0 < nms_iou <= 1.0:
        raise StartupError(f"nms_iou must be within (0, 1], not {nms_iou}")
    if not 1 <= threads <= 16:
        raise StartupError(f"threads must be within 1..16, not {threads}")


@dataclass(frozen=True, slots=True)
class SsdModelInfo:
    path: Path
    input_size: tuple[int, int]
    """(height, width) of the network input."""
    anchors: npt.NDArray[np.float32]
    manifest: dict[str, Any]


def resolve_model(cfg: SsdliteConfig) -> SsdModelInfo:
    """The ONNX file to load (checked against the manifest's sha256) and its anchors."""
    manifest_path = Path(cfg.manifest_path) if cfg.manifest_path else models_dir() / MANIFEST
    manifest = load_manifest(manifest_path)
    entry = manifest if cfg.variant == "fp32" else manifest.get("int8")
    if entry is None:
        raise StartupError(f"{manifest_path} has no int8 model; run models/quantize_ssdlite.py")
    if cfg.model_path:
        path, expected = Path(cfg.model_path), None
    else:
        path, expected = manifest_path.parent / entry["file"], entry["sha256"]
    check_model_file(path, expected)
    a = manifest["anchors"]
    spec = AnchorSpec(
        grids=tuple(a["grids"]),
        min_scale=a["min_scale"],
        max_scale=a["max_scale"],
        aspect_ratios=tuple(a["aspect_ratios"]),
        interpolated_scale_aspect_ratio=a["interpolated_scale_aspect_ratio"],
    )
    anchors = ssd_anchors(spec)
    if anchors.shape[0] != a["count"]:
        raise StartupError(
            f"{manifest_path}: anchors give {anchors.shape[0]} boxes, manifest says {a['count']}"
        )
    shape = manifest["input"]["shape"]
    return SsdModelInfo(path=path, input_size=(shape[1], shape[2]), anchors=anchors, manifest=manifest)


class SsdDetector(Detector):
    """SSDLite with anchors, decoding and NMS in numpy; subclasses supply ``_infer``."""

    def __init__(self, cfg: SsdliteConfig, info: SsdModelInfo, name: str) -> None:
        super().__init__()
        self.cfg = cfg
        self.info = info
        self.name = name
        self.threads = cfg.threads

    def _infer(
        self, batch: npt.NDArray[np.float32]
    ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
        """(N x H x W x 3 RGB float 0..255) → (box encodings N x K x 4, class logits N x K x 2)."""
        raise NotImplementedError

    def preprocess(self, frame_bgr: Frame) -> npt.NDArray[np.float32]:
        h, w = self.info.input_size
        small = cv2.resize(frame_bgr, (w, h), interpolation=cv2.INTER_LINEAR)
        rgb = cv2.cvtColor(small, cv2.COLOR_BGR2RGB)
        return np.asarray(rgb, dtype=np.float32)

    def postprocess(
        self, enc: npt.NDArray[np.float32], logits: npt.NDArray[np.float32], frame_hw: tuple[int, int]
    ) -> list[Detection]:
        # Threshold on the logit first: sigmoid and decoding then touch only the few candidates.
        thr = self.cfg.threshold
        logit_thr = -np.inf if thr <= 0 else (np.inf if thr >= 1 else float(np.log(thr / (1 - thr))))
        idx = np.flatnonzero(logits[:, 1] >= logit_thr)
        if idx.size == 0:
            return []
        scores = sigmoid(logits[idx, 1])
        boxes = np.clip(decode_boxes(enc[idx], self.info.anchors[idx]), 0.0, 1.0)
        fh, fw = frame_hw
        xyxy = np.stack([boxes[:, 1] * fw, boxes[:, 0] * fh, boxes[:, 3] * fw, boxes[:, 2] * fh], axis=1)
        keep = nms(xyxy, scores, self.cfg.nms_iou, self.cfg.max_detections)
        return [
            Detection(
                float(xyxy[i, 0]),
                float(xyxy[i, 1]),
                float(xyxy[i, 2]),
                float(xyxy[i, 3]),
                float(scores[i]),
                detector=self.name,
            )
            for i in keep
        ]

    def detect(self, frame_bgr: Frame) -> list[Detection]:
        return self.detect_many([frame_bgr])[0]

    def detect_many(self, frames_bgr: list[Frame]) -> list[list[Detection]]:
        """Several frames (e.g. tiles) in one batch: the runtime amortises its per-call cost."""
        if not frames_bgr:
            return []
        with self.timer.stage("preprocess"):
            batch = np.stack([self.preprocess(f) for f in frames_bgr])
        with self.timer.stage("infer"):
            enc, logits = self._infer(batch)
        with self.timer.stage("postprocess"):
            return [self.postprocess(enc[i], logits[i], f.shape[:2]) for i, f in enumerate(frames_bgr)]
