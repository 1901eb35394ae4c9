"""AP, precision/recall and height buckets against cases worked by hand."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from drone_agent.vision.evaluate import (
    ScoredBoxes,
    centres_covered,
    evaluate,
    load_dataset,
    match,
    voc_ap,
)


def sb(boxes: list[list[float]], scores: list[float]) -> ScoredBoxes:
    return ScoredBoxes(np.array(boxes, float).reshape(-1, 4), np.array(scores, float))


def test_voc_all_point_interpolation() -> None:
    # recall 0.5 at precision 1, then recall 1.0 at precision 2/3: AP = 0.5*1 + 0.5*(2/3)
    assert voc_ap(np.array([0.5, 0.5, 1.0]), np.array([1.0, 0.5, 2 / 3])) == pytest.approx(0.5 + 1 / 3)
    assert voc_ap(np.array([]), np.array([])) == 0.0


def test_hand_worked_two_images() -> None:
    gt = [np.array([[0, 0, 10, 20], [50, 50, 60, 90]], float), np.array([[0, 0, 10, 10]], float)]
    dets = [
        sb([[0, 0, 10, 20], [100, 100, 110, 120], [0, 0, 10, 19]], [0.9, 0.8, 0.7]),  # TP, FP, duplicate FP
        sb([[0, 0, 10, 10]], [0.6]),  # TP
    ]
    # ranked: TP(0.9) FP(0.8) FP(0.7) TP(0.6); 3 positives
    # precision 1, 1/2, 1/3, 1/2 at recall 1/3, 1/3, 1/3, 2/3 -> AP = 1/3*1 + 1/3*0.5 = 0.5
    rep = evaluate(dets, gt, threshold=0.65)
    assert rep.ap50 == pytest.approx(0.5)
    assert rep.precision == pytest.approx(1 / 3)  # 3 detections >= 0.65, one TP
    assert rep.recall == pytest.approx(1 / 3)
    assert rep.persons == 3 and rep.images == 2
    assert rep.false_alarms_per_empty_frame is None


def test_empty_frames_and_false_alarms() -> None:
    gt = [np.zeros((0, 4)), np.array([[0, 0, 10, 30]], float)]
    dets = [sb([[5, 5, 15, 15], [40, 40, 50, 50]], [0.9, 0.3]), sb([[0, 0, 10, 30]], [0.8])]
    rep = evaluate(dets, gt, threshold=0.5)
    assert rep.false_alarms_per_empty_frame == pytest.approx(1.0)  # the 0.9 box; the 0.3 one is below
    # ranked FP(0.9), TP(0.8), FP(0.3): precision 1/2 at recall 1, so AP 0.5 at any threshold
    assert rep.ap50 == pytest.approx(0.5)
    assert rep.precision == pytest.approx(0.5) and rep.recall == pytest.approx(1.0)


def test_height_buckets_ignore_other_sizes() -> None:
    gt = [np.array([[0, 0, 5, 10], [20, 0, 30, 40]], float)]  # heights 10 and 40
    dets = [sb([[20, 0, 30, 40], [0, 0, 5, 10]], [0.9, 0.8])]
    rep = evaluate(dets, gt)
    assert rep.ap50_by_height["<16"] == pytest.approx(1.0)
    assert rep.ap50_by_height["32-64"] == pytest.approx(1.0)
    assert rep.ap50_by_height[">64"] is None
    assert rep.persons_by_height == {"<16": 1, "16-32": 0, "32-64": 1, ">64": 0}
    m = match(dets, gt, height_range=(0, 16))
    assert m.ignored.tolist() == [True, False]


def test_loads_labels_json_and_coco(tmp_path: Path) -> None:
    (tmp_path / "labels.json").write_text(
        json.dumps({"images": [{"file": "a.jpg", "width": 64, "height": 48, "persons": [[1, 2, 3, 4]]}]})
    )
    ims = load_dataset(tmp_path)
    assert ims[0].file == tmp_path / "a.jpg" and ims[0].persons.tolist() == [[1, 2, 3, 4]]
    coco = {
        "images": [{"id": 7, "file_name": "b.jpg", "width": 64, "height": 48}],
        "annotations": [
            {"image_id": 7, "category_id": 1, "bbox": [1, 2, 10, 20]},
            {"image_id": 7, "category_id": 3, "bbox": [0, 0, 5, 5]},
        ],
        "categories": [{"id": 1, "name": "person"}, {"id": 3, "name": "car"}],
    }
    (tmp_path / "coco.json").write_text(json.dumps(coco))
    ims = load_dataset(tmp_path / "coco.json")
    assert ims[0].persons.tolist() == [[1, 2, 11, 22]]


def test_centres_covered_counts_a_person_whose_centre_lies_in_a_crop() -> None:
    persons = np.array([[10, 10, 20, 30], [90, 90, 110, 130], [300, 0, 310, 20]], float)
    crops = [(0, 0, 64, 64), (64, 64, 128, 128)]
    assert centres_covered(persons, crops).tolist() == [True, True, False]
    assert centres_covered(persons, []).tolist() == [False, False, False]
    assert centres_covered(np.zeros((0, 4)), crops).shape == (0,)
