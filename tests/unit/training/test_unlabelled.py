"""The people the labels miss: the reviewed list is well formed and names real frames, a reviewed
recipe neither calls them background nor mines them, and the other recipes are unchanged."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from drone_agent.training.data import AugmentConfig, Source, TrainingSet, make_sample
from drone_agent.training.hard_negatives import clear_of, spots
from drone_agent.training.holdout import write_holdout
from drone_agent.training.splits import is_held_out
from drone_agent.training.unlabelled import UNLABELLED_FILE, unlabelled_in, unlabelled_people
from drone_agent.vision.detectors.base import Detection
from drone_agent.vision.evaluate import load_dataset
from tests.conftest import shared_data_dir

ROWS = json.loads(UNLABELLED_FILE.read_text())["people"]


def test_the_list_is_well_formed() -> None:
    assert ROWS, "the reviewed list is empty"
    seen = set()
    for row in ROWS:
        assert row["file"].startswith(("au_", "mp_")), row
        x1, y1, x2, y2 = row["box"]
        assert all(math.isfinite(v) for v in row["box"]), row
        assert 0 <= x1 < x2 <= 1280 and 0 <= y1 < y2 <= 720, row
        assert isinstance(row["sure"], bool), row
        key = (row["file"], tuple(row["box"]))
        assert key not in seen, f"listed twice: {key}"
        seen.add(key)
    assert sum(len(b) for b in unlabelled_people().values()) == len(ROWS)
    assert len(unlabelled_in("no_such_frame.jpg")) == 0


def test_every_listed_person_is_in_a_frame_and_away_from_its_labels() -> None:
    root = shared_data_dir()
    if (
        not (root / "aerial_train" / "labels.json").is_file()
        or not (root / "aerial_land" / "labels.json").is_file()
    ):
        pytest.skip(
            f"aerial_train and aerial_land are not at {root}: the list cannot be checked against them"
        )
    images = {im.file.name: im for d in ("aerial_train", "aerial_land") for im in load_dataset(root / d)}
    for name, boxes in unlabelled_people().items():
        assert name in images, f"{name}: not in aerial_train or aerial_land"
        assert clear_of(boxes, images[name].persons, margin=0.0).all(), f"{name}: a listed person is labelled"


def field_source(unlabelled: np.ndarray, side: int = 256) -> Source:
    img = np.random.default_rng(0).integers(0, 255, (side, side, 3), dtype=np.uint8)
    return Source(img, np.zeros((0, 4)), 1.0, "au", unlabelled=unlabelled)


def test_a_reviewed_recipe_ignores_the_unlabelled_and_the_others_do_not_see_them() -> None:
    person = np.array([[100.0, 100.0, 108.0, 120.0]])
    # The crop is the whole source, unzoomed and unflipped, so the box keeps its coordinates.
    cfg = AugmentConfig(
        crop=256, shares=(0.0, 0.0, 1.0, 0.0), au_scale=(1.0, 1.0), paste_prob=0.0, flip=False
    )
    ts = TrainingSet({"au": [field_source(person)]})
    plain = make_sample(ts, np.random.default_rng(5), cfg)
    reviewed = make_sample(ts, np.random.default_rng(5), replace(cfg, reviewed=True))
    assert len(plain.ignore) == 0 and len(plain.boxes) == 0
    np.testing.assert_allclose(reviewed.ignore, person)
    assert len(reviewed.boxes) == 0, "an unlabelled person must not become a labelled one"
    assert np.array_equal(plain.image, reviewed.image), "the recipe switch must not change the crop"
    # Without the list the unreviewed recipe gives the same crop: it does not read it.
    bare = make_sample(TrainingSet({"au": [field_source(np.zeros((0, 4)))]}), np.random.default_rng(5), cfg)
    assert np.array_equal(plain.image, bare.image)


class Fixed:
    """A detector that always finds the same boxes."""

    def __init__(self, boxes: list[tuple[float, float, float, float]]) -> None:
        self.found = [Detection(*b, score=0.5) for b in boxes]

    def detect(self, frame: np.ndarray) -> list[Detection]:
        return self.found


def test_mining_skips_unlabelled_people_only_when_reviewed() -> None:
    on_person = (100.0, 100.0, 108.0, 120.0)
    elsewhere = (200.0, 40.0, 210.0, 60.0)
    s = field_source(np.array([on_person]))
    det = Fixed([on_person, elsewhere])
    assert len(spots(det, s, per_frame=16)) == 2  # type: ignore[arg-type]
    np.testing.assert_allclose(spots(det, s, per_frame=16, reviewed=True), [elsewhere])  # type: ignore[arg-type]


def test_a_reviewed_holdout_leaves_out_the_empty_frames_that_show_a_person(tmp_path: Path) -> None:
    shown = next(name for name in unlabelled_people() if is_held_out(name))
    empty = "au_frame_20190906150731_x_0000001.jpg"
    assert is_held_out(empty) and not len(unlabelled_in(empty))
    train = tmp_path / "train"
    land = tmp_path / "land"
    for d, names in ((train, [shown, empty]), (land, [])):
        d.mkdir()
        for n in names:
            cv2.imwrite(str(d / n), np.zeros((720, 1280, 3), np.uint8))
        entries = [{"file": n, "width": 1280, "height": 720, "persons": []} for n in names]
        (d / "labels.json").write_text(json.dumps({"images": entries}))

    def frames(reviewed: bool) -> set[str]:
        dest = write_holdout(land, train, tmp_path / f"holdout_{reviewed}", reviewed)
        return {Path(im.file).name for im in load_dataset(dest)}

    assert frames(False) == {shown, empty}
    assert frames(True) == {empty}
