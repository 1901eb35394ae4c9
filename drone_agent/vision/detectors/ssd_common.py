"""What every SSD backend shares: settings, the model file from its manifest, and one way from
network outputs to detections (batches and strips within a memory bound, decoding, NMS)."""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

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
from searchlight.errors import StartupError

MANIFEST = "ssdlite_mobilenet_v2_person.json"

RUN_PX = 1280 * 192
"""Network input pixels per runtime call. The runtime's working set grows with its input (one
1280x720 call of the aerial SSD: about 290 MB of activations) and its arena keeps the largest it
ever needed. Batches are split to fit, a larger input runs as row strips. For the aerial SSD's
cascade on 1280x720 frames, the vision process's resident memory and time a frame, against
calls of 256 rows (four strips), two runs on a busy 2-core machine: 192 rows (six strips) 25 MB
less for 5-11 % more time, 160 rows 28 MB less for 11-27 % more, 128 rows 57 MB less for
23-47 % more (each strip carries
``STRIP_MARGIN_PX`` rows of its neighbours on either side, so small strips repeat much work)."""
Rows = tuple[int, int]
"""Input rows [y0, y1)."""
Candidates = tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]
"""Boxes (x1, y1, x2, y2 in input pixels) and their person scores."""
STRIP_MARGIN_PX = 32
"""Rows a strip reaches past its own into each neighbour. With 32, of the aerial SSD's detections
on twelve 1280x720 development frames 97 % come out of the strips as out of one whole-frame call
(IoU > 0.9, score within 0.04; the rest lie at a strip border, moved a few pixels); 48 keeps 98 %
for 1.5 times the whole frame's compute, 64 all of them for 1.9 times."""


def default_threads() -> int:
    """Intra-op threads of a detector: two on a machine with four cores or more (a Pi 4 or 5 keeps
    one for the flight loop and one for the rest of the agent), else one."""
    return 2 if (os.cpu_count() or 1) >= 4 else 1


@dataclass(frozen=True, slots=True)
class SsdliteConfig:
    """Settings of the stock SSDLite person detector (any runtime)."""

    variant: str = "fp32"
    """``fp32`` or ``int8`` (static QDQ)."""
    threshold: float = 0.5
    """Minimum person score, 0..1."""
    nms_iou: float = 0.6
    """Boxes overlapping a better one by more than this IoU are dropped (the graph's own value)."""
    threads: int = field(default_factory=default_threads)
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


def model_file(
    manifest_path: Path, manifest: dict[str, Any], variant: str, model_path: str | None, make_int8: str
) -> Path:
    """The checked ONNX file of ``variant`` (fp32, int8) that a manifest names, or ``model_path``
    (not checked against the manifest's sha256); ``make_int8`` says how to build a missing int8."""
    entry = manifest if variant == "fp32" else manifest.get("int8")
    if entry is None:
        raise StartupError(f"{manifest_path} has no int8 model; {make_int8}")
    if model_path:
        path, expected = Path(model_path), None
    else:
        path, expected = manifest_path.parent / entry["file"], entry["sha256"]
    check_model_file(path, expected)
    return path


def resolve_model(cfg: SsdliteConfig) -> SsdModelInfo:
    """The ONNX file to load (checked against the manifest's sha256) and its anchors."""
    manifest_path = Path(cfg.manifest_path) if cfg.manifest_path else models_dir() / MANIFEST
    manifest = load_manifest(manifest_path)
    path = model_file(
        manifest_path, manifest, cfg.variant, cfg.model_path, "run drone_agent/training/quantize_ssdlite.py"
    )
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


