"""Training samples for the aerial SSD: native-scale crops, un-stretched, augmented, with copy-paste.

Everything is numpy/OpenCV and driven by one ``numpy.random.Generator``, so a seed fixes the
whole stream of crops. Boxes are (x1, y1, x2, y2) pixels throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from drone_agent.vision.evaluate import LabelledImage, load_dataset

FloatArray = npt.NDArray[np.float64]
Image = npt.NDArray[np.uint8]

TP_UNSTRETCH_X = 16.0 / 9.0
"""TinyPerson frames were stored 640x640 from 16:9 video: widen by 16/9 to undo the squash."""


@dataclass(frozen=True, slots=True)
class AugmentConfig:
    crop: int = 320
    """Side of the square training crop, network pixels (a multiple of 16)."""
    tp_scale: tuple[float, float] = (1.0, 3.0)
    """Log-uniform zoom of the (un-stretched) TinyPerson frames: median person 9 px becomes 9-28 px
    ((1.5, 5.0), 14-46 px, was tried and scored lower on aerial_dev: models/README.md)."""
    au_scale: tuple[float, float] = (0.5, 1.2)
    """Zoom of the AU-AIR frames (real 1280x720 drone frames, near native)."""
    au_fraction: float = 0.25
    """Share of crops taken from AU-AIR frames (mostly empty: the real negatives)."""
    texture_fraction: float = 0.0
    """Share of crops cut from scikit-image's photographs (brick, gravel, grass, coins, text...): the
    man-made and natural clutter that AU-AIR's 69 frames and TinyPerson's beaches lack. Needs
    scikit-image; 0 (the shipped run) loads none."""
    texture_scale: tuple[float, float] = (0.5, 2.0)
    paste_prob: float = 0.6
    """Chance that an AU-AIR or texture crop gets real people pasted into it."""
    paste_count: tuple[int, int] = (1, 6)
    paste_height: tuple[float, float] = (10.0, 56.0)
    """Height of pasted people, network pixels (log-uniform)."""
    paste_ellipse: float = 0.6
    """Semi-axes of the paste mask as a share of the box (0.5: inscribed). 0.6 carries a halo of the
    source's sea or sand along with each swimmer, a cue that real frames lack."""
    person_focus: float = 0.7
    """Chance that a TinyPerson crop is centred near a person rather than anywhere."""
    min_height: float = 8.0
    """Boxes shorter than this (network pixels) are ignored: neither person nor background."""
    min_visible: float = 0.6
    """Boxes cut by the crop to less than this share of their area are ignored."""
    flip: bool = True
    colour: bool = True


@dataclass(slots=True)
class Source:
    image: Image
    """RGB, as stored."""
    boxes: FloatArray
    x_stretch: float
    """Multiply x by this to see the scene with its true proportions."""
    kind: str


@dataclass(slots=True)
class Sample:
    image: Image
    """crop x crop x 3 RGB."""
    boxes: FloatArray
    """People to find."""
    ignore: FloatArray
    """Regions neither positive nor negative (too small, cut by the crop)."""


@dataclass(slots=True)
class PersonPatch:
    image: Image
    """RGB with its true proportions, the person plus a margin."""
    box: tuple[float, float, float, float]
    """The person within ``image``."""


@dataclass(slots=True)
class TrainingSet:
    tp: list[Source]
    au: list[Source]
    patches: list[PersonPatch] = field(default_factory=list)
    textures: list[Source] = field(default_factory=list)

    @property
    def images(self) -> int:
        return len(self.tp) + len(self.au)

    @property
    def persons(self) -> int:
        return int(sum(len(s.boxes) for s in self.tp + self.au))


TEXTURES = (
    "brick",
    "gravel",
    "grass",
    "coins",
    "page",
    "text",
    "moon",
    "clock",
    "coffee",
    "rocket",
    "chelsea",
    "immunohistochemistry",
)
"""scikit-image's bundled photographs without people in them (no download needed)."""


def texture_sources(min_side: int = 640) -> list[Source]:
    """The photographs as backgrounds, grey ones as RGB, mirrored out to at least ``min_side``."""
    try:
        import skimage.data
    except ModuleNotFoundError as e:
        raise ModuleNotFoundError(
            "the training backgrounds come from scikit-image: pip install scikit-image", name=e.name
        ) from e
    out = []
    for name in TEXTURES:
        img = np.asarray(getattr(skimage.data, name)(), dtype=np.uint8)
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        img = img[..., :3]
        ph, pw = max(0, min_side - img.shape[0]), max(0, min_side - img.shape[1])
        if ph or pw:
            img = np.pad(img, ((0, ph), (0, pw), (0, 0)), mode="symmetric")
        out.append(Source(np.ascontiguousarray(img), np.zeros((0, 4)), 1.0, "texture"))
    return out


