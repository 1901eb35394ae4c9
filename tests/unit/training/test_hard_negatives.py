"""Hard negatives in the crops: boxes on people are not hard negatives, crops centre on the mined
spots when the recipe asks, and recipes without them keep their crops."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from drone_agent.training.data import AugmentConfig, Source, TrainingSet, crop_source, make_sample
from drone_agent.training.hard_negatives import clear_of


def test_boxes_on_or_beside_a_person_are_not_clear() -> None:
    person = np.array([[100.0, 100.0, 110.0, 130.0]])
    boxes = np.array(
        [
            [102.0, 120.0, 108.0, 134.0],  # on the legs
            [111.0, 110.0, 116.0, 125.0],  # just beside: within half the person's width
            [300.0, 300.0, 310.0, 330.0],  # elsewhere
        ]
    )
    assert clear_of(boxes, person).tolist() == [False, False, True]
    assert clear_of(boxes, np.zeros((0, 4))).all()


def field_source(hard: np.ndarray) -> Source:
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (720, 1280, 3), dtype=np.uint8)
    return Source(img, np.zeros((0, 4)), 1.0, "au", hard=hard)


def test_a_hard_crop_holds_its_spot() -> None:
    spot = np.array([[1000.0, 600.0, 1010.0, 620.0]])
    s = field_source(spot)
    rng = np.random.default_rng(1)
    for _ in range(20):
        scale = 0.8
        # Where the crop lands in the frame: a marker pixel's position after cropping.
        marked = replace(s, image=np.zeros_like(s.image))
        marked.image[610, 1005] = 255
        img, _, _ = crop_source(marked, rng, 256, scale, focus=False, hard=True)
        assert img.max() > 0, "the crop missed its hard negative"


def test_recipes_without_hard_negatives_keep_their_crops() -> None:
    """Mined spots change nothing unless the recipe's hard_focus asks for them."""
    cfg = AugmentConfig(crop=128, shares=(0.0, 0.0, 1.0, 0.0), paste_prob=0.0)
    plain = TrainingSet({"au": [field_source(np.zeros((0, 4)))]})
    mined = TrainingSet({"au": [field_source(np.array([[1000.0, 600.0, 1010.0, 620.0]]))]})
    a = [make_sample(plain, np.random.default_rng(3), cfg).image for _ in range(3)]
    b = [make_sample(mined, np.random.default_rng(3), cfg).image for _ in range(3)]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    hard = replace(cfg, hard_focus=1.0)
    c = [make_sample(mined, np.random.default_rng(3), hard).image for _ in range(3)]
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))
