"""Training samples for the aerial SSD: multi-scale crops of land and sea footage, with copy-paste.

The mix is set by ``AugmentConfig``: land (aerial_land's Manipal frames, its HERIDAL crops, AU-AIR)
is drawn at least as often as TinyPerson's beaches, which the earlier runs overfitted. Land crops
taken away from the labelled people are the hard negatives, and real people are pasted into land
backgrounds (``synthesis``). HERIDAL crops may show an unlabelled second person, so their
background is never called background: they give positives only.

Everything is numpy/OpenCV and driven by one ``numpy.random.Generator``, so a seed fixes the whole
stream of crops. Boxes are (x1, y1, x2, y2) pixels throughout. The scene groups that judge the run
(``splits``) are never loaded here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from drone_agent.training.splits import is_held_out
from drone_agent.training.synthesis import (
    PasteConfig,
    PersonPatch,
    load_cutouts,
    paste_people,
    patches_from_boxes,
)
from drone_agent.training.unlabelled import unlabelled_in
from drone_agent.vision.evaluate import LabelledImage, load_dataset

FloatArray = npt.NDArray[np.float64]
Image = npt.NDArray[np.uint8]

TP_UNSTRETCH_X = 16.0 / 9.0
"""TinyPerson frames were stored 640x640 from 16:9 video: widen by 16/9 to undo the squash."""

KINDS = ("tp", "mp", "au", "hr")
"""TinyPerson (sea), Manipal (land, 1280x720), AU-AIR (land, mostly empty), HERIDAL crops (nadir)."""


@dataclass(frozen=True, slots=True)
class AugmentConfig:
    crop: int = 256
    """Side of the square training crop, network pixels (a multiple of 16; 256 costs 0.64 of 320)."""
    shares: tuple[float, float, float, float] = (0.3, 0.35, 0.25, 0.1)
    """How often each of ``KINDS`` is drawn (renormalised over the kinds present): land 0.7, sea 0.3."""
    tp_scale: tuple[float, float] = (1.0, 3.0)
    """Log-uniform zoom of the (un-stretched) TinyPerson frames: median person 9 px becomes 9-28 px."""
    mp_scale: tuple[float, float] = (0.6, 2.0)
    """Zoom of the Manipal frames (median person 21 px becomes 13-42 px)."""
    au_scale: tuple[float, float] = (0.5, 1.5)
    hr_scale: tuple[float, float] = (0.25, 0.64)
    """Zoom of the HERIDAL crops from their original resolution (``HR_SCALE`` is 1280x720)."""
    person_focus: float = 0.6
    """Chance that a crop of a frame with people is centred near one rather than kept clear of them."""
    paste_prob: float = 0.5
    """Chance that a land crop (Manipal, AU-AIR) gets real people pasted into it."""
    paste: PasteConfig = field(default_factory=PasteConfig)
    patch_shares: tuple[float, float, float] = (0.35, 0.4, 0.25)
    """How often each of ``PATCH_GROUPS`` is pasted, whatever the group's size."""
    min_height: float = 8.0
    """Boxes shorter than this (network pixels) are ignored: neither person nor background."""
    min_visible: float = 0.6
    """Boxes cut by the crop to less than this share of their area are ignored."""
    flip: bool = True
    colour: bool = True
    jpeg_prob: float = 0.3
    """Chance of re-encoding the crop as JPEG (quality 50-95), as the drone's stream is."""
    hard_focus: float = 0.0
    """Chance that a people-free land crop is centred on one of its frame's hard negatives
    (``hard_negatives``: where the starting model saw a person that is not there), if it has any."""
    hard_min_score: float = 0.3
    """The starting model's score from which a spot counts as a hard negative."""
    reviewed: bool = False
    """Treat the people the labels miss (``unlabelled``) as ignore regions, mine no hard negative on
    them, and leave out of the hold-out the empty frames that show one."""


# The false-alarm limit on empty land frames sets the threshold, and with it the recall: as
# small-land, with more people-free land (AU-AIR crops, fewer of them pasted into) and less sea.
LAND_NEGATIVES = AugmentConfig(
    shares=(0.1, 0.35, 0.4, 0.15),
    paste_prob=0.5,
    paste=PasteConfig(count=(2, 8), height=(8.0, 48.0)),
    patch_shares=(0.45, 0.4, 0.15),
)
ANNOTATED = replace(LAND_NEGATIVES.paste, label="annotated")

