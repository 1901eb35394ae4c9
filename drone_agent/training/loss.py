"""Anchor matching (numpy) and the SSD loss (PyTorch): focal loss on the person logit, smooth L1 on
boxes, and optionally a generalised-IoU term on the decoded boxes.

Small people rarely overlap any anchor by IoU 0.5 (a 10 px person is offset by up to half a
stride from the nearest anchor centre), so each person is also given the anchor of its own cell
whose shape fits it best, as in YOLO-style assignment. Anchors near a person that are not its
match, and anchors over ignore regions, are left out of the loss rather than called background.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as nnf
from torch import Tensor

from drone_agent.vision.detectors.aerial_ssd import AnchorLayer
from drone_agent.vision.detectors.nms import iou_matrix
from drone_agent.vision.detectors.ssd import BOX_CODER_SCALES

POSITIVE_IOU = 0.5
NEGATIVE_IOU = 0.3
SHAPE_IOU = 0.5


@dataclass(frozen=True, slots=True)
class AnchorGrid:
    """The anchors of a square training crop, in pixels (x1, y1, x2, y2), with their cell and layer."""

    boxes: npt.NDArray[np.float64]
    layer_offsets: tuple[int, ...]
    grids: tuple[int, ...]
    sizes: tuple[npt.NDArray[np.float64], ...]
    strides: tuple[int, ...]

    @staticmethod
    def build(layers: tuple[AnchorLayer, ...], side: int) -> AnchorGrid:
        out, offsets, grids, sizes = [], [], [], []
        n = 0
        for layer in layers:
            g = side // layer.stride
            c = (np.arange(g) + 0.5) * layer.stride
            yy, xx = np.meshgrid(c, c, indexing="ij")
            hw = np.asarray(layer.sizes_hw, dtype=np.float64)
            a = len(hw)
            yy, xx = np.repeat(yy.reshape(-1), a), np.repeat(xx.reshape(-1), a)
            h, w = np.tile(hw[:, 0], g * g), np.tile(hw[:, 1], g * g)
            out.append(np.stack([xx - w / 2, yy - h / 2, xx + w / 2, yy + h / 2], axis=1))
            offsets.append(n)
            grids.append(g)
            sizes.append(hw)
            n += g * g * a
        return AnchorGrid(
            np.concatenate(out), tuple(offsets), tuple(grids), tuple(sizes), tuple(x.stride for x in layers)
        )


def encode(gt: npt.NDArray[np.float64], anchors: npt.NDArray[np.float64]) -> npt.NDArray[np.float32]:
    """(x1, y1, x2, y2) boxes relative to anchors → (ty, tx, th, tw), the Faster R-CNN coder."""
    sy, sx, sh, sw = BOX_CODER_SCALES
    ah, aw = anchors[:, 3] - anchors[:, 1], anchors[:, 2] - anchors[:, 0]
    ay, ax = (anchors[:, 1] + anchors[:, 3]) / 2, (anchors[:, 0] + anchors[:, 2]) / 2
    gh = np.maximum(gt[:, 3] - gt[:, 1], 1e-3)
    gw = np.maximum(gt[:, 2] - gt[:, 0], 1e-3)
    gy, gx = (gt[:, 1] + gt[:, 3]) / 2, (gt[:, 0] + gt[:, 2]) / 2
    return np.stack(
        [(gy - ay) / ah * sy, (gx - ax) / aw * sx, np.log(gh / ah) * sh, np.log(gw / aw) * sw], axis=1
    ).astype(np.float32)


def _shape_iou(h: float, w: float, sizes: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    inter = np.minimum(h, sizes[:, 0]) * np.minimum(w, sizes[:, 1])
    return np.asarray(inter / (h * w + sizes[:, 0] * sizes[:, 1] - inter), dtype=np.float64)


def match(
    grid: AnchorGrid, people: npt.NDArray[np.float64], ignore: npt.NDArray[np.float64]
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float32]]:
    """Per anchor: label 1 person, 0 background, -1 left out; and the box target of the persons."""
    k = len(grid.boxes)
    labels = np.zeros(k, np.int64)
    targets = np.zeros((k, 4), np.float32)
    assigned = np.full(k, -1, np.int64)
    if len(ignore):
        iou_ign = iou_matrix(grid.boxes, ignore).max(axis=1)
        labels[iou_ign >= NEGATIVE_IOU / 2] = -1
        labels[_centres_inside(grid.boxes, ignore)] = -1
    if len(people):
        iou = iou_matrix(grid.boxes, people)
        best = iou.argmax(axis=1)
        best_iou = iou[np.arange(k), best]
        labels[(best_iou >= NEGATIVE_IOU) & (best_iou < POSITIVE_IOU)] = -1
        labels[_centres_inside(grid.boxes, people) & (best_iou < POSITIVE_IOU)] = -1
        pos = best_iou >= POSITIVE_IOU
        assigned[pos] = best[pos]
        for j, (x1, y1, x2, y2) in enumerate(people):
            h, w = y2 - y1, x2 - x1
            cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
            cand: list[tuple[float, int]] = []
            for off, g, sizes, stride in zip(
                grid.layer_offsets, grid.grids, grid.sizes, grid.strides, strict=True
            ):
                col = min(int(cx // stride), g - 1)
                row = min(int(cy // stride), g - 1)
                base = off + (row * g + col) * len(sizes)
                cand += [(float(s), base + a) for a, s in enumerate(_shape_iou(h, w, sizes))]
            cand.sort(reverse=True)
            for rank, (s, idx) in enumerate(cand):
                if rank == 0 or s >= SHAPE_IOU:
                    assigned[idx] = j
        pos = assigned >= 0
        labels[pos] = 1
        targets[pos] = encode(people[assigned[pos]], grid.boxes[pos])
    return labels, targets


def _centres_inside(
    anchors: npt.NDArray[np.float64], boxes: npt.NDArray[np.float64]
) -> npt.NDArray[np.bool_]:
    cx = (anchors[:, 0] + anchors[:, 2])[:, None] / 2
    cy = (anchors[:, 1] + anchors[:, 3])[:, None] / 2
    inside = (
        (cx >= boxes[None, :, 0])
        & (cx <= boxes[None, :, 2])
        & (cy >= boxes[None, :, 1])
        & (cy <= boxes[None, :, 3])
    )
    return np.asarray(inside.any(axis=1))


def decode(enc: Tensor, anchors: Tensor) -> Tensor:
    """(ty, tx, th, tw) relative to anchors (x1, y1, x2, y2) → boxes (x1, y1, x2, y2): ``encode``
    inverted, in torch so that a loss on the boxes reaches the encodings."""
    sy, sx, sh, sw = BOX_CODER_SCALES
    ah, aw = anchors[:, 3] - anchors[:, 1], anchors[:, 2] - anchors[:, 0]
    ay, ax = (anchors[:, 1] + anchors[:, 3]) / 2, (anchors[:, 0] + anchors[:, 2]) / 2
    cy, cx = enc[:, 0] / sy * ah + ay, enc[:, 1] / sx * aw + ax
    # exp of a wild early prediction must not overflow to inf (and the loss to NaN).
    h = torch.exp(torch.clamp(enc[:, 2] / sh, max=4.0)) * ah
    w = torch.exp(torch.clamp(enc[:, 3] / sw, max=4.0)) * aw
    return torch.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], dim=1)


def giou_loss(pred: Tensor, target: Tensor) -> Tensor:
    """Per pair of (x1, y1, x2, y2) boxes, 1 - generalised IoU (Rezatofighi et al. 2019): the IoU
    the detector is scored by, with a gradient even where the boxes do not overlap."""
    lt, rb = torch.maximum(pred[:, :2], target[:, :2]), torch.minimum(pred[:, 2:], target[:, 2:])
    inter = (rb - lt).clamp(min=0).prod(dim=1)
    area_p = (pred[:, 2:] - pred[:, :2]).prod(dim=1)
    area_t = (target[:, 2:] - target[:, :2]).prod(dim=1)
    union = area_p + area_t - inter
    hull = (torch.maximum(pred[:, 2:], target[:, 2:]) - torch.minimum(pred[:, :2], target[:, :2])).prod(dim=1)
    iou = inter / union.clamp(min=1e-6)
    return 1 - iou + (hull - union) / hull.clamp(min=1e-6)


@dataclass(frozen=True, slots=True)
class LossParts:
    total: Tensor
    cls: Tensor
    box: Tensor
    positives: int


def ssd_loss(
    box_pred: Tensor,
    logits: Tensor,
    labels: Tensor,
    targets: Tensor,
    gamma: float = 2.0,
    alpha: float = 0.25,
    anchors: Tensor | None = None,
    giou_weight: float = 0.0,
) -> LossParts:
    """Sigmoid focal loss on the person logit over all anchors not left out, plus smooth L1 on the
    positives' encodings, plus ``giou_weight`` times 1 - GIoU of their decoded boxes (``anchors``:
    the grid's boxes, needed then); all per positive (at least one per image, so empty crops still
    count)."""
    valid = labels >= 0
    pos = labels == 1
    n_pos = int(pos.sum())
    norm = float(max(n_pos, labels.shape[0]))
    x = logits[..., 1][valid]
    y = pos[valid].to(x.dtype)
    p = torch.sigmoid(x)
    ce = nnf.binary_cross_entropy_with_logits(x, y, reduction="none")
    p_t = p * y + (1 - p) * (1 - y)
    a_t = alpha * y + (1 - alpha) * (1 - y)
    cls = (a_t * ce * (1 - p_t) ** gamma).sum() / norm
    if n_pos:
        box = nnf.smooth_l1_loss(box_pred[pos], targets[pos], beta=1.0, reduction="sum") / norm
        if giou_weight:
            if anchors is None:
                raise ValueError("a GIoU term needs the anchors")
            a = anchors.expand(labels.shape[0], -1, -1)[pos]
            pair = giou_loss(decode(box_pred[pos], a), decode(targets[pos], a))
            box = box + giou_weight * pair.sum() / norm
    else:
        box = box_pred.sum() * 0.0
    return LossParts(cls + box, cls.detach(), box.detach(), n_pos)