class SsdBase(Detector):
    """An SSD whose network gives box encodings and person logits per anchor, with batching, strips,
    decoding and NMS in numpy. Subclasses supply ``preprocess``, ``anchors``, ``frame_per_input`` and
    ``infer``; ``threshold``, ``nms_iou``, ``max_detections`` and ``run_px`` are set by them."""

    threshold: float = 0.5
    nms_iou: float = 0.5
    max_detections: int = 100
    run_px: int = RUN_PX
    strip_multiple = 0
    """A fully convolutional network sets its coarsest stride: an input with more than ``run_px``
    pixels then runs as row strips on that grid (0: the network only takes whole inputs)."""
    strip_margin = STRIP_MARGIN_PX
    model_path: Path | None = None
    """The ONNX file the network comes from (benchmarks count its operations)."""

    def infer(
        self, batch: npt.NDArray[np.float32]
    ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
        """(N x H x W x 3 RGB float 0..255) → (box encodings N x K x 4, class logits N x K x 2)."""
        raise NotImplementedError

    def preprocess(self, frame_bgr: Frame) -> npt.NDArray[np.float32]:
        raise NotImplementedError

    def anchors(self, input_hw: tuple[int, int]) -> npt.NDArray[np.float32]:
        """K x 4 (ymin, xmin, ymax, xmax), normalised to an input of ``input_hw`` pixels."""
        raise NotImplementedError

    def frame_per_input(self, frame_hw: tuple[int, int], input_hw: tuple[int, int]) -> tuple[float, float]:
        """(x, y) frame pixels per network input pixel."""
        raise NotImplementedError

    def detect(self, frame_bgr: Frame) -> list[Detection]:
        return self.detect_many([frame_bgr])[0]

    def runs(self, input_hw: tuple[int, int], count: int) -> list[tuple[int, int, Rows, Rows]]:
        """How ``count`` inputs of ``input_hw`` go through the network, each call within ``run_px``
        where it can be: (first input, inputs, rows run, rows whose anchors it keeps) per call."""
        ih, iw = input_hw
        strips = strip_rows(ih, self.run_px // iw, self.strip_margin, self.strip_multiple)
        if len(strips) > 1:
            return [(i, 1, (y0, y1), (o0, o1)) for i in range(count) for y0, y1, o0, o1 in strips]
        per = max(1, self.run_px // (ih * iw))
        return [(k, min(per, count - k), (0, ih), (0, ih)) for k in range(0, count, per)]

    def detect_many(self, frames_bgr: list[Frame]) -> list[list[Detection]]:
        """Inputs of one size batch together, at most ``run_px`` network pixels per call (see
        :data:`RUN_PX`); boxes are clipped to each frame."""
        if not frames_bgr:
            return []
        with self.timer.stage("preprocess"):
            inputs = [self.preprocess(f) for f in frames_bgr]
        by_shape: dict[tuple[int, ...], list[int]] = {}
        for i, x in enumerate(inputs):
            by_shape.setdefault(x.shape, []).append(i)
        raw: list[tuple[int, npt.NDArray[np.float32], npt.NDArray[np.float32], Rows, Rows]] = []
        with self.timer.stage("infer"):
            for shape, idxs in by_shape.items():
                for first, n, rows, own in self.runs((shape[0], shape[1]), len(idxs)):
                    chunk = idxs[first : first + n]
                    if n == 1:
                        batch = inputs[chunk[0]][None, rows[0] : rows[1]]
                    else:
                        batch = np.stack([inputs[i] for i in chunk])
                    enc, logits = self.infer(batch)
                    raw.extend((i, enc[j], logits[j], rows, own) for j, i in enumerate(chunk))
        with self.timer.stage("postprocess"):
            found: list[list[Candidates]] = [[] for _ in inputs]
            for i, enc, logits, rows, own in raw:
                found[i].append(self.candidates(enc, logits, rows, own, inputs[i].shape[1]))
            return [
                self.postprocess(found[i], f.shape[:2], inputs[i].shape[:2]) for i, f in enumerate(frames_bgr)
            ]

    def candidates(
        self,
        enc: npt.NDArray[np.float32],
        logits: npt.NDArray[np.float32],
        rows: Rows,
        own: Rows,
        width: int,
    ) -> Candidates:
        """(x1, y1, x2, y2) in input pixels and scores of the anchors whose person score passes the
        threshold, from one run over input ``rows``; of a strip only the anchors centred in its
        ``own`` rows (its margins belong to its neighbours, who see round them)."""
        # Threshold on the logit first: sigmoid and decoding then touch only the few candidates.
        thr = self.threshold
        logit_thr = -np.inf if thr <= 0 else (np.inf if thr >= 1 else float(np.log(thr / (1 - thr))))
        idx = np.flatnonzero(logits[:, 1] >= logit_thr)
        y0, y1 = rows
        h = y1 - y0
        anchors = self.anchors((h, width))
        if own != rows:
            cy = (anchors[idx, 0] + anchors[idx, 2]) * (h / 2) + y0
            idx = idx[(cy >= own[0]) & (cy < own[1])]
        b = decode_boxes(enc[idx], anchors[idx])
        xyxy = np.stack([b[:, 1] * width, b[:, 0] * h + y0, b[:, 3] * width, b[:, 2] * h + y0], axis=1)
        return xyxy.astype(np.float32), sigmoid(logits[idx, 1])

    def postprocess(
        self,
        found: list[Candidates],
        frame_hw: tuple[int, int],
        input_hw: tuple[int, int],
    ) -> list[Detection]:
        """Candidates of one input in frame pixels, clipped to the frame, after NMS."""
        xyxy = np.concatenate([f[0] for f in found]).reshape(-1, 4)
        if len(xyxy) == 0:
            return []
        scores = np.concatenate([f[1] for f in found])
        fh, fw = frame_hw
        sx, sy = self.frame_per_input(frame_hw, input_hw)
        xyxy = np.clip(
            xyxy * np.array([sx, sy, sx, sy], np.float32), 0.0, np.array([fw, fh, fw, fh], np.float32)
        )
        return [
            Detection(
                float(xyxy[i, 0]),
                float(xyxy[i, 1]),
                float(xyxy[i, 2]),
                float(xyxy[i, 3]),
                float(scores[i]),
                detector=self.name,
            )
            for i in nms(xyxy, scores, self.nms_iou, self.max_detections)
        ]


def strip_rows(height: int, max_rows: int, margin: int, multiple: int) -> list[tuple[int, int, int, int]]:
    """(y0, y1, own y0, own y1) of the row strips an input ``height`` px tall runs as, each at most
    about ``max_rows`` tall: own rows split evenly on the ``multiple`` grid, each strip reaching
    ``margin`` px past them into its neighbours (so the network sees round its own anchors). One
    strip, the whole input, when it fits or when ``multiple`` is 0."""
    if multiple <= 0 or height <= max_rows or height % multiple:
        return [(0, height, 0, height)]
    cells = height // multiple
    margin = math.ceil(margin / multiple) * multiple
    own_cells = max(1, (max_rows - 2 * margin) // multiple)
    n = math.ceil(cells / own_cells)
    bounds = [round(k * cells / n) * multiple for k in range(n + 1)]
    return [(max(0, a - margin), min(height, b + margin), a, b) for a, b in itertools.pairwise(bounds)]


class SsdDetector(SsdBase):
    """The stock SSDLite (300x300 input, fixed anchors); subclasses supply ``infer``."""

    def __init__(self, cfg: SsdliteConfig, info: SsdModelInfo, name: str) -> None:
        super().__init__()
        self.cfg = cfg
        self.info = info
        self.model_path = info.path
        self.name = name
        self.threads = cfg.threads
        self.threshold = cfg.threshold
        self.nms_iou = cfg.nms_iou
        self.max_detections = cfg.max_detections

    def preprocess(self, frame_bgr: Frame) -> npt.NDArray[np.float32]:
        h, w = self.info.input_size
        import cv2  # here, not at the top: the agent's process reads the operating points

        small = cv2.resize(frame_bgr, (w, h), interpolation=cv2.INTER_LINEAR)
        rgb = cv2.cvtColor(small, cv2.COLOR_BGR2RGB)
        return np.asarray(rgb, dtype=np.float32)

    def anchors(self, input_hw: tuple[int, int]) -> npt.NDArray[np.float32]:
        return self.info.anchors

    def frame_per_input(self, frame_hw: tuple[int, int], input_hw: tuple[int, int]) -> tuple[float, float]:
        return frame_hw[1] / input_hw[1], frame_hw[0] / input_hw[0]
