"""SSD geometry in numpy: the TF Object Detection API's anchor generator and box decoder.

Only numpy here, so the conversion script (run once in a TensorFlow venv) checks this very code
against the original graph. Boxes are (ymin, xmin, ymax, xmax), normalised to [0, 1] of the
network input, as in the TF OD API.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt


@dataclass(frozen=True, slots=True)
class AnchorSpec:
    """`ssd_anchor_generator` settings (TF OD API ``create_ssd_anchors``)."""

    grids: tuple[int, ...] = (19, 10, 5, 3, 2, 1)
    min_scale: float = 0.2
    max_scale: float = 0.95
    aspect_ratios: tuple[float, ...] = (1.0, 2.0, 0.5, 3.0, 1.0 / 3.0)
    interpolated_scale_aspect_ratio: float = 1.0
    reduce_boxes_in_lowest_layer: bool = True

    def as_json(self) -> dict[str, Any]:
        return {
            "grids": list(self.grids),
            "min_scale": self.min_scale,
            "max_scale": self.max_scale,
            "aspect_ratios": [round(a, 6) for a in self.aspect_ratios],
            "interpolated_scale_aspect_ratio": self.interpolated_scale_aspect_ratio,
            "lowest_layer": [[0.1, 1.0], [self.min_scale, 2.0], [self.min_scale, 0.5]],
        }


SSDLITE_ANCHORS = AnchorSpec()
BOX_CODER_SCALES = (10.0, 10.0, 5.0, 5.0)


def ssd_anchors(spec: AnchorSpec = SSDLITE_ANCHORS) -> npt.NDArray[np.float32]:
    """All anchors, layer by layer, row-major over the grid, anchor spec fastest: K x 4."""
    n = len(spec.grids)
    scales = [spec.min_scale + (spec.max_scale - spec.min_scale) * i / (n - 1) for i in range(n)] + [1.0]
    out = []
    for layer, grid in enumerate(spec.grids):
        scale, scale_next = scales[layer], scales[layer + 1]
        if layer == 0 and spec.reduce_boxes_in_lowest_layer:
            box_specs = [(0.1, 1.0), (scale, 2.0), (scale, 0.5)]
        else:
            box_specs = [(scale, ar) for ar in spec.aspect_ratios]
            if spec.interpolated_scale_aspect_ratio > 0:
                box_specs.append((math.sqrt(scale * scale_next), spec.interpolated_scale_aspect_ratio))
        s = np.array([b[0] for b in box_specs])
        r = np.sqrt(np.array([b[1] for b in box_specs]))
        heights, widths = s / r, s * r
        stride = 1.0 / grid
        centres = np.arange(grid) * stride + 0.5 * stride
        yc, xc = np.meshgrid(centres, centres, indexing="ij")
        yc = np.repeat(yc.reshape(-1, 1), len(box_specs), axis=1).reshape(-1)
        xc = np.repeat(xc.reshape(-1, 1), len(box_specs), axis=1).reshape(-1)
        h = np.tile(heights, grid * grid)
        w = np.tile(widths, grid * grid)
        out.append(np.stack([yc - h / 2, xc - w / 2, yc + h / 2, xc + w / 2], axis=1))
    return np.concatenate(out).astype(np.float32)


def decode_boxes(
    encodings: npt.NDArray[np.floating[Any]],
    anchors: npt.NDArray[np.float32],
    scales: tuple[float, float, float, float] = BOX_CODER_SCALES,
) -> npt.NDArray[np.float32]:
    """Faster R-CNN box coder: (ty, tx, th, tw) relative to anchors → (ymin, xmin, ymax, xmax)."""
    ya = (anchors[:, 0] + anchors[:, 2]) / 2
    xa = (anchors[:, 1] + anchors[:, 3]) / 2
    ha = anchors[:, 2] - anchors[:, 0]
    wa = anchors[:, 3] - anchors[:, 1]
    ty = encodings[:, 0] / scales[0]
    tx = encodings[:, 1] / scales[1]
    th = encodings[:, 2] / scales[2]
    tw = encodings[:, 3] / scales[3]
    h = np.exp(th) * ha
    w = np.exp(tw) * wa
    yc = ty * ha + ya
    xc = tx * wa + xa
    return np.stack([yc - h / 2, xc - w / 2, yc + h / 2, xc + w / 2], axis=1).astype(np.float32)


def sigmoid(x: npt.NDArray[np.floating[Any]]) -> npt.NDArray[np.float32]:
    return (1.0 / (1.0 + np.exp(-x.astype(np.float32)))).astype(np.float32)