def load_training_set(
    folder: Path, limit: int = 0, holdout_every: int = 0, textures: bool = False
) -> tuple[TrainingSet, TrainingSet | None]:
    """Decode aerial_train into memory (about 1 GB) and cut the person patches for copy-paste.

    With ``holdout_every`` n, every n-th image (in the set's order) goes to a second, held-out set
    with its own person patches, on which checkpoints are judged; it shares no image with training.
    """
    images = load_dataset(folder)
    if limit:
        # Keep both kinds in a small run: every n-th image.
        step = max(1, len(images) // limit)
        images = images[::step][:limit]
    tex = texture_sources() if textures else []
    if holdout_every > 1:
        held = [im for i, im in enumerate(images) if i % holdout_every == holdout_every - 1]
        train = [im for i, im in enumerate(images) if i % holdout_every != holdout_every - 1]
        return _decode(train, tex), _decode(held, [])
    return _decode(images, tex), None


def _decode(images: list[LabelledImage], textures: list[Source]) -> TrainingSet:
    tp: list[Source] = []
    au: list[Source] = []
    for im in images:
        bgr = cv2.imread(str(im.file), cv2.IMREAD_COLOR)
        if bgr is None:
            raise OSError(f"cannot read {im.file}")
        rgb = np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8)
        if im.file.name.startswith("tp_"):
            tp.append(Source(rgb, im.persons.copy(), TP_UNSTRETCH_X, "tp"))
        else:
            au.append(Source(rgb, im.persons.copy(), 1.0, "au"))
    return TrainingSet(tp, au, person_patches(tp + au), textures)


def person_patches(
    sources: list[Source], min_height: float = 16.0, margin: float = 0.25
) -> list[PersonPatch]:
    """Crops of the clearly visible people (at least ``min_height`` px tall), un-stretched."""
    out: list[PersonPatch] = []
    for s in sources:
        ih, iw = s.image.shape[:2]
        for x1, y1, x2, y2 in s.boxes:
            h, w = y2 - y1, x2 - x1
            if h < min_height or w < 3 or x1 < 1 or y1 < 1 or x2 > iw - 1 or y2 > ih - 1:
                continue
            mx, my = margin * w, margin * h
            a, b = int(max(0, x1 - mx)), int(max(0, y1 - my))
            c, d = int(min(iw, math.ceil(x2 + mx))), int(min(ih, math.ceil(y2 + my)))
            patch = s.image[b:d, a:c]
            fx = s.x_stretch
            pw = max(2, round(patch.shape[1] * fx))
            patch = np.asarray(
                cv2.resize(patch, (pw, patch.shape[0]), interpolation=cv2.INTER_LINEAR), dtype=np.uint8
            )
            out.append(PersonPatch(patch, ((x1 - a) * fx, y1 - b, (x2 - a) * fx, y2 - b)))
    return out


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def crop_source(
    s: Source, rng: np.random.Generator, crop: int, scale: float, focus: bool
) -> tuple[Image, FloatArray]:
    """A crop x crop window of the source after un-stretching and zooming by ``scale``."""
    ih, iw = s.image.shape[:2]
    sx, sy = scale * s.x_stretch, scale
    big_w, big_h = iw * sx, ih * sy
    if focus and len(s.boxes):
        b = s.boxes[rng.integers(len(s.boxes))]
        cx, cy = (b[0] + b[2]) / 2 * sx, (b[1] + b[3]) / 2 * sy
        x0 = cx - rng.uniform(0.15, 0.85) * crop
        y0 = cy - rng.uniform(0.15, 0.85) * crop
    else:
        x0 = rng.uniform(0, max(big_w - crop, 0))
        y0 = rng.uniform(0, max(big_h - crop, 0))
    x0 = float(np.clip(x0, 0, max(big_w - crop, 0)))
    y0 = float(np.clip(y0, 0, max(big_h - crop, 0)))
    m = np.array([[sx, 0.0, -x0], [0.0, sy, -y0]])
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    img = cv2.warpAffine(s.image, m, (crop, crop), flags=interp, borderMode=cv2.BORDER_CONSTANT)
    boxes = s.boxes * np.array([sx, sy, sx, sy]) - np.array([x0, y0, x0, y0])
    return np.asarray(img, dtype=np.uint8), boxes.reshape(-1, 4)


