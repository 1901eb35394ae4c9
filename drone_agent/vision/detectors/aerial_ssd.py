"""The aerial person SSD (`ssdlite-aerial`, `ssdlite-aerial-int8`): fine-tuned for people seen from a drone.

A fully convolutional SSDLite run on the whole frame at native resolution (the frame scaled by the
manifest's ``scale``, then padded to a multiple of 16), with the anchors the manifest lists (the
shipped model: 4-52 px on strides 4, 8 and 16) generated for that grid. Batching, strips,
decoding and NMS are the stock SSD's (:class:`~drone_agent.vision.detectors.ssd_common.SsdBase`);
only onnxruntime runs the network. A 1280x720 frame runs as a few row strips (each within
``RUN_PX``), which bounds the runtime's memory. The score threshold, the input scale and the
proposal mode (colour-anomaly proposals verified on zoomed crops,
:class:`~drone_agent.vision.tiling.ProposalDetector`) default to the operating point in the manifest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from drone_agent.vision.detectors.base import Detector, Frame, load_manifest, models_dir
from drone_agent.vision.detectors.onnx_ssd import onnx_session
from drone_agent.vision.detectors.ssd_common import SsdBase, check_ssd_settings, default_threads, model_file
from drone_agent.vision.tiling import ProposalConfig, ProposalDetector
from searchlight.errors import StartupError

MANIFEST = "ssdlite_aerial.json"
GRID_MULTIPLE = 16
"""Input sides must be multiples of the coarsest stride."""


@dataclass(frozen=True, slots=True)
class AnchorLayer:
    stride: int
    sizes_hw: tuple[tuple[float, float], ...]
    """Anchor (height, width) in input pixels, in the order of the head's channels."""


def anchor_layers(manifest_anchors: dict[str, Any]) -> tuple[AnchorLayer, ...]:
    return tuple(
        AnchorLayer(int(layer["stride"]), tuple((float(h), float(w)) for h, w in layer["sizes_hw"]))
        for layer in manifest_anchors["layers"]
    )


def aerial_anchors(layers: tuple[AnchorLayer, ...], input_hw: tuple[int, int]) -> npt.NDArray[np.float32]:
    """Anchors for an input of ``input_hw`` pixels: K x 4 (ymin, xmin, ymax, xmax) normalised to it,
    layer by layer, row-major over the grid, anchor fastest (the order of the network's outputs)."""
    ih, iw = input_hw
    out = []
    for layer in layers:
        gh, gw = math.ceil(ih / layer.stride), math.ceil(iw / layer.stride)
        yc = (np.arange(gh) + 0.5) * layer.stride
        xc = (np.arange(gw) + 0.5) * layer.stride
        yy, xx = np.meshgrid(yc, xc, indexing="ij")
        sizes = np.asarray(layer.sizes_hw, dtype=np.float64)
        a = len(sizes)
        yy = np.repeat(yy.reshape(-1), a)
        xx = np.repeat(xx.reshape(-1), a)
        h = np.tile(sizes[:, 0], gh * gw)
        w = np.tile(sizes[:, 1], gh * gw)
        out.append(np.stack([(yy - h / 2) / ih, (xx - w / 2) / iw, (yy + h / 2) / ih, (xx + w / 2) / iw], 1))
    return np.concatenate(out).astype(np.float32)


@dataclass(frozen=True, slots=True)
class AerialConfig:
    """Settings of the aerial SSD. ``None`` means: the operating point in the model's manifest."""

    variant: str = "fp32"
    """``fp32`` or ``int8`` (static QDQ)."""
    threshold: float | None = None
    """Minimum person score, 0..1."""
    scale: float | None = None
    """Frame pixels to network pixels (1.0: native resolution), 0.25..3."""
    nms_iou: float = 0.45
    threads: int = field(default_factory=default_threads)
    """Intra-op threads of the runtime, 1..16."""
    max_detections: int = 200
    model_path: str | None = None
    """Another ONNX file with the same inputs and outputs (e.g. a freshly trained one)."""
    manifest_path: str | None = None
    warm_up: bool = True
    proposals: bool | None = None
    """Run in the manifest's proposal mode, if it names one; False: the network alone."""

    def __post_init__(self) -> None:
        check_ssd_settings("ssdlite-aerial", self.variant, self.threshold, self.nms_iou, self.threads)
        if self.scale is not None and not 0.25 <= self.scale <= 3.0:
            raise StartupError(f"scale must be within 0.25..3, not {self.scale}")


def padded_input_hw(frame_hw: tuple[int, int], scale: float) -> tuple[int, int, int, int]:
    """(scaled h, scaled w, padded h, padded w) of the network input for a frame."""
    sh, sw = max(1, round(frame_hw[0] * scale)), max(1, round(frame_hw[1] * scale))
    m = GRID_MULTIPLE
    return sh, sw, math.ceil(sh / m) * m, math.ceil(sw / m) * m


# The keys of ``operating_point.proposals`` and their types (absent ones: ProposalConfig's defaults).
PROPOSAL_KEYS: dict[str, type] = {"crop": int, "zoom": float, "max_proposals": int, "whole_frame": bool}


