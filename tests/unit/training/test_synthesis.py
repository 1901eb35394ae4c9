"""Copy-paste synthesis: tight masks, and boxes drawn from where the people were pasted."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from drone_agent.training.synthesis import (
    ANNOTATOR_PAD,
    GROUP_MAX_IOU,
    PasteConfig,
    PersonPatch,
    mask_box,
    noise_sigma,
    paste_people,
    patches_from_boxes,
    tight_mask,
)
from drone_agent.vision.detectors.nms import iou_matrix

RED = (230, 20, 20)


def figure(h: int = 60, w: int = 24) -> np.ndarray:
    """A person-like silhouette: a body and a round head, 1 inside, 0 outside."""
    m = np.zeros((h, w), np.float32)
    cv2.ellipse(m, (w // 2, h // 8), (w // 5, h // 9), 0, 0, 360, 1.0, -1)
    cv2.rectangle(m, (w // 5, h // 5), (w - w // 5, h - 1), 1.0, -1)
    return m


def red_cutout(h: int = 80, w: int = 32, pad: int = 6) -> PersonPatch:
    mask = np.pad(figure(h, w), pad)
    img = np.zeros((*mask.shape, 3), np.uint8)
    img[mask > 0] = RED
    return PersonPatch(img, mask, upright=True)


def red_pixels_boxes(img: np.ndarray) -> list[tuple[int, int, int, int]]:
    red = ((img[..., 0] > 150) & (img[..., 1] < 90)).astype(np.uint8)
    _, _, stats, _ = cv2.connectedComponentsWithStats(red, connectivity=8)
    return sorted((int(x), int(y), int(x + w), int(y + h)) for x, y, w, h, area in stats[1:] if area >= 3)


def test_pasted_boxes_are_the_pasted_people_drawn_back() -> None:
    """Red cut-outs on a grey field: every red blob found afterwards is one returned box."""
    cfg = PasteConfig(count=(4, 4), height=(14.0, 40.0), shadow_prob=1.0)
    for seed in range(5):
        img = np.full((256, 256, 3), 110, np.uint8)
        boxes = paste_people(img, [red_cutout()], np.random.default_rng(seed), cfg)
        assert 1 <= len(boxes) <= 4
        found = red_pixels_boxes(img)
        assert len(found) == len(boxes), (found, boxes)
        for b in sorted(map(tuple, boxes)):
            best = min(found, key=lambda f: sum(abs(f[i] - b[i]) for i in range(4)))
            assert max(abs(best[i] - b[i]) for i in range(4)) <= 1.0, (best, b)
        assert all(8 <= b[3] - b[1] <= 41 for b in boxes)


def test_grouped_people_stand_beside_each_other_and_are_all_boxed() -> None:
    """With ``group`` every person after the first is pasted next to one already there, about as
    tall, overlapping at most GROUP_MAX_IOU; every red pixel lies in a returned box."""
    cfg = PasteConfig(count=(4, 4), height=(14.0, 30.0), shadow_prob=0.0, group=1.0)
    apart = replace(cfg, group=0.0)
    near_grouped = near_apart = 0
    for seed in range(8):
        img = np.full((256, 256, 3), 110, np.uint8)
        boxes = paste_people(img, [red_cutout()], np.random.default_rng(seed), cfg)
        assert len(boxes) >= 2
        iou = iou_matrix(boxes, boxes)
        np.fill_diagonal(iou, 0.0)
        assert iou.max() <= GROUP_MAX_IOU + 1e-9
        heights = boxes[:, 3] - boxes[:, 1]
        assert heights.max() / heights.min() <= (1.15 / 0.85) ** 3 + 0.2
        red = (img[..., 0] > 150) & (img[..., 1] < 90)
        covered = np.zeros_like(red)
        for x1, y1, x2, y2 in boxes:
            covered[int(y1) : int(np.ceil(y2)) + 1, int(x1) : int(np.ceil(x2)) + 1] = True
        assert not (red & ~covered).any()
        near_grouped += _neighbours(boxes)
        near_apart += _neighbours(
            paste_people(
                np.full((256, 256, 3), 110, np.uint8), [red_cutout()], np.random.default_rng(seed), apart
            )
        )
    assert near_grouped >= 3 * 8 - 2 and near_apart < near_grouped / 2, (near_grouped, near_apart)


def _neighbours(boxes: np.ndarray) -> int:
    """People (after the first) whose centre is within 1.2 half-widths of the pair of some other's."""
    n = 0
    for i in range(1, len(boxes)):
        c = (boxes[:, :2] + boxes[:, 2:]) / 2
        w = boxes[:, 2] - boxes[:, 0]
        d = np.abs(c[:, 0] - c[i, 0]) / ((w + w[i]) / 2)
        dy = np.abs(c[:, 1] - c[i, 1]) / (boxes[:, 3] - boxes[:, 1])
        d[i] = np.inf
        n += bool(((d <= 1.2) & (dy <= 0.4)).any())
    return n


