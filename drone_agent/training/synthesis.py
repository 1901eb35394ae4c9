"""Copy-paste synthesis: real people, tightly masked, pasted into land backgrounds at drone scale.

A pasted person must look like one filmed there, or the network learns the paste instead of the
person: the mask follows the body (an RGBA cut-out's alpha, or GrabCut inside a labelled box, not
an ellipse that carries a halo of sea or sand), ground-level cut-outs are foreshortened for the
drone's view angle, each casts a soft shadow in one sun direction per crop, and the patch gets the
background's sharpness and sensor noise. Its box is computed from where it was pasted: the box of
its mask, or (``PasteConfig.label``) its own labelled box carried along, as the annotators of the
data it is judged on draw boxes.

Images are RGB uint8; masks float32 0..1; boxes (x1, y1, x2, y2) pixels.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt

from drone_agent.vision.detectors.nms import iou_matrix

Image = npt.NDArray[np.uint8]
Mask = npt.NDArray[np.float32]
FloatArray = npt.NDArray[np.float64]


@dataclass(slots=True)
class PersonPatch:
    image: Image
    """RGB with its true proportions, the person plus a margin."""
    mask: Mask
    """The person's silhouette, 0..1, the size of ``image``."""
    upright: bool
    """A ground-level photograph (foreshortened when pasted) rather than a view from above."""
    box: tuple[float, float, float, float] | None = None
    """The person's box as an annotator drew it, patch pixels; None for a cut-out, whose box is
    its mask's widened the way annotators widen theirs (``ANNOTATOR_PAD``)."""


@dataclass(frozen=True, slots=True)
class PasteConfig:
    count: tuple[int, int] = (1, 6)
    height: tuple[float, float] = (8.0, 60.0)
    """Height of a pasted person's box, crop pixels (log-uniform)."""
    foreshorten: tuple[float, float] = (0.3, 1.0)
    """Share of an upright person's height seen from above (0.3: about 90 degrees down, 1.0: 30)."""
    shadow_prob: float = 0.7
    shadow_length: tuple[float, float] = (0.2, 0.9)
    """Shadow offset as a share of the person's height."""
    shadow_strength: tuple[float, float] = (0.25, 0.55)
    """How much the shadow darkens the ground."""
    max_blur_sigma: float = 1.2
    max_upscale: float = 1.5
    """A patch is never enlarged beyond this."""
    label: Literal["mask", "annotated"] = "mask"
    """A pasted person's box: the box of its mask ("mask"), or as the data sets' annotators draw
    one ("annotated", ``PersonPatch.box``). Annotators' boxes of people seen from the air are
    looser than the body: on Manipal's and TinyPerson's training frames the labelled box is a
    median 1.27-1.31 times as tall and 1.14-1.36 times as wide as GrabCut's mask of the person, and a
    model taught mask boxes draws boxes 0.88 times as tall as the labels it is judged by."""
    group: float = 0.0
    """Chance that a person after the first is pasted beside one already pasted, at about its size:
    people walk in pairs and groups, and a model that only ever saw them apart draws one box round
    two (0: every person on its own, as all recipes before land-groups)."""


GROUP_GAP = (0.5, 1.1)
"""A grouped person's centre lies this many half-widths of the two boxes beside its neighbour's."""
GROUP_MAX_IOU = 0.3
"""Grouped people may overlap their neighbours this much (one in front of the other), never the
labelled people of the crop."""


ANNOTATOR_PAD = (0.1, 1.0)
"""Each side of a cut-out's mask box is widened by max(0.1 of the box, 1 px) (pasted pixels): an
annotator's box takes in the blurred edge of a small person, a pixel or two, and some margin."""


def annotated_box(tight: tuple[int, int, int, int]) -> tuple[float, float, float, float]:
    """A mask's box widened by ``ANNOTATOR_PAD``."""
    share, least = ANNOTATOR_PAD
    px = max(least, share * (tight[2] - tight[0]))
    py = max(least, share * (tight[3] - tight[1]))
    return (tight[0] - px, tight[1] - py, tight[2] + px, tight[3] + py)


