"""Greedy non-maximum suppression on (x1, y1, x2, y2) boxes, in numpy."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from drone_agent.vision.detectors.base import Detection

FloatArray = npt.NDArray[np.float32] | npt.NDArray[np.float64]


def iou_matrix(a: FloatArray, b: FloatArray) -> npt.NDArray[np.float64]:
    """IoU of every box in ``a`` (N x 4) with every box in ``b`` (M x 4): N x M."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    ix1 = np.maximum(a[:, None, 0], b[None, :, 0])
    iy1 = np.maximum(a[:, None, 1], b[None, :, 1])
    ix2 = np.minimum(a[:, None, 2], b[None, :, 2])
    iy2 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(ix2 - ix1, 0, None) * np.clip(iy2 - iy1, 0, None)
    area_a = np.clip(a[:, 2] - a[:, 0], 0, None) * np.clip(a[:, 3] - a[:, 1], 0, None)
    area_b = np.clip(b[:, 2] - b[:, 0], 0, None) * np.clip(b[:, 3] - b[:, 1], 0, None)
    union = area_a[:, None] + area_b[None, :] - inter
    out: npt.NDArray[np.float64] = np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)
    return out


def nms(
    boxes: FloatArray, scores: FloatArray, iou_threshold: float, max_out: int = 100
) -> npt.NDArray[np.intp]:
    """Indices of the boxes kept, best score first (the same greedy rule as TensorFlow's NMS)."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
    keep: list[int] = []
    while order.size and len(keep) < max_out:
        i = int(order[0])
        keep.append(i)
        if order.size == 1:
            break
        overlap = iou_matrix(boxes[i : i + 1], boxes[order[1:]])[0]
        order = order[1:][overlap <= iou_threshold]
    return np.asarray(keep, dtype=np.intp)


def window_detections(
    rects: object, margins: object, *, scale: float, threshold: float, nms_iou: float, detector: str
) -> list[Detection]:
    """Boxes from OpenCV's classic window detectors (HOG, Haar) as scored person detections.

    ``rects`` are (x, y, w, h) in an image resized by ``scale``; ``margins`` are the classifier's raw
    margins, mapped to (0, 1) with a logistic so every detector's threshold means the same kind of
    thing.
    """
    r = np.asarray(rects, dtype=np.float64).reshape(-1, 4) / scale
    if len(r) == 0:
        return []
    scores = 1.0 / (1.0 + np.exp(-np.asarray(margins, dtype=np.float64).reshape(-1)))
    xyxy = np.stack([r[:, 0], r[:, 1], r[:, 0] + r[:, 2], r[:, 1] + r[:, 3]], axis=1)
    ok = scores >= threshold
    xyxy, scores = xyxy[ok], scores[ok]
    out = []
    for i in nms(xyxy, scores, nms_iou):
        x1, y1, x2, y2 = (float(v) for v in xyxy[i])
        out.append(Detection(x1, y1, x2, y2, float(scores[i]), detector=detector))
    return out