# What paste_people returned, and the generator's next draw, before ``group`` existed.
BEFORE_GROUPS = [
    (
        [
            [59.0, 56.2, 71.0, 89.8],
            [10.0, 61.5, 18.0, 79.5],
            [80.0, 62.4, 92.0, 93.6],
            [21.0, 13.4, 33.0, 44.6],
        ],
        0.229384,
    ),
    (
        [
            [43.0, 75.0, 53.0, 99.0],
            [63.0, 73.6, 75.0, 102.4],
            [83.0, 85.4, 92.0, 104.6],
            [53.9, 25.5, 67.1, 55.5],
        ],
        0.678953,
    ),
]


def test_without_groups_the_old_crops_come_out_unchanged() -> None:
    """``group`` 0 draws no extra random number: recipes made before it paste exactly as they did."""
    for seed, (boxes, after) in enumerate(BEFORE_GROUPS):
        rng = np.random.default_rng(seed)
        img = np.full((128, 128, 3), 110, np.uint8)
        got = paste_people(
            img, [red_cutout()], rng, PasteConfig(count=(4, 4), height=(14.0, 30.0), label="annotated")
        )
        assert got.round(2).tolist() == boxes and round(float(rng.random()), 6) == after


def test_shadows_darken_the_ground_outside_the_box() -> None:
    cfg = PasteConfig(count=(1, 1), height=(40.0, 40.0), shadow_prob=1.0, shadow_length=(0.8, 0.8))
    img = np.full((200, 200, 3), 120, np.uint8)
    (box,) = paste_people(img, [red_cutout()], np.random.default_rng(3), cfg)
    outside = np.ones(img.shape[:2], bool)
    x1, y1, x2, y2 = (int(v) for v in box)
    outside[y1:y2, x1:x2] = False
    assert (img[..., 2][outside] < 110).sum() > 40  # a shadow, not the person


def test_upright_cutouts_are_foreshortened() -> None:
    """Seen from above, a standing person's box is squatter than in a ground-level photo."""
    cut = red_cutout(80, 32)
    steep = PasteConfig(count=(1, 1), height=(30.0, 30.0), foreshorten=(0.4, 0.4), shadow_prob=0.0)
    (box,) = paste_people(np.full((200, 200, 3), 110, np.uint8), [cut], np.random.default_rng(0), steep)
    x1, y1, x2, y2 = mask_box(cut.mask) or (0, 0, 1, 1)
    upright = (y2 - y1) / (x2 - x1)
    aspect = (box[3] - box[1]) / (box[2] - box[0])
    assert abs(aspect / (0.4 * upright) - 1) < 0.15, (aspect, upright)


def test_people_are_not_pasted_over_the_ones_already_there() -> None:
    cfg = PasteConfig(count=(6, 6), height=(20.0, 30.0), shadow_prob=0.0)
    avoid = np.array([[0.0, 0.0, 128.0, 256.0]])
    img = np.full((256, 256, 3), 110, np.uint8)
    boxes = paste_people(img, [red_cutout()], np.random.default_rng(1), cfg, avoid=avoid)
    assert len(boxes) and (boxes[:, 0] >= 128).all()


def test_noise_is_matched_to_the_background() -> None:
    rng = np.random.default_rng(0)
    noisy = np.clip(rng.normal(110, 8, (200, 200, 3)), 0, 255).astype(np.uint8)
    cfg = PasteConfig(count=(1, 1), height=(50.0, 50.0), shadow_prob=0.0)
    (box,) = paste_people(noisy, [red_cutout()], rng, cfg)
    x1, y1, x2, y2 = (int(v) for v in box)
    body = noisy[y1 + 12 : y2 - 2, x1 + 4 : x2 - 4, 1].astype(np.float32)
    assert 0.5 * 8 < noise_sigma(body) < 2.0 * 8


