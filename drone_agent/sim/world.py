"""A simulated search area: a textured field, people at known positions, and things that are not people.

The ground is scikit-image's ``grass`` and ``gravel`` photographs (tinted, tiled with random flips,
a gravel track across the field), drawn at ``m_per_px`` resolution in a north-up texture. People are
photographs of real people (``astronaut``, ``camera`` from scikit-image, ``grace_hopper`` from
matplotlib) on upright billboards of a real person's size (1.7 m by 0.5 m by default), which the
camera renderer turns to face the drone. Distractors are painted on the ground: rocks (shaded grey
blobs) and shadows (dark soft ellipses), about person-sized.

Positions are north/east of the home point in metres. The people list is the ground truth: the
renderer and the scoring use it; nothing that detects may.

OpenCV is imported by the functions that draw: the agent's process reads a world's settings
(:func:`world_for`) and never draws, and OpenCV would be 40 MB of its memory.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from drone_agent.mission.planner import SearchArea
from drone_agent.vision.capture import sample_photo
from searchlight import defaults

U8Array = npt.NDArray[np.uint8]
F32Array = npt.NDArray[np.float32]

# Person crops (x1, y1, x2, y2) in each source photograph: the person, little background.
_SPRITE_CROPS: dict[str, tuple[int, int, int, int]] = {
    "astronaut": (0, 0, 370, 512),
    "camera": (10, 40, 350, 512),
    "grace_hopper": (30, 0, 500, 600),
}
SPRITES = tuple(_SPRITE_CROPS)


@dataclass(frozen=True, slots=True)
class Sprite:
    """A person picture (BGR) and its opacity (0..1, same size), top of the picture = head."""

    bgr: U8Array
    alpha: F32Array


def _photo(name: str) -> U8Array:
    return np.ascontiguousarray(sample_photo(name))


@functools.cache
def load_sprite(name: str) -> Sprite:
    """The person picture ``name`` with its opacity: one of :data:`SPRITES` (a photograph cropped
    to the person, soft-edged), ``cutout:PATH`` (an RGBA cut-out, its own mask) or
    ``aerial:PATH#x1,y1,x2,y2`` (a person seen from above, an elliptical soft mask)."""
    import cv2

    if name.startswith("cutout:"):
        path = name.removeprefix("cutout:")
        rgba = cv2.imread(path, cv2.IMREAD_UNCHANGED)
        if rgba is None or rgba.ndim != 3 or rgba.shape[2] != 4:
            raise FileNotFoundError(f"not an RGBA cut-out: {path}")
        return Sprite(
            np.ascontiguousarray(rgba[..., :3], np.uint8), (rgba[..., 3] / 255.0).astype(np.float32)
        )
    if name.startswith("aerial:"):
        path, box = name.removeprefix("aerial:").rsplit("#", 1)
        img = cv2.imread(path, cv2.IMREAD_COLOR)
        if img is None:
            raise FileNotFoundError(path)
        x1, y1, x2, y2 = (int(v) for v in box.split(","))
        bgr = np.ascontiguousarray(img[max(0, y1) : y2, max(0, x1) : x2], np.uint8)
        h, w = bgr.shape[:2]
        mask = np.zeros((h, w), np.float32)
        cv2.ellipse(mask, (w // 2, h // 2), (max(1, w // 2), max(1, h // 2)), 0, 0, 360, 1.0, -1)
        alpha = np.asarray(cv2.GaussianBlur(mask, (0, 0), max(1.0, 0.08 * min(h, w))), np.float32)
        return Sprite(bgr, alpha)
    x1, y1, x2, y2 = _SPRITE_CROPS[name]
    bgr = np.ascontiguousarray(_photo(name)[y1:y2, x1:x2])
    h, w = bgr.shape[:2]
    # Opaque inside, fading over the outer 6 % so the billboard has no hard rectangular edge.
    yy = np.minimum(np.arange(h), np.arange(h)[::-1])[:, None] / (0.06 * h)
    xx = np.minimum(np.arange(w), np.arange(w)[::-1])[None, :] / (0.06 * w)
    alpha = np.clip(np.minimum(yy, xx), 0.0, 1.0).astype(np.float32)
    return Sprite(bgr, alpha)


@dataclass(frozen=True, slots=True)
class PlacedPerson:
    """A person at north/east (m of home): standing, on a billboard ``height_m`` x ``width_m``
    that turns to face the camera, or ``flat`` (a picture taken from above, lying on the ground
    with its top towards ``heading_rad``). ``hidden``: the share of the picture covered (the lower
    part of a billboard, one side of a flat one). ``contrast``: how far the person's colours stand
    from the ground under them (1: as photographed; less: blended towards the ground's mean)."""

    person_id: int
    north_m: float
    east_m: float
    sprite: str
    height_m: float = defaults.PERSON_HEIGHT_M
    width_m: float = 0.5
    flat: bool = False
    hidden: float = 0.0
    heading_rad: float = 0.0
    contrast: float = 1.0


@dataclass(frozen=True, slots=True)
class Distractor:
    """Something painted on the ground that is not a person: ``kind`` is ``rock`` or ``shadow``."""

    kind: str
    north_m: float
    east_m: float
    length_m: float
    width_m: float
    heading_rad: float


@dataclass(frozen=True, slots=True)
class WorldConfig:
    """Field size (m, north x east, centred on ``centre_ne_m``), texture resolution (m per pixel),
    how many people and distractors, and the random seed for all of it."""

    size_ne_m: tuple[float, float] = (120.0, 120.0)
    centre_ne_m: tuple[float, float] = (0.0, 0.0)
    m_per_px: float = 0.025
    people: int = 6
    rocks: int = 10
    shadows: int = 8
    person_height_m: float = defaults.PERSON_HEIGHT_M
    person_width_m: float = 0.5
    margin_m: float = 10.0  # keep people this far inside the field's edge
    min_separation_m: float = 12.0
    seed: int = 0
    photos: str | None = None
    """A data folder (``../shared/data``): real ground and people (:mod:`drone_agent.sim.photo_world`)
    instead of the sample photographs and sprites; build it with its ``build_world``."""


@dataclass
class World:
    """The ground texture (north-up BGR; row 0 is the north edge) and what stands on it."""

    texture: U8Array
    m_per_px: float
    north_max_m: float  # north of the centre of texture row 0
    east_min_m: float  # east of the centre of texture column 0
    people: list[PlacedPerson] = field(default_factory=list)
    distractors: list[Distractor] = field(default_factory=list)

    @property
    def size_ne_m(self) -> tuple[float, float]:
        h, w = self.texture.shape[:2]
        return h * self.m_per_px, w * self.m_per_px

    def ne_to_px(self, north_m: npt.ArrayLike, east_m: npt.ArrayLike) -> tuple[F32Array, F32Array]:
        """North/east (m) → texture column, row (float pixel-centre coordinates)."""
        col = (np.asarray(east_m) - self.east_min_m) / self.m_per_px
        row = (self.north_max_m - np.asarray(north_m)) / self.m_per_px
        return col.astype(np.float32), row.astype(np.float32)


def _tile_texture(src: U8Array, h: int, w: int, tile: int, rng: np.random.Generator) -> U8Array:
    """Fill h x w with randomly flipped and rotated copies of ``src`` resized to ``tile`` px."""
    import cv2

    base = cv2.resize(src, (tile, tile), interpolation=cv2.INTER_AREA)
    out = np.empty((h, w), np.uint8)
    for y in range(0, h, tile):
        for x in range(0, w, tile):
            t = np.rot90(base, int(rng.integers(4)))
            if rng.random() < 0.5:
                t = t[:, ::-1]
            out[y : y + tile, x : x + tile] = t[: h - y, : w - x]
    return out


_BAND_ROWS = 256


def _ground(h: int, w: int, m_per_px: float, rng: np.random.Generator) -> U8Array:
    import cv2

    # The photographs cover about 1.5 m of ground each (a blade of grass is a few centimetres).
    tile = max(16, round(1.5 / m_per_px))
    grass_src = sample_photo("grass", grey=True)
    gravel_src = sample_photo("gravel", grey=True)
    grass = _tile_texture(grass_src, h, w, tile, rng)
    gravel = _tile_texture(gravel_src, h, w, tile, rng)
    # Large, slow variations of colour and brightness (patches of lusher and drier grass).
    small = rng.normal(0.0, 1.0, (max(2, h // 400), max(2, w // 400))).astype(np.float32)
    patch = np.asarray(cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC), np.float32)
    # A gravel track across the field: a 4 m wide band with soft edges.
    track = np.zeros((h, w), np.float32)
    angle = rng.uniform(0.0, math.pi)
    dx, dy = math.cos(angle) * 2 * (h + w), math.sin(angle) * 2 * (h + w)
    p1 = (round(w / 2 - dx), round(h / 2 - dy))
    p2 = (round(w / 2 + dx), round(h / 2 + dy))
    cv2.line(track, p1, p2, 1.0, max(1, round(4.0 / m_per_px)))
    track = np.asarray(cv2.blur(track, (max(1, round(0.5 / m_per_px)),) * 2), np.float32)
    # Mixed in bands of rows: the same per-pixel arithmetic, without a field-sized float array per
    # term (a 120 m field at 2.5 cm is 19 M pixels; whole, the terms took ~450 MB at once).
    out: U8Array = np.empty((h, w, 3), np.uint8)
    for r0 in range(0, h, _BAND_ROWS):
        rows = slice(r0, r0 + _BAND_ROWS)
        g, gv, p, t = (
            grass[rows].astype(np.float32),
            gravel[rows].astype(np.float32),
            patch[rows],
            track[rows],
        )
        keep = 1.0 - t
        for ch, (g_col, g_var, r_col) in enumerate(
            ((0.25, 0.05, 0.62), (0.55, 0.06, 0.66), (0.35, 0.04, 0.70))
        ):
            c = g * (1.3 * g_col) + (1.3 * g_var) * g * p + 12.75
            c *= keep
            c += (gv * r_col + 38.25) * t
            out[rows, :, ch] = np.clip(c, 0, 255).astype(np.uint8)
    return out


def _paint(world: World, d: Distractor, rng: np.random.Generator) -> None:
    import cv2

    col, row = world.ne_to_px(d.north_m, d.east_m)
    axes = (max(2, round(d.length_m / 2 / world.m_per_px)), max(2, round(d.width_m / 2 / world.m_per_px)))
    r = max(axes) + 4
    x0, y0 = int(col) - r, int(row) - r
    h, w = world.texture.shape[:2]
    if x0 < 0 or y0 < 0 or x0 + 2 * r >= w or y0 + 2 * r >= h:
        return
    mask = np.zeros((2 * r, 2 * r), np.float32)
    # Image rows grow southward: a heading from north becomes an angle from the image's −y axis.
    cv2.ellipse(mask, (r, r), axes, math.degrees(d.heading_rad) - 90.0, 0, 360, 1.0, -1)
    roi = world.texture[y0 : y0 + 2 * r, x0 : x0 + 2 * r].astype(np.float32)
    if d.kind == "shadow":
        soft = np.asarray(cv2.GaussianBlur(mask, (0, 0), max(1.0, 0.15 * axes[1])), np.float32)[..., None]
        roi *= 1.0 - 0.55 * soft
    else:
        grey = float(rng.uniform(90, 160))
        yy = np.linspace(-1.0, 1.0, 2 * r, dtype=np.float32)[:, None]
        shade = grey * (1.0 - 0.35 * yy) + rng.normal(0, 12, (2 * r, 2 * r)).astype(np.float32)
        rock = np.stack([shade * 0.97, shade, shade * 1.02], axis=-1)
        soft = np.asarray(cv2.GaussianBlur(mask, (0, 0), 1.0), np.float32)[..., None]
        roi = roi * (1.0 - soft) + rock * soft
    world.texture[y0 : y0 + 2 * r, x0 : x0 + 2 * r] = np.clip(roi, 0, 255).astype(np.uint8)


def place_people(c: WorldConfig, rng: np.random.Generator) -> list[tuple[float, float]]:
    """Up to ``c.people`` positions (north, east m) inside the field, no two closer than
    ``min_separation_m``."""
    half_n, half_e = 0.5 * c.size_ne_m[0] - c.margin_m, 0.5 * c.size_ne_m[1] - c.margin_m
    placed: list[tuple[float, float]] = []
    for _ in range(c.people * 200):
        if len(placed) == c.people:
            break
        n = c.centre_ne_m[0] + float(rng.uniform(-half_n, half_n))
        e = c.centre_ne_m[1] + float(rng.uniform(-half_e, half_e))
        if all(math.hypot(n - pn, e - pe) >= c.min_separation_m for pn, pe in placed):
            placed.append((n, e))
    return placed


def make_world(config: WorldConfig | None = None) -> World:
    """Build the field, place people (no two closer than ``min_separation_m``) and distractors."""
    c = config or WorldConfig()
    if c.photos is not None:
        raise ValueError("a world of photographs is built by drone_agent.sim.photo_world.build_world")
    rng = np.random.default_rng(c.seed)
    h = round(c.size_ne_m[0] / c.m_per_px)
    w = round(c.size_ne_m[1] / c.m_per_px)
    world = World(
        texture=_ground(h, w, c.m_per_px, rng),
        m_per_px=c.m_per_px,
        north_max_m=c.centre_ne_m[0] + 0.5 * c.size_ne_m[0] - 0.5 * c.m_per_px,
        east_min_m=c.centre_ne_m[1] - 0.5 * c.size_ne_m[1] + 0.5 * c.m_per_px,
    )
    half_n, half_e = 0.5 * c.size_ne_m[0] - c.margin_m, 0.5 * c.size_ne_m[1] - c.margin_m
    for i, (n, e) in enumerate(place_people(c, rng)):
        sprite = SPRITES[i % len(SPRITES)]
        world.people.append(PlacedPerson(i, n, e, sprite, c.person_height_m, c.person_width_m))
    for kind, count in (("rock", c.rocks), ("shadow", c.shadows)):
        for _ in range(count):
            d = Distractor(
                kind,
                c.centre_ne_m[0] + float(rng.uniform(-half_n, half_n)),
                c.centre_ne_m[1] + float(rng.uniform(-half_e, half_e)),
                float(rng.uniform(0.8, 2.0)),
                float(rng.uniform(0.4, 0.8)),
                float(rng.uniform(0.0, math.pi)),
            )
            world.distractors.append(d)
            _paint(world, d, rng)
    return world


def world_for(area: SearchArea, people: int, seed: int, margin_m: float = 25.0) -> WorldConfig:
    """A field around the search area with ``margin_m`` of ground beyond it, people inside the area."""
    a = area
    size = (a.north_max_m - a.north_min_m + 2 * margin_m, a.east_max_m - a.east_min_m + 2 * margin_m)
    centre = (0.5 * (a.north_min_m + a.north_max_m), 0.5 * (a.east_min_m + a.east_max_m))
    return WorldConfig(
        size_ne_m=size,
        centre_ne_m=centre,
        people=people,
        margin_m=margin_m + 2.0,
        min_separation_m=8.0,
        seed=seed,
    )