def paste_people(
    img: Image, patches: list[PersonPatch], rng: np.random.Generator, cfg: AugmentConfig
) -> FloatArray:
    """Blend real people into ``img`` (in place) with a feathered elliptical mask; their boxes."""
    if not patches:
        return np.zeros((0, 4))
    n = int(rng.integers(cfg.paste_count[0], cfg.paste_count[1] + 1))
    side = img.shape[0]
    boxes = []
    for _ in range(n):
        p = patches[int(rng.integers(len(patches)))]
        bx1, by1, bx2, by2 = p.box
        target_h = _log_uniform(rng, *cfg.paste_height)
        k = target_h / (by2 - by1)
        ph, pw = max(2, round(p.image.shape[0] * k)), max(2, round(p.image.shape[1] * k))
        if ph >= side or pw >= side:
            continue
        patch = cv2.resize(p.image, (pw, ph), interpolation=cv2.INTER_AREA if k < 1 else cv2.INTER_LINEAR)
        # The person, not their background, is pasted: a soft ellipse over the box.
        mask = np.zeros((ph, pw), np.float32)
        centre = (round((bx1 + bx2) / 2 * k), round((by1 + by2) / 2 * k))
        e = cfg.paste_ellipse
        axes = (max(1, round((bx2 - bx1) * k * e)), max(1, round((by2 - by1) * k * e)))
        cv2.ellipse(mask, centre, axes, 0, 0, 360, 1.0, -1)
        mask = cv2.GaussianBlur(mask, (0, 0), max(0.8, target_h / 12))[..., None]
        x = int(rng.integers(0, side - pw + 1))
        y = int(rng.integers(0, side - ph + 1))
        region = img[y : y + ph, x : x + pw].astype(np.float32)
        img[y : y + ph, x : x + pw] = (region * (1 - mask) + patch.astype(np.float32) * mask).astype(np.uint8)
        boxes.append([x + bx1 * k, y + by1 * k, x + bx2 * k, y + by2 * k])
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 4)


def tint(img: Image, rng: np.random.Generator) -> Image:
    """A random colour cast and level, so grey photographs pass for pavement, soil or grass."""
    gain = rng.uniform(0.5, 1.2, 3) * rng.uniform(0.6, 1.1)
    return np.asarray(np.clip(img.astype(np.float32) * gain + rng.uniform(-20, 30), 0, 255), dtype=np.uint8)


def jitter_colour(img: Image, rng: np.random.Generator) -> Image:
    """Brightness, contrast, saturation and hue jitter; now and then blur or sensor noise."""
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV).astype(np.float32)
    hsv[..., 0] = (hsv[..., 0] + rng.uniform(-6, 6)) % 180
    hsv[..., 1] *= rng.uniform(0.7, 1.3)
    hsv[..., 2] *= rng.uniform(0.7, 1.3)
    out = cv2.cvtColor(np.clip(hsv, 0, 255).astype(np.uint8), cv2.COLOR_HSV2RGB).astype(np.float32)
    c = rng.uniform(0.75, 1.25)
    out = (out - out.mean()) * c + out.mean()
    if rng.random() < 0.2:
        out = cv2.GaussianBlur(out, (0, 0), rng.uniform(0.4, 1.0))
    if rng.random() < 0.2:
        out = out + rng.normal(0, rng.uniform(2, 6), out.shape)
    return np.asarray(np.clip(out, 0, 255), dtype=np.uint8)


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


def make_sample(ts: TrainingSet, rng: np.random.Generator, cfg: AugmentConfig) -> Sample:
    side = cfg.crop
    # One draw picks the source whenever there is a choice (the same stream as before textures).
    use_tex, use_au = False, bool(ts.au) and not ts.tp
    if ts.textures or (ts.au and ts.tp):
        u = rng.random()
        use_tex = bool(ts.textures) and u < cfg.texture_fraction
        use_au = not use_tex and bool(ts.au) and u < cfg.texture_fraction + cfg.au_fraction
    if use_tex or use_au:
        if use_tex:
            s = ts.textures[int(rng.integers(len(ts.textures)))]
            img, boxes = crop_source(s, rng, side, _log_uniform(rng, *cfg.texture_scale), focus=False)
            img = tint(img, rng)
        else:
            s = ts.au[int(rng.integers(len(ts.au)))]
            img, boxes = crop_source(s, rng, side, _log_uniform(rng, *cfg.au_scale), focus=False)
        img = img.copy()
        if rng.random() < cfg.paste_prob:
            boxes = np.concatenate([boxes, paste_people(img, ts.patches, rng, cfg)])
    else:
        s = ts.tp[int(rng.integers(len(ts.tp)))]
        focus = rng.random() < cfg.person_focus
        img, boxes = crop_source(s, rng, side, _log_uniform(rng, *cfg.tp_scale), focus=focus)
    if cfg.flip and rng.random() < 0.5:
        img = np.ascontiguousarray(img[:, ::-1])
        if len(boxes):
            boxes = np.stack([side - boxes[:, 2], boxes[:, 1], side - boxes[:, 0], boxes[:, 3]], axis=1)
    if cfg.colour:
        img = jitter_colour(img, rng)
    keep, ignore = split_boxes(boxes, side, cfg)
    return Sample(img, keep, ignore)