def tight_mask(image: Image, box: tuple[float, float, float, float], iterations: int = 3) -> Mask | None:
    """GrabCut initialised with the box (the margin around it is background): the person's mask,
    or None where it fails (the colour models cannot tell the person from the ground)."""
    h, w = image.shape[:2]
    x1, y1 = max(1, math.floor(box[0])), max(1, math.floor(box[1]))
    x2, y2 = min(w - 1, math.ceil(box[2])), min(h - 1, math.ceil(box[3]))
    if x2 - x1 < 3 or y2 - y1 < 6:
        return None
    # GrabCut's colour models need pixels: small people are cut at 3x.
    k = max(1, math.ceil(48 / (y2 - y1)))
    big = cv2.resize(image, (w * k, h * k), interpolation=cv2.INTER_CUBIC) if k > 1 else image
    mask = np.zeros(big.shape[:2], np.uint8)
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    rect = (x1 * k, y1 * k, (x2 - x1) * k, (y2 - y1) * k)
    try:
        cv2.grabCut(
            cv2.cvtColor(big, cv2.COLOR_RGB2BGR), mask, rect, bgd, fgd, iterations, cv2.GC_INIT_WITH_RECT
        )
    except cv2.error:
        return None
    fg = ((mask == cv2.GC_FGD) | (mask == cv2.GC_PR_FGD)).astype(np.uint8)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
    if n < 2:
        return None
    fg = (lab == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))).astype(np.float32)
    inside = fg[rect[1] : rect[1] + rect[3], rect[0] : rect[0] + rect[2]].mean()
    # A body fills 25-80 % of its box; outside that GrabCut took the ground or lost the person.
    if not 0.2 <= inside <= 0.85:
        return None
    small = cv2.resize(fg, (w, h), interpolation=cv2.INTER_AREA) if k > 1 else fg
    return np.asarray(small, dtype=np.float32)


def patches_from_boxes(
    image: Image,
    boxes: FloatArray,
    x_stretch: float = 1.0,
    min_height: float = 14.0,
    margin: float = 0.3,
) -> list[PersonPatch]:
    """The clearly visible labelled people of one image, un-stretched, each with its GrabCut mask."""
    out: list[PersonPatch] = []
    ih, iw = image.shape[:2]
    for x1, y1, x2, y2 in boxes:
        h, w = y2 - y1, x2 - x1
        if h < min_height or w < 3 or x1 < 1 or y1 < 1 or x2 > iw - 1 or y2 > ih - 1:
            continue
        mx, my = margin * w + 2, margin * h + 2
        a, b = int(max(0, x1 - mx)), int(max(0, y1 - my))
        c, d = int(min(iw, math.ceil(x2 + mx))), int(min(ih, math.ceil(y2 + my)))
        cut = image[b:d, a:c]
        if x_stretch != 1.0:
            cut = np.asarray(
                cv2.resize(cut, (max(2, round(cut.shape[1] * x_stretch)), cut.shape[0])), np.uint8
            )
        patch = np.ascontiguousarray(cut, dtype=np.uint8)
        label = ((x1 - a) * x_stretch, y1 - b, (x2 - a) * x_stretch, y2 - b)
        mask = tight_mask(patch, label)
        if mask is not None:
            out.append(PersonPatch(patch, mask, upright=False, box=label))
    return out


def load_cutouts(folder: Path) -> list[PersonPatch]:
    """person_cutouts: RGBA PNGs cut along COCO polygons, ground-level, so foreshortened when pasted."""
    names = [e["file"] for e in json.loads((folder / "cutouts.json").read_text())["cutouts"]]
    out = []
    for name in names:
        rgba = cv2.imread(str(folder / name), cv2.IMREAD_UNCHANGED)
        if rgba is None or rgba.ndim != 3 or rgba.shape[2] != 4:
            raise OSError(f"cannot read {folder / name} as RGBA")
        rgb = np.ascontiguousarray(cv2.cvtColor(rgba[..., :3], cv2.COLOR_BGR2RGB), dtype=np.uint8)
        out.append(PersonPatch(rgb, (rgba[..., 3] / 255.0).astype(np.float32), upright=True))
    return out


def mask_box(mask: Mask, threshold: float = 0.5) -> tuple[int, int, int, int] | None:
    """Bounding box (x1, y1, x2, y2), exclusive ends, of the pixels at least ``threshold``."""
    ys, xs = np.nonzero(mask >= threshold)
    if len(ys) == 0:
        return None
    return int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1


