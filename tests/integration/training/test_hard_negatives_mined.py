"""Mining on a real land frame: people whose labels are taken away come back as hard negatives
(the detector sees a person there that the labels say is not), and labelled people never do."""

from __future__ import annotations

import json

import cv2
import pytest

from drone_agent.training.data import Source, TrainingSet
from drone_agent.training.hard_negatives import mine
from drone_agent.training.splits import is_held_out
from drone_agent.vision.detectors.aerial_ssd import MANIFEST
from drone_agent.vision.detectors.base import models_dir
from drone_agent.vision.detectors.nms import iou_matrix
from drone_agent.vision.evaluate import load_dataset
from tests.conftest import shared_data_dir

LAND = shared_data_dir() / "aerial_land"


@pytest.mark.skipif(not (LAND / "labels.json").is_file(), reason=f"aerial_land not found at {LAND}")
def test_unlabelled_people_are_mined_and_labelled_ones_are_not() -> None:
    m = json.loads((models_dir() / MANIFEST).read_text())
    frames = [
        im
        for im in load_dataset(LAND)
        if im.file.name.startswith("mp_10_") and not is_held_out(im.file.name) and len(im.persons) >= 4
    ]
    assert frames, "no 10 m Manipal training frame with four people or more"
    im = frames[0]
    rgb = cv2.cvtColor(im.read(), cv2.COLOR_BGR2RGB)
    kept, dropped = im.persons[:1], im.persons[1:]
    ts = TrainingSet({"mp": [Source(rgb, kept, 1.0, "mp")]})
    assert mine(ts, models_dir() / m["file"], models_dir() / MANIFEST, min_score=0.3, threads=2) > 0
    spots = ts.sources["mp"][0].hard
    assert len(spots) <= 16
    assert (iou_matrix(spots, dropped).max(axis=1) >= 0.3).any(), (spots, dropped)
    assert (iou_matrix(spots, kept) == 0).all()