def proposal_config(spec: Any, source: str = "the manifest") -> ProposalConfig:
    """``operating_point.proposals`` ({crop, zoom, max_proposals, whole_frame}) as a checked config."""
    where = f"{source}: operating_point.proposals"
    if not isinstance(spec, dict):
        raise StartupError(f"{where} must be an object with {', '.join(PROPOSAL_KEYS)}, not {spec!r}")
    unknown = sorted(set(spec) - set(PROPOSAL_KEYS))
    if unknown:
        raise StartupError(f"{where} has unknown keys {unknown}; allowed: {', '.join(PROPOSAL_KEYS)}")
    try:
        return ProposalConfig(**{k: PROPOSAL_KEYS[k](v) for k, v in spec.items()})
    except (TypeError, ValueError, StartupError) as e:
        raise StartupError(f"{where}: {e}") from e


def manifest_operating_point(manifest: dict[str, Any], source: str = "the manifest") -> dict[str, Any]:
    """A manifest's ``operating_point``: threshold, scale, tiles (None: the whole frame) and
    proposals (None: no proposal stage; else crop, zoom, max_proposals, whole_frame)."""
    op = manifest.get("operating_point", {})
    spec = op.get("proposals")
    proposals = None
    if spec is not None:
        p = proposal_config(spec, source)
        proposals = {k: getattr(p, k) for k in PROPOSAL_KEYS}
    return {
        "threshold": float(op.get("threshold", 0.5)),
        "scale": float(op.get("scale", 1.0)),
        "tiles": op.get("tiles"),
        "proposals": proposals,
    }


def _manifest_path(cfg: AerialConfig) -> Path:
    return Path(cfg.manifest_path) if cfg.manifest_path else models_dir() / MANIFEST


def operating_point(cfg: AerialConfig) -> dict[str, Any]:
    """The operating point in the manifest ``cfg`` names, without loading the model."""
    path = _manifest_path(cfg)
    return manifest_operating_point(load_manifest(path), str(path))


class AerialSsdDetector(SsdBase):
    strip_multiple = GRID_MULTIPLE

    def __init__(self, cfg: AerialConfig, name: str = "ssdlite-aerial") -> None:
        super().__init__()
        manifest_path = _manifest_path(cfg)
        self.manifest = load_manifest(manifest_path)
        path = model_file(
            manifest_path, self.manifest, cfg.variant, cfg.model_path, "run: searchlight models train"
        )
        self.model_path = path
        self.operating_point = manifest_operating_point(self.manifest, str(manifest_path))
        """What the manifest says to run at (chosen on the validation set); settings override it."""
        self.threshold = float(
            cfg.threshold if cfg.threshold is not None else self.operating_point["threshold"]
        )
        self.scale = float(cfg.scale if cfg.scale is not None else self.operating_point["scale"])
        self.nms_iou = cfg.nms_iou
        self.max_detections = cfg.max_detections
        self.layers = anchor_layers(self.manifest["anchors"])
        self.cfg = cfg
        self.name = name
        self.threads = cfg.threads
        self.runtime = f"onnxruntime-{cfg.variant}"
        self._anchors: dict[tuple[int, int], npt.NDArray[np.float32]] = {}
        self.session = onnx_session(path, cfg.threads)
        self._input = self.session.get_inputs()[0].name
        if cfg.warm_up:
            self.warm_up((720, 1280))

    def anchors(self, input_hw: tuple[int, int]) -> npt.NDArray[np.float32]:
        a = self._anchors.get(input_hw)
        if a is None:
            a = self._anchors[input_hw] = aerial_anchors(self.layers, input_hw)
        return a

    def preprocess(self, frame_bgr: Frame) -> npt.NDArray[np.float32]:
        """The network input for one frame: scaled, RGB, padded with black to a multiple of 16."""
        import cv2  # here, not at the top: the agent's process reads this module's operating point

        sh, sw, ph, pw = padded_input_hw(frame_bgr.shape[:2], self.scale)
        img = frame_bgr
        if (sh, sw) != frame_bgr.shape[:2]:
            interp = cv2.INTER_AREA if self.scale < 1 else cv2.INTER_LINEAR
            img = np.asarray(cv2.resize(frame_bgr, (sw, sh), interpolation=interp), dtype=np.uint8)
        out = np.zeros((ph, pw, 3), np.float32)
        out[:sh, :sw] = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        return out

    def frame_per_input(self, frame_hw: tuple[int, int], input_hw: tuple[int, int]) -> tuple[float, float]:
        return 1.0 / self.scale, 1.0 / self.scale

    def infer(
        self, batch: npt.NDArray[np.float32]
    ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
        enc, logits = self.session.run(["box_encodings", "class_logits"], {self._input: batch})
        return np.asarray(enc), np.asarray(logits)


def create_aerial(cfg: AerialConfig, name: str = "ssdlite-aerial") -> Detector:
    """The network, wrapped in the manifest's proposal stage when it names one (and ``cfg`` allows)."""
    det = AerialSsdDetector(cfg, name)
    spec = det.operating_point["proposals"]
    if spec is None or cfg.proposals is False:
        return det
    return ProposalDetector(
        det,
        crop=spec["crop"],
        max_proposals=spec["max_proposals"],
        whole_frame=spec["whole_frame"],
        zoom=spec["zoom"],
    )


CONFIG: dict[str, Any] = {"create_aerial": AerialConfig}
OPERATING_POINT: dict[str, Any] = {"create_aerial": operating_point}