def noise_sigma(gray: npt.NDArray[np.float32]) -> float:
    """Sensor noise of a background: the robust spread of what a 3x3 median removes."""
    resid = gray - cv2.medianBlur(gray, 3)
    return float(1.4826 * np.median(np.abs(resid - np.median(resid))))


def _sharpness(gray: npt.NDArray[np.float32], where: npt.NDArray[np.bool_] | None = None) -> float:
    lap = cv2.Laplacian(gray, cv2.CV_32F)
    return float(np.std(lap[where] if where is not None else lap))


def match_blur(patch: Image, mask: Mask, background: Image, max_sigma: float) -> Image:
    """Blur the patch (never sharpen) until its edges are no crisper than the background's."""
    target = _sharpness(cv2.cvtColor(background, cv2.COLOR_RGB2GRAY).astype(np.float32))
    inside = mask >= 0.5
    if inside.sum() < 4:
        return patch
    best = patch
    for sigma in (0.4, 0.7, 1.0, 1.4, 2.0):
        if (
            sigma > max_sigma
            or _sharpness(cv2.cvtColor(best, cv2.COLOR_RGB2GRAY).astype(np.float32), inside) <= target
        ):
            break
        best = np.asarray(cv2.GaussianBlur(patch, (0, 0), sigma), dtype=np.uint8)
    return best


def _resized(p: PersonPatch, width: int, height: int) -> tuple[Image, Mask]:
    k_interp = cv2.INTER_AREA if height < p.image.shape[0] else cv2.INTER_LINEAR
    img = np.asarray(cv2.resize(p.image, (width, height), interpolation=k_interp), dtype=np.uint8)
    mask = np.asarray(cv2.resize(p.mask, (width, height), interpolation=k_interp), dtype=np.float32)
    return img, mask


def _overlaps(box: tuple[float, float, float, float], others: list[list[float]] | FloatArray) -> bool:
    return any(box[0] < o[2] and o[0] < box[2] and box[1] < o[3] and o[1] < box[3] for o in others)


def _label_in_patch(
    p: PersonPatch, tight: tuple[int, int, int, int], label: str, hw: tuple[int, int]
) -> tuple[float, float, float, float]:
    """The pasted person's box in the pixels of its resized patch (``hw``; it may reach past the
    patch's edge), by ``PasteConfig.label``."""
    if label == "mask":
        return tight
    if p.box is None:
        return annotated_box(tight)
    ky, kx = hw[0] / p.image.shape[0], hw[1] / p.image.shape[1]
    x1, y1, x2, y2 = p.box
    return (x1 * kx, y1 * ky, x2 * kx, y2 * ky)


