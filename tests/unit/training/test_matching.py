"""Anchors for the aerial SSD and the matching of people to them (numpy), and the loss (PyTorch)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

import torch

from drone_agent.training.loss import AnchorGrid, decode, encode, giou_loss, match, ssd_loss
from drone_agent.training.train import AERIAL_ANCHORS
from drone_agent.vision.detectors.aerial_ssd import aerial_anchors, padded_input_hw
from drone_agent.vision.detectors.ssd import decode_boxes


def test_training_grid_is_the_inference_anchors() -> None:
    """The anchors the loss trains are the ones the detector decodes with, in the same order."""
    side = 160
    grid = AnchorGrid.build(AERIAL_ANCHORS, side)
    a = aerial_anchors(AERIAL_ANCHORS, (side, side)).astype(np.float64) * side
    np.testing.assert_allclose(grid.boxes, a[:, [1, 0, 3, 2]], atol=1e-3)
    assert len(a) == (20 * 20 + 10 * 10) * 3


def test_encode_then_decode_gives_the_box_back() -> None:
    grid = AnchorGrid.build(AERIAL_ANCHORS, 64)
    anchors = grid.boxes[:5]
    gt = anchors + np.array([1.5, -2.0, 3.0, 4.0])
    enc = encode(gt, anchors)
    norm = anchors[:, [1, 0, 3, 2]].astype(np.float32)
    dec = decode_boxes(enc, norm)
    np.testing.assert_allclose(dec[:, [1, 0, 3, 2]], gt, atol=1e-3)


def test_the_torch_decode_inverts_encode() -> None:
    """The GIoU term decodes in torch; it must agree with the coder the targets are made with."""
    anchors = AnchorGrid.build(AERIAL_ANCHORS, 64).boxes[:5]
    gt = anchors + np.array([1.5, -2.0, 3.0, 4.0])
    back = decode(torch.from_numpy(encode(gt, anchors)), torch.from_numpy(anchors.astype(np.float32)))
    np.testing.assert_allclose(back.numpy(), gt, atol=1e-3)


def test_giou_of_known_boxes() -> None:
    a = torch.tensor([[0.0, 0.0, 10.0, 10.0]] * 3)
    b = torch.tensor([[0.0, 0.0, 10.0, 10.0], [5.0, 0.0, 15.0, 10.0], [20.0, 0.0, 30.0, 10.0]])
    # identical: 0; half overlap: IoU 1/3, hull = union; apart by 10: IoU 0, hull 300 vs union 200.
    np.testing.assert_allclose(giou_loss(a, b).numpy(), [0.0, 2 / 3, 1 + 100 / 300], atol=1e-6)


def _one_person_batch() -> tuple[AnchorGrid, torch.Tensor, torch.Tensor]:
    grid = AnchorGrid.build(AERIAL_ANCHORS, 64)
    labels, targets = match(grid, np.array([[20.0, 18.0, 28.0, 36.0]]), np.zeros((0, 4)))
    return grid, torch.from_numpy(labels[None]), torch.from_numpy(targets[None])


def test_the_giou_term_pulls_boxes_onto_the_person() -> None:
    """Gradient steps on the GIoU term alone bring the positives' decoded boxes onto the person."""
    grid, labels, targets = _one_person_batch()
    anchors = torch.from_numpy(grid.boxes.astype(np.float32))
    pos = labels[0] == 1
    box = (targets + torch.tensor([3.0, -3.0, 1.0, -1.0])).requires_grad_(True)
    logits = torch.zeros(1, len(grid.boxes), 2)

    def mean_giou() -> float:
        pred, gt = decode(box.detach()[0][pos], anchors[pos]), decode(targets[0][pos], anchors[pos])
        return float((1 - giou_loss(pred, gt)).mean())

    start = mean_giou()
    opt = torch.optim.SGD([box], lr=5.0)
    for _ in range(50):
        plain = ssd_loss(box, logits, labels, targets, anchors=anchors)
        both = ssd_loss(box, logits, labels, targets, anchors=anchors, giou_weight=2.0)
        opt.zero_grad()
        (both.total - plain.total).backward()
        opt.step()
    assert start < 0.3 and mean_giou() > 0.6, (start, mean_giou())


def test_without_its_weight_the_giou_term_leaves_the_loss_as_it_was() -> None:
    grid, labels, targets = _one_person_batch()
    box = targets + 0.5
    logits = torch.zeros(1, len(grid.boxes), 2)
    anchors = torch.from_numpy(grid.boxes.astype(np.float32))
    old = ssd_loss(box, logits, labels, targets)
    assert float(ssd_loss(box, logits, labels, targets, anchors=anchors).total) == float(old.total)
    with_term = ssd_loss(box, logits, labels, targets, anchors=anchors, giou_weight=1.0)
    assert float(with_term.box) > float(old.box)
    with pytest.raises(ValueError, match="needs the anchors"):
        ssd_loss(box, logits, labels, targets, giou_weight=1.0)


def test_a_ten_pixel_person_gets_an_anchor_and_tiny_ones_are_not_background() -> None:
    grid = AnchorGrid.build(AERIAL_ANCHORS, 128)
    person = np.array([[61.0, 40.0, 66.0, 50.0]])  # 5 x 10 px: overlaps no anchor by IoU 0.5
    tiny = np.array([[10.0, 100.0, 12.0, 104.0]])
    labels, _ = match(grid, person, tiny)
    pos = np.flatnonzero(labels == 1)
    assert pos.size >= 1
    cx = (grid.boxes[pos, 0] + grid.boxes[pos, 2]) / 2
    assert np.all(np.abs(cx - 63.5) <= 8)
    near_tiny = (
        (grid.boxes[:, 0] < 12)
        & (grid.boxes[:, 2] > 10)
        & (grid.boxes[:, 1] < 104)
        & (grid.boxes[:, 3] > 100)
    )
    centre_in_tiny = (np.abs((grid.boxes[:, 0] + grid.boxes[:, 2]) / 2 - 11) < 2) & (
        np.abs((grid.boxes[:, 1] + grid.boxes[:, 3]) / 2 - 102) < 3
    )
    assert np.all(labels[near_tiny & centre_in_tiny] == -1)
    assert (labels == 0).sum() > 0.9 * len(labels)


def test_empty_crop_has_only_background_and_a_finite_loss() -> None:
    grid = AnchorGrid.build(AERIAL_ANCHORS, 64)
    labels, targets = match(grid, np.zeros((0, 4)), np.zeros((0, 4)))
    assert np.all(labels == 0) and not targets.any()
    k = len(labels)
    parts = ssd_loss(
        torch.zeros(1, k, 4),
        torch.zeros(1, k, 2),
        torch.from_numpy(labels[None]),
        torch.from_numpy(targets[None]),
    )
    assert parts.positives == 0 and torch.isfinite(parts.total)


def test_frames_are_padded_to_multiples_of_16() -> None:
    assert padded_input_hw((720, 1280), 1.0) == (720, 1280, 720, 1280)
    assert padded_input_hw((721, 1280), 1.0) == (721, 1280, 736, 1280)
    assert padded_input_hw((480, 640), 1.5) == (720, 960, 720, 960)