RECIPES: dict[str, AugmentConfig] = {
    "land1": AugmentConfig(),
    # For continuing from land1: more land and HERIDAL, less sea; more, smaller pasted people
    # (8-48 px: people seen from 10-50 m at 1280x720), and mostly real ground-level cut-outs.
    "small-land": AugmentConfig(
        shares=(0.2, 0.4, 0.25, 0.15),
        paste_prob=0.7,
        paste=PasteConfig(count=(2, 8), height=(8.0, 48.0)),
        patch_shares=(0.45, 0.4, 0.15),
    ),
    "land-negatives": LAND_NEGATIVES,
    # As land-negatives on 320 px crops: each holds 1.56 times the ground, so more of what lies
    # around a person (and more empty ground) is seen per step.
    "land-negatives-320": replace(LAND_NEGATIVES, crop=320),
    # As land-negatives, with half the people-free land crops centred where the starting model
    # sees a person that is not there (``hard_negatives``; needs --init-from).
    "land-hard": replace(LAND_NEGATIVES, hard_focus=0.5),
    # As land-negatives, with pasted people boxed as the annotators box real ones (their own
    # labelled box, carried along; a cut-out's mask box widened): mask boxes taught the network
    # boxes 0.88 times as tall as the labels, which costs matches at IoU 0.5 on small people.
    "land-annotated": replace(LAND_NEGATIVES, paste=ANNOTATED),
    # land-annotated and land-hard together: boxes as annotated, false alarms as negatives.
    "land-annotated-hard": replace(LAND_NEGATIVES, paste=ANNOTATED, hard_focus=0.5),
    # As land-annotated-hard, with half the pasted people (after the first in a crop) beside
    # another: the model drew one box round two people walking together.
    "land-groups": replace(LAND_NEGATIVES, paste=replace(ANNOTATED, group=0.5), hard_focus=0.5),
    # As land-annotated-hard, with the people the labels miss neither called background nor mined
    # as hard negatives: about one in ten of land7's hard-negative spots was a real person.
    "land-reviewed": replace(LAND_NEGATIVES, paste=ANNOTATED, hard_focus=0.5, reviewed=True),
}
"""Named crop recipes for ``models train --recipe``; land1 made the first land model."""


@dataclass(slots=True)
class Source:
    image: Image
    """RGB, as stored."""
    boxes: FloatArray
    x_stretch: float
    """Multiply x by this to see the scene with its true proportions."""
    kind: str
    hard: FloatArray = field(default_factory=lambda: np.zeros((0, 4)))
    """Hard negatives (``hard_negatives.mine``): boxes away from every labelled person."""
    unlabelled: FloatArray = field(default_factory=lambda: np.zeros((0, 4)))
    """People in the frame that its labels miss (``unlabelled``), used by reviewed recipes."""


@dataclass(slots=True)
class Sample:
    image: Image
    """crop x crop x 3 RGB."""
    boxes: FloatArray
    """People to find."""
    ignore: FloatArray
    """Regions neither positive nor negative (too small, cut by the crop, maybe unlabelled)."""


@dataclass(slots=True)
class TrainingSet:
    sources: dict[str, list[Source]]
    patches: list[PersonPatch] = field(default_factory=list)
    patch_weights: FloatArray | None = None
    """Chance of drawing each patch (None: uniform)."""

    @property
    def images(self) -> int:
        return sum(len(v) for v in self.sources.values())

    @property
    def persons(self) -> int:
        return int(sum(len(s.boxes) for v in self.sources.values() for s in v))


PATCH_GROUPS = ("cutout", "land", "tp")
"""Which people are pasted: ground-level cut-outs, people cut from land footage, TinyPerson's."""


def kind_of(file_name: str) -> str:
    return file_name.split("_", 1)[0] if file_name.split("_", 1)[0] in KINDS else "au"


def decode(images: list[LabelledImage]) -> dict[str, list[Source]]:
    out: dict[str, list[Source]] = {k: [] for k in KINDS}
    for im in images:
        rgb = np.ascontiguousarray(cv2.cvtColor(im.read(), cv2.COLOR_BGR2RGB), dtype=np.uint8)
        kind = kind_of(im.file.name)
        stretch = TP_UNSTRETCH_X if kind == "tp" else 1.0
        out[kind].append(
            Source(rgb, im.persons.copy(), stretch, kind, unlabelled=unlabelled_in(im.file.name))
        )
    return out