def paste_people(
    img: Image,
    patches: list[PersonPatch],
    rng: np.random.Generator,
    cfg: PasteConfig,
    avoid: FloatArray | None = None,
    weights: npt.NDArray[np.float64] | None = None,
) -> FloatArray:
    """Paste 1..n people into ``img`` (in place), away from ``avoid`` and each other; their boxes.
    ``weights``: the chance of each patch being drawn (uniform if None)."""
    if not patches:
        return np.zeros((0, 4))
    side_h, side_w = img.shape[:2]
    n = int(rng.integers(cfg.count[0], cfg.count[1] + 1))
    # One view angle and one sun per crop: every person in it is seen and lit the same way.
    squash = float(rng.uniform(*cfg.foreshorten))
    sun = float(rng.uniform(0, 2 * math.pi))
    shadow = rng.random() < cfg.shadow_prob
    shadow_len = float(rng.uniform(*cfg.shadow_length))
    shadow_k = float(rng.uniform(*cfg.shadow_strength))
    gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).astype(np.float32)
    sigma_n = noise_sigma(gray)
    real: list[list[float]] = [list(map(float, b)) for b in (avoid if avoid is not None else [])]
    out: list[list[float]] = []
    heights: list[float] = []
    for _ in range(n):
        p = patches[int(rng.choice(len(patches), p=weights))]
        full = mask_box(p.mask)
        if full is None:
            continue
        body_h = full[3] - full[1]
        beside = int(rng.integers(len(out))) if out and cfg.group and rng.random() < cfg.group else None
        if beside is None:
            target_h = math.exp(rng.uniform(math.log(cfg.height[0]), math.log(cfg.height[1])))
        else:
            target_h = heights[beside] * float(rng.uniform(0.85, 1.15))
        # Enlarged much, a small person becomes a blur no camera makes.
        target_h = min(target_h, cfg.max_upscale * body_h * (squash if p.upright else 1.0))
        ky = target_h / body_h
        kx = ky / squash if p.upright else ky * float(rng.uniform(0.85, 1.15))
        ph, pw = max(2, round(p.image.shape[0] * ky)), max(2, round(p.image.shape[1] * kx))
        pad = math.ceil(shadow_len * target_h) + 2 if shadow else 0
        if ph + 2 * pad >= side_h or pw + 2 * pad >= side_w:
            continue
        patch, mask = _resized(p, pw, ph)
        tight = mask_box(mask)
        if tight is None or tight[3] - tight[1] < 3 or tight[2] - tight[0] < 2:
            continue
        label = _label_in_patch(p, tight, cfg.label, (ph, pw))
        for _try in range(6):
            if beside is None:
                x = int(rng.integers(pad, side_w - pw - pad + 1))
                y = int(rng.integers(pad, side_h - ph - pad + 1))
            else:
                x, y = _beside(out[beside], label, rng)
                if not (pad <= x <= side_w - pw - pad and pad <= y <= side_h - ph - pad):
                    continue
            box = (
                max(0.0, x + label[0]),
                max(0.0, y + label[1]),
                min(float(side_w), x + label[2]),
                min(float(side_h), y + label[3]),
            )
            if beside is None and not _overlaps(box, real + out):
                break
            if beside is not None and not _overlaps(box, real) and _max_iou(box, out) <= GROUP_MAX_IOU:
                break
        else:
            continue
        region = img[y : y + ph, x : x + pw]
        if shadow:
            dx, dy = shadow_len * target_h * math.cos(sun), shadow_len * target_h * math.sin(sun)
            m = np.array([[1.0, 0.0, pad + dx], [0.0, 1.0, pad + dy]], np.float32)
            s = cv2.warpAffine(mask, m, (pw + 2 * pad, ph + 2 * pad))
            s = cv2.GaussianBlur(s, (0, 0), max(0.5, target_h / 20))
            ground = img[y - pad : y + ph + pad, x - pad : x + pw + pad].astype(np.float32)
            img[y - pad : y + ph + pad, x - pad : x + pw + pad] = np.clip(
                ground * (1 - shadow_k * s[..., None]), 0, 255
            ).astype(np.uint8)
            region = img[y : y + ph, x : x + pw]
        person = match_blur(patch, mask, region, cfg.max_blur_sigma).astype(np.float32)
        # Lit like the ground around it (partly: clothing may well be darker or lighter).
        inside = mask >= 0.5
        gain = float(np.clip((region.mean() + 1) / (person[inside].mean() + 1), 0.5, 2.0) ** 0.3)
        noisy = person * gain + rng.normal(0, sigma_n, person.shape)
        a = mask[..., None]
        img[y : y + ph, x : x + pw] = np.clip(region.astype(np.float32) * (1 - a) + noisy * a, 0, 255).astype(
            np.uint8
        )
        out.append(list(box))
        heights.append(target_h)
    return np.asarray(out, dtype=np.float64).reshape(-1, 4)


def _beside(
    neighbour: list[float], label: tuple[float, float, float, float], rng: np.random.Generator
) -> tuple[int, int]:
    """Where a patch goes (its top-left corner) so that its person (``label``, patch pixels) stands
    left or right of ``neighbour`` (crop pixels), about level with it."""
    nw, nh = neighbour[2] - neighbour[0], neighbour[3] - neighbour[1]
    lw = label[2] - label[0]
    side = 1.0 if rng.random() < 0.5 else -1.0
    cx = (neighbour[0] + neighbour[2]) / 2 + side * float(rng.uniform(*GROUP_GAP)) * (nw + lw) / 2
    cy = (neighbour[1] + neighbour[3]) / 2 + float(rng.uniform(-0.35, 0.35)) * nh
    return round(cx - (label[0] + label[2]) / 2), round(cy - (label[1] + label[3]) / 2)


def _max_iou(box: tuple[float, float, float, float], others: list[list[float]]) -> float:
    return float(iou_matrix(np.asarray([box]), np.asarray(others)).max()) if others else 0.0