def test_grabcut_keeps_the_person_and_drops_the_ground() -> None:
    rng = np.random.default_rng(0)
    img = np.clip(rng.normal((70, 120, 60), 10, (100, 60, 3)), 0, 255).astype(np.uint8)
    sil = np.zeros((100, 60), np.float32)
    sil[20:80, 18:42] = figure(60, 24)
    img[sil > 0] = (200, 60, 50)
    mask = tight_mask(img, (16.0, 18.0, 44.0, 82.0))
    assert mask is not None
    inter = float(((mask >= 0.5) & (sil > 0)).sum())
    union = float(((mask >= 0.5) | (sil > 0)).sum())
    assert inter / union > 0.8
    assert mask_box(mask) is not None


def test_patches_are_cut_only_where_grabcut_finds_a_person() -> None:
    flat = np.full((100, 100, 3), 90, np.uint8)  # nothing to tell apart from the ground
    assert patches_from_boxes(flat, np.array([[30.0, 20.0, 50.0, 70.0]])) == []


def pasted_twice(patch: PersonPatch, cfg: PasteConfig, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The same paste (same seed, same place) labelled by its mask and as annotated."""
    out = []
    for label in ("mask", "annotated"):
        canvas = np.full((256, 256, 3), 110, np.uint8)
        out.append(paste_people(canvas, [patch], np.random.default_rng(seed), replace(cfg, label=label)))
    return out[0], out[1]


def test_annotated_labels_widen_a_cutouts_mask_box_as_annotators_do() -> None:
    cfg = PasteConfig(count=(3, 3), height=(8.0, 40.0), shadow_prob=0.0)
    share, least = ANNOTATOR_PAD
    for seed in range(4):
        tight, annotated = pasted_twice(red_cutout(), cfg, seed)
        assert len(tight) == len(annotated) >= 1
        for t, a in zip(tight, annotated, strict=True):
            px, py = max(least, share * (t[2] - t[0])), max(least, share * (t[3] - t[1]))
            np.testing.assert_allclose(a, [t[0] - px, t[1] - py, t[2] + px, t[3] + py], atol=1e-9)


def test_annotated_labels_carry_a_cut_persons_own_box_along() -> None:
    """A person cut from a frame keeps its labelled box, scaled and moved with the patch."""
    mask = np.pad(figure(40, 16), 8)  # 56 x 32
    img = np.zeros((*mask.shape, 3), np.uint8)
    img[mask > 0] = RED
    body = mask_box(mask) or (0, 0, 1, 1)
    labelled = (body[0] - 3.0, body[1] - 5.0, body[2] + 3.0, body[3] + 4.0)  # looser, as annotators draw
    patch = PersonPatch(img, mask, upright=False, box=labelled)
    cfg = PasteConfig(count=(1, 1), height=(30.0, 30.0), shadow_prob=0.0)
    (t,), (a,) = pasted_twice(patch, cfg, 2)
    ky = round(56 * 30.0 / (body[3] - body[1])) / 56
    assert abs((t[1] - a[1]) - 5 * ky) <= 1.0 and abs((a[3] - t[3]) - 4 * ky) <= 1.0, (t, a)
    assert 3 * 0.85 * ky - 1 <= t[0] - a[0] <= 3 * 1.15 * ky + 1, (t, a)
    assert 3 * 0.85 * ky - 1 <= a[2] - t[2] <= 3 * 1.15 * ky + 1, (t, a)


def test_cut_people_keep_their_labelled_box() -> None:
    rng = np.random.default_rng(0)
    img = np.clip(rng.normal((70, 120, 60), 10, (100, 60, 3)), 0, 255).astype(np.uint8)
    img[20:80, 18:42][figure(60, 24) > 0] = (200, 60, 50)
    (p,) = patches_from_boxes(img, np.array([[16.0, 18.0, 44.0, 82.0]]))
    assert p.box is not None
    x1, y1, x2, y2 = p.box
    assert abs((x2 - x1) - 28.0) < 1e-6 and abs((y2 - y1) - 64.0) < 1e-6
    assert p.image.shape[0] > y2 and p.image.shape[1] > x2