def load_training_set(
    train_dir: Path,
    land_dir: Path | None = None,
    cutouts_dir: Path | None = None,
    limit: int = 0,
    tp_patches: int = 600,
    seed: int = 0,
    patch_shares: tuple[float, float, float] | None = None,
) -> TrainingSet:
    """Decode aerial_train and aerial_land (held-out scene groups left out) into memory (about 1.2
    GB), cut their people with GrabCut for copy-paste, and load the cut-outs."""
    images = load_dataset(train_dir) + (load_dataset(land_dir) if land_dir is not None else [])
    images = [im for im in images if not is_held_out(im.file.name)]
    if limit:
        # Keep every kind in a small run: every n-th image.
        step = max(1, len(images) // limit)
        images = images[::step][:limit]
    sources = decode(images)
    rng = np.random.default_rng(seed + 3)
    groups: dict[str, list[PersonPatch]] = {"cutout": [], "land": [], "tp": []}
    tp = sources["tp"]
    order = rng.permutation(len(tp))
    for i in order:
        if len(groups["tp"]) >= tp_patches:
            break
        groups["tp"] += patches_from_boxes(tp[i].image, tp[i].boxes, tp[i].x_stretch, min_height=16)
    for kind in ("mp", "au", "hr"):
        for s in sources[kind]:
            groups["land"] += patches_from_boxes(s.image, s.boxes, min_height=12)
    if cutouts_dir is not None:
        groups["cutout"] = load_cutouts(cutouts_dir)
    shares = patch_shares if patch_shares is not None else AugmentConfig().patch_shares
    patches, weights = weighted_patches(groups, dict(zip(PATCH_GROUPS, shares, strict=True)))
    return TrainingSet(sources, patches, weights)


def weighted_patches(
    groups: dict[str, list[PersonPatch]], shares: dict[str, float]
) -> tuple[list[PersonPatch], FloatArray | None]:
    """All patches, each group drawn with its share whatever its size."""
    present = {g: v for g, v in groups.items() if v and shares[g] > 0}
    if not present:
        return [], None
    total = sum(shares[g] for g in present)
    patches: list[PersonPatch] = []
    w: list[float] = []
    for g, v in present.items():
        patches += v
        w += [shares[g] / total / len(v)] * len(v)
    weights = np.asarray(w, dtype=np.float64)
    return patches, weights / weights.sum()


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def crop_source(
    s: Source,
    rng: np.random.Generator,
    crop: int,
    scale: float,
    focus: bool,
    clear: bool = False,
    hard: bool = False,
) -> tuple[Image, FloatArray, FloatArray]:
    """A crop x crop window of the source after un-stretching and zooming by ``scale``: near a
    person (``focus``), near a hard negative (``hard``), anywhere, or where no labelled person is
    (``clear``, when one is found). Returns it, its labelled people and its unlabelled ones."""
    ih, iw = s.image.shape[:2]
    sx, sy = scale * s.x_stretch, scale
    big_w, big_h = iw * sx, ih * sy
    scaled = s.boxes * np.array([sx, sy, sx, sy])
    centres = None
    if focus and len(s.boxes):
        centres = scaled
    elif hard and len(s.hard):
        centres = s.hard * np.array([sx, sy, sx, sy])
    if centres is not None:
        b = centres[rng.integers(len(centres))]
        x0 = (b[0] + b[2]) / 2 - rng.uniform(0.15, 0.85) * crop
        y0 = (b[1] + b[3]) / 2 - rng.uniform(0.15, 0.85) * crop
    else:
        for _ in range(8 if clear else 1):
            x0 = rng.uniform(0, max(big_w - crop, 0))
            y0 = rng.uniform(0, max(big_h - crop, 0))
            inside = (
                (scaled[:, 2] > x0)
                & (scaled[:, 0] < x0 + crop)
                & (scaled[:, 3] > y0)
                & (scaled[:, 1] < y0 + crop)
            )
            if not inside.any():
                break
    x0 = float(np.clip(x0, 0, max(big_w - crop, 0)))
    y0 = float(np.clip(y0, 0, max(big_h - crop, 0)))
    m = np.array([[sx, 0.0, -x0], [0.0, sy, -y0]])
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    img = cv2.warpAffine(s.image, m, (crop, crop), flags=interp, borderMode=cv2.BORDER_CONSTANT)
    shift = np.array([x0, y0, x0, y0])
    unlabelled = s.unlabelled * np.array([sx, sy, sx, sy]) - shift
    return np.asarray(img, dtype=np.uint8), (scaled - shift).reshape(-1, 4), unlabelled.reshape(-1, 4)


def heridal_mosaic(
    crops: list[Source], rng: np.random.Generator, side: int, scale: float
) -> tuple[Image, FloatArray, FloatArray]:
    """HERIDAL crops tiled into one square at ``scale``: their people, and the tiles as ignore
    regions (an unlabelled second person may stand in any of them)."""
    img = np.zeros((side, side, 3), np.uint8)
    boxes, ignore = [], []
    for gy in range(0, side, max(8, round(340 * scale))):
        for gx in range(0, side, max(8, round(340 * scale))):
            s = crops[int(rng.integers(len(crops)))]
            h, w = s.image.shape[:2]
            th, tw = max(2, round(h * scale)), max(2, round(w * scale))
            tile = cv2.resize(s.image, (tw, th), interpolation=cv2.INTER_AREA)
            ch, cw = min(th, side - gy), min(tw, side - gx)
            img[gy : gy + ch, gx : gx + cw] = tile[:ch, :cw]
            ignore.append([gx, gy, gx + cw, gy + ch])
            boxes += [list(b * scale + np.array([gx, gy, gx, gy])) for b in s.boxes]
    return img, np.asarray(boxes, np.float64).reshape(-1, 4), np.asarray(ignore, np.float64).reshape(-1, 4)


def jitter_colour(img: Image, rng: np.random.Generator) -> Image:
    """Brightness, contrast, saturation and hue jitter; now and then blur or sensor noise."""
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV).astype(np.float32)
    hsv[..., 0] = (hsv[..., 0] + rng.uniform(-6, 6)) % 180
    hsv[..., 1] *= rng.uniform(0.7, 1.3)
    hsv[..., 2] *= rng.uniform(0.6, 1.3)
    out = cv2.cvtColor(np.clip(hsv, 0, 255).astype(np.uint8), cv2.COLOR_HSV2RGB).astype(np.float32)
    c = rng.uniform(0.75, 1.25)
    out = (out - out.mean()) * c + out.mean()
    if rng.random() < 0.2:
        out = cv2.GaussianBlur(out, (0, 0), rng.uniform(0.4, 1.0))
    if rng.random() < 0.2:
        out = out + rng.normal(0, rng.uniform(2, 6), out.shape)
    return np.asarray(np.clip(out, 0, 255), dtype=np.uint8)


def jpeg(img: Image, quality: int) -> Image:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    back = cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else None
    if back is None:
        return img
    return np.ascontiguousarray(cv2.cvtColor(back, cv2.COLOR_BGR2RGB), dtype=np.uint8)


def split_boxes(boxes: FloatArray, side: int, cfg: AugmentConfig) -> tuple[FloatArray, FloatArray]:
    """Clip to the crop; (people to find, ignore regions)."""
    if len(boxes) == 0:
        return np.zeros((0, 4)), np.zeros((0, 4))
    area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    c = np.clip(boxes, 0, side)
    carea = np.clip(c[:, 2] - c[:, 0], 0, None) * np.clip(c[:, 3] - c[:, 1], 0, None)
    present = carea > 0
    vis = carea / np.maximum(area, 1e-9)
    h = c[:, 3] - c[:, 1]
    good = present & (vis >= cfg.min_visible) & (h >= cfg.min_height) & (c[:, 2] - c[:, 0] >= 2)
    return c[good], c[present & ~good]


def _flip(boxes: FloatArray, side: int) -> FloatArray:
    if len(boxes) == 0:
        return boxes
    return np.stack([side - boxes[:, 2], boxes[:, 1], side - boxes[:, 0], boxes[:, 3]], axis=1)


def make_sample(ts: TrainingSet, rng: np.random.Generator, cfg: AugmentConfig) -> Sample:
    side = cfg.crop
    kinds = [k for k in KINDS if ts.sources.get(k)]
    shares = np.array([cfg.shares[KINDS.index(k)] for k in kinds], dtype=np.float64)
    kind = kinds[int(rng.choice(len(kinds), p=shares / shares.sum()))]
    pool = ts.sources[kind]
    extra_ignore = np.zeros((0, 4))
    if kind == "hr":
        img, boxes, extra_ignore = heridal_mosaic(pool, rng, side, _log_uniform(rng, *cfg.hr_scale))
    else:
        s = pool[int(rng.integers(len(pool)))]
        lo, hi = {"tp": cfg.tp_scale, "mp": cfg.mp_scale, "au": cfg.au_scale}[kind]
        focus = bool(len(s.boxes)) and rng.random() < cfg.person_focus
        # The draw only where hard negatives are used, so that other recipes keep their crops.
        hard = not focus and cfg.hard_focus > 0 and bool(len(s.hard)) and rng.random() < cfg.hard_focus
        img, boxes, unlabelled = crop_source(
            s, rng, side, _log_uniform(rng, lo, hi), focus, clear=not (focus or hard), hard=hard
        )
        if cfg.reviewed:
            extra_ignore = unlabelled
        if kind != "tp" and rng.random() < cfg.paste_prob:
            img = img.copy()
            avoid = np.concatenate([boxes, extra_ignore])
            pasted = paste_people(img, ts.patches, rng, cfg.paste, avoid=avoid, weights=ts.patch_weights)
            boxes = np.concatenate([boxes, pasted])
    if cfg.flip and rng.random() < 0.5:
        img = np.ascontiguousarray(img[:, ::-1])
        boxes, extra_ignore = _flip(boxes, side), _flip(extra_ignore, side)
    if cfg.colour:
        img = jitter_colour(img, rng)
    if rng.random() < cfg.jpeg_prob:
        img = jpeg(img, int(rng.integers(50, 96)))
    keep, ignore = split_boxes(boxes, side, cfg)
    return Sample(img, keep, np.concatenate([ignore, extra_ignore]))
